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

import numpy as np

from sim.motion import BodyMotion, PosesAt
from sim.raycast.base import RayHits
from sim.rig import LidarSpec, MountedLidar

Array = np.ndarray

REFERENCE_REFLECTIVITY = 0.1  # datasheet max range is quoted for a 10 % Lambertian target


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
class LidarRays:
    """Emitted rays of one sweep, ordered by firing time (column-major: column, then channel).

    origins_m, directions: (N, 3) float64 world frame. times_s: (N,) float64. channel: (N,) int16.
    """

    origins_m: Array
    directions: Array
    times_s: Array
    channel: Array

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


def sweep_rays(
    lidar: MountedLidar, ego: BodyMotion, frame_time_s: float, timing: Timing, rows: Array | None = None
) -> LidarRays:
    """All rays of one sweep of `lidar` in the world frame, each with its firing time; or only the rays
    `rows` (M,) int, indices into the full sweep's firing order (the same values as the full sweep's)."""
    spec = lidar.spec
    columns, _ = sensor_pattern(spec)
    if timing == Timing.INSTANT:
        column_time = np.full(len(columns), frame_time_s)
    else:
        column_time = frame_time_s + spec.sweep_offset_s + columns * (spec.sweep_s / spec.azimuth_columns)
    d_ego = _directions_in_ego(spec, np.ascontiguousarray(lidar.ego_T_sensor[:3, :3], np.float64).tobytes())
    t_es = lidar.ego_T_sensor[:3, 3]
    pose = PosesAt.of(ego, column_time)  # the full 3D ego pose (a road profile tilts it)
    origin = ego.to_world(np.broadcast_to(t_es, (len(column_time), 3)), column_time)  # (A, 3)
    n_ch = d_ego.shape[1]
    if rows is not None:
        column, channel = np.divmod(np.asarray(rows, dtype=np.int64), n_ch)
        directions = pose.rotate_to_world(d_ego[column, channel], column)
        return LidarRays(origin[column], directions, column_time[column], channel.astype(np.int16))
    d_world = pose.rotate_to_world(d_ego.reshape(-1, 3), np.repeat(np.arange(len(column_time)), n_ch))
    return LidarRays(
        np.repeat(origin, n_ch, axis=0),
        d_world.reshape(-1, 3),
        np.repeat(column_time, n_ch),
        np.tile(np.arange(n_ch, dtype=np.int16), len(column_time)),
    )


def sweep_rays_in_ego(lidar: MountedLidar) -> tuple[Array, Array]:
    """The rays of `sweep_rays` in the ego frame, in its order: origins (N, 3) and unit directions (N, 3),
    fixed per mounted lidar (the world rays are these moved by the ego's pose at each ray's time)."""
    d_ego = _directions_in_ego(
        lidar.spec, np.ascontiguousarray(lidar.ego_T_sensor[:3, :3], np.float64).tobytes()
    ).reshape(-1, 3)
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


@dataclass(frozen=True, eq=False)
class Detections:
    """Detected returns: mask over rays plus measured range and reported intensity of the detected ones."""

    detected: Array  # (N,) bool over rays
    range_m: Array  # (D,) float64 measured range
    intensity: Array  # (D,) float32 reported intensity


def detect(spec: LidarSpec, returns: Returns, rng: np.random.Generator) -> Detections:
    """Threshold with fluctuation, random dropouts, range noise and intensity speckle.

    Random numbers are drawn only for rays with a return in range, in ray order: deterministic per input.
    """
    n = len(returns.range_m)
    candidates = np.flatnonzero((returns.power_ratio > 0) & (returns.range_m <= spec.max_range_m))
    ratio = returns.power_ratio[candidates]
    draws = rng.standard_normal((3, len(candidates)))
    dropout = rng.random(len(candidates)) < spec.dropout_probability
    margin_db = 10.0 * np.log10(ratio)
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
    return Detections(detected, np.maximum(measured, spec.min_range_m), reported.astype(np.float32))
