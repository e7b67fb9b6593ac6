"""Compiled per-ray bookkeeping of the caster (numba), beside its numpy reference (sim.raycast.base's
reference mode and `near_in_body_numpy`).

Both paths do the same float64 operations in the same order (products rounded separately: numba emits
no fused multiply-add without fastmath), so they agree bit for bit; tests/sim/test_raycast_fastpath.py
checks it. Three-term dot products follow numpy's einsum("ij,ij->i") order, (a0 b0 + a2 b2) + a1 b1
(`_dot3`; the same test checks numpy still sums that way). The compiled paths make no (N, 3) temporaries:
one pass over the candidates writes the float32 body-frame rays the backend takes.
"""

from __future__ import annotations

import numba
import numpy as np

Array = np.ndarray


def near_in_body_numpy(
    o: Array,
    d: Array,
    cand: Array,
    local: Array,
    sphere: Array,
    radius: float,
    best: Array,
    cos: Array,
    sin: Array,
    centre: Array,
) -> tuple[Array, Array, Array]:
    """Candidates (indices into `cand`) that meet a bounding sphere and their rays in its body frame.

    o, d: (N, 3) float64 world rays. cand: (M,) rows. local: (M,) each candidate's pose index. sphere:
    (P, 3) the sphere's world centre at each pose. best: (N,) current nearest hit. cos, sin: (P,)
    heading, centre: (P, 3) body origin per pose. Returns near (K,), body origins and directions (K, 3)
    float32 (the backend's type).
    """
    oc, dc = np.take(o, cand, axis=0), np.take(d, cand, axis=0)
    w = np.take(sphere, local, axis=0) - oc
    along = np.einsum("ij,ij->i", w, dc)
    off_axis_sq = np.einsum("ij,ij->i", w, w) - along**2
    near = np.flatnonzero((off_axis_sq <= radius**2) & (along >= -radius) & (along - radius <= best[cand]))
    g = local[near]
    c, s = cos[g], sin[g]
    p = np.take(oc, near, axis=0) - np.take(centre, g, axis=0)
    v = np.take(dc, near, axis=0)
    body_o = np.column_stack([c * p[:, 0] + s * p[:, 1], c * p[:, 1] - s * p[:, 0], p[:, 2]])
    body_d = np.column_stack([c * v[:, 0] + s * v[:, 1], c * v[:, 1] - s * v[:, 0], v[:, 2]])
    return near, body_o.astype(np.float32), body_d.astype(np.float32)


SWEPT_PAD_M = 1e-6  # float64 rounding of the swept-sphere test, far below any mesh's size


@numba.njit(cache=True, nogil=True)
def swept_pairs(
    o: Array,
    d: Array,
    od_by_bin: Array,
    order: Array,
    start: Array,
    first_bin: Array,
    bin_span: Array,
    centre: Array,
    swept: Array,
    best: Array,
    known_lo: Array,
    known_hi: Array,
    known_rows: Array,
) -> tuple[Array, Array]:  # pragma: no cover - compiled; checked against numpy in the tests
    """Candidate rays of R moving meshes at once, as CSR: offsets (R + 1,) and rows (in bucket order;
    every ray's result is independent of the order it is cast in).

    o, d: (N, 3) float64 rays; order / start: their azimuth buckets (sim.raycast.culling), od_by_bin
    (N, 6) the rays' origins and directions in bucket order (read in sequence, not gathered; empty:
    gathered ray by ray, where the buckets are scanned too little to pay for the copy). Mesh r takes
    the rays of its bin_span[r] buckets from first_bin[r] (wrapping) that meet its swept bounding sphere
    (centre (R, 3), radius swept (R,), padded by SWEPT_PAD_M) before their nearest hit so far best (N,),
    each from its own origin: every ray that can meet the mesh at its own time, and few others. A mesh
    whose candidates are known beforehand (the own body, `rays_meeting_boxes`: known_lo[r] >= 0) tests
    only the rays known_rows[known_lo[r]:known_hi[r]] (ascending), not its buckets.
    """
    n, n_bins, meshes = len(o), len(start) - 1, len(first_bin)
    sequential = len(od_by_bin) > 0
    rows = np.empty(max(n, 1024), np.int64)  # grown by doubling: memory follows the pairs found
    offsets = np.zeros(meshes + 1, np.int64)
    k = 0
    for r in range(meshes):
        c0, c1, c2 = centre[r, 0], centre[r, 1], centre[r, 2]
        rad = swept[r] + SWEPT_PAD_M
        known = known_lo[r] >= 0
        every = known or bin_span[r] >= n_bins  # every bucket: run over the rays in their own order
        for step in range(1 if every else bin_span[r]):
            b = first_bin[r] + step
            b = b - n_bins if b >= n_bins else b
            lo, hi = (0, n) if every else (start[b], start[b + 1])
            if known:
                lo, hi = known_lo[r], known_hi[r]
            for j in range(lo, hi):
                if every:
                    i = known_rows[j] if known else j
                    o0, o1, o2, d0, d1, d2 = o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2]
                elif sequential:
                    i = -1  # looked up once the ray passes the sphere test
                    o0, o1, o2 = od_by_bin[j, 0], od_by_bin[j, 1], od_by_bin[j, 2]
                    d0, d1, d2 = od_by_bin[j, 3], od_by_bin[j, 4], od_by_bin[j, 5]
                else:
                    i = order[j]
                    o0, o1, o2, d0, d1, d2 = o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2]
                w0, w1, w2 = c0 - o0, c1 - o1, c2 - o2
                along = w0 * d0 + w1 * d1 + w2 * d2
                if along < -rad or (w0 * w0 + w1 * w1 + w2 * w2) - along * along > rad * rad:
                    continue
                if i < 0:
                    i = order[j]
                if along - rad > best[i]:
                    continue
                if k == len(rows):
                    grown = np.empty(2 * len(rows), np.int64)
                    grown[:k] = rows[:k]
                    rows = grown
                rows[k] = i
                k += 1
        offsets[r + 1] = k
    return offsets, rows[:k]


@numba.njit(cache=True, nogil=True)
def gather_rays(o: Array, d: Array, order: Array) -> Array:  # pragma: no cover - compiled; tested
    """(M, 6) origins and directions of the rays order (M,) of o, d (N, 3), side by side (one pass)."""
    out = np.empty((len(order), 6))
    for j in range(len(order)):
        i = order[j]
        out[j, 0], out[j, 1], out[j, 2] = o[i, 0], o[i, 1], o[i, 2]
        out[j, 3], out[j, 4], out[j, 5] = d[i, 0], d[i, 1], d[i, 2]
    return out


@numba.njit(cache=True, nogil=True)
def bounds3(p: Array) -> tuple[Array, Array]:  # pragma: no cover - compiled; checked against numpy
    """Per-axis minimum and maximum (3,) of points p (N, 3), N >= 1, in one pass (numpy's min / max over
    axis 0 of an (N, 3) array stride through it; min and max are exact, so the same values)."""
    lo, hi = p[0].copy(), p[0].copy()
    for i in range(1, len(p)):
        for k in range(3):
            v = p[i, k]
            if v < lo[k]:
                lo[k] = v
            elif v > hi[k]:
                hi[k] = v
    return lo, hi


@numba.njit(cache=True, nogil=True)
def distinct_groups(
    rows: Array, offsets: Array, group: Array, n_groups: int
) -> tuple[Array, Array, Array]:  # pragma: no cover - compiled; checked against numpy in the tests
    """Per cone of the CSR (offsets, rows): the distinct time groups of its rows in order of first
    appearance (flat (U,), CSR offsets (R + 1,)) and each row's index among them (P,)."""
    seen = np.full(n_groups, -1, np.int64)
    local = np.empty(len(rows), np.int64)
    flat = np.empty(len(rows), np.int64)
    group_offsets = np.zeros(len(offsets), np.int64)
    m = 0
    for r in range(len(offsets) - 1):
        base = m
        for j in range(offsets[r], offsets[r + 1]):
            g = group[rows[j]]
            if seen[g] < base:  # not yet met in this cone
                seen[g] = m
                flat[m] = g
                m += 1
            local[j] = seen[g] - base
        group_offsets[r + 1] = m
    return local, flat[:m], group_offsets


@numba.njit(cache=True, nogil=True, inline="always")
def _dot3(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> float:  # pragma: no cover
    """a . b summed as numpy's einsum("ij,ij->i") sums three columns: (a0 b0 + a2 b2) + a1 b1."""
    return (a0 * b0 + a2 * b2) + a1 * b1


BOX_PAD_M = 1e-3  # far above the float32 rounding of body-frame rays (~3e-5 m at 300 m)


@numba.njit(cache=True, nogil=True)
def _meets_box(
    o0: float, o1: float, o2: float, d0: float, d1: float, d2: float, box: Array, t_far: float
) -> bool:  # pragma: no cover - compiled
    """Whether the ray o + t d, 0 <= t <= t_far, meets the box (2, 3) (min, max corners) padded by
    BOX_PAD_M (`_meets_padded_box`)."""
    return _meets_padded_box(o0, o1, o2, d0, d1, d2, box, t_far, BOX_PAD_M)


@numba.njit(cache=True, nogil=True)
def _meets_padded_box(
    o0: float, o1: float, o2: float, d0: float, d1: float, d2: float, box: Array, t_far: float, pad: float
) -> bool:  # pragma: no cover - compiled
    """Whether the ray o + t d, 0 <= t <= t_far, meets the box (2, 3) (min, max corners) padded by pad
    (slab test; an axis the ray runs parallel to needs the origin inside that slab)."""
    t0, t1 = 0.0, t_far
    for axis in range(3):
        o = o0 if axis == 0 else (o1 if axis == 1 else o2)
        d = d0 if axis == 0 else (d1 if axis == 1 else d2)
        lo, hi = box[0, axis] - pad, box[1, axis] + pad
        if abs(d) < 1e-12:
            if o < lo or o > hi:
                return False
            continue
        a, b = (lo - o) / d, (hi - o) / d
        if a > b:
            a, b = b, a
        t0, t1 = max(t0, a), min(t1, b)
        if t0 > t1:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def rays_meeting_boxes(
    o: Array,
    d: Array,
    t_far: float,
    cos: float,
    sin: float,
    centre: Array,
    outer: Array,
    leaves: Array,
    pad: float,
) -> Array:  # pragma: no cover - compiled; checked against an independent test in the tests
    """Rows (K,) ascending of the rays o + t d (N, 3), 0 <= t <= t_far, that meet one of the boxes leaves
    (L, 2, 3) inside the box outer (2, 3) (min, max corners) of a body placed at heading (cos, sin) and
    centre (3,) in the rays' frame, every box padded by pad (the own body's candidates from the rays in
    the ego frame, SceneCaster._own_body_rows)."""
    rows = np.empty(len(o), np.int64)
    k = 0
    for i in range(len(o)):
        p0, p1, p2 = o[i, 0] - centre[0], o[i, 1] - centre[1], o[i, 2] - centre[2]
        d0, d1, d2 = d[i, 0], d[i, 1], d[i, 2]
        bo0, bo1 = cos * p0 + sin * p1, cos * p1 - sin * p0
        bd0, bd1 = cos * d0 + sin * d1, cos * d1 - sin * d0
        if not _meets_padded_box(bo0, bo1, p2, bd0, bd1, d2, outer, t_far, pad):
            continue
        for leaf in range(len(leaves)):
            if _meets_padded_box(bo0, bo1, p2, bd0, bd1, d2, leaves[leaf], t_far, pad):
                rows[k] = i
                k += 1
                break
    return rows[:k]


@numba.njit(cache=True, nogil=True)
def near_pairs(
    o: Array,
    d: Array,
    rows: Array,
    offsets: Array,
    local: Array,
    group_offsets: Array,
    cos: Array,
    sin: Array,
    centre: Array,
    body_centre: Array,
    radius: Array,
    box: Array,
    best: Array,
) -> tuple[Array, Array, Array, Array, Array]:  # pragma: no cover - compiled; equality is tested
    """`near_in_body_numpy` for every cone of a CSR at once: the poses of cone r are rows
    group_offsets[r] + local of the flat (cos, sin, centre) tables, its sphere body_centre[r] (3,) and
    radius[r]. A ray that meets the sphere but misses the mesh's body-frame box[r] (2, 3) (padded by
    BOX_PAD_M, out to the backend's far limit) cannot hit the mesh: it is left out. Returns CSR offsets
    (R + 1,), pair indices into rows (K,), the distance along each ray to the sphere's centre (K,), and
    the body-frame float32 origins and directions (K, 3)."""
    m = len(rows)
    near = np.empty(m, np.int64)
    along_out = np.empty(m, np.float64)
    body_o = np.empty((m, 3), np.float32)
    body_d = np.empty((m, 3), np.float32)
    near_offsets = np.zeros(len(offsets), np.int64)
    k = 0
    for r in range(len(offsets) - 1):
        rad = radius[r]
        r_sq = rad**2
        b0, b1, b2 = body_centre[r, 0], body_centre[r, 1], body_centre[r, 2]
        for j in range(offsets[r], offsets[r + 1]):
            i = rows[j]
            q = group_offsets[r] + local[j]
            c, s = cos[q], sin[q]
            w0 = ((c * b0 - s * b1) + centre[q, 0]) - o[i, 0]
            w1 = ((s * b0 + c * b1) + centre[q, 1]) - o[i, 1]
            w2 = (b2 + centre[q, 2]) - o[i, 2]
            d0, d1, d2 = d[i, 0], d[i, 1], d[i, 2]
            along = _dot3(w0, w1, w2, d0, d1, d2)
            off_axis_sq = _dot3(w0, w1, w2, w0, w1, w2) - along * along
            if not (off_axis_sq <= r_sq and along >= -rad and along - rad <= best[i]):
                continue
            p0, p1, p2 = o[i, 0] - centre[q, 0], o[i, 1] - centre[q, 1], o[i, 2] - centre[q, 2]
            bo0, bo1, bo2 = c * p0 + s * p1, c * p1 - s * p0, p2
            bd0, bd1, bd2 = c * d0 + s * d1, c * d1 - s * d0, d2
            if not _meets_box(bo0, bo1, bo2, bd0, bd1, bd2, box[r], best[i] * (1 + 2e-6) + 2 * BOX_PAD_M):
                continue
            near[k] = j
            along_out[k] = along
            body_o[k, 0], body_o[k, 1], body_o[k, 2] = bo0, bo1, bo2
            body_d[k, 0], body_d[k, 1], body_d[k, 2] = bd0, bd1, bd2
            k += 1
        near_offsets[r + 1] = k
    return near_offsets, near[:k], along_out[:k], body_o[:k], body_d[:k]


@numba.njit(cache=True, nogil=True)
def refine_hits(
    o: Array,
    d: Array,
    tmax: Array,
    obj: Array,
    tri: Array,
    t_backend: Array,
    flat_offset: Array,
    flat_v0: Array,
    flat_normal: Array,
    pose_row: Array,
    cos: Array,
    sin: Array,
    centre: Array,
) -> tuple[Array, Array, Array, Array, Array]:  # pragma: no cover - compiled; equality is tested
    """The caster's float64 refinement in one pass over N rays (SceneCaster._refine_numpy's operations in
    its order): each hit triangle's plane (flat tables of every object's first vertex and unit normal,
    own frame) moved to the world by pose row pose_row[i] of (cos, sin, centre) where the object moves
    (-1: static), intersected with the ray. Returns distance, object, triangle, normal facing the ray,
    cos of incidence (RayHits' fields)."""
    n = len(o)
    dist = np.full(n, np.inf)
    out_obj = np.full(n, -1, np.int32)
    out_tri = np.full(n, -1, np.int32)
    normal = np.zeros((n, 3))
    cos_inc = np.zeros(n)
    for i in range(n):
        ob = obj[i]
        if ob < 0:
            continue
        f = flat_offset[ob] + tri[i]
        v0, v1, v2 = flat_v0[f, 0], flat_v0[f, 1], flat_v0[f, 2]
        n0, n1, n2 = flat_normal[f, 0], flat_normal[f, 1], flat_normal[f, 2]
        q = pose_row[i]
        if q >= 0:
            c, s = cos[q], sin[q]
            v0, v1, v2 = (c * v0 - s * v1) + centre[q, 0], (s * v0 + c * v1) + centre[q, 1], v2 + centre[q, 2]
            n0, n1 = c * n0 - s * n1, s * n0 + c * n1
        denom = _dot3(d[i, 0], d[i, 1], d[i, 2], n0, n1, n2)
        if abs(denom) < 1e-9:  # grazing: the backend's distance
            exact = t_backend[i]
        else:
            exact = _dot3(v0 - o[i, 0], v1 - o[i, 1], v2 - o[i, 2], n0, n1, n2) / denom
        if not (exact > 0 and exact <= tmax[i]):  # a float32 hit on the range limit can land just beyond
            continue
        dist[i], out_obj[i], out_tri[i] = exact, ob, tri[i]
        if denom > 0:  # face the ray
            normal[i, 0], normal[i, 1], normal[i, 2] = -n0, -n1, -n2
        else:
            normal[i, 0], normal[i, 1], normal[i, 2] = n0, n1, n2
        cos_inc[i] = min(abs(denom), 1.0)
    return dist, out_obj, out_tri, normal, cos_inc
