"""Nearest-neighbour queries with one face: a KD-tree (fast path) or brute force (reference path)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

Array = np.ndarray
Backend = Literal["kdtree", "brute_force"]

_BRUTE_ELEMENTS = 1_000_000  # query x target distances per chunk


def nearest(
    queries_m: Array,
    targets_m: Array,
    max_distance_m: float = np.inf,
    backend: Backend = "kdtree",
    workers: int = 1,
) -> tuple[Array, Array]:
    """Nearest target of each query.

    queries_m (Q, D), targets_m (T, D) float64. Returns (distance (Q,) float64, index (Q,) int64); queries
    with no target within `max_distance_m` (inclusive) get distance inf and index -1.
    """
    q = len(queries_m)
    dist = np.full(q, np.inf)
    idx = np.full(q, -1, np.int64)
    if q == 0 or len(targets_m) == 0:
        return dist, idx
    if backend == "kdtree":
        tree = cKDTree(targets_m)
        d, i = tree.query(queries_m, k=1, distance_upper_bound=max_distance_m, workers=workers)
        found = np.isfinite(d)
        dist[found] = d[found]
        idx[found] = i[found]
        return dist, idx
    # brute force: chunked exact distance matrix (first index wins a tie, as argmin does)
    chunk = max(1, _BRUTE_ELEMENTS // len(targets_m))
    for start in range(0, q, chunk):
        block = queries_m[start : start + chunk]
        d2 = np.square(block[:, None, :] - targets_m[None, :, :]).sum(axis=2)
        j = np.argmin(d2, axis=1)
        exact = np.sqrt(d2[np.arange(len(block)), j])
        ok = exact <= max_distance_m
        sl = slice(start, start + len(block))
        dist[sl] = np.where(ok, exact, np.inf)
        idx[sl] = np.where(ok, j, -1)
    return dist, idx


def pairs_within(points_m: Array, radius_m: float, backend: Backend = "kdtree") -> Array:
    """(P, 2) int64 index pairs i < j with |p_i - p_j| < radius_m (strict), sorted lexicographically."""
    n = len(points_m)
    if n < 2:
        return np.zeros((0, 2), np.int64)
    if backend == "kdtree":
        pairs = cKDTree(points_m).query_pairs(radius_m, output_type="ndarray").astype(np.int64)
    else:
        i, j = np.triu_indices(n, k=1)
        pairs = np.column_stack([i, j]).astype(np.int64)
    if len(pairs) == 0:
        return pairs
    d = np.linalg.norm(points_m[pairs[:, 0]] - points_m[pairs[:, 1]], axis=1)
    pairs = pairs[d < radius_m]
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order]
