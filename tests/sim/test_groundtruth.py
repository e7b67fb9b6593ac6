"""Exact ground-truth flow: translating and yawing actors, static world under a turning ego, file validity."""

import numpy as np
import pytest

from dogflow.frame import ego_motion_flow, transform_points
from dogflow.h5io import write_scene
from sim import assets
from sim.lidar import Timing
from sim.motion import RigidMotion
from sim.rig import minimal_rig
from sim.scene import SceneObject
from sim.simulate import SimConfig, Simulator
from tests.sim.scenes import box_asset, plane_asset, scene_of
from tests.validator import validate_h5

TURNING_EGO = RigidMotion((0.0, 0.0, 0.0), 0.1, (15.0, 0.0, 0.0), 0.2)
RIG = minimal_rig().with_lidar_columns(0.5)


def frame_of(scene, timing=Timing.INSTANT, k=0):
    return Simulator(scene, RIG, seed=1, config=SimConfig(timing=timing)).frame(k)


def test_static_points_flow_is_where_the_point_is_next_in_the_next_ego_frame():
    """Independent of the simulator's formula: world point -> ego frame at t + dt, minus ego frame at t."""
    scene = scene_of(SceneObject(plane_asset()), SceneObject(box_asset(), None, 0), ego=TURNING_EGO)
    f = frame_of(scene)
    dt = 0.1
    pose_t, pose_n = (TURNING_EGO.pose(np.array([t]))[0] for t in (0.0, dt))
    world = transform_points(pose_t, f.lidar.points_m)
    expected = transform_points(np.linalg.inv(pose_n), world) - f.lidar.points_m
    np.testing.assert_allclose(f.truth.flow_m, expected, atol=1e-5)
    np.testing.assert_allclose(f.truth.flow_m, ego_motion_flow(f.lidar.points_m, f.ego_motion), atol=1e-5)


def test_translating_actor_flow_is_ego_flow_plus_its_displacement():
    v = np.array([12.0, -3.0, 0.0])
    car = SceneObject(box_asset(), RigidMotion((12.0, 4.0, 0.0), 0.0, tuple(v)), 1)
    scene = scene_of(SceneObject(plane_asset()), car, ego=TURNING_EGO)
    f = frame_of(scene)
    on_car = f.truth.instance_id == 1
    assert on_car.sum() > 50
    pose_n = TURNING_EGO.pose(np.array([0.1]))[0]
    residual = f.truth.flow_m[on_car] - ego_motion_flow(f.lidar.points_m[on_car], f.ego_motion)
    np.testing.assert_allclose(residual, np.tile(pose_n[:3, :3].T @ (v * 0.1), (on_car.sum(), 1)), atol=1e-5)
    speed_in_ego_axes = TURNING_EGO.pose(np.array([0.0]))[0][:3, :3].T @ v
    np.testing.assert_allclose(
        f.truth.velocity_mps[on_car], np.tile(speed_in_ego_axes, (on_car.sum(), 1)), atol=1e-4
    )
    assert np.all(f.truth.category[on_car] == 19) and not f.truth.is_ground[on_car].any()


def test_yawing_actor_flow_is_the_analytic_arc():
    """On a circle: c(t) = c0 + (v / w) [sin(psi) - sin(psi0), cos(psi0) - cos(psi)], turning by w dt."""
    speed, omega, psi0 = 10.0, 0.8, 0.3
    c0 = np.array([15.0, -5.0, 0.0])
    car = SceneObject(box_asset(), RigidMotion(tuple(c0), psi0, (speed, 0.0, 0.0), omega), 1)
    scene = scene_of(SceneObject(plane_asset()), car)
    frames = {timing: frame_of(scene, timing, k=3) for timing in (Timing.INSTANT, Timing.DESKEWED)}
    for timing, f in frames.items():
        on_car = f.truth.instance_id == 1
        t = 0.3 + f.lidar.time_offset_s[on_car].astype(np.float64)
        p = f.lidar.points_m[on_car]  # static ego at the origin: ego frame = world frame
        world_true = p  # noise moves points along the ray; flow is defined at the true surface point
        dt = 0.1

        def centre(time):
            psi = psi0 + omega * time
            return c0 + (speed / omega) * np.column_stack(
                [np.sin(psi) - np.sin(psi0), np.cos(psi0) - np.cos(psi), np.zeros_like(psi)]
            )

        a = omega * dt
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        expected_next = centre(t + dt) + (world_true - centre(t)) @ rot.T
        # measured points carry range noise (~2 cm); the rigid rotation by w dt = 0.08 rad scales it by ~0.08
        np.testing.assert_allclose(
            f.truth.flow_m[on_car], expected_next - world_true, atol=0.01, err_msg=str(timing)
        )


def test_simulated_file_passes_the_trainer_layout_validator(tmp_path):
    scene = scene_of(
        SceneObject(assets.road(400, 30)),
        SceneObject(assets.guardrail((-200, 7), (200, 7))),
        SceneObject(assets.car(), RigidMotion((20, 3.5, 0), 0.0, (25, 0, 0)), 1),
        SceneObject(assets.pedestrian(), RigidMotion((10, -6, 0), 1.5, (1.4, 0, 0)), 2),
        ego=RigidMotion((0, 0, 0), 0.0, (18.0, 0, 0), 0.05, 0.8),
    )
    sim = Simulator(scene, RIG, seed=3, config=SimConfig(timing=Timing.RAW))
    path = write_scene(tmp_path / "scene.h5", [sim.frame(k) for k in range(3)])
    result = validate_h5(path)
    assert result.returncode == 0, result.stdout


@pytest.mark.parametrize("timing", list(Timing))
def test_background_flow_equals_ego_motion_flow_in_every_timing(timing):
    scene = scene_of(
        SceneObject(plane_asset()),
        SceneObject(box_asset(), None, 0),
        ego=RigidMotion((0, 0, 0), 0, (20, 0, 0), 0.3, 1.0),
    )
    f = frame_of(scene, timing)
    np.testing.assert_allclose(f.truth.flow_m, ego_motion_flow(f.lidar.points_m, f.ego_motion), atol=2e-5)
