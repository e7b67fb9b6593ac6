"""Steps 4-5 of a scan in one compiled pass: the scatterers' sensor-frame geometry, coverage and pruning,
Doppler aliasing and the resolution-cell merge (`covered_cells`).

The numpy reference is `covered_cells_numpy`: sim.radar.measurement.geometry_of, in_coverage and alias, then
sim.radar.cells.merge, one numpy call per step. The compiled path makes the same floating-point
operations in the same order (products rounded one by one, the squared range summed as np.einsum sums it,
numpy's remainder, np.deg2rad / np.rad2deg as their multiplications), and leaves the transcendental functions
whose numba versions differ from numpy's in the last bit (arctan2, arcsin: numpy's SIMD loops) to numpy, on
whole arrays between the passes. sqrt and hypot are correctly rounded or libm's in both, the same bits
(tests/sim/radar/test_radar_scan_cells.py checks them on this machine). One shortcut: the azimuth cell
floor(y / hypot(x, y) / d_sin) takes sqrt(x^2 + y^2) for the slow hypot wherever the quotient lies farther
than AZIMUTH_EDGE from a cell edge (the two differ by a few ulp), so the cells are the same. The result is
equal bit for bit.
"""

from __future__ import annotations

import numba
import numpy as np

from sim.radar.cells import Cells, merge, pack_key
from sim.radar.config import RadarConfig
from sim.radar.kernels import _dot3
from sim.radar.measurement import alias, geometry_of, in_coverage
from sim.radar.scatterers import Scatterers, SensorState

Array = np.ndarray


def covered_cells_numpy(config: RadarConfig, state: SensorState, sc: Scatterers) -> tuple[Array, Cells]:
    """The scatterers `sc` (S,) of one scan that the radar covers above `prune_snr_db`: their rows keep (N,)
    int64 and their cells (sim.radar.cells.Cells, `dominant` indexing keep), one numpy call per step."""
    g = geometry_of(state.to_sensor(sc.position_m))
    keep = np.flatnonzero(in_coverage(config, g) & (sc.snr >= 10.0 ** (config.prune_snr_db / 10.0)))
    v_meas = alias(sc.radial_velocity_mps[keep], config.v_max_mps)
    return keep, merge(config, g.range_m[keep], np.take(g.direction, keep, axis=0), v_meas, sc.snr[keep])


def covered_cells(config: RadarConfig, state: SensorState, sc: Scatterers) -> tuple[Array, Cells]:
    """`covered_cells_numpy` in three compiled passes with numpy's arctan2 / arcsin between them."""
    if len(sc) == 0:
        return covered_cells_numpy(config, state, sc)
    range_m, u = _ranges_kernel(state.to_sensor(sc.position_m))
    azimuth = np.arctan2(u[:, 1], u[:, 0])
    elevation = np.arcsin(np.clip(u[:, 2], -1.0, 1.0))
    blind = np.asarray(config.blind_sectors_deg, dtype=np.float64).reshape(-1, 2)
    keep, v_meas = _coverage_kernel(
        range_m,
        azimuth,
        elevation,
        sc.snr,
        sc.radial_velocity_mps,
        config.min_range_m,
        config.max_range_m,
        float(np.deg2rad(config.azimuth_fov_deg) + 1e-12),
        config.elevation_fov_near_range_m,
        max(config.max_range_m - config.elevation_fov_near_range_m, 1e-9),
        config.elevation_fov_deg,
        config.elevation_fov_far_deg - config.elevation_fov_deg,
        blind,
        10.0 ** (config.prune_snr_db / 10.0),
        config.v_max_mps,
    )
    if len(keep) == 0:
        return keep, merge(config, range_m[keep], u[keep], v_meas, sc.snr[keep])
    key, sums, dominant, count, mz_unit = _merge_kernel(
        keep,
        range_m,
        u,
        elevation,
        v_meas,
        sc.snr,
        config.range_resolution_m,
        float(np.deg2rad(config.azimuth_resolution_deg)),
        float(np.deg2rad(config.elevation_resolution_deg)),
        config.v_max_mps,
        config.doppler_resolution_mps,
        config.doppler_bins,
    )
    cells = Cells(
        key=key,
        snr=sums[0],
        range_m=sums[1],
        azimuth_rad=np.arctan2(sums[4], sums[3]),
        elevation_rad=np.arcsin(mz_unit),
        radial_velocity_mps=sums[2],
        dominant=dominant,
        count=count,
    )
    return keep, cells


@numba.njit(cache=True, nogil=True)
def _ranges_kernel(points_m: Array) -> tuple[Array, Array]:  # pragma: no cover - compiled; checked
    # geometry_of: r = sqrt(einsum(p, p)), u = p / max(r, 1e-12)
    n = len(points_m)
    range_m = np.empty(n)
    u = np.empty((n, 3))
    for i in range(n):
        r = np.sqrt(_dot3(points_m[i], points_m[i]))
        range_m[i] = r
        scale = max(r, 1e-12)
        for c in range(3):
            u[i, c] = points_m[i, c] / scale
    return range_m, u


@numba.njit(cache=True, nogil=True, inline="always")
def _remainder(a: float, b: float) -> float:  # pragma: no cover - compiled; numpy's npy_remainder
    mod = np.fmod(a, b)
    if b == 0.0:
        return mod
    if mod != 0.0:
        if (b < 0.0) != (mod < 0.0):
            mod += b
    else:
        mod = np.copysign(0.0, b)
    return mod


@numba.njit(cache=True, nogil=True)
def _coverage_kernel(
    range_m: Array,
    azimuth: Array,
    elevation: Array,
    snr: Array,
    radial_velocity_mps: Array,
    min_range_m: float,
    max_range_m: float,
    azimuth_limit_rad: float,
    near_m: float,
    near_to_far_m: float,
    fov_deg: float,
    fov_change_deg: float,
    blind_deg: Array,
    prune: float,
    v_max: float,
) -> tuple[Array, Array]:  # pragma: no cover - compiled; checked against numpy
    # in_coverage & (snr >= prune), then alias of the kept rows: (N,) int64 rows and their aliased v_r
    n = len(range_m)
    keep = np.empty(n, dtype=np.int64)
    v_meas = np.empty(n)
    m = 0
    for i in range(n):
        r = range_m[i]
        ok = r >= min_range_m and r < max_range_m
        ok = ok and abs(azimuth[i]) <= azimuth_limit_rad
        frac = (r - near_m) / near_to_far_m
        if frac < 0.0:  # np.clip(frac, 0, 1)
            frac = 0.0
        elif frac > 1.0:
            frac = 1.0
        limit = (fov_deg + frac * fov_change_deg) * (np.pi / 180.0)  # np.deg2rad
        ok = ok and abs(elevation[i]) <= limit + 1e-12
        if ok and len(blind_deg):
            az_deg = azimuth[i] * (180.0 / np.pi)  # np.rad2deg
            for s in range(len(blind_deg)):
                if az_deg >= blind_deg[s, 0] and az_deg <= blind_deg[s, 1]:
                    ok = False
        if ok and snr[i] >= prune:
            keep[m] = i
            v_meas[m] = _remainder(radial_velocity_mps[i] + v_max, 2.0 * v_max) - v_max
            m += 1
    return keep[:m].copy(), v_meas[:m].copy()


AZIMUTH_EDGE = 1e-9
"""Distance to a cell edge (in cells) beyond which `_azimuth_cell` trusts sqrt(x^2 + y^2) for hypot(x, y): the
two differ by a few ulp (relative 1e-15, 5e-14 cells at the |sin(az)| / d_sin <= 50 of a unit vector)."""


@numba.njit(cache=True, nogil=True, inline="always")
def _azimuth_cell(x: float, y: float, d_sin: float) -> np.int64:  # pragma: no cover - compiled; checked
    # floor(sin_az / d_sin), sin_az = y / max(hypot(x, y), 1e-300) as `cells.merge` computes it; libm's
    # hypot is slow, so the cheap quotient decides wherever it is farther than AZIMUTH_EDGE from an edge
    xy = x * x + y * y
    if xy > 1e-200:
        q = (y / np.sqrt(xy)) / d_sin
        cell = np.floor(q)
        if q - cell > AZIMUTH_EDGE and cell + 1.0 - q > AZIMUTH_EDGE:
            return np.int64(cell)
    return np.int64(np.floor((y / max(np.hypot(x, y), 1e-300)) / d_sin))


_RADIX_BITS = 11  # digits of 11 bits: a 2048-entry histogram per pass, five passes for the keys' 52 bits


@numba.njit(cache=True, nogil=True)
def radix_order(keys: Array) -> Array:  # pragma: no cover - compiled; checked against np.argsort
    """(N,) int64 stable ascending order of int64 keys (N,): an LSD radix sort of key - min(keys) over as
    many 11-bit digits as max - min spans. The order np.argsort(keys, kind="stable") gives; branch-free,
    where a comparison sort of these keys is several times slower."""
    n = len(keys)
    order = np.arange(n)
    if n < 2:
        return order
    lo, hi = keys.min(), keys.max()
    span = np.uint64(hi) - np.uint64(lo)  # modular: the exact span even across the sign
    shifted = np.empty(n, dtype=np.uint64)
    for i in range(n):
        shifted[i] = np.uint64(keys[i]) - np.uint64(lo)
    buckets = 1 << _RADIX_BITS
    mask = np.uint64(buckets - 1)
    count = np.empty(buckets, dtype=np.int64)
    spare = np.empty(n, dtype=np.int64)
    shift = np.uint64(0)
    while shift < 64 and (span >> shift) != 0:
        count[:] = 0
        for i in range(n):
            count[(shifted[i] >> shift) & mask] += 1
        total = 0
        for b in range(buckets):
            c = count[b]
            count[b] = total
            total += c
        for j in range(n):
            i = order[j]
            b = (shifted[i] >> shift) & mask
            spare[count[b]] = i
            count[b] += 1
        order, spare = spare, order
        shift += np.uint64(_RADIX_BITS)
    return order


@numba.njit(cache=True, nogil=True)
def _unique_kernel(keys: Array, order: Array) -> tuple[Array, Array]:  # pragma: no cover - compiled
    # walk the keys in sorted order: a new cell at every change of key (np.unique's result, any sort order)
    n = len(keys)
    unique = np.empty(n, dtype=np.int64)
    inverse = np.empty(n, dtype=np.int64)
    c = -1
    for j in range(n):
        i = order[j]
        if c < 0 or keys[i] != unique[c]:
            c += 1
            unique[c] = keys[i]
        inverse[i] = c
    return unique[: c + 1].copy(), inverse


@numba.njit(cache=True, nogil=True)
def _merge_kernel(
    keep: Array,
    range_m: Array,
    u: Array,
    elevation: Array,
    v_meas: Array,
    snr: Array,
    d_r: float,
    d_sin: float,
    d_el: float,
    v_max: float,
    d_v: float,
    bins: int,
) -> tuple[Array, Array, Array, Array, Array]:  # pragma: no cover - compiled; checked against numpy
    # cells.merge on the kept rows: keys, unique cells, per-cell sums (np.bincount's order), means
    n = len(keep)
    key = np.empty(n, dtype=np.int64)
    for j in range(n):
        i = keep[j]
        i_r = np.int64(np.floor(range_m[i] / d_r))
        i_a = _azimuth_cell(u[i, 0], u[i, 1], d_sin)
        i_e = np.int64(np.floor(elevation[i] / d_el))  # arcsin(clip(u_z)) of the kept row, as merge's
        i_v = np.int64(np.floor((v_meas[j] + v_max) / d_v))
        if i_v < 0:
            i_v = np.int64(0)
        elif i_v > bins - 1:
            i_v = np.int64(bins - 1)
        key[j] = pack_key(i_r, i_a, i_e, i_v)
    unique, inv = _unique_kernel(key, radix_order(key))
    c = len(unique)
    sums = np.zeros((6, c))
    strongest = np.zeros(c)
    dominant = np.empty(c, dtype=np.int64)
    count = np.zeros(c, dtype=np.int64)
    for j in range(n):
        i, k, s = keep[j], inv[j], snr[keep[j]]
        sums[0, k] += s
        sums[1, k] += s * range_m[i]
        sums[2, k] += s * v_meas[j]
        sums[3, k] += s * u[i, 0]
        sums[4, k] += s * u[i, 1]
        sums[5, k] += s * u[i, 2]
        count[k] += 1
        if s >= strongest[k]:  # the later of equals, as the reference's last write
            strongest[k] = s
            dominant[k] = j
    mz_unit = np.empty(c)
    for cell in range(c):
        total, mx, my, mz = sums[0, cell], sums[3, cell], sums[4, cell], sums[5, cell]
        sums[1, cell] /= total
        sums[2, cell] /= total
        z = mz / np.sqrt(mx * mx + my * my + mz * mz)
        mz_unit[cell] = -1.0 if z < -1.0 else (1.0 if z > 1.0 else z)  # np.clip (NaN stays NaN)
    return unique, sums, dominant, count, mz_unit
