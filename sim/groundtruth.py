"""Exact ground truth of lidar points from the scene's analytic motion (no box approximations).

Flow convention (OpenSceneFlow): coordinates of the same material point at t + dt in the ego frame at
t + dt, minus its stored coordinates at t. For a point x_i stored in the frame's ego frame, captured at
time t_i on an object whose exact world displacement over [t_i, t_i + dt] is D_i:

    flow_i = (ego_motion applied to x_i - x_i) + R_ego(t + dt)^T D_i

so background points (D = 0) carry exactly the ego-motion flow of their stored coordinates (what
trainers assume), and an object point carries in addition its own exact motion over one frame interval
from the moment it was captured. With INSTANT or DESKEWED timing this equals the definition exactly; with
RAW timing x_i is the distorted position the sensor delivered and the same formula keeps the file
self-consistent (the residual flow is still the material point's true displacement).

A stored point carries range noise, so it is not the surface point the ray hit. Its truth is the rigid
motion of the object it belongs to applied to the stored point itself: D_i moves the world position of x_i
(not the noise-free hit) by the object's motion over [t_i, t_i + dt], and its velocity is
v_c + omega x (p_i - c). Every object's flow is therefore one rigid transform per capture time (exactly
rigid under INSTANT timing), never stretched by yaw rate times range noise.

Returns from the ego's own body (`ego_body`) get the same formula with the body part's motion: a point on
the tractor keeps its ego coordinates, so under INSTANT timing its flow is exactly 0 and its velocity is the
ego's point velocity; a point on the hitched semitrailer moves with the trailer. They are labelled
`ego_body`, report instance and category 0, and are not valid for evaluation (flow_is_valid False), as
benchmarks crop the own vehicle.
"""

from __future__ import annotations

import numba
import numpy as np

from dogflow.frame import LidarTruth, ego_motion_flow, transform_points
from sim.motion import BodyMotion, PosesAt, spin_velocity_mps, time_groups
from sim.raycast.base import time_groups_of_runs
from sim.raycast.kernels import distinct_groups
from sim.raycast.sweep import CruisingMotions, is_cruising
from sim.scene import Scene

Array = np.ndarray


def _rows_by_object(object_index: Array, is_static: Array) -> list[tuple[int, Array]]:
    """(object, its rows ascending) for every moving object hit in object_index (N,) (is_static (K,) by
    object); one sort, not a scan each."""
    hit = np.flatnonzero(object_index >= 0)
    hit = hit[~is_static[object_index[hit]]]
    rows = hit[np.argsort(object_index[hit], kind="stable")]
    if len(rows) == 0:
        return []
    cuts = np.flatnonzero(np.diff(object_index[rows])) + 1
    return [(int(object_index[r[0]]), r) for r in np.split(rows, cuts)]


@numba.njit(cache=True, nogil=True)
def _moving_rows(object_index: Array, is_moving: Array) -> tuple[Array, Array]:  # pragma: no cover
    """`_rows_by_object` in one counting pass: the rows (M,) int64 of the points on moving objects,
    ascending within each object, object after object, and where each object's rows start (K + 1,)."""
    starts = np.zeros(len(is_moving) + 1, np.int64)
    for i in range(len(object_index)):
        k = object_index[i]
        if k >= 0 and is_moving[k]:
            starts[k + 1] += 1
    for k in range(len(is_moving)):
        starts[k + 1] += starts[k]
    rows = np.empty(starts[-1], np.int64)
    fill = starts[:-1].copy()
    for i in range(len(object_index)):
        k = object_index[i]
        if k >= 0 and is_moving[k]:
            rows[fill[k]] = i
            fill[k] += 1
    return rows, starts


# the compiled passes (planar motions in object_motion, the per-point truth in lidar_truth); False: the
# numpy references (object_motion_numpy for every object, flow_and_velocity)
USE_COMPILED = True


def object_motion(
    scene: Scene, object_index: Array, world_m: Array, times_s: Array, dt_s: float
) -> tuple[Array, Array]:
    """World velocity (N, 3) at (world_m, times_s) and world displacement (N, 3) over [t, t + dt].

    object_index (N,) int32: -1 (clutter) and static objects do not move. Every moving object's motion is
    evaluated once per distinct capture time of its points; planar motions (no road tilt) then go through
    one compiled pass over all their points (`_planar_motion`, the same float64 operations in the same
    order as `object_motion_numpy`, so the same bits), tilted ones through the numpy reference.
    """
    if not USE_COMPILED:
        return object_motion_numpy(scene, object_index, world_m, times_s, dt_s)
    velocity, displacement = np.zeros(world_m.shape), np.zeros(world_m.shape)  # zero pages, not a fill
    # every moving object's rows, object after object (one counting pass, `_rows_by_object`'s order)
    rows, starts = _moving_rows(object_index, ~scene.is_static)
    hit_objects = np.flatnonzero(np.diff(starts))
    if len(hit_objects) == 0:
        return velocity, displacement
    offsets = np.append(starts[hit_objects], len(rows))
    by_object = [(int(o), rows[a:b]) for o, a, b in zip(hit_objects, offsets[:-1], offsets[1:], strict=True)]
    # each object's distinct capture times (in order of first appearance) and each point's among them,
    # for every object in one compiled pass over one grouping of the moving points' times (object after
    # object, each object's in firing order: runs of equal times)
    distinct_times, group = time_groups_of_runs(times_s[rows])
    local, flat, group_offsets = distinct_groups(np.arange(len(rows)), offsets, group, len(distinct_times))
    parts, planar = [], []
    cruising = _cruising_motions(scene, by_object, distinct_times[flat], group_offsets, dt_s)
    for j, (index, object_rows) in enumerate(by_object):
        if j in cruising:  # evaluated with every other cruising object, the same bits
            parts.append(cruising[j])
            planar.append(j)
            continue
        motion = scene.objects[index].motion
        assert motion is not None
        times = distinct_times[flat[group_offsets[j] : group_offsets[j + 1]]]
        n = len(times)
        both = PosesAt.of(motion, np.concatenate([times, times + dt_s]))  # at t and t + dt: one call
        v0 = motion.velocity_mps(times)
        if type(motion).angular_velocity_radps is BodyMotion.angular_velocity_radps and both.rotation is None:
            parts.append((both.cos, both.sin, both.centre, np.atleast_1d(motion.yaw_rate_at(times)), v0))
            planar.append(j)  # a planar motion by construction: omega = (0, 0, yaw rate)
            continue
        omega = motion.angular_velocity_radps(times)
        if both.rotation is not None or np.any(omega[:, :2] != 0.0):  # tilted by the road: numpy
            now = PosesAt(both.cos[:n], both.sin[:n], both.centre[:n], _head(both.rotation, n))
            later = PosesAt(both.cos[n:], both.sin[n:], both.centre[n:], _tail(both.rotation, n))
            g = local[offsets[j] : offsets[j + 1]]
            v, d = _motion_numpy(motion, world_m[object_rows], times, g, now, later, omega)
            velocity[object_rows], displacement[object_rows] = v, d
        else:
            planar.append(j)
        parts.append((both.cos, both.sin, both.centre, omega[:, 2], v0))
    if planar:
        cos2, sin2, centre2, yaw_rate, v0 = (np.concatenate(p) for p in zip(*parts, strict=True))
        # the stacked poses hold each object's n times at t, then its n at t + dt
        n_of = np.diff(group_offsets)
        start2 = 2 * group_offsets[:-1]  # where each object's poses begin in the stacked (t, t + dt) rows
        now_row = np.repeat(start2, n_of) + _ranks(n_of)
        later_row = now_row + np.repeat(n_of, n_of)
        pose_rows = np.concatenate([np.arange(offsets[j], offsets[j + 1]) for j in planar])
        obj_of_row = np.repeat(np.arange(len(by_object)), np.diff(offsets))[pose_rows]
        g = group_offsets[obj_of_row] + local[pose_rows]  # index into the frame's (object, time) pairs
        _planar_motion(
            world_m,
            rows[pose_rows],
            g,
            now_row,
            later_row,
            cos2,
            sin2,
            centre2,
            yaw_rate,
            v0,
            velocity,
            displacement,
        )
    return velocity, displacement


def _cruising_motions(
    scene: Scene, by_object: list[tuple[int, Array]], times: Array, offsets: Array, dt_s: float
) -> dict[int, tuple[Array, Array, Array, Array, Array]]:
    """For the objects of by_object whose motion cruises (sim.raycast.sweep.is_cruising), by position
    j: the poses at their distinct capture times times[offsets[j]:offsets[j + 1]] and dt later (cos,
    sin (2n,), centre (2n, 3)), the yaw rate (n,) and origin velocity (n, 3) at those times; all in one
    pass (CruisingMotions: RigidMotion's operations element by element, the same bits)."""
    motions = [scene.objects[index].motion for index, _ in by_object]
    fast = [j for j, m in enumerate(motions) if m is not None and is_cruising(m)]
    if not fast:
        return {}
    cruising = CruisingMotions([motions[j] for j in fast])  # type: ignore[misc]
    spans = [times[offsets[j] : offsets[j + 1]] for j in fast]
    n = np.array([len(t) for t in spans])
    both = cruising.poses_at(
        np.repeat(np.arange(len(fast)), 2 * n), np.concatenate([np.concatenate([t, t + dt_s]) for t in spans])
    )
    at = np.repeat(np.arange(len(fast)), n)
    velocity = cruising.velocity_mps(at, np.concatenate(spans))
    yaw_rate = cruising.yaw_rate[at]
    out = {}
    start, start2 = np.concatenate([[0], np.cumsum(n)]), 2 * np.concatenate([[0], np.cumsum(n)])
    for k, j in enumerate(fast):
        a, b, a2, b2 = start[k], start[k + 1], start2[k], start2[k + 1]
        out[j] = (both.cos[a2:b2], both.sin[a2:b2], both.centre[a2:b2], yaw_rate[a:b], velocity[a:b])
    return out


def object_motion_numpy(
    scene: Scene, object_index: Array, world_m: Array, times_s: Array, dt_s: float
) -> tuple[Array, Array]:
    """The numpy reference of `object_motion`: object by object."""
    velocity = np.zeros_like(world_m)
    displacement = np.zeros_like(world_m)
    for index, rows in _rows_by_object(object_index, scene.is_static):
        motion = scene.objects[index].motion
        assert motion is not None
        times, g = time_groups(times_s[rows])  # the motion at each distinct firing time, not per point
        now, later = PosesAt.of(motion, times), PosesAt.of(motion, times + dt_s)
        omega = motion.angular_velocity_radps(times)
        velocity[rows], displacement[rows] = _motion_numpy(motion, world_m[rows], times, g, now, later, omega)
    return velocity, displacement


def _motion_numpy(
    motion: BodyMotion, p: Array, times: Array, g: Array, now: PosesAt, later: PosesAt, omega: Array
) -> tuple[Array, Array]:
    """Velocity and displacement (M, 3) of one object's points p (M, 3) in time groups g (M,) of times."""
    displacement = later.to_world(now.to_body(p, g), g) - p
    spin = spin_velocity_mps(np.take(omega, g, axis=0), p - np.take(now.centre, g, axis=0))
    return np.take(motion.velocity_mps(times), g, axis=0) + spin, displacement


def _head(rotation: Array | None, n: int) -> Array | None:
    return None if rotation is None else rotation[:n]


def _tail(rotation: Array | None, n: int) -> Array | None:
    return None if rotation is None else rotation[n:]


def _ranks(counts: Array) -> Array:
    """0, 1, .., c - 1 for each count c of counts (K,), concatenated."""
    ends = np.cumsum(counts)
    return np.arange(int(ends[-1]) if len(ends) else 0) - np.repeat(ends - counts, counts)


@numba.njit(cache=True, nogil=True)
def _planar_motion(
    p: Array,
    rows: Array,
    g: Array,
    now_row: Array,
    later_row: Array,
    cos: Array,
    sin: Array,
    centre: Array,
    yaw_rate: Array,
    v0: Array,
    velocity: Array,
    displacement: Array,
) -> None:  # pragma: no cover - compiled; checked against object_motion_numpy in the tests
    """`_motion_numpy` of planar motions, every point of every object in one pass: p (N, 3) world points,
    rows (M,) the points to move, g (M,) their (object, time) pair among the frame's P pairs; now_row,
    later_row (P,) that pair's row in the stacked poses cos, sin (2P,), centre (2P, 3) at t and at t + dt;
    yaw_rate (P,), v0 (P, 3) the origin's velocity at t. Writes velocity / displacement rows (N, 3)."""
    for i in range(len(rows)):
        r, k = rows[i], g[i]
        a, b = now_row[k], later_row[k]
        q0, q1, q2 = p[r, 0] - centre[a, 0], p[r, 1] - centre[a, 1], p[r, 2] - centre[a, 2]
        c, s = cos[a], sin[a]
        b0, b1 = c * q0 + s * q1, c * q1 - s * q0  # PosesAt.to_body
        c, s = cos[b], sin[b]
        displacement[r, 0] = (c * b0 - s * b1 + centre[b, 0]) - p[r, 0]
        displacement[r, 1] = (s * b0 + c * b1 + centre[b, 1]) - p[r, 1]
        displacement[r, 2] = (q2 + centre[b, 2]) - p[r, 2]
        w = yaw_rate[k]  # spin_velocity_mps's yaw-only form: (-w q1, w q0, 0)
        velocity[r, 0] = v0[k, 0] + (-w) * q1
        velocity[r, 1] = v0[k, 1] + w * q0
        velocity[r, 2] = v0[k, 2] + 0.0


def _inverse_rotation(world_T_ego: Array) -> Array:
    """(4, 4) rotation taking world-axes vectors to ego axes."""
    out = np.eye(4)
    out[:3, :3] = world_T_ego[:3, :3].T
    return out


def flow_and_velocity(
    scene: Scene,
    object_index: Array,
    world_m: Array,
    times_s: Array,
    stored_m: Array,
    pose: Array,
    next_pose: Array,
    dt_s: float,
) -> tuple[Array, Array]:
    """float64 flow (D, 3) and absolute velocity (D, 3) in ego axes of D stored points (module docstring).

    object_index (D,) int32, world_m (D, 3) world position of the stored points at their capture times,
    times_s (D,) capture times, stored_m (D, 3) stored ego-frame coordinates, pose / next_pose (4, 4)
    world_T_ego at t and t + dt.
    """
    velocity, displacement = object_motion(scene, object_index, world_m, times_s, dt_s)
    ego_motion = np.linalg.inv(next_pose) @ pose
    flow = ego_motion_flow(stored_m, ego_motion)
    hit = object_index >= 0
    safe = np.where(hit, object_index, 0)
    # only points on actors move: rotate their displacement and velocity into ego axes, the rest stay zero
    moving = np.flatnonzero(hit & ~scene.is_static[safe])
    flow[moving] += transform_points(_inverse_rotation(next_pose), displacement[moving])
    velocity[moving] = transform_points(_inverse_rotation(pose), velocity[moving])
    return flow, velocity


def lidar_truth(
    scene: Scene,
    object_index: Array,
    world_m: Array,
    times_s: Array,
    stored_m: Array,
    pose: Array,
    next_pose: Array,
    dt_s: float,
    clutter_kind: Array,
    clutter_flow_valid: bool,
) -> LidarTruth:
    """Ground truth for D stored points (see `flow_and_velocity` for the arrays).

    clutter_kind (D,) uint8 (clutter has object_index -1). clutter_flow_valid: whether clutter points are
    valid for evaluation (as static background, the TruckScenes view) or excluded. USE_COMPILED: the flow,
    velocity and labels of every point in one compiled pass (`_truth_pass`, the same bits), else numpy.
    """
    if USE_COMPILED:
        return _lidar_truth_compiled(
            scene,
            object_index,
            world_m,
            times_s,
            stored_m,
            pose,
            next_pose,
            dt_s,
            clutter_kind,
            clutter_flow_valid,
        )
    flow, velocity = flow_and_velocity(scene, object_index, world_m, times_s, stored_m, pose, next_pose, dt_s)
    hit = object_index >= 0
    safe = np.where(hit, object_index, 0)
    is_clutter = clutter_kind != 0
    ego_body = hit & scene.is_ego_body[safe]
    return LidarTruth(
        flow_m=flow.astype(np.float32),
        flow_is_valid=(~is_clutter | clutter_flow_valid) & ~ego_body,
        category=np.where(hit, scene.categories[safe], 0).astype(np.uint8),
        instance_id=np.where(hit, scene.instance_ids[safe], 0).astype(np.int32),
        is_ground=hit & scene.is_ground[safe],
        velocity_mps=velocity.astype(np.float32),
        clutter_kind=clutter_kind.astype(np.uint8),
        ego_body=ego_body,
    )


def _lidar_truth_compiled(
    scene: Scene,
    object_index: Array,
    world_m: Array,
    times_s: Array,
    stored_m: Array,
    pose: Array,
    next_pose: Array,
    dt_s: float,
    clutter_kind: Array,
    clutter_flow_valid: bool,
) -> LidarTruth:
    """`lidar_truth` through `object_motion` and one compiled pass over the points (`_truth_pass`)."""
    velocity, displacement = object_motion(scene, object_index, world_m, times_s, dt_s)
    n = len(object_index)
    flow32, velocity32 = np.empty((n, 3), np.float32), np.empty((n, 3), np.float32)
    valid, ground, ego_body = np.empty(n, bool), np.empty(n, bool), np.empty(n, bool)
    category, instance = np.empty(n, np.uint8), np.empty(n, np.int32)
    _truth_pass(
        stored_m,
        object_index,
        clutter_kind,
        velocity,
        displacement,
        np.linalg.inv(next_pose) @ pose,
        _inverse_rotation(next_pose),
        _inverse_rotation(pose),
        ~scene.is_static,
        scene.is_ego_body,
        scene.categories,
        scene.instance_ids,
        scene.is_ground,
        clutter_flow_valid,
        flow32,
        velocity32,
        valid,
        category,
        instance,
        ground,
        ego_body,
    )
    return LidarTruth(
        flow_m=flow32,
        flow_is_valid=valid,
        category=category,
        instance_id=instance,
        is_ground=ground,
        velocity_mps=velocity32,
        clutter_kind=clutter_kind.astype(np.uint8),
        ego_body=ego_body,
    )


@numba.njit(cache=True, nogil=True)
def _truth_pass(
    stored: Array,
    object_index: Array,
    clutter_kind: Array,
    velocity: Array,
    displacement: Array,
    ego_motion: Array,
    next_inverse: Array,
    now_inverse: Array,
    is_moving: Array,
    is_ego_body: Array,
    categories: Array,
    instance_ids: Array,
    is_ground: Array,
    clutter_flow_valid: bool,
    flow32: Array,
    velocity32: Array,
    valid: Array,
    category: Array,
    instance: Array,
    ground: Array,
    ego_body: Array,
) -> None:  # pragma: no cover - compiled; checked against the numpy path in the tests
    """`flow_and_velocity` after object_motion, and `lidar_truth`'s labels, point by point, in their order
    (transform_points' sums left to right, the inverse rotations' zero translation added): stored (D, 3)
    points, velocity / displacement (D, 3) world motion from object_motion, the (4, 4) ego motion and
    inverse rotations at t + dt and t; per-object tables (K,); writes the (D,) / (D, 3) outputs."""
    m = ego_motion
    for i in range(len(object_index)):
        x, y, z = stored[i, 0], stored[i, 1], stored[i, 2]
        f0 = m[0, 0] * x + m[0, 1] * y + m[0, 2] * z + m[0, 3] - x
        f1 = m[1, 0] * x + m[1, 1] * y + m[1, 2] * z + m[1, 3] - y
        f2 = m[2, 0] * x + m[2, 1] * y + m[2, 2] * z + m[2, 3] - z
        v0, v1, v2 = velocity[i, 0], velocity[i, 1], velocity[i, 2]
        k = object_index[i]
        hit = k >= 0
        safe = k if hit else 0
        if hit and is_moving[safe]:
            r, d0, d1, d2 = next_inverse, displacement[i, 0], displacement[i, 1], displacement[i, 2]
            f0 = f0 + (r[0, 0] * d0 + r[0, 1] * d1 + r[0, 2] * d2 + r[0, 3])
            f1 = f1 + (r[1, 0] * d0 + r[1, 1] * d1 + r[1, 2] * d2 + r[1, 3])
            f2 = f2 + (r[2, 0] * d0 + r[2, 1] * d1 + r[2, 2] * d2 + r[2, 3])
            r = now_inverse
            v0, v1, v2 = (
                r[0, 0] * v0 + r[0, 1] * v1 + r[0, 2] * v2 + r[0, 3],
                r[1, 0] * v0 + r[1, 1] * v1 + r[1, 2] * v2 + r[1, 3],
                r[2, 0] * v0 + r[2, 1] * v1 + r[2, 2] * v2 + r[2, 3],
            )
        flow32[i, 0], flow32[i, 1], flow32[i, 2] = np.float32(f0), np.float32(f1), np.float32(f2)
        velocity32[i, 0], velocity32[i, 1], velocity32[i, 2] = np.float32(v0), np.float32(v1), np.float32(v2)
        on_ego = hit and is_ego_body[safe]
        ego_body[i] = on_ego
        valid[i] = (clutter_kind[i] == 0 or clutter_flow_valid) and not on_ego
        category[i] = categories[safe] if hit else 0
        instance[i] = instance_ids[safe] if hit else 0
        ground[i] = hit and is_ground[safe]
