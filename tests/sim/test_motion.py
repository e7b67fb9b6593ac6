"""Analytic rigid motion against independent numerical integration and differentiation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.motion import RigidMotion


def integrate_velocity(m: RigidMotion, t_end: float, steps: int = 200_001) -> np.ndarray:
    """Trapezoidal integral of the world velocity from 0 to t_end (independent of the closed form)."""
    t = np.linspace(0.0, t_end, steps)
    v = m.velocity_mps(t)
    return m.center_m(np.array([0.0]))[0] + np.trapezoid(v, t, axis=0)


@pytest.mark.parametrize("yaw_rate", [0.0, 1e-5, 0.004, 0.3, 1.5])
@pytest.mark.parametrize("accel", [0.0, 1.2, -2.0])
def test_position_is_the_integral_of_velocity(yaw_rate: float, accel: float) -> None:
    m = RigidMotion((3.0, -2.0, 0.2), 0.4, (12.0, 0.5, 0.1), yaw_rate, accel)
    for t_end in (0.05, 1.0, 4.0):
        np.testing.assert_allclose(m.center_m(np.array([t_end]))[0], integrate_velocity(m, t_end), atol=1e-7)


def test_velocity_is_the_derivative_of_position() -> None:
    m = RigidMotion((0, 0, 0), -0.3, (20.0, -1.0, 0.0), 0.2, 0.8)
    t = np.linspace(0.0, 3.0, 13)
    h = 1e-5
    numeric = (m.center_m(t + h) - m.center_m(t - h)) / (2 * h)
    np.testing.assert_allclose(numeric, m.velocity_mps(t), atol=1e-6)


def test_circle_for_constant_speed_and_yaw_rate() -> None:
    speed, omega = 10.0, 0.5
    m = RigidMotion((0, 0, 0), 0.0, (speed, 0, 0), omega)
    radius = speed / omega
    t = np.linspace(0, 2 * np.pi / omega, 17)
    c = m.center_m(t)
    # circle centred at (0, R): x = R sin(wt), y = R (1 - cos(wt))
    np.testing.assert_allclose(c[:, 0], radius * np.sin(omega * t), atol=1e-9)
    np.testing.assert_allclose(c[:, 1], radius * (1 - np.cos(omega * t)), atol=1e-9)


def test_braking_stops_and_stays() -> None:
    m = RigidMotion((0, 0, 0), 0.0, (10.0, 0, 0), 0.0, -2.0)
    assert m.stop_time_s == pytest.approx(5.0)
    np.testing.assert_allclose(m.center_m(np.array([5.0, 9.0])), [[25.0, 0, 0], [25.0, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(m.velocity_mps(np.array([6.0])), [[0, 0, 0]])


def test_point_velocity_is_rigid_body_velocity() -> None:
    """v(p) = v_c + w x (p - c): compare with the numerical derivative of a displaced material point."""
    m = RigidMotion((5, 1, 0), 1.0, (8.0, 0.3, 0), 0.7, 0.5)
    t0 = np.array([1.3, 1.3])
    p = m.to_world(np.array([[2.0, 1.0, 0.5], [-3.0, 0.4, 1.0]]), t0)
    h = 1e-6
    numeric = (m.displace(p, t0, t0 + h) - m.displace(p, t0, t0 - h)) / (2 * h)
    np.testing.assert_allclose(m.point_velocity_mps(p, t0), numeric, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(
    yaw=st.floats(-3.1, 3.1),
    vx=st.floats(0, 40),
    vy=st.floats(-3, 3),
    omega=st.floats(-1, 1),
    accel=st.floats(-3, 3),
    t0=st.floats(0, 3),
    dt1=st.floats(0, 1),
    dt2=st.floats(0, 1),
)
def test_displacements_compose(yaw, vx, vy, omega, accel, t0, dt1, dt2) -> None:
    m = RigidMotion((1, 2, 0), yaw, (vx, vy, 0), omega, accel)
    p = np.array([[4.0, -1.0, 0.7]])
    t_a, t_b, t_c = np.array([t0]), np.array([t0 + dt1]), np.array([t0 + dt1 + dt2])
    two_steps = m.displace(m.displace(p, t_a, t_b), t_b, t_c)
    np.testing.assert_allclose(two_steps, m.displace(p, t_a, t_c), atol=1e-9)
    np.testing.assert_allclose(m.to_body(m.to_world(p, t_b), t_b), p, atol=1e-9)


def test_braking_from_standstill_stays_put():
    m = RigidMotion((1.0, 2.0, 0.0), 0.3, (0.0, 0.0, 0.0), 0.0, -2.0)
    np.testing.assert_allclose(m.center_m(np.array([0.0, 3.0])), [[1.0, 2.0, 0.0], [1.0, 2.0, 0.0]])
    np.testing.assert_allclose(m.velocity_mps(np.array([3.0])), [[0.0, 0.0, 0.0]])
