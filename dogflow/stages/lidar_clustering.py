"""Stages 7-9: intensity split of weather noise, HDBSCAN clustering, low-intensity reassignment.

Label conventions for lidar points: >= 0 cluster, NOISE (-1) HDBSCAN noise, UNCLUSTERED (-2) not clustered
(ground, ego box, dropped as weather noise, or — with scope "relevant" — in a linkage group that holds no
point associated with a dynamic radar point, whose clusters are static whatever their labels).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from dogflow.config import LidarClusteringConfig
from dogflow.neighbours import Backend, nearest
from dogflow.stages.association import associate
from dogflow.stages.hdbscan_boruvka import single_linkage
from dogflow.stages.hdbscan_tree import labels_from_linkage

Array = np.ndarray
NOISE = -1
UNCLUSTERED = -2

# 13 of the 26 voxel neighbour offsets (the other 13 are their negatives)
_HALF_OFFSETS = np.array(
    [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1) if (dx, dy, dz) > (0, 0, 0)]
)


def is_high_intensity(intensity: Array, threshold: float) -> Array:
    """(N,) bool: the points of P_high, intensity at or above δ_intensity (`threshold`); the one place the
    threshold is compared, so a point exactly at it is high everywhere."""
    return intensity >= threshold


def split_intensity(
    intensity: Array, candidate: Array, noise_associated: Array, threshold: float
) -> tuple[Array, Array]:
    """Stage 7. intensity (N,), candidate (N,) bool (non-ground, outside the ego box), noise_associated (N,)
    bool (a dynamic radar point within the noise radius). Returns (cluster_input, low) (N,) bool: the
    clustering input P_high ∪ (P_low ∩ associated), and the low-intensity rest that may be reassigned."""
    high = is_high_intensity(intensity, threshold)
    cluster_input = candidate & (high | noise_associated)
    return cluster_input, candidate & ~cluster_input


def linkage_groups(points_m: Array, linkage_m: float) -> Array:
    """(N,) int64 group of each point: components of occupied voxels of edge `linkage_m`, 26-connected.
    Two points closer than `linkage_m` are always in one group (they lie in the same or adjacent voxels)."""
    if len(points_m) == 0:
        return np.zeros(0, np.int64)
    cell = np.floor(points_m / linkage_m).astype(np.int64)
    cell -= cell.min(axis=0) - 1  # >= 1, so neighbours never go negative
    dims = cell.max(axis=0) + 2
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    voxels, inverse = np.unique(key, return_inverse=True)
    vx = voxels // (dims[1] * dims[2])
    vy = (voxels // dims[2]) % dims[1]
    vz = voxels % dims[2]
    rows, cols = [], []
    for dx, dy, dz in _HALF_OFFSETS:
        nkey = ((vx + dx) * dims[1] + (vy + dy)) * dims[2] + (vz + dz)
        pos = np.searchsorted(voxels, nkey)
        pos = np.minimum(pos, len(voxels) - 1)
        hit = voxels[pos] == nkey
        rows.append(np.flatnonzero(hit))
        cols.append(pos[hit])
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    nv = len(voxels)
    graph = coo_matrix((np.ones(len(r)), (r, c)), shape=(nv, nv))
    _, comp = connected_components(graph, directed=False)
    return comp[inverse].astype(np.int64)


# exact memo of HDBSCAN labels by the content of its input: sweeps over settings that do not change the
# clustering input (radar thresholds, association, vote, Chamfer) and reruns of a frame get them for free
_MEMO: OrderedDict[tuple[object, ...], Array] = OrderedDict()
_MEMO_SIZE = 8


def _hdbscan_labels(features: Array, config: LidarClusteringConfig, anchor: bool) -> Array:
    """(n,) int64 HDBSCAN labels of features (n, d) float64; memoised by content (bit-identical results)."""
    x = np.ascontiguousarray(features, np.float64)
    key = (
        hashlib.sha256(x.tobytes()).hexdigest(),
        x.shape,
        config.min_cluster_size,
        config.min_samples,
        config.cluster_selection_epsilon_m,
        config.extraction,
        config.spanning_tree,
        anchor,
    )
    if key in _MEMO:
        _MEMO.move_to_end(key)
        return _MEMO[key].copy()
    labels = _hdbscan_fit(x, config, anchor)
    _MEMO[key] = labels.copy()
    if len(_MEMO) > _MEMO_SIZE:
        _MEMO.popitem(last=False)
    return labels


def _hdbscan_fit(features: Array, config: LidarClusteringConfig, anchor: bool) -> Array:
    import hdbscan

    n = len(features)
    size = max(config.min_cluster_size, config.min_samples or config.min_cluster_size)
    if n < size:
        return np.full(n, NOISE, np.int64)
    x = features
    if anchor:
        # a tight far-away blob stands in for the rest of the scene, so each real group is a child of
        # the root (selectable by EOM) as it is when everything is clustered
        # (a plain, loose line of 4x the minimum size: a minimal tight blob makes EOM split real groups)
        far = np.abs(features).max() + 1e4
        blob = np.full((4 * size, features.shape[1]), far)
        blob[:, 0] += 0.1 * np.arange(4 * size)
        x = np.vstack([features, blob])
    # the package drops non-finite rows and uses Prim's tree above 60 dimensions: only finite, low-dimensional
    # input takes the compiled path (the spanning tree of `spanning_tree`, compiled or with
    # hdbscan_boruvka.USE_COMPILED off the package's routine, then the compiled extraction)
    compiled = config.extraction == "compiled" and x.shape[1] <= 60 and bool(np.isfinite(x).all())
    approximate = config.spanning_tree == "approximate"
    linkage = None
    if compiled:
        linkage = single_linkage(x, config.min_samples or config.min_cluster_size, approximate)
    if linkage is not None:
        labels = labels_from_linkage(linkage, config.min_cluster_size, config.cluster_selection_epsilon_m)
    else:  # the reference, non-finite or > 60-D input, or an `hdbscan` without the private routine
        labels = hdbscan.HDBSCAN(
            min_cluster_size=config.min_cluster_size,
            min_samples=config.min_samples,
            cluster_selection_epsilon=config.cluster_selection_epsilon_m,
            approx_min_span_tree=approximate,
            core_dist_n_jobs=1,
        ).fit_predict(x)
    labels = np.asarray(labels[:n], np.int64)
    if anchor:  # renumber densely after dropping the anchor's own cluster
        used = np.unique(labels[labels >= 0])
        remap = np.full(int(labels.max()) + 2 if len(used) else 1, NOISE, np.int64)
        remap[used] = np.arange(len(used))
        labels = np.where(labels >= 0, remap[np.maximum(labels, 0)], NOISE)
    return labels


def clustering_features(points_m: Array, intensity: Array, idx: Array, use_intensity: bool) -> Array:
    """(len(idx), 3 or 4) float64 C-contiguous HDBSCAN features of the points idx: x, y, z in m, and with
    `use_intensity` their intensity as a fourth coordinate (`use_intensity_feature`)."""
    features = points_m[idx].astype(np.float64, copy=False)
    if use_intensity:
        features = np.column_stack([features, intensity[idx].astype(np.float64)])
    return np.ascontiguousarray(features)


def cluster_lidar(
    points_m: Array, intensity: Array, cluster_input: Array, seed: Array, config: LidarClusteringConfig
) -> Array:
    """Stage 8. (N,) int64 labels (>= 0 cluster, NOISE, UNCLUSTERED).

    points_m (N, 3), intensity (N,), cluster_input (N,) bool, seed (N,) bool: input points whose cluster
    can be dynamic (associated with a dynamic radar point, directly or through a reassigned point).
    scope "all": HDBSCAN on every input point. scope "relevant": only on the points of the linkage groups
    holding a seed that lie within `reach_m` of a seed (a group larger than that window is cut: the one
    approximation of this path, measured by the benchmark); when those groups hold more than
    `full_fraction` of the input, everything is clustered as with "all" (exact, no faster).
    """
    labels = np.full(len(points_m), UNCLUSTERED, np.int64)
    idx = np.flatnonzero(cluster_input)
    if config.scope == "relevant":
        if not (seed & cluster_input).any():
            return labels
        groups = linkage_groups(points_m[idx], config.group_linkage_m)
        keep = np.isin(groups, np.unique(groups[seed[idx]]))
        if keep.mean() > config.full_fraction:  # most of the scene matters: cluster everything, exactly
            return cluster_lidar(points_m, intensity, cluster_input, seed, replace(config, scope="all"))
        idx = idx[keep]
        seeds = points_m[idx[seed[idx]]]
        dist, _ = nearest(points_m[idx], seeds, config.reach_m)
        idx = idx[dist < config.reach_m]
    features = clustering_features(points_m, intensity, idx, config.use_intensity_feature)
    labels[idx] = _hdbscan_labels(features, config, anchor=config.scope == "relevant")
    return labels


def nearest_input(
    points_m: Array,
    low: Array,
    cluster_input: Array,
    radius_m: float,
    backend: Backend = "kdtree",
    workers: int = 1,
) -> Array:
    """(N,) int64: for each low point the nearest cluster-input point strictly within radius_m, else -1."""
    out = np.full(len(points_m), -1, np.int64)
    lo = np.flatnonzero(low)
    inp = np.flatnonzero(cluster_input)
    if len(lo) == 0 or len(inp) == 0 or radius_m <= 0:
        return out
    j, _ = associate(points_m[lo], np.full(len(lo), radius_m), points_m[inp], backend, workers)
    out[lo] = np.where(j >= 0, inp[np.maximum(j, 0)], -1)
    return out


def reassign_low(labels: Array, nearest_input_idx: Array) -> Array:
    """Stage 9. (N,) int64 labels with each low point joining the label of its nearest input point
    (cluster or noise, Alg. 1); low points with none stay UNCLUSTERED."""
    out = labels.copy()
    has = nearest_input_idx >= 0
    out[has] = labels[nearest_input_idx[has]]
    return out
