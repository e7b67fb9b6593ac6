"""Compiled (numba) beam-plume crossing work of sim.weather.spray, bit-identical to its numpy reference.

`plume_crossings` does, in one pass over the beams of a sweep, what the numpy reference
sim.weather.spray._crossings_numpy does in whole-array steps for one vehicle's plume: the beams into the
vehicle's body frame, their wedge interval (a beam leaves at the first wedge condition it fails), the
echo cell's expected depth and whether its droplets are drawn, and the expected depth of the rest of a
hard-target beam's crossing in cells uniform in sigma_y. It repeats the reference's float operations in
the same order (no fastmath: no reassociation or fused multiply-add), and the normal CDF is a table
interpolation without exp (`TAIL`, spray.normal_cdf), so no library function can differ in the last bit
(the one log, of the echo decision's Chernoff bound, decides a comparison with ln 1e-9). `bilinear` is
spray._bilinear. The random draws stay in numpy (sim.weather.spray), from one Generator for both paths.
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
def _cell_depth(
    x: float,
    y: float,
    dx: float,
    dy: float,
    e0: float,
    e1: float,
    spread: Array,
    tracks: Array,
    scale: float,
    tail: float,
) -> float:
    """spray._segment_depth of one cell [e0, e1] of one body-frame beam (spread: x_r, v, sigma_0^2, 2 K)."""
    rear, v, s0_sq, two_k = spread[0], spread[1], spread[2], spread[3]
    age0 = max((rear - (x + e0 * dx)) / v, 0.0)
    age1 = max((rear - (x + e1 * dx)) / v, 0.0)
    sa = math.sqrt(s0_sq + two_k * age0)
    sb = math.sqrt(s0_sq + two_k * age1)
    sm = math.sqrt(s0_sq + two_k * (0.5 * (age1 + age0)))
    dt = e1 - e0
    y0, y1 = y + e0 * dy, y + e1 * dy
    inv = 1.0 / sm
    du = (y1 - y0) * inv
    du = 1e-9 if abs(du) < 1e-9 else du
    weight = dt * inv / du
    lateral = 0.0
    for q in range(len(tracks)):
        ua = (y0 - tracks[q]) * inv
        ub = ua + du
        if (ua > tail and ub > tail) or (ua < -tail and ub < -tail):
            continue  # the cell lies beyond `tail` sigma of this track (spray.TRACK_TAIL_SIGMAS)
        lateral += (_cdf(ub) - _cdf(ua)) * weight
    return scale * (2.0 * sm / (sb + sa)) * lateral


@numba.njit(cache=True, error_model="numpy", inline="always")
def _droplet_q(r: float, beam: Array) -> float:
    """Q f of one droplet at range r (beam: aperture m, divergence mrad, droplet diameter m, Q)."""
    ratio = beam[2] / (beam[0] + r * beam[1] * 1e-3)
    return beam[3] * min(ratio * ratio, 1.0)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _drawn(lam: float, n_min: float, log_skip: float) -> bool:
    """spray._echo_drawn: lam > 0, and n_min <= lam or the Chernoff bound of P(N >= n_min) >= the skip."""
    if not lam > 0.0:
        return False
    return n_min <= lam or n_min - lam - n_min * math.log(n_min / lam) >= log_skip


@numba.njit(cache=True, error_model="numpy")
def plume_crossings(
    columns: Array,
    group: Array,
    cos: Array,
    sin: Array,
    centre: Array,
    wedge: Array,
    spread: Array,
    tracks: Array,
    beam: Array,
    scalars: Array,
    reach: Array,
    finite: Array,
) -> tuple[Array, Array, Array, Array, Array, Array, Array, Array]:
    """spray._crossings_numpy in one pass over the world beams (columns (6, B): x, y, z, dx, dy, dz).

    wedge (7,): x_r, v, v_t, T, H, band lo, hi. spread (4,): x_r, v, sigma_0^2, 2 K. tracks (Q,): track y.
    beam (4,): aperture (m), divergence (mrad), droplet diameter (m), Q. scalars (10,): the depth scale
    extinction_per_kg m' / H, t_lo, the echo range, the pulse length, spray.floor_depth_of, the ln of
    spray.ECHO_SKIP_PROBABILITY, spray.TRACK_TAIL_SIGMAS, spray.QUADRATURE_SPLITS, and the echo cells'
    depth bound, spray._echo_cap and spray.ECHO_DENSITY_CAP / sigma_0. reach, finite (B,):
    where each beam ends, whether at a hard target. Returns the fields of spray.Crossings (R,)."""
    rear, v, v_t, lifetime, height, lo, hi = (
        wedge[0],
        wedge[1],
        wedge[2],
        wedge[3],
        wedge[4],
        wedge[5],
        wedge[6],
    )
    scale, t_lo, echo_m, pulse_m, floor_per_t0_sq, log_skip, tail, cells = (
        scalars[0],
        scalars[1],
        scalars[2],
        scalars[3],
        scalars[4],
        scalars[5],
        scalars[6],
        int(scalars[7]),
    )
    cap_scale, density_cap = scalars[8], scalars[9]
    slope = -1.0 / v
    n = columns.shape[1]
    rows = np.empty(n, np.int64)
    entry = np.empty(n)
    tau = np.empty(n)
    q_tau = np.empty(n)
    cell_end = np.empty(n)
    cell_tau = np.empty(n)
    cell_q = np.empty(n)
    echo = np.zeros(n, np.bool_)
    m = 0
    for i in range(n):
        g = group[i]
        c, s = cos[g], sin[g]
        ex = columns[0, i] - centre[g, 0]
        ey = columns[1, i] - centre[g, 1]
        bx = c * ex + s * ey
        by = c * ey - s * ex
        bz = columns[2, i] - centre[g, 2]
        bdx = c * columns[3, i] + s * columns[4, i]
        bdy = c * columns[4, i] - s * columns[3, i]
        bdz = columns[5, i]
        s_o = (rear - bx) / v
        s_dot = bdx * slope
        t0 = t_lo
        t1 = reach[i]
        for k in range(6):
            if k == 0:
                a, b = s_o, s_dot
            elif k == 1:
                a, b = lifetime - s_o, -s_dot
            elif k == 2:
                a, b = bz, bdz
            elif k == 3:
                a, b = height - v_t * s_o - bz, -v_t * s_dot - bdz
            elif k == 4:
                a, b = by - lo, bdy
            else:
                a, b = hi - by, -bdy
            if b > 0:
                t0 = max(t0, -a / b)
            elif b < 0:
                t1 = min(t1, -a / b)
            elif a < 0:
                t1 = -np.inf
            if not t1 > t0:
                break
        if not t1 > t0:
            continue
        near = t0 < echo_m
        if not (finite[i] or near):
            continue
        drawn = False
        end = t0
        depth, qc, total, weighted = 0.0, 0.0, 0.0, 0.0
        probed = False
        if near:  # the echo cell, one pulse length from the entry, if its depth bound can reach the floor
            cell = min(t1, t0 + pulse_m)
            q_cell = _droplet_q(0.5 * (cell + t0), beam)
            n_min = floor_per_t0_sq * (t0 * t0) / q_cell  # droplets whose echo would reach the floor
            cap = cap_scale * min(density_cap * (cell - t0), 1.0 / abs(bdy))
            if _drawn(cap / q_cell, n_min, log_skip):
                probed = True
                end, qc = cell, q_cell
                depth = _cell_depth(bx, by, bdx, bdy, t0, end, spread, tracks, scale, tail)
                drawn = _drawn(depth / qc, n_min, log_skip)
        if not (finite[i] or drawn):
            continue
        if finite[i]:  # the rest of the crossing in cells uniform in sigma_y (spray.split_uniform_in_sigma)
            start = end  # behind a probed echo cell, else t0
            parts = cells - 1 if probed else cells
            sa = math.sqrt(spread[2] + spread[3] * max((rear - (bx + start * bdx)) / v, 0.0))
            sb = math.sqrt(spread[2] + spread[3] * max((rear - (bx + t1 * bdx)) / v, 0.0))
            e0 = start
            for j in range(1, parts + 1):
                kk = j / parts
                e1 = start + (t1 - start) * (kk * (2.0 * sa + kk * (sb - sa)) / (sa + sb))
                d = _cell_depth(bx, by, bdx, bdy, e0, e1, spread, tracks, scale, tail)
                total += d
                weighted += _droplet_q(0.5 * (e1 + e0), beam) * d
                e0 = e1
        rows[m], entry[m], cell_end[m], echo[m] = i, t0, end, drawn
        cell_tau[m], cell_q[m], tau[m], q_tau[m] = depth, qc, total, weighted
        m += 1
    return (
        rows[:m].copy(),
        entry[:m].copy(),
        tau[:m].copy(),
        q_tau[:m].copy(),
        cell_end[:m].copy(),
        cell_tau[:m].copy(),
        cell_q[:m].copy(),
        echo[:m].copy(),
    )


@numba.njit(cache=True, error_model="numpy")
def bilinear(x: Array, y: Array, grid_x: Array, grid_y: Array, table: Array) -> Array:
    """_bilinear: the table (X, Y) on uniform grids at points (x, y) (each (B,)), clamped."""
    n = len(x)
    out = np.empty(n)
    sx, sy = grid_x[1] - grid_x[0], grid_y[1] - grid_y[0]
    top_x, top_y = len(grid_x) - 1.0, len(grid_y) - 1.0
    for k in range(n):
        fx = min(max((x[k] - grid_x[0]) / sx, 0.0), top_x)
        fy = min(max((y[k] - grid_y[0]) / sy, 0.0), top_y)
        i = min(int(fx), len(grid_x) - 2)
        j = min(int(fy), len(grid_y) - 2)
        u, w = fx - i, fy - j
        out[k] = (
            (1 - u) * (1 - w) * table[i, j]
            + u * (1 - w) * table[i + 1, j]
            + (1 - u) * w * table[i, j + 1]
            + u * w * table[i + 1, j + 1]
        )
    return out
