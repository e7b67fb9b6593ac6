"""HDBSCAN labels from a single-linkage tree, extracted compiled.

The package's fit is two parts: the Boruvka spanning tree of the mutual-reachability graph turned into a
single-linkage tree (`hdbscan_boruvka.single_linkage`, exact or approximate, compiled, with the package's
routine as its reference), then cluster extraction (replaced here: `labels_from_linkage`). The extraction
follows the package's definition step by step, with its arithmetic and its orders, so the labels are the
package's bit for bit (test `tests/dogflow/test_hdbscan_tree.py` against `hdbscan.HDBSCAN(...).fit_predict`):

1. condense: walk the single-linkage tree breadth-first from the root (left child first); a split whose
   sides both hold >= min_cluster_size points makes two new clusters (numbered in walk order), a smaller
   side drops out as points (its subtree's points in breadth-first order), each row carrying
   λ = 1 / distance (inf at distance 0) and the child's size;
2. stability of each cluster: Σ (λ_row - λ_birth) · size over its rows, in row order, float64;
3. excess of mass, clusters from the highest number down: a cluster whose children's stabilities sum
   (accumulated in float32, as the package does) to more than its own is replaced by them (and passes that
   sum up), otherwise it is selected and its descendants are not;
4. cluster_selection_epsilon ε > 0: a selected cluster born below ε (1 / λ_birth < ε) is replaced by its
   first ancestor born above ε (or by its ancestor just below the root);
5. each point takes the label of its nearest selected ancestor (selected clusters numbered in id order),
   -1 where there is none.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

Array = np.ndarray


def labels_from_linkage(linkage: Array, min_cluster_size: int, epsilon: float) -> Array:
    """(n,) int64 HDBSCAN labels (EOM selection, -1 noise) of the single-linkage tree (n - 1, 4)."""
    parent, child, lam, size = _condense(np.ascontiguousarray(linkage, np.float64), int(min_cluster_size))
    return _select_and_label(parent, child, lam, size, len(linkage) + 1, float(epsilon))


@numba.njit(cache=True)
def _drop_out(
    linkage: Array,
    sub_root: Any,
    cluster: Any,
    lam: float,
    n: int,
    queue: Array,
    ignore: Array,
    rows: tuple[Array, Array, Array, Array],
    pos: int,
) -> int:
    """Rows (cluster, point, λ, 1) for the points under sub_root in breadth-first order; marks the subtree
    done. Returns the next free row."""
    parent, child, lam_out, size = rows
    queue[0] = sub_root
    head, tail = 0, 1
    while head < tail:
        node = queue[head]
        head += 1
        ignore[node] = True
        if node < n:
            parent[pos], child[pos], lam_out[pos], size[pos] = cluster, node, lam, 1
            pos += 1
        else:
            queue[tail] = np.int64(linkage[node - n, 0])
            queue[tail + 1] = np.int64(linkage[node - n, 1])
            tail += 2
    return pos


@numba.njit(cache=True)
def _condense(linkage: Array, min_cluster_size: int) -> tuple[Array, Array, Array, Array]:
    """Condensed tree rows (parent, child, λ, child size), in the package's row order."""
    m = linkage.shape[0]
    n = m + 1
    root = 2 * m
    order = np.empty(2 * m + 1, np.int64)  # breadth-first order of every node, left child first
    order[0] = root
    head, tail = 0, 1
    while head < tail:
        node = order[head]
        head += 1
        if node >= n:
            order[tail] = np.int64(linkage[node - n, 0])
            order[tail + 1] = np.int64(linkage[node - n, 1])
            tail += 2
    relabel = np.empty(2 * m + 1, np.int64)
    relabel[root] = n
    next_label = n + 1
    ignore = np.zeros(2 * m + 1, np.bool_)
    queue = np.empty(2 * m + 1, np.int64)
    rows = (
        np.empty(2 * n, np.int64),
        np.empty(2 * n, np.int64),
        np.empty(2 * n, np.float64),
        np.empty(2 * n, np.int64),
    )
    parent, child, lam_out, size = rows
    pos = 0
    for k in range(2 * m + 1):
        node = order[k]
        if ignore[node] or node < n:
            continue
        left = np.int64(linkage[node - n, 0])
        right = np.int64(linkage[node - n, 1])
        d = linkage[node - n, 2]
        lam = 1.0 / d if d > 0.0 else np.inf
        left_count = np.int64(linkage[left - n, 3]) if left >= n else 1
        right_count = np.int64(linkage[right - n, 3]) if right >= n else 1
        here = relabel[node]
        if left_count >= min_cluster_size and right_count >= min_cluster_size:
            relabel[left] = next_label
            parent[pos], child[pos], lam_out[pos], size[pos] = here, next_label, lam, left_count
            relabel[right] = next_label + 1
            parent[pos + 1], child[pos + 1], lam_out[pos + 1], size[pos + 1] = (
                here,
                next_label + 1,
                lam,
                right_count,
            )
            next_label += 2
            pos += 2
        elif left_count < min_cluster_size and right_count < min_cluster_size:
            pos = _drop_out(linkage, left, here, lam, n, queue, ignore, rows, pos)
            pos = _drop_out(linkage, right, here, lam, n, queue, ignore, rows, pos)
        elif left_count < min_cluster_size:
            relabel[right] = here
            pos = _drop_out(linkage, left, here, lam, n, queue, ignore, rows, pos)
        else:
            relabel[left] = here
            pos = _drop_out(linkage, right, here, lam, n, queue, ignore, rows, pos)
    return parent[:pos].copy(), child[:pos].copy(), lam_out[:pos].copy(), size[:pos].copy()


@numba.njit(cache=True)
def _select_and_label(parent: Array, child: Array, lam: Array, size: Array, n: int, epsilon: float) -> Array:
    """Stability, EOM selection, the ε rule and the labels of n points (steps 2-5 of the module doc).
    Clusters are indexed c - n (0 = root); a child's id is always larger than its parent's."""
    n_clusters = parent.max() - n + 1
    up = np.full(n_clusters, -1, np.int64)  # parent cluster
    birth = np.zeros(n_clusters)  # λ at which the cluster appears (0 for the root)
    first = np.full(n_clusters, -1, np.int64)  # children, in row order
    second = np.full(n_clusters, -1, np.int64)
    for r in range(len(parent)):
        if child[r] >= n:
            c, p = child[r] - n, parent[r] - n
            up[c] = p
            birth[c] = lam[r]
            if first[p] < 0:
                first[p] = c
            else:
                second[p] = c
    stability = np.zeros(n_clusters)
    for r in range(len(parent)):
        p = parent[r] - n
        stability[p] += (lam[r] - birth[p]) * size[r]
    own = np.zeros(n_clusters, np.bool_)  # selected when its own turn came
    for c in range(n_clusters - 1, 0, -1):
        below = np.float32(0.0)
        if first[c] >= 0:
            below = np.float32(np.float64(below) + stability[first[c]])
        if second[c] >= 0:
            below = np.float32(np.float64(below) + stability[second[c]])
        if np.float64(below) > stability[c]:
            stability[c] = np.float64(below)
        else:
            own[c] = True
    selected = np.zeros(n_clusters, np.bool_)
    blocked = np.zeros(n_clusters, np.bool_)  # an ancestor was selected at its turn
    for c in range(1, n_clusters):
        blocked[c] = blocked[up[c]] or own[up[c]]
        selected[c] = own[c] and not blocked[c]
    if epsilon != 0.0 and n_clusters > 1:
        eom = selected.copy()
        selected[:] = False
        for c in range(1, n_clusters):
            if not eom[c]:
                continue
            if 1.0 / birth[c] < epsilon:
                cur = c
                while True:
                    p = up[cur]
                    if p == 0:
                        break
                    if 1.0 / birth[p] > epsilon:
                        cur = p
                        break
                    cur = p
                selected[cur] = True
            else:
                selected[c] = True
    number = np.full(n_clusters, -1, np.int64)
    k = 0
    for c in range(1, n_clusters):
        if selected[c]:
            number[c] = k
            k += 1
    owner = np.full(n_clusters, -1, np.int64)  # label of the nearest selected ancestor (or itself)
    for c in range(1, n_clusters):
        owner[c] = number[c] if selected[c] else owner[up[c]]
    labels = np.full(n, -1, np.int64)
    for r in range(len(parent)):
        if child[r] < n:
            labels[child[r]] = owner[parent[r] - n]
    return labels
