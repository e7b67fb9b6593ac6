"""Stages 10-12: majority vote, Chamfer disambiguation of candidate velocities, flow assembly."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from dogflow.config import PropagationConfig
from dogflow.frame import transform_points
from dogflow.neighbours import Backend, nearest_distances

Array = np.ndarray

USE_COMPILED = True  # `point_tables` by its numba kernel, else (the reference) numpy gathers


def majority_vote(
    labels: Array, radar_idx: Array, radar_dynamic: Array, fraction: float
) -> tuple[Array, Array]:
    """Stage 10. labels (N,) int64 lidar clusters (< 0 = none), radar_idx (N,) int64 associated radar point
    (-1 none), radar_dynamic (M,) bool. Over the unique radar points associated with each cluster, the cluster
    is dynamic when more than `fraction` of them are dynamic (a tie is static; noise is never dynamic).
    Returns (dynamic (C,) bool, counts (C, 2) int64 = [dynamic, total]) for clusters 0..C-1."""
    c = int(labels.max()) + 1 if len(labels) and labels.max() >= 0 else 0
    counts = np.zeros((c, 2), np.int64)
    sel = (labels >= 0) & (radar_idx >= 0)
    if c == 0 or not sel.any():
        return np.zeros(c, bool), counts
    m = len(radar_dynamic)
    key = np.unique(labels[sel] * m + radar_idx[sel])
    cl, r = key // m, key % m
    counts[:, 1] = np.bincount(cl, minlength=c)
    counts[:, 0] = np.bincount(cl, weights=radar_dynamic[r], minlength=c).astype(np.int64)
    return counts[:, 0] > fraction * counts[:, 1], counts


@dataclass(frozen=True, eq=False)
class Candidates:
    """Stage 11 inputs/outputs. cluster (Q,) int64, velocity_mps (Q, 3) float64: the unique candidate
    velocities of each dynamic cluster, sorted by (cluster, vx, vy, vz); cost (Q,) float64 Chamfer cost
    (nan where the cluster had a single candidate); chosen (C,) int64 row of the chosen candidate (-1 none);
    velocity_mps per cluster: (C, 3) float64 the chosen velocity (zeros where none)."""

    cluster: Array
    velocity_mps: Array
    cost: Array
    chosen: Array
    cluster_velocity_mps: Array

    @property
    def count(self) -> Array:
        """(C,) int64 candidates per cluster."""
        return np.bincount(self.cluster, minlength=len(self.chosen)).astype(np.int64)


def candidate_velocities(
    labels: Array,
    radar_idx: Array,
    cluster_dynamic: Array,
    radar_velocity_mps: Array,
    radar_dynamic: Array,
    include_static: bool,
) -> tuple[Array, Array]:
    """Unique velocities of the radar points associated with each dynamic cluster.

    radar_velocity_mps (M, 3): the cluster velocity of each dynamic radar point (zero if its cluster was
    dropped or rejected), zero for static ones. Static radar points give the zero vector only with
    `include_static`. Returns (cluster (Q,) int64, velocity (Q, 3)) sorted lexicographically."""
    sel = (labels >= 0) & (radar_idx >= 0)
    sel[sel] = cluster_dynamic[labels[sel]]
    if not include_static:
        sel[sel] = radar_dynamic[radar_idx[sel]]
    if not sel.any():
        return np.zeros(0, np.int64), np.zeros((0, 3))
    # each (cluster, radar point) once first: a point's velocity is its radar point's, so the rows of the
    # repeats are repeats (an integer unique is far cheaper than one over float rows)
    m = len(radar_velocity_mps)
    key = np.unique(labels[sel] * m + radar_idx[sel])
    rows = np.unique(np.column_stack([(key // m).astype(np.float64), radar_velocity_mps[key % m]]), axis=0)
    return rows[:, 0].astype(np.int64), rows[:, 1:]


def object_flow(points_m: Array, velocity_mps: Array, ego_motion: Array, dt_s: float, compose: str) -> Array:
    """(N, 3) float64 flow of points moving with velocity_mps (N, 3) (absolute, ego axes), incl. ego motion.
    "rigid": M (p + v Δt) - p (OpenSceneFlow convention); "additive": (M p - p) + v Δt."""
    if compose == "rigid":
        return transform_points(ego_motion, points_m + velocity_mps * dt_s) - points_m
    return transform_points(ego_motion, points_m) - points_m + velocity_mps * dt_s


def disambiguate(
    points_m: Array,
    labels: Array,
    n_clusters: int,
    cand_cluster: Array,
    cand_velocity_mps: Array,
    next_points_m: Array,
    ego_motion: Array,
    dt_s: float,
    config: PropagationConfig,
    backend: Backend = "kdtree",
    workers: int = 1,
) -> Candidates:
    """Stage 11. Clusters with one candidate take it; with several, each candidate moves the cluster to
    p + flow (in the next ego frame) and the one with the smallest one-way Chamfer cost against
    next_points_m (the next scan's non-ground points) wins; a tie keeps the first in sort order."""
    q = len(cand_cluster)
    cost = np.full(q, np.nan)
    chosen = np.full(n_clusters, -1, np.int64)
    counts = np.bincount(cand_cluster, minlength=n_clusters)
    first = np.searchsorted(cand_cluster, np.arange(n_clusters))
    single = counts == 1
    chosen[single] = first[single]
    multi_rows = np.flatnonzero(counts[cand_cluster] > 1)
    if len(multi_rows):
        # one query block per (cluster, candidate): the cluster's points moved by that candidate
        multi_clusters = np.flatnonzero(counts > 1)
        in_multi = np.zeros(n_clusters, bool)
        in_multi[multi_clusters] = True
        member = np.flatnonzero((labels >= 0) & in_multi[np.maximum(labels, 0)])
        order = member[np.argsort(labels[member], kind="stable")]  # by cluster, then point index
        sizes = np.bincount(labels[member], minlength=n_clusters)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        rep = sizes[cand_cluster[multi_rows]]
        row_of = np.repeat(multi_rows, rep)
        offs = np.arange(len(row_of)) - np.repeat(np.cumsum(rep) - rep, rep)
        pidx = order[starts[cand_cluster[row_of]] + offs]
        p = points_m[pidx]
        moved = p + object_flow(p, cand_velocity_mps[row_of], ego_motion, dt_s, config.flow_compose)
        d = nearest_distances(moved, next_points_m, backend, workers)
        per = d**2 if config.chamfer_squared else d
        cost[multi_rows] = np.bincount(row_of, weights=per, minlength=q)[multi_rows]
        for_min = np.where(np.isnan(cost), np.inf, cost)
        # first row of the minimum cost within each cluster (rows are sorted by cluster)
        best = np.full(n_clusters, np.inf)
        np.minimum.at(best, cand_cluster[multi_rows], for_min[multi_rows])
        is_best = np.zeros(q, bool)
        is_best[multi_rows] = for_min[multi_rows] == best[cand_cluster[multi_rows]]
        best_rows = np.flatnonzero(is_best)
        first_best = np.full(n_clusters, q, np.int64)
        np.minimum.at(first_best, cand_cluster[best_rows], best_rows)
        chosen[multi_clusters] = first_best[multi_clusters]
    velocity = np.zeros((n_clusters, 3))
    has = chosen >= 0
    velocity[has] = cand_velocity_mps[chosen[has]]
    return Candidates(cand_cluster, cand_velocity_mps, cost, chosen, velocity)


def point_tables(labels: Array, cluster_dynamic: Array, cluster_velocity_mps: Array) -> tuple[Array, Array]:
    """Stage 12's per-point tables: (dynamic (N,) bool, velocity (N, 3) float64) of each lidar point from
    its cluster labels (N,) int64: a dynamic cluster's flag and velocity (cluster_dynamic (C,) bool,
    cluster_velocity_mps (C, 3)); False and zero for static clusters and unclustered points (label < 0).
    One compiled pass (USE_COMPILED), else numpy gathers from tables with a last row for "no cluster"."""
    if USE_COMPILED:
        return _point_tables_kernel(
            np.ascontiguousarray(labels, np.int64),
            np.ascontiguousarray(cluster_dynamic, np.bool_),
            np.ascontiguousarray(cluster_velocity_mps, np.float64),
        )
    row = np.where(labels >= 0, labels, len(cluster_dynamic))
    dynamic_of = np.append(cluster_dynamic, False)
    velocity_of = np.zeros((len(cluster_dynamic) + 1, 3))
    velocity_of[:-1][cluster_dynamic] = cluster_velocity_mps[cluster_dynamic]
    return dynamic_of[row], velocity_of[row]


@numba.njit(cache=True)
def _point_tables_kernel(labels: Array, cluster_dynamic: Array, velocity_of: Array) -> tuple[Array, Array]:
    """`point_tables` point by point (values copied, never computed)."""
    n = labels.shape[0]
    dynamic = np.zeros(n, np.bool_)
    velocity = np.zeros((n, 3))
    for k in range(n):
        c = labels[k]
        if c >= 0 and cluster_dynamic[c]:
            dynamic[k] = True
            for a in range(3):
                velocity[k, a] = velocity_of[c, a]
    return dynamic, velocity


def assemble_flow(
    points_m: Array, point_velocity_mps: Array, dynamic: Array, ego_motion: Array, dt_s: float, compose: str
) -> Array:
    """Stage 12. (N, 3) float64 flow: object flow of dynamic points (their cluster's velocity), ego-motion
    flow M p - p elsewhere (OpenSceneFlow convention: the flow includes the ego motion).

    One compiled pass over the points with `object_flow`'s arithmetic, operation for operation (its
    numpy form with v = 0 for static points is the reference: `test_compiled_assembly_is_object_flow_...`)."""
    return _assemble_kernel(
        np.ascontiguousarray(points_m, np.float64),
        np.ascontiguousarray(point_velocity_mps, np.float64),
        np.ascontiguousarray(dynamic, np.bool_),
        np.ascontiguousarray(ego_motion, np.float64),
        float(dt_s),
        compose == "rigid",
    )


@numba.njit(cache=True)
def _assemble_kernel(
    points: Array, velocity: Array, dynamic: Array, m: Array, dt: float, rigid: bool
) -> Array:
    """`object_flow(points, where(dynamic, velocity, 0), m, dt, compose)` point by point: the same products
    and sums in the same order as `transform_points` ((r0 x + r1 y) + r2 z) + t, no fused multiply-add."""
    n = points.shape[0]
    out = np.empty((n, 3))
    q = np.empty(3)
    for k in range(n):
        for a in range(3):
            v = velocity[k, a] if dynamic[k] else 0.0
            q[a] = points[k, a] + v * dt if rigid else points[k, a]
        for a in range(3):
            moved = m[a, 0] * q[0] + m[a, 1] * q[1] + m[a, 2] * q[2] + m[a, 3]
            if rigid:
                out[k, a] = moved - points[k, a]
            else:
                v = velocity[k, a] if dynamic[k] else 0.0
                out[k, a] = moved - points[k, a] + v * dt
    return out
