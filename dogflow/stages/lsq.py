"""Stage 4: per-cluster 3D velocity by bounded least squares (paper Eq. 4), with a conditioning figure.

For cluster k the rows are A_j = u_j (line of sight in ego axes) and b_j = v_comp,j, so A v = b with v the
cluster's velocity in ego axes. The reference solver is `scipy.optimize.lsq_linear` on every cluster: it
returns the minimum-norm unbounded solution `numpy.linalg.lstsq(A, b, rcond=-1)` whenever that lies within
the bounds, and iterates (trf or bvls) otherwise. The batched solver computes that same solution with the
same LAPACK routine (gelsd, through numpy's own batched lstsq kernel) for all clusters of one size in one
call — the same arithmetic on the same matrices, so bit-identical — and solves only the clusters whose
unbounded solution leaves the bounds iteratively, with the routine `lsq_linear` itself hands them to (trf
or bvls, started from that unbounded solution, which the batch already has: `_bounded_from`). The
conditioning figures come from one batched SVD (clusters bucketed by size and zero-padded: zero rows change
neither the singular values nor the right singular vectors), the same on both paths.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.linalg import _umath_linalg
from scipy.optimize import lsq_linear

from dogflow.config import VelocityConfig

try:  # the iterations `lsq_linear` runs once its unbounded solution leaves the bounds (private modules)
    from scipy.optimize._lsq.bvls import bvls as _bvls
    from scipy.optimize._lsq.trf_linear import trf_linear as _trf_linear
except ImportError:  # pragma: no cover - another scipy layout: `lsq_linear` itself
    _bvls = _trf_linear = None

Array = np.ndarray


@dataclass(frozen=True, eq=False)
class ClusterVelocities:
    """Stage 4 output for K clusters (labels 0..K-1).

    velocity_mps: (K, 3) float64 estimate in ego axes. size: (K,) int64 points per cluster.
    singular_values: (K, 3) float64 of A, descending (zero where the cluster has fewer than 3 rows).
    rank: (K,) int64 numerical rank (numpy's matrix_rank rule, cut eps max(rows, 3) σ1; the solve keeps
    directions down to eps σ1, so a reported rank 2 can still carry a third direction of huge noise gain).
    condition: (K,) float64 σ1/σ3 (inf when rank < 3): how much worse
    the least-observed direction is than the best. noise_gain: (K, 3) float64 standard deviation of the
    estimate along (radial, lateral, vertical) of the cluster centroid, per 1 m/s of Doppler noise
    (inf where unobservable): lateral velocity is unobservable when noise_gain[:, 1] is large.
    bound_active: (K,) bool the unbounded solution left the bounds (exact bounded solve used).
    rejected: (K,) bool the solution exceeded max_speed_mps and was set to zero.
    """

    velocity_mps: Array
    size: Array
    singular_values: Array
    rank: Array
    condition: Array
    noise_gain: Array
    bound_active: Array
    rejected: Array

    @staticmethod
    def empty() -> ClusterVelocities:
        z3 = np.zeros((0, 3))
        zi = np.zeros(0, np.int64)
        zb = np.zeros(0, bool)
        return ClusterVelocities(z3, zi, z3, zi, np.zeros(0), z3, zb, zb)


def _bucketed_svd(rows: Array, labels: Array, k: int) -> tuple[Array, Array]:
    """Singular values (K, 3) descending and Vᵀ (K, 3, 3) (rows = right singular vectors) of each
    cluster's A."""
    order = np.argsort(labels, kind="stable")
    sizes = np.bincount(labels, minlength=k)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    sv = np.zeros((k, 3))
    vt_all = np.zeros((k, 3, 3))
    bucket = np.maximum(np.ceil(np.log2(np.maximum(sizes, 1))).astype(np.int64), 2)
    for level in np.unique(bucket):
        members = np.flatnonzero(bucket == level)
        width = int(1 << int(level))
        pos = np.arange(width)
        valid = pos[None, :] < sizes[members, None]
        src = order[np.minimum(starts[members, None] + pos[None, :], len(order) - 1)]
        a = np.where(valid[..., None], rows[src], 0.0)  # (B, width, 3)
        s, vt = np.linalg.svd(a, full_matrices=False)[1:]  # s (B, 3), vt (B, 3, 3)
        sv[members] = s
        vt_all[members] = vt
    return sv, vt_all


def min_norm_solutions(rows: Array, b: Array, labels: Array, k: int) -> Array:
    """(K, 3) float64 `numpy.linalg.lstsq(A_k, b_k, rcond=-1)[0]` of every cluster k, bit for bit: the
    clusters of one size m go through numpy's lstsq kernel (LAPACK gelsd, one call per matrix) as one
    stacked (B, m, 3) array. rows (M, 3), b (M,), labels (M,) in 0..K-1, every cluster non-empty; a
    cluster's rows in their order in the input (as a stable sort by label gives them)."""
    order = np.argsort(labels, kind="stable")
    sizes = np.bincount(labels, minlength=k)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    x = np.zeros((k, 3))
    for m in np.unique(sizes):
        members = np.flatnonzero(sizes == m)
        src = order[starts[members, None] + np.arange(m)[None, :]]  # (B, m)
        with np.errstate(invalid="raise", over="ignore", divide="ignore", under="ignore"):
            sol = _umath_linalg.lstsq(rows[src], b[src][..., None], -1.0, signature="ddd->ddid")[0]
        x[members] = sol[..., 0]
    return x


_TOL = 1e-10  # lsq_linear's default tol


def _bounded_from(a: Array, b: Array, x_lsq: Array, lb: Array, ub: Array, method: str) -> Array:
    """(n,) `lsq_linear(a, b, bounds=(lb, ub), method=method).x` of a problem whose unbounded solution
    x_lsq (`lstsq(a, b, rcond=-1)[0]` bit for bit) lies outside the bounds: the solver `lsq_linear` calls
    then, with the arguments it passes (tol 1e-10, exact dense solver, no iteration limit, silent), without
    its input checks and its own lstsq. a (m, n) float64 C-contiguous, b (m,), lb, ub (n,) float64."""
    if method == "trf" and _trf_linear is not None:
        return np.asarray(_trf_linear(a, b, x_lsq, lb, ub, _TOL, "exact", None, None, 0).x)
    if method == "bvls" and _bvls is not None:
        return np.asarray(_bvls(a, b, x_lsq, lb, ub, _TOL, None, 0).x)
    return np.asarray(lsq_linear(a, b, bounds=(lb, ub), method=method).x)


def median_ratio_rhs(vector_mps: Array, los_radar: Array) -> Array:
    """(M,) float64 right-hand side of the released code: per detection, the median over x, y, z of the
    compensated vrel vector (M, 3) divided by its line of sight u (M, 3) + 1e-7 (radar frame), in float32.
    Equals v_comp when vrel is parallel to u; the median keeps a component with u near 0 out."""
    ratio = vector_mps.astype(np.float32) / (los_radar.astype(np.float32) + np.float32(1e-7))
    return np.median(ratio, axis=1).astype(np.float64)


def frame_axes(centroid: Array) -> Array:
    """(K, 3, 3) rows = radial (horizontal), lateral, vertical unit vectors of each cluster centroid."""
    k = len(centroid)
    radial = centroid.copy()
    radial[:, 2] = 0.0
    n = np.linalg.norm(radial, axis=1, keepdims=True)
    radial = np.where(n > 1e-9, radial / np.maximum(n, 1e-9), np.array([1.0, 0.0, 0.0]))
    up = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (k, 3))
    lateral = np.cross(up, radial)
    return np.stack([radial, lateral, up], axis=1)


def estimate_velocities(
    los_ego: Array, v_comp_mps: Array, labels: Array, points_m: Array, config: VelocityConfig
) -> ClusterVelocities:
    """Stage 4. los_ego (M, 3), v_comp_mps (M,) right-hand side, m/s, labels (M,) int64 (-1 = not in a
    cluster), points_m (M, 3).

    Returns one velocity per cluster 0..K-1 with K = labels.max() + 1; every cluster has at least one row.
    """
    k = int(labels.max()) + 1 if len(labels) and labels.max() >= 0 else 0
    if k == 0:
        return ClusterVelocities.empty()
    member = labels >= 0
    lab = labels[member]
    rows = los_ego[member]
    rhs = v_comp_mps[member]
    pts = points_m[member]
    # solved in the units of the config's frame length (m/frame) when it has one, else in m/s
    scale = 1.0 if config.frame_s is None else float(config.frame_s)
    rhs = rhs * scale
    lb = np.asarray(config.lower_mps, float) * scale
    ub = np.asarray(config.upper_mps, float) * scale
    sizes = np.bincount(lab, minlength=k).astype(np.int64)
    sv, vt = _bucketed_svd(rows, lab, k)
    cut = np.finfo(np.float64).eps * np.maximum(sizes, 3)[:, None] * sv[:, :1]
    rank = (sv > cut).sum(axis=1).astype(np.int64)
    order = np.argsort(lab, kind="stable")
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])

    def bounded_solve(c: int) -> tuple[Array, bool]:
        sel = order[starts[c] : starts[c] + sizes[c]]
        res = lsq_linear(rows[sel], rhs[sel], bounds=(lb, ub), method=config.method)
        return res.x, res.status != 3  # 3 = unbounded solution inside the bounds

    velocity = np.zeros((k, 3))
    bound_active = np.zeros(k, bool)
    if config.solver == "per_cluster":
        for c in range(k):
            velocity[c], bound_active[c] = bounded_solve(c)
    else:
        velocity = min_norm_solutions(rows, rhs, lab, k)
        # lsq_linear's own test of its unbounded solution (bounds inclusive)
        bound_active = ~np.all((velocity >= lb) & (velocity <= ub), axis=1)
        for ci in np.flatnonzero(bound_active):  # the only per-cluster loop: bound-active clusters
            sel = order[starts[ci] : starts[ci] + sizes[ci]]
            velocity[ci] = _bounded_from(rows[sel], rhs[sel], velocity[ci].copy(), lb, ub, config.method)
    if config.frame_s is not None:  # the released code keeps the displacement per frame in float32
        velocity = velocity.astype(np.float32).astype(np.float64)
    rejected = np.zeros(k, bool)
    if config.max_speed_mps is not None:
        # on the float32 value when per frame: trf stops ~1e-10 inside a bound, which rounds onto it
        speed = np.linalg.norm(velocity.astype(np.float32 if config.frame_s else np.float64), axis=1)
        rejected = speed >= config.max_speed_mps * scale
        velocity[rejected] = 0.0
    velocity /= scale
    with np.errstate(divide="ignore"):
        condition = np.where(rank >= 3, sv[:, 0] / np.where(sv[:, 2] > 0, sv[:, 2], 1.0), np.inf)
        # covariance per unit noise: V diag(1/s²) Vᵀ on the observable subspace; inf along unobservable ones
        inv_s2 = np.where(sv > cut, 1.0 / np.where(sv > cut, sv, 1.0) ** 2, np.inf)
    centroid = np.zeros((k, 3))
    np.add.at(centroid, lab, pts)
    centroid /= sizes[:, None]
    axes = frame_axes(centroid)  # (K, 3 axes, 3)
    proj = np.einsum("kai,kji->kaj", axes, vt)  # component of each right singular vector along each axis
    with np.errstate(invalid="ignore"):
        contrib = proj**2 * inv_s2[:, None, :]
        contrib = np.where(proj**2 < 1e-24, 0.0, contrib)  # an axis orthogonal to an unobservable direction
    noise_gain = np.sqrt(contrib.sum(axis=2))
    return ClusterVelocities(velocity, sizes, sv, rank, condition, noise_gain, bound_active, rejected)
