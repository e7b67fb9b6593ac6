"""The compiled per-ray passes of a lidar frame (sweep expansion, clear-weather returns, world and stored
points) equal their numpy reference paths bit for bit: part by part on synthetic sweeps, and whole frames
(points, intensities, times, truth) on library scenarios, planar and tilted by the road."""

import dataclasses

import numpy as np
import pytest

import sim.groundtruth as groundtruth
import sim.lidar as lidar
from scenarios.build import build
from scenarios.spec import load_scenario
from sim.lidar import (
    Returns,
    Timing,
    clear_returns,
    detect,
    hard_target_returns,
    place_points,
    rig_sweeps,
    sweep_rays,
)
from sim.materials import reflectivity_of
from sim.motion import PosesAt, RigidMotion
from sim.rig import truckscenes_rig
from sim.simulate import Simulator

YAWING_EGO = RigidMotion((3.0, -2.0, 0.4), 0.3, (22.0, 0.5, 0.0), 0.15, -1.2)


def _bytes(rays) -> tuple[bytes, ...]:
    return tuple(np.ascontiguousarray(a).tobytes() for a in (rays.origins_m, rays.directions, rays.times_s))


@pytest.mark.parametrize("timing", list(Timing))
def test_compiled_sweep_equals_the_numpy_sweep(timing, monkeypatch):
    """Every lidar of the TruckScenes-like rig on a yawing, braking ego: the same rays, bit for bit; the
    whole-rig arrays are the lidars' sweeps concatenated, and each sweep is a view of them."""
    lidars = truckscenes_rig().lidars
    calls = []
    kernel = lidar._expand_sweep
    monkeypatch.setattr(lidar, "_expand_sweep", lambda *a: (calls.append(1), kernel(*a)))
    compiled = [sweep_rays(m, YAWING_EGO, 0.7, timing) for m in lidars]
    sweeps, origins, directions, times = rig_sweeps(lidars, YAWING_EGO, 0.7, timing)
    assert len(calls) == 2 * len(lidars)  # the compiled kernel made them
    monkeypatch.setattr(lidar, "USE_COMPILED", False)
    reference = [sweep_rays(m, YAWING_EGO, 0.7, timing) for m in lidars]
    for fast, ref, view in zip(compiled, reference, sweeps, strict=True):
        assert _bytes(fast) == _bytes(ref) == _bytes(view)
        assert np.array_equal(fast.channel, ref.channel) and fast.channel.dtype == ref.channel.dtype
        assert np.shares_memory(view.origins_m, origins)
    assert origins.tobytes() == np.concatenate([r.origins_m for r in reference]).tobytes()
    assert directions.tobytes() == np.concatenate([r.directions for r in reference]).tobytes()
    assert times.tobytes() == np.concatenate([r.times_s for r in reference]).tobytes()


def test_compiled_detection_equals_the_numpy_detection(monkeypatch):
    """Returns spread over the whole range (misses, below the minimum and beyond the maximum range, weak and
    strong, intensities above 1 that clip, noise that would put a range below the minimum): the same
    detected rays, measured ranges and reported intensities, bit for bit, from the same draws."""
    spec = dataclasses.replace(truckscenes_rig().lidars[0].spec, range_noise_threshold_m=2.0)
    gen = np.random.default_rng(7)
    n = 50_000
    range_m = gen.uniform(0.0, 1.2 * spec.max_range_m, n)
    range_m[gen.random(n) < 0.1] = np.inf
    intensity = gen.uniform(0.0, 1.5, n) * (range_m < np.inf)
    power = np.where(
        range_m < np.inf, intensity * (spec.range_at_10pct_m / np.maximum(range_m, 1.0)) ** 2, 0.0
    )
    returns = Returns(range_m, power, intensity, np.zeros(n, np.int32), np.zeros(n, np.uint8))
    fast = detect(spec, returns, np.random.default_rng([1, 2]))
    monkeypatch.setattr(lidar, "USE_COMPILED", False)
    reference = detect(spec, returns, np.random.default_rng([1, 2]))
    assert 1000 < len(reference.rows) < n // 2
    assert (reference.range_m == spec.min_range_m).any() and (reference.intensity == 1.0).any()
    for f in dataclasses.fields(reference):
        a, b = getattr(fast, f.name), getattr(reference, f.name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), f.name


@pytest.fixture(scope="module")
def convoy_cast():
    """highway_convoy's simulator and the cast of its frame 1 (every lidar's beams, rays and hits)."""
    built = build(load_scenario("highway_convoy"))
    sim = Simulator(built.scene, built.rig, built.seed, built.config)
    return sim, sim._cast_sweeps(1)


def test_clear_returns_equal_hard_target_returns_of_the_hit_materials(convoy_cast):
    sim, casts = convoy_cast
    for mounted, (_, _, hits) in zip(sim.rig.lidars, casts, strict=True):
        reflectivity = reflectivity_of(sim.scene.hit_material(hits.object_index, hits.triangle_index))
        reference = hard_target_returns(mounted.spec, hits, reflectivity)
        fast = clear_returns(mounted.spec, hits, *sim._reflectivity_by_triangle)
        assert hits.hit.sum() > 1000 and (reference.range_m < np.inf).sum() > 1000
        for f in dataclasses.fields(reference):
            a, b = getattr(fast, f.name), getattr(reference, f.name)
            if b is None:
                assert a is None
                continue
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), f.name


@pytest.mark.parametrize("timing", [Timing.RAW, Timing.DESKEWED])
def test_placed_points_equal_the_numpy_placement(convoy_cast, timing):
    """World points o + r u and stored ego-frame points of every third ray at ranges 1-300 m: RAW at each
    ray's column pose, DESKEWED at the frame's pose."""
    sim, casts = convoy_cast
    sim = Simulator(sim.scene, sim.rig, sim.seed, dataclasses.replace(sim.config, timing=timing))
    t = sim.frame_time_s(1)
    for mounted, (_, rays, _) in zip(sim.rig.lidars, casts, strict=True):
        rows = np.arange(0, len(rays), 3)
        range_m = np.linspace(1.0, 300.0, len(rows))
        frame_pose = None if timing == Timing.RAW else PosesAt.of(sim.scene.ego, np.array([t]))
        placed = place_points(rays, rows, range_m, frame_pose)
        assert placed is not None
        reference = sim._place_numpy(mounted, rays, rows, range_m, rows, t)
        for a, b in zip(placed, reference, strict=True):
            assert a.tobytes() == b.tobytes()


def test_placement_falls_back_where_it_does_not_apply(convoy_cast, monkeypatch):
    """A subset of a sweep (no columns), a tilted pose, or the reference switch: the numpy path (None)."""
    sim, casts = convoy_cast
    rays = casts[0][1]
    rows, range_m = np.arange(10), np.full(10, 5.0)
    subset = sweep_rays(sim.rig.lidars[0], sim.scene.ego, 0.1, Timing.RAW, rows=rows)
    assert place_points(subset, rows, range_m, None) is None
    pose = PosesAt.of(sim.scene.ego, np.array([0.1]))
    tilted = PosesAt(pose.cos, pose.sin, pose.centre, np.eye(3)[None])
    assert place_points(rays, rows, range_m, tilted) is None
    assert place_points(rays, rows, range_m, pose) is not None
    monkeypatch.setattr(lidar, "USE_COMPILED", False)
    assert place_points(rays, rows, range_m, pose) is None


@pytest.mark.parametrize(("scenario", "planar"), [("highway_convoy", True), ("crest_car_beyond", False)])
def test_compiled_frame_equals_the_numpy_frame(scenario, planar, monkeypatch):
    """A whole lidar frame (points, intensity, ids, times, truth) is the same bits through either path;
    highway_convoy goes through the compiled placement, crest_car_beyond (ego tilted by the road) does not."""
    built = build(load_scenario(scenario))
    sim = Simulator(built.scene, built.rig, built.seed, built.config)
    placed = []
    kernel = lidar._place_points
    monkeypatch.setattr(lidar, "_place_points", lambda *a: (placed.append(len(a[2])), kernel(*a)))
    fast = sim.lidar_frame(1)
    assert (sum(placed) > 10_000) == planar
    monkeypatch.setattr(lidar, "USE_COMPILED", False)
    monkeypatch.setattr(groundtruth, "USE_COMPILED", False)
    reference = sim.lidar_frame(1)
    assert len(reference[0]) > 10_000
    for a, b in zip(fast, reference, strict=True):
        for f in dataclasses.fields(b):
            x, y = getattr(a, f.name), getattr(b, f.name)
            if isinstance(y, np.ndarray):
                assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f.name
            else:
                assert x == y, f.name
