"""Stage 11's Chamfer search in rounds (1, 4, 16 m on the targets inside the box of the queries left, then
every target without bound) against the brute-force distance matrix, bit for bit: queries answered in each
round, targets exactly on a round's box edge, a round whose box holds no target."""

import numpy as np
import pytest

from dogflow import neighbours
from dogflow.neighbours import nearest, nearest_distances


def _brute(queries: np.ndarray, targets: np.ndarray) -> np.ndarray:
    return nearest(queries, targets, np.inf, "brute_force")[0]


def test_each_round_answers_its_queries_bit_for_bit():
    rng = np.random.default_rng(11)
    targets = rng.uniform(-10.0, 10.0, (2000, 3))
    targets[:, 2] *= 0.1
    targets[0] = [200.0, 0.0, 0.0]  # an isolated target
    offsets = np.array([0.3, 2.5, 9.0, 40.0])  # answered in rounds 1, 2, 3 and by the unbounded search
    far = np.column_stack([200.0 + offsets, np.zeros(4), np.zeros(4)])
    queries = np.vstack([far, targets[1:300] + rng.normal(0, 0.2, (299, 3))])
    expected = _brute(queries, targets)
    got = nearest_distances(queries, targets)
    assert got.tobytes() == expected.tobytes()
    bounds = neighbours._CHAMFER_BOUNDS_M
    lo = np.concatenate([[0.0], bounds])
    hi = np.concatenate([bounds, [np.inf]])
    assert all(((expected[:4] > a) & (expected[:4] <= b)).sum() == 1 for a, b in zip(lo, hi, strict=True))


@pytest.mark.parametrize("bound", [1.0, 4.0, 16.0])
def test_a_target_exactly_at_a_rounds_bound_on_the_box_edge_is_found(bound):
    """The only target within reach lies exactly `bound` away along x, on the edge of the round's box."""
    targets = np.array([[bound, 0.0, 0.0], [100.0, 100.0, 100.0]])
    queries = np.array([[0.0, 0.0, 0.0]])
    got = nearest_distances(queries, targets)
    assert got.tolist() == [bound]


def test_far_queries_whose_first_boxes_hold_no_target_fall_through_to_the_full_search():
    targets = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    queries = np.array([[50.0, 0.0, 0.0], [0.0, 30.0, 0.0], [-20.0, 0.0, 5.0]])
    got = nearest_distances(queries, targets)
    assert got.tobytes() == _brute(queries, targets).tobytes()
    np.testing.assert_allclose(got, [49.0, 30.0, np.hypot(20.0, 5.0)], rtol=1e-15)


def test_rounds_reach_farther_than_their_box_only_through_the_next_round():
    """Queries of one round far apart: the box spans both, the answers are still each query's nearest."""
    rng = np.random.default_rng(12)
    targets = np.vstack([rng.normal(0.0, 0.5, (500, 3)), rng.normal([60.0, 0, 0], 0.5, (500, 3))])
    queries = np.vstack([rng.normal(0.0, 1.0, (200, 3)), rng.normal([60.0, 0, 0], 3.0, (200, 3))])
    assert nearest_distances(queries, targets).tobytes() == _brute(queries, targets).tobytes()
