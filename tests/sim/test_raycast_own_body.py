"""The own body's candidates culled in the ego frame (SceneCaster with EgoFrameRays): the box kernel equals
an independent slab test, the leaf boxes hold every triangle, and a cast given the ego-frame rays has the
same hits bit for bit as one without, for a straight and for a turning (articulating) truck."""

import dataclasses

import numpy as np
import pytest

from scenarios.build import build
from scenarios.spec import load_scenario
from sim import assets
from sim.lidar import sweep_rays
from sim.motion import PosesAt, RigidMotion
from sim.raycast.base import EgoFrameRays
from sim.raycast.culling import leaf_boxes
from sim.raycast.embree import EmbreeCaster
from sim.raycast.kernels import rays_meeting_boxes
from sim.simulate import Simulator


def meets_any_box_numpy(o, d, boxes, pad):
    """(N,) bool: ray o + t d, t >= 0, meets one of boxes (L, 2, 3) padded by pad (vectorised slab test)."""
    lo, hi = boxes[None, :, 0] - pad, boxes[None, :, 1] + pad  # (1, L, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (lo - o[:, None]) / d[:, None]
        b = (hi - o[:, None]) / d[:, None]
    parallel = np.abs(d[:, None]) < 1e-12
    inside = (o[:, None] >= lo) & (o[:, None] <= hi)
    near = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(a, b))
    far = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(a, b))
    t0 = np.maximum(near.max(axis=2), 0.0)
    t1 = far.min(axis=2)
    return (t0 <= t1).any(axis=1)


def test_box_kernel_keeps_the_rays_an_independent_slab_test_keeps():
    """Rays from around a truck cab, some axis-parallel, against a tractor's leaf boxes turned by a
    heading about a centre: the same rows as a numpy slab test on the rays moved into the body frame."""
    rng = np.random.default_rng(4)
    mesh = assets.tractor()
    boxes = leaf_boxes(mesh.vertices_m, mesh.faces)
    outer = np.array([mesh.vertices_m.min(0), mesh.vertices_m.max(0)])
    n = 20_000
    o = rng.uniform([-8.0, -5.0, -1.0], [8.0, 5.0, 6.0], (n, 3))
    d = rng.normal(size=(n, 3))
    d[:500, :2] = 0.0  # straight up or down: parallel to two slabs
    d[500:1000, 1:] = 0.0  # along x
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    heading, centre = 0.4, np.array([1.5, -0.7, 0.2])
    c, s = np.cos(heading), np.sin(heading)
    rows = rays_meeting_boxes(o, d, np.inf, c, s, centre, outer, boxes, 0.01)
    p = o - centre
    body_o = np.column_stack([c * p[:, 0] + s * p[:, 1], c * p[:, 1] - s * p[:, 0], p[:, 2]])
    body_d = np.column_stack([c * d[:, 0] + s * d[:, 1], c * d[:, 1] - s * d[:, 0], d[:, 2]])
    expected = np.flatnonzero(meets_any_box_numpy(body_o, body_d, boxes, 0.01))
    np.testing.assert_array_equal(rows, expected)
    assert 0.05 * n < len(rows) < 0.9 * n


def test_leaf_boxes_hold_every_triangle():
    for mesh in (assets.tractor(), assets.trailer(), assets.car()):
        boxes = leaf_boxes(mesh.vertices_m, mesh.faces, leaf_triangles=8)
        tri = mesh.vertices_m[mesh.faces]  # (F, 3, 3)
        held = np.all(
            (tri[:, None, :, :] >= boxes[None, :, None, 0]) & (tri[:, None, :, :] <= boxes[None, :, None, 1]),
            axis=(2, 3),
        )  # (F, L): every vertex of the triangle inside the leaf box
        assert held.any(axis=1).all()
        assert len(mesh.faces) / 8 <= len(boxes) <= len(mesh.faces) / 4  # leaves of 4-8 triangles


@pytest.fixture(scope="module")
def convoy():
    return build(load_scenario("highway_convoy"))


def turning(scene):
    """The scene with its ego turning at 0.08 rad/s from a straight start: the trailer articulates."""
    ego = RigidMotion((0.0, 0.0, 0.0), 0.0, (20.0, 0.0, 0.0), 0.08)
    return dataclasses.replace(scene, ego=ego)


@pytest.mark.parametrize("turn", [False, True])
def test_cast_with_the_rays_in_the_ego_frame_has_the_same_hits(convoy, turn):
    """Every lidar of the TruckScenes-like rig (own tractor and semitrailer) in one cast, at a frame where
    the trailer's articulation changes over the sweep when turning: the same hits with and without the
    ego-frame rays, and the candidates culled there are few yet hold every own-body hit."""
    scene = turning(convoy.scene) if turn else convoy.scene
    sim = Simulator(scene, convoy.rig, convoy.seed, convoy.config)
    caster = EmbreeCaster(sim.scene)
    t = sim.frame_time_s(5)
    rays = [sweep_rays(m, sim.scene.ego, t, convoy.config.timing) for m in convoy.rig.lidars]
    o, d, times = (
        np.concatenate([getattr(r, f) for r in rays]) for f in ("origins_m", "directions", "times_s")
    )
    tmax = np.concatenate(
        [np.full(len(r), m.spec.max_range_m) for r, m in zip(rays, convoy.rig.lidars, strict=True)]
    )
    in_ego = sim._rays_in_ego
    assert in_ego is not None
    # the ego-frame rays are the world rays moved by the ego pose at their times
    pose = PosesAt.of(sim.scene.ego, times)
    every = np.arange(len(times))
    np.testing.assert_allclose(pose.to_body(o, every), in_ego.origins_m, atol=1e-9)
    np.testing.assert_allclose(pose.rotate_to_body(d, every), in_ego.directions, atol=1e-12)
    hinted = caster.cast(o, d, times, tmax, in_ego)
    plain = caster.cast(o, d, times, tmax)
    for field in dataclasses.fields(plain):
        np.testing.assert_array_equal(getattr(hinted, field.name), getattr(plain, field.name))
    distinct = np.unique(times)
    known = caster._own_body_rows(in_ego, distinct)
    own = np.flatnonzero(sim.scene.is_ego_body)
    assert len(known) == len(own) == 2
    for slot, rows in known.items():
        index = caster._actors[slot]
        hit_rows = np.flatnonzero(plain.object_index == index)
        assert len(hit_rows) > 100
        assert np.isin(hit_rows, rows).all()
        assert len(rows) < 0.2 * len(tmax)
    if turn:  # the articulation does change over the sweep
        trailer = sim.scene.objects[own[1]].motion
        gamma = trailer.articulation_rad(distinct)
        assert np.ptp(gamma) > 1e-4


def test_ego_frame_rays_of_another_shape_are_refused(convoy):
    sim = Simulator(convoy.scene, convoy.rig, convoy.seed, convoy.config)
    o = np.zeros((3, 3))
    d = np.tile([1.0, 0.0, 0.0], (3, 1))
    with pytest.raises(Exception, match="ego-frame rays must have shape"):
        sim.caster.cast(o, d, 0.0, 10.0, EgoFrameRays(np.zeros((2, 3)), np.zeros((2, 3))))


def test_a_mesh_without_faces_has_no_leaf_boxes():
    boxes = leaf_boxes(np.zeros((3, 3)), np.zeros((0, 3), np.int64))
    assert boxes.shape == (0, 2, 3)
