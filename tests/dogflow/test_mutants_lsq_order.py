"""dogflow.stages.lsq solves each cluster on its rows in input order, in float64 (docs/testing.md).

The module documents its batched solution as `numpy.linalg.lstsq(A_k, b_k, rcond=-1)` of each cluster and
its bounded one as `scipy.optimize.lsq_linear(A_k, b_k, bounds)`, bit for bit, with A_k the cluster's rows in
their input order: here every cluster is compared to those library calls on `A[labels == k]`, with clusters
of 40 to 60 rows interleaved so that a sort that is not stable would reorder them (and change the last bits).
"""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from dogflow.config import VelocityConfig
from dogflow.stages.lsq import estimate_velocities, min_norm_solutions


def _interleaved(seed, bounded):
    rng = np.random.default_rng(seed)
    labels = np.repeat(np.arange(6), rng.integers(40, 61, 6))
    rng.shuffle(labels)
    u = rng.normal(size=(len(labels), 3)) + np.array([4.0, 0.0, 0.0])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = rng.uniform([-30, -30, -1.5], [30, 30, 1.5], (6, 3))
    if bounded:
        v[::2, 2] = 5.0  # beyond the +2 m/s bound in z
    b = np.einsum("mi,mi->m", u, v[labels]) + rng.normal(0.0, 0.3, len(labels))
    return u, b, labels


@pytest.mark.parametrize("solver", ["batched", "per_cluster"])
def test_every_cluster_is_the_library_solution_on_its_rows_in_input_order(solver):
    u, b, labels = _interleaved(11, bounded=True)
    cfg = VelocityConfig(solver=solver)
    out = estimate_velocities(u, b, labels, u * 20, cfg)
    for k in range(6):
        a, bk = u[labels == k], b[labels == k]
        unbounded = np.linalg.lstsq(a, bk, rcond=-1)[0]
        active = not np.all((unbounded >= cfg.lower_mps) & (unbounded <= cfg.upper_mps))
        assert out.bound_active[k] == active == (k % 2 == 0)
        expect = lsq_linear(a, bk, bounds=(cfg.lower_mps, cfg.upper_mps)).x if active else unbounded
        np.testing.assert_array_equal(out.velocity_mps[k], expect)


def test_min_norm_solutions_of_interleaved_clusters_are_lstsq_bit_for_bit():
    u, b, labels = _interleaved(5, bounded=False)
    x = min_norm_solutions(u, b, labels, 6)
    for k in range(6):
        np.testing.assert_array_equal(x[k], np.linalg.lstsq(u[labels == k], b[labels == k], rcond=-1)[0])


def test_float32_input_is_solved_in_float64():
    u, b, labels = _interleaved(7, bounded=False)
    u32, b32 = u.astype(np.float32), b.astype(np.float32)
    x = min_norm_solutions(u32, b32, labels, 6)
    assert x.dtype == np.float64
    for k in range(6):
        a, bk = u32[labels == k].astype(np.float64), b32[labels == k].astype(np.float64)
        np.testing.assert_array_equal(x[k], np.linalg.lstsq(a, bk, rcond=-1)[0])
