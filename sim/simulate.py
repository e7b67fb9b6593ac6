"""Frames from a scene and a rig: every lidar sweeps, every radar scans, exact ground truth attached.

Determinism: frame k draws its noise from np.random.default_rng([seed, k, sensor, stream]), so a frame's
content does not depend on which frames were simulated before it, on resuming, or on the executor.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

import sim.lidar as lidar
from dogflow.frame import ClutterKind, Frame, LidarScan, LidarTruth, RadarScan, RadarTruth
from sim.beam_footprint import (
    FootprintReturns,
    beam_returns,
    require_clear_weather,
    spans_motions,
    subrays_of,
)
from sim.ego_body import with_ego_body
from sim.groundtruth import lidar_truth
from sim.lidar import (
    Detections,
    LidarRays,
    Returns,
    Timing,
    clear_returns,
    detect,
    hard_target_returns,
    place_points,
    rig_sweeps,
    sweep_rays,
    sweep_rays_in_ego,
)
from sim.materials import reflectivity_of
from sim.motion import PosesAt, time_groups
from sim.radar import RadarConfig, simulate_radars
from sim.radar.streams import generator_for
from sim.raycast import RayHits, make_caster
from sim.raycast.base import EgoFrameRays
from sim.rig import MountedLidar, Rig
from sim.scene import Scene
from sim.weather import CLEAR, Weather, apply_lidar_weather, extinction
from sim.weather.particles import Particles
from sim.weather.road import mirror_candidates, road_surface
from sim.weather.spray import plume_returns, track_plumes

Array = np.ndarray


@dataclass(frozen=True)
class SimConfig:
    """timing: ray timing and stored frame (sim.lidar.Timing). backend: ray-casting backend.
    clutter_flow_valid: weather clutter counts as valid static background (True, the TruckScenes view) or
    is excluded from evaluation via flow_is_valid (False).
    weather: fog / rain / snow (sim.weather.Weather); clear by default (the lidar's clear-weather path).
    radar: the 4D radar model (sim.radar.RadarConfig), shared by every radar of the rig.
    radar_transform: "per_sweep" writes `radar_to_refego_tf` as DoGFlow's released preprocessing does (the
    ego motion over each radar's time offset inside); "static" writes the rig extrinsics (no offset
    compensation in the file), the switch that measures what compensating the offset is worth.
    """

    timing: Timing = Timing.RAW
    backend: str = "embree"
    clutter_flow_valid: bool = True
    weather: Weather = CLEAR
    radar: RadarConfig = field(default_factory=RadarConfig)
    radar_transform: str = "per_sweep"


@dataclass(frozen=True, eq=False)
class LidarSweep:
    """One lidar's detected points with what ground truth needs."""

    stored_m: Array  # (D, 3) ego frame at the frame time (per timing)
    world_m: Array  # (D, 3) world position of the stored point at its capture time
    times_s: Array  # (D,) capture times
    intensity: Array  # (D,) float32
    object_index: Array  # (D,) int32
    clutter_kind: Array  # (D,) uint8
    clutter_source: Array  # (D,) int32 object whose spray / road image a clutter point is (-1: none)
    mixed_fraction: Array  # (D,) float32 power share of other objects in a mixed pixel (sim.beam_footprint)
    other_object: Array  # (D,) int32 strongest other object in a mixed pixel (-1: none)

    @staticmethod
    def empty(n: int) -> LidarSweep:
        """Unfilled arrays for n points."""
        f32, i32 = np.float32, np.int32
        return LidarSweep(
            np.empty((n, 3)),
            np.empty((n, 3)),
            np.empty(n),
            np.empty(n, f32),
            np.empty(n, i32),
            np.empty(n, np.uint8),
            np.empty(n, i32),
            np.empty(n, f32),
            np.empty(n, i32),
        )

    def rows(self, a: int, b: int) -> LidarSweep:
        """Views of points a..b."""
        return LidarSweep(*(getattr(self, f.name)[a:b] for f in dataclasses.fields(self)))


@dataclass(frozen=True, eq=False)
class _Detected:
    """One sweep's returns and detections, with what placing its points needs (`Simulator._store`)."""

    mounted: MountedLidar
    rays: LidarRays  # the rays the returns are along (a footprint's merged beams)
    returns: Returns
    det: Detections
    footprint: FootprintReturns | None


class Simulator:
    def __init__(
        self,
        scene: Scene,
        rig: Rig,
        seed: int = 0,
        config: SimConfig | None = None,
        start_time_s: float = 0.0,
    ):
        self.scene = with_ego_body(scene, rig.ego_body)  # the rig's own body occludes its sensors
        self.rig, self.seed = rig, seed
        self.config = config or SimConfig()
        self.start_time_s = start_time_s
        self.caster = make_caster(self.scene, self.config.backend)
        self.footprint = any(m.spec.footprint_ring_subrays > 0 for m in rig.lidars)  # sim.beam_footprint
        require_clear_weather(self.footprint, self.config.weather.is_clear)
        self._rays_in_ego: EgoFrameRays | None = None  # every lidar's rays in the ego frame, made once
        if rig.lidars and not self.footprint:
            origins, directions = zip(*map(sweep_rays_in_ego, rig.lidars), strict=True)
            ego_origins, ego_directions = np.concatenate(origins), np.concatenate(directions)
            ego_origins.setflags(write=False)  # the caster keys its own-body rows on these rays
            ego_directions.setflags(write=False)
            self._rays_in_ego = EgoFrameRays(ego_origins, ego_directions)
            far_m = np.concatenate(
                [np.full(len(d), m.spec.max_range_m) for m, d in zip(rig.lidars, directions, strict=True)]
            )
            far_m.setflags(write=False)
            self._far_m = far_m  # every ray's far limit: the sweeps' sizes are fixed per lidar

    @cached_property
    def _reflectivity_by_triangle(self) -> tuple[Array, Array]:
        """Lidar reflectivity (F,) of every triangle of the scene, object after object, and each object's
        first row (K,) there (sim.lidar.clear_returns)."""
        objects = self.scene.objects
        sizes = [len(o.asset.faces) for o in objects]
        first = np.cumsum([0, *sizes[:-1]]).astype(np.int64)
        owner = np.repeat(np.arange(len(objects), dtype=np.int32), sizes)
        triangle = (np.arange(sum(sizes)) - np.repeat(first, sizes)).astype(np.int32)
        return reflectivity_of(self.scene.hit_material(owner, triangle)), first

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rig.frame_rate_hz

    def frame_time_s(self, k: int) -> float:
        return self.start_time_s + k * self.dt_s

    @staticmethod
    def timestamp_us(t_s: float) -> int:
        return round(t_s * 1e6)

    def rng(self, k: int, sensor: int, stream: int = 0) -> np.random.Generator:
        """Generator of frame k, sensor index (lidars 0.., radars 100..), and a stream per model:
        np.random.default_rng([seed, k, sensor, stream]), seeded by the cheaper `generator_for`."""
        return generator_for([self.seed, k, sensor, stream])

    def _surface_clutter(
        self, index: int, k: int, rays, hits, reflectivity: Array
    ) -> tuple[Array, Particles]:
        """Wet / snowy road reflectivity (N,) and the road-mirror and spray candidates of one sweep.

        Road draws: stream 2 of the lidar (weather particles keep stream 1); spray droplets: stream 3.
        """
        weather, spec = self.config.weather, self.rig.lidars[index].spec
        is_ground = self.scene.is_ground
        reflectivity, flooded = road_surface(weather, hits, reflectivity, is_ground, self.rng(k, index, 2))
        parts = []
        if flooded.any():

            def material(h):
                return reflectivity_of(self.scene.hit_material(h.object_index, h.triangle_index))

            parts.append(
                mirror_candidates(spec, weather, rays, hits, flooded, self.caster, material, is_ground)
            )
        tracks = track_plumes(self.scene, weather, self.frame_time_s(k))
        if tracks:
            alpha = extinction(weather).total_per_m
            spray_rng = self.rng(k, index, 3)
            parts.append(
                plume_returns(spec, weather, tracks, self.scene, rays, hits.distance_m, alpha, spray_rng)
            )
        return reflectivity, Particles.concatenate(parts)

    def _beams_and_rays(self, mounted: MountedLidar, frame_time_s: float) -> tuple[LidarRays, LidarRays]:
        """A sweep's beams and the rays cast for them: the beams themselves, or with the beam footprint
        model on, each beam's sub-rays (sim.beam_footprint)."""
        beams = sweep_rays(mounted, self.scene.ego, frame_time_s, self.config.timing)
        if mounted.spec.footprint_ring_subrays > 0:
            return beams, subrays_of(mounted.spec, beams)
        return beams, beams

    def _cast_sweeps(self, k: int) -> list[tuple[LidarRays, LidarRays, RayHits]]:
        """Every lidar's beams, rays and hits of frame k, from one cast of them all (the caster's cost per
        moving mesh is paid once per frame, not once per lidar; each ray's hit does not depend on the
        others)."""
        t = self.frame_time_s(k)
        if self.footprint:
            beams, rays = zip(*(self._beams_and_rays(m, t) for m in self.rig.lidars), strict=True)
            ranges = [np.full(len(r), m.spec.max_range_m) for r, m in zip(rays, self.rig.lidars, strict=True)]
            hits = self.caster.cast(
                np.concatenate([r.origins_m for r in rays]),
                np.concatenate([r.directions for r in rays]),
                np.concatenate([r.times_s for r in rays]),
                np.concatenate(ranges),
            )
        else:  # every sweep written once into the cast's arrays
            sweeps, origins, directions, times = rig_sweeps(
                self.rig.lidars, self.scene.ego, t, self.config.timing
            )
            beams = rays = tuple(sweeps)
            # fixed in the ego frame: the own body's candidates are culled there
            hits = self.caster.cast(origins, directions, times, self._far_m, self._rays_in_ego)
        cuts = np.cumsum([len(r) for r in rays])[:-1]
        parts = zip(*(np.split(getattr(hits, f.name), cuts) for f in dataclasses.fields(hits)), strict=True)
        return list(zip(beams, rays, (RayHits(*part) for part in parts), strict=True))

    def lidar_sweep(
        self, index: int, k: int, cast: tuple[LidarRays, LidarRays, RayHits] | None = None
    ) -> LidarSweep:
        """The sweep of lidar `index` for frame k (detection noise: stream 0; weather particles: stream 1;
        road: stream 2; spray droplets: stream 3); `cast`: its beams, rays and hits when already cast
        (`_cast_sweeps`)."""
        detected = self._detected(index, k, cast)
        out = LidarSweep.empty(len(detected.det.rows))
        self._store(detected, k, out)
        return out

    def _detected(self, index: int, k: int, cast: tuple[LidarRays, LidarRays, RayHits] | None) -> _Detected:
        """Lidar `index`'s returns and detections of frame k (`lidar_sweep`)."""
        mounted = self.rig.lidars[index]
        spec = mounted.spec
        footprint = spec.footprint_ring_subrays > 0  # beam footprint: sub-rays cast, merged into returns
        if cast is None:
            beams, rays = self._beams_and_rays(mounted, self.frame_time_s(k))
            hits = self.caster.cast(rays.origins_m, rays.directions, rays.times_s, spec.max_range_m)
        else:
            beams, rays, hits = cast
        weather = self.config.weather
        if weather.is_clear and lidar.USE_COMPILED:  # the clear path draws no weather numbers
            returns = clear_returns(spec, hits, *self._reflectivity_by_triangle)
        else:
            reflectivity = reflectivity_of(self.scene.hit_material(hits.object_index, hits.triangle_index))
            if weather.is_clear:
                returns = hard_target_returns(spec, hits, reflectivity)
            else:
                reflectivity, extra = self._surface_clutter(index, k, rays, hits, reflectivity)
                returns = apply_lidar_weather(
                    spec, weather, rays, hits, reflectivity, self.rng(k, index, stream=1), extra
                )
        fp = beam_returns(spec, beams, returns) if footprint else None
        if fp is not None:  # the footprint merges sub-rays into returns along their beams
            rays, returns = fp.rays, fp.returns
        return _Detected(mounted, rays, returns, detect(spec, returns, self.rng(k, index)), fp)

    def _store(self, detected: _Detected, k: int, out: LidarSweep) -> None:
        """Write the detected points of one sweep (`_detected`) into `out` (rows of a sweep or of a frame;
        the gathers clip, which never buffers: the rows are in range)."""
        frame_time_s = self.frame_time_s(k)
        mounted, rays, returns, det, fp = (
            detected.mounted,
            detected.rays,
            detected.returns,
            detected.det,
            detected.footprint,
        )
        d = det.rows  # the detected rays, in firing order
        beam = d if fp is None else fp.beam[d]  # the beam of each detected return
        if fp is None:
            out.mixed_fraction[:], out.other_object[:] = 0.0, -1
        else:
            np.take(fp.mixed_fraction, d, out=out.mixed_fraction, mode="clip")
            np.take(fp.other_object, d, out=out.other_object, mode="clip")
        np.take(rays.times_s, d, out=out.times_s, mode="clip")
        placed = False
        if mounted.ego_T_calibrated is None:  # compiled: world and stored points in one pass
            frame_pose = (
                None
                if self.config.timing == Timing.RAW
                else PosesAt.of(self.scene.ego, np.array([frame_time_s]))
            )
            placed = place_points(rays, d, det.range_m, frame_pose, (out.world_m, out.stored_m)) is not None
        if not placed:
            out.world_m[:], out.stored_m[:] = self._place_numpy(
                mounted, rays, beam, det.range_m, d, frame_time_s
            )
        out.intensity[:] = det.intensity
        np.take(returns.object_index, d, out=out.object_index, mode="clip")
        np.take(returns.clutter_kind, d, out=out.clutter_kind, mode="clip")
        if returns.clutter_source is None:
            out.clutter_source[:] = -1
        else:
            np.take(returns.clutter_source, d, out=out.clutter_source, mode="clip")

    def _place_numpy(
        self,
        mounted: MountedLidar,
        rays: LidarRays,
        beam: Array,
        range_m: Array,
        d: Array,
        frame_time_s: float,
    ) -> tuple[Array, Array]:
        """The numpy reference of sim.lidar.place_points, with a wrong calibration too: world positions
        (D, 3) of the points measured at range_m (D,) along the detected rays d (D,) of `rays` (beam (D,):
        their beams in the sweep), and their stored ego-frame coordinates (D, 3) (per timing)."""
        o, u, t = np.take(rays.origins_m, d, axis=0), np.take(rays.directions, d, axis=0), rays.times_s[d]
        # the measured point on the physical ray: the material point whose motion is its truth
        world_meas = o + range_m[:, None] * u
        world_stored = world_meas
        if mounted.ego_T_calibrated is not None:
            # a wrong calibration: the ranges measured along the physical rays are placed along the rays
            # the calibration believes in (same firing order and times), truth stays on the physical rays
            believed = sweep_rays(
                MountedLidar(mounted.spec, mounted.ego_T_calibrated),
                self.scene.ego,
                frame_time_s,
                self.config.timing,
                rows=beam,
            )
            world_stored = believed.origins_m + range_m[:, None] * believed.directions
        ego = self.scene.ego
        if self.config.timing == Timing.RAW:
            times, group = time_groups(t)  # firing times repeat per column: evaluate the ego once per column
            stored = PosesAt.of(ego, times).to_body(world_stored, group)
        else:
            stored = PosesAt.of(ego, np.array([frame_time_s])).to_body(
                world_stored, np.zeros(len(t), np.int64)
            )
        return world_meas, stored

    def lidar_frame(self, k: int) -> tuple[LidarScan, LidarTruth]:
        """All lidars of frame k fused in the ego frame, with exact ground truth: each sweep's points
        written once, into its rows of the frame's arrays."""
        t = self.frame_time_s(k)
        casts = self._cast_sweeps(k)
        detected = [self._detected(i, k, cast) for i, cast in enumerate(casts)]
        sizes = [len(x.det.rows) for x in detected]
        sweep = LidarSweep.empty(sum(sizes))
        ends = np.cumsum(sizes)
        for x, e, n in zip(detected, ends, sizes, strict=True):
            self._store(x, k, sweep.rows(int(e - n), int(e)))
        lidar_id = np.repeat(np.arange(len(sizes), dtype=np.uint8), sizes)
        scan = LidarScan(
            sweep.stored_m,
            sweep.intensity,
            lidar_id,
            (sweep.times_s - t).astype(np.float32),
            self.rig.ego_T_lidar,
        )
        truth = lidar_truth(
            self.scene,
            sweep.object_index,
            sweep.world_m,
            sweep.times_s,
            sweep.stored_m,
            self.scene.ego.pose(np.array([t]))[0],
            self.scene.ego.pose(np.array([t + self.dt_s]))[0],
            self.dt_s,
            sweep.clutter_kind,
            self.config.clutter_flow_valid,
        )
        if not self.config.weather.is_clear:
            src = sweep.clutter_source
            ids = np.where(src >= 0, self.scene.instance_ids[np.maximum(src, 0)], 0).astype(np.int32)
            truth = dataclasses.replace(truth, clutter_source_instance=ids)
        if self.footprint:  # mixed pixels: labelled; invalid where their contributors move differently
            spans = spans_motions(sweep.object_index, sweep.other_object, self.scene.is_static)
            valid = truth.flow_is_valid & ~spans
            truth = dataclasses.replace(truth, flow_is_valid=valid, mixed_pixel=sweep.mixed_fraction)
        return scan, truth

    def radar_frame(self, k: int) -> tuple[RadarScan, RadarTruth]:
        """All radars at their scans closest to frame k, fused in the ego frame, with exact truth."""
        return simulate_radars(
            self.scene,
            self.caster,
            self.rig,
            self.frame_time_s(k),
            self.config.radar,
            lambda i, stream: self.rng(k, 100 + i, stream),
            self.config.weather.rain_rate_mmph,
            self.config.radar_transform,
        )

    def frame(self, k: int) -> Frame:
        t = self.frame_time_s(k)
        pose, next_pose = self.scene.ego.pose(np.array([t, t + self.dt_s]))
        scan, truth = self.lidar_frame(k)
        radar, radar_truth = self.radar_frame(k)
        return Frame(
            timestamp_us=self.timestamp_us(t),
            pose=pose,
            lidar=scan,
            radar=radar,
            ego_motion=np.linalg.inv(next_pose) @ pose,
            truth=truth,
            radar_truth=radar_truth,
        )


__all__ = ["ClutterKind", "SimConfig", "Simulator"]
