"""dogflow.stages.lsq bounded solves whose answer is known by hand (docs/testing.md, mutation testing).

Rank-deficient: rows (0.6, 0.8, 0) and (0.6, 0, 0.8) observe no velocity along their cross product, so
every v with A v = b is an exact fit; for b = (20, 5) m/s the minimum-norm fit has v_z = -2.022, below the
-2 m/s bound, and the exact fits inside the box form a segment. BVLS answers at the segment's vertex with
v_z held at -2: then 0.6 v_x - 1.6 = 5 and 0.6 v_x + 0.8 v_y = 20 give v = (11, 16.75, -2) exactly.

At a bound: rows (0.6, 0.8, 0) and (0.8, 0.6, 0) with b = (32, 24) m/s are solved by v = (0, 40, 0), on the
+40 m/s bound; trf stops a little inside it, and the velocity is lsq_linear's answer (the reference solver
the module documents) to the bit.
"""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from dogflow.config import VelocityConfig
from dogflow.stages.lsq import estimate_velocities


def _solve(rows, rhs, cfg):
    rows = np.asarray(rows, float)
    return estimate_velocities(rows, np.asarray(rhs, float), np.zeros(len(rows), np.int64), rows * 20, cfg)


@pytest.mark.parametrize("solver", ["batched", "per_cluster"])
def test_bvls_on_a_rank_deficient_cluster_lands_on_the_hand_solved_vertex(solver):
    rows = [[0.6, 0.8, 0.0], [0.6, 0.0, 0.8]]
    out = _solve(rows, [20.0, 5.0], VelocityConfig(method="bvls", solver=solver))
    np.testing.assert_allclose(out.velocity_mps[0], [11.0, 16.75, -2.0], rtol=0, atol=1e-9)
    assert out.bound_active.tolist() == [True] and out.rank.tolist() == [2]


@pytest.mark.parametrize("solver", ["batched", "per_cluster"])
def test_a_solution_exactly_on_the_bound_is_lsq_linear_to_the_bit(solver):
    rows = np.array([[0.6, 0.8, 0.0], [0.8, 0.6, 0.0]])
    b = np.array([32.0, 24.0])
    cfg = VelocityConfig(solver=solver)
    out = _solve(rows, b, cfg)
    np.testing.assert_allclose(out.velocity_mps[0], [0.0, 40.0, 0.0], rtol=0, atol=1e-4)  # trf's tolerance
    reference = lsq_linear(rows, b, bounds=(cfg.lower_mps, cfg.upper_mps), method="trf").x
    np.testing.assert_array_equal(out.velocity_mps[0], reference)
