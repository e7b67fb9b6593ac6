"""The draws of the spray droplets: one Poisson count per hard-target beam over several vehicles' plumes
has the mean and the variance of the plumes' own integrals; echo cells left undrawn reach the detection
floor with probability below the documented 1e-9, and the depth bound that leaves them unprobed is one;
the table normal CDF against scipy's."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import ndtr
from scipy.stats import poisson

from sim.lidar import LidarRays
from sim.motion import RigidMotion
from sim.rig import minimal_rig
from sim.scene import SceneObject
from sim.weather import Weather
from sim.weather.spray import (
    ECHO_DENSITY_CAP,
    ECHO_SKIP_PROBABILITY,
    BodyRays,
    _echo_cap,
    _echo_drawn,
    floor_depth_of,
    normal_cdf,
    plume_returns,
    segment_depth,
    track_plumes,
    wedge_interval,
)
from sim.weather.surface import WATER_SPRAY, SurfaceModel
from tests.sim.scenes import box_asset, plane_asset, scene_of

SPEC = minimal_rig().lidars[0].spec
TRUCK = 25  # AV2 TRUCK


def two_trucks():
    """Trucks at 25 m/s side by side 8 m apart (rears at x = -6 and 4), so a beam across both plumes
    meets them at different ranges (droplets of different Q f)."""
    objects = [SceneObject(plane_asset(), None, 0)]
    for k, (x, y) in enumerate([(0.0, 0.0), (10.0, 8.0)]):
        body = box_asset(lwh=(12.0, 2.5, 4.0), centre=(0.0, 0.0, 2.0), category=TRUCK)
        motion = RigidMotion(position_m=(x, y, 0.0), velocity_body_mps=(25.0, 0.0, 0.0))
        objects.append(SceneObject(body, motion, k + 1))
    return scene_of(*objects)


def documented_alpha(plume, offset, diameter_mm: float):
    """The test's own alpha (1/m) of one track at a world point, its vehicle at offset (no heading), as
    docs/weather.md writes the plume."""

    def alpha(p):
        x, y, z = p[0] - offset[0], p[1] - offset[1], p[2]
        age = (plume.rear_x_m - x) / plume.speed_mps
        lifetime = plume.height_m / plume.species.fall_speed_mps
        if age < 0 or age > lifetime or not 0 <= z <= plume.height_m * (1 - age / lifetime):
            return 0.0
        sy = math.sqrt(plume.sigma0_m**2 + 2 * plume.diffusivity_m2_s * age)
        c = plume.mass_per_m_kg / plume.height_m * math.exp(-0.5 * ((y - plume.track_y_m) / sy) ** 2)
        return c / (math.sqrt(2 * math.pi) * sy) * 3.0 / (1000.0 * diameter_mm * 1e-3)

    return alpha


def test_one_count_per_beam_over_two_plumes_has_their_integrated_mean_and_variance():
    # 1 mm droplets: a few hundred per beam, so the count's spread is measurable; beams straight across
    # both plumes (30 m behind the first rear, 1 m up) from 20 m aside, the target 50 m away
    big = dataclasses.replace(WATER_SPRAY, diameter_mm=1.0, fall_speed_mps=0.72)
    surface = dataclasses.replace(SurfaceModel(), spray=big, spray_fraction=0.05)
    w = Weather(water_film_mm=1.0, spray=True, surface=surface)
    scene = two_trucks()
    tracks = track_plumes(scene, w, 0.0)
    assert len({i for i, _ in tracks}) == 2
    n = 4000
    origin, direction = np.array([-36.0, -20.0, 1.0]), np.array([0.0, 1.0, 0.0])
    rays = LidarRays(np.tile(origin, (n, 1)), np.tile(direction, (n, 1)), np.zeros(n), np.zeros(n, np.int16))
    out = plume_returns(SPEC, w, tracks, scene, rays, np.full(n, 50.0), 0.0, np.random.default_rng(7))
    tau = np.bincount(out.ray, weights=out.optical_depth, minlength=n)
    offsets = {1: (0.0, 0.0), 2: (10.0, 8.0)}
    alphas = [documented_alpha(p, offsets[i], 1.0) for i, p in tracks]

    def q(t):  # Q f of a 1 mm droplet at range t (the beam's diameter there)
        return 2.0 * min((1e-3 / (SPEC.aperture_m + t * SPEC.beam_divergence_mrad * 1e-3)) ** 2, 1.0)

    def integral(f):
        return sum(quad(lambda t, a=a: f(t) * a(origin + t * direction), 0, 50, limit=400)[0] for a in alphas)

    mean, variance = integral(lambda t: 1.0), integral(q)
    assert mean > 0.05 and variance > 0
    # beams across the tracks: the cells' depths are exact, their Q f taken at the cells' middles
    assert abs(tau.mean() - mean) < 4 * math.sqrt(variance / n) + 1e-4 * mean
    spread = 4 * math.sqrt(2.0 / (n - 1))  # 4 sigma of a sample variance (normal limit)
    assert abs(tau.var(ddof=1) / variance - 1.0) < spread + 0.05
    # the plumes' droplets do differ in size: a single Q f for the whole beam would miss the variance
    for r in (14.0, 40.0):
        assert abs(q(r) * mean / variance - 1.0) > spread + 0.05


def test_undrawn_echo_cells_reach_the_floor_with_probability_below_the_documented_bound():
    rng = np.random.default_rng(3)
    m = 20000
    q = 10.0 ** rng.uniform(-6.0, -3.0, m)  # Q f of a droplet
    lam = 10.0 ** rng.uniform(-3.0, 6.0, m)  # expected droplet count of the echo cell
    entry = rng.uniform(0.9, 15.0, m)
    floor = floor_depth_of(SPEC, Weather().model, WATER_SPRAY)  # the echo's depth floor per t0^2
    drawn = _echo_drawn(lam * q, q, entry, floor)
    need = floor * entry**2 / q  # droplets whose echo would reach the floor
    reach = poisson.sf(np.ceil(need) - 1, lam)  # P(N >= need), scipy's own Poisson tail
    skipped = ~drawn
    assert 0.2 < skipped.mean() < 0.8
    assert np.all(reach[skipped] <= ECHO_SKIP_PROBABILITY)
    assert np.all(drawn[reach > 1e-6])  # a cell with a real chance of an echo is always drawn
    assert not _echo_drawn(np.zeros(1), np.ones(1), np.ones(1), floor)[0]  # nothing there, nothing drawn


@pytest.mark.parametrize("du", [0.0, 1e-6, 1e-3, 0.1, 1.0])
def test_table_normal_cdf_and_its_differences_against_scipy(du):
    u = np.linspace(-9.0, 9.0, 20001)
    assert np.max(np.abs(normal_cdf(u) - ndtr(u))) < 1e-10
    if du > 0:  # the mean phi of a cell (Phi(u + du) - Phi(u)) / du keeps its precision
        tail = np.where(u > 0, -u, u)  # the side where both ends are on one tail (no cancellation in ndtr)
        exact = np.abs(ndtr(tail + du) - ndtr(tail)) / du
        model = np.abs(normal_cdf(tail + du) - normal_cdf(tail)) / du
        ok = exact > 1e-12
        assert np.max(np.abs(model[ok] - exact[ok]) / exact[ok]) < 2e-4
        assert np.max(np.abs(model - exact)) < 1e-6


def test_echo_cell_depth_bound_is_never_below_the_cells_depth():
    # the bound that lets an echo cell go unprobed: random beams from in and around a truck's plume
    w = Weather(water_film_mm=2.0, spray=True)
    scene = two_trucks()
    plume = [p for i, p in track_plumes(scene, w, 0.0) if i == 1]
    rng = np.random.default_rng(4)
    n = 5000
    o = np.column_stack([rng.uniform(-60, -6, n), rng.uniform(-6, 6, n), rng.uniform(0.2, 3.8, n)])
    d = rng.normal(0.0, 1.0, (n, 3))
    d[: n // 10, 1] = 0.0  # along the tracks
    d /= np.linalg.norm(d, axis=1)[:, None]
    body = BodyRays.of(o, d)
    t0, t1 = wedge_interval(plume, body, 0.9, np.full(n, 60.0))
    rows = np.flatnonzero(t1 > t0)
    end = np.minimum(t1[rows], t0[rows] + w.model.pulse_length_m)
    on = body.take(rows)
    depth = segment_depth(plume, on, np.column_stack([t0[rows], end]))[:, 0]
    with np.errstate(divide="ignore"):
        lateral = np.minimum(ECHO_DENSITY_CAP / plume[0].sigma0_m * (end - t0[rows]), 1.0 / np.abs(on.dy))
    cap = _echo_cap(plume) * lateral
    assert len(rows) > 2000 and (depth > 0).mean() > 0.5
    assert np.all(cap >= depth)
    assert np.max(depth / cap) > 0.3  # a bound that is not vacuous
