"""Multipath ghosts and interference, every one labelled [KRAUS].

Image method: a specular plane through p0 with unit normal n mirrors points and velocities,
    M(x) = x - 2 ((x - p0) . n) n,        M_v(v) = v - 2 (v . n) n.
Mechanisms (each ghost gets its RadarOrigin, instance id 0 and the source instance whose echo it is):

- GHOST_WALL / GHOST_GROUND (double bounce via a plane, s -> plane -> t -> plane -> s): the echo arrives
  from the image M(t) with path length 2 |M(t) - s|, so the ghost sits exactly at M(t) (below the road for
  the ground plane; behind a guardrail or wall for vertical planes) and its range rate is that of the image,
  v_r = (M_v(v_t) - v_s) . u_img (f_D = -(1/lambda) dL/dt). Valid when sensor and target lie on the same
  side of the plane and the specular point (where s -> M(t) crosses the plane) lies within the reflector's
  extent (between start and end, within its face's height), and neither leg (sensor -> specular point
  -> target) is blocked: each is cast with the scene's ray caster, so a patch on a side of the target that
  no path from the mirror reaches, or a path through another object, gives no ghost. Vertical reflectors
  are the faces the path reflects from (each barrier's two side faces, one-sided, as sim.scene.barrier_faces
  builds them from the asset's cross-section; a jersey barrier's faces are tilted), so the ghost sits at
  the mirror image about the face, not about the barrier's centre line. Power: the direct patch RCS
  times the plane's reflection loss twice, through the radar equation at the image range. Chosen per scan,
  source instance and plane with probability `ground_probability` / `wall_probability` (the specular
  condition holds or not).
- GHOST_DOUBLE_BOUNCE (s -> t -> ego -> t -> s): path 4R, so apparent range 2R along the target's direction
  and v_r = 2 v_r(t); only from patches facing the sensor (incidence below `double_bounce_max_incidence_deg`),
  `double_bounce_loss_db` below the direct return (plus rain over the extra path).
- GHOST_UNDERBODY: energy that runs between the road and a vehicle's underbody returns late: the vehicle's
  low patches (below `underbody_max_height_m`) reappear `underbody_extra_range_m` farther along their rays
  (one extra range per vehicle and scan) with the vehicle's Doppler, `underbody_loss_db` weaker.
- INTERFERENCE: a direct detection of an actor whose cell also receives a multipath component of the same
  object: the Doppler peak is pulled towards the multipath path's Doppler, v = v_r + w (v_alt - v_r),
  w ~ U(interference_weight); v_alt is, chosen at random among the valid ones, the double-bounce Doppler
  2 v_r or an image Doppler (M_v(v_t) - v_s) . u_img of a valid plane. Points of one rigid object then carry
  contradictory Doppler values (DoGFlow paper, Fig. 2). The detection keeps its position and instance,
  origin INTERFERENCE.

On a profiled road (sim.road_profile) every reflector is its flat-ground face draped onto the road (each
point raised by h(x, y)): the specular point is solved on that curved face (`draped_tangent_planes`) and the
ghost mirrored about the face's tangent plane there, the face's height range taken above the road under it.

Simplifications: reflectors are static and bounded only by their extent (no edge diffraction, no curved
faces but the road's profile, guardrail posts are not reflectors); image ghosts reuse the direct
patch's RCS (the aspect seen via the mirror differs in reality); only actors (instance > 0) make
ghosts; single-bounce paths (sensor -> wall -> target -> sensor, apparent range half the sum) are not
modelled, only the double bounce of the image method.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numba
import numpy as np

from dogflow.errors import InputError
from dogflow.frame import RadarOrigin
from sim.materials import RadarClass
from sim.radar.config import MultipathConfig, RadarConfig
from sim.radar.detection import antenna_gain, mean_snr
from sim.radar.measurement import geometry_of
from sim.radar.scatterers import Fan, Scatterers, SensorState, SurfaceReturns, empty_scatterers
from sim.raycast.base import RayCaster
from sim.road_profile import RoadProfile
from sim.scene import ReflectorPlane
from sim.weather import radar_path_attenuation_db

Array = np.ndarray


@dataclass(frozen=True, eq=False)
class Planes:
    """P reflector planes as arrays: point (P, 3), unit normal (P, 3), is_ground (P,), bounded (P,),
    start / end (P, 2) xy of vertical reflectors, height_m / bottom_m (P,) vertical extent of the face,
    one_sided (P,), loss_db (P,) per bounce, probability (P,). road: the profiled road every plane is
    draped onto (sim.scene.ReflectorPlane.road), None on flat ground."""

    point: Array
    normal: Array
    is_ground: Array
    bounded: Array
    start: Array
    end: Array
    height_m: Array
    bottom_m: Array
    one_sided: Array
    loss_db: Array
    probability: Array
    road: RoadProfile | None = None

    def __len__(self) -> int:
        return len(self.point)


REFLECTOR_KINDS = ("ground", "guardrail", "wall")


def planes_of(reflectors: Sequence[ReflectorPlane], config: RadarConfig) -> Planes:
    """The scene's reflector planes as arrays with their per-bounce loss and probability (cached)."""
    key = tuple(reflectors)
    try:
        hash(key)
    except TypeError:  # a plane built with lists: not hashable, build it uncached
        return _planes_cached.__wrapped__(key, config.multipath)
    return _planes_cached(key, config.multipath)


@lru_cache(maxsize=64)
def _planes_cached(reflectors: tuple[ReflectorPlane, ...], mp: MultipathConfig) -> Planes:
    for i, r in enumerate(reflectors):
        if r.kind not in REFLECTOR_KINDS:
            raise InputError(
                f"scene.reflectors[{i}].kind = {r.kind!r}; allowed: {', '.join(REFLECTOR_KINDS)}"
            )
    roads = {r.road for r in reflectors}
    if len(roads) > 1:
        raise InputError("scene.reflectors stand on different roads; allowed: one road for all of them")
    road = roads.pop() if roads else None
    n = len(reflectors)
    point = np.array([r.point_m for r in reflectors], dtype=np.float64).reshape(n, 3)
    normal = np.array([r.normal for r in reflectors], dtype=np.float64).reshape(n, 3)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    is_ground = np.array([r.kind == "ground" for r in reflectors], dtype=bool)
    bounded = np.array([r.start_m is not None and r.end_m is not None for r in reflectors], dtype=bool)
    start = np.array([r.start_m if r.start_m is not None else (0.0, 0.0) for r in reflectors], float)
    end = np.array([r.end_m if r.end_m is not None else (0.0, 0.0) for r in reflectors], float)
    loss = {"ground": mp.ground_loss_db, "guardrail": mp.guardrail_loss_db}
    loss_db = np.array([loss.get(r.kind, mp.wall_loss_db) for r in reflectors], dtype=np.float64)
    prob = np.where(is_ground, mp.ground_probability, mp.wall_probability).astype(np.float64)
    height = np.array([r.height_m for r in reflectors], dtype=np.float64)
    bottom = np.array([r.bottom_m for r in reflectors], dtype=np.float64)
    one_sided = np.array([r.one_sided for r in reflectors], dtype=bool)
    planes = Planes(
        point,
        normal,
        is_ground,
        bounded,
        start.reshape(n, 2),
        end.reshape(n, 2),
        height,
        bottom,
        one_sided,
        loss_db,
        prob,
        None if road is None or road.is_flat else road,
    )
    for array in (point, normal, is_ground, bounded, planes.start, planes.end, height, bottom, one_sided):
        array.setflags(write=False)
    loss_db.setflags(write=False)
    prob.setflags(write=False)
    return planes


def mirror_points(points_m: Array, plane_point_m: Array, normal: Array) -> Array:
    """(N, 3) image M(x) = x - 2 ((x - p0) . n) n of points (N, 3) in planes through p0 with unit normal n,
    (3,) for one plane or (N, 3) one per point."""
    normal = np.broadcast_to(normal, points_m.shape)
    depth = np.einsum("ij,ij->i", points_m - plane_point_m, normal)
    return points_m - 2.0 * depth[:, None] * normal


def mirror_vectors(vectors: Array, normal: Array) -> Array:
    """(N, 3) mirrored velocity M_v(v) = v - 2 (v . n) n of vectors (N, 3) in planes of unit normal n, (3,)
    for one plane or (N, 3) one per vector."""
    normal = np.broadcast_to(normal, vectors.shape)
    return vectors - 2.0 * np.einsum("ij,ij->i", vectors, normal)[:, None] * normal


class Specular(NamedTuple):
    """G double-bounce paths: ok (G,) the path exists geometrically, point_m (G, 3) its specular point q, and
    the plane that mirrors it: through mirror_point_m (G, 3) with unit normal mirror_normal (G, 3)."""

    ok: Array
    point_m: Array
    mirror_point_m: Array
    mirror_normal: Array


def specular_points(planes: Planes, plane: Array, sensor_m: Array, target_m: Array) -> Specular:
    """The double-bounce path via plane `plane[g]` between the sensor (3,) and target g (module docstring).

    The path exists when sensor and target lie on the reflecting side (one-sided faces: in front of it;
    two-sided planes: the same side) and q lies within the reflector's extent (between start and end,
    bottom_m <= z <= height_m for vertical reflectors, z above the road under q on a profiled one). On a
    profiled road the mirror is the draped face's tangent plane at the exact specular point
    (`draped_tangent_planes`); where that solve does not converge the path is refused. plane (G,) int
    plane indices, target_m (G, 3). On flat ground one compiled pass, the operations of
    `specular_points_numpy` in its order (dot products summed as numpy's einsum sums them), so the same
    result bit for bit (tests/sim/radar/test_radar_fast_paths.py)."""
    if planes.road is not None or len(plane) == 0:
        return specular_points_numpy(planes, plane, sensor_m, target_m)
    ok, q, p0, n = _flat_specular_kernel(
        np.ascontiguousarray(plane, dtype=np.int64),
        np.asarray(sensor_m, dtype=np.float64),
        np.ascontiguousarray(target_m, dtype=np.float64),
        planes.point,
        planes.normal,
        planes.one_sided,
        planes.bounded,
        planes.start,
        planes.end,
        planes.height_m,
        planes.bottom_m,
        planes.is_ground,
    )
    return Specular(ok, q, p0, n)


@numba.njit(cache=True, nogil=True)
def _flat_specular_kernel(
    plane: Array,
    s: Array,
    t: Array,
    point: Array,
    normal: Array,
    one_sided: Array,
    bounded: Array,
    start: Array,
    end: Array,
    height: Array,
    bottom: Array,
    is_ground: Array,
) -> tuple[Array, Array, Array, Array]:  # pragma: no cover - compiled; checked against numpy
    g_count = len(plane)
    ok = np.empty(g_count, dtype=np.bool_)
    q = np.empty((g_count, 3))
    p0 = np.empty((g_count, 3))
    n = np.empty((g_count, 3))
    for g in range(g_count):
        k = plane[g]
        p0[g] = point[k]
        n[g] = normal[k]
        n0, n1, n2 = normal[k, 0], normal[k, 1], normal[k, 2]
        a0, a1, a2 = s[0] - point[k, 0], s[1] - point[k, 1], s[2] - point[k, 2]
        b0, b1, b2 = t[g, 0] - point[k, 0], t[g, 1] - point[k, 1], t[g, 2] - point[k, 2]
        d_s = (a0 * n0 + a2 * n2) + a1 * n1  # numpy's einsum order over three columns
        d_t = (b0 * n0 + b2 * n2) + b1 * n1
        same = (d_s > 0 and d_t > 0) if one_sided[k] else d_s * d_t > 0
        good = same and abs(d_t) > 1e-9
        lam = d_s / (d_s + d_t if good else 1.0)
        twice = 2.0 * d_t  # mirror_points: t - 2 ((t - p0) . n) n
        for c in range(3):
            image = t[g, c] - twice * normal[k, c]
            q[g, c] = s[c] + lam * (image - s[c])
        if bounded[k]:
            e0, e1 = end[k, 0] - start[k, 0], end[k, 1] - start[k, 1]
            along = ((q[g, 0] - start[k, 0]) * e0 + (q[g, 1] - start[k, 1]) * e1) / max(
                e0 * e0 + e1 * e1, 1e-12
            )
            good = good and along >= 0.0 and along <= 1.0
        z = q[g, 2]
        good = good and z <= height[k] and (is_ground[k] or z >= bottom[k])
        ok[g] = good
    return ok, q, p0, n


def specular_points_numpy(planes: Planes, plane: Array, sensor_m: Array, target_m: Array) -> Specular:
    """`specular_points` in numpy: its reference on flat ground, its only path on a profiled road."""
    n = planes.normal[plane]
    p0 = planes.point[plane]
    converged = np.ones(len(plane), dtype=bool)
    if planes.road is not None:
        p0, n, converged = draped_tangent_planes(planes.road, p0, n, sensor_m, target_m)
    d_s = np.einsum("ij,ij->i", sensor_m - p0, n)
    d_t = np.einsum("ij,ij->i", target_m - p0, n)
    same_side = np.where(planes.one_sided[plane], (d_s > 0) & (d_t > 0), d_s * d_t > 0)
    ok = same_side & (np.abs(d_t) > 1e-9) & converged
    # specular point q = s + lam (M(t) - s), lam = d_s / (d_s + d_t)
    lam = d_s / np.where(ok, d_s + d_t, 1.0)
    q = sensor_m + lam[:, None] * (mirror_points(target_m, p0, n) - sensor_m)
    start, ab = planes.start[plane], planes.end[plane] - planes.start[plane]
    along = np.einsum("ij,ij->i", q[:, :2] - start, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    ok &= ~planes.bounded[plane] | ((along >= 0.0) & (along <= 1.0))
    z = q[:, 2] if planes.road is None else q[:, 2] - planes.road.height_m(q[:, 0], q[:, 1])
    ok &= z <= planes.height_m[plane]
    ok &= planes.is_ground[plane] | (z >= planes.bottom_m[plane])
    return Specular(ok, q, p0, n)


SPECULAR_ITERATIONS = 20  # at most this many Newton steps of the curved-mirror solve (grazing paths from a
# poor start need ~10, then converge quadratically)
SPECULAR_TOLERANCE_M = 1e-6  # the last Newton step must be shorter than this, else the path is refused


def draped_tangent_planes(
    road: RoadProfile, point_m: Array, normal: Array, sensor_m: Array, target_m: Array
) -> tuple[Array, Array, Array]:
    """The specular points of G flat-ground planes (point (G, 3), unit normal (G, 3)) draped onto `road`,
    for the sensor (3,) and targets (G, 3): the tangent point q (G, 3), the unit surface normal there (G, 3)
    and whether the solve converged (G,).

    The draped face is q(u) = y(u) + h(y_x, y_y) e_z, y(u) = p0 + u1 a1 + u2 a2 (a1, a2 an orthonormal basis
    of the flat plane, a1 horizontal). The specular point is where the path length L(u) = |q - s| + |q - t|
    is stationary (Fermat): grad L = (e_s + e_t) . dq/du = 0 with e_s = (q - s) / |q - s|, e_t likewise,
    i.e. the reflection law about the local normal. Newton's method on it, with the Hessian in closed form
    (h_xx = f'', h_xy = h_yy = 0), starts from the specular point on the tangent plane under the midpoint of
    sensor and target. Mirroring about the tangent plane at q gives the exact path length (the image sits
    |q - t| beyond q along s -> q) and, L being stationary in q, the exact range rate."""
    e_z = np.array([0.0, 0.0, 1.0])
    a1 = np.cross(normal, e_z)
    size = np.linalg.norm(a1, axis=1, keepdims=True)
    a1 = np.where(size > 1e-9, a1 / np.maximum(size, 1e-12), np.array([1.0, 0.0, 0.0]))
    a2 = np.cross(normal, a1)

    def params_of(x: Array) -> Array:
        """(G, 2) flat-plane coordinates of the points (G, 3) lowered by the road height under them."""
        y = x - point_m
        y[:, 2] -= road.height_m(x[:, 0], x[:, 1])
        return np.column_stack([np.einsum("ij,ij->i", y, a1), np.einsum("ij,ij->i", y, a2)])

    def surface(u: Array) -> tuple[Array, Array, Array, Array]:
        """q (G, 3), dq/du1 and dq/du2 (G, 3), f'' (G,) at the flat-plane coordinates u (G, 2)."""
        y = point_m + u[:, :1] * a1 + u[:, 1:] * a2
        grad = road.gradient(y[:, 0])
        q, d1, d2 = y.copy(), a1.copy(), a2.copy()
        q[:, 2] += road.height_m(y[:, 0], y[:, 1])
        d1[:, 2] += np.einsum("ij,ij->i", grad, a1[:, :2])
        d2[:, 2] += np.einsum("ij,ij->i", grad, a2[:, :2])
        return q, d1, d2, road.curvature(y[:, 0])

    q, d1, d2, _ = surface(params_of(0.5 * (sensor_m + target_m)))
    n = _unit_rows(np.cross(d1, d2))
    d_s = np.einsum("ij,ij->i", sensor_m - q, n)
    d_t = np.einsum("ij,ij->i", target_m - q, n)
    lam = np.clip(d_s / np.where(np.abs(d_s + d_t) > 1e-12, d_s + d_t, 1.0), 0.0, 1.0)
    u = params_of(sensor_m + lam[:, None] * (mirror_points(target_m, q, n) - sensor_m))

    def dot(a: Array, b: Array) -> Array:
        return np.einsum("ij,ij->i", a, b)

    step = np.full(len(u), np.inf)
    with np.errstate(all="ignore"):  # a diverging row runs to inf / NaN and is refused below
        for _ in range(SPECULAR_ITERATIONS):
            q, d1, d2, k = surface(u)
            r_s = np.linalg.norm(q - sensor_m, axis=1)
            r_t = np.linalg.norm(q - target_m, axis=1)
            e_s, e_t = (q - sensor_m) / r_s[:, None], (q - target_m) / r_t[:, None]
            w = e_s + e_t
            g1, g2 = dot(w, d1), dot(w, d2)
            # Hessian d_i^T ((1 - e_s e_s^T) / r_s + (1 - e_t e_t^T) / r_t) d_j + w_z f'' a_ix a_jx
            s1, s2, t1, t2 = dot(e_s, d1), dot(e_s, d2), dot(e_t, d1), dot(e_t, d2)
            curve = w[:, 2] * k
            inv = 1.0 / r_s + 1.0 / r_t
            h11 = dot(d1, d1) * inv - s1 * s1 / r_s - t1 * t1 / r_t + curve * a1[:, 0] ** 2
            h22 = dot(d2, d2) * inv - s2 * s2 / r_s - t2 * t2 / r_t + curve * a2[:, 0] ** 2
            h12 = dot(d1, d2) * inv - s1 * s2 / r_s - t1 * t2 / r_t + curve * a1[:, 0] * a2[:, 0]
            det = h11 * h22 - h12 * h12
            du = np.column_stack([h12 * g2 - h22 * g1, h12 * g1 - h11 * g2]) / det[:, None]
            u = u + du
            step = np.linalg.norm(du, axis=1)
            if not np.any(step >= SPECULAR_TOLERANCE_M):  # every row converged (or failed: NaN)
                break
        q, d1, d2, _ = surface(u)
        converged = np.isfinite(step) & (step < SPECULAR_TOLERANCE_M) & np.all(np.isfinite(q), axis=1)
        q = np.where(converged[:, None], q, point_m)
        n = np.where(converged[:, None], _unit_rows(np.cross(d1, d2)), normal)
    return q, n, converged


def _unit_rows(v: Array) -> Array:
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-300)


LEG_TOLERANCE_M = 0.05  # a leg counts as blocked by a hit more than this short of its end points


@dataclass(frozen=True, eq=False)
class Legs:
    """G image paths sensor (3,) -> specular point specular_m (G, 3) -> target_m (G, 3) of one scan at time_s,
    to be tested for occlusion (`cast_legs`)."""

    time_s: float
    sensor_m: Array
    specular_m: Array
    target_m: Array

    def __len__(self) -> int:
        return len(self.specular_m)

    def rays(self) -> tuple[Array, Array, Array]:
        """Both legs of every path as rays: origins (2G, 3), unit directions (2G, 3), reaches (2G,); the
        sensor -> q legs first, then the q -> t legs (the way back is the same path)."""
        g = len(self)
        to_q = self.specular_m - self.sensor_m
        to_t = self.target_m - self.specular_m
        len_q = np.linalg.norm(to_q, axis=1)
        len_t = np.linalg.norm(to_t, axis=1)
        u_q = to_q / np.maximum(len_q, 1e-12)[:, None]
        u_t = to_t / np.maximum(len_t, 1e-12)[:, None]
        origins = np.concatenate(
            [np.broadcast_to(self.sensor_m, (g, 3)), self.specular_m + LEG_TOLERANCE_M * u_t]
        )
        reach = np.maximum(np.concatenate([len_q, len_t - LEG_TOLERANCE_M]) - LEG_TOLERANCE_M, 1e-6)
        return origins, np.concatenate([u_q, u_t]), reach


def cast_legs(caster: RayCaster | None, paths: Sequence[Legs]) -> list[Array]:
    """(G,) bool per entry of `paths`: neither leg of the path is blocked; one ray-cast for all of them.

    The sensor -> q leg must reach the reflector, the q -> t leg must reach the target patch without meeting
    anything first (another object, or the target's own body when the patch faces away from the mirror).
    Each leg is cast at its own scan's time. caster None: no occlusion test (every path is clear)."""
    if caster is None or not any(len(p) for p in paths):
        return [np.ones(len(p), dtype=bool) for p in paths]
    rays = [p.rays() for p in paths]
    blocked = caster.cast(
        np.concatenate([r[0] for r in rays]),
        np.concatenate([r[1] for r in rays]),
        np.concatenate([np.full(2 * len(p), p.time_s) for p in paths]),
        np.concatenate([r[2] for r in rays]),
    ).hit
    out, start = [], 0
    for p in paths:
        g = len(p)
        out.append(~blocked[start : start + g] & ~blocked[start + g : start + 2 * g])
        start += 2 * g
    return out


def specular_paths(planes: Planes, sensor_m: Array, target_m: Array) -> tuple[Specular, Array]:
    """`specular_points` for every target (N, 3) and every plane, flat in target-major order (row n P + p:
    target n, plane p), and the targets repeated (N P, 3)."""
    n, p = len(target_m), len(planes)
    targets = np.repeat(target_m, p, axis=0)
    return specular_points(planes, np.tile(np.arange(p), n), sensor_m, targets), targets


@dataclass(frozen=True, eq=False)
class GhostCandidates:
    """The ghosts of one scan before the occlusion test of the image paths: `along_ray` (double bounce,
    underbody: no path to test), image candidates `rows` (G,) patch rows of `returns` in planes `plane`
    (G,), geometrically valid, mirrored about the planes through mirror_point_m (G, 3) with unit normal
    mirror_normal (G, 3) (`Specular`), with their `legs` (G paths) still to cast."""

    along_ray: list[Scatterers]
    rows: Array
    plane: Array
    mirror_point_m: Array
    mirror_normal: Array
    legs: Legs


def ghost_candidates(
    config: RadarConfig,
    fan: Fan,
    state: SensorState,
    returns: SurfaceReturns,
    planes: Planes,
    rng: np.random.Generator,
    rain_rate_mmph: float,
) -> GhostCandidates:
    """The draws and the geometry of every ghost of one scan from the direct returns of actors (module
    docstring); the image paths' occlusion is tested afterwards (`cast_legs`, then `ghosts_of`).

    Patches that cannot make a ghost above `prune_snr_db` are skipped early (the image is never closer
    than the target, and R^-4 times the high-pass response falls with range)."""
    mp = config.multipath
    none = np.zeros(0, np.int64)
    no_legs = Legs(state.scan_time_s, state.position_m, np.zeros((0, 3)), np.zeros((0, 3)))
    actor = np.flatnonzero(returns.instance_id > 0)
    no_mirror = np.zeros((0, 3))
    if len(actor) == 0:
        return GhostCandidates([], none, none, no_mirror, no_mirror, no_legs)
    inst = returns.instance_id[actor]
    unique = np.unique(inst)
    slot = np.searchsorted(unique, inst)
    n_planes = len(planes)
    draws = rng.random((len(unique), n_planes + 3))  # planes..., double bounce, underbody, extra range
    prune = 10.0 ** (config.prune_snr_db / 10.0)
    rows, plane, mirror_point, mirror_normal, legs = none, none, no_mirror, no_mirror, no_legs
    if n_planes:
        # the image may sit closer to boresight: bound the SNR without the direct return's pattern loss
        ray = returns.ray[actor]
        unshaded = returns.snr[actor] / antenna_gain(config, fan.azimuth_rad[ray], fan.elevation_rad[ray])
        mask = draws[slot, :n_planes] < planes.probability[None, :]
        mask &= unshaded[:, None] * 10.0 ** (-0.2 * planes.loss_db[None, :]) >= prune
        cand, plane = np.nonzero(mask)
        target = np.take(returns.position_m, actor[cand], axis=0)  # take, compress: fast 2-D row gathers
        keep, q, mirror_point, mirror_normal = specular_points(planes, plane, state.position_m, target)
        rows, plane = actor[cand[keep]], plane[keep]
        mirror_point, mirror_normal = (
            np.compress(keep, mirror_point, axis=0),
            np.compress(keep, mirror_normal, axis=0),
        )
        legs = Legs(
            state.scan_time_s,
            state.position_m,
            np.compress(keep, q, axis=0),
            np.compress(keep, target, axis=0),
        )
    along: list[Scatterers] = []
    cos_max = np.cos(np.deg2rad(mp.double_bounce_max_incidence_deg))
    db_gain = 10.0 ** (-mp.double_bounce_loss_db / 10.0)
    db = (draws[slot, -3] < mp.double_bounce_probability) & (returns.cos_incidence[actor] >= cos_max)
    db &= returns.snr[actor] * db_gain >= prune
    if db.any():
        along.append(_along_ray(config, state, returns, actor[db], None, rain_rate_mmph))
    ub = (draws[slot, -2] < mp.underbody_probability) & (returns.radar_class[actor] == RadarClass.VEHICLE)
    ub &= returns.position_m[actor, 2] <= mp.underbody_max_height_m
    ub &= returns.snr[actor] * 10.0 ** (-mp.underbody_loss_db / 10.0) >= prune
    if ub.any():
        lo, hi = mp.underbody_extra_range_m
        extra = lo + (hi - lo) * draws[slot[ub], -1]
        along.append(_along_ray(config, state, returns, actor[ub], extra, rain_rate_mmph))
    return GhostCandidates(along, rows, plane, mirror_point, mirror_normal, legs)


def ghosts_of(
    config: RadarConfig,
    state: SensorState,
    returns: SurfaceReturns,
    planes: Planes,
    candidates: GhostCandidates,
    clear: Array,
    rain_rate_mmph: float,
) -> Scatterers:
    """The ghost scatterers of one scan: the image ghosts whose paths are `clear` (G,), then the along-ray
    ghosts. Parents index `returns`."""
    parts = list(candidates.along_ray)
    if clear.any():
        mirror = (
            np.compress(clear, candidates.mirror_point_m, axis=0),
            np.compress(clear, candidates.mirror_normal, axis=0),
        )
        image = _image_ghosts(
            config,
            state,
            returns,
            candidates.rows[clear],
            planes,
            candidates.plane[clear],
            mirror,
            rain_rate_mmph,
        )
        parts.insert(0, image)
    return Scatterers.concat(parts) if parts else empty_scatterers()


def _image_ghosts(
    config: RadarConfig,
    state: SensorState,
    ret: SurfaceReturns,
    rows: Array,
    planes: Planes,
    plane: Array,
    mirror: tuple[Array, Array],
    rain: float,
) -> Scatterers:
    """Image ghosts of patches `rows` (G,) in planes `plane` (G,), mirrored about the planes through
    mirror[0] (G, 3) with unit normal mirror[1] (G, 3)."""
    n = mirror[1]
    image = mirror_points(np.take(ret.position_m, rows, axis=0), mirror[0], n)
    image_v = mirror_vectors(np.take(ret.velocity_mps, rows, axis=0), n)
    g = geometry_of(state.to_sensor(image))
    u_world = g.direction @ state.world_R_sensor.T
    v_r = np.einsum("ij,ij->i", image_v - state.velocity_mps, u_world)
    rcs = ret.rcs_m2[rows] * 10.0 ** (-0.2 * planes.loss_db[plane])
    snr = mean_snr(config, rcs, g.range_m, g.azimuth_rad, g.elevation_rad, 2.0 * g.range_m, rain)
    origin = np.where(planes.is_ground[plane], RadarOrigin.GHOST_GROUND, RadarOrigin.GHOST_WALL)
    return Scatterers(image, v_r, snr, origin.astype(np.uint8), rows)


def _along_ray(
    config: RadarConfig,
    state: SensorState,
    ret: SurfaceReturns,
    rows: Array,
    extra_m: Array | None,
    rain: float,
) -> Scatterers:
    """Double bounce (extra_m None: range 2R, Doppler 2 v_r) or underbody (range R + extra, Doppler v_r)."""
    mp = config.multipath
    r = ret.range_m[rows]
    u = (np.take(ret.position_m, rows, axis=0) - state.position_m) / r[:, None]
    if extra_m is None:
        apparent = 2.0 * r
        v_r = 2.0 * ret.radial_velocity_mps[rows]
        loss_db = mp.double_bounce_loss_db + radar_path_attenuation_db(rain, 2.0 * r)
        origin = RadarOrigin.GHOST_DOUBLE_BOUNCE
    else:
        apparent = r + extra_m
        v_r = ret.radial_velocity_mps[rows]
        loss_db = mp.underbody_loss_db + radar_path_attenuation_db(rain, 2.0 * extra_m)
        origin = RadarOrigin.GHOST_UNDERBODY
    snr = ret.snr[rows] * 10.0 ** (-np.asarray(loss_db) / 10.0)
    position = state.position_m + apparent[:, None] * u
    return Scatterers(position, v_r, snr, np.full(len(rows), origin, dtype=np.uint8), rows)


@dataclass(frozen=True, eq=False)
class InterferenceCandidates:
    """The interference of one scan before the occlusion test of the image paths, D detections.

    draws (D, 3): the stream's uniforms. hit (D,) bool: detections whose cell receives a multipath
    component. For the n hit rows: alternative Doppler values `doppler` (n, P + 1) (column 0 the double
    bounce, then one per plane), `valid` (n, P + 1) geometrically possible, `legs` the paths of the valid
    plane columns (row-major order) still to cast."""

    draws: Array
    hit: Array
    doppler: Array
    valid: Array
    legs: Legs


def interference_candidates(
    config: RadarConfig,
    state: SensorState,
    planes: Planes,
    eligible: Array,
    true_position_m: Array,
    true_velocity_mps: Array,
    true_radial_velocity_mps: Array,
    rng: np.random.Generator,
) -> InterferenceCandidates:
    """The draws and the alternative Doppler values of interference (module docstring); the image paths'
    occlusion is tested afterwards (`cast_legs`, then `interference_of`).

    eligible (D,) bool: direct detections of actors. true_* (D, 3) / (D,): their dominant scatterer."""
    mp = config.multipath
    d = len(eligible)
    draws = rng.random((d, 3))
    hit = eligible & (draws[:, 0] < mp.interference_probability)
    rows = np.flatnonzero(hit)
    t, v = np.take(true_position_m, rows, axis=0), np.take(true_velocity_mps, rows, axis=0)
    vr = true_radial_velocity_mps[rows]
    n_rows = len(rows)
    cand = np.empty((n_rows, len(planes) + 1))
    ok = np.ones((n_rows, len(planes) + 1), dtype=bool)
    cand[:, 0] = 2.0 * vr  # double bounce, always possible
    legs = Legs(state.scan_time_s, state.position_m, np.zeros((0, 3)), np.zeros((0, 3)))
    if len(planes) and n_rows:
        (valid, q, mirror_point, nrm), targets = specular_paths(planes, state.position_m, t)  # all pairs
        image = mirror_points(targets, mirror_point, nrm)
        image_v = mirror_vectors(np.repeat(v, len(planes), axis=0), nrm)
        rel = image - state.position_m
        u_img = rel / np.linalg.norm(rel, axis=1, keepdims=True)
        cand[:, 1:] = np.einsum("ij,ij->i", image_v - state.velocity_mps, u_img).reshape(n_rows, len(planes))
        ok[:, 1:] = valid.reshape(n_rows, len(planes))
        legs = Legs(state.scan_time_s, state.position_m, q[valid], targets[valid])
    return InterferenceCandidates(draws, hit, cand, ok, legs)


def interference_of(
    config: RadarConfig, candidates: InterferenceCandidates, clear: Array, true_radial_velocity_mps: Array
) -> tuple[Array, Array]:
    """Doppler shifts (D,) and the mask (D,) of detections corrupted by interference, the image paths of
    `candidates.legs` being `clear` (G,) (module docstring). true_radial_velocity_mps (D,)."""
    hit, draws = candidates.hit, candidates.draws
    shift = np.zeros(len(hit))
    if not hit.any():
        return shift, hit
    rows = np.flatnonzero(hit)
    ok = candidates.valid.copy()
    ok[:, 1:][candidates.valid[:, 1:]] = clear  # row-major, as the legs were listed
    # choose uniformly among the valid candidates: the j-th valid one with j = floor(u * n_valid)
    n_valid = ok.sum(axis=1)
    pick = np.minimum((draws[rows, 1] * n_valid).astype(np.int64), n_valid - 1)
    rank = np.cumsum(ok, axis=1) - 1
    col = np.argmax(ok & (rank == pick[:, None]), axis=1)
    alt = candidates.doppler[np.arange(len(rows)), col]
    lo, hi = config.multipath.interference_weight
    w = lo + (hi - lo) * draws[rows, 2]
    shift[rows] = w * (alt - true_radial_velocity_mps[rows])
    return shift, hit
