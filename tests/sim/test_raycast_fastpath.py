"""The caster's fast mode (chunked culling, compiled kernels over every moving mesh at once, compiled
refinement) equals its reference mode bit for bit (the mesh-by-mesh numpy caster with the cone tested on
every ray), kernel by kernel, on library scenarios' hits, points and truth, and in the scene file (the
chunk kernels and more scenes: tests/sim/test_raycast_chunks.py)."""

import dataclasses

import numpy as np
import pytest

from scenarios.build import build
from scenarios.spec import load_scenario
from sim.lidar import sweep_rays
from sim.motion import PosesAt, RigidMotion
from sim.raycast.base import _near_pairs_split
from sim.raycast.embree import EmbreeCaster
from sim.raycast.kernels import (
    BOX_PAD_M,
    _meets_box,
    distinct_groups,
    near_in_body_numpy,
    near_pairs,
)
from sim.raycast.threads import row_cuts
from sim.simulate import Simulator


def unit_rows(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_compiled_sphere_test_and_body_transform_equal_numpy_bit_for_bit():
    """near_pairs over three meshes at once equals near_in_body_numpy mesh by mesh, and the compiled time
    groups equal numpy's distinct values."""
    rng = np.random.default_rng(5)
    n, meshes = 40_000, 3
    o = rng.normal(size=(n, 3)) * 3 + [5.0, 1.0, 2.0]
    d = unit_rows(rng, n)
    group = np.sort(rng.integers(0, 900, n))
    best = rng.uniform(5.0, 300.0, n)
    cands = [np.sort(rng.choice(n, m, replace=False)) for m in (30_000, 5_000, 12_000)]
    offsets = np.concatenate([[0], np.cumsum([len(c) for c in cands])])
    rows = np.concatenate(cands)
    local, flat, group_offsets = distinct_groups(rows, offsets, group, 900)
    body_centre = rng.normal(size=(meshes, 3))
    radius = np.array([18.3, 2.5, 7.0])
    tables, expected = [], []
    for r, cand in enumerate(cands):
        groups, loc = np.unique(group[cand], return_inverse=True)
        np.testing.assert_array_equal(flat[group_offsets[r] : group_offsets[r + 1]], groups)
        np.testing.assert_array_equal(local[offsets[r] : offsets[r + 1]], loc)
        psi = rng.uniform(-3.0, 3.0, len(groups))
        centre = rng.normal(size=(len(groups), 3)) + np.array([20.0, 3.0, 1.0])
        pose = PosesAt(np.cos(psi), np.sin(psi), centre)
        sphere = pose.to_world(np.broadcast_to(body_centre[r], (len(groups), 3)), np.arange(len(groups)))
        tables.append(pose)
        expected.append(
            near_in_body_numpy(o, d, cand, loc, sphere, radius[r], best, pose.cos, pose.sin, centre)
        )
    args = (
        o,
        d,
        rows,
        offsets,
        local,
        group_offsets,
        np.concatenate([p.cos for p in tables]),
        np.concatenate([p.sin for p in tables]),
        np.concatenate([p.centre for p in tables]),
        body_centre,
        radius,
        np.tile([[-1e9] * 3, [1e9] * 3], (meshes, 1, 1)),  # boxes that leave every ray in
        best,
    )
    whole = near_pairs(*args, 0, len(rows))
    near_offsets, near, _, body_o, body_d = whole
    for r, (e_near, e_o, e_d) in enumerate(expected):
        a, b = near_offsets[r], near_offsets[r + 1]
        assert 0 < len(e_near) < len(cands[r])  # the sphere test keeps some and drops some
        np.testing.assert_array_equal(near[a:b] - offsets[r], e_near)
        np.testing.assert_array_equal(body_o[a:b], e_o)
        np.testing.assert_array_equal(body_d[a:b], e_d)
    # in row slices on the caster's threads (a cut inside the first cone): the same arrays
    assert row_cuts(len(rows))[0][1] < offsets[1]
    for part, one_pass in zip(_near_pairs_split(*args), whole, strict=True):
        np.testing.assert_array_equal(part, one_pass)
        assert part.dtype == one_pass.dtype


def test_box_test_keeps_exactly_the_rays_that_meet_the_padded_box_within_range():
    """Rays from a grid of origins at 10 m, aimed at points on and off a 4 x 2 x 1.5 m box: kept iff the
    aim point lies within the padded box and within the far limit (range to the aim point 10-14 m)."""
    rng = np.random.default_rng(9)
    box = np.array([[-2.0, -1.0, 0.0], [2.0, 1.0, 1.5]])
    aim = rng.uniform([-3.0, -2.0, -0.5], [3.0, 2.0, 2.0], (4000, 3))
    origin = unit_rows(rng, 4000) * 10.0 + [0.0, 0.0, 0.75]
    d = (aim - origin) / np.linalg.norm(aim - origin, axis=1, keepdims=True)
    pad = BOX_PAD_M
    inside = np.all((aim >= box[0] - 0.5 * pad) & (aim <= box[1] + 0.5 * pad), axis=1)
    outside = np.any((aim < box[0] - 2 * pad) | (aim > box[1] + 2 * pad), axis=1)
    far = rng.choice([1.0, 100.0], 4000)  # 1 m: stops short of every box
    kept = np.array([_meets_box(*origin[i], *d[i], box, far[i]) for i in range(4000)])
    assert kept[inside & (far > 50)].all()
    assert not kept[far < 50].any()
    # a ray aimed at a point outside may still pass through the box: check those against the exact segment
    for i in np.flatnonzero(outside & (far > 50) & kept)[:50]:
        t = np.linspace(0.0, 100.0, 200_001)
        p = origin[i] + t[:, None] * d[i]
        assert np.any(np.all((p >= box[0] - 2 * pad) & (p <= box[1] + 2 * pad), axis=1))


def test_numpy_einsum_sums_three_columns_as_the_kernels_do():
    """The kernels reproduce the reference's einsum("ij,ij->i") dot products bit for bit by summing in its
    order; if numpy changes it, this fails first (and the caster equality tests after it)."""
    rng = np.random.default_rng(11)
    a, b = rng.normal(size=(100_000, 3)), rng.normal(size=(100_000, 3))
    p = a * b
    np.testing.assert_array_equal(np.einsum("ij,ij->i", a, b), (p[:, 0] + p[:, 2]) + p[:, 1])
    assert np.mean(np.einsum("ij,ij->i", a, b) == (p[:, 0] + p[:, 1]) + p[:, 2]) < 0.9  # the order matters


def test_poses_at_a_subset_of_times_equal_the_full_evaluation():
    """The caster evaluates an actor only at its candidates' times: the values must not depend on which
    other times are evaluated with them."""
    rng = np.random.default_rng(7)
    motion = RigidMotion((10.0, 3.0, 0.0), 0.3, (20.0, 0.5, 0.0), 0.05, -1.0)
    times = np.sort(rng.uniform(0.0, 1.0, 3000))
    full = PosesAt.of(motion, times)
    for _ in range(50):
        sub = np.unique(rng.integers(0, len(times), rng.integers(1, 60)))
        part = PosesAt.of(motion, times[sub])
        np.testing.assert_array_equal(part.cos, full.cos[sub])
        np.testing.assert_array_equal(part.sin, full.sin[sub])
        np.testing.assert_array_equal(part.centre, full.centre[sub])


@pytest.fixture(scope="module")
def convoy():
    return build(load_scenario("highway_convoy"))


def test_sweep_rays_of_some_rows_are_those_rows_of_the_full_sweep(convoy):
    rng = np.random.default_rng(1)
    for mounted in convoy.rig.lidars[:2]:
        full = sweep_rays(mounted, convoy.scene.ego, 0.3, convoy.config.timing)
        rows = np.sort(rng.choice(len(full), 3000, replace=False))
        some = sweep_rays(mounted, convoy.scene.ego, 0.3, convoy.config.timing, rows=rows)
        for field in ("origins_m", "directions", "times_s", "channel"):
            np.testing.assert_array_equal(getattr(some, field), getattr(full, field)[rows])


def test_fast_caster_equals_the_reference_path_on_a_library_scenario(convoy):
    """Own body, guardrails, ten actors, every lidar of the TruckScenes-like rig: identical hits."""
    sim = Simulator(convoy.scene, convoy.rig, convoy.seed, convoy.config)
    fast = EmbreeCaster(sim.scene)
    reference = EmbreeCaster(sim.scene, mode="reference")
    t = sim.frame_time_s(1)
    for mounted in convoy.rig.lidars:
        rays = sweep_rays(mounted, sim.scene.ego, t, convoy.config.timing)
        args = (rays.origins_m, rays.directions, rays.times_s, mounted.spec.max_range_m)
        a, b = fast.cast(*args), reference.cast(*args)
        assert (a.object_index >= 0).sum() > 0.1 * len(rays)
        for field in dataclasses.fields(a):
            np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name))


@pytest.mark.parametrize("scenario", ["turning_truck_alongside", "calibration_error"])
def test_lidar_frame_points_and_truth_equal_through_the_reference_caster(scenario):
    built = build(load_scenario(scenario))
    fast = Simulator(built.scene, built.rig, built.seed, built.config)
    reference = Simulator(built.scene, built.rig, built.seed, built.config)
    reference.caster = EmbreeCaster(reference.scene, mode="reference")
    scan_a, truth_a = fast.lidar_frame(2)
    scan_b, truth_b = reference.lidar_frame(2)
    assert len(scan_a.points_m) > 1000
    for x, y in ((scan_a, scan_b), (truth_a, truth_b)):
        for field in dataclasses.fields(x):
            va, vb = getattr(x, field.name), getattr(y, field.name)
            if isinstance(va, np.ndarray):
                np.testing.assert_array_equal(va, vb, err_msg=field.name)


def test_scene_file_of_a_library_scenario_is_byte_identical_through_the_reference_caster(tmp_path):
    """Two frames of the turning truck (articulated actor, own body, radars) written through the fast and
    the reference caster: the same bytes."""
    import hashlib

    from dogflow.h5io import SceneWriter

    built = build(load_scenario("turning_truck_alongside"))
    digests = []
    for mode in ("fast", "reference"):
        sim = Simulator(built.scene, built.rig, built.seed, built.config)
        sim.caster = EmbreeCaster(sim.scene, mode=mode)
        path = tmp_path / f"{mode}.h5"
        writer = SceneWriter(path, "key", {"scenario": "same"}, frame_interval_s=sim.dt_s)
        for k in range(2):
            writer.write(sim.frame(k))
        writer.close()
        digests.append(hashlib.sha256(path.read_bytes()).hexdigest())
    assert digests[0] == digests[1]
