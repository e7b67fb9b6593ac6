"""The radar's fast paths equal their references exactly: the cached rain grid equals a fresh one (and the
clutter drawn from it the uncached clutter, draw for draw), one occlusion cast for many image paths equals
each path cast alone, and the rig's batched scans equal every radar scanned alone."""

import dataclasses
import functools

import numpy as np
import pytest

from dogflow.frame import RadarOrigin
from sim import assets
from sim.materials import RadarClass, material_index, radar_class_of
from sim.motion import RigidMotion
from sim.radar import MultipathConfig, RadarConfig, detection, rig_scans, scan_radar, scan_time_for
from sim.radar.detection import (
    rain_alarm_cells,
    rain_cells,
    rain_cells_cached,
    rain_clutter,
    rain_false_alarm_probability,
)
from sim.radar.multipath import Legs, Planes, cast_legs, specular_points, specular_points_numpy
from sim.raycast import make_caster
from sim.rig import MountedRadar, Rig, minimal_rig, mount
from sim.scene import SceneObject, barrier_faces
from tests.sim.radar.helpers import (
    GROUND_PLANE,
    RAIN_CONFIG,
    RAIN_V_SENSOR,
    actor,
    box,
    ground,
    oracle,
    rig_rng,
    scene,
)

V_SENSOR = RAIN_V_SENSOR


def _assert_same_alarms(a, b):
    for name in detection.FalseAlarms.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_the_cached_rain_grid_equals_a_fresh_one_and_is_read_only():
    fresh = rain_cells(RAIN_CONFIG, 25.0)
    cached = rain_cells_cached(RAIN_CONFIG, 25.0)
    for name in detection.RainCells.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(cached, name), getattr(fresh, name), err_msg=name)
        if name != "window_ratio_min":
            assert not getattr(cached, name).flags.writeable
    flat_cnr, flat_ref = fresh.cnr.ravel(), fresh.reference_cnr.ravel()
    live = flat_cnr > 1e-3
    assert fresh.window_ratio_min == np.min((1.0 + flat_ref[live]) / (1.0 + flat_cnr[live]))
    # a rain rate has its own grid: the clutter power grows with the rain (the cache is keyed on the rate)
    assert rain_cells_cached(RAIN_CONFIG, 50.0).cnr.max() > cached.cnr.max()
    np.testing.assert_array_equal(cached.live, np.flatnonzero(fresh.cnr.ravel() > 1e-3))


@pytest.mark.parametrize("sampler", detection.RAIN_SAMPLERS)
def test_rain_clutter_from_the_cache_equals_the_uncached_clutter_draw_for_draw(monkeypatch, sampler):
    monkeypatch.setattr(detection, "RAIN_SAMPLER", sampler)
    rate = 50.0
    rain_cells_cached.cache_clear()
    detection.rain_alarm_law_cached.cache_clear()
    cold = rain_clutter(RAIN_CONFIG, rate, V_SENSOR, np.random.default_rng(7))
    warm = rain_clutter(RAIN_CONFIG, rate, V_SENSOR, np.random.default_rng(7))
    monkeypatch.setattr(detection, "rain_cells_cached", rain_cells)  # every scan builds its grid afresh
    monkeypatch.setattr(  # and its alarm law
        detection,
        "rain_alarm_law_cached",
        lambda config, rate, k: detection.rain_alarm_law(config, rain_cells(config, rate), k),
    )
    uncached = rain_clutter(RAIN_CONFIG, rate, V_SENSOR, np.random.default_rng(7))
    assert len(uncached) > 0  # enough alarms to compare
    _assert_same_alarms(cold, uncached)
    _assert_same_alarms(warm, uncached)
    # the drops' Doppler is per scan (the sensor's motion), not cached: another velocity, another Doppler
    slower = rain_clutter(RAIN_CONFIG, rate, 0.5 * V_SENSOR, np.random.default_rng(7))
    assert not np.array_equal(slower.radial_velocity_mps, uncached.radial_velocity_mps)


@pytest.mark.parametrize("rate", [2.0, 10.0, 100.0])
def test_rain_alarms_from_the_bounded_cells_equal_the_law_evaluated_on_every_cell(rate):
    # the default radar's full grid (~1e6 live cells), textured and untextured
    config = RadarConfig()
    grid = rain_cells_cached(config, rate)
    rng = np.random.default_rng(3)
    m = len(grid.live)
    alarms = []
    for texture in (rng.gamma(4.0, 0.25, m), 1.0):
        u = rng.random(m)
        c = grid.live_cnr * texture
        law = rain_false_alarm_probability(config, c, grid.live_reference)
        everywhere = u < law - config.false_alarm_probability
        rows, c_alarm = rain_alarm_cells(config, grid, texture, u)
        np.testing.assert_array_equal(rows, np.flatnonzero(everywhere))
        np.testing.assert_array_equal(c_alarm, c[everywhere])
        alarms.append(len(rows))
    assert alarms[0] > 0 or rate < 10.0  # textured rain bright enough to alarm


def test_one_cast_for_many_image_paths_equals_each_path_cast_alone():
    # a panel at x = 10 between y = -1 and 1 (0-2 m high) blocks the paths that cross it; a car drives by
    panel = SceneObject(assets.wall((10.0, -1.0), (10.0, 1.0), 2.0, 0.1))
    car = actor(box((4.0, 1.8, 1.4), centre=(0.0, 0.0, 0.7)), 1, (20.0, -6.0, 0.0), (10.0, 0.0, 0.0))
    caster = make_caster(scene(SceneObject(ground()), panel, car), "embree")
    sensor = np.array([0.0, 0.0, 0.5])
    q = np.array([[15.0, 3.0, 0.5], [15.0, 3.0, 0.5]])
    a = Legs(0.0, sensor, q, np.array([[30.0, 0.0, 0.5], [25.0, 1.0, 0.5]]))  # beside the panel
    # legs from a sensor behind the panel: the first leg crosses it
    b = Legs(0.0, np.array([5.0, 0.0, 0.5]), np.array([[20.0, 0.0, 0.5]]), np.array([[25.0, 3.0, 0.5]]))
    # at t = 1 s the car (x 28-32 m, y -6.9 to -5.1) stands across the leg q -> t along x = 30; at t = 0
    # (x 18-22 m) it does not
    legs_q, legs_t = np.array([[30.0, -4.0, 0.7]]), np.array([[30.0, -9.0, 0.7]])
    c0, c1 = Legs(0.0, sensor, legs_q, legs_t), Legs(1.0, sensor, legs_q, legs_t)
    batched = cast_legs(caster, [a, b, c0, c1])
    alone = [cast_legs(caster, [p])[0] for p in (a, b, c0, c1)]
    for together, single in zip(batched, alone, strict=True):
        np.testing.assert_array_equal(together, single)
    # the test's own geometry: a is clear, b crosses the panel, the car blocks c at 1 s only
    assert batched[0].tolist() == [True, True]
    assert batched[1].tolist() == [False]
    assert batched[2].tolist() == [True] and batched[3].tolist() == [False]
    assert cast_legs(None, [b])[0].tolist() == [True]  # no caster: no occlusion test


@pytest.fixture(scope="module")
def walled_road():
    """Cars between two walls and the road, every multipath mechanism always on, noise and false alarms."""
    faces = barrier_faces("wall", (-200.0, 6.0), (200.0, 6.0), 0.0, 3.0, 0.15, 0.15)
    faces += barrier_faces("wall", (-200.0, -6.0), (200.0, -6.0), 0.0, 3.0, 0.15, 0.15)
    objects = [
        SceneObject(ground()),
        SceneObject(assets.wall((-200.0, 6.0), (200.0, 6.0), 3.0, 0.3)),
        SceneObject(assets.wall((-200.0, -6.0), (200.0, -6.0), 3.0, 0.3)),
    ]
    objects += [
        actor(box((4.0, 1.8, 1.4), centre=(0.0, 0.0, 0.7)), i + 1, (x, y, 0.0), (v, 0.0, 0.0), yaw_rate=0.1)
        for i, (x, y, v) in enumerate([(18.0, 2.0, 8.0), (-15.0, -2.5, 12.0), (35.0, -2.0, -5.0)])
    ]
    sc = scene(
        *objects, ego=RigidMotion((0.0, 0.0, 0.0), 0.0, (10.0, 0.0, 0.0)), reflectors=(GROUND_PLANE, *faces)
    )
    mp = dataclasses.replace(
        MultipathConfig(), wall_probability=1.0, ground_probability=1.0, interference_probability=0.5
    )
    return sc, make_caster(sc, "embree"), oracle(multipath=mp, noise_scale=1.0, false_alarms=True)


def test_the_rigs_batched_scans_equal_each_radar_scanned_alone(walled_road):
    sc, caster, config = walled_road
    radars = (
        MountedRadar("RADAR_FRONT", mount(0.5, 0.0, 0.6), phase_s=0.01),
        MountedRadar("RADAR_BACK", mount(-0.5, 0.0, 0.6, yaw_deg=180.0), phase_s=0.03),
        MountedRadar("RADAR_LEFT", mount(0.0, 0.9, 0.6, yaw_deg=90.0)),
    )
    rig = Rig("three", minimal_rig().lidars, radars)
    rng_for = rig_rng(5)
    batched = rig_scans(sc, caster, rig, 0.1, config, rng_for)
    origins = np.concatenate([s.origin for s in batched])
    for mechanism in (RadarOrigin.GHOST_WALL, RadarOrigin.GHOST_GROUND, RadarOrigin.INTERFERENCE):
        assert (origins == mechanism).any(), mechanism  # the batched occlusion casts are exercised
    for i, (radar, together) in enumerate(zip(radars, batched, strict=True)):
        alone = scan_radar(
            sc, caster, radar, scan_time_for(radar, 0.1), config, functools.partial(rng_for, i)
        )
        for field in dataclasses.fields(together):
            np.testing.assert_array_equal(
                getattr(together, field.name), getattr(alone, field.name), field.name
            )


def test_radar_class_of_reads_the_material_table():
    names = ["asphalt", "concrete", "galvanised_steel", "car_paint", "clothing", "bike_frame"]
    material = np.array([material_index(n) for n in names] + [-1], dtype=np.int16)
    expected = [RadarClass.ROAD, RadarClass.CONCRETE, RadarClass.METAL_FLAT, RadarClass.VEHICLE]
    expected += [RadarClass.PEDESTRIAN, RadarClass.CYCLIST, RadarClass.NONE]
    out = radar_class_of(material)
    assert out.dtype == np.uint8
    assert out.tolist() == [int(c) for c in expected]


def test_compiled_specular_points_equal_the_numpy_reference_bit_for_bit():
    # the ground, vertical faces one- and two-sided, bounded and not, tilted (a jersey barrier's faces);
    # sensors and targets on both sides, specular points inside and beyond the faces' extents
    rng = np.random.default_rng(4)
    p = 12
    vertical = np.column_stack([rng.normal(size=(p, 2)), 0.3 * rng.normal(size=p)])
    normal = np.where((np.arange(p) == 0)[:, None], [0.0, 0.0, 1.0], vertical)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    start = rng.uniform(-30.0, 30.0, (p, 2))
    end = start + rng.uniform(-40.0, 40.0, (p, 2))
    point = np.column_stack([start, np.zeros(p)])
    planes = Planes(
        point=point,
        normal=normal,
        is_ground=np.arange(p) == 0,
        bounded=np.arange(p) % 3 != 0,
        start=start,
        end=end,
        height_m=np.where(np.arange(p) == 0, np.inf, rng.uniform(0.5, 3.0, p)),
        bottom_m=rng.uniform(-0.5, 0.5, p),
        one_sided=np.arange(p) % 2 == 1,
        loss_db=np.full(p, 3.0),
        probability=np.full(p, 0.5),
    )
    for sensor in (np.array([0.3, -1.0, 1.2]), np.array([-12.0, 20.0, 0.4])):
        plane = rng.integers(0, p, 20000)
        target = rng.uniform(-50.0, 50.0, (20000, 3)) * [1.0, 1.0, 0.05] + [0.0, 0.0, 1.0]
        compiled = specular_points(planes, plane, sensor, target)
        reference = specular_points_numpy(planes, plane, sensor, target)
        assert 0.05 < reference.ok.mean() < 0.95  # paths both found and refused
        for got, want in zip(compiled, reference, strict=True):
            np.testing.assert_array_equal(got, want)


def test_the_casters_kept_swept_spheres_equal_fresh_ones_and_cast_the_same_hits():
    # the radars' fan and occlusion casts of a frame share their time span: the caster keeps its swept
    # spheres; a cast through the kept spheres hits exactly what a fresh caster's cast hits
    car = actor(box((4.0, 1.8, 1.4), centre=(0.0, 0.0, 0.7)), 1, (20.0, 0.0, 0.0), (10.0, 0.0, 0.0), 0.0, 0.3)
    world = scene(SceneObject(ground()), car)
    warm = make_caster(world, "embree")
    rng = np.random.default_rng(2)
    d = np.column_stack([np.ones(500), rng.uniform(-0.2, 0.2, 500), rng.uniform(-0.1, 0.0, 500)])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o, t = np.tile([0.0, 0.0, 1.0], (500, 1)), np.where(np.arange(500) < 250, 0.1, 0.15)
    first = warm.cast(o, d, t, 80.0)
    again = warm.cast(o, d, t, 80.0)  # its spheres from the first cast
    fresh = make_caster(world, "embree").cast(o, d, t, 80.0)
    assert np.isin(1, first.object_index)  # some rays hit the car
    for name in ("distance_m", "object_index", "triangle_index", "normal", "cos_incidence"):
        np.testing.assert_array_equal(getattr(again, name), getattr(fresh, name), err_msg=name)
        np.testing.assert_array_equal(getattr(first, name), getattr(fresh, name), err_msg=name)
    kept = warm._sweep([0], 0.1, 0.15)
    for a, b in zip(kept, make_caster(world, "embree")._sweep([0], 0.1, 0.15), strict=True):
        np.testing.assert_array_equal(a, b)
        assert not a.flags.writeable
