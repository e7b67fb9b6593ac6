"""dogflow.neighbours.nearest_distances (the Chamfer search of stage 11) against the minimum of
the full distance matrix, computed here: queries answered inside the first 1 m bound, beyond it, exactly
at it, no target and no query (docs/testing.md, mutation testing)."""

import numpy as np
import pytest

from dogflow.neighbours import nearest_distances


def _brute(queries: np.ndarray, targets: np.ndarray) -> np.ndarray:
    diff = queries[:, None, :] - targets[None, :, :]
    return np.sqrt(np.einsum("qtk,qtk->qt", diff, diff)).min(axis=1)


def _scene() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(9)
    targets = rng.uniform(-20.0, 20.0, (400, 3))
    near = targets[:60] + rng.normal(0.0, 0.2, (60, 3))  # within the first bound
    far = rng.uniform(60.0, 90.0, (20, 3))  # tens of metres from every target
    lattice = np.array([[100.0, 0, 0], [101.0, 0, 0], [100.0, 3.0, 0]])
    at_bound = np.array([[100.0, 1.0, 0], [102.5, 0, 0]])  # exactly 1 m, and 1.5 m
    return np.vstack([near, far, at_bound]), np.vstack([targets, lattice])


@pytest.mark.parametrize("backend", ["kdtree", "grid", "brute_force"])
def test_distances_are_the_minima_of_the_distance_matrix(backend):
    queries, targets = _scene()
    expected = _brute(queries, targets)
    got = nearest_distances(queries, targets, backend)
    assert got.dtype == np.float64 and got.shape == (len(queries),)
    assert (expected < 1.0).sum() >= 60 and (expected > 1.0).sum() >= 20 and (expected == 1.0).any()
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=0)
    assert got[-2] == 1.0 and got[-1] == 1.5


def test_two_threads_give_the_same_distances():
    queries, targets = _scene()
    got = nearest_distances(queries, targets, "kdtree", 2)
    np.testing.assert_allclose(got, _brute(queries, targets), rtol=1e-12, atol=0)


def test_no_target_is_infinitely_far_and_no_query_is_empty():
    queries, targets = _scene()
    none = nearest_distances(queries, np.zeros((0, 3)))
    assert none.shape == (len(queries),) and np.isinf(none).all()
    empty = nearest_distances(np.zeros((0, 3)), targets)
    assert empty.shape == (0,) and empty.dtype == np.float64


def test_a_single_query_finds_its_nearest_target():
    targets = np.array([[0.0, 0, 0], [3.0, 4.0, 0.0], [10.0, 0, 0]])
    assert nearest_distances(np.array([[3.0, 4.0, 12.0]]), targets).tolist() == [12.0]
    assert nearest_distances(np.array([[0.3, 0.4, 0.0]]), targets, "grid").tolist() == [0.5]
