"""Ray casting oracles: analytic planes, boxes, spheres, moving actors, precision, backend agreement."""

import numpy as np
import pytest
import trimesh

from dogflow.errors import InputError
from sim import assets
from sim.assets import _combine
from sim.motion import RigidMotion
from sim.raycast import BACKENDS, make_caster
from sim.scene import SceneObject
from tests.sim.scenes import box_asset, plane_asset, scene_of


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize("backend", BACKENDS)
def test_range_to_a_plane_is_h_over_sin_elevation(backend):
    caster = make_caster(scene_of(SceneObject(plane_asset(0.0))), backend)
    elevation = np.deg2rad(np.array([-2.0, -5.0, -15.0, -45.0, -89.0]))
    d = np.column_stack([np.cos(elevation), np.zeros(5), np.sin(elevation)])
    hits = caster.cast(np.tile([0.0, 0.0, 3.0], (5, 1)), d, 0.0, 1000.0)
    np.testing.assert_allclose(hits.distance_m, 3.0 / np.sin(-elevation), rtol=1e-12)
    np.testing.assert_allclose(hits.cos_incidence, np.sin(-elevation), atol=1e-12)
    np.testing.assert_allclose(hits.normal, np.tile([0, 0, 1.0], (5, 1)), atol=1e-12)


def test_precision_at_300_m_is_far_below_a_millimetre():
    """float32 inside the backend, float64 refinement: a plane 300.123456 m away, ranges exact to < 1e-6 m."""
    wall = plane_asset(0.0, half=50.0, ground=False)
    rot = trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0))
    rot[:3, 3] = (300.123456, 0, 0)
    scene = scene_of(SceneObject(wall.transformed(rot)))
    az = np.deg2rad(np.linspace(-5, 5, 101))
    d = np.column_stack([np.cos(az), np.sin(az), np.zeros_like(az)])
    hits = make_caster(scene).cast(np.zeros((101, 3)), d, 0.0, 400.0)
    np.testing.assert_allclose(hits.distance_m, 300.123456 / np.cos(az), atol=1e-6)


def test_box_faces_and_object_ids():
    scene = scene_of(
        SceneObject(plane_asset(0.0)),
        SceneObject(box_asset(), RigidMotion((20.0, 0.0, 0.0)), 1),
        SceneObject(box_asset(), RigidMotion((0.0, 30.0, 0.0), yaw_rad=np.pi / 2), 2),
    )
    o = np.tile([0.0, 0.0, 0.75], (3, 1))
    d = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0]])
    hits = make_caster(scene).cast(o, d, 0.0, 200.0)
    # box 4 m long along its x: near face at 20 - 2; the second box is yawed 90 deg: near face at 30 - 2
    np.testing.assert_allclose(hits.distance_m[:2], [18.0, 28.0], atol=1e-9)
    np.testing.assert_array_equal(hits.object_index, [1, 2, -1])
    assert np.isinf(hits.distance_m[2]) and hits.triangle_index[2] == -1


def test_sphere_range_within_the_polygon_sagitta():
    radius = 2.0
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    scene = scene_of(SceneObject(_combine("ball", 0, [(sphere, "concrete")]), RigidMotion((50.0, 0, 0)), 1))
    rng = np.random.default_rng(0)
    targets = unit(rng.normal(size=(200, 3))) * 1.5 + [50.0, 0, 0]
    d = unit(targets)
    hits = make_caster(scene).cast(np.zeros((200, 3)), d, 0.0, 100.0)
    # exact ray-sphere distance; the inscribed polygon is at most its sagitta inside the sphere
    b = d @ np.array([50.0, 0, 0])
    exact = b - np.sqrt(b**2 - (50.0**2 - radius**2))
    edge = np.abs(np.diff(sphere.vertices[sphere.edges_unique], axis=1)).max() * 2
    sagitta = radius - np.sqrt(radius**2 - (edge / 2) ** 2)
    assert np.all(hits.object_index == 0)
    assert np.all(hits.distance_m >= exact - 1e-9) and np.all(hits.distance_m <= exact + 2 * sagitta)


def test_each_ray_sees_the_actor_where_it_is_at_that_rays_time():
    """A box moving at 30 m/s along +x, rays fired along +x at t = 0..0.1 s: range grows by 30 t."""
    scene = scene_of(SceneObject(box_asset(), RigidMotion((20.0, 0, 0), 0.0, (30.0, 0, 0)), 1))
    t = np.linspace(0.0, 0.1, 11)
    hits = make_caster(scene).cast(np.tile([0, 0, 0.75], (11, 1)), np.tile([1.0, 0, 0], (11, 1)), t, 100.0)
    np.testing.assert_allclose(hits.distance_m, 18.0 + 30.0 * t, atol=1e-9)


def test_yawing_actor_normal_follows_its_heading():
    omega = 2.0
    scene = scene_of(
        SceneObject(
            box_asset((2.0, 2.0, 2.0), (0, 0, 0)), RigidMotion((10.0, 0, 0), 0.0, (0, 0, 0), omega), 1
        )
    )
    t = np.array([0.0, 0.2])
    hits = make_caster(scene).cast(np.zeros((2, 3)), np.tile([1.0, 0, 0], (2, 1)), t, 50.0)
    np.testing.assert_allclose(hits.normal[0], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(hits.normal[1], [-np.cos(0.4), -np.sin(0.4), 0], atol=1e-12)
    # face at 1 m from the centre, turned by 0.4 rad: the ray meets it at 10 - 1 / cos(0.4)
    assert hits.distance_m[1] == pytest.approx(10 - 1 / np.cos(0.4), abs=1e-9)


@pytest.mark.parametrize("backend", ["embree", "mitsuba"])
def test_backends_agree_with_the_exact_intersector_on_a_small_street(backend):
    scene = scene_of(
        SceneObject(assets.road(200, 20)),
        SceneObject(assets.guardrail((-100, 8), (100, 8))),
        SceneObject(assets.car(), RigidMotion((15, -2, 0), 0.2, (12, 0, 0), 0.1), 1),
        SceneObject(assets.pedestrian(), RigidMotion((8, 4, 0), -1.5, (1.4, 0, 0)), 2),
        SceneObject(assets.bus(), RigidMotion((-20, 3, 0), np.pi, (10, 0, 0)), 3),
    )
    rng = np.random.default_rng(1)
    n = 3000
    az = rng.uniform(-np.pi, np.pi, n)
    el = rng.uniform(-0.4, 0.1, n)
    d = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    o = np.tile([0.0, 0.0, 1.8], (n, 1))
    t = rng.uniform(0, 0.1, n)
    a = make_caster(scene, backend).cast(o, d, t, 120.0)
    b = make_caster(scene, "trimesh").cast(o, d, t, 120.0)
    same = a.object_index == b.object_index
    assert same.mean() > 0.999  # rays grazing a shared triangle edge may pick either neighbour
    assert set(np.unique(a.object_index)) == {-1, 0, 1, 2, 3, 4}
    both = same & a.hit
    np.testing.assert_allclose(a.distance_m[both], b.distance_m[both], atol=1e-6)


def test_bad_rays_are_rejected_with_one_clear_error():
    caster = make_caster(scene_of(SceneObject(plane_asset())))
    with pytest.raises(InputError, match="unit vectors"):
        caster.cast(np.zeros((2, 3)), np.ones((2, 3)), 0.0, 10.0)
    with pytest.raises(InputError, match="NaN"):
        caster.cast(np.full((1, 3), np.nan), np.array([[1.0, 0, 0]]), 0.0, 10.0)
    with pytest.raises(InputError, match="shape"):
        caster.cast(np.zeros((2, 2)), np.zeros((2, 2)), 0.0, 10.0)
    with pytest.raises(InputError, match="backend"):
        make_caster(scene_of(SceneObject(plane_asset())), "optix")
    hits = caster.cast(np.zeros((0, 3)), np.zeros((0, 3)), 0.0, 10.0)
    assert len(hits.distance_m) == 0
