"""Spray as Monte Carlo droplets on the beams: the drawn depth against the plume's own integral and the
Poisson statistics of its droplet count, the plume's extent against the settling line, determinism, the
wet-road mirror point within the range noise, and a scene file with spray through the layout validator."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import quad

from dogflow.frame import ClutterKind
from dogflow.h5io import read_scene, write_scene
from sim.lidar import LidarRays
from sim.motion import RigidMotion
from sim.rig import minimal_rig
from sim.scene import SceneObject
from sim.simulate import SimConfig, Simulator
from sim.weather import Weather
from sim.weather.spray import ECHO_PARTS, part_edges, plume_returns, profile_echo, track_plumes
from sim.weather.surface import WATER_SPRAY, SurfaceModel
from tests.sim.scenes import box_asset, plane_asset, scene_of
from tests.validator import validate_h5

SPEC = minimal_rig().lidars[0].spec
TRUCK = 25  # AV2 TRUCK


def truck_scene(speed_mps: float = 25.0, height: float = 4.0):
    body = box_asset(lwh=(12.0, 2.5, height), centre=(0.0, 0.0, height / 2), category=TRUCK)
    motion = RigidMotion(velocity_body_mps=(speed_mps, 0.0, 0.0))
    return scene_of(SceneObject(plane_asset(), None, 0), SceneObject(body, motion, 1))


def beams(origins, directions):
    d = np.asarray(directions, float)
    d = d / np.linalg.norm(d, axis=1)[:, None]
    return LidarRays(np.asarray(origins, float), d, np.zeros(len(d)), np.zeros(len(d), np.int16))


def documented_alpha(plume, diameter_mm: float):
    """The test's own alpha (1/m) of one track at a body-frame point, as docs/weather.md writes the plume."""

    def alpha(p):
        age = (plume.rear_x_m - p[0]) / plume.speed_mps
        lifetime = plume.height_m / plume.species.fall_speed_mps
        if age < 0 or age > lifetime or not 0 <= p[2] <= plume.height_m * (1 - age / lifetime):
            return 0.0
        sy = math.sqrt(plume.sigma0_m**2 + 2 * plume.diffusivity_m2_s * age)
        c = plume.mass_per_m_kg / plume.height_m * math.exp(-0.5 * ((p[1] - plume.track_y_m) / sy) ** 2)
        return c / (math.sqrt(2 * math.pi) * sy) * 3.0 / (1000.0 * diameter_mm * 1e-3)

    return alpha


def drawn_depth(out, n):
    return np.bincount(out.ray, weights=out.optical_depth, minlength=n)


def test_drawn_droplet_depth_has_the_plumes_mean_and_the_poisson_spread_of_its_droplet_count():
    # 1 mm droplets: a few hundred per beam, so the count's Poisson spread is measurable
    big = dataclasses.replace(WATER_SPRAY, diameter_mm=1.0, fall_speed_mps=0.72)
    surface = dataclasses.replace(SurfaceModel(), spray=big, spray_fraction=0.05)
    w = Weather(water_film_mm=1.0, spray=True, surface=surface)
    scene = truck_scene()
    tracks = track_plumes(scene, w, 0.0)
    n = 4000
    # beams straight across the plume 20 m behind the rear, 1 m up, from 20 m aside; target 40 m away
    origin, direction = np.array([-26.0, -20.0, 1.0]), np.array([0.0, 1.0, 0.0])
    rays = beams(np.tile(origin, (n, 1)), np.tile(direction, (n, 1)))
    out = plume_returns(SPEC, w, tracks, scene, rays, np.full(n, 40.0), 0.0, np.random.default_rng(5))
    tau = drawn_depth(out, n)
    alphas = [documented_alpha(p, 1.0) for _, p in tracks]
    expected = sum(quad(lambda t, a=a: a(origin + t * direction), 0.0, 40.0, limit=200)[0] for a in alphas)
    assert expected > 0.05
    # variance of a Poisson count of droplets each removing Q f: between Q f tau at the crossing's ends
    f = [(1e-3 / (SPEC.aperture_m + r * SPEC.beam_divergence_mrad * 1e-3)) ** 2 for r in (28.0, 12.0)]
    var_lo, var_hi = 2 * f[0] * expected, 2 * f[1] * expected
    assert abs(tau.mean() - expected) < 4 * math.sqrt(var_hi / n) + 1e-6 * expected
    sample_var = tau.var(ddof=1)
    spread = 4 * math.sqrt(2.0 / (n - 1))  # 4 sigma of a sample variance (normal limit)
    assert var_lo * (1 - spread) < sample_var < var_hi * (1 + spread)
    # the transmission the hard target sees: its mean against e^(-2 int alpha), tolerance from the sample
    t = np.exp(-2 * tau)
    campbell = 2 * 2 * f[1] * expected  # E[e^-2X] of a compound Poisson differs by at most this (relative)
    assert abs(t.mean() - math.exp(-2 * expected)) < 4 * t.std(ddof=1) / math.sqrt(n) + campbell


@pytest.mark.parametrize(("speed", "height", "z"), [(15.0, 4.0, 1.0), (25.0, 4.0, 2.0), (35.0, 1.5, 0.5)])
def test_the_plume_ends_where_its_top_settles_below_the_beam(speed, height, z):
    # transverse beams at height z, further and further behind the rear: the cloud reaches z until the age
    # (H - z) / v_t, i.e. v (H - z) / v_t metres behind (0.2 mm droplets settle at 0.72 m/s, Gunn & Kinzer)
    w = Weather(water_film_mm=1.0, spray=True)
    scene = truck_scene(speed, height)
    tracks = track_plumes(scene, w, 0.0)
    edge = speed * (height - z) / 0.72
    behind = np.linspace(0.5, 1.5 * edge, 60)
    rear = -6.0
    rays = beams(
        np.column_stack([rear - behind, np.full(60, -20.0), np.full(60, z)]), np.tile([0, 1.0, 0], (60, 1))
    )
    out = plume_returns(SPEC, w, tracks, scene, rays, np.full(60, 40.0), 0.0, np.random.default_rng(1))
    tau = drawn_depth(out, 60)
    assert np.all(tau[behind < 0.97 * edge] > 0) and np.all(tau[behind > 1.03 * edge] == 0)
    # across both tracks the depth is 2 k m' / H at every age the beam is inside (mass is conserved laterally)
    s = SurfaceModel()
    mass = s.spray_fraction * speed / 25.0 * 0.6 * (w.film_mm + s.texture_depth_mm) * 1e-3 * 1000.0
    across = 2 * 3.0 / (1000.0 * 0.2e-3) * mass / height
    inside = behind < 0.5 * edge
    f_max = (0.2e-3 / (SPEC.aperture_m + 12.0 * SPEC.beam_divergence_mrad * 1e-3)) ** 2  # nearest crossing
    sigma = math.sqrt(2 * f_max * across)  # Poisson spread of one beam's drawn depth, at most
    assert abs(tau[inside].mean() - across) < 4 * sigma / math.sqrt(inside.sum()) + 0.01 * across
    assert np.all(np.abs(tau[inside] - across) < 5 * sigma + 0.01 * across)


def soft_echo_of_a_uniform_cloud(t0, depth_m, x, lidar_ratio=65.0):
    """The test's own peak of Hahner's soft echo of a uniform cloud cell [t0, t0 + D] of optical depth x
    (units of rho / R^2): max over R0 of (pi / S) alpha integral K(R0 - r) xi(r) e^(-2 alpha (r - t0))
    / r^2 dr."""
    pulse = 299_792_458.0 * 20e-9
    alpha = x / depth_m

    def at(r0):
        lo, hi = max(t0, r0 - pulse / 2), min(t0 + depth_m, r0 + pulse / 2)
        if hi <= lo:
            return 0.0

        def f(r):
            xi = min(max((r - 0.9) / 0.1, 0.0), 1.0)
            return math.cos(math.pi * (r0 - r) / pulse) ** 2 * xi * math.exp(-2 * alpha * (r - t0)) / r**2

        return math.pi / lidar_ratio * alpha * quad(f, lo, hi, points=[1.0] if lo < 1.0 < hi else None)[0]

    r0 = np.arange(t0 - pulse / 2, t0 + depth_m + pulse / 2, 0.005)
    values = [at(r) for r in r0]
    return max(values), r0[int(np.argmax(values))]


@pytest.mark.parametrize(
    ("t0", "depth", "x", "rtol"),
    [
        (0.9, 6.0, 0.01, 0.06),  # the part holding the overlap ramp (0.9-1 m) by its midpoint: +4.5 %
        (3.0, 6.0, 0.01, 0.01),
        (1.5, 0.5, 0.01, 0.01),
        (3.0, 6.0, 30.0, 0.01),
        (3.0, 6.0, 0.5, 0.15),
        (3.0, 6.0, 3.0, 0.15),
        (5.0, 4.0, 1.0, 0.15),
    ],
)
def test_profile_echo_of_a_uniform_cell_is_hahners_soft_echo(t0, depth, x, rtol):
    # exact for a thin cloud (the midpoint rule on 1 m parts) and in the thick limit (the parts' own
    # extinction at their centroid); between them the cloud's extinction part by part
    model = Weather().model
    edges = part_edges(np.array([t0]), np.array([t0 + depth]), ECHO_PARTS)
    parts = np.full((1, ECHO_PARTS), x / ECHO_PARTS)
    power, range_m = profile_echo(model, WATER_SPRAY, edges, parts, np.zeros(1), 0.0)
    expected, peak = soft_echo_of_a_uniform_cloud(t0, depth, x)
    assert power[0] == pytest.approx(expected, rel=rtol)
    assert abs(range_m[0] - peak) < 0.3
    if x > 10:  # a thick cloud returns (pi / (2 S)) / t0^2 at most: intensity up to pi / (2 S) = 0.024
        assert power[0] <= math.pi / (2 * 65.0) / t0**2 * 1.0001


def test_spray_draws_are_reproducible_from_the_seed_and_differ_between_seeds():
    w = Weather(water_film_mm=1.0, spray=True)
    scene = truck_scene()
    tracks = track_plumes(scene, w, 0.0)
    rng = np.random.default_rng(0)
    n = 500
    rays = beams(np.tile([-30.0, 0.0, 1.5], (n, 1)), rng.normal([1.0, 0.0, 0.0], [0.0, 0.3, 0.05], (n, 3)))
    runs = [
        plume_returns(SPEC, w, tracks, scene, rays, np.full(n, 60.0), 0.0, np.random.default_rng(seed))
        for seed in (3, 3, 4)
    ]
    np.testing.assert_array_equal(runs[0].optical_depth, runs[1].optical_depth)
    np.testing.assert_array_equal(runs[0].ray, runs[1].ray)
    assert not np.array_equal(runs[0].optical_depth, runs[2].optical_depth)


def test_detected_wet_road_mirror_points_lie_on_the_image_of_the_face_within_the_range_noise():
    # a box whose front face is at x = 18 on a flooded road: its mirror image is the face at x = 18 below
    # the road; a detected image point is off it only by the range noise along its beam (<= sqrt(0.02^2 +
    # 0.05^2) m at threshold, times |d_x| <= 1)
    target = box_asset(lwh=(4.0, 2.0, 3.0), centre=(20.0, 0.0, 1.5))
    scene = scene_of(SceneObject(plane_asset(), None, 0), SceneObject(target, None, 0))
    sweep = Simulator(scene, minimal_rig(), 0, SimConfig(weather=Weather(water_film_mm=2.0))).lidar_sweep(
        0, 0
    )
    mirror = sweep.clutter_kind == ClutterKind.ROAD_MIRROR
    assert mirror.sum() > 10
    p = sweep.world_m[mirror]
    sigma = math.hypot(SPEC.range_noise_m, SPEC.range_noise_threshold_m)
    assert np.all(np.abs(p[:, 0] - 18.0) < 5 * sigma)
    assert np.all((p[:, 2] < 0.05) & (p[:, 2] > -3.0 - 5 * sigma)) and np.all(np.abs(p[:, 1]) < 1.0 + 0.2)


def in_a_trucks_near_wake(seed: int = 0) -> Simulator:
    """The lidar ~8 m behind a truck's rear, in its near wake, on a 3 mm film, with a denser spray share."""
    body = box_asset(lwh=(12.0, 2.5, 3.8), centre=(0.0, 0.0, 1.9), category=TRUCK)
    truck = SceneObject(body, RigidMotion(position_m=(16.0, 0.0, 0.0), velocity_body_mps=(22.0, 0, 0)), 7)
    ego = RigidMotion(velocity_body_mps=(22.0, 0.0, 0.0))
    scene = scene_of(SceneObject(plane_asset(half=2000.0), None, 0), truck, ego=ego)
    surface = dataclasses.replace(SurfaceModel(), spray_fraction=0.05)
    w = Weather(rain_rate_mmph=25.0, water_film_mm=3.0, spray=True, surface=surface)
    return Simulator(scene, minimal_rig().with_lidar_columns(0.25), seed, SimConfig(weather=w))


def test_spray_frames_are_bit_identical_for_one_seed_and_differ_between_frames():
    a, b = in_a_trucks_near_wake().lidar_sweep(0, 1), in_a_trucks_near_wake().lidar_sweep(0, 1)
    np.testing.assert_array_equal(a.stored_m, b.stored_m)
    np.testing.assert_array_equal(a.intensity, b.intensity)
    np.testing.assert_array_equal(a.clutter_kind, b.clutter_kind)
    spray = a.clutter_kind == ClutterKind.SPRAY
    later = in_a_trucks_near_wake().lidar_sweep(0, 2)
    assert spray.sum() > 5 and (later.clutter_kind == ClutterKind.SPRAY).sum() > 5
    assert not np.array_equal(
        a.stored_m[spray][:5], later.stored_m[later.clutter_kind == ClutterKind.SPRAY][:5]
    )


def test_a_scene_with_spray_returns_passes_the_layout_validator(tmp_path):
    sim = in_a_trucks_near_wake()
    frames = [sim.frame(k) for k in range(2)]
    kinds = np.concatenate([f.truth.clutter_kind for f in frames])
    assert (kinds == ClutterKind.SPRAY).sum() > 10
    path = write_scene(tmp_path / "spray.h5", frames)
    result = validate_h5(path)
    assert result.returncode == 0, result.stdout
    back = read_scene(path)[0].truth
    spray = back.clutter_kind == ClutterKind.SPRAY
    assert spray.any() and np.all(back.clutter_source_instance[spray] == 7)
    assert np.all(back.instance_id[spray] == 0) and not back.is_ground[spray].any()


def test_expected_depth_of_random_beams_matches_an_adaptive_quadrature_of_the_documented_field():
    # 3 cells uniform in sigma_y with the analytic lateral integral: measured (2 x 400 such beams) median
    # 1.5-1.8 %, p95 5-7 %, max 11-25 % relative error in tau; the two-way transmission off by < 0.017
    from sim.weather.spray import BodyRays, segment_depth, split_uniform_in_sigma, wedge_interval

    w = Weather(water_film_mm=1.0, spray=True)
    tracks = [p for _, p in track_plumes(truck_scene(), w, 0.0)]
    alphas = [documented_alpha(p, 0.2) for p in tracks]
    rng = np.random.default_rng(1)
    n = 120
    o = np.column_stack([rng.uniform(-80, -10, n), rng.uniform(-4, 4, n), rng.uniform(0.5, 3.5, n)])
    d = rng.normal([1.0, 0.0, 0.0], [0.3, 0.4, 0.05], (n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    t0, t1 = wedge_interval(tracks, BodyRays.of(o, d), 0.0, np.full(n, 60.0))
    inside = t1 > t0
    o, d, t0, t1 = o[inside], d[inside], t0[inside], t1[inside]
    body = BodyRays.of(o, d)
    tau = segment_depth(tracks, body, split_uniform_in_sigma(tracks[0], body, t0, t1, 3)).sum(axis=1)
    # the test's own integral over the whole beam (0 to 60 m): also checks the wedge crossing
    expected = np.array(
        [
            sum(quad(lambda t, a=a, i=i: a(o[i] + t * d[i]), 0.0, 60.0, limit=400)[0] for a in alphas)
            for i in range(len(o))
        ]
    )
    seen = expected > 0.005
    assert seen.sum() > 50
    rel = np.abs(tau[seen] - expected[seen]) / expected[seen]
    assert np.median(rel) < 0.025 and np.percentile(rel, 95) < 0.09 and rel.max() < 0.3
    assert np.abs(np.exp(-2 * tau) - np.exp(-2 * expected)).max() < 0.02
