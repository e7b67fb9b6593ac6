"""Compiled per-point passes of the radar's scatterers: the range spread of the direct returns
(`scatterers.direct_scatterers`, three passes) and the hit patches' motion (`patch_motion`, for
`scatterers.surface_returns`).

The numpy references are `scatterers.direct_scatterers_numpy` and `scatterers.surface_returns_numpy`; these
kernels make the same floating-point operations in the same order, so the results are equal bit for bit
(tests/sim/radar/test_radar_kernels.py):
products and sums rounded one by one (numba does not contract them into fused multiply-adds), the 3-vector
dots in the order np.einsum("ij,ij->i") adds C-contiguous rows (0 + ((x0 y0 + x2 y2) + x1 y1)), the rotations
into the world frame left to numpy (BLAS), and no transcendental function.
"""

from __future__ import annotations

import numba
import numpy as np

Array = np.ndarray


@numba.njit(cache=True, nogil=True, inline="always")
def _dot3(x: Array, y: Array) -> float:  # pragma: no cover - compiled; checked against numpy
    return 0.0 + ((x[0] * y[0] + x[2] * y[2]) + x[1] * y[1])  # einsum adds into a zeroed output: -0 -> +0


@numba.njit(cache=True, nogil=True, inline="always")
def _sign(x: float) -> float:  # pragma: no cover - compiled; checked against numpy
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x if x != x else 0.0  # np.sign: NaN stays NaN, both zeros give +0


@numba.njit(cache=True, nogil=True)
def patch_spread(
    ray: Array,
    normal_s: Array,
    cos_incidence: Array,
    range_m: Array,
    snr: Array,
    e_az: Array,
    e_el: Array,
    step_az_rad: Array,
    step_el_rad: Array,
    directions: Array,
    max_spread_m: float,
    range_resolution_m: float,
    prune_snr: float,
    max_pieces: int,
) -> tuple[Array, Array, Array]:  # pragma: no cover - compiled; checked against numpy
    """Per patch (H,): the piece count k (int64), the spread scale and the sensor-frame patch diagonal
    step (H, 3) (D + (n . D) / cos(theta) u of `direct_scatterers`), from fan tables indexed by `ray`."""
    n = len(ray)
    k = np.empty(n, dtype=np.int64)
    scale = np.empty(n)
    step = np.empty((n, 3))
    for i in range(n):
        f = ray[i]
        a = _dot3(normal_s[i], e_az[f])
        b = _dot3(normal_s[i], e_el[f])
        cos_t = max(cos_incidence[i], 1e-3)
        n_dot_d = abs(a) * step_az_rad[f] + abs(b) * step_el_rad[f]
        spread = range_m[i] * n_dot_d / cos_t
        s = min(1.0, max_spread_m / max(spread, 1e-12))
        pieces = min(np.ceil(spread * s / range_resolution_m), np.floor(snr[i] / prune_snr))
        k[i] = np.int64(min(max(pieces, 1.0), float(max_pieces)))
        scale[i] = s
        sa, sb, q = _sign(a) * step_az_rad[f], _sign(b) * step_el_rad[f], n_dot_d / cos_t
        for c in range(3):
            step[i, c] = (sa * e_az[f, c] + sb * e_el[f, c]) + q * directions[f, c]
    return k, scale, step


@numba.njit(cache=True, nogil=True)
def piece_offsets(
    split: Array, k: Array, scale: Array, range_m: Array, step: Array
) -> tuple[Array, Array]:  # pragma: no cover - compiled; checked against numpy
    """The pieces of the split patches `split` (P,), in order: parent row (M,) and sensor-frame offset
    (M, 3) R f step at the k evenly spaced f in (-1/2, 1/2), times the patch's scale."""
    m = 0
    for p in split:
        m += k[p]
    rows = np.empty(m, dtype=np.int64)
    offset = np.empty((m, 3))
    out = 0
    for p in split:
        kp = k[p]
        for j in range(kp):
            f = ((j + 0.5) / kp - 0.5) * scale[p]
            rf = range_m[p] * f
            for c in range(3):
                offset[out, c] = rf * step[p, c]
            rows[out] = p
            out += 1
    return rows, offset


@numba.njit(cache=True, nogil=True)
def pieces(
    single: Array,
    rows: Array,
    k: Array,
    offset_world: Array,
    position_m: Array,
    velocity_mps: Array,
    radial_velocity_mps: Array,
    snr: Array,
    object_index: Array,
    angular_velocity_radps: Array,
    sensor_m: Array,
    sensor_velocity_mps: Array,
) -> tuple[Array, Array, Array, Array]:  # pragma: no cover - compiled; checked against numpy
    """The scatterers: the unsplit patches `single` as they are, then every piece (rows (M,), world
    offsets (M, 3)) at its own position with its exact rigid-body velocity v + omega x dp and v_r.
    Returns position (S, 3), v_r (S,), snr (S,), parent (S,) int64."""
    ns, m = len(single), len(rows)
    position = np.empty((ns + m, 3))
    v_r = np.empty(ns + m)
    power = np.empty(ns + m)
    parent = np.empty(ns + m, dtype=np.int64)
    for i in range(ns):
        p = single[i]
        position[i] = position_m[p]
        v_r[i] = radial_velocity_mps[p]
        power[i] = snr[p]
        parent[i] = p
    dv = np.empty(3)
    d = np.empty(3)
    for i in range(m):
        p, o = rows[i], ns + i
        w = angular_velocity_radps[object_index[p]]
        dp = offset_world[i]
        if w[0] != 0.0 or w[1] != 0.0:  # np.cross, as spin_velocity_mps for tilted rows
            spin = (w[1] * dp[2] - w[2] * dp[1], w[2] * dp[0] - w[0] * dp[2], w[0] * dp[1] - w[1] * dp[0])
        else:  # yaw only: omega_z e_z x dp
            spin = (-w[2] * dp[1], w[2] * dp[0], 0.0)
        for c in range(3):
            position[o, c] = position_m[p, c] + dp[c]
            d[c] = position[o, c] - sensor_m[c]
            dv[c] = (velocity_mps[p, c] + spin[c]) - sensor_velocity_mps[c]
        v_r[o] = _dot3(dv, d) / np.sqrt(_dot3(d, d))
        power[o] = snr[p] / k[p]
        parent[o] = p
    return position, v_r, power, parent


@numba.njit(cache=True, nogil=True)
def patch_motion(
    range_m: Array,
    u: Array,
    object_index: Array,
    sensor_m: Array,
    sensor_velocity_mps: Array,
    centre_m: Array,
    velocity_mps: Array,
    angular_velocity_radps: Array,
) -> tuple[Array, Array, Array]:  # pragma: no cover - compiled; checked against numpy
    """Hit points p = s + R u (H, 3), their exact rigid-body velocity v_c + omega x (p - c) (H, 3) and
    v_r = (v - v_s) . u (H,) (`scatterers._patch_motion_numpy`, the same operations in its order)."""
    n = len(range_m)
    position = np.empty((n, 3))
    velocity = np.empty((n, 3))
    v_r = np.empty(n)
    dv = np.empty(3)
    for i in range(n):
        o = object_index[i]
        w = angular_velocity_radps[o]
        for c in range(3):
            position[i, c] = sensor_m[c] + range_m[i] * u[i, c]
        r0, r1, r2 = (
            position[i, 0] - centre_m[o, 0],
            position[i, 1] - centre_m[o, 1],
            position[i, 2] - centre_m[o, 2],
        )
        if w[0] != 0.0 or w[1] != 0.0:  # np.cross, as spin_velocity_mps for tilted rows
            spin = (w[1] * r2 - w[2] * r1, w[2] * r0 - w[0] * r2, w[0] * r1 - w[1] * r0)
        else:  # yaw only: omega_z e_z x (p - c)
            spin = (-w[2] * r1, w[2] * r0, 0.0)
        for c in range(3):
            velocity[i, c] = velocity_mps[o, c] + spin[c]
            dv[c] = velocity[i, c] - sensor_velocity_mps[c]
        v_r[i] = _dot3(dv, u[i])
    return position, velocity, v_r


@numba.njit(cache=True, nogil=True)
def report_rows(
    chosen: Array,
    range_m: Array,
    radial_velocity_mps: Array,
    azimuth_rad: Array,
    elevation_rad: Array,
    instance_id: Array,
    category: Array,
    velocity_mps: Array,
    origin: Array,
    source_instance: Array,
    position_m: Array,
    noise_origin: int,
) -> tuple[Array, Array, Array, Array, Array, Array, Array, Array]:  # pragma: no cover - compiled; checked
    """The reported rows `chosen` (K,) of D detections followed by noise alarms (rows >= D): positions r u and
    vrel v u (K, 3) with u = directions_of(az, el) (numba's sin and cos are numpy's here, see the tests), and
    the truth gathered from the detections' arrays (D,) / (D, 3), the noise rows' fill values (instance,
    category, source 0, velocity 0, origin `noise_origin`, position NaN) where they come from an alarm."""
    k, d = len(chosen), len(instance_id)
    points = np.empty((k, 3))
    vrel = np.empty((k, 3))
    inst = np.zeros(k, dtype=np.int32)
    cat = np.zeros(k, dtype=np.uint8)
    vel = np.zeros((k, 3))
    orig = np.full(k, noise_origin, dtype=np.uint8)
    src = np.zeros(k, dtype=np.int32)
    pos = np.full((k, 3), np.nan)
    for j in range(k):
        i = chosen[j]
        ce = np.cos(elevation_rad[i])
        u = (ce * np.cos(azimuth_rad[i]), ce * np.sin(azimuth_rad[i]), np.sin(elevation_rad[i]))
        for c in range(3):
            points[j, c] = range_m[i] * u[c]
            vrel[j, c] = radial_velocity_mps[i] * u[c]
        if i < d:
            inst[j] = instance_id[i]
            cat[j] = category[i]
            orig[j] = origin[i]
            src[j] = source_instance[i]
            for c in range(3):
                vel[j, c] = velocity_mps[i, c]
                pos[j, c] = position_m[i, c]
    return points, vrel, inst, cat, vel, orig, src, pos
