"""A tiny stand-alone synthetic scene for DoGFlow tests and the benchmark (not the testbed's simulator).

Straight road with guardrails and poles, box vehicles with constant linear velocity (and optional yaw
rate), an ego truck with a constant body twist, six corner/side radars with exact (or noisy) Doppler,
lidar points sampled on visible surfaces with a 1/r² density, exact ground truth. Ground at z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from dogflow.frame import Frame, FramePair, LidarScan, LidarTruth, RadarOrigin, RadarScan, RadarTruth

Array = np.ndarray


@dataclass(frozen=True)
class Vehicle:
    center_m: tuple[float, float]  # world x, y of the box centre at t0
    heading_rad: float
    velocity_mps: tuple[float, float]  # world
    size_m: tuple[float, float, float] = (4.6, 1.9, 1.6)  # length, width, height
    yaw_rate_radps: float = 0.0
    category: int = 19  # REGULAR_VEHICLE


@dataclass(frozen=True)
class Scene:
    vehicles: tuple[Vehicle, ...]
    ego_speed_mps: float = 20.0
    ego_yaw_rate_radps: float = 0.0
    dt_s: float = 0.1
    lidar_points: int = 150_000
    radar_static: int = 2800
    radar_per_vehicle: int = 25
    doppler_noise_mps: float = 0.0
    n_ghosts: int = 0
    n_radar_noise: int = 0
    n_weather: int = 0
    guardrail_y_m: tuple[float, ...] = (-9.0, 9.0)
    radar_yaws_deg: tuple[float, ...] = (45.0, -45.0, 90.0, -90.0, 135.0, -135.0)
    radar_xy_m: tuple[tuple[float, float], ...] = (
        (6.8, 1.2),
        (6.8, -1.2),
        (3.0, 1.3),
        (3.0, -1.3),
        (-1.0, 1.2),
        (-1.0, -1.2),
    )
    extra: dict[str, float] = field(default_factory=dict)


def _twist_matrix(v: Array, w: Array) -> Array:
    m = np.zeros((4, 4))
    m[:3, :3] = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    m[:3, 3] = v
    return m


def ego_poses(scene: Scene, pose0: Array) -> tuple[Array, Array]:
    """(pose0, pose1): world_T_ego at t0 and t0 + dt under the constant body twist."""
    step = expm(
        _twist_matrix(np.array([scene.ego_speed_mps, 0, 0]), np.array([0, 0, scene.ego_yaw_rate_radps]))
        * scene.dt_s
    )
    return pose0, pose0 @ step


def _rot_z(a: float) -> Array:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _vehicle_state(veh: Vehicle, t: float) -> tuple[Array, Array]:
    """(centre (3,), rotation (3, 3)) at time t (constant linear velocity and yaw rate)."""
    c = np.array(
        [
            veh.center_m[0] + veh.velocity_mps[0] * t,
            veh.center_m[1] + veh.velocity_mps[1] * t,
            veh.size_m[2] / 2 + 0.3,
        ]
    )
    return c, _rot_z(veh.heading_rad + veh.yaw_rate_radps * t)


def _sample_box(rng: np.random.Generator, veh: Vehicle, t: float, sensor_w: Array, density: float) -> Array:
    """World points on the faces of the vehicle box visible from sensor_w, ~ density / r² per m²."""
    c, rot = _vehicle_state(veh, t)
    half = np.array(veh.size_m) / 2
    out = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            normal_local = np.zeros(3)
            normal_local[axis] = sign
            normal = rot @ normal_local
            face_c = c + rot @ (normal_local * half)
            if normal @ (sensor_w - face_c) <= 0:
                continue
            others = [a for a in range(3) if a != axis]
            area = 4 * half[others[0]] * half[others[1]]
            r = np.linalg.norm(face_c - sensor_w)
            n = rng.poisson(density * area / max(r, 3.0) ** 2 * abs(normal @ (sensor_w - face_c)) / r)
            if n == 0:
                continue
            local = np.zeros((n, 3))
            local[:, axis] = sign * half[axis]
            for a in others:
                local[:, a] = rng.uniform(-half[a], half[a], n)
            out.append(local @ rot.T + c)
    return np.vstack(out) if out else np.zeros((0, 3))


def _world_velocity(veh: Vehicle, t: float, p_w: Array) -> Array:
    c, _ = _vehicle_state(veh, t)
    w = np.array([0.0, 0.0, veh.yaw_rate_radps])
    return np.array([veh.velocity_mps[0], veh.velocity_mps[1], 0.0]) + np.cross(w, p_w - c)


def _move(veh: Vehicle, t: float, dt: float, p_w: Array) -> Array:
    c0, r0 = _vehicle_state(veh, t)
    c1, r1 = _vehicle_state(veh, t + dt)
    return (p_w - c0) @ (r1 @ r0.T).T + c1


def _static_world(
    rng: np.random.Generator, scene: Scene, sensor_w: Array, n: int
) -> tuple[Array, Array, Array]:
    """World points of ground, guardrails, poles around the sensor: (points, is_ground, intensity)."""
    n_ground = int(n * 0.62)
    r = np.exp(rng.uniform(np.log(2.0), np.log(160.0), n_ground))
    az = rng.uniform(-np.pi, np.pi, n_ground)
    ground = np.column_stack(
        [sensor_w[0] + r * np.cos(az), sensor_w[1] + r * np.sin(az), rng.normal(0, 0.01, n_ground)]
    )
    n_rail = int(n * 0.2)
    rails = []
    for k, y in enumerate(scene.guardrail_y_m):
        m = n_rail // len(scene.guardrail_y_m) + (k == 0) * (n_rail % len(scene.guardrail_y_m))
        dx = np.sign(rng.uniform(-1, 1, m)) * np.exp(rng.uniform(np.log(1.0), np.log(150.0), m))
        rails.append(
            np.column_stack(
                [sensor_w[0] + dx, np.full(m, y) + rng.normal(0, 0.02, m), rng.uniform(0.4, 0.9, m)]
            )
        )
    n_pole = n - n_ground - n_rail
    poles_x = np.arange(-150.0, 150.0, 25.0) + np.floor(sensor_w[0] / 25.0) * 25.0
    px = rng.choice(poles_x, n_pole)
    py = rng.choice(np.array(scene.guardrail_y_m) * 1.3, n_pole)
    ang = rng.uniform(0, 2 * np.pi, n_pole)
    poles = np.column_stack([px + 0.1 * np.cos(ang), py + 0.1 * np.sin(ang), rng.uniform(0, 6.0, n_pole)])
    pts = np.vstack([ground, *rails, poles])
    is_ground = np.zeros(len(pts), bool)
    is_ground[:n_ground] = True
    intensity = np.where(is_ground, rng.uniform(0.01, 0.08, len(pts)), rng.uniform(0.05, 0.4, len(pts)))
    return pts, is_ground, intensity


def _lidar(
    rng: np.random.Generator, scene: Scene, pose: Array, t: float
) -> tuple[Array, Array, Array, Array]:
    """Lidar points in the ego frame at time t: (points_w, instance, is_ground, intensity)."""
    sensor_w = pose[:3, :3] @ np.array([1.5, 0.0, 3.0]) + pose[:3, 3]
    veh_pts, veh_inst = [], []
    for i, veh in enumerate(scene.vehicles):
        p = _sample_box(rng, veh, t, sensor_w, density=40000.0)
        veh_pts.append(p)
        veh_inst.append(np.full(len(p), i + 1, np.int32))
    vp = np.vstack(veh_pts) if veh_pts else np.zeros((0, 3))
    vi = np.concatenate(veh_inst) if veh_inst else np.zeros(0, np.int32)
    sp, sg, si = _static_world(rng, scene, sensor_w, max(scene.lidar_points - len(vp), 0))
    pts = np.vstack([vp, sp])
    inst = np.concatenate([vi, np.zeros(len(sp), np.int32)])
    ground = np.concatenate([np.zeros(len(vp), bool), sg])
    inten = np.concatenate([rng.uniform(0.05, 0.5, len(vp)), si])
    return pts, inst, ground, inten


def _to_ego(pose: Array, p_w: Array) -> Array:
    return (p_w - pose[:3, 3]) @ pose[:3, :3]


def _radar_extrinsics(scene: Scene) -> Array:
    tfs = []
    for (x, y), yaw in zip(scene.radar_xy_m, scene.radar_yaws_deg, strict=True):
        tf = np.eye(4)
        tf[:3, :3] = _rot_z(np.deg2rad(yaw))
        tf[:3, 3] = [x, y, 0.8]
        tfs.append(tf)
    return np.stack(tfs)


def _radar(rng: np.random.Generator, scene: Scene, pose: Array, t: float) -> tuple[RadarScan, RadarTruth]:
    tfs = _radar_extrinsics(scene)
    v_ego = np.array([scene.ego_speed_mps, 0.0, 0.0])
    w_ego = np.array([0.0, 0.0, scene.ego_yaw_rate_radps])
    rot_w = pose[:3, :3]
    pts, vel, inst, cat, origin, src = [], [], [], [], [], []
    for i, veh in enumerate(scene.vehicles):
        c, rot = _vehicle_state(veh, t)
        half = np.array(veh.size_m) / 2
        local = rng.uniform(-1, 1, (scene.radar_per_vehicle, 3)) * half
        face = rng.integers(0, 3, scene.radar_per_vehicle)
        sgn = np.where(rng.uniform(size=scene.radar_per_vehicle) < 0.5, -1.0, 1.0)
        local[np.arange(len(local)), face] = sgn * half[face]
        p_w = local @ rot.T + c
        p_e = _to_ego(pose, p_w)
        near = np.linalg.norm(p_e[:, :2], axis=1) < 150
        p_w, p_e = p_w[near], p_e[near]
        v_w = _world_velocity(veh, t, p_w)
        pts.append(p_e)
        vel.append(v_w @ rot_w)  # world -> ego axes
        inst.append(np.full(len(p_e), i + 1))
        cat.append(np.full(len(p_e), veh.category))
        origin.append(np.full(len(p_e), RadarOrigin.DIRECT))
        src.append(np.full(len(p_e), i + 1))
    n_s = scene.radar_static
    rr = np.exp(rng.uniform(np.log(3.0), np.log(120.0), n_s))
    az = rng.uniform(-np.pi, np.pi, n_s)
    on_rail = rng.uniform(size=n_s) < 0.6
    sensor_w = pose[:3, 3]
    xs = sensor_w[0] + rr * np.cos(az)
    ys = np.where(on_rail, rng.choice(np.array(scene.guardrail_y_m), n_s), sensor_w[1] + rr * np.sin(az))
    zs = np.where(on_rail, rng.uniform(0.4, 0.9, n_s), rng.uniform(0.0, 0.3, n_s))
    pst = _to_ego(pose, np.column_stack([xs, ys, zs]))
    pts.append(pst)
    vel.append(np.zeros((n_s, 3)))
    inst.append(np.zeros(n_s))
    cat.append(np.zeros(n_s))
    origin.append(np.full(n_s, RadarOrigin.DIRECT))
    src.append(np.zeros(n_s))
    p = np.vstack(pts)
    v_abs = np.vstack(vel)
    instance = np.concatenate(inst).astype(np.int32)
    category = np.concatenate(cat).astype(np.uint8)
    orig = np.concatenate(origin).astype(np.uint8)
    source = np.concatenate(src).astype(np.int32)
    # ghosts: mirrored behind the first guardrail with a mirrored velocity; noise: random position and v_r
    dyn_rows = np.flatnonzero(instance > 0)
    extra_doppler = np.zeros(0)
    if scene.n_ghosts and len(dyn_rows):
        g = rng.choice(dyn_rows, scene.n_ghosts)
        y_w = scene.guardrail_y_m[-1] - pose[1, 3]
        gp = p[g].copy()
        gp[:, 1] = 2 * y_w - gp[:, 1]
        gv = v_abs[g].copy()
        gv[:, 1] = -gv[:, 1]
        p = np.vstack([p, gp])
        v_abs = np.vstack([v_abs, gv])
        instance = np.concatenate([instance, np.zeros(len(g), np.int32)])
        category = np.concatenate([category, np.zeros(len(g), np.uint8)])
        orig = np.concatenate([orig, np.full(len(g), RadarOrigin.GHOST_WALL, np.uint8)])
        source = np.concatenate([source, instance[g]])
    n_noise = scene.n_radar_noise
    if n_noise:
        npnt = np.column_stack(
            [rng.uniform(-80, 80, n_noise), rng.uniform(-30, 30, n_noise), rng.uniform(0, 2, n_noise)]
        )
        p = np.vstack([p, npnt])
        v_abs = np.vstack([v_abs, np.zeros((n_noise, 3))])
        instance = np.concatenate([instance, np.zeros(n_noise, np.int32)])
        category = np.concatenate([category, np.zeros(n_noise, np.uint8)])
        orig = np.concatenate([orig, np.full(n_noise, RadarOrigin.NOISE, np.uint8)])
        source = np.concatenate([source, np.zeros(n_noise, np.int32)])
        extra_doppler = rng.uniform(-10, 10, n_noise)
    # each detection goes to the radar whose boresight is closest to its bearing (from that radar)
    best = np.zeros(len(p), np.int64)
    best_cos = np.full(len(p), -np.inf)
    for k, tf in enumerate(tfs):
        d = p - tf[:3, 3]
        cosang = (d @ tf[:3, 0]) / np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        better = cosang > best_cos
        best[better] = k
        best_cos[better] = cosang[better]
    r_pos = tfs[best, :3, 3]
    u_ego = (p - r_pos) / np.linalg.norm(p - r_pos, axis=1, keepdims=True)
    v_sensor = v_ego + np.cross(w_ego, r_pos)
    v_r = np.einsum("mi,mi->m", v_abs - v_sensor, u_ego)
    if n_noise:
        v_r[-n_noise:] = extra_doppler
    v_r = v_r + rng.normal(0, scene.doppler_noise_mps, len(v_r)) if scene.doppler_noise_mps > 0 else v_r
    u_radar = np.einsum("mji,mj->mi", tfs[best, :3, :3], u_ego)
    scan = RadarScan(
        p,
        v_r[:, None] * u_radar,
        rng.uniform(-10, 20, len(p)).astype(np.float32),
        best.astype(np.uint8),
        tfs,
        np.zeros(len(p), np.float32),
    )
    truth = RadarTruth(instance, category, v_abs, orig, source)
    return scan, truth


def make_pair(scene: Scene, seed: int = 0, yaw0_rad: float = 0.0) -> FramePair:
    """A FramePair with exact truth for `scene` (ego at world (100, 0) heading yaw0_rad at t0)."""
    rng = np.random.default_rng(seed)
    pose0 = np.eye(4)
    pose0[:3, :3] = _rot_z(yaw0_rad)
    pose0[:3, 3] = [100.0, 0.0, 0.0]
    pose0, pose1 = ego_poses(scene, pose0)
    frames = []
    for k, pose in enumerate((pose0, pose1)):
        t = k * scene.dt_s
        pw, inst, ground, inten = _lidar(rng, scene, pose, t)
        n_weather = scene.n_weather
        if n_weather:
            rr = rng.uniform(1.5, 12.0, n_weather)
            az = rng.uniform(-np.pi, np.pi, n_weather)
            wp = np.column_stack([rr * np.cos(az), rr * np.sin(az), rng.uniform(0.2, 3.0, n_weather)])
            pw = np.vstack([pw, wp @ pose[:3, :3].T + pose[:3, 3]])
            inst = np.concatenate([inst, np.zeros(n_weather, np.int32)])
            ground = np.concatenate([ground, np.zeros(n_weather, bool)])
            inten = np.concatenate([inten, rng.uniform(0.0005, 0.006, n_weather)])
        p_e = _to_ego(pose, pw)
        # truth flow: the material point at t + dt, in the ego frame at t + dt
        moved = pw.copy()
        vel_w = np.zeros_like(pw)
        for i, veh in enumerate(scene.vehicles):
            m = inst == i + 1
            if m.any():
                moved[m] = _move(veh, t, scene.dt_s, pw[m])
                vel_w[m] = _world_velocity(veh, t, pw[m])
        pose_next = pose1 if k == 0 else pose1 @ np.linalg.inv(pose0) @ pose1
        flow = _to_ego(pose_next, moved) - p_e
        cat = np.zeros(len(pw), np.uint8)
        for i, veh in enumerate(scene.vehicles):
            cat[inst == i + 1] = veh.category
        clutter = np.zeros(len(pw), np.uint8)
        if n_weather:
            clutter[-n_weather:] = 1
        truth = LidarTruth(
            flow.astype(np.float32),
            np.ones(len(pw), bool),
            cat,
            inst,
            ground,
            (vel_w @ pose[:3, :3]).astype(np.float32),
            clutter,
        )
        lidar = LidarScan(
            p_e, inten.astype(np.float32), np.zeros(len(pw), np.uint8), np.zeros(len(pw), np.float32)
        )
        radar, rtruth = _radar(rng, scene, pose, t)
        frames.append(Frame(int(1_000_000 + k * scene.dt_s * 1e6), pose, lidar, radar, None, truth, rtruth))
    return FramePair(frames[0], frames[1])


def highway(n_vehicles: int = 8, seed: int = 0, **kw: float) -> Scene:
    """A highway scene: vehicles in three lanes ahead and behind, 15-35 m/s, same direction as the ego."""
    rng = np.random.default_rng(seed)
    vehicles = []
    lanes = (-3.5, 0.0, 3.5)
    for i in range(n_vehicles):
        x = 100.0 + rng.uniform(-60, 110)
        y = lanes[i % 3] + rng.uniform(-0.3, 0.3)
        if abs(y) < 2.5 and -8 < x - 100 < 12:
            x += 25.0
        speed = rng.uniform(15, 35)
        truck = i % 4 == 3
        vehicles.append(
            Vehicle(
                (x, y),
                0.0,
                (speed, 0.0),
                (12.0, 2.5, 3.5) if truck else (4.6, 1.9, 1.6),
                category=25 if truck else 19,
            )
        )
    return Scene(tuple(vehicles), **kw)  # type: ignore[arg-type]


def three_frames(scene: Scene, seeds: tuple[int, int]) -> list[Frame]:
    """Three frames of `scene` (0.1 s apart): a pair drawn with seeds[0], then the next frame of a pair drawn
    with seeds[1], its pose one more step of the same ego motion (a sequence for the runner)."""
    p, q = make_pair(scene, seed=seeds[0]), make_pair(scene, seed=seeds[1])
    third = Frame(
        p.next.timestamp_us + 100_000,
        p.next.pose @ np.linalg.inv(p.current.pose) @ p.next.pose,
        q.next.lidar,
        q.next.radar,
        None,
        q.next.truth,
        q.next.radar_truth,
    )
    return [p.current, p.next, third]
