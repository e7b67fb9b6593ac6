"""Scatterers by ray casting: the radar's ray fan, the surface patches it hits, and their exact motion.

Each radar casts a fan of rays over its field of view at its scan time (the whole scan is treated as one
instant: the 11 ms coherent interval moves a 30 m/s target by 0.3 m, about one range cell). A ray stands
for the solid angle dOmega around it, so the surface patch it hits has projected area R^2 dOmega; its
radar cross-section follows from the material's scattering model (sim.radar.detection). Every hit carries
the exact world velocity of the material point at the scan time, v(p) = v_c + omega x (p - c)
(the rigid-body field of `BodyMotion.point_velocity_mps`, evaluated from each object's centre, centre
velocity and angular velocity at the scan time; a yaw rate about z on a flat road), the incidence angle,
the normal, the radar class of its material and the instance id of its object.

Range spread: a patch seen at incidence theta covers a range interval dR ~ R / cos(theta) (|n . e_az| d_az
+ |n . e_el| d_el) (first order in the ray spacing). A guardrail seen at grazing incidence spans many
0.22 m range cells per ray; putting all of its power in one cell would leave gaps between rays and make
counts depend on the fan density. Each patch is therefore split into k = ceil(dR / range resolution)
sub-scatterers (at most `range_spread_max_subscatterers`, over at most `range_spread_max_m`, and few enough
to keep each piece above `prune_snr_db`) with power / k each, spread over the patch on the hit surface,
each with its own direction and exact velocity, so range and Doppler stay coupled as on the real surface.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from functools import lru_cache

import numpy as np

from dogflow.frame import RadarOrigin
from sim.materials import radar_class_of
from sim.motion import BodyMotion, spin_velocity_mps
from sim.radar import kernels
from sim.radar.config import RadarConfig
from sim.radar.detection import antenna_gain, mean_snr, patch_rcs_m2
from sim.raycast.base import RayHits
from sim.rig import MountedRadar
from sim.scene import Scene

Array = np.ndarray


@dataclass(frozen=True, eq=False)
class SensorState:
    """A radar at its scan time: world pose and the exact world velocity of its phase centre.

    world_T_sensor: (4, 4). velocity_mps: (3,) world (ego velocity plus the lever-arm term omega x r).
    world_T_ego: (4, 4) ego pose at the scan time.
    """

    scan_time_s: float
    world_T_sensor: Array
    velocity_mps: Array
    world_T_ego: Array

    @property
    def position_m(self) -> Array:
        """(3,) world position of the sensor."""
        return self.world_T_sensor[:3, 3]

    @property
    def world_R_sensor(self) -> Array:
        """(3, 3) sensor-to-world rotation."""
        return self.world_T_sensor[:3, :3]

    def to_sensor(self, world_m: Array) -> Array:
        """(N, 3) sensor-frame coordinates of world points (N, 3)."""
        return (world_m - self.position_m) @ self.world_R_sensor


def sensor_state(ego: BodyMotion, radar: MountedRadar, scan_time_s: float) -> SensorState:
    """The state of `radar` on the ego at `scan_time_s` from the exact ego motion."""
    t = np.array([scan_time_s])
    world_T_ego = ego.pose(t)[0]
    world_T_sensor = world_T_ego @ radar.ego_T_sensor
    velocity = ego.point_velocity_mps(world_T_sensor[:3, 3][None], t)[0]
    return SensorState(float(scan_time_s), world_T_sensor, velocity, world_T_ego)


def sensor_states(
    ego: BodyMotion, radars: Sequence[MountedRadar], scan_times_s: Sequence[float]
) -> list[SensorState]:
    """`sensor_state` of every radar at its scan time, with one ego motion call for all of them (the motion
    is evaluated time by time: the same states, bit for bit)."""
    t = np.array(scan_times_s, dtype=np.float64)
    world_T_ego = ego.pose(t)
    world_T_sensor = [world_T_ego[i] @ r.ego_T_sensor for i, r in enumerate(radars)]
    positions = np.array([w[:3, 3] for w in world_T_sensor]).reshape(len(radars), 3)
    velocity = ego.point_velocity_mps(positions, t)
    return [
        SensorState(float(t[i]), world_T_sensor[i], velocity[i], world_T_ego[i]) for i in range(len(radars))
    ]


@dataclass(frozen=True, eq=False)
class Kinematics:
    """Rigid motion of every scene object at one time: centre_m (K, 3), velocity_mps (K, 3) of the body
    origin, angular_velocity_radps (K, 3); zeros for the static world."""

    centre_m: Array
    velocity_mps: Array
    angular_velocity_radps: Array

    def point_velocity_mps(self, object_index: Array, position_m: Array) -> Array:
        """(N, 3) exact world velocity v_c + omega x (p - c) of points (N, 3) on objects (N,)."""
        omega = self.angular_velocity_radps[object_index]
        spin = spin_velocity_mps(omega, position_m - self.centre_m[object_index])
        return self.velocity_mps[object_index] + spin


def kinematics_at(scene: Scene, times_s: Array, objects: Array | None = None) -> list[Kinematics]:
    """Kinematics of all objects at each of T times (one entry per time); one motion call per actor.

    objects: indices of the objects whose rows are read (those the rays hit), or None for all; the rows of
    the other moving objects stay zero (nothing reads them), so their motion calls are skipped."""
    times = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
    k = len(scene.objects)
    centre = np.zeros((len(times), k, 3))
    velocity = np.zeros((len(times), k, 3))
    omega = np.zeros((len(times), k, 3))
    moving = scene.moving_indices
    if objects is not None:
        read = set(np.asarray(objects).tolist())
        moving = [i for i in moving if i in read]
    for index in moving:
        motion = scene.objects[index].motion
        assert motion is not None
        centre[:, index] = motion.center_m(times)
        velocity[:, index] = motion.velocity_mps(times)
        omega[:, index] = motion.angular_velocity_radps(times)
    return [Kinematics(centre[i], velocity[i], omega[i]) for i in range(len(times))]


@dataclass(frozen=True, eq=False)
class Fan:
    """The ray fan in the sensor frame, F rays.

    directions: (F, 3) unit. azimuth_rad, elevation_rad: (F,). solid_angle_sr: (F,) dOmega per ray.
    e_az, e_el: (F, 3) unit tangents of increasing azimuth / elevation. step_az_rad: (F,) angular spacing
    to the neighbouring rays along e_az (d_az cos(el)); step_el_rad: (F,) along e_el. max_range_m: (F,)
    the range beyond which the ray's elevation is outside the range-dependent elevation FoV.
    """

    directions: Array
    azimuth_rad: Array
    elevation_rad: Array
    solid_angle_sr: Array
    e_az: Array
    e_el: Array
    step_az_rad: Array
    step_el_rad: Array
    max_range_m: Array

    def __len__(self) -> int:
        return len(self.azimuth_rad)


@lru_cache(maxsize=32)
def _fan_cached(
    fov_deg: float,
    step_deg: float,
    elevations_deg: tuple[float, ...],
    el_fov_deg: float,
    el_far_deg: float,
    near_m: float,
    max_m: float,
    blind: tuple[tuple[float, float], ...],
) -> Fan:
    n_half = int(np.floor(fov_deg / step_deg + 1e-9))
    az = np.deg2rad(np.arange(-n_half, n_half + 1) * step_deg)
    el_all = np.asarray(elevations_deg, dtype=np.float64)
    el_rows = np.deg2rad(el_all[np.abs(el_all) <= el_fov_deg + 1e-9])
    if len(el_rows) == 0:
        el_rows = np.zeros(1)
    if len(el_rows) > 1:
        gaps = np.diff(el_rows)
        step_el = 0.5 * (np.r_[gaps[0], gaps] + np.r_[gaps, gaps[-1]])
    else:
        step_el = np.deg2rad(np.array([1.0]))
    a, e = np.meshgrid(az, el_rows, indexing="ij")
    se = np.broadcast_to(step_el, a.shape)
    a, e, se = a.ravel(), e.ravel(), se.ravel()
    keep = np.ones(len(a), dtype=bool)
    for lo, hi in blind:
        keep &= ~((np.rad2deg(a) >= lo) & (np.rad2deg(a) <= hi))
    a, e, se = a[keep], e[keep], se[keep]
    ca, sa, ce, s_e = np.cos(a), np.sin(a), np.cos(e), np.sin(e)
    d = np.column_stack([ce * ca, ce * sa, s_e])
    e_az = np.column_stack([-sa, ca, np.zeros(len(a))])
    e_el = np.column_stack([-s_e * ca, -s_e * sa, ce])
    step_az = np.deg2rad(step_deg) * ce
    solid = step_az * se
    abs_el = np.rad2deg(np.abs(e))
    span = max(el_fov_deg - el_far_deg, 1e-9)
    beyond = np.clip((el_fov_deg - abs_el) / span, 0.0, 1.0)
    max_r = np.where(abs_el <= el_far_deg + 1e-9, max_m, near_m + beyond * (max_m - near_m))
    se = np.ascontiguousarray(se)
    for arr in (d, a, e, solid, e_az, e_el, step_az, se, max_r):
        arr.setflags(write=False)
    return Fan(d, a, e, solid, e_az, e_el, step_az, se, max_r)


def fan_of(config: RadarConfig) -> Fan:
    """The (cached, read-only) ray fan of a configuration."""
    return _fan_cached(
        config.azimuth_fov_deg,
        config.fan_azimuth_step_deg,
        tuple(config.fan_elevations_deg),
        config.elevation_fov_deg,
        config.elevation_fov_far_deg,
        config.elevation_fov_near_range_m,
        config.max_range_m,
        tuple(tuple(s) for s in config.blind_sectors_deg),
    )


def fan_rays(fan: Fan, state: SensorState) -> tuple[Array, Array, Array]:
    """World-frame rays of one scan: origins (F, 3), unit directions (F, 3), max ranges (F,)."""
    directions = fan.directions @ state.world_R_sensor.T
    origins = np.empty_like(directions)
    origins[:] = state.position_m
    return origins, directions, fan.max_range_m


@dataclass(frozen=True, eq=False)
class SurfaceReturns:
    """Hit surface patches of one scan, H of them (misses, zero-RCS materials and weak patches removed).

    ray: (H,) int32 fan index. range_m: (H,) true range. position_m: (H, 3) world hit point.
    velocity_mps: (H, 3) exact world velocity of the material point. normal: (H, 3) world unit normal facing
    the ray. cos_incidence: (H,). radar_class: (H,) uint8 RadarClass. material: (H,) int16 index into
    sim.materials.MATERIALS. object_index: (H,) int32.
    instance_id: (H,) int32 (0 static world). rcs_m2: (H,) patch RCS. snr: (H,) mean SNR (linear).
    radial_velocity_mps: (H,) v_r = (v - v_sensor) . u, positive receding.
    """

    ray: Array
    range_m: Array
    position_m: Array
    velocity_mps: Array
    normal: Array
    cos_incidence: Array
    radar_class: Array
    material: Array
    object_index: Array
    instance_id: Array
    rcs_m2: Array
    snr: Array
    radial_velocity_mps: Array

    def __len__(self) -> int:
        return len(self.ray)

    def subset(self, rows: Array) -> SurfaceReturns:
        return SurfaceReturns(*(getattr(self, f.name)[rows] for f in fields(self)))


@dataclass(frozen=True, eq=False)
class Scatterers:
    """Point scatterers of one scan as the radar sees them, S of them (direct returns, ghosts).

    position_m: (S, 3) world, apparent position (ghosts: where the ghost appears).
    radial_velocity_mps: (S,) apparent range rate, unaliased, positive receding.
    snr: (S,) mean SNR (linear) before fluctuation.
    origin: (S,) uint8 RadarOrigin.
    parent: (S,) int64 row of the SurfaceReturns patch whose echo this is (its ground truth: object,
    instance, exact position and velocity of the hit point).
    """

    position_m: Array
    radial_velocity_mps: Array
    snr: Array
    origin: Array
    parent: Array

    def __len__(self) -> int:
        return len(self.snr)

    def subset(self, rows: Array) -> Scatterers:
        return Scatterers(*(getattr(self, f.name)[rows] for f in fields(self)))

    @staticmethod
    def concat(parts: list[Scatterers]) -> Scatterers:
        if len(parts) == 1:
            return parts[0]
        return Scatterers(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(Scatterers)))


@lru_cache(maxsize=8)
def scene_tables(scene: Scene) -> tuple[Array, Array]:
    """(K,) int32 instance id and (K,) uint8 AV2 category by object index, cached per scene (read-only)."""
    ids, cats = scene.instance_ids, scene.categories
    ids.setflags(write=False)
    cats.setflags(write=False)
    return ids, cats


@lru_cache(maxsize=32)
def _pattern_gain(config: RadarConfig) -> Array:
    fan = fan_of(config)
    gain = antenna_gain(config, fan.azimuth_rad, fan.elevation_rad)
    gain.setflags(write=False)
    return gain


def surface_returns(
    scene: Scene,
    config: RadarConfig,
    fan: Fan,
    state: SensorState,
    hits: RayHits,
    kin: Kinematics,
    rain_rate_mmph: float,
) -> SurfaceReturns:
    """Hit patches with RCS, mean SNR and exact velocity; patches below `prune_snr_db` are dropped.

    Rays stopped by the ego's own body are occluded and give no patch (the mounting structure's echo is
    not modelled as a detection). The patches' motion is compiled (sim.radar.kernels.patch_motion);
    `surface_returns_numpy` is its reference, equal bit for bit."""
    return _surface_returns(scene, config, fan, [state], hits, [kin], rain_rate_mmph, _patch_motion_compiled)[
        0
    ]


def surface_returns_numpy(
    scene: Scene,
    config: RadarConfig,
    fan: Fan,
    state: SensorState,
    hits: RayHits,
    kin: Kinematics,
    rain_rate_mmph: float,
) -> SurfaceReturns:
    """The numpy reference of `surface_returns` (the same patches, bit for bit)."""
    return _surface_returns(scene, config, fan, [state], hits, [kin], rain_rate_mmph, _patch_motion_numpy)[0]


PatchMotion = Callable[[Array, Array, Array, SensorState, Kinematics], tuple[Array, Array, Array]]
"""(range_m (H,), world directions u (H, 3), object_index (H,), sensor, kinematics) -> world hit points
(H, 3), their exact velocity (H, 3) and v_r = (v - v_s) . u (H,)."""


def _patch_motion_numpy(
    range_m: Array, u: Array, object_index: Array, state: SensorState, kin: Kinematics
) -> tuple[Array, Array, Array]:
    position = state.position_m + range_m[:, None] * u
    velocity = kin.point_velocity_mps(object_index, position)
    return position, velocity, np.einsum("ij,ij->i", velocity - state.velocity_mps, u)


def _patch_motion_compiled(
    range_m: Array, u: Array, object_index: Array, state: SensorState, kin: Kinematics
) -> tuple[Array, Array, Array]:
    return kernels.patch_motion(
        range_m,
        u,
        object_index,
        np.ascontiguousarray(state.position_m),
        state.velocity_mps,
        kin.centre_m,
        kin.velocity_mps,
        kin.angular_velocity_radps,
    )


def surface_returns_rig(
    scene: Scene,
    config: RadarConfig,
    fan: Fan,
    states: Sequence[SensorState],
    hits: RayHits,
    kins: Sequence[Kinematics],
    rain_rate_mmph: float,
) -> list[SurfaceReturns]:
    """`surface_returns` of R scans of one configuration cast together: hits (R F,) holds scan i's fan at rows
    i F to (i + 1) F. The steps that act on each patch alone run once on all scans' hits (the same values as
    scan by scan: elementwise), the motion scan by scan; the same patches as R calls, bit for bit."""
    return _surface_returns(scene, config, fan, states, hits, kins, rain_rate_mmph, _patch_motion_compiled)


def _surface_returns(
    scene: Scene,
    config: RadarConfig,
    fan: Fan,
    states: Sequence[SensorState],
    hits: RayHits,
    kins: Sequence[Kinematics],
    rain_rate_mmph: float,
    motion: PatchMotion,
) -> list[SurfaceReturns]:
    own = scene.is_ego_body
    on_world = hits.hit & ~own[np.maximum(hits.object_index, 0)] if own.any() else hits.hit
    row = np.flatnonzero(on_world & (hits.distance_m >= config.min_range_m))
    material = scene.hit_material(hits.object_index[row], hits.triangle_index[row])
    radar_class = radar_class_of(material)
    scatters = radar_class != 0
    row, material, cls = row[scatters], material[scatters], radar_class[scatters]
    ray = row % len(fan)  # scan row // F, fan ray row % F
    r = hits.distance_m[row]
    cos_inc = hits.cos_incidence[row]
    rcs = patch_rcs_m2(config, cls, cos_inc, fan.solid_angle_sr[ray] * r * r)
    gain = _pattern_gain(config)[ray]
    snr = mean_snr(config, rcs, r, None, None, 2.0 * r, rain_rate_mmph, pattern_gain=gain)
    keep = np.flatnonzero(snr >= 10.0 ** (config.prune_snr_db / 10.0))
    row, ray, r, cls, cos_inc, rcs, snr = (
        row[keep],
        ray[keep],
        r[keep],
        cls[keep],
        cos_inc[keep],
        rcs[keep],
        snr[keep],
    )
    material = material[keep]
    obj = hits.object_index[row]
    cuts = np.searchsorted(row, np.arange(len(states) + 1) * len(fan))
    out = []
    for i, (state, kin) in enumerate(zip(states, kins, strict=True)):
        s = slice(cuts[i], cuts[i + 1])
        position, velocity, v_r = motion(
            r[s], np.take(fan.directions, ray[s], axis=0) @ state.world_R_sensor.T, obj[s], state, kin
        )
        out.append(
            SurfaceReturns(
                ray=ray[s].astype(np.int32),
                range_m=r[s],
                position_m=position,
                velocity_mps=velocity,
                normal=np.take(hits.normal, row[s], axis=0),
                cos_incidence=cos_inc[s],
                radar_class=cls[s],
                material=material[s],
                object_index=obj[s],
                instance_id=scene_tables(scene)[0][obj[s]],
                rcs_m2=rcs[s],
                snr=snr[s],
                radial_velocity_mps=v_r,
            )
        )
    return out


def direct_scatterers(
    config: RadarConfig, fan: Fan, state: SensorState, ret: SurfaceReturns, kin: Kinematics
) -> Scatterers:
    """Direct returns with range spread (module docstring): (H,) patches -> (S >= H,) scatterers.

    The k sub-scatterers of a patch lie on the hit triangle's plane along the patch diagonal
    D = sgn(n . e_az) d_az e_az + sgn(n . e_el) d_el e_el (the direction in which range grows fastest), at
    p + R f (D + (n . D) / cos(theta) u) for k evenly spaced f in (-1/2, 1/2), so each keeps its own range,
    direction and exact velocity (hence Doppler), and neighbouring rays' sub-scatterers share cells.
    Compiled per point (sim.radar.kernels); `direct_scatterers_numpy` is its reference, equal bit for bit.
    """
    if len(ret) == 0:
        return empty_scatterers()
    rot = state.world_R_sensor
    k, scale, step = kernels.patch_spread(
        ret.ray,
        ret.normal @ rot,  # sensor frame
        ret.cos_incidence,
        ret.range_m,
        ret.snr,
        fan.e_az,
        fan.e_el,
        fan.step_az_rad,
        fan.step_el_rad,
        fan.directions,
        config.range_spread_max_m,
        config.range_resolution_m,
        10.0 ** (config.prune_snr_db / 10.0),
        config.range_spread_max_subscatterers,
    )
    split = np.flatnonzero(k > 1)
    if len(split) == 0:
        return _direct_unsplit(ret)
    rows, offset_s = kernels.piece_offsets(split, k, scale, ret.range_m, step)
    position, v_r, snr, parent = kernels.pieces(
        np.flatnonzero(k == 1),
        rows,
        k,
        offset_s @ rot.T,
        ret.position_m,
        ret.velocity_mps,
        ret.radial_velocity_mps,
        ret.snr,
        ret.object_index,
        kin.angular_velocity_radps,
        state.position_m,
        state.velocity_mps,
    )
    return Scatterers(position, v_r, snr, np.full(len(snr), RadarOrigin.DIRECT, np.uint8), parent)


def direct_scatterers_numpy(
    config: RadarConfig, fan: Fan, state: SensorState, ret: SurfaceReturns, kin: Kinematics
) -> Scatterers:
    """The numpy reference of `direct_scatterers` (the same scatterers, bit for bit)."""
    n = len(ret)
    if n == 0:
        return empty_scatterers()
    rot = state.world_R_sensor
    normal_s = ret.normal @ rot  # sensor frame
    e_az, e_el = fan.e_az[ret.ray], fan.e_el[ret.ray]
    d_az, d_el = fan.step_az_rad[ret.ray], fan.step_el_rad[ret.ray]
    a = np.einsum("ij,ij->i", normal_s, e_az)
    b = np.einsum("ij,ij->i", normal_s, e_el)
    cos_t = np.maximum(ret.cos_incidence, 1e-3)
    n_dot_d = np.abs(a) * d_az + np.abs(b) * d_el
    spread = ret.range_m * n_dot_d / cos_t  # range extent of the patch
    scale = np.minimum(1.0, config.range_spread_max_m / np.maximum(spread, 1e-12))
    k = np.ceil(spread * scale / config.range_resolution_m)
    k = np.minimum(k, np.floor(ret.snr / 10.0 ** (config.prune_snr_db / 10.0)))  # each piece above prune
    k = np.clip(k, 1, config.range_spread_max_subscatterers).astype(np.int64)
    single = np.flatnonzero(k == 1)
    split = np.flatnonzero(k > 1)
    if len(split) == 0:
        return _direct_unsplit(ret)
    ks = k[split]
    rows = np.repeat(split, ks)  # parent patch of every sub-scatterer
    local = np.repeat(np.arange(len(split)), ks)
    j = np.arange(len(rows)) - (np.cumsum(ks) - ks)[local]
    f = ((j + 0.5) / ks[local] - 0.5) * scale[rows]
    sa, sb = np.sign(a[split]) * d_az[split], np.sign(b[split]) * d_el[split]
    step_s = sa[:, None] * e_az[split] + sb[:, None] * e_el[split]
    step_s += (n_dot_d[split] / cos_t[split])[:, None] * fan.directions[ret.ray[split]]
    offset = ((ret.range_m[rows] * f)[:, None] * step_s[local]) @ rot.T
    position = ret.position_m[rows] + offset
    # rigid body: v(p + dp) = v(p) + omega x dp
    omega = kin.angular_velocity_radps[ret.object_index[rows]]
    velocity = ret.velocity_mps[rows] + spin_velocity_mps(omega, offset)
    d = position - state.position_m
    v_r = np.einsum("ij,ij->i", velocity - state.velocity_mps, d) / np.sqrt(np.einsum("ij,ij->i", d, d))
    n_out = len(single) + len(rows)
    return Scatterers(
        np.concatenate([ret.position_m[single], position]),
        np.concatenate([ret.radial_velocity_mps[single], v_r]),
        np.concatenate([ret.snr[single], ret.snr[rows] / ks[local]]),
        np.full(n_out, RadarOrigin.DIRECT, np.uint8),
        np.concatenate([single, rows]).astype(np.int64),
    )


def _direct_unsplit(ret: SurfaceReturns) -> Scatterers:
    n = len(ret)
    return Scatterers(
        ret.position_m,
        ret.radial_velocity_mps,
        ret.snr,
        np.full(n, RadarOrigin.DIRECT, np.uint8),
        np.arange(n, dtype=np.int64),
    )


def empty_scatterers() -> Scatterers:
    return Scatterers(
        np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, np.uint8), np.zeros(0, np.int64)
    )
