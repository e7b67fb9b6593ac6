"""Rotating long-range lidar: sweep geometry with per-ray times, clear-weather return physics, detection.

Physics (HELIOS++ / LISA laser radar equation for an extended Lambertian target):
    P / P_threshold = (rho cos(theta) T(R) / R^2) / (0.1 / R10^2)
with R10 the datasheet range of a 10 % target (50 % detection probability) and T(R) = exp(-2 alpha R) the
two-way transmission (1 in clear air; the weather models supply alpha). A return is detected when its
margin 10 log10(P / P_threshold) plus a Gaussian fluctuation (sigma `detection_sigma_db`) is positive, so
dark and far targets fade out gradually and earlier than bright ones. Range noise grows as SNR falls.

Intensity calibration: the reported intensity is a range-compensated reflectivity, I = rho cos(theta) T(R)
(the sensor compensates 1/R^2 but cannot know the weather's T), with log-normal speckle, clipped to [0, 1]
and quantised to 8 bits (k / 255), as long-range automotive units report calibrated reflectivity 0-255.
On this scale DoGFlow's threshold 0.008 falls between the levels 2/255 = 0.0078 and 3/255 = 0.0118, so levels
0-2 count as weather noise: hard targets (rho cos(theta) >= ~0.012) lie above it, and weather clutter
(drop / flake returns ~1e-3, see the weather models) lies below, as on real data.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from functools import lru_cache

import numba
import numpy as np

from sim.motion import BodyMotion, PosesAt
from sim.raycast.base import RayHits
from sim.rig import LidarSpec, MountedLidar

Array = np.ndarray

REFERENCE_REFLECTIVITY = 0.1  # datasheet max range is quoted for a 10 % Lambertian target

USE_COMPILED = True
"""The per-ray passes (sweep expansion, clear-weather returns, detection after the draws, point placement)
through numba kernels doing the numpy reference's float64 operations in its order (the same bits); False:
the numpy reference."""


class Timing(StrEnum):
    """How ray times and stored coordinates relate to the frame time.

    INSTANT: every ray at the frame time (no motion distortion; an idealised global shutter).
    RAW: each ray at its own time in the sweep; each point stored in the ego frame at its own capture time,
         as a sensor delivers it (ego and actor motion both distort the cloud).
    DESKEWED: each ray at its own time; points moved into the ego frame at the frame time using the exact
         ego motion (ego distortion removed, actors still smeared, as real deskewing does).
    """

    INSTANT = "instant"
    RAW = "raw"
    DESKEWED = "deskewed"


@dataclass(frozen=True, eq=False)
class SweepColumns:
    """The firing columns of one sweep: times_s (A,), the ego's poses at those times and the lidar's origin
    origins_m (A, 3) in the world; ray i of the whole sweep fires in column i // channels."""

    times_s: Array
    poses: PosesAt
    origins_m: Array
    channels: int


@dataclass(frozen=True, eq=False)
class LidarRays:
    """Emitted rays of one sweep, ordered by firing time (column-major: column, then channel).

    origins_m, directions: (N, 3) float64 world frame. times_s: (N,) float64. channel: (N,) int16.
    columns: the sweep's firing columns when these are all its rays in firing order (else None).
    """

    origins_m: Array
    directions: Array
    times_s: Array
    channel: Array
    columns: SweepColumns | None = None

    def __len__(self) -> int:
        return len(self.times_s)


@lru_cache(maxsize=64)
def sensor_pattern(spec: LidarSpec) -> tuple[Array, Array]:
    """Emitted columns (A,) int and unit directions (A, C, 3) in the sensor frame (cached per spec)."""
    columns = np.arange(spec.azimuth_columns)
    sign = -1.0 if spec.clockwise else 1.0
    azimuth = np.deg2rad(spec.start_azimuth_deg) + sign * 2 * np.pi * columns / spec.azimuth_columns
    azimuth = np.angle(np.exp(1j * azimuth))  # wrap to (-pi, pi]
    lo, hi = np.deg2rad(spec.azimuth_fov_deg)
    keep = (azimuth >= lo) & (azimuth <= hi)
    columns, azimuth = columns[keep], azimuth[keep]
    elevation = np.deg2rad(np.asarray(spec.elevations_deg))
    ce, se = np.cos(elevation), np.sin(elevation)
    directions = np.stack(
        [
            ce[None, :] * np.cos(azimuth)[:, None],
            ce[None, :] * np.sin(azimuth)[:, None],
            np.broadcast_to(se, (len(azimuth), len(se))),
        ],
        axis=-1,
    )
    columns.setflags(write=False)
    directions.setflags(write=False)
    return columns, directions


@lru_cache(maxsize=64)
def _directions_in_ego(spec: LidarSpec, ego_R_sensor: bytes) -> Array:
    """Unit directions (A, C, 3) of the pattern in the ego frame; fixed per mounted lidar (cached)."""
    r_es = np.frombuffer(ego_R_sensor).reshape(3, 3)
    d_ego = np.einsum("ack,jk->acj", sensor_pattern(spec)[1], r_es)
    d_ego.setflags(write=False)
    return d_ego


def _d_ego(lidar: MountedLidar) -> Array:
    return _directions_in_ego(
        lidar.spec, np.ascontiguousarray(lidar.ego_T_sensor[:3, :3], np.float64).tobytes()
    )


@lru_cache(maxsize=64)
def _channels(n_columns: int, n_channels: int) -> Array:
    """(A C,) int16 channel of every ray of a whole sweep (cached, read-only)."""
    channel = np.tile(np.arange(n_channels, dtype=np.int16), n_columns)
    channel.setflags(write=False)
    return channel


def sweep_columns(lidar: MountedLidar, ego: BodyMotion, frame_time_s: float, timing: Timing) -> SweepColumns:
    """The firing columns of one sweep of `lidar`: their times, the ego's poses and the lidar's origin."""
    spec = lidar.spec
    columns, _ = sensor_pattern(spec)
    if timing == Timing.INSTANT:
        column_time = np.full(len(columns), frame_time_s)
    else:
        column_time = frame_time_s + spec.sweep_offset_s + columns * (spec.sweep_s / spec.azimuth_columns)
    t_es = lidar.ego_T_sensor[:3, 3]
    pose = PosesAt.of(ego, column_time)  # the full 3D ego pose (a road profile tilts it)
    origin = ego.to_world(np.broadcast_to(t_es, (len(column_time), 3)), column_time)  # (A, 3)
    return SweepColumns(column_time, pose, origin, len(spec.elevations_deg))


def sweep_rays(
    lidar: MountedLidar, ego: BodyMotion, frame_time_s: float, timing: Timing, rows: Array | None = None
) -> LidarRays:
    """All rays of one sweep of `lidar` in the world frame, each with its firing time; or only the rays
    `rows` (M,) int, indices into the full sweep's firing order (the same values as the full sweep's)."""
    if rows is None:
        return rig_sweeps((lidar,), ego, frame_time_s, timing)[0][0]
    cols = sweep_columns(lidar, ego, frame_time_s, timing)
    column, channel = np.divmod(np.asarray(rows, dtype=np.int64), cols.channels)
    directions = cols.poses.rotate_to_world(_d_ego(lidar)[column, channel], column)
    return LidarRays(cols.origins_m[column], directions, cols.times_s[column], channel.astype(np.int16))


def expand_sweep(
    cols: SweepColumns, d_ego: Array, origins_m: Array, directions: Array, times_s: Array
) -> None:
    """Write every ray of a whole sweep into origins_m, directions (N, 3) and times_s (N,): the columns'
    origins and times repeated per channel, the ego-frame directions d_ego (N, 3) rotated by each column's
    pose; compiled for a planar ego (USE_COMPILED), else (and as the reference) in numpy."""
    pose, n_ch = cols.poses, cols.channels
    if USE_COMPILED and pose.rotation is None:
        _expand_sweep(
            pose.cos, pose.sin, cols.origins_m, cols.times_s, d_ego, n_ch, origins_m, directions, times_s
        )
        return
    column = np.repeat(np.arange(len(cols.times_s)), n_ch)
    directions[:] = pose.rotate_to_world(d_ego, column)
    origins_m[:] = np.repeat(cols.origins_m, n_ch, axis=0)
    times_s[:] = np.repeat(cols.times_s, n_ch)


@numba.njit(cache=True, nogil=True)
def _expand_sweep(
    cos: Array,
    sin: Array,
    column_origins: Array,
    column_times: Array,
    d_ego: Array,
    n_ch: int,
    origins_m: Array,
    directions: Array,
    times_s: Array,
) -> None:  # pragma: no cover - compiled; checked against the numpy path in the tests
    """`expand_sweep`'s planar case ray by ray: PosesAt.rotate_to_world's operations, in its order."""
    for col in range(len(column_times)):
        c, s = cos[col], sin[col]
        for i in range(col * n_ch, (col + 1) * n_ch):
            v0, v1 = d_ego[i, 0], d_ego[i, 1]
            directions[i, 0] = c * v0 - s * v1
            directions[i, 1] = s * v0 + c * v1
            directions[i, 2] = d_ego[i, 2]
            origins_m[i, 0] = column_origins[col, 0]
            origins_m[i, 1] = column_origins[col, 1]
            origins_m[i, 2] = column_origins[col, 2]
            times_s[i] = column_times[col]


def rig_sweeps(
    lidars: tuple[MountedLidar, ...], ego: BodyMotion, frame_time_s: float, timing: Timing
) -> tuple[list[LidarRays], Array, Array, Array]:
    """Every lidar's whole sweep (`sweep_rays`), written once into the arrays of all of them concatenated:
    the sweeps (views into those) and the concatenated origins_m, directions (N, 3) and times_s (N,)."""
    cols = [sweep_columns(m, ego, frame_time_s, timing) for m in lidars]
    sizes = [len(c.times_s) * c.channels for c in cols]
    n = sum(sizes)
    origins, directions, times = np.empty((n, 3)), np.empty((n, 3)), np.empty(n)
    sweeps, start = [], 0
    for mounted, c, size in zip(lidars, cols, sizes, strict=True):
        part = origins[start : start + size], directions[start : start + size], times[start : start + size]
        expand_sweep(c, _d_ego(mounted).reshape(-1, 3), *part)
        sweeps.append(LidarRays(*part, _channels(len(c.times_s), c.channels), c))
        start += size
    return sweeps, origins, directions, times


def sweep_rays_in_ego(lidar: MountedLidar) -> tuple[Array, Array]:
    """The rays of `sweep_rays` in the ego frame, in its order: origins (N, 3) and unit directions (N, 3),
    fixed per mounted lidar (the world rays are these moved by the ego's pose at each ray's time)."""
    d_ego = _d_ego(lidar).reshape(-1, 3)
    return np.broadcast_to(lidar.ego_T_sensor[:3, 3], d_ego.shape), d_ego


@dataclass(frozen=True, eq=False)
class Returns:
    """The strongest (or chosen) return of each ray before detection.

    range_m: (N,) float64 true range (inf: nothing). power_ratio: (N,) float64 P / P_threshold.
    intensity: (N,) float64 range-compensated reflectivity rho cos(theta) T(R).
    object_index: (N,) int32 hit object (-1: none or clutter). clutter_kind: (N,) uint8 ClutterKind.
    clutter_source: (N,) int32 object whose spray or road image a clutter return is (-1: none); None = all -1.
    """

    range_m: Array
    power_ratio: Array
    intensity: Array
    object_index: Array
    clutter_kind: Array
    clutter_source: Array | None = None


def hard_target_returns(
    spec: LidarSpec, hits: RayHits, reflectivity: Array, transmission: Array | float = 1.0
) -> Returns:
    """Returns from the hard targets hit: reflectivity (N,) per ray, two-way transmission T(R) per ray."""
    r = hits.distance_m
    hit = hits.hit & (r >= spec.min_range_m)
    safe_r = np.where(hit, r, 1.0)
    intensity = np.where(hit, reflectivity * hits.cos_incidence * transmission, 0.0)
    power = intensity / safe_r**2 / (REFERENCE_REFLECTIVITY / spec.range_at_10pct_m**2)
    return Returns(
        np.where(hit, r, np.inf),
        np.where(hit, power, 0.0),
        intensity,
        np.where(hit, hits.object_index, -1).astype(np.int32),
        np.zeros(len(r), np.uint8),
    )


def clear_returns(
    spec: LidarSpec, hits: RayHits, reflectivity_by_triangle: Array, first_triangle: Array
) -> Returns:
    """`hard_target_returns(spec, hits, reflectivity)` in clear air (T = 1), compiled, each ray's reflectivity
    looked up from its hit triangle: reflectivity_by_triangle (F,) float64 of every triangle of the scene,
    object after object, first_triangle (K,) int64 each object's first row there. The same bits."""
    n = len(hits.distance_m)
    out = Returns(np.empty(n), np.empty(n), np.empty(n), np.empty(n, np.int32), np.zeros(n, np.uint8))
    _clear_returns(
        hits.distance_m,
        hits.object_index,
        hits.triangle_index,
        hits.cos_incidence,
        reflectivity_by_triangle,
        first_triangle,
        spec.min_range_m,
        REFERENCE_REFLECTIVITY / spec.range_at_10pct_m**2,
        out.range_m,
        out.power_ratio,
        out.intensity,
        out.object_index,
    )
    return out


@numba.njit(cache=True, nogil=True)
def _clear_returns(
    distance_m: Array,
    object_index: Array,
    triangle_index: Array,
    cos_incidence: Array,
    reflectivity_by_triangle: Array,
    first_triangle: Array,
    min_range_m: float,
    reference_power: float,
    range_m: Array,
    power_ratio: Array,
    intensity: Array,
    returned_object: Array,
) -> None:  # pragma: no cover - compiled; checked against hard_target_returns in the tests
    """`hard_target_returns`' operations ray by ray, in its order."""
    for i in range(len(distance_m)):
        r, k = distance_m[i], object_index[i]
        if k >= 0 and r >= min_range_m:
            value = reflectivity_by_triangle[first_triangle[k] + triangle_index[i]] * cos_incidence[i]
            range_m[i], intensity[i], returned_object[i] = r, value, k
            power_ratio[i] = value / (r * r) / reference_power
        else:
            range_m[i], power_ratio[i], intensity[i], returned_object[i] = np.inf, 0.0, 0.0, -1


def place_points(
    rays: LidarRays,
    rows: Array,
    range_m: Array,
    frame_pose: PosesAt | None,
    out: tuple[Array, Array] | None = None,
) -> tuple[Array, Array] | None:
    """World positions (D, 3) of the points measured at range_m (D,) along the rays `rows` (D,) of a whole
    sweep, and their coordinates in the ego frame at the ego's pose at each ray's firing column
    (frame_pose None) or at frame_pose (one pose); compiled, `o + r u` and PosesAt.to_body's operations in
    their order; written into `out` (world, stored: C-contiguous (D, 3) float64) where given. None where
    this does not apply (not a whole sweep, a tilted ego, USE_COMPILED off)."""
    cols = rays.columns
    if not USE_COMPILED or cols is None:
        return None
    pose = cols.poses if frame_pose is None else frame_pose
    if pose.rotation is not None:
        return None
    world, stored = (np.empty((len(rows), 3)), np.empty((len(rows), 3))) if out is None else out
    per_column = cols.channels if frame_pose is None else 0
    _place_points(
        rays.origins_m,
        rays.directions,
        rows,
        range_m,
        per_column,
        pose.cos,
        pose.sin,
        pose.centre,
        world,
        stored,
    )
    return world, stored


@numba.njit(cache=True, nogil=True)
def _place_points(
    origins_m: Array,
    directions: Array,
    rows: Array,
    range_m: Array,
    per_column: int,
    cos: Array,
    sin: Array,
    centre: Array,
    world: Array,
    stored: Array,
) -> None:  # pragma: no cover - compiled; checked against the numpy path in the tests
    """`place_points` point by point: pose of point j is rows[j] // per_column (0 when per_column is 0)."""
    for j in range(len(rows)):
        i, r = rows[j], range_m[j]
        w0 = origins_m[i, 0] + r * directions[i, 0]
        w1 = origins_m[i, 1] + r * directions[i, 1]
        w2 = origins_m[i, 2] + r * directions[i, 2]
        world[j, 0], world[j, 1], world[j, 2] = w0, w1, w2
        k = i // per_column if per_column > 0 else 0
        q0, q1, q2 = w0 - centre[k, 0], w1 - centre[k, 1], w2 - centre[k, 2]
        c, s = cos[k], sin[k]
        stored[j, 0] = c * q0 + s * q1
        stored[j, 1] = c * q1 - s * q0
        stored[j, 2] = q2


@dataclass(frozen=True, eq=False)
class Detections:
    """Detected returns: mask over rays plus measured range and reported intensity of the detected ones."""

    detected: Array  # (N,) bool over rays
    range_m: Array  # (D,) float64 measured range
    intensity: Array  # (D,) float32 reported intensity
    rows: Array  # (D,) int64 the detected rays, ascending (np.flatnonzero(detected))


def detect(spec: LidarSpec, returns: Returns, rng: np.random.Generator) -> Detections:
    """Threshold with fluctuation, random dropouts, range noise and intensity speckle.

    Random numbers are drawn only for rays with a return in range, in ray order: deterministic per input.
    USE_COMPILED: the arithmetic after the draws in compiled passes (`_detect_compiled`), the same bits.
    """
    if USE_COMPILED:
        return _detect_compiled(spec, returns, rng)
    n = len(returns.range_m)
    candidates, ratio, draws, uniform, margin_db = _candidates_and_draws(spec, returns, rng)
    dropout = uniform < spec.dropout_probability
    keep = (margin_db + spec.detection_sigma_db * draws[0] > 0) & ~dropout
    rows, ratio = candidates[keep], ratio[keep]
    sigma = np.sqrt(spec.range_noise_m**2 + spec.range_noise_threshold_m**2 / ratio)
    measured = returns.range_m[rows] + sigma * draws[1, keep]
    s = spec.intensity_speckle
    raw = returns.intensity[rows] * np.exp(s * draws[2, keep] - 0.5 * s * s)
    levels = spec.intensity_levels
    reported = np.round(np.clip(raw, 0.0, 1.0) * levels) / levels
    detected = np.zeros(n, bool)
    detected[rows] = True
    return Detections(detected, np.maximum(measured, spec.min_range_m), reported.astype(np.float32), rows)


def _candidates_and_draws(
    spec: LidarSpec, returns: Returns, rng: np.random.Generator
) -> tuple[Array, Array, Array, Array, Array]:
    """The rays with a return in range (C,), their power ratios (C,), the draws in their fixed order (normal
    (3, C): fluctuation, range noise, speckle; uniform (C,): dropout) and the margins (C,) in dB: both
    detection paths share them, so their random streams cannot drift apart."""
    candidates = np.flatnonzero((returns.power_ratio > 0) & (returns.range_m <= spec.max_range_m))
    ratio = returns.power_ratio[candidates]
    draws = rng.standard_normal((3, len(candidates)))
    uniform = rng.random(len(candidates))
    return candidates, ratio, draws, uniform, 10.0 * np.log10(ratio)


def _detect_compiled(spec: LidarSpec, returns: Returns, rng: np.random.Generator) -> Detections:
    """`detect` with the same draws and the same numpy log10 / exp (their bits are numpy's), the rest per
    candidate in two compiled passes in its order."""
    n = len(returns.range_m)
    candidates, ratio, draws, uniform, margin_db = _candidates_and_draws(spec, returns, rng)
    m = len(candidates)
    rows, measured, exponent = np.empty(m, np.int64), np.empty(m), np.empty(m)
    s = spec.intensity_speckle
    kept = _keep_and_range(
        candidates,
        ratio,
        margin_db,
        draws,
        uniform,
        spec.dropout_probability,
        spec.detection_sigma_db,
        spec.range_noise_m**2,
        spec.range_noise_threshold_m**2,
        returns.range_m,
        spec.min_range_m,
        s,
        0.5 * s * s,
        rows,
        measured,
        exponent,
    )
    rows, measured = rows[:kept], measured[:kept]
    speckle = np.exp(exponent[:kept])
    reported = np.empty(kept, np.float32)
    _report_intensity(returns.intensity, rows, speckle, spec.intensity_levels, reported)
    detected = np.zeros(n, bool)
    detected[rows] = True
    return Detections(detected, measured, reported, rows)


@numba.njit(cache=True, nogil=True)
def _keep_and_range(
    candidates: Array,
    ratio: Array,
    margin_db: Array,
    draws: Array,
    uniform: Array,
    dropout_probability: float,
    sigma_db: float,
    noise2: float,
    threshold_noise2: float,
    range_m: Array,
    min_range_m: float,
    speckle: float,
    half_speckle2: float,
    rows: Array,
    measured: Array,
    exponent: Array,
) -> int:  # pragma: no cover - compiled; checked against the numpy path in the tests
    """`detect`'s threshold, dropout and range noise per candidate: writes the kept rays, their measured
    ranges and speckle exponents at the front of rows / measured / exponent; returns how many."""
    kept = 0
    for j in range(len(candidates)):
        if margin_db[j] + sigma_db * draws[0, j] > 0 and not uniform[j] < dropout_probability:
            sigma = np.sqrt(noise2 + threshold_noise2 / ratio[j])
            r = range_m[candidates[j]] + sigma * draws[1, j]
            rows[kept] = candidates[j]
            # np.maximum's choice, NaN included (it propagates)
            measured[kept] = r if (r >= min_range_m or r != r) else min_range_m
            exponent[kept] = speckle * draws[2, j] - half_speckle2
            kept += 1
    return kept


@numba.njit(cache=True, nogil=True)
def _report_intensity(
    intensity: Array, rows: Array, speckle: Array, levels: int, reported: Array
) -> None:  # pragma: no cover - compiled; checked against the numpy path in the tests
    """`detect`'s reported intensity per kept ray: speckled, clipped to [0, 1], rounded to the levels."""
    for j in range(len(rows)):
        raw = intensity[rows[j]] * speckle[j]
        clipped = min(max(raw, 0.0), 1.0)
        reported[j] = np.float32(np.rint(clipped * levels) / levels)
