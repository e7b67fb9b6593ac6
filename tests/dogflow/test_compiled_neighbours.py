"""The compiled search of stage 6 against its reference (`neighbours.USE_COMPILED = False`: the KD-tree
alone) bit for bit, and against the distance matrix computed here: the column grid of the association (each
query its own strict radius; exact ties, where the KD-tree decides, on lattices and duplicated targets)."""

import numpy as np
import pytest

from dogflow import neighbours
from dogflow.neighbours import nearest_within
from dogflow.stages.association import associate


def _matrix(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(Q, T) squared distances, summed x, y, z in that order."""
    d = q[:, None, :] - t[None, :, :]
    return d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]


def _clouds(rng: np.random.Generator, lattice: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Targets (a flat strip or a volume), more queries than targets (some far outside), radii per query;
    on a lattice with duplicated targets and radii that land exactly on target distances."""
    n_t = int(rng.integers(1, 400))
    t = rng.uniform(-30, 30, (n_t, 3)) * [1, rng.choice([0.05, 1.0]), rng.choice([0.0, 0.1, 1.0])]
    q = np.vstack([rng.uniform(-35, 35, (n_t + int(rng.integers(0, 600)), 3)), [[1e6, -1e6, 3.0]]])
    radius = rng.uniform(0.05, 6.0, len(q))
    if lattice:
        t = np.vstack([np.round(t), np.round(t[: n_t // 4])])  # every fourth target twice
        q, radius = np.round(q * 2) / 2, np.round(radius * 2) / 2
    return q, radius, t


@pytest.mark.parametrize("lattice", [False, True])
def test_association_grid_is_the_kdtree_bit_for_bit(monkeypatch, lattice):
    """Compiled and reference agree on index and distance; a query whose nearest target is unique gets
    the matrix's argmin and square root (strictly inside its radius, else -1 / inf); on the lattice some
    associated queries have two nearest targets (the KD-tree's choice, one of them)."""
    rng = np.random.default_rng(21 + lattice)
    tied_seen = 0
    for _ in range(8):
        q, radius, t = _clouds(rng, lattice)
        monkeypatch.setattr(neighbours, "USE_COMPILED", True)
        got = nearest_within(q, radius, t)
        monkeypatch.setattr(neighbours, "USE_COMPILED", False)
        ref = nearest_within(q, radius, t)
        assert got[0].tobytes() == ref[0].tobytes() and got[1].tobytes() == ref[1].tobytes()
        d2 = _matrix(q, t)
        best = d2.min(axis=1)
        inside = np.sqrt(best) < radius
        unique = (d2 == best[:, None]).sum(axis=1) == 1
        want = np.where(inside, d2.argmin(axis=1), -1)
        assert np.array_equal(got[0][unique], want[unique])
        assert np.array_equal(got[1][unique], np.where(inside, np.sqrt(best), np.inf)[unique])
        tied = ~unique & inside
        assert np.array_equal(d2[tied, got[0][tied]], best[tied])
        tied_seen += int(tied.sum())
    assert (tied_seen > 0) == lattice


def test_association_radius_is_strict_on_the_compiled_path():
    """A target exactly at the radius is not associated; one ulp farther out the radius, it is."""
    t = np.array([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    q = np.zeros((3, 3))
    j, d = associate(q, np.array([1.0, np.nextafter(1.0, 2.0), 0.5]), t)
    assert j.tolist() == [-1, 0, -1] and d.tolist() == [np.inf, 1.0, np.inf]


def test_association_grid_serves_only_many_queries(monkeypatch):
    """Fewer queries than targets (stage 7) stay on the KD-tree; as many or more take the grid."""
    calls = []
    column_nearest = neighbours._column_nearest

    def spy(*args):
        calls.append(len(args[0]))
        return column_nearest(*args)

    monkeypatch.setattr(neighbours, "_column_nearest", spy)
    t = np.random.default_rng(3).uniform(0, 5, (10, 3))
    associate(t[:9], np.ones(9), t)
    associate(t, np.ones(10), t)
    assert calls == [10]
