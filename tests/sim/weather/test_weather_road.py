"""The road in the weather: Gallaway's film, Fresnel and Lekner-Dorf darkening, the wet-road mirror image,
snow cover; labelled surface clutter in a scene file that passes the layout validator."""

import numpy as np
import pytest

from dogflow.frame import ClutterKind
from dogflow.h5io import read_scene, write_scene
from sim.lidar import LidarRays
from sim.materials import reflectivity_of
from sim.motion import RigidMotion
from sim.raycast import make_caster
from sim.rig import minimal_rig
from sim.scene import SceneObject
from sim.simulate import SimConfig, Simulator
from sim.weather import Weather
from sim.weather.road import (
    flooded_fraction,
    fresnel_reflectance,
    mirror_candidates,
    wet_factor,
)
from sim.weather.surface import SurfaceModel, water_film_depth_mm
from tests.sim.scenes import box_asset, plane_asset, scene_of
from tests.validator import validate_h5

SPEC = minimal_rig().lidars[0].spec


def test_film_depth_is_gallaways_law_above_the_texture():
    s = SurfaceModel()
    for rate in (10.0, 25.0, 100.0):
        own = 0.01485 * 1.0**0.11 * 7.0**0.43 * rate**0.59 * 0.025**-0.42 - 1.0  # TXD 1 mm, L 7 m, S 2.5 %
        assert water_film_depth_mm(rate, s) == pytest.approx(max(own, 0.0), rel=1e-12)
    assert water_film_depth_mm(0.0, s) == 0.0
    assert water_film_depth_mm(1.0, s) == 0.0  # light rain stays inside the texture
    assert Weather(rain_rate_mmph=25.0, water_film_mm=2.0).film_mm == 2.0  # the key wins
    assert flooded_fraction(Weather(water_film_mm=0.5)) == pytest.approx(0.5)
    assert flooded_fraction(Weather(water_film_mm=4.0)) == 1.0


def test_fresnel_limits_and_lekner_dorf_darkening():
    n = 1.328
    assert fresnel_reflectance(np.array([1.0]), n)[0] == pytest.approx(((n - 1) / (n + 1)) ** 2)
    assert fresnel_reflectance(np.array([1e-9]), n)[0] == pytest.approx(1.0, abs=1e-6)
    grazing = fresnel_reflectance(np.cos(np.deg2rad([0.0, 60.0, 80.0, 88.0])), n)
    assert np.all(np.diff(grazing) > 0)  # a film reflects grazing beams most
    # Lekner & Dorf: rho_eff / rho = (1 - R)^2 / (n^2 (1 - rho r_int)), r_int = 1 - (1 - 0.066) / n^2
    rho, r = 0.1, 0.02
    r_int = 1 - (1 - 0.066) / n**2
    assert wet_factor(np.array([rho]), np.array([r]), n, 0.066)[0] == pytest.approx(
        (1 - r) ** 2 / (n**2 * (1 - rho * r_int))
    )
    assert wet_factor(np.array([0.1]), np.array([0.0]), n, 0.066)[0] < 0.6  # wet asphalt: about half


def mirror_scene():
    target = box_asset(lwh=(4.0, 2.0, 3.0), centre=(20.0, 0.0, 1.5))  # front face at x = 18
    return scene_of(SceneObject(plane_asset(), None, 0), SceneObject(target, None, 0))


def test_a_flooded_road_shows_the_mirror_image_of_the_target_below_the_road():
    scene = mirror_scene()
    caster = make_caster(scene, "embree")
    origin = np.array([[0.0, 0.0, 2.0]])
    d = np.array([[12.0, 0.0, -2.0]]) / np.linalg.norm([12.0, 0.0, -2.0])
    rays = LidarRays(origin, d, np.zeros(1), np.zeros(1, np.int16))
    hits = caster.cast(rays.origins_m, rays.directions, rays.times_s, 200.0)
    assert hits.object_index[0] == 0  # the road at x = 12
    w = Weather(water_film_mm=2.0)

    def material(h):
        return reflectivity_of(scene.hit_material(h.object_index, h.triangle_index))

    out = mirror_candidates(SPEC, w, rays, hits, np.array([True]), caster, material, scene.is_ground)
    assert len(out) == 1 and out.kind[0] == ClutterKind.ROAD_MIRROR and out.source[0] == 1
    # the reflected ray hits the front face at (18, 0, 1); the image point is its mirror (18, 0, -1)
    image = origin[0] + out.range_m[0] * d[0]
    np.testing.assert_allclose(image, [18.0, 0.0, -1.0], atol=1e-6)
    # its power: R(theta)^2 rho cos(theta_t) / L^2 over the threshold, theta = grazing angle of the beam
    cos_road = 2.0 / np.linalg.norm([12.0, 0.0, -2.0])
    cos_face = 12.0 / np.linalg.norm([12.0, 0.0, 2.0])
    rho = material(
        caster.cast(np.array([[12.0, 0, 1e-4]]), np.array([[6.0, 0, 1.0]]) / np.hypot(6, 1), 0.0, 50.0)
    )
    expected = fresnel_reflectance(np.array([cos_road]), 1.328)[0] ** 2 * rho[0] * cos_face
    assert out.intensity[0] == pytest.approx(expected, rel=1e-6)
    # the detected point lies at the image within the range noise
    sim = Simulator(scene, minimal_rig(), 0, SimConfig(weather=w))
    sweep = sim.lidar_sweep(0, 0)
    mirror = sweep.clutter_kind == ClutterKind.ROAD_MIRROR
    assert mirror.sum() > 10 and np.all(sweep.clutter_source[mirror] == 1)
    assert np.all(sweep.world_m[mirror, 2] < 0)  # below the road
    assert np.percentile(sweep.stored_m[mirror, 2] - 0.0, 95) < 0.0


def test_snow_cover_brightens_the_road_and_a_wet_road_darkens_it():
    scene = scene_of(SceneObject(plane_asset(), None, 0))
    intensity = {}
    for name, w in {
        "dry": Weather(),
        "wet": Weather(rain_rate_mmph=0.0, water_film_mm=0.0001),
        "snow": Weather(road_snow_cover=1.0),
    }.items():
        sweep = Simulator(scene, minimal_rig(), 0, SimConfig(weather=w)).lidar_sweep(0, 0)
        intensity[name] = float(np.mean(sweep.intensity)), len(sweep.intensity)
    assert intensity["wet"][0] < 0.7 * intensity["dry"][0] and intensity["wet"][1] < intensity["dry"][1]
    assert intensity["snow"][0] > 2 * intensity["dry"][0]


def test_spray_and_mirror_labels_and_truth_pass_the_layout_validator(tmp_path):
    body = box_asset(lwh=(12.0, 2.5, 3.5), centre=(0.0, 0.0, 1.75), category=25)
    truck = SceneObject(body, RigidMotion(position_m=(18.0, 0.0, 0.0), velocity_body_mps=(22.0, 0, 0)), 7)
    ego = RigidMotion(velocity_body_mps=(22.0, 0.0, 0.0))
    scene = scene_of(SceneObject(plane_asset(half=2000.0), None, 0), truck, ego=ego)
    rig = minimal_rig().with_lidar_columns(0.25)
    w = Weather(rain_rate_mmph=25.0, water_film_mm=2.0)
    sim = Simulator(scene, rig, 0, SimConfig(weather=w))
    frames = [sim.frame(k) for k in range(2)]
    kinds = np.concatenate([f.truth.clutter_kind for f in frames])
    assert (kinds == ClutterKind.ROAD_MIRROR).any()
    path = write_scene(tmp_path / "wet.h5", frames)
    result = validate_h5(path)
    assert result.returncode == 0, result.stdout
    back = read_scene(path)[0].truth
    surface = np.isin(back.clutter_kind, (ClutterKind.SPRAY, ClutterKind.ROAD_MIRROR))
    assert np.all(back.clutter_source_instance[surface] == 7)
    assert np.all(back.clutter_source_instance[~surface] == 0)
