"""Lidar model oracles: sweep geometry, detection physics, intensity calibration, noise, motion distortion."""

import dataclasses

import numpy as np
import pytest

from sim.lidar import REFERENCE_REFLECTIVITY, Timing, detect, hard_target_returns, sweep_rays
from sim.motion import RigidMotion
from sim.raycast.base import RayHits
from sim.rig import MountedLidar, Rig, long_range_64, minimal_rig, mount
from sim.scene import SceneObject
from sim.simulate import SimConfig, Simulator
from tests.sim.scenes import box_asset, scene_of

SPEC = long_range_64("L")


def synthetic_hits(range_m: float, cos_inc: float, n: int) -> RayHits:
    return RayHits(
        np.full(n, range_m),
        np.zeros(n, np.int32),
        np.zeros(n, np.int32),
        np.tile([0, 0, 1.0], (n, 1)),
        np.full(n, cos_inc),
    )


def detection_rate(spec, reflectivity: float, range_m: float, cos_inc: float = 1.0, n: int = 40_000) -> float:
    returns = hard_target_returns(spec, synthetic_hits(range_m, cos_inc, n), np.full(n, reflectivity))
    return float(detect(spec, returns, np.random.default_rng(0)).detected.mean())


def test_sweep_geometry_and_per_ray_times():
    lidar = minimal_rig().lidars[0]
    rays = sweep_rays(lidar, RigidMotion(), 1.0, Timing.RAW)
    spec = lidar.spec
    assert len(rays) == spec.rays_per_sweep
    np.testing.assert_allclose(np.linalg.norm(rays.directions, axis=1), 1.0)
    elevation = np.rad2deg(np.arcsin(rays.directions[:, 2]))
    np.testing.assert_allclose(elevation[: len(spec.elevations_deg)], spec.elevations_deg, atol=1e-9)
    column_times = rays.times_s[:: len(spec.elevations_deg)]
    expected = (
        1.0 + spec.sweep_offset_s + np.arange(spec.azimuth_columns) * spec.sweep_s / spec.azimuth_columns
    )
    np.testing.assert_allclose(column_times, expected)
    instant = sweep_rays(lidar, RigidMotion(), 1.0, Timing.INSTANT)
    assert np.all(instant.times_s == 1.0)


def test_rays_follow_the_moving_ego():
    lidar = MountedLidar(SPEC, mount(2.0, 0.0, 3.0))
    ego = RigidMotion((0, 0, 0), 0.0, (20.0, 0, 0))
    rays = sweep_rays(lidar, ego, 0.0, Timing.RAW)
    np.testing.assert_allclose(rays.origins_m[:, 0], 2.0 + 20.0 * rays.times_s, atol=1e-9)


def test_fov_limits_emitted_columns():
    spec = dataclasses.replace(SPEC, azimuth_fov_deg=(-45.0, 45.0))
    rays = sweep_rays(MountedLidar(spec, np.eye(4)), RigidMotion(), 0.0, Timing.INSTANT)
    azimuth = np.rad2deg(np.arctan2(rays.directions[:, 1], rays.directions[:, 0]))
    assert azimuth.min() >= -45.0 and azimuth.max() <= 45.0
    assert len(rays) == pytest.approx(SPEC.rays_per_sweep / 4, rel=0.01)


def test_a_10_percent_target_at_the_datasheet_range_is_detected_half_the_time():
    spec = dataclasses.replace(SPEC, dropout_probability=0.0)
    assert detection_rate(spec, REFERENCE_REFLECTIVITY, spec.range_at_10pct_m) == pytest.approx(0.5, abs=0.01)


@pytest.mark.parametrize("reflectivity", [0.025, 0.4])
def test_max_range_scales_with_the_square_root_of_reflectivity(reflectivity):
    """P ~ rho / R^2: a target of reflectivity rho is at 50 % detection at R10 sqrt(rho / 0.1)."""
    spec = dataclasses.replace(SPEC, dropout_probability=0.0, max_range_m=1000.0)
    r50 = spec.range_at_10pct_m * np.sqrt(reflectivity / REFERENCE_REFLECTIVITY)
    assert detection_rate(spec, reflectivity, r50) == pytest.approx(0.5, abs=0.01)
    assert detection_rate(spec, reflectivity, 0.8 * r50) > 0.95  # margin +1.9 dB: Phi(1.9) = 0.97
    assert detection_rate(spec, reflectivity, 1.25 * r50) < 0.05


def test_incidence_counts_like_reflectivity():
    spec = dataclasses.replace(SPEC, dropout_probability=0.0)
    r = 100.0
    assert detection_rate(spec, 0.2, r, cos_inc=0.5) == pytest.approx(detection_rate(spec, 0.1, r), abs=0.01)


def test_random_dropouts_happen_at_the_configured_rate():
    spec = dataclasses.replace(SPEC, dropout_probability=0.05)
    assert detection_rate(spec, 0.5, 10.0) == pytest.approx(0.95, abs=0.005)


def test_intensity_is_calibrated_reflectivity_times_incidence():
    n = 50_000
    spec = dataclasses.replace(SPEC, dropout_probability=0.0)
    for rho, cos_inc in [(0.3, 0.8), (0.1, 0.5), (0.6, 1.0)]:
        returns = hard_target_returns(spec, synthetic_hits(30.0, cos_inc, n), np.full(n, rho))
        det = detect(spec, returns, np.random.default_rng(1))
        assert det.intensity.mean() == pytest.approx(rho * cos_inc, rel=0.01)
        np.testing.assert_allclose(det.intensity * 255, np.round(det.intensity * 255), atol=1e-4)
    # hard targets of common materials lie above DoGFlow's 0.008 intensity threshold
    returns = hard_target_returns(spec, synthetic_hits(30.0, 0.3, n), np.full(n, 0.06))
    assert (detect(spec, returns, np.random.default_rng(2)).intensity >= 0.008).mean() > 0.99


def test_range_noise_grows_as_snr_falls():
    n = 40_000
    spec = dataclasses.replace(SPEC, dropout_probability=0.0)
    for range_m in (20.0, 150.0):
        returns = hard_target_returns(spec, synthetic_hits(range_m, 1.0, n), np.full(n, 0.3))
        det = detect(spec, returns, np.random.default_rng(3))
        ratio = returns.power_ratio[0]
        sigma = np.sqrt(spec.range_noise_m**2 + spec.range_noise_threshold_m**2 / ratio)
        assert np.std(det.range_m - range_m) == pytest.approx(sigma, rel=0.03)


def box_rig() -> Rig:
    spec = dataclasses.replace(
        SPEC,
        elevations_deg=(0.0,),
        azimuth_columns=3600,
        dropout_probability=0.0,
        range_noise_m=0.0,
        range_noise_threshold_m=0.0,
    )
    return Rig("one", (MountedLidar(spec, mount(0, 0, 0.75)),))


def test_motion_distortion_of_a_fast_crossing_actor_matches_the_analytic_smear():
    """Scan turns counter-clockwise; a 10 m box beside the sensor moves +x at 30 m/s. The scan meets the front
    edge first, the rear edge later: the stored cloud is L - v (t_last - t_first) long; undistorted, L."""
    v, length = 30.0, 10.0
    scene = scene_of(
        SceneObject(box_asset((length, 2.0, 1.5)), RigidMotion((2.0, 6.0, 0.0), 0.0, (v, 0, 0)), 1)
    )
    extents = {}
    for timing in (Timing.RAW, Timing.INSTANT):
        frame = Simulator(scene, box_rig(), seed=0, config=SimConfig(timing=timing)).frame(0)
        on_face = frame.truth.instance_id == 1
        x = frame.lidar.points_m[on_face, 0]
        dt = frame.lidar.time_offset_s[on_face].astype(np.float64)
        extents[timing] = (x.max() - x.min(), dt.max() - dt.min())
    # one column step on the face at the box edges (45 deg off its normal, 5 m away): the extent resolution
    spacing = 5.0 * (2 * np.pi / 3600) / np.sin(np.deg2rad(45.0)) ** 2
    raw_extent, raw_span = extents[Timing.RAW]
    assert raw_extent == pytest.approx(length - v * raw_span, abs=2 * spacing)
    assert extents[Timing.INSTANT][0] == pytest.approx(length, abs=2 * spacing)
    assert v * raw_span > 10 * spacing  # the smear is far larger than the resolution


def test_same_seed_same_frame_and_other_seed_other_noise():
    scene = scene_of(SceneObject(box_asset(), RigidMotion((15.0, 0, 0), 0.0, (5.0, 0, 0)), 1))
    rig = minimal_rig().with_lidar_columns(0.25)
    a = Simulator(scene, rig, seed=4).frame(2)
    b = Simulator(scene, rig, seed=4).frame(2)
    c = Simulator(scene, rig, seed=5).frame(2)
    np.testing.assert_array_equal(a.lidar.points_m, b.lidar.points_m)
    np.testing.assert_array_equal(a.truth.flow_m, b.truth.flow_m)
    assert not np.array_equal(
        a.lidar.points_m[: min(len(a.lidar), len(c.lidar))], c.lidar.points_m[: len(a.lidar)]
    )
