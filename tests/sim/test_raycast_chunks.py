"""The fast mode's chunked culling and single-pass kernels against independent numpy computations, and
the fast caster against the reference caster on more library scenarios and on a scene of many actors."""

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest

from scenarios.build import build
from scenarios.spec import load_scenario
from sim import assets
from sim.lidar import sweep_rays
from sim.motion import RigidMotion
from sim.raycast import base
from sim.raycast.culling import DirectionBins
from sim.raycast.embree import EmbreeCaster
from sim.raycast.kernels import (
    CHUNK_RAYS,
    SUPER_CHUNKS,
    bound_chunks,
    chunk_pairs,
    far_limits,
    pack_open_rays,
    ray_chunks,
    ray_faults,
)
from sim.scene import Scene, SceneObject
from sim.simulate import Simulator


def unit_rows(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def sweep_like(rng, n, channels=32):
    """Rays as a spinning lidar fires them: columns of `channels` elevations, azimuth rising column by
    column, from origins a few metres apart (a truck's sensors), each column at its own time group."""
    columns = n // channels
    az = np.repeat(np.linspace(-np.pi, np.pi, columns, endpoint=False), channels)
    el = np.tile(np.linspace(-0.4, 0.25, channels), columns)
    d = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    o = rng.normal(size=(len(d), 3)) * [3.0, 1.0, 1.0] + [2.0, 0.0, 2.0]
    group = np.repeat(np.arange(columns), channels)
    return o, d, group


def meets(o, d, best, centre, radius):
    """Independent float64 test: the ray's line passes within radius of centre, ahead of -radius and
    before best + radius (the swept test's rule)."""
    w = centre - o
    along = np.sum(w * d, axis=1)
    return (np.sum(w * w, axis=1) - along**2 <= radius**2) & (along >= -radius) & (along - radius <= best)


def assert_split_is_one_pass(args, one_pass):
    """chunk_pairs in shares on the caster's threads gives the arrays of one pass, and each share holds
    some of the pairs."""
    assert len(base.row_cuts(len(args[0]))) > 1
    kernel: Callable[..., tuple[np.ndarray, np.ndarray]] = chunk_pairs
    for share in range(2):
        assert 0 < len(kernel(*args, share, 2)[1]) < len(one_pass[1])
    for part, whole in zip(base._chunk_pairs_split(*args), one_pass, strict=True):
        np.testing.assert_array_equal(part, whole)


@pytest.mark.parametrize("shuffled", [False, True])
def test_chunked_candidates_are_every_open_ray_meeting_its_sphere(shuffled):
    """Spheres in every direction (poles included), 0.5-40 m across at 5-200 m, each with a smaller sphere
    per time slice inside its whole-span one: the candidates hold every open ray meeting the sphere of its
    own time slice, and only rays meeting the whole-span sphere; for rays in row order or shuffled (then
    chunked in azimuth order); known rows restrict a mesh to those."""
    rng = np.random.default_rng(3)
    o, d, group = sweep_like(rng, 40_000)
    if shuffled:
        perm = rng.permutation(len(o))
        o, d, group = o[perm], d[perm], group[perm]
    n, n_groups = len(o), group.max() + 1
    best = rng.uniform(1.0, 300.0, n)
    open_ = rng.random(n) > 0.1
    n_slices = 4
    slice_of_group = np.minimum(np.arange(n_groups) * n_slices // n_groups, n_slices - 1)
    directions = np.array([*unit_rows(rng, 40).tolist(), [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
    meshes = len(directions)
    whole_centre = o.mean(0) + directions * rng.uniform(5.0, 200.0, meshes)[:, None]
    whole_radius = rng.uniform(0.25, 20.0, meshes)
    # each slice's sphere lies inside the whole-span sphere, as a moving mesh's does
    slice_radius = whole_radius * rng.uniform(0.3, 0.9, (n_slices, meshes))
    shift = unit_rows(rng, n_slices * meshes).reshape(n_slices, meshes, 3)
    slice_centre = whole_centre + shift * (whole_radius - slice_radius)[..., None] * rng.uniform(
        0, 1, (n_slices, meshes, 1)
    )
    centre = np.concatenate([slice_centre, whole_centre[None]])
    radius = np.concatenate([slice_radius, whole_radius[None]])
    order = DirectionBins(d).order if shuffled else np.zeros(0, np.int64)
    chunks = ray_chunks(o, d, order, group, open_, best, slice_of_group, n_slices)
    none = np.full(meshes, -1, np.int64)
    args = (o, d, order, chunks, open_, best, centre, radius, none, none, none[:0])
    offsets, rows = chunk_pairs(*args, 0, 1)
    assert_split_is_one_pass(args, (offsets, rows))
    own_slice = slice_of_group[group]
    for r in range(meshes):
        got = np.sort(rows[offsets[r] : offsets[r + 1]])
        assert len(np.unique(got)) == len(got)
        in_slice = meets(o, d, best, centre[own_slice, r], radius[own_slice, r])
        assert np.isin(np.flatnonzero(in_slice & open_), got).all()
        assert np.all(open_[got] & meets(o[got], d[got], best[got], whole_centre[r], whole_radius[r] + 1e-6))
    assert 0 < len(rows) < meshes * n / 4
    # known candidates (the own body's): only those rows, tested against the whole-span sphere
    known = np.sort(rng.choice(n, n // 3, replace=False))
    lo, hi = none.copy(), none.copy()
    lo[::2], hi[::2] = 0, len(known)
    args = (o, d, order, chunks, open_, best, centre, radius, lo, hi, known)
    offsets_k, rows_k = chunk_pairs(*args, 0, 1)
    assert_split_is_one_pass(args, (offsets_k, rows_k))
    for r in range(0, meshes, 2):
        expected = known[
            open_[known] & meets(o[known], d[known], best[known], whole_centre[r], whole_radius[r])
        ]
        np.testing.assert_array_equal(rows_k[offsets_k[r] : offsets_k[r + 1]], expected)


def test_chunk_bounds_hold_every_ray_of_their_chunk():
    """Each chunk's (and super-chunk's) origin sphere holds its origins, its band and back side its
    directions, its d_z range theirs, its far limit its open rays' best, its slice their slice."""
    rng = np.random.default_rng(8)
    o, d, group = sweep_like(rng, 20_000 + 37)  # a partial last chunk
    n = len(o)
    best = rng.uniform(1.0, 300.0, n)
    open_ = rng.random(n) > 0.3
    slice_of_group = np.minimum(np.arange(group.max() + 1) * 3 // (group.max() + 1), 2)
    rays = (o, d, np.zeros(0, np.int64), group, open_, best, slice_of_group, 3)
    geo, slices, super_geo, super_slices = ray_chunks(*rays)
    # bounded in super-chunk slices on the caster's threads: the tables of one pass
    one_pass = tuple(np.full_like(a, -7) for a in (geo, slices, super_geo, super_slices))
    bound_chunks(*rays, 0, len(super_geo), *one_pass)
    for table, whole in zip((geo, slices, super_geo, super_slices), one_pass, strict=True):
        np.testing.assert_array_equal(table, whole)
    for table, slice_table, size in (
        (geo, slices, CHUNK_RAYS),
        (super_geo, super_slices, CHUNK_RAYS * SUPER_CHUNKS),
    ):
        assert len(table) == -(-n // size)
        for c in range(len(table)):
            rows = np.arange(c * size, min(n, (c + 1) * size))
            g = table[c]
            assert np.all(np.linalg.norm(o[rows] - g[:3], axis=1) <= g[3])
            axis = np.array([g[4], g[5]])
            assert abs(np.linalg.norm(axis) - 1.0) < 1e-12
            assert np.all(np.abs(d[rows, 1] * g[4] - d[rows, 0] * g[5]) <= g[6] + 1e-12)
            assert np.all(d[rows, :2] @ axis >= g[7] - 1e-12)
            assert g[8] == d[rows, 2].min() and g[9] == d[rows, 2].max()
            assert g[10] == (best[rows][open_[rows]].max() if open_[rows].any() else -np.inf)
            own = np.unique(slice_of_group[group[rows]])
            assert slice_table[c] == (own[0] if len(own) == 1 else 3)
    assert np.median(geo[:, 6]) < 0.05  # a lidar's chunk is one or two columns: a narrow band


def test_single_pass_kernels_equal_numpy():
    rng = np.random.default_rng(4)
    n = 5000
    o, d = rng.normal(size=(n, 3)) * 100.0, unit_rows(rng, n)
    open_ = rng.random(n) > 0.2
    shift = np.array([123.456, -7.5, 0.25])
    rows, o32, d32 = pack_open_rays(o, d, open_, shift)
    np.testing.assert_array_equal(rows, np.flatnonzero(open_))
    np.testing.assert_array_equal(o32, (o[open_] - shift).astype(np.float32))
    np.testing.assert_array_equal(d32, d[open_].astype(np.float32))
    tfar = np.concatenate([rng.uniform(0.0, 400.0, n), [np.inf, 1e300, 0.0]])
    np.testing.assert_array_equal(
        far_limits(tfar), np.minimum(tfar * (1 + 1e-6) + 1e-4, 3.0e38).astype(np.float32)
    )
    assert ray_faults(o, d) == (True, True, np.abs(np.einsum("ij,ij->i", d, d) - 1.0).max())
    bad_o, bad_d = o.copy(), d * 1.001
    bad_o[17, 1] = np.nan
    faults = ray_faults(bad_o, bad_d)
    assert faults[:2] == (False, True) and faults[2] == pytest.approx(1.001**2 - 1.0, rel=1e-9)
    bad_d[3, 2] = np.inf
    assert ray_faults(o, bad_d)[1:] == (False, np.inf)


def test_time_groups_of_runs_equal_numpy_unique():
    """Runs of equal times, several ascending sweeps in a row (a frame's lidars), a value in several runs:
    the distinct times and each ray's group are np.unique's."""
    rng = np.random.default_rng(6)
    columns = [np.sort(rng.choice(np.arange(0.0, 0.1, 1e-4), 300)) for _ in range(4)]
    t = np.repeat(np.concatenate(columns), rng.integers(1, 40, 1200))
    for times in (t, t[:1], t[:0]):
        got_times, got_group = base.time_groups_of_runs(times)
        want_times, want_group = np.unique(times, return_inverse=True)
        np.testing.assert_array_equal(got_times, want_times)
        np.testing.assert_array_equal(got_group, want_group)


def rig_cast_equals_reference(scene, rig, config, k=1):
    """Every lidar of the rig in one cast (with its ego-frame rays, as the simulator casts them): the fast
    caster's RayHits equal the reference caster's, field by field, bit for bit."""
    sim = Simulator(scene, rig, 0, config)
    t = sim.frame_time_s(k)
    rays = [sweep_rays(m, sim.scene.ego, t, config.timing) for m in rig.lidars]
    o, d, times = (
        np.concatenate([getattr(r, f) for r in rays]) for f in ("origins_m", "directions", "times_s")
    )
    tmax = np.concatenate(
        [np.full(len(r), m.spec.max_range_m) for r, m in zip(rays, rig.lidars, strict=True)]
    )
    fast = EmbreeCaster(sim.scene).cast(o, d, times, tmax, sim._rays_in_ego)
    reference = EmbreeCaster(sim.scene, mode="reference").cast(o, d, times, tmax)
    for field in dataclasses.fields(fast):
        np.testing.assert_array_equal(
            getattr(fast, field.name), getattr(reference, field.name), err_msg=field.name
        )
    return fast, sim.scene


@pytest.mark.parametrize("scenario", ["urban_intersection", "multipath_walls"])
def test_fast_caster_equals_the_reference_on_more_library_scenarios(scenario):
    built = build(load_scenario(scenario))
    hits, scene = rig_cast_equals_reference(built.scene, built.rig, built.config)
    assert np.isin(hits.object_index, scene.moving_indices).sum() > 100  # actors and own body hit


def many_cars(scene: Scene, n: int) -> Scene:
    """The static world of `scene` and n cars in lanes around the ego, ahead and behind: cruising,
    turning, accelerating (not cruising: the per-mesh sweep), oncoming."""
    static = tuple(o for o in scene.objects if o.is_static)
    ex, ey = scene.ego.center_m(np.zeros(1))[0, :2]
    car = assets.car()
    cars = []
    for i in range(n):
        row, lane = divmod(i, 5)
        side = 1.0 if row % 2 == 0 else -1.0
        x = ex + side * (12.0 + 8.0 * (row // 2)) + 1.3 * lane
        oncoming = lane >= 3
        accel = 0.8 if i % 7 == 0 else 0.0
        motion = RigidMotion(
            (x, ey + (-9.0, -5.25, -1.5, 7.0, 10.5)[lane] + 5.25, 0.0),
            np.pi if oncoming else 0.0,
            (14.0 + (5 * i) % 15, 0.0, 0.0),
            0.004 * (i % 3 - 1),
            accel,
        )
        cars.append(SceneObject(car, motion, i + 1))
    return Scene(static + tuple(cars), scene.ego, scene.reflectors)


def test_fast_caster_equals_the_reference_with_many_actors():
    """The convoy's world and rig with 120 cars around the ego, some accelerating: identical hits."""
    built = build(load_scenario("highway_convoy"))
    hits, scene = rig_cast_equals_reference(many_cars(built.scene, 120), built.rig, built.config, k=2)
    on_cars = np.unique(hits.object_index[np.isin(hits.object_index, scene.moving_indices)])
    assert len(on_cars) > 40


def test_shuffled_rays_take_the_azimuth_chunks_and_hit_the_same(monkeypatch):
    """A rig cast in random order (chunks by azimuth, not by row) hits what the ordered cast hits."""
    binned: list[int] = []

    def counted(d):
        binned.append(len(d))
        return DirectionBins(d)

    monkeypatch.setattr(base, "DirectionBins", counted)
    built = build(load_scenario("highway_convoy"))
    sim = Simulator(many_cars(built.scene, 30), built.rig, 0, built.config)
    rays = [sweep_rays(m, sim.scene.ego, sim.frame_time_s(1), built.config.timing) for m in built.rig.lidars]
    o, d, t = (np.concatenate([getattr(r, f) for r in rays]) for f in ("origins_m", "directions", "times_s"))
    perm = np.random.default_rng(0).permutation(len(o))
    caster = EmbreeCaster(sim.scene)
    ordered = caster.cast(o, d, t, 200.0)
    assert binned == []
    shuffled = caster.cast(o[perm], d[perm], t[perm], 200.0)
    assert binned == [len(o)]
    for field in dataclasses.fields(ordered):
        np.testing.assert_array_equal(getattr(shuffled, field.name), getattr(ordered, field.name)[perm])


def test_instanced_mode_casts_every_actor_in_one_call_with_the_same_hits_but_at_shared_edges(monkeypatch):
    """The opt-in offset instancing (every actor's copy in one scene, one backend call) against the
    per-mesh casts: the same object on every ray but at most a few in 10^5 (float32 origins near the
    copies' offsets: a ray through a silhouette edge), the same triangle but at shared edges, and on the
    same triangle the same distance bit for bit (the float64 refinement does not depend on the
    backend's)."""
    built = build(load_scenario("highway_convoy"))
    sim = Simulator(many_cars(built.scene, 60), built.rig, 0, built.config)
    rays = [sweep_rays(m, sim.scene.ego, sim.frame_time_s(1), built.config.timing) for m in built.rig.lidars]
    o, d, t = (np.concatenate([getattr(r, f) for r in rays]) for f in ("origins_m", "directions", "times_s"))
    instanced = EmbreeCaster(sim.scene, mode="instanced")
    assert instanced._instanced is not None
    intersector = instanced._instanced[0]
    calls: list[int] = []
    first_hit = intersector.first_hit

    def counted(o32, d32, far):
        calls.append(len(o32))
        return first_hit(o32, d32, far)

    monkeypatch.setattr(intersector, "first_hit", counted)
    a = EmbreeCaster(sim.scene).cast(o, d, t, 200.0, sim._rays_in_ego)
    b = instanced.cast(o, d, t, 200.0, sim._rays_in_ego)
    assert len(calls) == 1 and calls[0] > 10_000  # one call for every (ray, actor) pair
    on_actors = np.isin(a.object_index, sim.scene.moving_indices)
    assert on_actors.sum() > 20_000
    assert np.mean(a.object_index != b.object_index) < 3e-5
    same_object = a.object_index == b.object_index
    assert np.mean(a.triangle_index[on_actors] != b.triangle_index[on_actors]) < 1e-3
    same = same_object & (a.triangle_index == b.triangle_index)
    for field in ("distance_m", "normal", "cos_incidence"):
        np.testing.assert_array_equal(getattr(a, field)[same], getattr(b, field)[same])
    flips = same_object & ~same & (a.object_index >= 0)
    np.testing.assert_allclose(a.distance_m[flips], b.distance_m[flips], atol=1e-9)  # coplanar neighbours
