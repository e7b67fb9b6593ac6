"""Nearest-neighbour queries with one face: a compiled voxel grid or a KD-tree (fast paths) or brute force
(the reference path).

"grid" answers a 3-D query exactly as brute force does, bit for bit: the same squared distance
(dx² + dy² + dz², summed in that order), the smallest index among equal distances (argmin's rule), the same
square root and comparison; only the candidates differ: the targets in the voxels that the box of
half-width (the query's own bound) around the query touches, which hold every target within that bound. An
unbounded query looks within 0.5 m, then 1, 2, 4 ... m until it finds one (a target found within the bound
searched is the nearest). Other dimensions use the KD-tree.

"kdtree" answers are the KD-tree's, ties included (which of equal-distance targets it returns is its own
traversal's choice, not the smallest index). `nearest_within` (stage 6's association: many queries, few
targets, each query its own radius) finds them with a compiled column grid when USE_COMPILED: the nearest
target is found exactly with the KD-tree's arithmetic, and only a query whose nearest distance is shared by
two targets is asked of the KD-tree itself, so the answers are the KD-tree's bit for bit.
"""

from __future__ import annotations

from typing import Literal

import numba
import numpy as np
from scipy.spatial import cKDTree

Array = np.ndarray
Backend = Literal["grid", "kdtree", "brute_force"]

USE_COMPILED = True  # `nearest_within` by the compiled column grid, else (the reference) the KD-tree alone

_BRUTE_ELEMENTS = 1_000_000  # query x target distances per chunk
_FIRST_BOUND_M = 0.5  # an unbounded grid query looks this far first, then twice as far each round
_CELLS_PER_TARGET = 64  # the grid has at most this many voxels per target, 4096 ... 2^21
_CHAMFER_BOUNDS_M = (1.0, 4.0, 16.0)  # the KD-tree distance search's rounds, then one without bound
_BOX_MARGIN_M = 1e-6  # rounding of a box edge never leaves out a target at a round's bound
_COLUMNS_PER_TARGET = 16  # the column grid has at most this many (x, y) columns per target, >= 4096


@numba.njit(cache=True)
def _grid_kernel(
    queries: Array,
    bound: Array,
    targets: Array,
    order: Array,
    start: Array,
    origin: Array,
    edge: float,
    dims: Array,
) -> tuple[Array, Array]:
    """Squared distance (Q,) and index (Q,) of each query's nearest target among the voxels touched by the
    box of half-width bound (Q,) around it (inf, -1 when they are empty); ties keep the smallest index."""
    q = queries.shape[0]
    best_d2 = np.full(q, np.inf)
    best_j = np.full(q, -1, np.int64)
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    for i in range(q):
        reach = bound[i] * (1.0 + 1e-9) + 1e-9  # rounding never hides a target at the bound
        empty = False
        for a in range(3):
            lo[a] = max(int(np.floor((queries[i, a] - reach - origin[a]) / edge)), 0)
            hi[a] = min(int(np.floor((queries[i, a] + reach - origin[a]) / edge)), dims[a] - 1)
            empty = empty or lo[a] > hi[a]
        if empty:
            continue
        b2 = np.inf
        bj = -1
        for x in range(lo[0], hi[0] + 1):
            for y in range(lo[1], hi[1] + 1):
                for z in range(lo[2], hi[2] + 1):
                    cell = (x * dims[1] + y) * dims[2] + z
                    for s in range(start[cell], start[cell + 1]):
                        j = order[s]
                        dx = queries[i, 0] - targets[j, 0]
                        dy = queries[i, 1] - targets[j, 1]
                        dz = queries[i, 2] - targets[j, 2]
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < b2 or (d2 == b2 and j < bj):
                            b2 = d2
                            bj = j
        best_d2[i] = b2
        best_j[i] = bj
    return best_d2, best_j


@numba.njit(cache=True)
def _cell_sort(targets: Array, origin: Array, edge: float, dims: Array) -> tuple[Array, Array]:
    """Counting sort of targets (T, >= D) by cell of a D-axis grid (dims (D,): cells per axis, the first D
    coordinates; cell key = row-major index, ((c0 d1 + c1) d2 + c2) in 3-D): order (T,) target indices cell
    by cell (ascending index within a cell), start (prod(dims) + 1,) the first position of each cell."""
    t = targets.shape[0]
    key = np.zeros(t, np.int64)
    n_cells = 1
    for a in range(len(dims)):
        n_cells *= dims[a]
    start = np.zeros(n_cells + 1, np.int64)
    for j in range(t):
        for a in range(len(dims)):
            c = min(np.int64(np.floor((targets[j, a] - origin[a]) / edge)), dims[a] - 1)
            key[j] = key[j] * dims[a] + c
        start[key[j] + 1] += 1
    for v in range(1, len(start)):
        start[v] += start[v - 1]
    fill = start[:-1].copy()
    order = np.empty(t, np.int64)
    for j in range(t):
        order[fill[key[j]]] = j
        fill[key[j]] += 1
    return order, start


class _Grid:
    """Targets (T, 3) sorted into voxels (at most 64 T of them, within 4096 ... 2^21; edge >= edge_m)."""

    def __init__(self, targets_m: Array, edge_m: float) -> None:
        self.targets = np.ascontiguousarray(targets_m, np.float64)
        self.origin = self.targets.min(axis=0)
        extent = self.targets.max(axis=0) - self.origin
        cells = min(max(1 << 12, _CELLS_PER_TARGET * len(targets_m)), 1 << 21)
        edge = max(edge_m, 1e-6, float(np.prod(extent + 1e-6) / cells) ** (1 / 3))
        dims = np.floor(extent / edge).astype(np.int64) + 1
        while int(np.prod(dims)) > cells:  # flat scenes: the volume estimate above is too small
            edge *= 2.0
            dims = np.floor(extent / edge).astype(np.int64) + 1
        self.order, self.start = _cell_sort(self.targets, self.origin, float(edge), dims)
        self.edge = float(edge)
        self.dims = dims

    def query(self, queries_m: Array, bound_m: Array) -> tuple[Array, Array]:
        """(squared distance (Q,), index (Q,)): each query's nearest target whenever one lies within its
        bound (Q,) (inclusive); otherwise some farther target or (inf, -1)."""
        return _grid_kernel(
            np.ascontiguousarray(queries_m, np.float64),
            np.ascontiguousarray(bound_m, np.float64),
            self.targets,
            self.order,
            self.start,
            self.origin,
            self.edge,
            self.dims,
        )


@numba.njit(cache=True)
def _column_kernel(
    queries: Array,
    reach: Array,
    sorted_targets: Array,
    order: Array,
    start: Array,
    origin: Array,
    edge: float,
    dims: Array,
) -> tuple[Array, Array, Array]:
    """Squared distance (Q,), index (Q,) and `tied` (Q,) bool (another target at the same squared
    distance) of each query's nearest target among the columns that the square of half-width reach (Q,)
    around it touches (inf, -1 when none). The columns of one x are contiguous in sorted_targets, so each x
    is one run; the columns hold every target within reach (a target outside them is farther in x or y)."""
    q = queries.shape[0]
    best_d2 = np.full(q, np.inf)
    best_j = np.full(q, -1, np.int64)
    tied = np.zeros(q, np.bool_)
    for i in range(q):
        qx, qy, qz = queries[i, 0], queries[i, 1], queries[i, 2]
        # cell bounds in float first: a query far outside the grid never overflows an integer
        x0 = max(np.floor((qx - reach[i] - origin[0]) / edge), 0.0)
        x1 = min(np.floor((qx + reach[i] - origin[0]) / edge), dims[0] - 1.0)
        y0 = max(np.floor((qy - reach[i] - origin[1]) / edge), 0.0)
        y1 = min(np.floor((qy + reach[i] - origin[1]) / edge), dims[1] - 1.0)
        if not (x0 <= x1 and y0 <= y1):
            continue
        b2 = np.inf
        bs = -1
        tie = False
        for x in range(int(x0), int(x1) + 1):
            row = x * dims[1]
            for s in range(start[row + int(y0)], start[row + int(y1) + 1]):
                dx = qx - sorted_targets[s, 0]
                dy = qy - sorted_targets[s, 1]
                dz = qz - sorted_targets[s, 2]
                d2 = dx * dx + dy * dy + dz * dz  # the KD-tree's sum, in its order
                if d2 < b2:
                    b2, bs, tie = d2, s, False
                elif d2 == b2:
                    tie = True
        best_d2[i] = b2
        if bs >= 0:
            best_j[i] = order[bs]
        tied[i] = tie
    return best_d2, best_j, tied


def _column_nearest(queries_m: Array, radius_m: Array, targets_m: Array) -> tuple[Array, Array, Array]:
    """(squared distance (Q,), index (Q,), tied (Q,) bool) of each query's nearest target, exact wherever
    one lies within its radius (Q,): `_column_kernel` on a grid of (x, y) columns about as wide as the
    mean radius (at most 16 T of them, >= 4096)."""
    targets = np.ascontiguousarray(targets_m, np.float64)
    reach = radius_m * (1.0 + 1e-9) + 1e-9  # rounding of a column edge never hides a target at the radius
    origin = targets[:, :2].min(axis=0)
    extent = targets[:, :2].max(axis=0) - origin
    columns = max(1 << 12, _COLUMNS_PER_TARGET * len(targets))
    edge = max(float(reach.mean()), 1e-6, float(np.prod(extent + 1e-6) / columns) ** 0.5)
    dims = np.floor(extent / edge).astype(np.int64) + 1
    while int(np.prod(dims)) > columns:  # a thin strip: the area estimate above is too small
        edge *= 1.25
        dims = np.floor(extent / edge).astype(np.int64) + 1
    order, start = _cell_sort(targets, origin, edge, dims)
    sorted_targets = targets[order]
    return _column_kernel(
        np.ascontiguousarray(queries_m, np.float64), reach, sorted_targets, order, start, origin, edge, dims
    )


def nearest_within(
    queries_m: Array, radius_m: Array, targets_m: Array, workers: int = 1
) -> tuple[Array, Array]:
    """The KD-tree's nearest target of each query (Q, 3) if strictly closer than that query's radius
    (Q,): (index (Q,) int64 into targets_m (T, 3) or -1, distance (Q,) float64 or inf).

    Compiled (USE_COMPILED, queries and radii finite): the column grid finds each nearest exactly (the
    same squared distance and square root as the KD-tree); where it is unique it is the KD-tree's answer,
    and the few queries whose nearest distance two targets share are answered by the KD-tree, searched as
    the reference searches (every target, bound the largest radius). Else (the reference) the KD-tree."""
    q = len(queries_m)
    if q == 0 or len(targets_m) == 0:
        return np.full(q, -1, np.int64), np.full(q, np.inf)
    radius = np.broadcast_to(np.asarray(radius_m, np.float64), (q,))
    bound = float(radius.max())
    compiled = USE_COMPILED and queries_m.shape[1] == 3 and np.isfinite(radius).all()
    if not (compiled and np.isfinite(queries_m).all()):
        dist, idx = _nearest_one_bound(queries_m, targets_m, bound, "kdtree", workers)
    else:
        d2, idx, tied = _column_nearest(queries_m, radius, targets_m)
        dist = np.sqrt(d2)
        redo = np.flatnonzero(tied & (dist < radius))
        if len(redo):
            dist[redo], idx[redo] = _nearest_one_bound(queries_m[redo], targets_m, bound, "kdtree", workers)
    ok = (idx >= 0) & (dist < radius)
    return np.where(ok, idx, -1), np.where(ok, dist, np.inf)


def _grid_nearest(queries_m: Array, targets_m: Array, max_distance_m: float | Array) -> tuple[Array, Array]:
    """(distance (Q,), index (Q,)) as brute force gives them, inf / -1 beyond the bound (per query or one)."""
    q = len(queries_m)
    bound = np.broadcast_to(np.asarray(max_distance_m, np.float64), (q,))
    unbounded = ~np.isfinite(bound)
    first = np.where(unbounded, _FIRST_BOUND_M, bound)
    grid = _Grid(targets_m, float(np.median(first)))
    dist = np.full(q, np.inf)
    idx = np.full(q, -1, np.int64)
    todo = np.arange(q)
    search = first
    while len(todo):
        d2, j = grid.query(queries_m[todo], search)
        d = np.sqrt(d2)
        ok = (j >= 0) & (d <= search)
        dist[todo[ok]] = d[ok]
        idx[todo[ok]] = j[ok]
        again = ~ok & unbounded[todo]  # nothing within the searched distance: look twice as far
        todo, search = todo[again], search[again] * 2.0
    return dist, idx


def nearest(
    queries_m: Array,
    targets_m: Array,
    max_distance_m: float | Array = np.inf,
    backend: Backend = "kdtree",
    workers: int = 1,
) -> tuple[Array, Array]:
    """Nearest target of each query.

    queries_m (Q, D), targets_m (T, D) float64; max_distance_m one bound or one per query (Q,). Returns
    (distance (Q,) float64, index (Q,) int64); queries with no target within their bound (inclusive) get
    distance inf and index -1.
    """
    q = len(queries_m)
    if q == 0 or len(targets_m) == 0:
        return np.full(q, np.inf), np.full(q, -1, np.int64)
    if backend == "grid" and queries_m.shape[1] == 3:
        return _grid_nearest(queries_m, targets_m, max_distance_m)
    bound = np.broadcast_to(np.asarray(max_distance_m, np.float64), (q,))
    dist, idx = _nearest_one_bound(queries_m, targets_m, float(bound.max()), backend, workers)
    beyond = dist > bound
    dist[beyond], idx[beyond] = np.inf, -1
    return dist, idx


def nearest_distances(
    queries_m: Array, targets_m: Array, backend: Backend = "kdtree", workers: int = 1
) -> Array:
    """(Q,) float64 distance of each query (Q, 3) to its nearest target (T, 3), inf when T = 0.

    Only distances are needed (no index, hence no tie rule), so the "kdtree" path searches in rounds: within
    1, 4, then 16 m, each on a KD-tree of only the targets inside the box of the queries still unanswered
    widened by that bound (every target within the bound of such a query lies in it; the moved clusters of
    DoGFlow's stage 11 cover a small part of the next scan), then without bound on a tree of every target
    for any query left. A tree is built by sliding midpoint (about twice as fast to build as the balanced
    default). A distance is the same sum of squares and square root whatever the tree holds, as long as it
    holds the nearest target: the distances of `nearest`, bit for bit."""
    if len(targets_m) == 0 or len(queries_m) == 0:
        return np.full(len(queries_m), np.inf)
    if backend != "kdtree":
        return nearest(queries_m, targets_m, np.inf, backend, workers)[0]
    dist = np.full(len(queries_m), np.inf)
    todo = np.arange(len(queries_m))
    for bound in _CHAMFER_BOUNDS_M:
        q = queries_m[todo]
        reach = bound + _BOX_MARGIN_M
        lo, hi = q.min(axis=0) - reach, q.max(axis=0) + reach
        x, y, z = targets_m[:, 0], targets_m[:, 1], targets_m[:, 2]
        inside = (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]) & (z >= lo[2]) & (z <= hi[2])
        if inside.any():
            tree = cKDTree(targets_m[inside], balanced_tree=False, compact_nodes=False)
            d = tree.query(q, k=1, distance_upper_bound=bound, workers=workers)[0]
            found = np.isfinite(d)
            dist[todo[found]] = d[found]
            todo = todo[~found]
        if len(todo) == 0:
            return dist
    tree = cKDTree(targets_m, balanced_tree=False, compact_nodes=False)
    dist[todo] = tree.query(queries_m[todo], k=1, workers=workers)[0]
    return dist


def _nearest_one_bound(
    queries_m: Array, targets_m: Array, max_distance_m: float, backend: Backend, workers: int
) -> tuple[Array, Array]:
    q = len(queries_m)
    dist = np.full(q, np.inf)
    idx = np.full(q, -1, np.int64)
    if backend != "brute_force":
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
    if backend != "brute_force":
        pairs = cKDTree(points_m).query_pairs(radius_m, output_type="ndarray").astype(np.int64)
    else:
        i, j = np.triu_indices(n, k=1)
        pairs = np.column_stack([i, j]).astype(np.int64)
    if len(pairs) == 0:
        return pairs
    d = np.linalg.norm(points_m[pairs[:, 0]] - points_m[pairs[:, 1]], axis=1)
    pairs = pairs[d < radius_m]
    key = np.sort(pairs[:, 0] * n + pairs[:, 1])  # i < j < n: one integer per pair, in (i, j) order
    return np.column_stack([key // n, key % n])
