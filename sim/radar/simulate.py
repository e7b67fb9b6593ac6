"""The radar simulation's entry points: one radar's scan in its own frame, and the whole rig fused per frame.

    scan = scan_radar(scene, caster, mounted_radar, scan_time_s, config, rng_for_stream)
    radar, truth = simulate_radars(scene, caster, rig, frame_time_s, config, rng_for, rain_rate_mmph)

Pipeline of one scan (each step a pure function of arrays, see its module):
 1. ray fan over the FoV at the scan time -> hits (scatterers.fan_rays, one ray-cast for all radars);
 2. surface patches: RCS by class and incidence, radar equation, exact velocity, v_r (scatterers, detection);
 3. direct scatterers with range spread; ghosts by the image method, double bounce, underbody (multipath);
 4. coverage: range limits, azimuth FoV, range-dependent elevation FoV, blind sectors (measurement);
 5. Doppler aliasing, resolution-cell merge (scan_cells.covered_cells with 4; numpy: alias, cells.merge);
 6. Swerling fluctuation + CA-CFAR per cell, peak search (cells.local_maxima), false alarms (detection);
 7. interference on direct detections of actors (multipath.interference);
 8. SNR-dependent measurement noise, Doppler aliasing of the noisy value (measurement.measure);
 9. the `max_detections` strongest are kept; positions, vrel = v_r u in the radar frame, reported RCS.
USE_COMPILED (default True) runs the bookkeeping of steps 2-9 in compiled passes (the surface patches of all
radars of one configuration in one pass, the coverage and cell merge, the reported rows: numba, numpy's own
transcendental functions between the passes); False runs every stage's numpy reference, the same bits
(tests/sim/radar/test_radar_scan_cells.py). Steps 2-9 run for every radar in three phases (`_scatter`:
2-3, `_detect`: 4-6, `_report`: 7-9), so that the occlusion tests of the image paths (ghosts after the first
phase, interference after the second) are one ray-cast each for all radars of the frame
(multipath.cast_legs).

Timing: radar i scans at t = phase_s + n / rate_hz; a frame uses each radar's scan closest to the frame time.
The scan is instantaneous at that time. Fused detections are moved into the ego frame at the frame time with
the exact ego motion (static points land where they are at the frame time; moving objects keep the offset
of their motion over `time_offset_s`, as in TruckScenes), while vrel stays in each radar's own frame.
The transform of each radar is written as DoGFlow's released preprocessing writes `radar_to_refego_tf`
(`transform="per_sweep"`, the default): ego_T_world(frame time) @ world_T_ego(scan time) @ ego_T_sensor, the
very transform that moved its detections; `transform="static"` writes the rig extrinsics instead (a file
with no time-offset compensation inside, to measure what that costs). The exact rig extrinsics are kept in
RadarTruth.ego_T_radar_rig either way.

Random streams: `rng_for(radar_index, stream)` gives one generator per radar and model (STREAM_*): ghosts,
detection, false alarms, interference, measurement noise and rain clutter draw independently (switching
false alarms off leaves the other draws unchanged); same inputs and generators give bit-identical output.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dogflow.errors import InputError
from dogflow.frame import RadarOrigin, RadarScan, RadarTruth
from sim.radar import kernels
from sim.radar.cells import Cells, local_maxima, local_maxima_numpy
from sim.radar.config import RadarConfig
from sim.radar.detection import FalseAlarms, detect_cells, false_alarms, rain_clutter, reported_rcs_dbsm
from sim.radar.measurement import Measured, directions_of, measure
from sim.radar.multipath import (
    GhostCandidates,
    InterferenceCandidates,
    Planes,
    cast_legs,
    ghost_candidates,
    ghosts_of,
    interference_candidates,
    interference_of,
    planes_of,
)
from sim.radar.scan_cells import covered_cells, covered_cells_numpy
from sim.radar.scatterers import (
    Fan,
    Kinematics,
    Scatterers,
    SensorState,
    SurfaceReturns,
    direct_scatterers,
    direct_scatterers_numpy,
    fan_of,
    fan_rays,
    kinematics_at,
    scene_tables,
    sensor_state,
    sensor_states,
    surface_returns,
    surface_returns_numpy,
    surface_returns_rig,
)
from sim.raycast.base import RayCaster, RayHits
from sim.rig import MountedRadar, Rig
from sim.scene import Scene
from sim.weather import radar_specific_attenuation_db_per_km

Array = np.ndarray

USE_COMPILED = True
"""The compiled passes of a scan (numba); False runs every stage's numpy reference, the same bits."""

STREAM_GHOSTS = 0
STREAM_DETECTION = 1
STREAM_FALSE_ALARMS = 2
STREAM_INTERFERENCE = 3
STREAM_MEASUREMENT = 4
STREAM_RAIN_CLUTTER = 5

StreamRng = Callable[[int], np.random.Generator]
"""stream -> generator of one radar (and frame)."""
RigRng = Callable[[int, int], np.random.Generator]
"""(radar_index, stream) -> generator; the Simulator passes lambda i, s: self.rng(k, 100 + i, s)."""


@dataclass(frozen=True, eq=False)
class RadarDetections:
    """One radar's detections of one scan, D of them, in the radar's own frame at its scan time.

    points_m: (D, 3) measured positions. vrel_mps: (D, 3) v_r u (TruckScenes vrel_x/y/z). rcs_dbsm: (D,)
    float32 reported RCS. snr_db: (D,) measured SNR. range_m, azimuth_rad, elevation_rad, radial_velocity_mps:
    (D,) measured (Doppler aliased). Ground truth: instance_id (D,) int32 (0 for static world, noise and
    ghosts), category (D,) uint8, velocity_mps (D, 3) exact world velocity of the real scatterer whose echo
    it is (zero for noise), origin (D,) uint8 RadarOrigin, source_instance (D,) int32, true_position_m (D, 3)
    world position of that scatterer (NaN for noise). world_T_sensor: (4, 4) at the scan time.
    ego_T_sensor: (4, 4) the radar's extrinsics on the rig (`ego_T_radar`).
    """

    name: str
    scan_time_s: float
    world_T_sensor: Array
    ego_T_sensor: Array
    points_m: Array
    vrel_mps: Array
    rcs_dbsm: Array
    snr_db: Array
    range_m: Array
    azimuth_rad: Array
    elevation_rad: Array
    radial_velocity_mps: Array
    instance_id: Array
    category: Array
    velocity_mps: Array
    origin: Array
    source_instance: Array
    true_position_m: Array

    def __len__(self) -> int:
        return len(self.range_m)


def scan_time_for(radar: MountedRadar, frame_time_s: float) -> float:
    """The scan time phase_s + n / rate_hz (integer n) of `radar` closest to `frame_time_s`."""
    n = np.round((frame_time_s - radar.phase_s) * radar.rate_hz)
    return float(radar.phase_s + n / radar.rate_hz)


def _slice_hits(hits: RayHits, a: int, b: int) -> RayHits:
    return RayHits(
        hits.distance_m[a:b],
        hits.object_index[a:b],
        hits.triangle_index[a:b],
        hits.normal[a:b],
        hits.cos_incidence[a:b],
    )


@dataclass(frozen=True, eq=False)
class _ScanJob:
    """What one radar's scan needs after the fan cast: its inputs, hits (F rays) and random streams."""

    scene: Scene
    config: RadarConfig
    radar: MountedRadar
    state: SensorState
    fan: Fan
    hits: RayHits
    kin: Kinematics
    planes: Planes
    rng: StreamRng
    rain_rate_mmph: float
    returns: SurfaceReturns | None = None  # the surface patches, where the rig computed them for all radars


@dataclass(frozen=True, eq=False)
class _Scattered:
    """Step 2-3 of one scan: the surface patches, their direct scatterers and the ghost candidates."""

    returns: SurfaceReturns
    direct: Scatterers
    ghosts: GhostCandidates | None


@dataclass(frozen=True, eq=False)
class _Detected:
    """Steps 4-6 of one scan, D detections: measured SNR and cell values, the truth of each one's dominant
    scatterer (origin, object, instance, exact velocity and position, true v_r) and the interference
    candidates of step 7."""

    cells: Cells
    hit: Array
    measured_snr: Array
    origin: Array
    object_index: Array
    source: Array
    velocity_mps: Array
    position_m: Array
    radial_velocity_mps: Array
    interference: InterferenceCandidates


def _scatter(job: _ScanJob) -> _Scattered:
    """Steps 2-3: surface patches, direct scatterers with range spread, the ghosts' draws and paths."""
    cfg, mp = job.config, job.config.multipath
    returns = job.returns
    if returns is None:
        patches = surface_returns if USE_COMPILED else surface_returns_numpy
        returns = patches(job.scene, cfg, job.fan, job.state, job.hits, job.kin, job.rain_rate_mmph)
    direct = (direct_scatterers if USE_COMPILED else direct_scatterers_numpy)(
        cfg, job.fan, job.state, returns, job.kin
    )
    candidates = None
    if len(job.planes) or mp.double_bounce_probability or mp.underbody_probability:
        rng = job.rng(STREAM_GHOSTS)
        candidates = ghost_candidates(cfg, job.fan, job.state, returns, job.planes, rng, job.rain_rate_mmph)
    return _Scattered(returns, direct, candidates)


def _detect(job: _ScanJob, scattered: _Scattered, ghost_clear: Array) -> _Detected:
    """Steps 4-6 (coverage, aliasing, cell merge, fluctuation and CFAR, peak search) and the truth of each
    detection's dominant scatterer; `ghost_clear` (G,): the image ghosts' paths that are unoccluded."""
    cfg, ret = job.config, scattered.returns
    parts = [scattered.direct]
    if scattered.ghosts is not None:
        parts.append(
            ghosts_of(cfg, job.state, ret, job.planes, scattered.ghosts, ghost_clear, job.rain_rate_mmph)
        )
    sc = Scatterers.concat(parts)
    keep, cells = (covered_cells if USE_COMPILED else covered_cells_numpy)(cfg, job.state, sc)
    outcome = detect_cells(cfg, cells.snr, job.rng(STREAM_DETECTION))
    hit = np.flatnonzero(outcome.detected)
    if cfg.peak_search:
        peaks = local_maxima if USE_COMPILED else local_maxima_numpy
        hit = hit[peaks(cells.key[hit], outcome.measured_snr[hit])]
    dom = keep[cells.dominant[hit]]  # strongest scatterer of each detection
    origin = sc.origin[dom]
    parent = sc.parent[dom]
    source = ret.instance_id[parent]
    v_true, p_true, vr_true = (
        np.take(ret.velocity_mps, parent, axis=0),  # take: 2-D row gathers, several times faster
        np.take(ret.position_m, parent, axis=0),
        ret.radial_velocity_mps[parent],
    )
    eligible = (origin == RadarOrigin.DIRECT) & (source > 0)
    rng = job.rng(STREAM_INTERFERENCE)
    interference = interference_candidates(cfg, job.state, job.planes, eligible, p_true, v_true, vr_true, rng)
    return _Detected(
        cells,
        hit,
        outcome.measured_snr[hit],
        origin,
        ret.object_index[parent],
        source,
        v_true,
        p_true,
        vr_true,
        interference,
    )


def _noise(job: _ScanJob) -> FalseAlarms:
    """CFAR false alarms on noise, then on rain, of one scan (sensor-frame geometry)."""
    fa = false_alarms(job.config, job.rng(STREAM_FALSE_ALARMS))
    if job.rain_rate_mmph <= 0.0:
        return fa  # no rain, no clutter: its stream is not even seeded (the others are independent of it)
    v_sensor = job.state.world_R_sensor.T @ job.state.velocity_mps
    rain = rain_clutter(job.config, job.rain_rate_mmph, v_sensor, job.rng(STREAM_RAIN_CLUTTER))
    return FalseAlarms(
        *(np.concatenate([getattr(fa, f), getattr(rain, f)]) for f in FalseAlarms.__dataclass_fields__)
    )


def _strongest(snr: Array, cap: int) -> Array:
    """Indices (in order) of the `cap` largest of snr (N,), all of them when N <= cap (stable on ties)."""
    if len(snr) <= cap:
        return np.arange(len(snr))
    return np.sort(np.argsort(-snr, kind="stable")[:cap])


def _labels(scene: Scene, det: _Detected, corrupted: Array) -> tuple[Array, Array, Array]:
    """(D,) uint8 origin (INTERFERENCE where `corrupted`), int32 instance id and uint8 category of the
    detections; ghosts are nothing real (instance and category 0)."""
    origin = det.origin.copy()
    origin[corrupted] = RadarOrigin.INTERFERENCE
    real = origin < RadarOrigin.GHOST_GROUND
    instance = np.where(real, det.source, 0).astype(np.int32)
    category = np.where(real, scene_tables(scene)[1][det.object_index], 0).astype(np.uint8)
    return origin, instance, category


def _report(job: _ScanJob, det: _Detected, interference_clear: Array) -> RadarDetections:
    """Steps 7-9: interference on the detections (`interference_clear`: its image paths unoccluded), noise
    and rain alarms, measurement noise, the `max_detections` strongest, as RadarDetections."""
    cfg = job.config
    shift, corrupted = interference_of(cfg, det.interference, interference_clear, det.radial_velocity_mps)
    origin, instance, category = _labels(job.scene, det, corrupted)
    fa = _noise(job)
    cells, hit = det.cells, det.hit
    r_all = np.concatenate([cells.range_m[hit], fa.range_m])
    az_all = np.concatenate([cells.azimuth_rad[hit], fa.azimuth_rad])
    el_all = np.concatenate([cells.elevation_rad[hit], fa.elevation_rad])
    v_all = np.concatenate([cells.radial_velocity_mps[hit] + shift, fa.radial_velocity_mps])
    snr_all = np.concatenate([det.measured_snr, fa.measured_snr])
    meas = measure(cfg, r_all, az_all, el_all, v_all, snr_all, job.rng(STREAM_MEASUREMENT))
    chosen = _strongest(snr_all, cfg.max_detections)
    r, v = meas.range_m[chosen], meas.radial_velocity_mps[chosen]
    az, el = meas.azimuth_rad[chosen], meas.elevation_rad[chosen]
    snr = snr_all[chosen]
    rows = _report_rows if USE_COMPILED else _report_rows_numpy
    points, vrel, instance_id, category_id, velocity, origin_id, source, position = rows(
        chosen, meas, det, origin, instance, category
    )
    return RadarDetections(
        name=job.radar.name,
        scan_time_s=job.state.scan_time_s,
        world_T_sensor=job.state.world_T_sensor,
        ego_T_sensor=job.radar.ego_T_sensor,
        points_m=points,
        vrel_mps=vrel,
        rcs_dbsm=reported_rcs_dbsm(cfg, snr, r, az, el).astype(np.float32),
        snr_db=10.0 * np.log10(snr),
        range_m=r,
        azimuth_rad=az,
        elevation_rad=el,
        radial_velocity_mps=v,
        instance_id=instance_id,
        category=category_id,
        velocity_mps=velocity,
        origin=origin_id,
        source_instance=source,
        true_position_m=position,
    )


def _report_rows(
    chosen: Array, meas: Measured, det: _Detected, origin: Array, instance: Array, category: Array
) -> tuple[Array, ...]:
    """points_m, vrel_mps and the truth (instance, category, velocity, origin, source instance, position) of
    the reported rows `chosen` of the detections and then the noise alarms, in one compiled pass."""
    return kernels.report_rows(
        chosen,
        meas.range_m,
        meas.radial_velocity_mps,
        meas.azimuth_rad,
        meas.elevation_rad,
        instance,
        category,
        det.velocity_mps,
        origin,
        det.source,
        det.position_m,
        int(RadarOrigin.NOISE),
    )


def _report_rows_numpy(
    chosen: Array, meas: Measured, det: _Detected, origin: Array, instance: Array, category: Array
) -> tuple[Array, ...]:
    """The numpy reference of `_report_rows`."""
    nf = len(meas.range_m) - len(instance)
    u = directions_of(meas.azimuth_rad[chosen], meas.elevation_rad[chosen])
    zi = np.zeros(nf, np.int32)
    return (
        meas.range_m[chosen][:, None] * u,
        meas.radial_velocity_mps[chosen][:, None] * u,
        np.concatenate([instance, zi])[chosen],
        np.concatenate([category, np.zeros(nf, np.uint8)])[chosen],
        np.take(np.concatenate([det.velocity_mps, np.zeros((nf, 3))]), chosen, axis=0),
        np.concatenate([origin, np.full(nf, RadarOrigin.NOISE, np.uint8)])[chosen],
        np.concatenate([det.source, zi])[chosen].astype(np.int32),
        np.take(np.concatenate([det.position_m, np.full((nf, 3), np.nan)]), chosen, axis=0),
    )


def _scan_all(caster: RayCaster | None, jobs: Sequence[_ScanJob]) -> list[RadarDetections]:
    """Steps 2-9 for every radar's scan, with one occlusion cast for all radars' ghost paths and one for
    all their interference paths (caster None: no occlusion test)."""
    no_legs = np.zeros(0, dtype=bool)
    scattered = [_scatter(job) for job in jobs]
    legs = [s.ghosts.legs for s in scattered if s.ghosts is not None]
    clear = iter(cast_legs(caster, legs))
    detected = [
        _detect(job, s, no_legs if s.ghosts is None else next(clear))
        for job, s in zip(jobs, scattered, strict=True)
    ]
    clear = iter(cast_legs(caster, [d.interference.legs for d in detected]))
    return [_report(job, d, next(clear)) for job, d in zip(jobs, detected, strict=True)]


def scan_radar(
    scene: Scene,
    caster: RayCaster,
    radar: MountedRadar,
    scan_time_s: float,
    config: RadarConfig,
    rng: StreamRng,
    rain_rate_mmph: float = 0.0,
) -> RadarDetections:
    """One scan of one radar at `scan_time_s`, detections in the radar's own frame (RadarDetections)."""
    radar_specific_attenuation_db_per_km(rain_rate_mmph)  # validates the rain rate
    state = sensor_state(scene.ego, radar, scan_time_s)
    fan = fan_of(config)
    origins, directions, max_range = fan_rays(fan, state)
    hits = caster.cast(origins, directions, scan_time_s, max_range)
    planes = planes_of(scene.reflectors, config)
    kin = kinematics_at(scene, np.array([scan_time_s]))[0]
    job = _ScanJob(scene, config, radar, state, fan, hits, kin, planes, rng, rain_rate_mmph)
    return _scan_all(caster, [job])[0]


def _configs(config: RadarConfig | Sequence[RadarConfig], n: int) -> list[RadarConfig]:
    if isinstance(config, RadarConfig):
        return [config] * n
    configs = list(config)
    if len(configs) != n or not all(isinstance(c, RadarConfig) for c in configs):
        raise InputError(f"radar config: give one RadarConfig or one per radar ({n}), got {len(configs)}")
    return configs


@dataclass(frozen=True, eq=False)
class RigRays:
    """All radars' rays of one frame, concatenated: origins_m, directions (N, 3) world, times_s (N,) scan time
    of each ray's radar, max_range_m (N,); bounds (R + 1,) slices per radar; states and fans per radar."""

    origins_m: Array
    directions: Array
    times_s: Array
    max_range_m: Array
    bounds: Array
    states: list[SensorState]
    fans: list[Fan]


def rig_rays(scene: Scene, rig: Rig, frame_time_s: float, configs: Sequence[RadarConfig]) -> RigRays:
    """The ray fans of every radar of the rig at its scan time closest to the frame time."""
    times = [scan_time_for(r, frame_time_s) for r in rig.radars]
    if USE_COMPILED:  # one ego motion call for the rig
        states = sensor_states(scene.ego, rig.radars, times)
    else:
        states = [sensor_state(scene.ego, r, t) for r, t in zip(rig.radars, times, strict=True)]
    fans = [fan_of(c) for c in configs]
    rays = [fan_rays(f, s) for f, s in zip(fans, states, strict=True)]
    bounds = np.cumsum([0] + [len(f) for f in fans])
    if not rays:
        z3 = np.zeros((0, 3))
        return RigRays(z3, z3, np.zeros(0), np.zeros(0), bounds, states, fans)
    return RigRays(
        np.concatenate([r[0] for r in rays]),
        np.concatenate([r[1] for r in rays]),
        np.concatenate([np.full(len(f), s.scan_time_s) for f, s in zip(fans, states, strict=True)]),
        np.concatenate([r[2] for r in rays]),
        bounds,
        states,
        fans,
    )


def rig_scans(
    scene: Scene,
    caster: RayCaster,
    rig: Rig,
    frame_time_s: float,
    config: RadarConfig | Sequence[RadarConfig],
    rng_for: RigRng,
    rain_rate_mmph: float = 0.0,
) -> list[RadarDetections]:
    """Each radar's scan closest to the frame time, in its own frame; one ray-cast for all radars."""
    radar_specific_attenuation_db_per_km(rain_rate_mmph)  # validates the rain rate
    configs = _configs(config, len(rig.radars))
    if not rig.radars:
        return []
    rays = rig_rays(scene, rig, frame_time_s, configs)
    hits = cast_fans(caster, rays)
    times = np.array([st.scan_time_s for st in rays.states])
    # compiled path: the motion of the objects hit only (no other kinematics row is read)
    hit_objects = np.unique(hits.object_index[hits.hit]) if USE_COMPILED else None
    kins = kinematics_at(scene, times, hit_objects)
    returns: list[SurfaceReturns | None] = [None] * len(configs)
    if USE_COMPILED and all(c == configs[0] for c in configs):  # one fan: the patches of all radars at once
        returns = list(
            surface_returns_rig(scene, configs[0], rays.fans[0], rays.states, hits, kins, rain_rate_mmph)
        )
    jobs = [
        _ScanJob(
            scene,
            cfg,
            radar,
            rays.states[i],
            rays.fans[i],
            _slice_hits(hits, int(rays.bounds[i]), int(rays.bounds[i + 1])),
            kins[i],
            planes_of(scene.reflectors, cfg),
            functools.partial(rng_for, i),
            rain_rate_mmph,
            returns[i],
        )
        for i, (radar, cfg) in enumerate(zip(rig.radars, configs, strict=True))
    ]
    return _scan_all(caster, jobs)


def cast_fans(caster: RayCaster, rays: RigRays) -> RayHits:
    """Step 1: the first hits of every radar's fan, one ray-cast for the whole rig."""
    return caster.cast(rays.origins_m, rays.directions, rays.times_s, rays.max_range_m)


RADAR_TRANSFORMS = ("per_sweep", "static")


def fuse(
    scans: Sequence[RadarDetections],
    rig: Rig,
    world_T_ego_frame: Array,
    frame_time_s: float,
    transform: str = "per_sweep",
) -> tuple[RadarScan, RadarTruth]:
    """Fuse per-radar scans into the ego frame at the frame time (positions), vrel kept per radar.

    transform: "per_sweep" | "static", what `RadarScan.ego_T_radar` holds (module docstring)."""
    if transform not in RADAR_TRANSFORMS:
        raise InputError(f"radar transform {transform!r}; allowed: {', '.join(RADAR_TRANSFORMS)}")
    if not scans:
        return RadarScan.empty(rig.ego_T_radar), RadarTruth.empty()
    ego_T_world = np.linalg.inv(world_T_ego_frame)
    points, vrel, rcs, rid, dt, per_sweep = [], [], [], [], [], []
    inst, cat, vel, origin, source = [], [], [], [], []
    for i, s in enumerate(scans):
        ego_T_sensor = ego_T_world @ s.world_T_sensor
        per_sweep.append(ego_T_sensor)
        points.append(s.points_m @ ego_T_sensor[:3, :3].T + ego_T_sensor[:3, 3])
        vrel.append(s.vrel_mps)
        rcs.append(s.rcs_dbsm)
        rid.append(np.full(len(s), i, np.uint8))
        dt.append(np.full(len(s), s.scan_time_s - frame_time_s, np.float32))
        inst.append(s.instance_id)
        cat.append(s.category)
        vel.append(s.velocity_mps @ world_T_ego_frame[:3, :3])
        origin.append(s.origin)
        source.append(s.source_instance)
    scan = RadarScan(
        np.concatenate(points),
        np.concatenate(vrel),
        np.concatenate(rcs).astype(np.float32),
        np.concatenate(rid),
        np.stack(per_sweep) if transform == "per_sweep" else rig.ego_T_radar,
        np.concatenate(dt),
        transform,
    )
    truth = RadarTruth(
        np.concatenate(inst).astype(np.int32),
        np.concatenate(cat).astype(np.uint8),
        np.concatenate(vel),
        np.concatenate(origin).astype(np.uint8),
        np.concatenate(source).astype(np.int32),
        np.stack([m.ego_T_sensor for m in rig.radars]),  # the physical mounts, whatever the calibration says
    )
    return scan, truth


def simulate_radars(
    scene: Scene,
    caster: RayCaster,
    rig: Rig,
    frame_time_s: float,
    config: RadarConfig | Sequence[RadarConfig],
    rng_for: RigRng,
    rain_rate_mmph: float = 0.0,
    transform: str = "per_sweep",
) -> tuple[RadarScan, RadarTruth]:
    """All radars of the rig for the frame at `frame_time_s`, fused in the ego frame (module docstring).

    config: one RadarConfig for all radars or one per radar. rng_for(radar_index, stream) -> Generator.
    rain_rate_mmph: rain rate for the two-way ITU-R P.838-3 attenuation (0: clear).
    transform: "per_sweep" | "static", the kind of `radar_to_refego_tf` written (module docstring).
    Returns the RadarScan (`radar`, `radar_id`, `radar_to_refego_tf`, `radar_dt` on disk) and its truth.
    """
    if transform not in RADAR_TRANSFORMS:
        raise InputError(f"radar transform {transform!r}; allowed: {', '.join(RADAR_TRANSFORMS)}")
    scans = rig_scans(scene, caster, rig, frame_time_s, config, rng_for, rain_rate_mmph)
    scans = [s if r.is_exact else _as_reported(s, r, scene) for s, r in zip(scans, rig.radars, strict=True)]
    pose = scene.ego.pose(np.array([frame_time_s]))[0]
    return fuse(scans, rig, pose, frame_time_s, transform)


def _as_reported(scan: RadarDetections, radar: MountedRadar, scene: Scene) -> RadarDetections:
    """The scan as a miscalibrated system places it: at its reported time (true + time_offset_s), with the
    calibrated extrinsics. Detections stay in the sensor frame as measured; truth is untouched."""
    t = scan.scan_time_s + radar.time_offset_s
    world_T_sensor = scene.ego.pose(np.array([t]))[0] @ radar.ego_T_reported
    return dataclasses.replace(
        scan, scan_time_s=t, world_T_sensor=world_T_sensor, ego_T_sensor=radar.ego_T_reported
    )
