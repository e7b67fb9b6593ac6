"""Resolution cells: returns sharing a (range, azimuth, elevation, Doppler) cell merge into one detection.

Cell grid (all in the sensor frame, indices by floor):
    range      i_r = floor(R / dR)                     dR = 0.22 m             [ARS548]
    azimuth    i_a = floor(sin(az) / d_sin)            d_sin = 1.2 deg in rad: the beam is uniform in
                                                       sin(az), so the cell is d_sin / cos(az) wide
                                                       (1.20 deg at boresight, 1.70 deg at 45 deg)
    elevation  i_e = floor(el / d_el)                  d_el = 2.3 deg          [ARS548]
    Doppler    i_v = floor((v_meas + v_max) / dv)      v_meas aliased into [-v_max, v_max), dv [FMCW]
Scatterers in one cell merge into one detection: its mean SNR is the sum of theirs (incoherent sum), its
range, direction and Doppler are their power-weighted means, and its ground truth is that of the strongest
contributor (`dominant`). Two returns farther apart than one cell in any coordinate therefore never merge;
returns in the same cell always do, so objects side by side at the same range and speed merge when their
nearest parts share azimuth cells. `merge` is the numpy merge (np.unique, np.bincount), the reference of
the compiled one of a scan (sim.radar.scan_cells); the key packing is `_pack` (numpy) and `pack_key` (the
compiled kernels'). The peak search is compiled, `local_maxima_numpy` its reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from sim.radar.config import RadarConfig

Array = np.ndarray

# bit layout of a cell key: range | azimuth | elevation | Doppler (signed indices offset to be >= 0)
_DOPPLER_BITS = 17
_ELEVATION_BITS = 12
_AZIMUTH_BITS = 12
_OFFSET_E = 1 << (_ELEVATION_BITS - 1)
_OFFSET_A = 1 << (_AZIMUTH_BITS - 1)


def cell_indices(
    config: RadarConfig, range_m: Array, azimuth_rad: Array, elevation_rad: Array, v_meas_mps: Array
) -> Array:
    """(N, 4) int64 cell indices (range, azimuth, elevation, Doppler) of N returns (see module docstring)."""
    return np.column_stack(
        _indices(config, range_m, np.sin(azimuth_rad), elevation_rad, np.asarray(v_meas_mps))
    )


def _indices(
    config: RadarConfig, range_m: Array, sin_az: Array, elevation_rad: Array, v_meas_mps: Array
) -> tuple[Array, Array, Array, Array]:
    i_r = np.floor(np.asarray(range_m) / config.range_resolution_m).astype(np.int64)
    i_a = np.floor(sin_az / np.deg2rad(config.azimuth_resolution_deg)).astype(np.int64)
    i_e = np.floor(np.asarray(elevation_rad) / np.deg2rad(config.elevation_resolution_deg)).astype(np.int64)
    i_v = np.floor((v_meas_mps + config.v_max_mps) / config.doppler_resolution_mps).astype(np.int64)
    return i_r, i_a, i_e, np.clip(i_v, 0, config.doppler_bins - 1)


def pack(indices: Array) -> Array:
    """(N,) int64 keys of (N, 4) cell indices; key order is range-major."""
    return _pack(*indices.T)


def _pack(i_r: Array, i_a: Array, i_e: Array, i_v: Array) -> Array:
    key = i_r << (_AZIMUTH_BITS + _ELEVATION_BITS + _DOPPLER_BITS)
    key |= (i_a + _OFFSET_A) << (_ELEVATION_BITS + _DOPPLER_BITS)
    key |= (i_e + _OFFSET_E) << _DOPPLER_BITS
    return key | i_v


@numba.njit(cache=True, nogil=True, inline="always")
def pack_key(i_r: np.int64, i_a: np.int64, i_e: np.int64, i_v: np.int64) -> np.int64:  # pragma: no cover
    # `_pack` of one cell, for the compiled kernels (sim.radar.scan_cells); checked against it
    key = i_r << (_AZIMUTH_BITS + _ELEVATION_BITS + _DOPPLER_BITS)
    key |= (i_a + _OFFSET_A) << (_ELEVATION_BITS + _DOPPLER_BITS)
    key |= (i_e + _OFFSET_E) << _DOPPLER_BITS
    return key | i_v


@dataclass(frozen=True, eq=False)
class Cells:
    """C occupied cells: key (C,) int64; snr (C,) summed mean SNR; range_m, azimuth_rad, elevation_rad,
    radial_velocity_mps (C,) power-weighted means (Doppler aliased); dominant (C,) int64 index of the
    strongest contributing scatterer; count (C,) scatterers merged."""

    key: Array
    snr: Array
    range_m: Array
    azimuth_rad: Array
    elevation_rad: Array
    radial_velocity_mps: Array
    dominant: Array
    count: Array

    def __len__(self) -> int:
        return len(self.key)


def merge(config: RadarConfig, range_m: Array, direction: Array, v_meas_mps: Array, snr: Array) -> Cells:
    """Merge N returns by cell, in numpy: the reference of the compiled merge of a scan
    (sim.radar.scan_cells.covered_cells, equal bit for bit; `covered_cells_numpy` calls this).

    range_m (N,), sensor-frame unit direction (N, 3), aliased v_meas_mps (N,), mean SNR (N,) linear.
    Cells come out in key order (range-major); ties for the dominant scatterer go to the later index.
    The keys' unique cells by np.unique, the per-cell sums by np.bincount, the strongest by np.maximum.at.
    """
    if len(range_m) == 0:
        z = np.zeros(0)
        zi = np.zeros(0, np.int64)
        return Cells(zi, z, z, z, z, z, zi, zi)
    ux, uy, uz = direction[:, 0], direction[:, 1], direction[:, 2]
    sin_az = uy / np.maximum(np.hypot(ux, uy), 1e-300)
    el = np.arcsin(np.clip(uz, -1.0, 1.0))
    key, inv = np.unique(_pack(*_indices(config, range_m, sin_az, el, v_meas_mps)), return_inverse=True)
    sums, dominant, count = _cell_sums(
        inv.astype(np.int64, copy=False),
        len(key),
        np.asarray(snr, dtype=np.float64),
        np.asarray(range_m, dtype=np.float64),
        np.asarray(v_meas_mps, dtype=np.float64),
        np.asarray(direction, dtype=np.float64),
    )
    total, mx, my, mz = sums[0], sums[3], sums[4], sums[5]
    norm = np.sqrt(mx * mx + my * my + mz * mz)
    return Cells(
        key=key,
        snr=total,
        range_m=sums[1] / total,
        azimuth_rad=np.arctan2(my, mx),
        elevation_rad=np.arcsin(np.clip(mz / norm, -1.0, 1.0)),
        radial_velocity_mps=sums[2] / total,
        dominant=dominant,
        count=count,
    )


def _cell_sums(
    inv: Array, c: int, snr: Array, range_m: Array, v: Array, direction: Array
) -> tuple[Array, Array, Array]:
    # per cell: sums (6, C) of snr, snr R, snr v, snr u_x, snr u_y, snr u_z; the strongest return; count
    weights = (
        snr,
        snr * range_m,
        snr * v,
        snr * direction[:, 0],
        snr * direction[:, 1],
        snr * direction[:, 2],
    )
    sums = np.stack([np.bincount(inv, w, c) for w in weights])
    strongest = np.zeros(c)
    np.maximum.at(strongest, inv, snr)
    rows = np.flatnonzero(snr == strongest[inv])
    dominant = np.empty(c, dtype=np.int64)
    dominant[inv[rows]] = rows
    return sums, dominant, np.bincount(inv, minlength=c)


_STEP_A = 1 << (_ELEVATION_BITS + _DOPPLER_BITS)
_STEP_R = 1 << (_AZIMUTH_BITS + _ELEVATION_BITS + _DOPPLER_BITS)
_PEAK_OFFSETS = np.array(
    [
        dr * _STEP_R + da * _STEP_A + dv
        for dr in (-1, 0, 1)
        for da in (-1, 0, 1)
        for dv in (-1, 0, 1)
        if (dr, da, dv) != (0, 0, 0)
    ],
    dtype=np.int64,
)


def local_maxima(sorted_keys: Array, power: Array) -> Array:
    """(D,) bool: a detected cell is a peak, i.e. no detected cell of its 3 x 3 x 3 (range, azimuth, Doppler)
    neighbourhood in the same elevation cell is stronger (ties go to the smaller key).

    sorted_keys (D,) int64 strictly increasing keys of the detected cells, power (D,) their measured power.
    Peak search on the range-Doppler(-angle) spectrum: the weaker cells around a peak are its mainlobe.
    Compiled: for each of the 9 (range, azimuth) neighbour rows one merge pass over the sorted keys, its
    3 Doppler cells being consecutive keys (O(9 D)); the same comparisons as `local_maxima_numpy`, so the
    same result (tests/sim/radar/test_radar_cells.py).
    """
    if len(sorted_keys) < 2:
        return np.ones(len(sorted_keys), dtype=bool)
    return _local_maxima_kernel(
        np.ascontiguousarray(sorted_keys, dtype=np.int64), np.ascontiguousarray(power, dtype=np.float64)
    )


_PEAK_ROWS = np.array(
    [dr * _STEP_R + da * _STEP_A for dr in (-1, 0, 1) for da in (-1, 0, 1)], dtype=np.int64
)  # the (range, azimuth) neighbours: each one's three Doppler cells are consecutive keys


@numba.njit(cache=True, nogil=True)
def _local_maxima_kernel(
    keys: Array, power: Array
) -> Array:  # pragma: no cover - compiled; checked against numpy
    d = len(keys)
    peak = np.ones(d, dtype=np.bool_)
    for row in _PEAK_ROWS:
        k = 0  # keys[i] + row - 1 grows with i: the match pointer only moves forward
        for i in range(d):
            lo = keys[i] + row - 1
            while k < d and keys[k] < lo:
                k += 1
            if k == d:
                break
            j = k
            while j < d and keys[j] <= lo + 2:  # Doppler offsets -1, 0, +1 of this row
                offset = keys[j] - keys[i]
                if offset != 0 and (power[j] > power[i] or (power[j] == power[i] and offset < 0)):
                    peak[i] = False
                j += 1
    return peak


def local_maxima_numpy(sorted_keys: Array, power: Array) -> Array:
    """The reference of `local_maxima`: every neighbour of every cell looked up by binary search."""
    d = len(sorted_keys)
    if d < 2:
        return np.ones(d, dtype=bool)
    query = sorted_keys[:, None] + _PEAK_OFFSETS[None, :]
    idx = np.minimum(np.searchsorted(sorted_keys, query), d - 1)
    found = sorted_keys[idx] == query
    other = power[idx]
    stronger = (other > power[:, None]) | ((other == power[:, None]) & (_PEAK_OFFSETS < 0)[None, :])
    return ~(found & stronger).any(axis=1)
