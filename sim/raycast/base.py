"""The ray-casting interface and the backend-independent algorithm around it.

A backend only supplies a `MeshIntersector`: first hits of rays against a fixed set of meshes. The
`SceneCaster` does the rest, identically for every backend:
- the static world is one intersector, built once, in a frame shifted to the world's centre so float32
  keeps millimetre precision over kilometres;
- each actor is an intersector of its body-frame mesh, built once; a ray that may reach the actor is moved
  into the actor's body frame at that ray's own time (exact analytic motion), so moving actors need no
  rebuild and motion distortion is exact;
- rays are culled per actor against the actor's bounding sphere swept over the rays' time span
  (conservative), then against the sphere (fast mode: and the body box) where the actor is at each ray's
  own time, so the per-actor work is proportional to the rays that can hit it. The fast mode does this
  for every actor at once in compiled kernels (sim.raycast.kernels): consecutive rays in chunks of 64 (a
  lidar's one or two firing columns: a narrow vertical band of directions from nearby origins, bounded
  once per cast; 16 chunks' bounds merged into a super-chunk's, tested first), a chunk tested whole
  against the sphere swept over its ~6 ms time slice, then its rays one by one; it evaluates each
  actor's pose once per distinct firing time of its candidates, and then makes one backend call per
  actor, its rays gathered and its hits written in compiled passes; the reference mode does it actor
  by actor in numpy, the cone from all origins tested on every ray (sim.raycast.culling). Each ray's
  hit does not depend on which other rays are cast with it, so both give the same hits bit for bit;
  the fast mode's passes over many rays (input checks, chunk bounds, candidates, sphere and box test,
  static hits, refinement) run in row slices on two threads (sim.raycast.threads), joined in order;
- the opt-in "instanced" mode casts every actor in one backend call instead: each actor's body-frame copy
  sits at its own offset in one scene, and each (ray, actor) pair becomes a ray in that body frame started
  where it enters the actor's sphere, shifted by the offset and stopped at the sphere's exit; the hits
  are taken in the per-actor casts' order and tie rule. Its float32 origins differ from the per-actor
  casts', so at an edge shared by coplanar triangles the backend may pick the neighbour: over 7 frames
  of the library scenes and of 50 / 200 cars, 0-1.3 in 10^4 actor-hit rays get another triangle (the
  same distance to 4e-15 m), none another object; on these CPUs it costs the same CPU time as the
  per-actor casts (0.98-1.12 of it), so it stays opt-in;
- the ego's own body (objects flagged `ego_body`) is cast first, like an actor; only the rays it does not
  stop go on to the world, so the own body occludes its sensors and blocked rays cost nothing more. Every
  ray starts inside its swept sphere, so without more knowledge every ray is its candidate; given the rays
  in the ego frame as well (`EgoFrameRays`: a lidar's beams are fixed there), the fast mode tests only
  the rays that meet the part's padded box in the ego frame: the tractor's is fixed, a hitched trailer's
  turns about the kingpin by the articulation, bounded over the cast's times (`SceneCaster._own_body_rows`);
- the hit distance is refined in float64 by intersecting the ray with the hit triangle's plane, so range
  precision at 300 m is that of float64, not of the backend's float32 (compiled in the fast mode).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from dogflow.errors import InputError
from sim.articulation import ArticulatedTrailer
from sim.motion import PosesAt
from sim.raycast.culling import DirectionBins, cone_test, leaf_boxes
from sim.raycast.kernels import (
    CHUNK_GEOMETRY,
    INSTANCE_PAD_M,
    bounds3,
    chunk_pairs,
    distinct_groups,
    expand_runs,
    instanced_rays,
    mesh_rays,
    near_in_body_numpy,
    near_pairs,
    pack_open_rays,
    ray_chunks,
    ray_faults,
    rays_meeting_boxes,
    refine_hits,
    run_starts,
    take_hits,
    take_mesh_hits,
    take_nearest_hits,
)
from sim.raycast.memory import retain_freed_memory
from sim.raycast.sweep import CruisingMotions, is_cruising
from sim.raycast.threads import in_slices, row_cuts
from sim.scene import Scene

Array = np.ndarray


@dataclass(frozen=True, eq=False)
class RayHits:
    """First hits of N rays. Misses: distance inf, object_index -1, triangle_index -1, normal 0.

    distance_m: (N,) float64. object_index: (N,) int32 into scene.objects. triangle_index: (N,) int32.
    normal: (N, 3) float64 unit world-frame normal facing the ray. cos_incidence: (N,) float64 in [0, 1].
    """

    distance_m: Array
    object_index: Array
    triangle_index: Array
    normal: Array
    cos_incidence: Array

    @property
    def hit(self) -> Array:
        return self.object_index >= 0


HEADING_STEP_RAD = 1e-3
"""Grid of a trailer's heading span in the own-body culling: the span widened to it (pad grows by at most
reach x 1 mrad, 2 cm for a 20 m reach), so frames of one articulation reuse their rows."""

OWN_BODY_PAD_M = 0.01
"""Pad of the own body's leaf boxes in the ego-frame candidate test: far above the rounding of world rays
moved between frames (~1e-9 m) and of the backend's float32 rays near the own body (~1e-5 m), so a ray it
leaves out cannot hit the part; below the 5 cm gap between the front corner lidars and the cab."""


@dataclass(frozen=True, eq=False)
class EgoFrameRays:
    """A cast's rays in the ego frame: origins_m (N, 3) and unit directions (N, 3); the world rays are these
    moved by the ego's pose at each ray's time (sim.lidar.sweep_rays_in_ego)."""

    origins_m: Array
    directions: Array


class RayCaster(Protocol):
    def cast(
        self,
        origins_m: Array,
        directions: Array,
        times_s: Array | float,
        max_range_m: Array | float,
        in_ego: EgoFrameRays | None = None,
    ) -> RayHits:
        """Cast world-frame rays, each at its own time; see RayHits. in_ego: the same rays in the ego
        frame, row for row (optional; a caster may use it to cull the own body's candidates, never to
        change a hit; rays in another order would lose own-body hits, so only the simulator passes it)."""
        ...


class MeshIntersector(Protocol):
    """First hits against a fixed set of triangle meshes (a backend's only job)."""

    def first_hit(self, origins: Array, directions: Array, tfar: Array) -> tuple[Array, Array, Array]:
        """(N, 3), (N, 3), (N,) float64 -> geometry (N,) int32 (-1 miss), triangle (N,) int32, t (N,)."""
        ...


MODES = ("fast", "reference", "instanced")

IntersectorFactory = Callable[[Sequence[tuple[Array, Array]]], MeshIntersector]
"""Builds an intersector from [(vertices (V, 3) float64, faces (F, 3) int32), ...]."""


@dataclass(frozen=True, eq=False)
class _Triangles:
    """float64 triangle data of one object, in its own frame, for exact refinement."""

    v0: Array  # (F, 3)
    normal: Array  # (F, 3) unit

    @staticmethod
    def of(vertices: Array, faces: Array) -> _Triangles:
        tri = vertices[faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return _Triangles(tri[:, 0], n / np.where(norm > 0, norm, 1.0))


def _check_rays(origins_m: Array, directions: Array, times_s: Array, max_range_m: Array) -> None:
    n = len(origins_m)
    for name, a in [("origins_m", origins_m), ("directions", directions)]:
        if a.shape != (n, 3):
            raise InputError(f"ray {name}: shape {a.shape}, expected (N, 3)")
    if times_s.shape != (n,) or max_range_m.shape != (n,):
        raise InputError(f"ray times / max ranges must have shape ({n},)")
    parts = in_slices(lambda lo, hi: ray_faults(origins_m[lo:hi], directions[lo:hi]), row_cuts(n))
    o_finite, d_finite = all(p[0] for p in parts), all(p[1] for p in parts)
    unit_error = max(p[2] for p in parts)  # a NaN error is inf (ray_faults)
    for name, finite in [("origins_m", o_finite), ("directions", d_finite)]:
        if not finite:
            raise InputError(f"ray {name}: holds NaN or infinite values")
    if n and unit_error > 1e-6:
        raise InputError("ray directions must be unit vectors")


@dataclass(frozen=True, eq=False)
class ActorPoses:
    """A moving mesh's poses at some of the distinct firing times of one cast: `pose` at the cast's time
    groups `groups` (U,) (the groups of the rays cast against it)."""

    pose: PosesAt
    groups: Array

    def local(self, group: Array, n_groups: int) -> Array:
        """Index into `pose` of each ray's time group (M,) (all among `groups`)."""
        lookup = np.full(n_groups, -1, dtype=np.int64)
        lookup[self.groups] = np.arange(len(self.groups))
        return lookup[group]


@dataclass(frozen=True, eq=False)
class _Reached:
    """The R moving meshes the rays of a cast may reach: slots (R,) into the moving meshes; inside (R,)
    whether the rays start inside the swept sphere (the own body: every direction is a candidate); else
    the cone from the rays' origins: unit axis (R, 3), cos of its half-angle (R,)."""

    slots: Array
    inside: Array
    axes: Array
    cos_half: Array


class _Rays:
    """The rays of one cast (or the subset still open): float64 world origins / directions (N, 3), their
    float32 directions (made once, shared by the static cast and the culling) and firing-time groups (N,)
    into the cast's distinct times."""

    def __init__(self, o: Array, d: Array, d32: Array, group: Array):
        self.o, self.d, self.d32, self.group = o, d, d32, group

    def __len__(self) -> int:
        return len(self.o)

    def take(self, rows: Array) -> _Rays:
        take = np.take
        return _Rays(take(self.o, rows, 0), take(self.d, rows, 0), take(self.d32, rows, 0), self.group[rows])


def _near_pairs_split(*args: Any) -> tuple[Array, Array, Array, Array, Array]:
    """`near_pairs` over the CSR's rows (args[2]) in row slices on the caster's threads, the slices' pairs
    concatenated in order and their offsets added (the same arrays as one pass)."""
    kernel: Callable[..., tuple[Array, Array, Array, Array, Array]] = near_pairs
    parts = in_slices(lambda lo, hi: kernel(*args, lo, hi), row_cuts(len(args[2])))
    if len(parts) == 1:
        return parts[0]
    offsets = sum(p[0] for p in parts[1:]) + parts[0][0]
    near, along, body_o, body_d = (np.concatenate([p[f] for p in parts]) for f in range(1, 5))
    return offsets, near, along, body_o, body_d


def _chunk_pairs_split(*args: Any) -> tuple[Array, Array]:
    """`chunk_pairs` in shares of its rays (args[0]) on the caster's threads, each mesh's rows of the shares
    joined in order (the same arrays as one pass)."""
    kernel: Callable[..., tuple[Array, Array]] = chunk_pairs
    shares = len(row_cuts(len(args[0])))
    parts = in_slices(lambda share, of: kernel(*args, share, of), [(p, shares) for p in range(shares)])
    if len(parts) == 1:
        return parts[0]
    offsets = sum(p[0] for p in parts[1:]) + parts[0][0]
    meshes = len(offsets) - 1
    rows = np.concatenate([p[1][p[0][r] : p[0][r + 1]] for r in range(meshes) for p in parts])
    return offsets, rows


def time_groups_of_runs(t: Array) -> tuple[Array, Array]:
    """Distinct times (G,) ascending and each ray's group (N,), as np.unique(t, return_inverse=True);
    O(N) plus a sort of the runs of equal times (the lidars of a frame: a few sorted sweeps in a row)."""
    if len(t) == 0:
        return t[:0], np.zeros(0, dtype=np.int64)
    starts = run_starts(t)
    times, run_group = np.unique(t[starts], return_inverse=True)
    return times, expand_runs(run_group, starts, len(t))


def _distinct(g: Array) -> tuple[Array, Array]:
    """Distinct values (U,) of g (M,) and each sample's index into them (M,); O(M) for sorted g."""
    if len(g) > 1 and bool(np.all(g[1:] >= g[:-1])):
        change = g[1:] != g[:-1]
        return g[np.concatenate([[True], change])], np.concatenate([[0], np.cumsum(change)])
    values, inverse = np.unique(g, return_inverse=True)
    return values, inverse


TIME_SLICES = 16
"""Time slices of a cast for the chunked culling: a mesh's sphere is swept over its chunk's slice (a lidar
frame's 100 ms: ~6 ms, a car at 30 m/s grows its sphere by 9 cm instead of 1.5 m)."""
INCOHERENT_PAIRS = 2_000_000  # rays x meshes above which rays in no useful order are chunked by azimuth
INCOHERENT_BAND = 0.25  # mean band half-width (sine) of the chunks above which the rays are in no order


def _no_hits(n: int) -> tuple[Array, Array, Array, Array, Array]:
    return (
        np.full(n, np.inf),
        np.full(n, -1, np.int32),
        np.full(n, -1, np.int32),
        np.zeros((n, 3)),
        np.zeros(n),
    )


class _FastCast:
    """The state of one fast-mode cast: float64 rays o, d (N, 3), their time groups (N,) into the
    distinct times (G,) and those groups' time slices (`TIME_SLICES`), the hits so far (best, obj, tri,
    updated in place), which rays are still open (not stopped by the own body), each actor hit's row in
    the pose table, and the pose tables (cos, sin, centre) of the moving meshes cast so far."""

    def __init__(self, o: Array, d: Array, group: Array, times: Array, best: Array, obj: Array, tri: Array):
        self.o, self.d, self.group, self.times = o, d, group, times
        self.best, self.obj, self.tri = best, obj, tri
        self.open_ = np.ones(len(o), dtype=bool)
        self.pose_row = np.full(len(o), -1, dtype=np.int64)
        self._tables: list[tuple[Array, Array, Array]] = []
        self._rows = 0
        slices = min(TIME_SLICES, len(times))
        edges = np.linspace(times[0], times[-1], slices + 1)
        self.slice_of_group = np.clip(np.searchsorted(edges, times, side="right") - 1, 0, slices - 1)
        first = np.searchsorted(self.slice_of_group, np.arange(slices))
        last = np.searchsorted(self.slice_of_group, np.arange(slices), side="right") - 1
        empty = last < first  # no time falls in it: any span will do
        self.slice_lo = times[np.where(empty, 0, first)]
        self.slice_hi = times[np.where(empty, 0, last)]

    def add_poses(self, cos: Array, sin: Array, centre: Array) -> int:
        """Append a pose table; returns the row its first pose has in the stacked table."""
        self._tables.append((cos, sin, centre))
        self._rows += len(cos)
        return self._rows - len(cos)

    def pose_table(self) -> tuple[Array, Array, Array]:
        if not self._tables:
            return np.zeros(1), np.zeros(1), np.zeros((1, 3))
        cos, sin, centre = zip(*self._tables, strict=True)
        return np.concatenate(cos), np.concatenate(sin), np.concatenate(centre)


@dataclass(frozen=True, eq=False)
class _OwnBodyPart:
    """Where an own-body mesh (moving slot `slot`; body-frame box (2, 3) and the leaf boxes (L, 2, 3) of
    its triangles) lies in the ego frame: fixed (hitch None: it moves with the ego), or a trailer on the
    ego's fifth wheel turned about the kingpin by minus its articulation; reach_m: the horizontal distance
    from the kingpin to its farthest vertex."""

    slot: int
    box: Array
    leaves: Array
    hitch: ArticulatedTrailer | None = None
    reach_m: float = 0.0


class SceneCaster:
    """Backend-independent ray casting against a Scene (see the module docstring).

    mode "fast" (default): every moving mesh of a cast in one pass of compiled kernels (chunks of rays
    against the swept spheres, each ray against the sphere at its time and the body box, body-frame rays,
    for all meshes at once), then one backend call per mesh. mode "reference": mesh by mesh in numpy, the
    cone tested on every ray. Both give the same hits bit for bit (tests/sim/test_raycast_fastpath.py,
    tests/sim/test_raycast_chunks.py). mode "instanced": as fast, the actors in one backend call; the same
    hits but at shared edges and silhouettes (the module docstring).
    """

    def __init__(self, scene: Scene, factory: IntersectorFactory, mode: str = "fast"):
        if mode not in MODES:
            raise InputError(f"ray-casting mode {mode!r} unknown; allowed: {', '.join(MODES)}")
        retain_freed_memory()  # each cast's arrays reuse the pages of the last (sim.raycast.memory)
        self.scene, self.mode = scene, mode
        static = [i for i, o in enumerate(scene.objects) if o.is_static]
        self._static_index = np.array(static, dtype=np.int32)
        all_static = [scene.objects[i].asset.vertices_m for i in static]
        self._offset = (
            0.5 * (np.min([v.min(0) for v in all_static], 0) + np.max([v.max(0) for v in all_static], 0))
            if static
            else np.zeros(3)
        )
        self._static = (
            factory(
                [
                    (scene.objects[i].asset.vertices_m - self._offset, scene.objects[i].asset.faces)
                    for i in static
                ]
            )
            if static
            else None
        )
        self._actors = scene.moving_indices
        self._ego_slots = [k for k, i in enumerate(self._actors) if scene.objects[i].ego_body]
        self._actor_slots = [k for k, i in enumerate(self._actors) if not scene.objects[i].ego_body]
        self._actor_intersectors = [
            factory([(scene.objects[i].asset.vertices_m, scene.objects[i].asset.faces)]) for i in self._actors
        ]
        triangles = [_Triangles.of(o.asset.vertices_m, o.asset.faces) for o in scene.objects]
        self._flat_offset = np.cumsum([0] + [len(tr.v0) for tr in triangles])[:-1]
        self._flat_v0 = np.concatenate([tr.v0 for tr in triangles])
        self._flat_normal = np.concatenate([tr.normal for tr in triangles])
        self._is_actor = np.array([not o.is_static for o in scene.objects])
        self._spheres = [scene.objects[i].asset.bounding_sphere for i in self._actors]
        self._body_centres = np.array([c for c, _ in self._spheres]).reshape(-1, 3)
        self._radii = np.array([r for _, r in self._spheres], dtype=np.float64)
        vertices = [scene.objects[i].asset.vertices_m for i in self._actors]
        self._boxes = np.array([[v.min(0), v.max(0)] for v in vertices]).reshape(-1, 2, 3)
        # the compiled kernels place rays by a heading and a centre: a body tilted by a road profile
        # (sim.road_profile) takes the reference path, whose poses carry the full rotation
        self._tilted = any(
            PosesAt.of(scene.objects[i].motion, np.zeros(1)).rotation is not None  # type: ignore[arg-type]
            for i in self._actors
        )
        self._sweeps: dict[tuple[tuple[int, ...], float, float], tuple[Array, Array]] = {}
        self._own_parts = [p for p in map(self._own_body_part, self._ego_slots) if p is not None]
        # the fast mode sweeps the spheres of every cruising mesh at once (sim.raycast.sweep)
        motions = [scene.objects[i].motion for i in self._actors]
        cruising = [k for k, m in enumerate(motions) if m is not None and is_cruising(m)]
        self._cruise_row = np.full(len(self._actors), -1, np.int64)
        self._cruise_row[cruising] = np.arange(len(cruising))
        self._cruising = CruisingMotions(
            [motions[k] for k in cruising],  # type: ignore[misc]
            self._body_centres[cruising],
            self._radii[cruising],
        )
        # the own body's rows of the last ego-frame rays, by slot (a trailer's: by slot and heading span)
        self._fixed_rows: tuple[EgoFrameRays, dict[int | tuple[int, float, float], Array]] | None = None
        self._instanced = (
            self._instanced_actors(factory) if mode == "instanced" and self._actor_slots else None
        )

    def _instanced_actors(self, factory: IntersectorFactory) -> tuple[MeshIntersector, Array, Array]:
        """The opt-in "instanced" mode's one intersector of every actor's body-frame mesh, each shifted
        so that its bounding sphere's centre sits on its own node of a cubic grid around the origin,
        nodes further apart than two of the largest spheres (padded): a ray started at its mesh's sphere
        and stopped at its exit cannot reach another copy. Returns it, each copy's shift (R, 3) and the
        object index of each copy (R,) (its geometry id: the actor slots' order)."""
        slots = self._actor_slots
        spacing = 2.0 * (float(self._radii[slots].max()) + INSTANCE_PAD_M) + 1.0
        side = int(np.ceil(len(slots) ** (1 / 3) - 1e-9))
        node = np.stack(np.unravel_index(np.arange(len(slots)), (side, side, side)), axis=1) - 0.5 * (
            side - 1
        )
        shift = node * spacing - self._body_centres[slots]
        objects = [self.scene.objects[self._actors[k]] for k in slots]
        meshes = [(o.asset.vertices_m + s, o.asset.faces) for o, s in zip(objects, shift, strict=True)]
        return factory(meshes), shift, np.array([self._actors[k] for k in slots], dtype=np.int32)

    def _own_body_part(self, slot: int) -> _OwnBodyPart | None:
        """How own-body mesh `slot` sits in the ego frame, when that is known exactly (else None)."""
        obj = self.scene.objects[self._actors[slot]]
        v = obj.asset.vertices_m
        leaves = leaf_boxes(v, obj.asset.faces)
        if obj.motion is self.scene.ego:
            return _OwnBodyPart(slot, self._boxes[slot], leaves)
        trailer = obj.motion
        if isinstance(trailer, ArticulatedTrailer) and trailer.tractor is self.scene.ego:
            reach = float(np.hypot(v[:, 0] - trailer.centre_behind_kingpin_m, v[:, 1]).max())  # kingpin: +x
            return _OwnBodyPart(slot, self._boxes[slot], leaves, trailer, reach)
        return None

    def _own_body_rows(self, in_ego: EgoFrameRays, times: Array) -> dict[int, Array]:
        """Per own-body slot, the rows (ascending) of the rays that may reach it: those whose ego-frame
        ray meets one of its leaf boxes padded by OWN_BODY_PAD_M (a trailer's: at the middle of its heading
        span over the cast's distinct times widened to HEADING_STEP_RAD, padded further by the farthest a
        vertex turns from there). Kept per EgoFrameRays: a fixed part's rows depend on the rays alone, a
        trailer's on the rays and its widened span."""
        out = {}
        if self._fixed_rows is None or self._fixed_rows[0] is not in_ego:
            self._fixed_rows = (in_ego, {})
        known = self._fixed_rows[1]
        for part in self._own_parts:
            cos, sin, centre, pad = 1.0, 0.0, np.zeros(3), OWN_BODY_PAD_M
            if part.hitch is None:
                if part.slot not in known:
                    known[part.slot] = rays_meeting_boxes(
                        in_ego.origins_m,
                        in_ego.directions,
                        np.inf,
                        cos,
                        sin,
                        centre,
                        part.box,
                        part.leaves,
                        pad,
                    )
                out[part.slot] = known[part.slot]
                continue
            heading = -part.hitch.articulation_rad(times)  # the trailer's heading in the ego frame
            # widened to a grid of HEADING_STEP_RAD: a trailer driving straight keeps its rows frame to frame
            lo = float(np.floor(heading.min() / HEADING_STEP_RAD)) * HEADING_STEP_RAD
            hi = float(np.ceil(heading.max() / HEADING_STEP_RAD)) * HEADING_STEP_RAD
            key = (part.slot, lo, hi)
            if key not in known:
                mid = 0.5 * (lo + hi)
                cos, sin = float(np.cos(mid)), float(np.sin(mid))
                back = part.hitch.centre_behind_kingpin_m
                centre = np.array([part.hitch.hitch_x_m - back * cos, -back * sin, 0.0])
                pad += part.reach_m * 0.5 * (hi - lo)  # a vertex turned by angle a moves <= reach * a
                if len(known) > 64:  # a turning trailer: a new span each frame
                    known.clear()
                known[key] = rays_meeting_boxes(
                    in_ego.origins_m, in_ego.directions, np.inf, cos, sin, centre, part.box, part.leaves, pad
                )
            out[part.slot] = known[key]
        return out

    def cast(
        self,
        origins_m: Array,
        directions: Array,
        times_s: Array | float,
        max_range_m: Array | float,
        in_ego: EgoFrameRays | None = None,
    ) -> RayHits:
        """See RayCaster.cast; in_ego: the same rays in the ego frame, which lets the fast mode cull the
        own body's candidates once per part (the hits are the same with or without it)."""
        origins_m = np.asarray(origins_m, dtype=np.float64)
        directions = np.asarray(directions, dtype=np.float64)
        n = len(origins_m)
        times = np.broadcast_to(np.asarray(times_s, dtype=np.float64), (n,))
        tmax = np.broadcast_to(np.asarray(max_range_m, dtype=np.float64), (n,))
        _check_rays(origins_m, directions, times, tmax)
        if in_ego is not None and (in_ego.origins_m.shape != (n, 3) or in_ego.directions.shape != (n, 3)):
            raise InputError(f"ego-frame rays must have shape ({n}, 3), as the world rays")
        if n == 0:
            return RayHits(np.array(tmax, dtype=np.float64), *_no_hits(0)[1:])
        if self.mode == "reference" or self._tilted:
            return self._cast_reference(origins_m, directions, times, tmax)
        return self._cast_fast(origins_m, directions, times, tmax, in_ego)

    def _cast_reference(self, origins_m: Array, directions: Array, times: Array, tmax: Array) -> RayHits:
        """The reference: the own body, then the static world and the actors mesh by mesh in numpy."""
        n = len(origins_m)
        best = np.array(tmax, dtype=np.float64)
        obj = np.full(n, -1, dtype=np.int32)
        tri = np.full(n, -1, dtype=np.int32)
        distinct_times, group = time_groups_of_runs(times)  # every moving mesh is evaluated at these only
        rays = _Rays(origins_m, directions, np.ascontiguousarray(directions, dtype=np.float32), group)
        poses: dict[int, ActorPoses] = {}
        if self._ego_slots:
            poses = self._cast_moving(self._ego_slots, rays, distinct_times, best, obj, tri)
        open_rows = np.flatnonzero(obj < 0)  # rays the own body did not stop
        if len(open_rows) == n:
            poses.update(self._cast_world(rays, distinct_times, best, obj, tri))
        elif len(open_rows):
            b, ob, tr = best[open_rows], obj[open_rows], tri[open_rows]
            poses.update(self._cast_world(rays.take(open_rows), distinct_times, b, ob, tr))
            best[open_rows], obj[open_rows], tri[open_rows] = b, ob, tr
        return self._refine_numpy(
            origins_m, directions, tmax, obj, tri, best, poses, group, len(distinct_times)
        )

    def _cast_fast(
        self, o: Array, d: Array, times: Array, tmax: Array, in_ego: EgoFrameRays | None
    ) -> RayHits:
        """The fast mode: the own body (its candidates culled in the ego frame when in_ego is given), the
        static world on the open rays packed in one pass, every actor through the chunked culling
        (`_cast_moving_fast`), then the compiled refinement with the pose row each actor hit was cast at."""
        n = len(o)
        best = np.array(tmax, dtype=np.float64)
        obj = np.full(n, -1, dtype=np.int32)
        tri = np.full(n, -1, dtype=np.int32)
        distinct_times, group = time_groups_of_runs(times)
        cast = _FastCast(o, d, group, distinct_times, best, obj, tri)
        if self._ego_slots:
            known = self._own_body_rows(in_ego, distinct_times) if in_ego is not None else {}
            self._cast_moving_fast(self._ego_slots, cast, known)
            cast.open_ = obj < 0  # rays the own body did not stop go on to the world
        if self._static is not None:
            rows, o32, d32 = pack_open_rays(o, d, cast.open_, self._offset)
            if len(rows):
                geom, prim, tt = self._static.first_hit(o32, d32, best[rows])
                in_slices(
                    lambda lo, hi: take_hits(
                        rows[lo:hi], geom[lo:hi], prim[lo:hi], tt[lo:hi], self._static_index, obj, tri, best
                    ),
                    row_cuts(len(rows)),
                )
        if self._actor_slots:
            self._cast_moving_fast(self._actor_slots, cast, {})
        cos, sin, centre = cast.pose_table()
        return self._refine(o, d, tmax, obj, tri, best, cast.pose_row, cos, sin, centre)

    def _cast_world(
        self, rays: _Rays, times: Array, best: Array, obj: Array, tri: Array
    ) -> dict[int, ActorPoses]:
        """The static world, then the actors, for rays (N,); updates best / obj / tri in place."""
        if self._static is not None:
            geom, prim, tt = self._static.first_hit(rays.o - self._offset, rays.d32, best)
            h = geom >= 0
            obj[h], tri[h], best[h] = self._static_index[geom[h]], prim[h], tt[h]
        if not self._actor_slots:
            return {}
        return self._cast_moving(self._actor_slots, rays, times, best, obj, tri)

    def _cast_moving(
        self,
        slots: list[int],
        rays: _Rays,
        times: Array,
        best: Array,
        obj: Array,
        tri: Array,
    ) -> dict[int, ActorPoses]:
        """Cast the rays that may reach each moving mesh `slots` (into the moving indices), in slot order
        (a later mesh only replaces a hit it is nearer than); returns the poses used, by object index."""
        reached = self._reachable(slots, rays, times, float(best.max()))
        if len(reached.slots) == 0:
            return {}
        return self._cast_each(reached, rays, times, best, obj, tri)

    def _reachable(self, slots: list[int], rays: _Rays, times: Array, reach_m: float) -> _Reached:
        """The meshes whose bounding sphere, swept over the rays' time span, the rays can reach within
        reach_m (see _Reached)."""
        lo, hi = bounds3(rays.o)
        centre = 0.5 * (lo + hi)
        spread = 0.5 * float(np.linalg.norm(hi - lo))
        centres, swept = self._sweep(slots, float(times[0]), float(times[-1]))
        axes = centres - centre
        dist = np.linalg.norm(axes, axis=1)
        bound = swept + spread
        keep = np.flatnonzero(dist - bound <= reach_m)
        dist, bound, axes = dist[keep], bound[keep], axes[keep]
        inside = dist <= bound
        safe = np.where(inside, 1.0, dist)
        cos_half = np.sqrt(1.0 - np.minimum(bound / safe, 1.0) ** 2)
        slot = np.asarray(slots, dtype=np.int64)[keep]
        return _Reached(slot, inside, axes / safe[:, None], cos_half)

    def _sweep(self, slots: list[int], t_lo: float, t_hi: float) -> tuple[Array, Array]:
        """Bounding spheres of the meshes `slots` swept over [t_lo, t_hi]: centres (S, 3) at mid-time,
        radii (S,) grown by the farthest the centre can move in half the span (fast mode: the cruising
        meshes' all at once, sim.raycast.sweep). Kept for the last few spans (read-only): the radars' fan
        and occlusion casts of one frame share theirs."""
        key = (tuple(slots), t_lo, t_hi)
        if key in self._sweeps:
            return self._sweeps[key]
        t_mid, half = 0.5 * (t_lo + t_hi), 0.5 * (t_hi - t_lo)
        centres, swept = np.empty((len(slots), 3)), np.empty(len(slots))
        each = list(enumerate(slots))
        if self.mode != "reference" and len(self._cruising.radius):  # every cruising mesh in array operations
            cruise = self._cruise_row[slots]
            rows = np.flatnonzero(cruise >= 0)
            all_centres, all_swept = self._cruising.swept(t_lo, t_hi)
            centres[rows], swept[rows] = all_centres[cruise[rows]], all_swept[cruise[rows]]
            each = [(row, slots[row]) for row in np.flatnonzero(cruise < 0).tolist()]
        for row, k in each:
            motion = self.scene.objects[self._actors[k]].motion
            assert motion is not None
            body_centre, radius = self._spheres[k]
            speed = float(np.linalg.norm(motion.velocity_mps(np.array([t_lo, t_hi])), axis=1).max())
            swept[row] = (
                radius + (speed + motion.max_yaw_rate_radps * float(np.linalg.norm(body_centre))) * half
            )
            centres[row] = motion.to_world(body_centre[None], np.array([t_mid]))[0]
        centres.setflags(write=False)
        swept.setflags(write=False)
        if len(self._sweeps) >= 8:
            self._sweeps.clear()
        self._sweeps[key] = (centres, swept)
        return centres, swept

    def _cast_each(
        self,
        reached: _Reached,
        rays: _Rays,
        times: Array,
        best: Array,
        obj: Array,
        tri: Array,
    ) -> dict[int, ActorPoses]:
        """The reference: mesh by mesh, the cone tested on every ray, the sphere test in numpy."""
        poses: dict[int, ActorPoses] = {}
        every = np.arange(len(rays))
        for row, k in enumerate(reached.slots.tolist()):
            inside, axis, cos_half = reached.inside[row], reached.axes[row], reached.cos_half[row]
            cand = every if inside else np.flatnonzero(cone_test(rays.d32, every, axis, cos_half))
            if len(cand) == 0:
                continue
            index = self._actors[k]
            motion = self.scene.objects[index].motion
            assert motion is not None
            groups, local = _distinct(rays.group[cand])
            pose = PosesAt.of(motion, times[groups])
            body_centre, radius = self._spheres[k]
            sphere = pose.to_world(np.broadcast_to(body_centre, (len(groups), 3)), np.arange(len(groups)))
            near, body_o, body_d = near_in_body_numpy(
                rays.o, rays.d, cand, local, sphere, radius, best, pose.cos, pose.sin, pose.centre
            )
            if len(near) == 0:
                continue
            if pose.rotation is not None:  # tilted by the road: the full rotation, not the heading's
                body_o = pose.to_body(rays.o[cand[near]], local[near]).astype(np.float32)
                body_d = pose.rotate_to_body(rays.d[cand[near]], local[near]).astype(np.float32)
            cand = cand[near]
            geom, prim, tt = self._actor_intersectors[k].first_hit(body_o, body_d, best[cand])
            h = geom >= 0
            obj[cand[h]], tri[cand[h]], best[cand[h]] = index, prim[h], tt[h]
            poses[index] = ActorPoses(pose, groups)
        return poses

    def _cast_moving_fast(self, slots: list[int], cast: _FastCast, known: dict[int, Array]) -> None:
        """Every moving mesh `slots` at once: the candidates of each (its open rays meeting its bounding
        sphere swept over their chunk's time slice, `ray_chunks` / `chunk_pairs`; a mesh in `known`: among
        its known rows), their time groups, sphere and box test and body-frame rays in compiled passes, the
        poses evaluated once per mesh at its candidates' times; then one backend call per mesh in slot
        order, each ray's far limit its nearest hit so far. Updates cast's hits and pose rows in place."""
        n_slices = len(cast.slice_lo)
        centres, swept = self._slice_spheres(slots, cast)
        known_lo, known_hi = np.full(len(slots), -1, np.int64), np.full(len(slots), -1, np.int64)
        known_rows = [np.zeros(0, np.int64)]
        for row, k in enumerate(slots):
            if k in known:
                known_lo[row] = sum(map(len, known_rows))
                known_rows.append(known[k])
                known_hi[row] = known_lo[row] + len(known[k])
        order = np.zeros(0, np.int64)
        if np.all(known_lo >= 0):
            none = np.zeros((0, CHUNK_GEOMETRY)), np.zeros(0, np.int64)
            chunks = none + none
        else:
            args = (cast.group, cast.open_, cast.best, cast.slice_of_group, n_slices)
            chunks = ray_chunks(cast.o, cast.d, order, *args)
            if len(cast.o) * len(slots) > INCOHERENT_PAIRS and np.mean(chunks[0][:, 6]) > INCOHERENT_BAND:
                order = DirectionBins(cast.d).order  # rays in no useful order: chunk them by azimuth
                chunks = ray_chunks(cast.o, cast.d, order, *args)
        offsets, rows = _chunk_pairs_split(
            cast.o,
            cast.d,
            order,
            chunks,
            cast.open_,
            cast.best,
            centres,
            swept,
            known_lo,
            known_hi,
            np.concatenate(known_rows),
        )
        if len(rows) == 0:
            return
        local, flat_groups, group_offsets = distinct_groups(rows, offsets, cast.group, len(cast.times))
        slot = np.asarray(slots, dtype=np.int64)
        cos, sin, centre = self._poses_by_mesh(slot, cast.times[flat_groups], group_offsets)
        first_pose = cast.add_poses(cos, sin, centre)
        best = cast.best
        near_offsets, near, along, body_o, body_d = _near_pairs_split(
            cast.o,
            cast.d,
            rows,
            offsets,
            local,
            group_offsets,
            cos,
            sin,
            centre,
            self._body_centres[slot],
            self._radii[slot],
            self._boxes[slot],
            best,
        )
        if self._instanced is not None and slots == self._actor_slots:  # one backend call for every mesh
            intersector, shift, object_of_copy = self._instanced
            o32, d32, t0, far = instanced_rays(
                cast.o,
                cast.d,
                rows,
                near,
                near_offsets,
                local,
                group_offsets,
                cos,
                sin,
                centre,
                along,
                self._radii[slot],
                shift,
                best,
            )
            mesh_of_pair = np.repeat(np.arange(len(slots)), np.diff(near_offsets))
            pose_of_pair = first_pose + group_offsets[mesh_of_pair] + local[near]
            geom, prim, tt = intersector.first_hit(o32, d32, far)
            sphere_start = along - self._radii[slot][mesh_of_pair]
            take_nearest_hits(
                rows,
                near,
                geom,
                prim,
                tt,
                t0,
                sphere_start,
                object_of_copy,
                pose_of_pair,
                cast.obj,
                cast.tri,
                best,
                cast.pose_row,
            )
            return
        changed = False  # whether an earlier mesh of this pass shortened some ray
        for row in np.flatnonzero(np.diff(near_offsets) > 0).tolist():
            k = slots[row]
            # with changed: the sphere test against the nearest hit so far, as mesh by mesh
            cand, pairs, o32, d32, tfar = mesh_rays(
                rows,
                near,
                along,
                near_offsets[row],
                near_offsets[row + 1],
                self._radii[k],
                best,
                body_o,
                body_d,
                changed,
            )
            if len(cand) == 0:
                continue
            geom, prim, tt = self._actor_intersectors[k].first_hit(o32, d32, tfar)
            pose = first_pose + int(group_offsets[row])
            written = (cast.obj, cast.tri, best, cast.pose_row)
            changed |= take_mesh_hits(
                cand, pairs, geom, prim, tt, self._actors[k], pose, local, near, *written
            )

    def _slice_spheres(self, slots: list[int], cast: _FastCast) -> tuple[Array, Array]:
        """Bounding spheres of the meshes `slots` swept over each time slice of the cast and over its whole
        span: centres (S + 1, R, 3), radii (S + 1, R) (row S: the whole span, `_sweep`; a mesh that is not
        cruising has that one in every row)."""
        n_slices = len(cast.slice_lo)
        whole_c, whole_r = self._sweep(slots, float(cast.times[0]), float(cast.times[-1]))
        centres = np.repeat(whole_c[None], n_slices + 1, axis=0)
        swept = np.repeat(whole_r[None], n_slices + 1, axis=0)
        cruise = self._cruise_row[slots]
        rows = np.flatnonzero(cruise >= 0)
        if len(rows) and n_slices > 1:
            slice_c, slice_r = self._cruising.swept_spans(cast.slice_lo, cast.slice_hi)
            centres[:n_slices, rows] = slice_c[:, cruise[rows]]
            swept[:n_slices, rows] = slice_r[:, cruise[rows]]
        return centres, swept

    def _poses_by_mesh(self, slots: Array, times: Array, offsets: Array) -> tuple[Array, Array, Array]:
        """Heading cos, sin (U,) and centre (U, 3) of moving meshes slots (R,) at times (U,), mesh r's
        at times[offsets[r]:offsets[r + 1]]: the cruising meshes' in one pass (sim.raycast.sweep, the
        same bits as their own poses_at), the others one motion call each."""
        cos, sin, centre = np.empty(len(times)), np.empty(len(times)), np.empty((len(times), 3))
        cruise = self._cruise_row[slots]
        mesh_of = np.repeat(np.arange(len(slots)), np.diff(offsets))
        at = np.flatnonzero(cruise[mesh_of] >= 0)
        if len(at):
            pose = self._cruising.poses_at(cruise[mesh_of[at]], times[at])
            cos[at], sin[at], centre[at] = pose.cos, pose.sin, pose.centre
        for r in np.flatnonzero((cruise < 0) & (np.diff(offsets) > 0)).tolist():
            a, b = int(offsets[r]), int(offsets[r + 1])
            motion = self.scene.objects[self._actors[int(slots[r])]].motion
            assert motion is not None
            pose = PosesAt.of(motion, times[a:b])
            cos[a:b], sin[a:b], centre[a:b] = pose.cos, pose.sin, pose.centre
        return cos, sin, centre

    def _refine(
        self,
        o: Array,
        d: Array,
        tmax: Array,
        obj: Array,
        tri: Array,
        t_backend: Array,
        pose_row: Array,
        cos: Array,
        sin: Array,
        centre: Array,
    ) -> RayHits:
        """Exact float64 distances and world normals from the hit triangles' planes, a hit on a moving
        mesh moved to the world by the pose its ray was cast at (row pose_row (N,) of cos, sin, centre;
        -1: static), in one compiled pass over row slices (the reference: _refine_numpy)."""
        n = len(o)
        out = (np.empty(n), np.empty(n, np.int32), np.empty(n, np.int32), np.empty((n, 3)), np.empty(n))
        planes = (self._flat_offset, self._flat_v0, self._flat_normal)

        def refine(lo: int, hi: int) -> None:
            rays = (o[lo:hi], d[lo:hi], tmax[lo:hi], obj[lo:hi], tri[lo:hi], t_backend[lo:hi])
            refine_hits(*rays, *planes, pose_row[lo:hi], cos, sin, centre, *(a[lo:hi] for a in out))

        in_slices(refine, row_cuts(n))
        return RayHits(*out)

    def _refine_numpy(
        self,
        o: Array,
        d: Array,
        tmax: Array,
        obj: Array,
        tri: Array,
        t_backend: Array,
        poses: dict[int, ActorPoses],
        group: Array,
        n_groups: int,
    ) -> RayHits:
        """The reference refinement: one gather for all hits, the moving meshes' planes one slice per mesh."""
        n = len(o)
        rows = np.flatnonzero(obj >= 0)
        hit_obj = obj[rows]
        flat = self._flat_offset[hit_obj] + tri[rows]
        v0, nrm = np.take(self._flat_v0, flat, axis=0), np.take(self._flat_normal, flat, axis=0)
        moving = np.flatnonzero(self._is_actor[hit_obj])
        by_mesh = moving[np.argsort(hit_obj[moving], kind="stable")]
        cuts = np.flatnonzero(np.diff(hit_obj[by_mesh])) + 1
        for sel in np.split(by_mesh, cuts) if len(by_mesh) else []:
            p = poses[int(hit_obj[sel[0]])]
            g = p.local(group[rows[sel]], n_groups)
            v0[sel] = p.pose.to_world(v0[sel], g)
            nrm[sel] = p.pose.rotate_to_world(nrm[sel], g)
        denom = np.einsum("ij,ij->i", np.take(d, rows, axis=0), nrm)
        grazing = np.abs(denom) < 1e-9
        exact = np.einsum("ij,ij->i", v0 - np.take(o, rows, axis=0), nrm) / np.where(grazing, 1.0, denom)
        exact = np.where(grazing, t_backend[rows], exact)
        keep = (exact > 0) & (exact <= tmax[rows])  # a float32 hit on the range limit can land just beyond
        rows, exact, nrm, denom = rows[keep], exact[keep], nrm[keep], denom[keep]
        dist = np.full(n, np.inf)
        dist[rows] = exact
        out_obj = np.full(n, -1, dtype=np.int32)
        out_obj[rows] = obj[rows]
        out_tri = np.full(n, -1, dtype=np.int32)
        out_tri[rows] = tri[rows]
        normal = np.zeros((n, 3))
        normal[rows] = np.where((denom > 0)[:, None], -nrm, nrm)  # face the ray
        cos_inc = np.zeros(n)
        cos_inc[rows] = np.minimum(np.abs(denom), 1.0)
        return RayHits(dist, out_obj, out_tri, normal, cos_inc)
