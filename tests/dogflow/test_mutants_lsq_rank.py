"""dogflow.stages.lsq rank cut-off and the empty result (docs/testing.md).

The reported rank follows numpy's matrix_rank rule (singular values above eps max(M, N) s_max); the solve
(lstsq, rcond=-1) keeps those above eps s_max, so for s3 between the two cut-offs the rank reads 2 while the
solve still uses the third direction. With axis-aligned rows the singular values are the row norms, so the
cases here, outside that gap, keep or drop the third direction by both rules, decided by hand.
"""

import numpy as np
import pytest

from dogflow.config import VelocityConfig
from dogflow.stages.lsq import ClusterVelocities, estimate_velocities

EPS = np.finfo(np.float64).eps


@pytest.mark.parametrize(("s3", "kept"), [(7.5e-15, True), (1e-15, False)])
def test_third_direction_kept_or_dropped_by_the_lstsq_rank_rule(s3, kept):
    assert bool(s3 > EPS * 3 * 10.0) == kept  # cut = eps x max(3 rows, 3 unknowns) x s_max
    rows = np.array([[10.0, 0, 0], [0, 10.0, 0], [0, 0, s3]])
    rhs = np.array([10.0, 20.0, 1.5 * s3])  # v = (1, 2, 1.5) when all three are observed
    out = estimate_velocities(rows, rhs, np.zeros(3, np.int64), np.add(rows, [20.0, 0, 0]), VelocityConfig())
    np.testing.assert_allclose(out.velocity_mps[0], [1.0, 2.0, 1.5 if kept else 0.0], rtol=1e-12, atol=1e-12)
    assert out.rank.tolist() == [3 if kept else 2]


def test_the_empty_result_has_no_rows_in_any_field():
    e = ClusterVelocities.empty()
    fields = (
        e.velocity_mps,
        e.size,
        e.singular_values,
        e.rank,
        e.condition,
        e.noise_gain,
        e.bound_active,
        e.rejected,
    )
    assert [len(f) for f in fields] == [0] * 8


def test_a_dropped_direction_contributes_nothing_however_large_its_rhs():
    rows = np.array([[10.0, 0, 0], [0, 10.0, 0], [0, 0, 1e-15]])  # third singular value below the cut
    out = estimate_velocities(
        rows, np.array([10.0, 20.0, 1.0]), np.zeros(3, np.int64), rows + 20.0, VelocityConfig()
    )
    np.testing.assert_allclose(out.velocity_mps[0], [1.0, 2.0, 0.0], rtol=0, atol=1e-12)
