"""sim.groundtruth.object_motion with cruising and accelerating bodies interleaved in object order, against
the motion's definition integrated numerically (docs/testing.md, mutation testing).

An accelerating RigidMotion is not cruising (sim.raycast.sweep.is_cruising), so it takes the per-object
planar branch while the cruising bodies before and after it take the one cruising pass: each object's slice
of the stacked poses, yaw rates and velocities must land at its own rows.
"""

import numpy as np
from scipy.integrate import quad

from sim.groundtruth import object_motion
from sim.motion import RigidMotion
from sim.scene import SceneObject
from tests.sim.scenes import box_asset, plane_asset, scene_of

DT_S = 0.1


def _heading(m: RigidMotion, t: float) -> float:
    return m.yaw_rad + m.yaw_rate_radps * t


def _origin_velocity(m: RigidMotion, t: float) -> complex:
    """The definition: body velocity (vx + a t, vy) turned by the heading psi0 + w t (x + i y)."""
    vx, vy, _ = m.velocity_body_mps
    return np.exp(1j * _heading(m, t)) * complex(vx + m.accel_mps2 * t, vy)


def _origin(m: RigidMotion, t: float) -> complex:
    """Origin (x + i y) at t: the start plus the origin velocity integrated by quadrature."""
    re = quad(lambda s: _origin_velocity(m, s).real, 0.0, t, epsabs=1e-13, epsrel=1e-13)[0]
    im = quad(lambda s: _origin_velocity(m, s).imag, 0.0, t, epsabs=1e-13, epsrel=1e-13)[0]
    return complex(m.position_m[0], m.position_m[1]) + complex(re, im)


def _expected(m: RigidMotion, p: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity v_c + w z x (p - c) and displacement over [t, t + dt] of the material point at p at t."""
    c, w = _origin(m, t), m.yaw_rate_radps
    q = complex(p[0], p[1]) - c
    v_xy = _origin_velocity(m, t) + 1j * w * q
    vz = m.velocity_body_mps[2]
    p_later = _origin(m, t + DT_S) + np.exp(1j * (_heading(m, t + DT_S) - _heading(m, t))) * q
    moved = p_later - complex(p[0], p[1])
    return np.array([v_xy.real, v_xy.imag, vz]), np.array([moved.real, moved.imag, vz * DT_S])


CRUISING_A = RigidMotion((0.0, 0.0, 0.0), 0.0, (10.0, 0.0, 0.0), 0.5)
ACCELERATING = RigidMotion((30.0, 5.0, 0.0), 0.3, (5.0, 0.5, 0.0), 0.2, 2.0)
CRUISING_C = RigidMotion((0.0, 20.0, 0.0), 1.0, (4.0, 1.0, 0.0), -0.3)


def _check(motions: list[RigidMotion], points: np.ndarray, owner: np.ndarray, times: np.ndarray) -> None:
    bodies = [SceneObject(box_asset(), m, k + 1) for k, m in enumerate(motions)]
    objects = [SceneObject(plane_asset()), *bodies]
    scene = scene_of(*objects)
    velocity, displacement = object_motion(scene, owner.astype(np.int32), points, times, DT_S)
    for i in range(len(points)):
        if owner[i] <= 0:  # clutter and the static ground do not move
            assert not velocity[i].any() and not displacement[i].any(), i
            continue
        want_v, want_d = _expected(motions[owner[i] - 1], points[i], float(times[i]))
        np.testing.assert_allclose(velocity[i], want_v, rtol=0, atol=1e-9, err_msg=f"velocity {i}")
        np.testing.assert_allclose(displacement[i], want_d, rtol=0, atol=1e-9, err_msg=f"displacement {i}")


def test_cruising_accelerating_cruising_bodies_each_move_by_their_own_motion():
    """Objects 1 (cruising), 2 (accelerating), 3 (cruising), each hit at two or three capture times."""
    rng = np.random.default_rng(4)
    owner = np.array([1, 2, 3, 1, 2, 3, 0, -1, 1, 3, 2, 3])
    times = np.array([0.0, 0.0, 0.0, 0.01, 0.01, 0.01, 0.01, 0.02, 0.02, 0.02, 0.03, 0.03])
    points = rng.uniform(-30.0, 40.0, (len(owner), 3))
    _check([CRUISING_A, ACCELERATING, CRUISING_C], points, owner, times)


def test_accelerating_bodies_alone_move_by_their_own_motion():
    """No cruising body at all: the per-object planar branch for every object."""
    second = RigidMotion((-10.0, 3.0, 0.0), -0.7, (8.0, 0.0, 0.0), -0.4, -1.5)
    owner = np.array([1, 2, 1, 2])
    times = np.array([0.0, 0.0, 0.02, 0.05])
    points = np.array([[31.0, 6.0, 0.5], [-9.0, 2.0, 1.0], [28.0, 4.0, 0.2], [-12.0, 4.0, 0.0]])
    _check([ACCELERATING, second], points, owner, times)
