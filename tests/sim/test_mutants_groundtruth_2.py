"""sim.groundtruth.object_motion on both paths (compiled and numpy reference) against closed forms
(docs/testing.md, mutation testing).

Every body here moves with a closed-form pose: a yawing car on a circle, a body pitching at a constant
rate a about its centre (world_R_body = Ry(a t)) while it translates at u, once declaring its spin
(0, a, 0) and once not (its displacement still follows its poses), and a planar pose whose declared
angular velocity has x and y components. A material point p captured at t moves to
c(t + dt) + R(t + dt) R(t)^T (p - c(t)); its velocity is v_c + omega x (p - c(t)).
"""

import math
from dataclasses import dataclass

import numpy as np
import pytest

import sim.groundtruth as groundtruth
from sim.groundtruth import _ranks, _rows_by_object, lidar_truth, object_motion
from sim.motion import BodyMotion, PosesAt, RigidMotion
from sim.scene import SceneObject
from tests.sim.scenes import box_asset, plane_asset, scene_of

V, W, DT = 8.0, 0.5, 0.1
C0 = np.array([20.0, -4.0, 0.0])
A = 0.3  # pitch rate, rad/s
U = np.array([2.0, -1.0, 0.5])  # translation of the pitching bodies, m/s
P0 = np.array([-5.0, 6.0, 1.0])
SPIN = np.array([1.0, 1.0, 0.0])  # the declared angular velocity of the planar-pose body, rad/s


def _rz(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


def _ry(a: float) -> np.ndarray:
    return np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]])


@dataclass(frozen=True)
class _Translating(BodyMotion):
    """Heading 0, centre P0 + U t; no spin declared (the default angular velocity)."""

    @property
    def is_static(self) -> bool:
        return False

    @property
    def max_yaw_rate_radps(self) -> float:
        return 0.0

    def heading_rad(self, t_s):
        return np.zeros_like(np.asarray(t_s, float))

    def center_m(self, t_s):
        return P0 + np.outer(np.atleast_1d(t_s), U)

    def velocity_mps(self, t_s):
        return np.tile(U, (len(np.atleast_1d(t_s)), 1))

    def yaw_rate_at(self, t_s):
        return np.zeros_like(np.asarray(t_s, float))


@dataclass(frozen=True)
class _Pitching(_Translating):
    """world_R_body = Ry(A t) about the moving centre; its angular velocity is left undeclared."""

    def poses_at(self, times_s):
        planar = super().poses_at(times_s)
        rotation = np.stack([_ry(A * t) for t in np.atleast_1d(times_s)])
        return PosesAt(planar.cos, planar.sin, planar.centre, rotation)


@dataclass(frozen=True)
class _PitchingSpin(_Pitching):
    def angular_velocity_radps(self, t_s):
        return np.tile([0.0, A, 0.0], (len(np.atleast_1d(t_s)), 1))


@dataclass(frozen=True)
class _PlanarPoseSpin(_Translating):
    def angular_velocity_radps(self, t_s):
        return np.tile(SPIN, (len(np.atleast_1d(t_s)), 1))


@dataclass(frozen=True)
class _DeclaredStill(_Translating):
    """Its own angular_velocity_radps, zero: planar, it goes through the compiled pass all the same."""

    def angular_velocity_radps(self, t_s):
        return np.zeros((len(np.atleast_1d(t_s)), 3))


def _circle_centre(t: float) -> np.ndarray:
    return C0 + (V / W) * np.array([math.sin(W * t), 1.0 - math.cos(W * t), 0.0])


def _expected(kind: int, p: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(velocity, displacement) of point p captured at t on body `kind` (its object index)."""
    if kind == 0:  # the yawing car
        r = p - _circle_centre(t)
        v_c = np.array([V * math.cos(W * t), V * math.sin(W * t), 0.0])
        later = _circle_centre(t + DT) + _rz(W * DT) @ r
        return v_c + np.cross([0.0, 0.0, W], r), later - p
    r = p - (P0 + U * t)
    rotate = _ry(A * DT) if kind in (1, 2) else np.eye(3)
    later = P0 + U * (t + DT) + rotate @ r
    omega = {1: np.zeros(3), 2: np.array([0.0, A, 0.0]), 3: SPIN, 4: np.zeros(3)}[kind]
    return U + np.cross(omega, r), later - p


@pytest.mark.parametrize("compiled", [True, False])
def test_object_motion_of_planar_tilted_and_spinning_bodies(compiled, monkeypatch):
    monkeypatch.setattr(groundtruth, "USE_COMPILED", compiled)
    scene = scene_of(
        SceneObject(box_asset(), RigidMotion(tuple(C0), 0.0, (V, 0.0, 0.0), W), 3),
        SceneObject(box_asset(), _Pitching(), 4),
        SceneObject(box_asset(), _PitchingSpin(), 5),
        SceneObject(box_asset(), _PlanarPoseSpin(), 6),
        SceneObject(box_asset(), _DeclaredStill(), 7),
        SceneObject(box_asset()),  # static
    )
    # interleaved objects, shared and distinct capture times, clutter (-1) and a static object (5)
    object_index = np.array([2, 0, 1, -1, 3, 4, 0, 2, 1, 5, 3, 0, 4, 1, 2], np.int32)
    t = np.array([0.03, 0.0, 0.01, 0.02, 0.05, 0.02, 0.04, 0.03, 0.06, 0.01, 0.02, 0.04, 0.07, 0.01, 0.08])
    rng = np.random.default_rng(3)
    world = rng.uniform(-3.0, 3.0, (len(t), 3))
    world[object_index == 0] += C0
    velocity, displacement = object_motion(scene, object_index, world, t, DT)

    expect_v, expect_d = np.zeros_like(world), np.zeros_like(world)
    for i, k in enumerate(object_index):
        if 0 <= k <= 4:
            expect_v[i], expect_d[i] = _expected(int(k), world[i], float(t[i]))
    np.testing.assert_allclose(velocity, expect_v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(displacement, expect_d, rtol=0, atol=1e-12)


def test_rows_by_object_lists_each_moving_objects_rows_ascending():
    rng = np.random.default_rng(0)
    object_index = rng.integers(-1, 4, 500).astype(np.int32)
    is_static = np.array([False, True, False, False])
    got = _rows_by_object(object_index, is_static)
    assert [k for k, _ in got] == [0, 2, 3]
    for k, rows in got:
        np.testing.assert_array_equal(rows, np.flatnonzero(object_index == k))
    assert _rows_by_object(np.array([-1, 1], np.int32), is_static) == []


def test_ranks_counts_within_each_run_and_of_no_runs():
    np.testing.assert_array_equal(_ranks(np.array([3, 1, 2])), [0, 1, 2, 0, 0, 1])
    assert _ranks(np.zeros(0, np.int64)).shape == (0,)


@pytest.mark.parametrize("compiled", [True, False])
def test_truth_of_a_moving_object_0_and_of_clutter_in_a_one_object_scene(compiled, monkeypatch):
    """Object index 0 is a moving car (ego at rest, identity poses: the flow is the displacement)."""
    monkeypatch.setattr(groundtruth, "USE_COMPILED", compiled)
    scene = scene_of(SceneObject(box_asset(), RigidMotion(tuple(C0), 0.0, (V, 0.0, 0.0), W), 3))
    t = np.array([0.02, 0.05, 0.0])
    world = np.array([np.add(C0, [1.0, 0.5, 0.3]), np.add(C0, [-1.5, 0.2, 1.0]), [5.0, 5.0, 0.0]])
    object_index = np.array([0, 0, -1], np.int32)
    clutter = np.array([0, 0, 1], np.uint8)
    truth = lidar_truth(scene, object_index, world, t, world, np.eye(4), np.eye(4), DT, clutter, True)
    expect_v, expect_d = np.zeros((3, 3)), np.zeros((3, 3))
    for i in (0, 1):
        expect_v[i], expect_d[i] = _expected(0, world[i], float(t[i]))
    np.testing.assert_allclose(truth.flow_m, expect_d, rtol=0, atol=1e-5)  # float32 storage
    assert truth.velocity_mps is not None
    np.testing.assert_allclose(truth.velocity_mps, expect_v, rtol=0, atol=1e-5)
    np.testing.assert_array_equal(truth.instance_id, [3, 3, 0])
    np.testing.assert_array_equal(truth.flow_is_valid, [True, True, True])
    ground_only = scene_of(SceneObject(plane_asset()))
    truth = lidar_truth(
        ground_only,
        np.array([0, -1], np.int32),
        world[:2],
        t[:2],
        world[:2],
        np.eye(4),
        np.eye(4),
        DT,
        np.array([0, 1], np.uint8),
        False,
    )
    np.testing.assert_array_equal(truth.is_ground, [True, False])
    np.testing.assert_array_equal(truth.flow_m, np.zeros((2, 3)))
