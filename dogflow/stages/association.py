"""Stage 6: range-adaptive nearest-radar association of lidar points (KD-tree answers, found by a compiled
column grid where the queries outnumber the targets; brute force as reference)."""

from __future__ import annotations

import numpy as np

from dogflow.neighbours import Backend, nearest, nearest_within

Array = np.ndarray


def adaptive_radius(range_m: Array, min_m: float, max_m: float, range_max_m: float, squared: bool) -> Array:
    """(N,) float64 association radius, metres: min + (max - min) min(r / r_max, 1); with `squared` the law
    bounds the squared distance (released code), so the radius is its square root."""
    law = min_m + (max_m - min_m) * np.clip(range_m / max(range_max_m, 1e-9), 0.0, 1.0)
    return np.sqrt(law) if squared else law


def associate(
    queries_m: Array, radius_m: Array, targets_m: Array, backend: Backend = "kdtree", workers: int = 1
) -> tuple[Array, Array]:
    """Nearest target of each query if strictly closer than that query's radius.

    queries_m (Q, 3), radius_m (Q,), targets_m (T, 3). Returns (index (Q,) int64 into targets or -1,
    distance (Q,) float64, inf where none).

    "kdtree" with at least as many queries as targets (stage 6: ~70k lidar points, ~3k radar points)
    goes through `nearest_within` (the same answers: its grid is built once on the targets and pays for
    itself over many queries; few queries against many targets, as stage 7's, stay on the KD-tree).
    """
    if len(queries_m) == 0 or len(targets_m) == 0:
        return np.full(len(queries_m), -1, np.int64), np.full(len(queries_m), np.inf)
    if backend == "kdtree" and len(queries_m) >= len(targets_m):
        return nearest_within(queries_m, radius_m, targets_m, workers)
    dist, idx = nearest(queries_m, targets_m, radius_m, backend, workers)
    ok = (idx >= 0) & (dist < radius_m)
    return np.where(ok, idx, -1), np.where(ok, dist, np.inf)
