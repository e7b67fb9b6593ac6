"""dogflow.stages.lsq speed limit on the float32 displacement when solved per frame (docs/testing.md).

v = (2.4, 3.2, 0) m/s, with v_x one float32 step below 2.4, has the float64 speed 3.99999995 m/s, under a
4 m/s limit; its float32 speed rounds to 4.0, onto the limit. Solved per frame (the released code keeps
the displacement in float32) the cluster is rejected; solved in m/s (float64) it is kept. frame_s = 0.5
and rows along the axes keep every product exact.
"""

import numpy as np

from dogflow.config import VelocityConfig
from dogflow.stages.lsq import estimate_velocities

VX = float(np.nextafter(np.float32(2.4), np.float32(0.0)))
VY = float(np.float32(3.2))


def _solve(**cfg):
    rows = np.eye(3)
    return estimate_velocities(
        rows, np.array([VX, VY, 0.0]), np.zeros(3, np.int64), rows * 20, VelocityConfig(**cfg)
    )


def test_the_chosen_velocity_straddles_the_limit_in_the_two_precisions():
    assert np.sqrt(VX * VX + VY * VY) < 4.0
    x, y = np.float32(VX), np.float32(VY)
    assert np.sqrt(x * x + y * y) == np.float32(4.0)


def test_per_frame_solve_rejects_a_float32_speed_on_the_limit():
    out = _solve(frame_s=0.5, max_speed_mps=4.0)
    assert out.rejected.tolist() == [True]
    np.testing.assert_array_equal(out.velocity_mps[0], [0.0, 0.0, 0.0])


def test_m_per_s_solve_keeps_a_float64_speed_under_the_limit():
    out = _solve(max_speed_mps=4.0)
    assert out.rejected.tolist() == [False]
    np.testing.assert_array_equal(out.velocity_mps[0], [VX, VY, 0.0])
