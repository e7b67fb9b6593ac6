"""sim.radar.scatterers surface patches from hand-placed ray hits (docs/testing.md, mutation testing).

The hits are written here ray by ray (a miss, the ego's own body, a car at exactly the minimum range and one
ulp nearer, road, a pedestrian, a faint far patch), so every expectation follows from the test's own
geometry: the hit point s + R u, its rigid-body velocity v_c + w e_z x (p - c), the range rate
(v - v_s) . u, the patch RCS A gamma cos(theta) with A = R^2 dOmega, and the radar equation
SNR = C sigma G(az, el) H(R) / R^4 10^(-gamma_rain 2 R / 10^4) with the pattern, high-pass and rain laws
of the configuration's documentation.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

import sim.radar.scatterers as scatterers
from sim.materials import RadarClass, material_index
from sim.motion import RigidMotion
from sim.radar import RadarConfig
from sim.radar.config import ScatteringModel
from sim.radar.scatterers import Kinematics, SensorState, fan_of, scene_tables, surface_returns
from sim.raycast.base import RayHits
from sim.scene import Scene, SceneObject
from sim.weather.radar import radar_specific_attenuation_db_per_km
from tests.sim.scenes import box_asset, plane_asset

# no glint, Lambert cos(theta) for vehicles and road, incidence-independent pedestrians
CFG = RadarConfig(
    azimuth_fov_deg=20.0,
    fan_azimuth_step_deg=10.0,
    fan_elevations_deg=(-5.0, 0.0, 5.0),
    vehicle=ScatteringModel(gamma_db=0.0),
    road=ScatteringModel(gamma_db=-20.0),
    pedestrian=ScatteringModel(gamma_db=-5.0, cos_exponent=0.0),
)
GAMMA = {RadarClass.VEHICLE: 1.0, RadarClass.ROAD: 0.01, RadarClass.PEDESTRIAN: 10**-0.5}
EXPONENT = {RadarClass.VEHICLE: 1.0, RadarClass.ROAD: 1.0, RadarClass.PEDESTRIAN: 0.0}
STEP = math.radians(10.0)  # azimuth step; rows every 5 deg
ROW = math.radians(5.0)


def _scene() -> Scene:
    still = RigidMotion()
    return Scene(
        (
            SceneObject(plane_asset()),  # 0: road
            SceneObject(box_asset(), still, 0, ego_body=True),  # 1: the ego's own cab
            SceneObject(box_asset(), RigidMotion((20.0, 2.0, 0.0)), 7),  # 2: car
            SceneObject(box_asset(material="clothing"), RigidMotion((10.0, -3.0, 0.0)), 9),  # 3: pedestrian
        ),
        still,
    )


KIN = Kinematics(
    centre_m=np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [20.0, 2.0, 0.0], [10.0, -3.0, 0.0]]),
    velocity_mps=np.array([[0.0, 0.0, 0.0], [9.0, 0.0, 0.0], [5.0, 1.0, 0.0], [0.0, 1.2, 0.0]]),
    angular_velocity_radps=np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.0, 0.0, 0.5], [0.0, 0.0, 0.0]]),
)


def _state() -> SensorState:
    c, s = math.cos(0.1), math.sin(0.1)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = [1.0, 0.5, 0.8]
    return SensorState(0.25, pose, np.array([10.0, 0.3, 0.0]), np.eye(4))


# ray = azimuth index * 3 + row index; azimuths -20, -10, 0, 10, 20 deg, rows -5, 0, 5 deg
#        ray: (object, triangle, range m, cos incidence)
HITS = {
    1: (1, 0, 2.0, 0.9),  # the ego's own cab: occludes, no patch
    2: (2, 3, 0.5, 0.8),  # car at exactly the minimum range: kept
    3: (2, 3, math.nextafter(0.5, 0.0), 0.8),  # one ulp nearer: dropped
    4: (2, 5, 20.0, 0.9),
    5: (0, 1, 15.0, 0.2),  # road
    6: (3, 2, 12.0, 0.7),  # pedestrian
    7: (2, 7, 25.0, 0.05),
    8: (0, 0, 290.0, 0.01),  # faint far road: below the 0 dB prune level
}
KEPT = [2, 4, 5, 6, 7]


def _hits(table=HITS, n=15) -> RayHits:
    distance, obj, tri = np.full(n, np.inf), np.full(n, -1, np.int32), np.full(n, -1, np.int32)
    normal, cos = np.zeros((n, 3)), np.zeros(n)
    for ray, (o, t, r, c) in table.items():
        distance[ray], obj[ray], tri[ray], cos[ray] = r, o, t, c
        normal[ray] = [c, -math.sqrt(1 - c * c), 0.0]  # a distinct unit normal per ray
    return RayHits(distance, obj, tri, normal, cos)


def _expected_snr(cfg: RadarConfig, rcs, r, az, el, rain_mmph):
    loss_db = cfg.azimuth_loss_at_edge_db * (az / math.radians(cfg.azimuth_fov_deg)) ** 2
    loss_db = loss_db + cfg.elevation_loss_at_edge_db * (el / math.radians(cfg.elevation_fov_deg)) ** 2
    assert cfg.if_highpass_order == 2  # second-order high-pass: |H|^2 = x^4 / (1 + x^4)
    x4 = (r / cfg.if_highpass_corner_m) ** 4
    rain_db = radar_specific_attenuation_db_per_km(rain_mmph) * 2.0 * r / 1000.0
    return cfg.snr_per_m2_at_1m * rcs * 10 ** (-loss_db / 10) * x4 / (1 + x4) / r**4 * 10 ** (-rain_db / 10)


@pytest.mark.parametrize("rain_mmph", [0.0, 25.0])
def test_patches_of_hand_placed_hits(rain_mmph):
    scene, state = _scene(), _state()
    fan = fan_of(CFG)
    ret = surface_returns(scene, CFG, fan, state, _hits(), KIN, rain_mmph)
    np.testing.assert_array_equal(ret.ray, KEPT)
    assert ret.ray.dtype == np.int32 and len(ret) == len(KEPT)
    obj = np.array([HITS[k][0] for k in KEPT])
    r = np.array([HITS[k][2] for k in KEPT])
    cos = np.array([HITS[k][3] for k in KEPT])
    az = np.deg2rad([-20.0 + 10.0 * (k // 3) for k in KEPT])
    el = np.deg2rad([-5.0 + 5.0 * (k % 3) for k in KEPT])
    # world direction: the sensor is yawed by 0.1 rad
    u = np.column_stack([np.cos(el) * np.cos(az + 0.1), np.cos(el) * np.sin(az + 0.1), np.sin(el)])
    p = np.array([1.0, 0.5, 0.8]) + r[:, None] * u
    np.testing.assert_array_equal(ret.range_m, r)
    np.testing.assert_allclose(ret.position_m, p, rtol=0, atol=1e-12)
    w, c = KIN.angular_velocity_radps[obj, 2], KIN.centre_m[obj]
    v = KIN.velocity_mps[obj] + np.column_stack([-w * (p[:, 1] - c[:, 1]), w * (p[:, 0] - c[:, 0]), 0 * w])
    np.testing.assert_allclose(ret.velocity_mps, v, rtol=0, atol=1e-12)
    v_r = np.sum((v - [10.0, 0.3, 0.0]) * u, axis=1)
    np.testing.assert_allclose(ret.radial_velocity_mps, v_r, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ret.normal, _hits().normal[KEPT])
    np.testing.assert_array_equal(ret.cos_incidence, cos)
    np.testing.assert_array_equal(ret.object_index, obj)
    np.testing.assert_array_equal(ret.instance_id, [7, 7, 0, 9, 7])
    car, road, walker = (material_index(m) for m in ("car_paint", "asphalt", "clothing"))
    np.testing.assert_array_equal(ret.material, [car, car, road, walker, car])
    classes = [
        RadarClass.VEHICLE,
        RadarClass.VEHICLE,
        RadarClass.ROAD,
        RadarClass.PEDESTRIAN,
        RadarClass.VEHICLE,
    ]
    np.testing.assert_array_equal(ret.radar_class, classes)
    area = r * r * STEP * np.cos(el) * ROW  # R^2 dOmega
    rcs = np.array([GAMMA[k] * c ** EXPONENT[k] for k, c in zip(classes, cos, strict=True)]) * area
    np.testing.assert_allclose(ret.rcs_m2, rcs, rtol=1e-12)
    np.testing.assert_allclose(ret.snr, _expected_snr(CFG, rcs, r, az, el, rain_mmph), rtol=1e-12)


def test_the_faint_patch_is_below_the_prune_level_and_the_rest_above():
    """The KEPT list's premise, from the hand-written radar equation (ray 8: 290 m of grazing road)."""
    r, cos = np.array([HITS[8][2], HITS[7][2]]), np.array([HITS[8][3], HITS[7][3]])
    el = np.deg2rad([5.0, 0.0])
    rcs = np.array([0.01, 1.0]) * cos * r * r * STEP * np.cos(el) * ROW
    snr = _expected_snr(CFG, rcs, r, np.deg2rad([0.0, 0.0]), el, 0.0)
    assert snr[0] < 1.0 < snr[1]


def test_without_an_own_body_every_hit_beyond_the_minimum_range_is_a_patch():
    still = RigidMotion()
    scene = Scene(
        (SceneObject(plane_asset()), SceneObject(box_asset(), RigidMotion((20.0, 2.0, 0.0)), 7)), still
    )
    table = {ray: (min(o, 1), t, r, c) for ray, (o, t, r, c) in HITS.items() if o < 2} | {
        4: (1, 5, 20.0, 0.9)
    }
    kin = Kinematics(KIN.centre_m[[0, 2]], KIN.velocity_mps[[0, 2]], KIN.angular_velocity_radps[[0, 2]])
    ret = surface_returns(scene, CFG, fan_of(CFG), _state(), _hits(table), kin, 0.0)
    # ray 1 now hits the car (not an own body) at 2 m
    np.testing.assert_array_equal(ret.ray, [1, 4, 5])
    np.testing.assert_array_equal(ret.instance_id, [7, 7, 0])


def _prune_case(monkeypatch, prune_db, snr):
    """Patches whose mean SNR is set by hand (the radar equation is checked above)."""
    monkeypatch.setattr(scatterers, "mean_snr", lambda *args, **kwargs: np.asarray(snr, dtype=np.float64))
    cfg = replace(CFG, prune_snr_db=prune_db)
    table = {4 + i: (2, 5, 20.0 + i, 0.9) for i in range(len(snr))}
    return surface_returns(_scene(), cfg, fan_of(cfg), _state(), _hits(table), KIN, 0.0)


@pytest.mark.parametrize("prune_db", [3.0, -7.5])
def test_a_patch_exactly_at_the_prune_level_is_kept_and_one_ulp_below_dropped(monkeypatch, prune_db):
    level = 10.0 ** (prune_db / 10.0)
    snr = [level, math.nextafter(level, 0.0), 1.5 * level, level / 1.5]
    ret = _prune_case(monkeypatch, prune_db, snr)
    np.testing.assert_array_equal(ret.ray, [4, 6])
    np.testing.assert_array_equal(ret.snr, [level, 1.5 * level])
    np.testing.assert_array_equal(ret.range_m, [20.0, 22.0])


def test_scene_tables_are_the_objects_instance_ids_and_categories_read_only():
    scene = _scene()
    ids, cats = scene_tables(scene)
    np.testing.assert_array_equal(ids, [0, 0, 7, 9])
    np.testing.assert_array_equal(cats, [0, 0, 19, 19])  # the own body reports category 0
    assert ids.dtype == np.int32 and cats.dtype == np.uint8
    assert not ids.flags.writeable and not cats.flags.writeable
    assert scene_tables(scene)[0] is ids
