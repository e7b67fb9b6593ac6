"""Where a beam's spray echo is: at the peak of the received power along the beam (Hahner's soft-target
integral of the pulse over the plume's backscatter profile), against the test's own quadrature of the
documented plume field, for beams across and through a truck's plume at several distances; and none for
beams that pass far from the cloud."""

import dataclasses
import math

import numpy as np
import pytest

from sim.lidar import LidarRays
from sim.motion import RigidMotion
from sim.rig import minimal_rig
from sim.scene import SceneObject
from sim.weather import Weather
from sim.weather.particles import min_candidate_ratio
from sim.weather.spray import (
    SprayOnBeams,
    _sweep_compiled,
    _sweep_numpy,
    plume_returns,
    plumes_by_source,
    track_plumes,
)
from sim.weather.surface import SurfaceModel
from tests.sim.scenes import box_asset, plane_asset, scene_of

SPEC = minimal_rig().lidars[0].spec
TRUCK = 25  # AV2 TRUCK
PULSE_M = 299_792_458.0 * 20e-9  # c tau_H of the default model
DENSE = Weather(
    water_film_mm=3.0, surface=dataclasses.replace(SurfaceModel(), spray_fraction=0.05), spray=True
)


def truck_scene():
    """A 4 m truck at 25 m/s, its rear at x = -2 m (tracks at y = +-0.7 m)."""
    body = box_asset(lwh=(4.0, 2.0, 4.0), centre=(0.0, 0.0, 2.0), category=TRUCK)
    motion = RigidMotion(velocity_body_mps=(25.0, 0.0, 0.0))
    return scene_of(SceneObject(plane_asset(), None, 0), SceneObject(body, motion, 1))


def beams(origin, direction, n):
    d = np.tile(np.asarray(direction, float) / np.linalg.norm(direction), (n, 1))
    return LidarRays(np.tile(np.asarray(origin, float), (n, 1)), d, np.zeros(n), np.zeros(n, np.int16))


def sky_beams_through_the_plume(origin, direction, n):
    """The truck's plume tracks and the returns of n sky beams (no hard target) from origin along
    direction."""
    scene = truck_scene()
    tracks = track_plumes(scene, DENSE, 0.0)
    rays, limit = beams(origin, direction, n), np.full(n, np.inf)
    return tracks, plume_returns(SPEC, DENSE, tracks, scene, rays, limit, 0.0, np.random.default_rng(1))


def documented_alpha(tracks, points):
    """(N,) alpha (1/m) of the plume at body-frame points (N, 3), as docs/weather.md writes it:
    3 c / (rho_p D), c = (m' / H) N(y; y_track, sigma_y(s)) below the settling top, 0.2 mm droplets."""
    out = np.zeros(len(points))
    for _, p in tracks:
        age = (p.rear_x_m - points[:, 0]) / p.speed_mps
        lifetime = p.height_m / 0.72
        inside = (age >= 0) & (age <= lifetime) & (points[:, 2] >= 0)
        inside &= points[:, 2] <= p.height_m * (1 - age / lifetime)
        sy = np.sqrt(0.3**2 + 2 * 0.5 * np.clip(age, 0, None))
        c = p.mass_per_m_kg / p.height_m * np.exp(-0.5 * ((points[:, 1] - p.track_y_m) / sy) ** 2)
        out += np.where(inside, c / (math.sqrt(2 * math.pi) * sy) * 3.0 / (1000.0 * 0.2e-3), 0.0)
    return out


def expected_echo(tracks, origin, direction):
    """(peak P / P_threshold, its range): eta (pi / S) max_R0 integral K(R0 - r) alpha xi e^(-2 tau) / r^2 dr
    by the trapezoid rule on a 2 mm grid, K = cos^2(pi (R0 - r) / c tau_H) within c tau_H / 2."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    t = np.arange(0.0, 40.0, 0.002)
    alpha = documented_alpha(tracks, np.asarray(origin, float) + t[:, None] * d)
    tau = np.concatenate([[0.0], np.cumsum(0.5 * (alpha[1:] + alpha[:-1]) * 0.002)])
    profile = alpha * np.clip((t - 0.9) / 0.1, 0, 1) * np.exp(-2 * tau) / np.maximum(t, 0.5) ** 2
    r0 = np.arange(1.0, 30.0, 0.02)
    lag = r0[:, None] - t[None, :]
    kernel = np.where(np.abs(lag) <= PULSE_M / 2, np.cos(np.pi * lag / PULSE_M) ** 2, 0.0)
    power = np.trapezoid(kernel * profile[None, :], t, axis=1)
    threshold = 0.1 / SPEC.range_at_10pct_m**2
    power *= math.pi / 65.0 * 0.01 / threshold  # S = 65 sr, near-field coupling 0.01
    return power.max(), r0[np.argmax(power)]


@pytest.mark.parametrize(
    ("origin", "direction"),
    [
        ([-14.5, -5.0, 1.0], [0.0, 1.0, 0.0]),  # across the plume 12.5 m behind the rear (0.5 s old)
        ([-14.5, -10.0, 1.0], [0.0, 1.0, 0.0]),  # the same from 10 m beside the tracks
        ([-14.5, -13.0, 1.0], [0.0, 1.0, 0.0]),  # from 13 m: beside the wedge's 5 sigma band
        ([-4.0, -9.0, 1.5], [-1.0, 1.0, 0.0]),  # obliquely, through older, wider spray
    ],
)
def test_the_echo_of_a_beam_across_a_plume_is_at_the_peak_of_its_received_power(origin, direction):
    tracks, out = sky_beams_through_the_plume(origin, direction, n := 300)
    echoes = out.subset(out.power_ratio > 0)
    power, range_m = expected_echo(tracks, origin, direction)
    assert power > 0.3  # a cloud at the detection threshold's order, so every beam reports it
    assert len(echoes) == n and np.all(echoes.source == 1)
    # the range within a tenth of the pulse length, the power (mean over the droplet draws) within 3 %
    assert abs(np.median(echoes.range_m) - range_m) < 0.1 * PULSE_M
    assert np.mean(echoes.power_ratio) == pytest.approx(power, rel=0.03)


@pytest.mark.parametrize(
    ("origin", "direction"),
    [
        ([-14.5, -30.0, 1.0], [0.0, 1.0, 0.0]),  # across the same plume, but 30 m away: beyond any echo
        ([-60.0, -9.0, 1.0], [1.0, 0.0, 0.0]),  # along the plume inside its band, 9 m beside the tracks
        ([-14.5, -10.0, 3.9], [0.0, 1.0, 0.0]),  # across the plume above its settled top
    ],
)
def test_a_beam_far_from_the_cloud_gets_no_echo(origin, direction):
    tracks, out = sky_beams_through_the_plume(origin, direction, 300)
    assert not np.any(out.power_ratio > 0)
    # and the test's own integral agrees: below the detection floor (5 sigma of detection noise down)
    assert expected_echo(tracks, origin, direction)[0] < min_candidate_ratio(SPEC, DENSE.model)


def test_the_compiled_placement_equals_the_numpy_reference_where_the_echo_cell_is_off_the_entry():
    """Random beams in and around a truck's plume, many with a hard target, many whose echo cell is not the
    entry cell (the candidates, their bounds and skips): both sweeps give every field bit for bit, and so do
    the returns drawn from the same stream."""
    scene = truck_scene()
    tracks = track_plumes(scene, DENSE, 0.0)
    plumes, sources = plumes_by_source(tracks)
    rng = np.random.default_rng(7)
    n = 6000
    origins = np.column_stack([rng.uniform(-40, 0, n), rng.uniform(-14, 14, n), rng.uniform(0.2, 3.0, n)])
    azimuth, elevation = rng.uniform(0, 2 * np.pi, n), rng.uniform(-0.2, 0.2, n)
    directions = np.column_stack(
        [np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation), np.sin(elevation)]
    )
    rays = LidarRays(origins, directions, np.zeros(n), np.zeros(n, np.int16))
    limit = rng.uniform(2, 60, n)
    limit[rng.random(n) < 0.4] = np.inf
    found = [
        find(SPEC, DENSE, plumes, scene, sources, rays, limit) for find in (_sweep_numpy, _sweep_compiled)
    ]
    for name in SprayOnBeams.__dataclass_fields__:
        x, y = getattr(found[0], name), getattr(found[1], name)
        assert x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert (found[0].echo_front_depth > 0).sum() > 200  # echo cells behind plume in front of them
    assert found[0].hard.sum() > 1000
    drawn = [
        plume_returns(SPEC, DENSE, tracks, scene, rays, limit, 1e-4, np.random.default_rng(3), compiled)
        for compiled in (False, True)
    ]
    assert len(drawn[0].ray) > 100 and (drawn[0].power_ratio > 0).any()
    for name, value in vars(drawn[0]).items():
        np.testing.assert_array_equal(value, getattr(drawn[1], name), err_msg=name)
