"""sim.radar.scatterers ray fan against hand-listed rays (docs/testing.md, mutation testing).

Every expectation is written out here from the fan's definition: azimuths k * step for |k| <= fov / step
(the ratio 0.3 / 0.1 is 2.9999999999999996 in floats and still gives 3 steps), elevation rows within
+-fov (inclusive, 1e-9 deg tolerance) spaced by half the distance to their two neighbours, closed blind
sectors, tangents as numerical derivatives of the direction, and the range beyond which a row leaves
the range-dependent elevation FoV (the inverse of its linear taper).
"""

import math

import numpy as np

from sim.radar import RadarConfig
from sim.radar.measurement import directions_of
from sim.radar.scatterers import SensorState, fan_of, fan_rays


def _fan(**changes):
    return fan_of(RadarConfig(**changes))


def test_azimuth_steps_count_a_ratio_just_below_an_integer_as_that_integer():
    fan = _fan(azimuth_fov_deg=0.3, fan_azimuth_step_deg=0.1, fan_elevations_deg=(0.0,))
    assert len(fan) == 7
    np.testing.assert_allclose(np.rad2deg(fan.azimuth_rad), np.arange(-3, 4) * 0.1, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(fan.elevation_rad, np.zeros(7))


def test_rows_inside_the_elevation_fov_and_their_midpoint_spacing():
    elevations = (-20.0, -14.0, -2.0, 0.0, 1.0, 14.0, 14.000000002, 30.0)
    fan = _fan(azimuth_fov_deg=1.0, fan_azimuth_step_deg=0.5, fan_elevations_deg=elevations)
    kept = [-14.0, -2.0, 0.0, 1.0, 14.0]
    # half the distance between the two neighbours; an end row takes its one gap
    spacing = [12.0, 7.0, 1.5, 7.0, 13.0]
    az = [-1.0, -0.5, 0.0, 0.5, 1.0]
    assert len(fan) == 25
    # azimuth-major order: ray = azimuth index * rows + row index
    np.testing.assert_allclose(np.rad2deg(fan.azimuth_rad), np.repeat(az, 5), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.rad2deg(fan.elevation_rad), np.tile(kept, 5), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.rad2deg(fan.step_el_rad), np.tile(spacing, 5), rtol=1e-14)
    cos_el = np.cos(np.deg2rad(np.tile(kept, 5)))
    np.testing.assert_allclose(fan.step_az_rad, np.deg2rad(0.5) * cos_el, rtol=1e-14)
    np.testing.assert_allclose(fan.solid_angle_sr, np.deg2rad(0.5) * cos_el * np.deg2rad(np.tile(spacing, 5)))


def test_a_row_a_fraction_of_a_nanodegree_outside_the_fov_is_kept():
    fan = _fan(azimuth_fov_deg=1.0, fan_azimuth_step_deg=0.5, fan_elevations_deg=(0.0, 14.0000000005))
    np.testing.assert_allclose(np.rad2deg(fan.elevation_rad[:2]), [0.0, 14.0000000005], rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.rad2deg(fan.step_el_rad[:2]), [14.0000000005] * 2, rtol=1e-14)


def test_one_row_and_no_row_give_one_boresight_row_a_degree_high():
    one = _fan(azimuth_fov_deg=1.0, fan_azimuth_step_deg=0.5, fan_elevations_deg=(-20.0, 2.5, 30.0))
    np.testing.assert_allclose(np.rad2deg(one.elevation_rad), [2.5] * 5, rtol=1e-15)
    np.testing.assert_allclose(np.rad2deg(one.step_el_rad), [1.0] * 5, rtol=1e-15)
    none = _fan(azimuth_fov_deg=1.0, fan_azimuth_step_deg=0.5, fan_elevations_deg=(-30.0, 20.0))
    np.testing.assert_array_equal(none.elevation_rad, np.zeros(5))
    np.testing.assert_allclose(np.rad2deg(none.step_el_rad), [1.0] * 5, rtol=1e-15)
    np.testing.assert_allclose(none.solid_angle_sr, [np.deg2rad(0.5) * np.deg2rad(1.0)] * 5, rtol=1e-15)


def test_blind_sectors_remove_the_rays_on_their_closed_edges():
    cfg = dict(azimuth_fov_deg=1.0, fan_azimuth_step_deg=0.5, fan_elevations_deg=(0.0,))
    fan = _fan(**cfg, blind_sectors_deg=((0.5, 1.0), (-0.75, -0.25)))
    np.testing.assert_allclose(np.rad2deg(fan.azimuth_rad), [-1.0, 0.0], rtol=0, atol=1e-13)
    assert len(fan.directions) == len(fan.max_range_m) == len(fan.e_az) == 2
    beside = _fan(**cfg, blind_sectors_deg=((math.nextafter(0.5, 1.0), 1.0),))
    np.testing.assert_allclose(np.rad2deg(beside.azimuth_rad), [-1.0, -0.5, 0.0, 0.5], rtol=0, atol=1e-13)


def test_directions_and_tangents_are_the_unit_derivatives_of_the_ray_direction():
    fan = _fan(azimuth_fov_deg=50.0, fan_azimuth_step_deg=10.0, fan_elevations_deg=(-10.0, 0.0, 12.0))
    a, e = fan.azimuth_rad, fan.elevation_rad
    np.testing.assert_allclose(fan.directions, directions_of(a, e), rtol=0, atol=1e-15)
    h = 1e-6
    d_az = (directions_of(a + h, e) - directions_of(a - h, e)) / (2 * h)
    d_el = (directions_of(a, e + h) - directions_of(a, e - h)) / (2 * h)
    np.testing.assert_allclose(fan.e_az, d_az / np.linalg.norm(d_az, axis=1)[:, None], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fan.e_el, d_el, rtol=0, atol=1e-9)


def test_max_range_is_where_the_row_leaves_the_tapered_elevation_fov():
    # default FoV: +-14 deg to 140 m, linear to +-4 deg at 300 m
    rows = (-14.0, -9.0, -4.0000000005, 0.0, 4.0, 6.5, 14.0)
    fan = _fan(azimuth_fov_deg=1.0, fan_azimuth_step_deg=1.0, fan_elevations_deg=rows)
    expect = [140.0, 220.0, 300.0, 300.0, 300.0, 260.0, 140.0]
    np.testing.assert_allclose(fan.max_range_m[:7], expect, rtol=1e-12)
    flat = _fan(
        azimuth_fov_deg=1.0,
        fan_azimuth_step_deg=1.0,
        fan_elevations_deg=(-14.0, 0.0, 14.0),
        elevation_fov_far_deg=14.0,
        elevation_fov_near_range_m=100.0,
        max_range_m=250.0,
    )
    np.testing.assert_array_equal(flat.max_range_m, [250.0] * 9)
    steep = _fan(
        azimuth_fov_deg=1.0,
        fan_azimuth_step_deg=1.0,
        fan_elevations_deg=(0.0, 10.0, 20.0),
        elevation_fov_deg=20.0,
        elevation_fov_far_deg=0.0,
        elevation_fov_near_range_m=50.0,
        max_range_m=150.0,
    )
    np.testing.assert_allclose(steep.max_range_m[:3], [150.0, 100.0, 50.0], rtol=1e-14)


def test_fan_arrays_are_read_only_and_the_fan_is_shared():
    cfg = RadarConfig(azimuth_fov_deg=1.0, fan_azimuth_step_deg=0.5)
    fan = fan_of(cfg)
    assert fan_of(RadarConfig(azimuth_fov_deg=1.0, fan_azimuth_step_deg=0.5)) is fan
    for name in ("directions", "azimuth_rad", "elevation_rad", "solid_angle_sr", "e_az", "e_el"):
        assert not getattr(fan, name).flags.writeable, name
    for name in ("step_az_rad", "step_el_rad", "max_range_m"):
        assert not getattr(fan, name).flags.writeable, name
        assert getattr(fan, name).dtype == np.float64, name


def test_world_rays_start_at_the_sensor_and_turn_with_it():
    fan = _fan(azimuth_fov_deg=20.0, fan_azimuth_step_deg=10.0, fan_elevations_deg=(0.0, 10.0))
    c, s = math.cos(0.4), math.sin(0.4)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = [5.0, -2.0, 1.2]
    state = SensorState(0.0, pose, np.zeros(3), np.eye(4))
    origins, directions, max_range = fan_rays(fan, state)
    np.testing.assert_array_equal(origins, np.tile([5.0, -2.0, 1.2], (10, 1)))
    az = np.repeat(np.deg2rad([-20.0, -10.0, 0.0, 10.0, 20.0]), 2) + 0.4
    el = np.tile(np.deg2rad([0.0, 10.0]), 5)
    np.testing.assert_allclose(directions, directions_of(az, el), rtol=0, atol=1e-15)
    assert max_range is fan.max_range_m
