"""The swept bounding spheres of every cruising mesh at once (sim.raycast.sweep): they hold the sphere at
every time of the span (checked against the motions themselves), and a caster using them casts the same
hits as the reference caster, for a crowd of cruising, turning, braking and accelerating cars; the truth
of their points through the same one-pass motions equals the numpy reference."""

import dataclasses

import numpy as np
import pytest

from scenarios.build import build
from scenarios.spec import load_scenario
from sim import assets
from sim.groundtruth import object_motion, object_motion_numpy
from sim.lidar import sweep_rays
from sim.motion import RigidMotion
from sim.raycast.embree import EmbreeCaster
from sim.raycast.sweep import CruisingMotions, is_cruising
from sim.scene import Scene, SceneObject
from sim.simulate import Simulator


def cars(n, rng):
    """n cruising cars around the origin, 0-35 m/s, yaw rates up to 0.5 rad/s, some climbing."""
    return [
        RigidMotion(
            tuple(rng.uniform([-80.0, -30.0, 0.0], [80.0, 30.0, 2.0])),
            float(rng.uniform(-np.pi, np.pi)),
            (float(rng.uniform(0.0, 35.0)), float(rng.uniform(-1.0, 1.0)), float(rng.uniform(-0.5, 0.5))),
            float(rng.choice([0.0, rng.uniform(-0.5, 0.5)])),
        )
        for _ in range(n)
    ]


def test_swept_spheres_hold_the_sphere_at_every_time_of_the_span():
    rng = np.random.default_rng(8)
    motions = cars(60, rng)
    body_centres = rng.normal(size=(60, 3)) * [1.5, 0.3, 0.5]
    radii = rng.uniform(1.0, 6.0, 60)
    spheres = CruisingMotions(motions, body_centres, radii)
    for t_lo, t_hi in [(0.0, 0.1), (7.3, 7.4), (2.0, 2.0), (40.0, 41.0)]:
        centres, swept = spheres.swept(t_lo, t_hi)
        times = np.linspace(t_lo, t_hi, 101)
        for k, m in enumerate(motions):
            at = m.to_world(np.tile(body_centres[k], (len(times), 1)), times)
            reach = np.linalg.norm(at - centres[k], axis=1) + radii[k]
            assert reach.max() <= swept[k] + 1e-9
            mid = m.to_world(body_centres[k][None], np.array([0.5 * (t_lo + t_hi)]))[0]
            np.testing.assert_allclose(centres[k], mid, rtol=0, atol=1e-9)
        if t_hi > t_lo:  # not needlessly loose: the span's growth at most the speed and swing bound
            assert np.all(swept - radii <= 0.5 * (t_hi - t_lo) * (35.0 * 1.01 + 0.5 * 2.0))


def test_only_rigid_motions_without_acceleration_cruise():
    assert is_cruising(RigidMotion((0.0, 0.0, 0.0), 0.0, (10.0, 0.0, 0.0), 0.1))
    assert not is_cruising(RigidMotion((0.0, 0.0, 0.0), 0.0, (10.0, 0.0, 0.0), 0.0, -2.0))


@pytest.fixture(scope="module")
def convoy():
    return build(load_scenario("highway_convoy"))


def test_caster_with_the_batched_spheres_equals_the_reference_on_a_crowd(convoy):
    """Forty cars around the TruckScenes-like rig, cruising, turning, braking to a stop within the frame
    and accelerating (the last two take the per-motion path): identical hits, fast vs reference."""
    rng = np.random.default_rng(12)
    motions = cars(36, rng)
    motions += [
        RigidMotion((20.0, -3.5, 0.0), 0.0, (1.0, 0.0, 0.0), 0.0, -20.0),  # stops 0.05 s in
        RigidMotion((-25.0, 3.5, 0.0), 0.0, (15.0, 0.0, 0.0), 0.0, 2.0),
        RigidMotion((30.0, 7.0, 0.0), np.pi, (25.0, 0.0, 0.0), 0.05, -1.0),
        RigidMotion((12.0, -7.0, 0.0), 0.2, (8.0, 0.0, 0.0), 0.0, 0.5),
    ]
    static = tuple(o for o in convoy.scene.objects if o.is_static)
    objects = static + tuple(SceneObject(assets.car(), m, i + 1) for i, m in enumerate(motions))
    scene = Scene(objects, convoy.scene.ego, convoy.scene.reflectors)
    sim = Simulator(scene, convoy.rig, convoy.seed, convoy.config)
    fast, reference = sim.caster, EmbreeCaster(sim.scene, mode="reference")
    assert isinstance(fast, EmbreeCaster) and fast.mode == "fast"
    rays = [sweep_rays(m, sim.scene.ego, 0.0, convoy.config.timing) for m in convoy.rig.lidars]
    o, d, times = (
        np.concatenate([getattr(r, f) for r in rays]) for f in ("origins_m", "directions", "times_s")
    )
    a, b = fast.cast(o, d, times, 200.0), reference.cast(o, d, times, 200.0)
    actor_hits = np.isin(a.object_index, np.arange(len(static), len(objects)))
    assert actor_hits.sum() > 1000
    for field in dataclasses.fields(a):
        np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name))
    # the truth of the same hits: the cruising objects' motion in one pass equals object by object
    hit = np.flatnonzero(a.hit)
    world = o[hit] + a.distance_m[hit, None] * d[hit]
    truth = (sim.scene, a.object_index[hit], world, times[hit], 0.1)
    for fast_part, numpy_part in zip(object_motion(*truth), object_motion_numpy(*truth), strict=True):
        assert fast_part.tobytes() == numpy_part.tobytes()


def test_poses_of_every_cruising_mesh_at_once_equal_each_motions_own_bit_for_bit():
    """The caster's one-pass poses (sim.raycast.sweep) against each RigidMotion's poses_at, for 120 cars
    (straight and turning) at 50k times, some repeated and some on round values."""
    rng = np.random.default_rng(1)
    motions = cars(120, rng)
    spheres = CruisingMotions(motions, np.zeros((120, 3)), np.ones(120))
    mesh = np.sort(rng.integers(0, 120, 50_000))
    times = rng.uniform(0.0, 50.0, 50_000)
    times[::7] = np.round(times[::7], 1)
    poses = spheres.poses_at(mesh, times)
    assert np.any([m.yaw_rate_radps == 0.0 for m in motions]) and np.any([m.yaw_rate_radps for m in motions])
    for k in np.unique(mesh):
        rows = np.flatnonzero(mesh == k)
        own = motions[k].poses_at(times[rows])
        for field in ("cos", "sin", "centre"):
            np.testing.assert_array_equal(getattr(poses, field)[rows], getattr(own, field), err_msg=field)
        velocity = spheres.velocity_mps(mesh[rows], times[rows])
        np.testing.assert_array_equal(velocity, motions[k].velocity_mps(times[rows]))


def test_the_last_spans_are_kept_and_new_spans_computed_afresh():
    """A cast asks for its slices' spheres twice (own body, then actors): the second answer is the first's
    (read-only), and other spans get their own spheres, equal to those of a fresh set of motions."""
    rng = np.random.default_rng(3)
    motions = cars(20, rng)
    body_centres, radii = rng.normal(size=(20, 3)), rng.uniform(1.0, 4.0, 20)
    spheres = CruisingMotions(motions, body_centres, radii)
    lo, hi = np.array([0.0, 0.05]), np.array([0.05, 0.1])
    first = spheres.swept_spans(lo, hi)
    again = spheres.swept_spans(lo.copy(), hi.copy())
    assert all(a is b for a, b in zip(first, again, strict=True))
    assert not first[0].flags.writeable and not first[1].flags.writeable
    later = spheres.swept_spans(lo + 1.0, hi + 1.0)
    fresh = CruisingMotions(motions, body_centres, radii).swept_spans(lo + 1.0, hi + 1.0)
    for a, b in zip(later, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(later[0], first[0])
    for s in range(2):  # and each span's sphere is the one swept() gives for it alone
        centres, swept = spheres.swept(float(lo[s] + 1.0), float(hi[s] + 1.0))
        np.testing.assert_array_equal(later[0][s], centres)
        np.testing.assert_array_equal(later[1][s], swept)
