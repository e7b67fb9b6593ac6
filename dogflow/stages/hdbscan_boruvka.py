"""HDBSCAN's spanning tree of the mutual-reachability graph, exact or approximate, compiled (numba).

The definition (Campello et al. 2013; McInnes & Healy 2017, euclidean, alpha = 1): the core distance of a
point is the distance to its min_samples-th nearest neighbour counting the point itself; the mutual
reachability of p and q is max(core_p, core_q, |p - q|); HDBSCAN's hierarchy is the single-linkage tree of
the minimum spanning tree of that complete graph. The `hdbscan` package builds it with a dual-tree Boruvka
on a KD-tree, exactly with `approx_min_span_tree=False` and approximately with its default `True`. The
weights of every minimum spanning tree are the same, but mutual reachability ties are everywhere (all
edges from p to its core neighbours weigh core_p) and the labels depend on which of the tied edges the
tree holds, on their orientation and on their order. So the tie-break here is the package's own,
reproduced step by step, and the single-linkage trees are the package's in either mode bit for bit
(tests/dogflow/test_hdbscan_boruvka.py); `package_single_linkage` is the package's own routine, the
reference (`USE_COMPILED = False` takes it):

1. core distances: the k + 1 nearest neighbours (k = min_samples, the point itself included) by a compiled
   search of the same KD-tree as step 3 (each point alone, the points split over `KNN_THREADS` threads),
   squared distances summed dimension by dimension as the package sums them, ordered by (distance,
   index); core = sqrt of the k-th. Where a point's first-round choice
   (below) could depend on how equal distances are ordered, or the k-th distance ties with the next, the
   package's own neighbour query (scikit-learn's dual-tree KD-tree query, breadth first, leaf size 40) is
   used instead for the whole input, as the package does;
2. first Boruvka round: each point joins the first of its neighbours, in distance order, whose core
   distance is at most its own (weight = its own core distance);
3. then rounds of the package's dual-tree traversal of a scikit-learn KD-tree (leaf size 40 // 3 = 13):
   query node against reference node, nearer child first (ties: the right child first), pruning a pair
   when the box distance is not below the query node's bound or both nodes lie in one component; each
   component keeps the first strictly lighter edge found (point of the query side first); bounds as the
   package computes them; after each round the edges are added in the order of the component roots, by a
   union-find with union by rank and path halving, as the package's. The one difference of the two modes
   (the package's `update_components`): the exact tree resets the node bounds after every round; the
   approximate one keeps them while a round joins components (a bound left from an earlier round may then
   prune a component's lightest edge) and resets them only after a round that joined none;
4. the n - 1 edges sorted by weight with numpy's default argsort (the package's call: equal weights keep
   the order that sort gives), then merged into the single-linkage tree (left = the component of the
   edge's first point).

Squared distances are compared throughout, as the package does (core distances squared after the square
root, box distances with libm's pow, so the comparisons round as the package's; pow(h, 2.0) is not always
h * h, so box distances are summed with h * h and recomputed with pow where a comparison falls within a
margin far above their few ulps apart). The leaf loops skip a
point whose distance to the other node's box already rules out a lighter edge (no effect on the result:
a box distance never rounds above a point distance).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numba
import numpy as np

Array = np.ndarray
USE_COMPILED = True  # False: the package's own routine (`package_single_linkage`), the reference
KNN_LEAF_SIZE = 40  # the package's KD-tree leaf size for the core distances (HDBSCAN(leaf_size=40))
_BORUVKA_LEAF_SIZE = KNN_LEAF_SIZE // 3  # the package builds its Boruvka tree with leaf_size // 3
# threads of the neighbour search (each point searched alone: the result does not depend on it); on idle
# cores 2 threads take 126-155 ms against 184-252 ms for one (68k points, 2 cores; under a load of 6-10 they
# were slower, 0.76-0.9x the tree)
KNN_THREADS = 2
_DBL_MAX = np.finfo(np.float64).max
# a KD-tree as arrays: idx_array, idx_start, idx_end, is_leaf, radius (per node), bounds (2, nodes, d)
Arrays = tuple[Array, Array, Array, Array, Array, Array]


def single_linkage(features: Array, min_samples: int, approximate: bool) -> Array | None:
    """(n - 1, 4) float64 single-linkage tree [left, right, distance, size] of the mutual-reachability
    graph of features (n, d) float64 (finite, n >= 2), as `hdbscan.HDBSCAN(min_samples=...,
    approx_min_span_tree=approximate)` builds it for euclidean data: compiled, or with `USE_COMPILED` off
    the package's routine (None where this `hdbscan` version lacks it)."""
    if USE_COMPILED:
        return compiled_single_linkage(features, min_samples, approximate)
    return package_single_linkage(features, min_samples, approximate)


def package_min_samples(n: int, min_samples: int) -> int:
    """The neighbour count the package uses on n points: min_samples clamped to 1..n - 1."""
    return max(min(n - 1, min_samples), 1)


def package_single_linkage(features: Array, min_samples: int, approximate: bool) -> Array | None:
    """The `hdbscan` package's own single-linkage tree (its private `_hdbscan_boruvka_kdtree`, called with
    the arguments `HDBSCAN(...).fit` passes, one core-distance job); None where this version lacks it."""
    try:
        from hdbscan.hdbscan_ import _hdbscan_boruvka_kdtree
    except ImportError:
        return None
    linkage, _ = _hdbscan_boruvka_kdtree(
        features,
        min_samples=package_min_samples(len(features), min_samples),
        alpha=1.0,
        metric="euclidean",
        p=None,
        leaf_size=KNN_LEAF_SIZE,
        approx_min_span_tree=approximate,
        gen_min_span_tree=False,
        core_dist_n_jobs=1,
    )
    return np.ascontiguousarray(linkage, np.float64)


def compiled_single_linkage(features: Array, min_samples: int, approximate: bool) -> Array:
    """The package's single-linkage tree (see `single_linkage`), compiled."""
    from sklearn.neighbors import KDTree

    x = np.ascontiguousarray(features, np.float64)
    k = package_min_samples(len(x), min_samples)
    tree = KDTree(x, metric="euclidean", leaf_size=_BORUVKA_LEAF_SIZE)
    _, idx_array, node_data, node_bounds = tree.get_arrays()
    arrays = (
        np.ascontiguousarray(idx_array, np.int64),
        np.ascontiguousarray(node_data["idx_start"], np.int64),
        np.ascontiguousarray(node_data["idx_end"], np.int64),
        np.ascontiguousarray(node_data["is_leaf"], np.bool_),
        np.ascontiguousarray(node_data["radius"], np.float64),
        np.ascontiguousarray(node_bounds, np.float64),
    )
    knn_idx, core = _core_distances(x, k, arrays)
    # squared core distances, as the package compares them; power 2.0 at run time (see _box_rdist)
    edges = _boruvka(x, knn_idx, core * core, *arrays, 2.0, bool(approximate))
    edges = edges[np.argsort(edges[:, 2])]  # the package's (unstable) sort: same array, same order
    return _label(edges)


def _core_distances(x: Array, k: int, tree: Arrays) -> tuple[Array, Array]:
    """knn_idx (n, k + 1) int64 in the package's neighbour order, core (n,) float64 distances to the k-th
    neighbour (the point itself the 0-th)."""
    m = min(k + 2, len(x))  # one more than the package asks for, to see a tie at the k-th distance
    idx, rdist = _knn(x, *tree, m)
    if _order_matters(idx, rdist, k):
        from sklearn.neighbors import KDTree

        dist, kidx = KDTree(x, metric="euclidean", leaf_size=KNN_LEAF_SIZE).query(
            x, k=k + 1, dualtree=True, breadth_first=True
        )
        return np.ascontiguousarray(kidx, np.int64), np.ascontiguousarray(dist[:, k], np.float64)
    return np.ascontiguousarray(idx[:, : k + 1]), np.sqrt(rdist[:, k])


@numba.njit(cache=True)
def _leaf_rdist(x_t: Array, x_pos: Array, s: Any, lo: Any, hi: Any, out: Array) -> None:
    """out[:hi - lo] = squared distances of point s to the points lo..hi (tree order), summed dimension by
    dimension from 0.0 as the package sums them (so bit-identical to its per-pair loop)."""
    for t in range(hi - lo):
        out[t] = 0.0
    for j in range(x_t.shape[0]):
        c = x_pos[s, j]
        for t in range(hi - lo):
            e = c - x_t[j, lo + t]
            out[t] += e * e


def _knn(
    x: Array,
    idx_array: Array,
    idx_start: Array,
    idx_end: Array,
    is_leaf: Array,
    radius: Array,
    bounds: Array,
    m: int,
) -> tuple[Array, Array]:
    """idx (n, m) int64 and rdist (n, m) float64: each point's m nearest points (itself included), squared
    distances summed dimension by dimension as the package does, sorted by (rdist, index), so the set and
    its order do not depend on the search order. Each point is searched alone (`_knn_range`), so the
    queries are split over `KNN_THREADS` threads (the kernel releases the GIL) with the same result."""
    n = len(x)
    x_pos = x[idx_array]
    x_t = np.ascontiguousarray(x_pos.T)  # (d, n): a leaf's coordinates side by side, for SIMD
    leaves = np.flatnonzero(is_leaf)
    leaves = leaves[np.argsort(idx_start[leaves], kind="stable")]
    leaf_of = np.repeat(leaves, idx_end[leaves] - idx_start[leaves])  # the leaf of each tree position
    out_i = np.empty((n, m), np.int64)
    out_d = np.empty((n, m))
    threads = max(1, min(KNN_THREADS, n // 1000))
    cuts = [n * t // threads for t in range(threads + 1)]
    args = (x_pos, x_t, leaf_of, idx_array, idx_start, idx_end, is_leaf, bounds, m, out_i, out_d)
    if threads == 1:
        _knn_range(0, n, *args)
    else:
        with ThreadPoolExecutor(threads) as pool:
            for job in [pool.submit(_knn_range, cuts[t], cuts[t + 1], *args) for t in range(threads)]:
                job.result()
    return out_i, out_d


@numba.njit(cache=True, nogil=True)
def _knn_range(
    first: int,
    last: int,
    x_pos: Array,
    x_t: Array,
    leaf_of: Array,
    idx_array: Array,
    idx_start: Array,
    idx_end: Array,
    is_leaf: Array,
    bounds: Array,
    m: int,
    out_i: Array,
    out_d: Array,
) -> None:
    """`_knn` for the points first..last - 1 in tree order, into out_i, out_d (rows by point index).
    Depth first on the KD-tree, nearer child first; a node is skipped only when its box is strictly
    farther than the m-th found (a box distance never rounds above a point distance)."""
    n = x_pos.shape[0]
    buf = np.empty(np.max(idx_end - idx_start))
    stack = np.empty(4096, np.int64)
    stack_d = np.empty(4096)
    best_i = np.empty(m, np.int64)
    best_d = np.empty(m)
    for s in range(first, last):  # queries in tree order: neighbouring queries share memory
        best_d[:] = np.inf
        best_i[:] = n
        # own leaf first, then up the tree: at each level the sibling's subtree, depth first, nearer child
        # first (a tight bound early prunes the rest)
        node = leaf_of[s]
        stack[0] = node
        stack_d[0] = 0.0
        top = 1
        while True:
            while top > 0:
                top -= 1
                nd = stack[top]
                if stack_d[top] > best_d[m - 1]:
                    continue
                if is_leaf[nd]:
                    lo, hi = idx_start[nd], idx_end[nd]
                    _leaf_rdist(x_t, x_pos, s, lo, hi, buf)
                    for t in range(lo, hi):
                        d = buf[t - lo]
                        q = idx_array[t]
                        if d > best_d[m - 1] or (d == best_d[m - 1] and q > best_i[m - 1]):
                            continue
                        u = m - 1
                        while u > 0 and (best_d[u - 1] > d or (best_d[u - 1] == d and best_i[u - 1] > q)):
                            best_d[u] = best_d[u - 1]
                            best_i[u] = best_i[u - 1]
                            u -= 1
                        best_d[u] = d
                        best_i[u] = q
                else:
                    left = 2 * nd + 1
                    d_left = _point_box_rdist(x_pos, s, bounds, left)
                    d_right = _point_box_rdist(x_pos, s, bounds, left + 1)
                    near, far, d_near, d_far = left, left + 1, d_left, d_right
                    if d_right < d_left:
                        near, far, d_near, d_far = left + 1, left, d_right, d_left
                    stack[top] = far
                    stack_d[top] = d_far
                    stack[top + 1] = near
                    stack_d[top + 1] = d_near
                    top += 2
            if node == 0:
                break
            sibling = node + 1 if node % 2 == 1 else node - 1
            stack[0] = sibling
            stack_d[0] = _point_box_rdist(x_pos, s, bounds, sibling)
            top = 1
            node = (node - 1) // 2
        p = idx_array[s]
        out_i[p] = best_i
        out_d[p] = best_d


@numba.njit(cache=True)
def _order_matters(idx: Array, rdist: Array, k: int) -> bool:
    """Could the package's first-round edges or its core distances depend on how its neighbour query
    orders equal distances? True where the k-th distance ties with the next one (the neighbour set is then
    ambiguous), or where the first qualifying neighbour (core at most the point's own) has an equal-distance
    rival that qualifies too."""
    n = idx.shape[0]
    core = np.sqrt(rdist[:, k])
    core_r = core * core
    for i in range(n):
        if rdist.shape[1] > k + 1 and rdist[i, k + 1] == rdist[i, k]:
            return True
        chosen = -1
        for j in range(k + 1):
            q = idx[i, j]
            if q == i or core_r[q] > core_r[i]:
                continue
            if chosen < 0:
                chosen = j
            elif rdist[i, j] == rdist[i, chosen]:
                return True
            else:
                break
    return False


@numba.njit(cache=True)
def _find(parent: Array, x: Any) -> Any:
    """The package's Boruvka union-find: root of x, halving the path on the way."""
    x_parent = parent[x]
    while x_parent != x:
        x_grandparent = parent[x_parent]
        parent[x] = x_grandparent
        x = x_parent
        x_parent = x_grandparent
    return x


@numba.njit(cache=True)
def _union(parent: Array, rank: Array, is_component: Array, x: Any, y: Any) -> None:
    """Union by rank, ties: x's root stays the root (the package's)."""
    xr = _find(parent, x)
    yr = _find(parent, y)
    if xr == yr:
        return
    if rank[xr] < rank[yr]:
        parent[xr] = yr
        is_component[xr] = False
    elif rank[xr] > rank[yr]:
        parent[yr] = xr
        is_component[yr] = False
    else:
        rank[xr] += 1
        parent[yr] = xr
        is_component[yr] = False


@numba.njit(cache=True)
def _box_rdist(bounds: Array, a: Any, b: Any, power: float) -> float:
    """Squared distance between the bounding boxes of KD-tree nodes a and b, with the package's arithmetic
    (libm's pow(h, power), power = 2.0 passed at run time so that it is not folded into h * h)."""
    r = 0.0
    for j in range(bounds.shape[2]):
        d1 = bounds[0, a, j] - bounds[1, b, j]
        d2 = bounds[0, b, j] - bounds[1, a, j]
        d = (d1 + abs(d1)) + (d2 + abs(d2))
        r += math.pow(0.5 * d, power)
    return r


@numba.njit(cache=True)
def _box_rdist_fast(bounds: Array, a: Any, b: Any) -> float:
    """`_box_rdist` with h * h for pow(h, 2.0): within a few ulps of it (each term within one), so a
    comparison decided by more than `_near`'s margin is decided as `_box_rdist` decides it."""
    r = 0.0
    for j in range(bounds.shape[2]):
        d1 = bounds[0, a, j] - bounds[1, b, j]
        d2 = bounds[0, b, j] - bounds[1, a, j]
        h = 0.5 * ((d1 + abs(d1)) + (d2 + abs(d2)))
        r += h * h
    return r


@numba.njit(cache=True)
def _near(a: float, b: float) -> bool:
    """Too close to compare with `_box_rdist_fast` (a relative margin far above its few ulps; the
    absolute term covers subnormal sums): recompute with `_box_rdist`."""
    return abs(a - b) <= 1e-12 * max(a, b) + 1e-300


@numba.njit(cache=True)
def _point_box_rdist(x_pos: Array, s: Any, bounds: Array, node: Any) -> float:
    """Squared distance of point s (tree order) to the bounding box of node, summed as point distances are."""
    r = 0.0
    for j in range(x_pos.shape[1]):
        if x_pos[s, j] < bounds[0, node, j]:
            e = bounds[0, node, j] - x_pos[s, j]
        elif x_pos[s, j] > bounds[1, node, j]:
            e = x_pos[s, j] - bounds[1, node, j]
        else:
            e = 0.0
        r += e * e
    return r


@numba.njit(cache=True)
def _boruvka(
    x: Array,
    knn_idx: Array,
    core_r: Array,
    idx_array: Array,
    idx_start: Array,
    idx_end: Array,
    is_leaf: Array,
    radius: Array,
    bounds: Array,
    power: float,
    approximate: bool,
) -> Array:
    """(n - 1, 3) edges [point, neighbour, mutual-reachability distance] in the order the package's
    dual-tree Boruvka adds them, exact or `approximate` (node bounds kept while rounds join components)."""
    n = x.shape[0]
    n_nodes = len(idx_start)
    parent = np.arange(n)
    rank = np.zeros(n, np.int64)
    is_component = np.ones(n, np.bool_)
    comp_point = np.arange(n)
    comp_node = -(np.arange(n_nodes) + 1)
    cand_point = np.full(n, -1)
    cand_nbr = np.full(n, -1)
    cand_dist = np.full(n, _DBL_MAX)
    node_bound = np.full(n_nodes, _DBL_MAX)
    edges = np.empty((n - 1, 3))
    n_edges = 0
    # the points, their squared core distances and components in tree order: leaf loops read memory in turn
    dim = x.shape[1]
    x_pos = x[idx_array]
    core_pos = core_r[idx_array]
    comp_pos = np.empty(n, np.int64)
    # round 1 from the neighbour lists
    for i in range(n):
        for j in range(knn_idx.shape[1]):
            m = knn_idx[i, j]
            if m == i:
                continue
            if core_r[m] <= core_r[i]:
                cand_point[i] = i
                cand_nbr[i] = m
                cand_dist[i] = core_r[i]
                break
    components = np.arange(n)
    # depth first: at most one entry per level and side; each pair with its box distance
    stack = np.empty((4096, 2), np.int64)
    stack_dist = np.empty(4096)
    while True:
        # update_components: add each component's edge, in root order
        for c in components:
            src = cand_point[c]
            snk = cand_nbr[c]
            if src == -1 or snk == -1:
                continue
            if _find(parent, src) == _find(parent, snk):
                cand_point[c] = -1
                cand_nbr[c] = -1
                cand_dist[c] = _DBL_MAX
                continue
            edges[n_edges, 0] = src
            edges[n_edges, 1] = snk
            edges[n_edges, 2] = np.sqrt(cand_dist[c])
            n_edges += 1
            _union(parent, rank, is_component, src, snk)
            cand_dist[c] = _DBL_MAX
            if n_edges == n - 1:
                return edges
        for i in range(n):
            comp_point[i] = _find(parent, i)
        for t in range(n):
            comp_pos[t] = comp_point[idx_array[t]]
        for nd in range(n_nodes - 1, -1, -1):
            if is_leaf[nd]:
                cur = comp_point[idx_array[idx_start[nd]]]
                same = True
                for t in range(idx_start[nd] + 1, idx_end[nd]):
                    if comp_point[idx_array[t]] != cur:
                        same = False
                        break
                if same:
                    comp_node[nd] = cur
            elif comp_node[2 * nd + 1] == comp_node[2 * nd + 2]:
                comp_node[nd] = comp_node[2 * nd + 1]
        n_before = len(components)
        components = np.flatnonzero(is_component)
        if not approximate or len(components) == n_before:
            node_bound[:] = _DBL_MAX
        # dual-tree traversal from (root, root), depth first as the package's recursion
        stack[0, 0] = 0
        stack[0, 1] = 0
        stack_dist[0] = _box_rdist(bounds, 0, 0, power)
        top = 1
        while top > 0:
            top -= 1
            n1 = stack[top, 0]
            n2 = stack[top, 1]
            node_dist = stack_dist[top]
            if _near(node_dist, node_bound[n1]):
                node_dist = _box_rdist(bounds, n1, n2, power)
            if node_dist < node_bound[n1]:
                if comp_node[n1] == comp_node[n2] and comp_node[n1] >= 0:
                    continue
            else:
                continue
            if is_leaf[n1] and is_leaf[n2]:
                upper = 0.0
                lower = _DBL_MAX
                for s in range(idx_start[n1], idx_end[n1]):
                    c1 = comp_pos[s]
                    best = cand_dist[c1]
                    core_s = core_pos[s]
                    if core_s > best:
                        continue  # (the package skips the bounds too)
                    # n2 all in this component, or no point of n2 can beat best (the box distance rounds
                    # below every point distance, rounding being monotonic): the loop would change nothing
                    if c1 == comp_node[n2] or max(_point_box_rdist(x_pos, s, bounds, n2), core_s) >= best:
                        upper = max(upper, best)
                        lower = min(lower, best)
                        continue
                    for t in range(idx_start[n2], idx_end[n2]):
                        if core_pos[t] > best or c1 == comp_pos[t]:
                            continue
                        d = 0.0
                        for j in range(dim):
                            e = x_pos[s, j] - x_pos[t, j]
                            d += e * e
                        mr = max(d, core_s, core_pos[t])
                        if mr < best:
                            best = mr
                            cand_nbr[c1] = idx_array[t]
                            cand_point[c1] = idx_array[s]
                    cand_dist[c1] = best
                    upper = max(upper, best)
                    lower = min(lower, best)
                new_bound = min(upper, lower + 2.0 * (radius[n1] * radius[n1]))
                if new_bound < node_bound[n1]:
                    node_bound[n1] = new_bound
                    nd = n1
                    while nd > 0:
                        par = (nd - 1) // 2
                        b = max(node_bound[2 * par + 1], node_bound[2 * par + 2])
                        if b < node_bound[par]:
                            node_bound[par] = b
                            nd = par
                        else:
                            break
            elif is_leaf[n1] or (not is_leaf[n2] and radius[n2] > radius[n1]):
                left = 2 * n2 + 1
                right = 2 * n2 + 2
                # pushed in reverse: the one visited first goes on top
                d_left = _box_rdist_fast(bounds, n1, left)
                d_right = _box_rdist_fast(bounds, n1, right)
                if _near(d_left, d_right):
                    d_left = _box_rdist(bounds, n1, left, power)
                    d_right = _box_rdist(bounds, n1, right, power)
                if d_left < d_right:
                    first, second, d_first, d_second = left, right, d_left, d_right
                else:
                    first, second, d_first, d_second = right, left, d_right, d_left
                stack[top, 0] = n1
                stack[top, 1] = second
                stack_dist[top] = d_second
                stack[top + 1, 0] = n1
                stack[top + 1, 1] = first
                stack_dist[top + 1] = d_first
                top += 2
            else:
                left = 2 * n1 + 1
                right = 2 * n1 + 2
                d_left = _box_rdist_fast(bounds, left, n2)
                d_right = _box_rdist_fast(bounds, right, n2)
                if _near(d_left, d_right):
                    d_left = _box_rdist(bounds, left, n2, power)
                    d_right = _box_rdist(bounds, right, n2, power)
                if d_left < d_right:
                    first, second, d_first, d_second = left, right, d_left, d_right
                else:
                    first, second, d_first, d_second = right, left, d_right, d_left
                stack[top, 0] = second
                stack[top, 1] = n2
                stack_dist[top] = d_second
                stack[top + 1, 0] = first
                stack[top + 1, 1] = n2
                stack_dist[top + 1] = d_first
                top += 2
    return edges


@numba.njit(cache=True)
def _label(edges: Array) -> Array:
    """(n - 1, 4) single-linkage tree of edges (n - 1, 3) sorted by weight (the package's `label`)."""
    m = edges.shape[0]
    n = m + 1
    parent = np.full(2 * n - 1, -1)
    size = np.zeros(2 * n - 1, np.int64)
    size[:n] = 1
    out = np.empty((m, 4))
    nxt = n
    roots = np.empty(2, np.int64)
    for i in range(m):
        for s in range(2):
            a = np.int64(edges[i, s])
            r = a
            while parent[r] != -1:
                r = parent[r]
            while parent[a] != r and a != r:  # point the path at the root
                up = parent[a]
                parent[a] = r
                a = up
            roots[s] = r
        aa, bb = roots[0], roots[1]
        out[i, 0] = aa
        out[i, 1] = bb
        out[i, 2] = edges[i, 2]
        out[i, 3] = size[aa] + size[bb]
        size[nxt] = size[aa] + size[bb]
        parent[aa] = nxt
        parent[bb] = nxt
        nxt += 1
    return out
