"""Compiled (numba) beam-plume crossing work of sim.weather.spray, bit-identical to its numpy reference.

`sweep_plumes` does, in one pass over the beams of a sweep and for each beam over every plume, what the
numpy reference sim.weather.spray._sweep_numpy does in whole-array steps plume by plume: the beam into
the vehicle's body frame, its wedge interval, the echo cell's expected depth and whether its droplets
are drawn, the expected depth of the rest of a hard-target beam's crossing in cells uniform in sigma_y,
and the beam's sums over the plumes. It repeats the reference's float operations in the same order (no
fastmath: no reassociation or fused multiply-add; a cell edge's sigma_y is computed once and shared by
the two cells that meet there, the same float), and the normal CDF is a table interpolation without exp
(`TAIL`, spray.normal_cdf). Library functions remain in two places: the one log, of the echo decision's
Chernoff bound, decides a comparison with ln 1e-9, and the exp and expm1 of the echo cell's placement
score compare candidates with each other, so a last-bit difference between numba's libm and numpy's
could flip a near tie between two candidates (the equality tests have found none). `peak_echo` sums the
soft echo's parts, their transcendentals taken in numpy by both paths. Four shortcuts leave every result
as it is: `_cull` (a beam that cannot reach a plume's bounding box), `_beyond_tracks` (a crossing whose
cells would all get 0.0), `_drawn` (the echo decision without its log where a bound decides it) and, in
`_echo_cell`, a candidate dropped once a bound of its score cannot beat the best. The random draws stay in
numpy (sim.weather.spray), from one Generator for both paths.
"""

from __future__ import annotations

import math

import numba
import numpy as np

Array = np.ndarray

TAIL_STEP = 1.0 / 64.0  # grid step of the normal tail table (in sigma)
TAIL_END = 8.5  # the table's end: Q(8.5) = 9.5e-18
_GRID = np.arange(round(TAIL_END / TAIL_STEP) + 1) * TAIL_STEP
TAIL = np.array([0.5 * math.erfc(g / math.sqrt(2.0)) for g in _GRID])  # Q(x) = 1 - Phi(x)
TAIL_SLOPE = -TAIL_STEP * np.exp(-0.5 * _GRID**2) / math.sqrt(2.0 * math.pi)  # h Q'(x) = -h phi(x)
LAST = len(_GRID) - 1
TAIL.setflags(write=False)  # numba compiles both tables in as constants: they must not change
TAIL_SLOPE.setflags(write=False)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _cdf(u: float) -> float:
    """spray.normal_cdf of one u: the same floats (no exp, so no library differences)."""
    pos = min(abs(u) * (1.0 / TAIL_STEP), float(LAST))
    i = min(int(pos), LAST - 1)
    t = pos - i
    t2 = t * t
    t3 = t2 * t
    q = (
        TAIL[i] * (2.0 * t3 - 3.0 * t2 + 1.0)
        + TAIL_SLOPE[i] * (t3 - 2.0 * t2 + t)
        + TAIL[i + 1] * (3.0 * t2 - 2.0 * t3)
        + TAIL_SLOPE[i + 1] * (t3 - t2)
    )
    return q if u < 0 else 1.0 - q


@numba.njit(cache=True, error_model="numpy", inline="always")
def _sigma(
    x: float, dx: float, e: float, rear: float, v: float, s0_sq: float, two_k: float
) -> tuple[float, float]:
    """(age, sigma_y) at t = e on a body-frame beam (x_r, v, sigma_0^2, 2 K), as spray.py computes them:
    age max((x_r - (x + e dx)) / v, 0), sigma sqrt(sigma_0^2 + 2 K age)."""
    age = max((rear - (x + e * dx)) / v, 0.0)
    return age, math.sqrt(s0_sq + two_k * age)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _cell_depth(
    y: float,
    dy: float,
    e0: float,
    e1: float,
    age0: float,
    sa: float,
    age1: float,
    sb: float,
    s0_sq: float,
    two_k: float,
    tracks: Array,
    p: int,
    n_tracks: int,
    scale: float,
    tail: float,
) -> float:
    """spray._segment_depth of one cell [e0, e1] of one body-frame beam, the ends' ages and sigma_y given
    (`_sigma`: a cell shares them with its neighbours)."""
    sm = math.sqrt(s0_sq + two_k * (0.5 * (age1 + age0)))
    dt = e1 - e0
    y0, y1 = y + e0 * dy, y + e1 * dy
    inv = 1.0 / sm
    du = (y1 - y0) * inv
    du = 1e-9 if abs(du) < 1e-9 else du
    weight = dt * inv / du
    lateral = 0.0
    for q in range(n_tracks):
        ua = (y0 - tracks[p, q]) * inv
        ub = ua + du
        if (ua > tail and ub > tail) or (ua < -tail and ub < -tail):
            continue  # the cell lies beyond `tail` sigma of this track (spray.TRACK_TAIL_SIGMAS)
        lateral += (_cdf(ub) - _cdf(ua)) * weight
    return scale * (2.0 * sm / (sb + sa)) * lateral


@numba.njit(cache=True, error_model="numpy", inline="always")
def _droplet_q(r: float, beam: Array, p: int) -> float:
    """Q f of one droplet at range r (beam[p]: aperture m, divergence mrad, droplet diameter m, Q)."""
    ratio = beam[p, 2] / (beam[p, 0] + r * beam[p, 1] * 1e-3)
    return beam[p, 3] * min(ratio * ratio, 1.0)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _drawn(lam: float, n_min: float, log_skip: float) -> bool:
    """spray._echo_drawn: lam > 0, and n_min <= lam or the Chernoff bound of P(N >= n_min) >= the skip.
    Without the log where ln x >= 2 (x - 1) / (x + 1) (x = n_min / lam > 1) already puts the bound,
    at most -(n_min - lam)^2 / (n_min + lam), below the skip with a margin over the float error of both
    expressions: the same decision."""
    if not lam > 0.0:
        return False
    if n_min <= lam:
        return True
    gap = n_min - lam
    if -gap * gap / (n_min + lam) < log_skip - 1e-12 * (n_min + lam) - 1e-9:
        return False
    return n_min - lam - n_min * math.log(n_min / lam) >= log_skip


@numba.njit(cache=True, error_model="numpy", inline="always")
def _wedge(
    bx: float,
    by: float,
    bz: float,
    bdx: float,
    bdy: float,
    bdz: float,
    wedge: Array,
    p: int,
    t0: float,
    t1: float,
) -> tuple[float, float]:
    """spray.wedge_interval of one body-frame beam, t in [t0, t1] (wedge: x_r, v, v_t, T, H, band lo, hi):
    the exact interval after all six conditions, or t1 <= t0 as soon as one leaves it empty (max and min
    are exact, so the order of the conditions does not change a non-empty result)."""
    v, v_t = wedge[p, 1], wedge[p, 2]
    s_o = (wedge[p, 0] - bx) / v
    s_dot = bdx * (-1.0 / v)
    for k in range(6):
        if k == 0:
            a, b = s_o, s_dot
        elif k == 1:
            a, b = wedge[p, 3] - s_o, -s_dot
        elif k == 2:
            a, b = by - wedge[p, 5], bdy
        elif k == 3:
            a, b = wedge[p, 6] - by, -bdy
        elif k == 4:
            a, b = bz, bdz
        else:
            a, b = wedge[p, 4] - v_t * s_o - bz, -v_t * s_dot - bdz
        if b > 0:
            t0 = max(t0, -a / b)
        elif b < 0:
            t1 = min(t1, -a / b)
        elif a < 0:
            t1 = -np.inf
        if not t1 > t0:
            break
    return t0, t1


@numba.njit(cache=True, error_model="numpy", inline="always")
def _beyond_tracks(
    y: float,
    dy: float,
    t0: float,
    t1: float,
    sa: float,
    sb: float,
    tracks: Array,
    p: int,
    n_tracks: int,
    tail: float,
) -> bool:
    """Whether the crossing [t0, t1] stays beyond `tail` sigma_y (sigma_y at its ends sa, sb: the larger
    is its largest) on one side of every track, with a margin (1e-9 relative, 1e-12 m) over the float
    error of the cells' own test: then `_cell_depth` gives every one of its cells 0.0 exactly."""
    limit = tail * max(sa, sb) * (1.0 + 1e-9) + 1e-12
    ya, yb = y + t0 * dy, y + t1 * dy
    for q in range(n_tracks):
        da, db = ya - tracks[p, q], yb - tracks[p, q]
        if not ((da > limit and db > limit) or (da < -limit and db < -limit)):
            return False
    return True


@numba.njit(cache=True, error_model="numpy", inline="always")
def _echo_cell(
    bx: float,
    by: float,
    bdx: float,
    bdy: float,
    t0: float,
    t1: float,
    age_t0: float,
    sigma_t0: float,
    spread: Array,
    tracks: Array,
    p: int,
    n_tracks: int,
    scale: float,
    tail: float,
    scalars: Array,
) -> tuple[float, float, float, float, float, float]:
    """spray.echo_cell of one body-frame crossing [t0, t1]: (start, end, front depth, cell depth) and the
    age and sigma_y at the end, the candidates in the same order and with the same scores (the one exp
    and expm1 of a score decide a comparison between candidates). A candidate is dropped as soon as a
    bound of its score (1 / mid^2, then without the transmission in front) cannot beat the best: the
    same choice."""
    rear, v, s0_sq, two_k = spread[p, 0], spread[p, 1], spread[p, 2], spread[p, 3]
    pulse, echo_m = scalars[p, 3], scalars[p, 2]
    hi = max(t0, t1 - pulse)
    best = -np.inf
    out = (t0, t0, 0.0, 0.0, age_t0, sigma_t0)
    for k in range(n_tracks + 1):
        if k == 0:
            start = t0
        else:
            centre = (tracks[p, k - 1] - by) / bdy
            start = t0 if centre != centre else min(max(centre - 0.5 * pulse, t0), hi)
            if start == t0 or start == out[0]:
                continue  # the entry cell or the best one again: the same score, the first one wins
        end = min(start + pulse, t1)
        mid = 0.5 * (end + start)
        if not start < echo_m or 1.0 / (mid * mid) <= best:
            continue  # its score (at most 1 / mid^2, or -1 beyond the echo range) cannot win
        age_s, sigma_s = _sigma(bx, bdx, start, rear, v, s0_sq, two_k)
        age_e, sigma_e = _sigma(bx, bdx, end, rear, v, s0_sq, two_k)
        depth = _cell_depth(
            by,
            bdy,
            start,
            end,
            age_s,
            sigma_s,
            age_e,
            sigma_e,
            s0_sq,
            two_k,
            tracks,
            p,
            n_tracks,
            scale,
            tail,
        )
        bright = -math.expm1(-2.0 * depth)
        if bright / (mid * mid) <= best:
            continue  # not even without the cloud in front of it
        front = 0.0
        if start > t0:
            front = _cell_depth(
                by,
                bdy,
                t0,
                start,
                age_t0,
                sigma_t0,
                age_s,
                sigma_s,
                s0_sq,
                two_k,
                tracks,
                p,
                n_tracks,
                scale,
                tail,
            )
        score = bright * math.exp(-2.0 * front) / (mid * mid)
        if score > best:
            best = score
            out = (start, end, front, depth, age_e, sigma_e)
    return out


@numba.njit(cache=True, error_model="numpy")
def _grown(rows: Array, cells: Array) -> tuple[Array, Array]:
    """The echo-cell buffers (E, 2) int and (E, C) float at twice their length, their rows kept."""
    m = len(rows)
    more_rows = np.empty((2 * m, 2), np.int64)
    more_cells = np.empty((2 * m, cells.shape[1]))
    for i in range(m):  # element loops: a slice assignment from an array compiles numba's shape-error text
        more_rows[i, 0], more_rows[i, 1] = rows[i, 0], rows[i, 1]
        for j in range(cells.shape[1]):
            more_cells[i, j] = cells[i, j]
    return more_rows, more_cells


CULL_ANGLE_RAD = 1e-6  # margins of the cull (`_cull`), far above the float error of its geometry
CULL_MARGIN_M = 1e-3


@numba.njit(cache=True, error_model="numpy")
def _cull(columns: Array, group: Array, poses: Array, wedge: Array) -> Array:
    """(G, P, 4) per beam time group and plume, what a beam of the group must do to reach the plume:
    point within [lo, hi] (rad) of the direction c (world azimuth) and reach a horizontal distance d (m);
    (c, lo, hi, d). The plume's wedge lies in the body-frame box [x_r - v T, x_r] x [lo, hi] (y) x
    [0, H]; seen from the group's origin (its first beam's; the box grown by the other beams' distance
    from it and CULL_MARGIN_M), it spans the azimuths c + [lo, hi] (grown by CULL_ANGLE_RAD) and lies d
    away. A group whose origin is inside the box culls nothing (lo, hi = -4, 4; d = -1). Conservative: a
    beam that fails it cannot meet the wedge, so culling it leaves every result as it was."""
    n_groups, n_plumes = poses.shape[0], poses.shape[1]
    first = np.full(n_groups, -1, np.int64)
    spread = np.zeros(n_groups)
    for i in range(columns.shape[1]):
        g = group[i]
        if first[g] < 0:
            first[g] = i
        else:
            j = first[g]
            spread[g] = max(
                spread[g], math.hypot(columns[0, i] - columns[0, j], columns[1, i] - columns[1, j])
            )
    out = np.empty((n_groups, n_plumes, 4))
    for g in range(n_groups):
        j = first[g]
        for p in range(n_plumes):
            out[g, p, 0], out[g, p, 1], out[g, p, 2], out[g, p, 3] = 0.0, -4.0, 4.0, -1.0
            if j < 0:
                continue
            c, s = poses[g, p, 0], poses[g, p, 1]
            ex, ey = columns[0, j] - poses[g, p, 2], columns[1, j] - poses[g, p, 3]
            ox, oy = c * ex + s * ey, c * ey - s * ex
            grow = spread[g] + CULL_MARGIN_M
            x0, x1 = wedge[p, 0] - wedge[p, 1] * wedge[p, 3] - grow, wedge[p, 0] + grow
            y0, y1 = wedge[p, 5] - grow, wedge[p, 6] + grow
            gx, gy = max(x0 - ox, 0.0, ox - x1), max(y0 - oy, 0.0, oy - y1)
            if gx == 0.0 and gy == 0.0:
                continue  # the origin is inside the box
            centre = math.atan2(0.5 * (y0 + y1) - oy, 0.5 * (x0 + x1) - ox)
            lo, hi = 0.0, 0.0
            for corner in range(4):
                cx = x0 if corner < 2 else x1
                cy = y0 if corner % 2 == 0 else y1
                d = math.atan2(cy - oy, cx - ox) - centre
                d = d - 2.0 * math.pi if d > math.pi else (d + 2.0 * math.pi if d < -math.pi else d)
                lo, hi = min(lo, d), max(hi, d)
            world = centre + math.atan2(s, c)  # body azimuth + heading
            world = (
                world - 2.0 * math.pi
                if world > math.pi
                else (world + 2.0 * math.pi if world < -math.pi else world)
            )
            out[g, p, 0], out[g, p, 1], out[g, p, 2] = world, lo - CULL_ANGLE_RAD, hi + CULL_ANGLE_RAD
            out[g, p, 3] = math.hypot(gx, gy) * (1.0 - 1e-9) - CULL_MARGIN_M
    return out


@numba.njit(cache=True, error_model="numpy")
def sweep_plumes(
    columns: Array,
    group: Array,
    reach: Array,
    finite: Array,
    poses: Array,
    wedge: Array,
    spread: Array,
    tracks: Array,
    n_tracks: Array,
    beam: Array,
    scalars: Array,
) -> tuple[Array, Array, Array, Array, Array, Array, Array]:
    """spray._sweep_numpy in one pass over the world beams (columns (6, B): x, y, z, dx, dy, dz), each
    beam against the P plumes in their order (what spray._crossings_numpy does per plume).

    poses (G, P, 5): cos, sin of the heading and the centre x, y, z of plume p's vehicle at each beam time
    group. Per plume p: wedge (P, 7): x_r, v, v_t, T, H, band lo, hi; spread (P, 4): x_r, v, sigma_0^2,
    2 K; tracks (P, Q) the track y (the first n_tracks (P,)); beam (P, 4): aperture (m), divergence
    (mrad), droplet diameter (m), Q; scalars (P, 11): the depth scale extinction_per_kg m' / H, t_lo, the
    echo range, the pulse length, spray.floor_depth_of, ln spray.ECHO_SKIP_PROBABILITY,
    spray.TRACK_TAIL_SIGMAS, spray.QUADRATURE_SPLITS, the echo cells' depth bound, spray._echo_cap
    and spray.ECHO_DENSITY_CAP / sigma_0, and spray.ECHO_PARTS (the same in every row). reach, finite
    (B,): where each beam ends, whether at a hard target. Returns the fields of spray.SprayOnBeams: rest
    depth, rest variance, entry, hard (B,), the drawn echo cells' (plume, row) (E, 2) and (start, end,
    depth, Q f, front depth, the depths of its M equal parts) (E, 5 + M), plume-major (stable), and the
    number of echo cells of each plume (P,). A beam's sums run over the plumes in order from 0.0, as
    numpy's bincount over the plumes' crossings in order."""
    n, n_plumes = columns.shape[1], wedge.shape[0]
    rest = np.zeros(n)
    rest_var = np.zeros(n)
    entry = np.full(n, np.inf)
    hard = np.zeros(n, np.bool_)
    echo_rows = np.empty((max(n, 16), 2), np.int64)
    n_parts = int(scalars[0, 10])
    echo_cells = np.empty((max(n, 16), 5 + n_parts))
    per_plume = np.zeros(n_plumes, np.int64)
    m = 0
    cull = _cull(columns, group, poses, wedge)
    for i in range(n):
        g = group[i]
        ox, oy, oz = columns[0, i], columns[1, i], columns[2, i]
        wdx, wdy, wdz = columns[3, i], columns[4, i], columns[5, i]
        on_target = finite[i]
        azimuth, run = math.atan2(wdy, wdx), reach[i] * math.hypot(wdx, wdy)
        for p in range(n_plumes):
            off = azimuth - cull[g, p, 0]
            off = off - 2.0 * math.pi if off > math.pi else (off + 2.0 * math.pi if off < -math.pi else off)
            if off < cull[g, p, 1] or off > cull[g, p, 2] or run < cull[g, p, 3]:
                continue  # the beam cannot meet the plume's box (`_cull`)
            c, s = poses[g, p, 0], poses[g, p, 1]
            ex = ox - poses[g, p, 2]
            ey = oy - poses[g, p, 3]
            bx = c * ex + s * ey
            by = c * ey - s * ex
            bz = oz - poses[g, p, 4]
            bdx = c * wdx + s * wdy
            bdy = c * wdy - s * wdx
            t0, t1 = _wedge(bx, by, bz, bdx, bdy, wdz, wedge, p, scalars[p, 1], reach[i])
            if not t1 > t0:
                continue
            near = t0 < scalars[p, 2]
            if not (on_target or near):
                continue  # a sky beam can only echo
            rear, v, s0_sq, two_k = spread[p, 0], spread[p, 1], spread[p, 2], spread[p, 3]
            nt, scale, tail = n_tracks[p], scalars[p, 0], scalars[p, 6]
            age_t0, sigma_t0 = _sigma(bx, bdx, t0, rear, v, s0_sq, two_k)
            sigma_t1 = _sigma(bx, bdx, t1, rear, v, s0_sq, two_k)[1]
            if _beyond_tracks(by, bdy, t0, t1, sigma_t0, sigma_t1, tracks, p, nt, tail):
                if on_target:  # every cell's depth is 0.0: the sums keep their bits
                    entry[i] = min(entry[i], t0)
                    hard[i] = True
                continue
            drawn = probed = False
            end = t0
            depth, qc = 0.0, 0.0
            age_end, sigma_end = 0.0, 0.0
            start, front = t0, 0.0
            if near:  # the echo cell, if the depth bound of a pulse-long cell can reach the floor
                cell = min(t1, t0 + scalars[p, 3])
                q_cell = _droplet_q(0.5 * (cell + t0), beam, p)
                n_min = scalars[p, 4] * (t0 * t0) / q_cell  # droplets whose echo would reach the floor
                cap = scalars[p, 8] * min(scalars[p, 9] * (cell - t0), 1.0 / abs(bdy))
                if _drawn(cap / q_cell, n_min, scalars[p, 5]):
                    probed = True
                    start, end, front, depth, age_end, sigma_end = _echo_cell(
                        bx,
                        by,
                        bdx,
                        bdy,
                        t0,
                        t1,
                        age_t0,
                        sigma_t0,
                        spread,
                        tracks,
                        p,
                        nt,
                        scale,
                        tail,
                        scalars,
                    )
                    qc = _droplet_q(0.5 * (end + start), beam, p)
                    drawn = _drawn(depth / qc, scalars[p, 4] * (start * start) / qc, scalars[p, 5])
            if drawn:
                if m == len(echo_rows):
                    echo_rows, echo_cells = _grown(echo_rows, echo_cells)
                echo_rows[m, 0], echo_rows[m, 1] = p, i
                echo_cells[m, 0], echo_cells[m, 1], echo_cells[m, 2], echo_cells[m, 3] = start, end, depth, qc
                echo_cells[m, 4] = front
                e0, age0, s0 = start, *_sigma(bx, bdx, start, rear, v, s0_sq, two_k)
                for j in range(1, n_parts + 1):  # spray.part_edges
                    e1 = start + (end - start) * (j / n_parts)
                    age1, s1 = _sigma(bx, bdx, e1, rear, v, s0_sq, two_k)
                    echo_cells[m, 4 + j] = _cell_depth(
                        by, bdy, e0, e1, age0, s0, age1, s1, s0_sq, two_k, tracks, p, nt, scale, tail
                    )
                    e0, age0, s0 = e1, age1, s1
                per_plume[p] += 1
                m += 1
            if not on_target:
                continue
            # the rest of the crossing in cells uniform in sigma_y (spray.split_uniform_in_sigma)
            back = end  # behind a probed echo cell, else t0
            parts = int(scalars[p, 7]) - 1 if probed else int(scalars[p, 7])
            age_a, sa = (age_end, sigma_end) if probed else (age_t0, sigma_t0)
            sb = sigma_t1
            total, weighted = 0.0, 0.0
            e0, age0, s0 = back, age_a, sa
            for j in range(1, parts + 1):
                kk = j / parts
                e1 = back + (t1 - back) * (kk * (2.0 * sa + kk * (sb - sa)) / (sa + sb))
                age1, s1 = _sigma(bx, bdx, e1, rear, v, s0_sq, two_k)
                d = _cell_depth(by, bdy, e0, e1, age0, s0, age1, s1, s0_sq, two_k, tracks, p, nt, scale, tail)
                total += d
                weighted += _droplet_q(0.5 * (e1 + e0), beam, p) * d
                e0, age0, s0 = e1, age1, s1
            if probed:  # the front cell [t0, start]
                total = total + front
                weighted = weighted + _droplet_q(0.5 * (start + t0), beam, p) * front
            undrawn = 0.0 if drawn else depth  # an echo cell not drawn joins the rest
            rest[i] += total + undrawn
            rest_var[i] += weighted + qc * undrawn
            entry[i] = min(entry[i], t0)
            hard[i] = True
    start_of = np.zeros(n_plumes, np.int64)
    for p in range(1, n_plumes):
        start_of[p] = start_of[p - 1] + per_plume[p - 1]
    rows_out = np.empty((m, 2), np.int64)
    cells_out = np.empty((m, 5 + n_parts))
    for k in range(m):  # counting sort by plume, stable: each plume's cells stay in beam order
        p = echo_rows[k, 0]
        at = start_of[p]
        rows_out[at, 0], rows_out[at, 1] = echo_rows[k, 0], echo_rows[k, 1]
        for j in range(5 + n_parts):  # element by element: see _grown
            cells_out[at, j] = echo_cells[k, j]
        start_of[p] += 1
    return rest, rest_var, entry, hard, rows_out, cells_out, per_plume


@numba.njit(cache=True, error_model="numpy")
def peak_echo(
    r0: Array,
    cos_first: Array,
    sin_first: Array,
    cos_step: Array,
    sin_step: Array,
    r: Array,
    strength: Array,
    s_cos: Array,
    s_sin: Array,
    half_m: float,
) -> tuple[Array, Array]:
    """spray._peak_echo_numpy: per echo cell the peak over its ranges r0 (E, G) of the parts' pulse
    convolution, the parts summed and the ranges' angles turned in the same order; (power (E,), index of
    the peak's range)."""
    n, n_ranges, n_parts = r0.shape[0], r0.shape[1], r.shape[1]
    power = np.empty(n)
    best = np.zeros(n, np.int64)
    for e in range(n):
        top = -np.inf
        c, s = cos_first[e], sin_first[e]
        for g in range(n_ranges):
            if g > 0:
                c, s = c * cos_step[e] - s * sin_step[e], s * cos_step[e] + c * sin_step[e]
            total, cos_sum, sin_sum = 0.0, 0.0, 0.0
            for m in range(n_parts):
                if abs(r0[e, g] - r[e, m]) <= half_m:
                    total += strength[e, m]
                    cos_sum += s_cos[e, m]
                    sin_sum += s_sin[e, m]
            value = 0.5 * (total + c * cos_sum + s * sin_sum)
            if value > top:
                top, best[e] = value, g
        power[e] = top
    return power, best
