"""sim.groundtruth.lidar_truth on hand-placed points, no simulation (docs/testing.md).

The expectation is written out from the scene's own geometry: a yawing actor on a circle of radius v / w
has centre c(t) = c0 + (v / w) (sin w t, 1 - cos w t) and heading w t; a material point p captured at t is
carried to c(t + dt) + Rz(w dt) (p - c(t)); its velocity is v_c(t) + w e_z x (p - c(t)); both are rotated
into the ego axes (R_next^T for the flow, R_t^T for the velocity) and the flow adds the ego-motion flow
E p - p with E = next_pose^-1 pose.
"""

import math

import numpy as np
import pytest

import sim.groundtruth as groundtruth
from sim.groundtruth import lidar_truth
from sim.motion import RigidMotion
from sim.scene import SceneObject
from tests.sim.scenes import box_asset, plane_asset, scene_of

V, W, DT = 8.0, 0.5, 0.1
C0 = np.array([20.0, -4.0, 0.0])


@pytest.fixture(autouse=True, params=[True, False], ids=["compiled", "numpy"])
def _both_paths(request, monkeypatch):
    """Every oracle here holds on the compiled truth pass and on the numpy reference."""
    monkeypatch.setattr(groundtruth, "USE_COMPILED", request.param)


def _rz(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


def _pose(yaw: float, x: float, y: float) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = _rz(yaw)
    out[:3, 3] = [x, y, 0.0]
    return out


def _centre(t: float) -> np.ndarray:
    return C0 + (V / W) * np.array([math.sin(W * t), 1.0 - math.cos(W * t), 0.0])


def _scene():
    car = SceneObject(box_asset(), RigidMotion(tuple(C0), 0.0, (V, 0.0, 0.0), W), 3)
    ego_part = SceneObject(
        box_asset(category=20), RigidMotion((0.0, 0.0, 0.0), 0.0, (10.0, 0.0, 0.0)), 0, True
    )
    return scene_of(SceneObject(plane_asset()), SceneObject(box_asset(category=0)), car, ego_part)


def test_truth_of_ground_static_actor_ego_body_and_clutter_points():
    scene = _scene()
    pose, next_pose = _pose(0.2, 1.0, 2.0), _pose(0.25, 2.0, 2.5)
    # world positions at capture: ground, static box, two car points at different times, ego body, clutter
    t = np.array([0.0, 0.01, 0.02, 0.07, 0.03, 0.05])
    world = np.array(
        [
            [5.0, 1.0, 0.0],
            [9.0, -2.0, 1.0],
            np.add(_centre(0.02), [1.5, 0.5, 1.0]),
            np.add(_centre(0.07), [-2.0, 1.0, 0.4]),
            [3.0, 0.0, 1.0],
            [7.0, 7.0, 0.5],
        ]
    )
    stored = (world - pose[:3, 3]) @ pose[:3, :3]  # noise-free stored coordinates in the ego frame at t
    object_index = np.array([0, 1, 2, 2, 3, -1], np.int32)
    clutter = np.array([0, 0, 0, 0, 0, 2], np.uint8)
    truth = lidar_truth(scene, object_index, world, t, stored, pose, next_pose, DT, clutter, False)

    ego_flow = stored @ (np.linalg.inv(next_pose) @ pose)[:3, :3].T + (np.linalg.inv(next_pose) @ pose)[:3, 3]
    ego_flow -= stored
    expect_flow = ego_flow.copy()
    expect_vel = np.zeros((6, 3))
    for i in (2, 3):
        c = _centre(t[i])
        r = world[i] - c
        later = _centre(t[i] + DT) + _rz(W * DT) @ r
        expect_flow[i] += next_pose[:3, :3].T @ (later - world[i])
        v_c = np.array([V * math.cos(W * t[i]), V * math.sin(W * t[i]), 0.0])
        expect_vel[i] = pose[:3, :3].T @ (v_c + np.array([-W * r[1], W * r[0], 0.0]))
    # the ego-body part translates at 10 m/s along world x (no yaw): it moves 1 m in dt
    expect_flow[4] += next_pose[:3, :3].T @ [10.0 * DT, 0.0, 0.0]
    expect_vel[4] = pose[:3, :3].T @ [10.0, 0.0, 0.0]
    np.testing.assert_allclose(truth.flow_m, expect_flow, rtol=0, atol=2e-5)  # float32 storage
    np.testing.assert_allclose(truth.velocity_mps, expect_vel, rtol=0, atol=2e-5)
    assert truth.flow_m.dtype == truth.velocity_mps.dtype == np.float32
    assert truth.flow_is_valid.tolist() == [True, True, True, True, False, False]
    assert truth.category.tolist() == [0, 0, 19, 19, 0, 0] and truth.category.dtype == np.uint8
    assert truth.instance_id.tolist() == [0, 0, 3, 3, 0, 0] and truth.instance_id.dtype == np.int32
    assert truth.is_ground.tolist() == [True, False, False, False, False, False]
    assert truth.ego_body.tolist() == [False, False, False, False, True, False]
    assert truth.clutter_kind.tolist() == clutter.tolist() and truth.clutter_kind.dtype == np.uint8
    # clutter counts as static background when the config says so; the ego body never does
    valid = lidar_truth(scene, object_index, world, t, stored, pose, next_pose, DT, clutter, True)
    assert valid.flow_is_valid.tolist() == [True, True, True, True, False, True]
