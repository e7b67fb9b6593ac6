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

from sim.raycast.threads import MIN_ROWS_PER_THREAD, in_slices, row_cuts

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


@numba.njit(cache=True, nogil=True)
def run_starts(t: Array) -> Array:  # pragma: no cover - compiled; checked against np.unique in the tests
    """Rows (R,) where a run of equal values of t (N,) starts (row 0 first; NaN never equals itself)."""
    starts = np.empty(len(t), np.int64)
    k = 0
    for i in range(len(t)):
        if i == 0 or t[i] != t[i - 1]:
            starts[k] = i
            k += 1
    return starts[:k]


@numba.njit(cache=True, nogil=True)
def expand_runs(value: Array, starts: Array, n: int) -> Array:  # pragma: no cover - compiled; tested
    """(n,) each row's run's value: value[r] (R,) on the rows starts[r] .. starts[r + 1] (`run_starts`)."""
    out = np.empty(n, np.int64)
    for r in range(len(starts)):
        end = starts[r + 1] if r + 1 < len(starts) else n
        out[starts[r] : end] = value[r]
    return out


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
    j_lo: int,
    j_hi: int,
) -> tuple[Array, Array, Array, Array, Array]:  # pragma: no cover - compiled; equality is tested
    """`near_in_body_numpy` for the rows j_lo..j_hi of a CSR of cones at once: the poses of cone r are rows
    group_offsets[r] + local of the flat (cos, sin, centre) tables, its sphere body_centre[r] (3,) and
    radius[r]. A ray that meets the sphere but misses the mesh's body-frame box[r] (2, 3) (padded by
    BOX_PAD_M, out to the backend's far limit) cannot hit the mesh: it is left out. Returns CSR offsets
    (R + 1,), pair indices into rows (K,), the distance along each ray to the sphere's centre (K,), and
    the body-frame float32 origins and directions (K, 3). The pairs of rows j_lo..j_hi come before those of
    j_hi.. in the cones' order, so the passes over consecutive row ranges concatenated (their offsets
    added) are the pass over all rows."""
    m = j_hi - j_lo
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
        for j in range(max(offsets[r], j_lo), min(offsets[r + 1], j_hi)):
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


@numba.njit(cache=True, nogil=True, inline="always")
def _miss(
    i: int, dist: Array, obj: Array, tri: Array, normal: Array, cos_inc: Array
) -> None:  # pragma: no cover - compiled
    """Row i of RayHits' fields as a miss: distance inf, object and triangle -1, normal and cosine 0."""
    dist[i], obj[i], tri[i] = np.inf, -1, -1
    normal[i, 0], normal[i, 1], normal[i, 2] = 0.0, 0.0, 0.0
    cos_inc[i] = 0.0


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
    dist: Array,
    out_obj: Array,
    out_tri: Array,
    normal: Array,
    cos_inc: Array,
) -> None:  # pragma: no cover - compiled; equality is tested
    """The caster's float64 refinement in one pass over N rays (SceneCaster._refine_numpy's operations in
    its order): each hit triangle's plane (flat tables of every object's first vertex and unit normal,
    own frame) moved to the world by pose row pose_row[i] of (cos, sin, centre) where the object moves
    (-1: static), intersected with the ray. Writes every row of distance, object, triangle, normal facing
    the ray, cos of incidence (N,) (RayHits' fields; a miss in _miss)."""
    for i in range(len(o)):
        ob = obj[i]
        if ob < 0:
            _miss(i, dist, out_obj, out_tri, normal, cos_inc)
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
            _miss(i, dist, out_obj, out_tri, normal, cos_inc)
            continue
        dist[i], out_obj[i], out_tri[i] = exact, ob, tri[i]
        if denom > 0:  # face the ray
            normal[i, 0], normal[i, 1], normal[i, 2] = -n0, -n1, -n2
        else:
            normal[i, 0], normal[i, 1], normal[i, 2] = n0, n1, n2
        cos_inc[i] = min(abs(denom), 1.0)


CHUNK_RAYS = 64
"""Rays per chunk of the chunked culling (`ray_chunks`): a lidar's consecutive rays are one or two firing
columns, so a chunk's directions lie in a narrow vertical band."""
SUPER_CHUNKS = 16  # chunks per super-chunk, tested first: a mesh far from a super-chunk skips 16 tests
CHUNK_MARGIN_M = 1e-6  # float64 rounding of the chunk test, on top of the per-ray test's SWEPT_PAD_M
CHUNK_GEOMETRY = 11  # columns of `ray_chunks`' geometry table


@numba.njit(cache=True, nogil=True)
def _bound_rays(
    o: Array,
    d: Array,
    order: Array,
    group: Array,
    open_: Array,
    best: Array,
    slice_of_group: Array,
    n_slices: int,
    j0: int,
    j1: int,
    geo: Array,
) -> int:  # pragma: no cover - compiled
    """Write the bounds of rays j0..j1 of `order` (empty: row order) into geo (CHUNK_GEOMETRY,) (see
    `ray_chunks`); returns their time slice."""
    lo0 = lo1 = lo2 = np.inf
    hi0 = hi1 = hi2 = -np.inf
    sx = sy = 0.0
    z_lo, z_hi, far = np.inf, -np.inf, -np.inf
    s0 = slice_of_group[group[order[j0] if len(order) else j0]]
    for j in range(j0, j1):
        i = order[j] if len(order) else j
        lo0, hi0 = min(lo0, o[i, 0]), max(hi0, o[i, 0])
        lo1, hi1 = min(lo1, o[i, 1]), max(hi1, o[i, 1])
        lo2, hi2 = min(lo2, o[i, 2]), max(hi2, o[i, 2])
        sx += d[i, 0]
        sy += d[i, 1]
        z_lo, z_hi = min(z_lo, d[i, 2]), max(z_hi, d[i, 2])
        if open_[i] and best[i] > far:
            far = best[i]
        if slice_of_group[group[i]] != s0:
            s0 = n_slices
    c0, c1, c2 = 0.5 * (lo0 + hi0), 0.5 * (lo1 + hi1), 0.5 * (lo2 + hi2)
    h = np.hypot(sx, sy)
    axis = h > 1e-6 * (j1 - j0)
    hx, hy = (sx / h, sy / h) if axis else (1.0, 0.0)
    radius_sq, band, back = 0.0, 0.0, 1.0
    for j in range(j0, j1):
        i = order[j] if len(order) else j
        p0, p1, p2 = o[i, 0] - c0, o[i, 1] - c1, o[i, 2] - c2
        radius_sq = max(radius_sq, p0 * p0 + p1 * p1 + p2 * p2)
        band = max(band, abs(d[i, 1] * hx - d[i, 0] * hy))
        back = min(back, d[i, 0] * hx + d[i, 1] * hy)
    if not axis:
        band, back = 2.0, -1.0  # no horizontal axis: no band
    geo[0], geo[1], geo[2], geo[3] = c0, c1, c2, np.sqrt(radius_sq) * (1 + 1e-12)
    geo[4], geo[5], geo[6], geo[7] = hx, hy, band, back
    geo[8], geo[9], geo[10] = z_lo, z_hi, far
    return s0


def ray_chunks(
    o: Array,
    d: Array,
    order: Array,
    group: Array,
    open_: Array,
    best: Array,
    slice_of_group: Array,
    n_slices: int,
) -> tuple[Array, Array, Array, Array]:
    """Bounds of the rays o, d (N, 3), taken CHUNK_RAYS at a time in the order `order` (N,) (empty: row
    order), and of every SUPER_CHUNKS chunks together, for `chunk_pairs`' conservative test. Per chunk
    (C,) and super-chunk (C / SUPER_CHUNKS,): geometry (CHUNK_GEOMETRY,): the centre (3) and radius of a
    sphere holding its origins; the unit horizontal axis (2) of its directions and the largest |d . n| over
    its directions of the axis' horizontal normal n (the half-width of the vertical band of directions; 2:
    no band); the least d . axis (the band's back side is empty where it is >= 0); the least and greatest
    d_z; the greatest nearest-hit-so-far `best` of its open rays (-inf: none open). And its time slice:
    slice_of_group of its rays' time groups `group` (N,) where all share one, else n_slices (the whole
    cast's span). Returns chunk geometry (C, CHUNK_GEOMETRY), chunk slices (C,), and the same of the
    super-chunks; the super-chunks are bounded in row slices on the caster's threads (sim.raycast.threads).
    """
    n = len(order) if len(order) else len(o)
    chunks = (n + CHUNK_RAYS - 1) // CHUNK_RAYS
    supers = (chunks + SUPER_CHUNKS - 1) // SUPER_CHUNKS
    geo, slices = np.empty((chunks, CHUNK_GEOMETRY)), np.empty(chunks, np.int64)
    super_geo, super_slices = np.empty((supers, CHUNK_GEOMETRY)), np.empty(supers, np.int64)
    rays = (o, d, order, group, open_, best, slice_of_group, n_slices)
    tables = (geo, slices, super_geo, super_slices)
    rows_per_super = CHUNK_RAYS * SUPER_CHUNKS
    in_slices(
        lambda lo, hi: bound_chunks(*rays, lo, hi, *tables),
        row_cuts(supers, MIN_ROWS_PER_THREAD // rows_per_super),
    )
    return tables


@numba.njit(cache=True, nogil=True)
def bound_chunks(
    o: Array,
    d: Array,
    order: Array,
    group: Array,
    open_: Array,
    best: Array,
    slice_of_group: Array,
    n_slices: int,
    sc_lo: int,
    sc_hi: int,
    geo: Array,
    slices: Array,
    super_geo: Array,
    super_slices: Array,
) -> None:  # pragma: no cover - compiled; checked against an exhaustive test
    """`ray_chunks`' bounds of super-chunks sc_lo..sc_hi and of their chunks, written into its tables
    (geo (C, CHUNK_GEOMETRY), slices (C,), super_geo, super_slices (C / SUPER_CHUNKS,))."""
    n = len(order) if len(order) else len(o)
    args = (o, d, order, group, open_, best, slice_of_group, n_slices)
    for sc in range(sc_lo, sc_hi):
        c0, c1 = sc * SUPER_CHUNKS, min(len(geo), (sc + 1) * SUPER_CHUNKS)
        for c in range(c0, c1):
            slices[c] = _bound_rays(*args, c * CHUNK_RAYS, min(n, (c + 1) * CHUNK_RAYS), geo[c])
        super_slices[sc] = _bound_chunks(geo, slices, c0, c1, n_slices, super_geo[sc])


BOUND_ROUNDING = 1e-12  # float64 rounding of a super-chunk's band and back side derived from its chunks'


@numba.njit(cache=True, nogil=True)
def _bound_chunks(
    geo: Array, slices: Array, c0: int, c1: int, n_slices: int, out: Array
) -> int:  # pragma: no cover - compiled
    """Write bounds of the rays of chunks c0..c1 (`_bound_rays`' geometry rows geo[c0:c1]) into out
    (CHUNK_GEOMETRY,), from the chunks' bounds alone (no second pass over the rays); returns their slice.
    The origin sphere holds the chunks' spheres; the axis is the sum of theirs; a direction d of chunk c
    (axis h_c, its normal n_c, d . h_c in [back_c, 1], |d . n_c| <= band_c) has d . n = (d . h_c)(h_c . n)
    + (d . n_c)(n_c . n) for the new normal n, so |d . n| <= |h_c . n| + band_c |n_c . n|, and d . h
    likewise >= min(back_c a, a) - band_c |n_c . h| with a = h_c . h; d_z range, far and slice combine
    exactly."""
    lo0 = lo1 = lo2 = np.inf
    hi0 = hi1 = hi2 = -np.inf
    sx = sy = 0.0
    z_lo, z_hi, far = np.inf, -np.inf, -np.inf
    s0 = slices[c0]
    banded = True
    for c in range(c0, c1):
        lo0, hi0 = min(lo0, geo[c, 0]), max(hi0, geo[c, 0])
        lo1, hi1 = min(lo1, geo[c, 1]), max(hi1, geo[c, 1])
        lo2, hi2 = min(lo2, geo[c, 2]), max(hi2, geo[c, 2])
        sx += geo[c, 4]
        sy += geo[c, 5]
        banded &= geo[c, 6] <= 1.0
        z_lo, z_hi, far = min(z_lo, geo[c, 8]), max(z_hi, geo[c, 9]), max(far, geo[c, 10])
        if slices[c] != s0:
            s0 = n_slices
    m0, m1, m2 = 0.5 * (lo0 + hi0), 0.5 * (lo1 + hi1), 0.5 * (lo2 + hi2)
    h = np.hypot(sx, sy)
    banded &= h > 1e-6 * (c1 - c0)
    hx, hy = (sx / h, sy / h) if banded else (1.0, 0.0)
    radius, band, back = 0.0, 0.0, 1.0
    for c in range(c0, c1):
        p0, p1, p2 = geo[c, 0] - m0, geo[c, 1] - m1, geo[c, 2] - m2
        radius = max(radius, np.sqrt(p0 * p0 + p1 * p1 + p2 * p2) + geo[c, 3])
        cx, cy, band_c = geo[c, 4], geo[c, 5], geo[c, 6]
        a, b = cx * hx + cy * hy, cy * hx - cx * hy  # h_c . h, h_c . n (n = (-hy, hx))
        band = max(band, abs(b) + band_c * abs(a))  # n_c . n = h_c . h
        back = min(back, min(geo[c, 7] * a, a) - band_c * abs(b))  # |n_c . h| = |h_c . n|
    if not banded:
        band, back = 2.0, -1.0  # no horizontal axis: no band
    out[0], out[1], out[2], out[3] = m0, m1, m2, radius * (1 + 1e-12)
    out[4], out[5], out[6], out[7] = hx, hy, band + BOUND_ROUNDING, back - BOUND_ROUNDING
    out[8], out[9], out[10] = z_lo, z_hi, far
    return s0


@numba.njit(cache=True, nogil=True, inline="always")
def _chunk_may_meet(
    geo: Array, c: int, s0: float, s1: float, s2: float, rad: float
) -> bool:  # pragma: no cover
    """Whether a ray of chunk c (`ray_chunks`) may pass the per-ray swept-sphere test against the sphere
    (s0, s1, s2), radius rad (padded): with w = C - o and the closest point P = o + a d of the ray's line
    to the centre C (|C - P| <= rad, -rad <= a <= best + rad), an origin o within r_o of the chunk's
    centre o_c gives W = C - o_c = a d + (C - P) + (o - o_c), so |W| <= best + 2 rad + r_o, and along the
    band's normal n, the axis h and z: |W . n| <= (|W| + r_o) band + rad + r_o, W . h >= -(2 rad + r_o)
    (back side empty), W_z within [-rad, |W| + r_o] x [d_z min, d_z max] + [-(rad + r_o), rad + r_o]."""
    w0, w1, w2 = s0 - geo[c, 0], s1 - geo[c, 1], s2 - geo[c, 2]
    r_o = geo[c, 3]
    dist = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    reach = rad + r_o + CHUNK_MARGIN_M + 1e-9 * dist
    if dist > geo[c, 10] + rad + reach:
        return False
    hx, hy, band = geo[c, 4], geo[c, 5], geo[c, 6]
    if abs(w1 * hx - w0 * hy) > (dist + r_o) * band + reach:
        return False
    if geo[c, 7] >= 0.0 and w0 * hx + w1 * hy < -(rad + reach):
        return False
    a_hi = dist + r_o
    z_lo, z_hi = geo[c, 8], geo[c, 9]
    lo = min(min(-rad * z_lo, -rad * z_hi), min(a_hi * z_lo, a_hi * z_hi))
    hi = max(max(-rad * z_lo, -rad * z_hi), max(a_hi * z_lo, a_hi * z_hi))
    return lo - reach <= w2 <= hi + reach


@numba.njit(cache=True, nogil=True)
def chunk_pairs(
    o: Array,
    d: Array,
    order: Array,
    chunks: tuple[Array, Array, Array, Array],
    open_: Array,
    best: Array,
    centre: Array,
    swept: Array,
    known_lo: Array,
    known_hi: Array,
    known_rows: Array,
    share: int,
    shares: int,
) -> tuple[Array, Array]:  # pragma: no cover - compiled; checked against an exhaustive test
    """Candidate rays of R moving meshes at once, as CSR: offsets (R + 1,) and rows (in chunk order);
    of share `share` of `shares` of the super-chunks (and of each mesh's known rows), in order: the shares'
    rows of a mesh one after the other are its rows of one pass (`shares` 1).

    o, d: (N, 3) float64 rays in chunks of `order` (empty: row order) with bounds `chunks` (`ray_chunks`).
    Mesh r takes the open rays (open_ (N,) bool) that meet its bounding sphere swept over their chunk's
    time slice s (centre[s, r] (S + 1, R, 3), radius swept[s, r] (S + 1, R); slice S: the whole cast's
    span, which holds every slice's), padded by SWEPT_PAD_M, before their nearest hit so far best (N,),
    each from its own origin; a super-chunk or chunk whose bounds cannot meet the sphere
    (`_chunk_may_meet`) is skipped whole. A mesh whose candidates are known beforehand (the own body:
    known_lo[r] >= 0) tests only the rows known_rows[known_lo[r]:known_hi[r]] against its sphere over the
    whole span.
    """
    geo, chunk_slice, super_geo, super_slice = chunks
    n, meshes, whole = len(o), centre.shape[1], centre.shape[0] - 1
    n_rays = len(order) if len(order) else n
    rows = np.empty(max(n, 1024), np.int64)  # grown by doubling: memory follows the pairs found
    offsets = np.zeros(meshes + 1, np.int64)
    k = 0
    sc_lo, sc_hi = len(super_geo) * share // shares, len(super_geo) * (share + 1) // shares
    for r in range(meshes):
        known = known_lo[r] >= 0
        span = known_hi[r] - known_lo[r]
        for sc in range(0, 1) if known else range(sc_lo, sc_hi):
            if not known:
                s = super_slice[sc]
                if not _chunk_may_meet(
                    super_geo,
                    sc,
                    centre[s, r, 0],
                    centre[s, r, 1],
                    centre[s, r, 2],
                    swept[s, r] + SWEPT_PAD_M,
                ):
                    continue
            for c in range(1 if known else SUPER_CHUNKS):
                c = c + sc * SUPER_CHUNKS
                if not known and c >= len(geo):
                    break
                s = whole if known else chunk_slice[c]
                c0, c1, c2 = centre[s, r, 0], centre[s, r, 1], centre[s, r, 2]
                rad = swept[s, r] + SWEPT_PAD_M
                if known:
                    lo, hi = known_lo[r] + span * share // shares, known_lo[r] + span * (share + 1) // shares
                else:
                    if not _chunk_may_meet(geo, c, c0, c1, c2, rad):
                        continue
                    lo, hi = c * CHUNK_RAYS, min(n_rays, (c + 1) * CHUNK_RAYS)
                for j in range(lo, hi):
                    i = known_rows[j] if known else (order[j] if len(order) else j)
                    if not open_[i]:
                        continue
                    w0, w1, w2 = c0 - o[i, 0], c1 - o[i, 1], c2 - o[i, 2]
                    along = w0 * d[i, 0] + w1 * d[i, 1] + w2 * d[i, 2]
                    if along < -rad or (w0 * w0 + w1 * w1 + w2 * w2) - along * along > rad * rad:
                        continue
                    if along - rad > best[i]:
                        continue
                    if k == len(rows):
                        grown = np.empty(2 * len(rows), np.int64)
                        for q in range(k):  # not grown[:k] = rows[:k]: see spray_kernel._grown
                            grown[q] = rows[q]
                        rows = grown
                    rows[k] = i
                    k += 1
        offsets[r + 1] = k
    return offsets, rows[:k]


@numba.njit(cache=True, nogil=True)
def pack_open_rays(
    o: Array, d: Array, open_: Array, shift: Array
) -> tuple[Array, Array, Array]:  # pragma: no cover - compiled; checked against numpy in the tests
    """The open rays (open_ (N,) bool) in one pass: their rows (K,), float32 origins o - shift (K, 3) (the
    difference in float64, then rounded, as numpy's (o - shift).astype(float32)) and directions (K, 3)."""
    rows = np.flatnonzero(open_)
    o32 = np.empty((len(rows), 3), np.float32)
    d32 = np.empty((len(rows), 3), np.float32)
    for k in range(len(rows)):
        i = rows[k]
        for a in range(3):
            o32[k, a] = o[i, a] - shift[a]
            d32[k, a] = d[i, a]
    return rows, o32, d32


@numba.njit(cache=True, nogil=True)
def ray_faults(o: Array, d: Array) -> tuple[bool, bool, float]:  # pragma: no cover - compiled; tested
    """In one pass over rays o, d (N, 3): whether every origin and every direction is finite, and the
    largest |d . d - 1| (the caster's input checks; the dot product in einsum's order)."""
    o_finite, d_finite, err = True, True, 0.0
    for i in range(len(o)):
        for a in range(3):
            o_finite &= np.isfinite(o[i, a])
            d_finite &= np.isfinite(d[i, a])
        e = abs(_dot3(d[i, 0], d[i, 1], d[i, 2], d[i, 0], d[i, 1], d[i, 2]) - 1.0)
        if e > err or e != e:
            err = e if e == e else np.inf
    return o_finite, d_finite, err


@numba.njit(cache=True, nogil=True, inline="always")
def _far_limit(tfar: float) -> float:  # pragma: no cover - compiled
    """A backend's far limit of a float64 limit tfar, before its float32 rounding: tfar (1 + 1e-6) + 1e-4
    (float32 rounding at the range limit; the float64 refinement decides), at most 3e38."""
    return min(tfar * (1 + 1e-6) + 1e-4, 3.0e38)


@numba.njit(cache=True, nogil=True)
def far_limits(tfar: Array) -> Array:  # pragma: no cover - compiled; checked against numpy in the tests
    """The backends' float32 far limits (N,) of float64 limits tfar (N,) (`_far_limit`, rounded)."""
    out = np.empty(len(tfar), np.float32)
    for i in range(len(tfar)):
        out[i] = _far_limit(tfar[i])
    return out


@numba.njit(cache=True, nogil=True)
def take_hits(
    rows: Array,
    geom: Array,
    prim: Array,
    t: Array,
    object_of_geometry: Array,
    obj: Array,
    tri: Array,
    best: Array,
) -> None:  # pragma: no cover - compiled; the caster's equality tests cover it
    """Write a backend's hits on rays rows (K,) (geometry geom (K,), -1: miss; triangle prim, distance t)
    into the cast's obj / tri / best (N,), the geometry mapped to its object by object_of_geometry."""
    for k in range(len(rows)):
        if geom[k] >= 0:
            i = rows[k]
            obj[i], tri[i], best[i] = object_of_geometry[geom[k]], prim[k], t[k]


@numba.njit(cache=True, nogil=True)
def mesh_rays(
    rows: Array,
    near: Array,
    along: Array,
    a: int,
    b: int,
    radius: float,
    best: Array,
    body_o: Array,
    body_d: Array,
    cull: bool,
) -> tuple[Array, Array, Array, Array, Array]:  # pragma: no cover - compiled; the caster's equality tests
    """One mesh's rays of `near_pairs` (its pairs a..b) for its backend call: the rays cand (K,), the
    pairs' indices into near (K,), float32 body-frame origins and directions (K, 3) and each ray's
    nearest hit so far (K,); with cull, only the pairs whose sphere still starts before that hit (an
    earlier mesh of the pass shortened some rays: along - radius <= best, as mesh by mesh)."""
    m = b - a
    cand = np.empty(m, np.int64)
    pairs = np.empty(m, np.int64)
    o32 = np.empty((m, 3), np.float32)
    d32 = np.empty((m, 3), np.float32)
    tfar = np.empty(m)
    k = 0
    for p in range(a, b):
        i = rows[near[p]]
        if cull and not (along[p] - radius <= best[i]):
            continue
        cand[k], pairs[k], tfar[k] = i, p, best[i]
        for axis in range(3):
            o32[k, axis], d32[k, axis] = body_o[p, axis], body_d[p, axis]
        k += 1
    return cand[:k], pairs[:k], o32[:k], d32[:k], tfar[:k]


@numba.njit(cache=True, nogil=True)
def take_mesh_hits(
    cand: Array,
    pairs: Array,
    geom: Array,
    prim: Array,
    t: Array,
    index: int,
    first_pose: int,
    local: Array,
    near: Array,
    obj: Array,
    tri: Array,
    best: Array,
    pose_row: Array,
) -> bool:  # pragma: no cover - compiled; the caster's equality tests cover it
    """Write one mesh's backend hits on rays cand (K,) (`mesh_rays`: geometry geom (K,), -1: miss;
    triangle prim, distance t) into the cast's obj (object `index`) / tri / best (N,) and pose_row (its
    pose: first_pose + the pair's local index, local[near[pairs]]); returns whether any ray was hit."""
    hit = False
    for k in range(len(cand)):
        if geom[k] >= 0:
            i = cand[k]
            obj[i], tri[i], best[i] = index, prim[k], t[k]
            pose_row[i] = first_pose + local[near[pairs[k]]]
            hit = True
    return hit


INSTANCE_PAD_M = 0.01  # an instanced ray's segment reaches this far past its sphere: >> float32 rounding


@numba.njit(cache=True, nogil=True)
def instanced_rays(
    o: Array,
    d: Array,
    rows: Array,
    near: Array,
    near_offsets: Array,
    local: Array,
    group_offsets: Array,
    cos: Array,
    sin: Array,
    centre: Array,
    along: Array,
    radius: Array,
    copy_offset: Array,
    best: Array,
) -> tuple[Array, Array, Array, Array]:  # pragma: no cover - compiled; measured against per-mesh casts
    """The pairs of `near_pairs` (mesh r's in near_offsets[r]:near_offsets[r + 1]) as rays against one
    scene holding every mesh's body-frame copy shifted by copy_offset[r] (3,): each ray moved into its
    mesh's body frame (near_pairs' operations), started where it enters the mesh's sphere padded by
    INSTANCE_PAD_M (t0 = along - radius - pad, at least 0) and shifted by the copy's offset; its far limit
    the sphere's exit or its nearest hit so far, whichever is nearer. Returns float32 origins and
    directions (K, 3), t0 (K,) (a hit's distance is t0 plus the backend's) and the far limits (K,)."""
    k = len(near)
    o32 = np.empty((k, 3), np.float32)
    d32 = np.empty((k, 3), np.float32)
    t0 = np.empty(k)
    far = np.empty(k)
    for r in range(len(near_offsets) - 1):
        pad_rad = radius[r] + INSTANCE_PAD_M
        for m in range(near_offsets[r], near_offsets[r + 1]):
            j = near[m]
            i = rows[j]
            q = group_offsets[r] + local[j]
            c, s = cos[q], sin[q]
            p0, p1, p2 = o[i, 0] - centre[q, 0], o[i, 1] - centre[q, 1], o[i, 2] - centre[q, 2]
            bo0, bo1, bo2 = c * p0 + s * p1, c * p1 - s * p0, p2
            bd0, bd1, bd2 = c * d[i, 0] + s * d[i, 1], c * d[i, 1] - s * d[i, 0], d[i, 2]
            start = max(0.0, along[m] - pad_rad)
            o32[m, 0] = bo0 + start * bd0 + copy_offset[r, 0]
            o32[m, 1] = bo1 + start * bd1 + copy_offset[r, 1]
            o32[m, 2] = bo2 + start * bd2 + copy_offset[r, 2]
            d32[m, 0], d32[m, 1], d32[m, 2] = bd0, bd1, bd2
            t0[m] = start
            far[m] = min(best[i], along[m] + pad_rad) - start
    return o32, d32, t0, far


@numba.njit(cache=True, nogil=True)
def take_nearest_hits(
    rows: Array,
    near: Array,
    geom: Array,
    prim: Array,
    t: Array,
    t0: Array,
    sphere_start: Array,
    object_of_geometry: Array,
    pose_of_pair: Array,
    obj: Array,
    tri: Array,
    best: Array,
    pose_row: Array,
) -> None:  # pragma: no cover - compiled; measured against per-mesh casts
    """The hits of one instanced cast (`instanced_rays`; pairs in mesh order) taken as the per-mesh casts
    take them: a ray hit by an earlier mesh of this cast takes a later mesh's hit only if that mesh's
    sphere starts (sphere_start: along - radius) before the ray's hit and the hit lies within the backend's
    far limit of it (`far_limits`: a later mesh wins a tie, as where two cars overlap). Writes obj, tri,
    best (t0 + t) and pose_row (pose_of_pair)."""
    taken = np.zeros(len(obj), np.bool_)
    for m in range(len(near)):
        if geom[m] < 0:
            continue
        i = rows[near[m]]
        dist = t0[m] + t[m]
        if taken[i] and (sphere_start[m] > best[i] or dist > _far_limit(best[i])):
            continue
        obj[i], tri[i], best[i] = object_of_geometry[geom[m]], prim[m], dist
        pose_row[i] = pose_of_pair[m]
        taken[i] = True
