"""Ego twist from the pose change and sensor velocities, against an analytic moving ego."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from dogflow.errors import InputError
from dogflow.kinematics import ego_twist, se3_log, sensor_velocities


def _hat(v, w):
    m = np.zeros((4, 4))
    m[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    m[:3, 3] = v
    return m


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=6, max_size=6))
def test_se3_log_inverts_exp(x):
    v, w = np.array(x[:3]), np.array(x[3:]) * 0.5
    u, r = se3_log(expm(_hat(v, w)))
    np.testing.assert_allclose(r, w, atol=1e-9)
    np.testing.assert_allclose(u, v, atol=1e-8)


def test_turning_truck_sensor_velocity_matches_finite_difference():
    """A truck at 15 m/s with 0.3 rad/s yaw rate: a radar at (7, 2, 1) moves with v + ω × r."""
    v, w, dt = np.array([15.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.3]), 0.1
    pose0 = np.eye(4)
    pose1 = pose0 @ expm(_hat(v, w) * dt)
    ego_motion = np.linalg.inv(pose1) @ pose0
    r = np.array([[7.0, 2.0, 1.0], [-1.0, -1.2, 0.8]])
    got = sensor_velocities(ego_motion, dt, r, "rigid")
    # independent: differentiate the sensor's world position numerically at t = 0, in ego axes at t = 0
    h = 1e-6
    p_h = (expm(_hat(v, w) * h) @ np.c_[r, np.ones(2)].T).T[:, :3]
    np.testing.assert_allclose(got, (p_h - r) / h, atol=1e-4)
    np.testing.assert_allclose(got[0], [15.0 - 0.3 * 2.0, 0.3 * 7.0, 0.0], atol=1e-9)
    # the paper's formula ignores ω × r; the released variant uses the chord of the pose change
    np.testing.assert_allclose(sensor_velocities(ego_motion, dt, r, "ego_velocity"), [v, v], atol=1e-9)
    chord = sensor_velocities(ego_motion, dt, r, "translation")[0]
    assert abs(np.linalg.norm(chord) - 15.0) < 0.01 and chord[1] > 0.1  # rotated by half the yaw change
    _, twist_w = ego_twist(ego_motion, dt)
    np.testing.assert_allclose(twist_w, w, atol=1e-12)


def test_non_positive_dt_is_input_error():
    with pytest.raises(InputError):
        ego_twist(np.eye(4), 0.0)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=6, max_size=6), st.floats(-1.0, 1.0))
def test_motion_over_a_fraction_of_the_pair_is_the_twist_scaled(x, fraction):
    from dogflow.kinematics import ego_motion_over, se3_exp

    v, w, dt = np.array(x[:3]), np.array(x[3:]) * 0.5, 0.1
    np.testing.assert_allclose(se3_exp(v, w), expm(_hat(v, w)), atol=1e-9)
    ego_motion = np.linalg.inv(expm(_hat(v, w) * dt))
    np.testing.assert_allclose(ego_motion_over(ego_motion, dt, dt), ego_motion, atol=1e-9)
    expected = np.linalg.inv(expm(_hat(v, w) * dt * fraction))
    np.testing.assert_allclose(ego_motion_over(ego_motion, dt, dt * fraction), expected, atol=1e-9)
