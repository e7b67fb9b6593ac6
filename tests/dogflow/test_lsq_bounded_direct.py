"""Stage 4's bound-active clusters solved by the routine `lsq_linear` hands them to, called directly from
the batch's unbounded solution: the same bits as `lsq_linear` itself (the independent expectation) on
random full-rank and rank-deficient problems, both methods, and through the whole stage."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from dogflow.config import VelocityConfig
from dogflow.stages import lsq

LB = np.array([-4.0, -4.0, -0.2])
UB = -LB


def _bound_active_problems(seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(A (m, 3) unit rows, b (m,)) whose unbounded least-squares solution leaves the bounds: m = 1, 2
    (rank-deficient), 3-6 (full rank and one with repeated rows)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < 40:
        m = int(rng.integers(1, 7))
        a = rng.normal(size=(m, 3))
        if m >= 4 and rng.random() < 0.3:
            a[1] = a[0]
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        b = rng.normal(0.0, 6.0, m)
        x = np.linalg.lstsq(a, b, rcond=-1)[0]
        if not np.all((x >= LB) & (x <= UB)):
            out.append((np.ascontiguousarray(a), b))
    return out


@pytest.mark.parametrize("method", ["trf", "bvls"])
def test_direct_solver_equals_lsq_linear_bit_for_bit(method):
    problems = _bound_active_problems(3 if method == "trf" else 4)
    assert {len(b) for _, b in problems} >= {1, 2, 3}
    for a, b in problems:
        expected = lsq_linear(a, b, bounds=(LB, UB), method=method).x
        x_lsq = np.linalg.lstsq(a, b, rcond=-1)[0]
        got = lsq._bounded_from(a, b, x_lsq, LB, UB, method)
        assert got.tobytes() == expected.tobytes(), (method, a, b)
        assert np.all(got >= LB - 1e-12) and np.all(got <= UB + 1e-12)


@pytest.mark.parametrize("method", ["trf", "bvls"])
def test_without_the_private_solvers_it_calls_lsq_linear(method, monkeypatch):
    monkeypatch.setattr(lsq, "_trf_linear", None)
    monkeypatch.setattr(lsq, "_bvls", None)
    a, b = _bound_active_problems(5)[0]
    got = lsq._bounded_from(a, b, np.linalg.lstsq(a, b, rcond=-1)[0], LB, UB, method)
    assert got.tobytes() == lsq_linear(a, b, bounds=(LB, UB), method=method).x.tobytes()


@pytest.mark.parametrize("method", ["trf", "bvls"])
def test_batched_stage_equals_per_cluster_lsq_linear(method):
    """Many clusters, a third or more of them at a bound: every output array of the batched stage equals
    the per-cluster `lsq_linear` path's."""
    rng = np.random.default_rng(8)
    sizes = rng.integers(1, 6, 60)
    labels = np.repeat(np.arange(60), sizes)
    rng.shuffle(labels)
    pts = rng.uniform([5.0, -30.0, -1.0], [80.0, 30.0, 2.0], (len(labels), 3))
    los = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    v = rng.normal(0.0, 25.0, (60, 3))
    rhs = np.einsum("mi,mi->m", los, v[labels]) + rng.normal(0.0, 0.3, len(labels))
    base = VelocityConfig(method=method)
    fast = lsq.estimate_velocities(los, rhs, labels, pts, base)
    ref = lsq.estimate_velocities(los, rhs, labels, pts, VelocityConfig(method=method, solver="per_cluster"))
    assert fast.bound_active.sum() >= 15
    for name in ("velocity_mps", "size", "singular_values", "rank", "bound_active", "rejected"):
        assert getattr(fast, name).tobytes() == getattr(ref, name).tobytes(), name
