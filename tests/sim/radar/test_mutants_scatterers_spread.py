"""sim.radar.scatterers range spread of hand-placed patches (docs/testing.md, mutation testing).

Each patch is written here: a ray of the fan, its range R, the incidence theta and the tilt of the surface
normal between the ray's azimuth and elevation tangents. The expectation follows the module docstring's
law from the test's own geometry: the patch spans dR = R tan(theta) (|cos phi| d_az + |sin phi| d_el) in
range, so it splits into k = ceil(dR / range cell) pieces (at most the configured count, over at most
`range_spread_max_m`, each keeping SNR / k above the prune level); piece j sits where the line through
p + R f_j D parallel to the ray meets the patch's plane, f_j = (j + 1/2) / k - 1/2, D the patch diagonal
towards growing range; it moves with its object's rigid-body velocity v_c + w e_z x (q - c), and its range
rate is (v(q) - v_s) . (q - s) / |q - s|.
"""

import math
from dataclasses import replace

import numpy as np

from dogflow.frame import RadarOrigin
from sim.radar import RadarConfig
from sim.radar.scatterers import (
    Kinematics,
    Scatterers,
    SensorState,
    SurfaceReturns,
    direct_scatterers,
    empty_scatterers,
    fan_of,
)

CFG = RadarConfig(
    azimuth_fov_deg=10.0,
    fan_azimuth_step_deg=1.0,
    fan_elevations_deg=(-2.0, -1.0, 0.0, 1.0, 2.0),
    prune_snr_db=3.0,
)
PRUNE = 10**0.3
YAW = 0.2
SENSOR = np.array([2.0, -1.0, 1.0])
V_SENSOR = np.array([12.0, 0.5, 0.0])
KIN = Kinematics(
    centre_m=np.array([[0.0, 0.0, 0.0], [25.0, 3.0, 0.0]]),
    velocity_mps=np.array([[0.0, 0.0, 0.0], [4.0, -1.5, 0.0]]),
    angular_velocity_radps=np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -0.6]]),
)


def _rz(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _state() -> SensorState:
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = _rz(YAW), SENSOR
    return SensorState(0.0, pose, V_SENSOR, np.eye(4))


def _ray_frame(ray):
    """World direction u, azimuth and elevation tangents and their ray spacings d_az, d_el of a ray."""
    az, el = math.radians(-10.0 + ray // 5), math.radians(-2.0 + ray % 5)
    u = _rz(YAW) @ [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    e_az = _rz(YAW) @ [-math.sin(az), math.cos(az), 0.0]
    e_el = np.cross(u, e_az)  # completes the right-handed triad: up the elevation
    return u, e_az, e_el, math.radians(1.0) * math.cos(el), math.radians(1.0)


def _returns(patches) -> SurfaceReturns:
    """patches: (ray, range m, incidence rad, normal tilt phi rad, object, snr)."""
    rows = []
    for ray, r, theta, phi, obj, snr in patches:
        u, e_az, e_el, _, _ = _ray_frame(ray)
        normal = -math.cos(theta) * u + math.sin(theta) * (math.cos(phi) * e_az + math.sin(phi) * e_el)
        p = SENSOR + r * u
        v = _rigid_velocity(obj, p[None])[0]
        rows.append((ray, r, p, v, normal, math.cos(theta), obj, snr, (v - V_SENSOR) @ u))
    col = list(zip(*rows, strict=True))
    n = len(rows)
    return SurfaceReturns(
        ray=np.array(col[0], np.int32),
        range_m=np.array(col[1]),
        position_m=np.array(col[2]),
        velocity_mps=np.array(col[3]),
        normal=np.array(col[4]),
        cos_incidence=np.array(col[5]),
        radar_class=np.ones(n, np.uint8),
        material=np.full(n, 4, np.int16),
        object_index=np.array(col[6], np.int32),
        instance_id=np.array(col[6], np.int32),
        rcs_m2=np.ones(n),
        snr=np.array(col[7], dtype=np.float64),
        radial_velocity_mps=np.array(col[8]),
    )


def _rigid_velocity(obj, q):
    w, c = KIN.angular_velocity_radps[obj, 2], KIN.centre_m[obj]
    return KIN.velocity_mps[obj] + np.column_stack([-w * (q[:, 1] - c[1]), w * (q[:, 0] - c[0]), 0 * q[:, 0]])


def _pieces(cfg, patch):
    """Expected sub-scatterers of one patch: positions (k, 3), range rates (k,), k."""
    ray, r, theta, phi, obj, snr = patch
    u, e_az, e_el, d_az, d_el = _ray_frame(ray)
    normal = -math.cos(theta) * u + math.sin(theta) * (math.cos(phi) * e_az + math.sin(phi) * e_el)
    spread = r * math.tan(theta) * (abs(math.cos(phi)) * d_az + abs(math.sin(phi)) * d_el)
    scale = min(1.0, cfg.range_spread_max_m / spread) if spread > 0 else 1.0
    k = math.ceil(spread * scale / cfg.range_resolution_m)
    k = max(1, min(k, cfg.range_spread_max_subscatterers, math.floor(snr / PRUNE)))
    diagonal = np.sign(math.cos(phi)) * d_az * e_az + np.sign(math.sin(phi)) * d_el * e_el
    p = SENSOR + r * u
    f = ((np.arange(k) + 0.5) / k - 0.5) * scale
    beside = p + r * f[:, None] * diagonal
    t = -((beside - p) @ normal) / (u @ normal)  # along the ray back onto the patch's plane
    q = beside + t[:, None] * u
    d = q - SENSOR
    v_r = np.sum((_rigid_velocity(obj, q) - V_SENSOR) * d, axis=1) / np.linalg.norm(d, axis=1)
    return q, v_r, k, spread * scale


PATCHES = [
    (22, 20.0, 0.0, 0.3, 1, 1000.0),  # head-on: one piece
    (7, 20.0, math.atan(1.153), math.radians(30.0), 1, 1000.0),  # 2.5 cells: 3 pieces
    (31, 20.0, math.atan(2.2), math.radians(-120.0), 0, 1000.0),  # 5.3 cells, capped at 4 pieces
    (40, 18.0, math.atan(1.9), math.radians(100.0), 1, 2.4 * PRUNE),  # 4.2 cells, SNR for 2 pieces only
    (12, 15.0, math.radians(10.0), math.radians(200.0), 0, 1000.0),  # 0.2 cells: one piece
]


def test_pieces_cover_the_patch_range_and_move_with_their_body():
    ret = _returns(PATCHES)
    got = direct_scatterers(CFG, fan_of(CFG), _state(), ret, KIN)
    expect = [_pieces(CFG, patch) for patch in PATCHES]
    assert [k for _, _, k, _ in expect] == [1, 3, 4, 2, 1]
    cells = [span / CFG.range_resolution_m for _, _, _, span in expect]
    assert all(abs(c - round(c)) > 0.1 for c in cells[1:]), cells  # no count on a cell edge
    # unsplit patches first, as they are, then the pieces of each split patch in order
    np.testing.assert_array_equal(got.parent, [0, 4, 1, 1, 1, 2, 2, 2, 2, 3, 3])
    assert got.parent.dtype == np.int64 and len(got) == 11
    np.testing.assert_array_equal(got.origin, np.full(11, RadarOrigin.DIRECT, np.uint8))
    np.testing.assert_array_equal(got.position_m[:2], ret.position_m[[0, 4]])
    np.testing.assert_array_equal(got.radial_velocity_mps[:2], ret.radial_velocity_mps[[0, 4]])
    np.testing.assert_allclose(
        got.position_m[2:], np.concatenate([e[0] for e in expect[1:4]]), rtol=0, atol=1e-12
    )
    v_r = np.concatenate([e[1] for e in expect[1:4]])
    np.testing.assert_allclose(got.radial_velocity_mps[2:], v_r, rtol=0, atol=1e-12)
    snr = [1000.0, 1000.0, *[1000.0 / 3] * 3, *[250.0] * 4, *[1.2 * PRUNE] * 2]
    np.testing.assert_allclose(got.snr, snr, rtol=1e-15)


def test_pieces_lie_on_the_patch_plane_at_evenly_spaced_ranges():
    """The same pieces seen as ranges: k cells of dR / k about R, first order in the ray spacing."""
    patch = PATCHES[1]
    got = direct_scatterers(CFG, fan_of(CFG), _state(), _returns([patch]), KIN)
    _, _, k, span = _pieces(CFG, patch)
    ranges = np.linalg.norm(got.position_m - SENSOR, axis=1)
    np.testing.assert_allclose(ranges, 20.0 + span * ((np.arange(k) + 0.5) / k - 0.5), rtol=0, atol=2e-3)
    normal = _returns([patch]).normal[0]
    np.testing.assert_allclose((got.position_m - _returns([patch]).position_m) @ normal, 0.0, atol=1e-12)


def test_a_patch_longer_than_the_spread_limit_spreads_over_the_limit_only():
    cfg = replace(CFG, range_spread_max_m=0.5, range_spread_max_subscatterers=64)
    patch = (17, 30.0, math.atan(4.0), math.radians(15.0), 1, 1000.0)  # 2.4 m of range
    got = direct_scatterers(cfg, fan_of(cfg), _state(), _returns([patch]), KIN)
    q, v_r, k, span = _pieces(cfg, patch)
    assert k == 3 and math.isclose(span, 0.5)
    np.testing.assert_allclose(got.position_m, q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.radial_velocity_mps, v_r, rtol=0, atol=1e-12)
    ranges = np.linalg.norm(got.position_m - SENSOR, axis=1)
    assert (
        0.5 * 2 / 3 - 1e-3 < ranges[-1] - ranges[0] < 0.5 * 2 / 3 + 1e-3
    )  # end pieces 2/3 of the 0.5 m apart


def test_patches_too_small_to_split_pass_through_unchanged():
    ret = _returns([PATCHES[0], PATCHES[4]])
    got = direct_scatterers(CFG, fan_of(CFG), _state(), ret, KIN)
    for name in ("position_m", "radial_velocity_mps", "snr"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ret, name))
    np.testing.assert_array_equal(got.parent, [0, 1])
    assert got.parent.dtype == np.int64
    np.testing.assert_array_equal(got.origin, [RadarOrigin.DIRECT] * 2)
    assert got.origin.dtype == np.uint8


def test_no_patch_gives_no_scatterer_and_parts_concatenate_in_order():
    ret = _returns([PATCHES[0]]).subset(np.zeros(0, int))
    assert len(ret) == 0
    empty = direct_scatterers(CFG, fan_of(CFG), _state(), ret, KIN)
    assert len(empty) == 0 and empty.position_m.shape == (0, 3)
    assert empty.origin.dtype == np.uint8 and empty.parent.dtype == np.int64
    for part in (empty_scatterers(), empty):
        assert [getattr(part, n).shape for n in ("radial_velocity_mps", "snr", "origin", "parent")] == [
            (0,)
        ] * 4
    one = direct_scatterers(CFG, fan_of(CFG), _state(), _returns(PATCHES[:2]), KIN)
    both = Scatterers.concat([one, empty_scatterers(), one.subset(np.array([3, 1]))])
    assert len(both) == len(one) + 2
    np.testing.assert_array_equal(both.parent, np.r_[one.parent, one.parent[[3, 1]]])
    np.testing.assert_array_equal(both.position_m, np.r_[one.position_m, one.position_m[[3, 1]]])
    assert Scatterers.concat([one]) is one


def test_only_as_many_pieces_as_keep_each_above_the_prune_level():
    # all three patches span 4.2 cells; SNR just above 3 and just below 3 prune levels, and below one
    patches = [(40, 18.0, math.atan(1.9), math.radians(100.0), 1, s * PRUNE) for s in (3.01, 2.99, 0.9)]
    got = direct_scatterers(CFG, fan_of(CFG), _state(), _returns(patches), KIN)
    assert [_pieces(CFG, patch)[2] for patch in patches] == [3, 2, 1]
    np.testing.assert_array_equal(got.parent, [2, 0, 0, 0, 1, 1])
    np.testing.assert_allclose(
        got.snr, [0.9 * PRUNE, *[3.01 / 3 * PRUNE] * 3, *[2.99 / 2 * PRUNE] * 2], rtol=1e-15
    )
    expect = np.concatenate([_pieces(CFG, patch)[0] for patch in patches[:2]])
    np.testing.assert_allclose(got.position_m[1:], expect, rtol=0, atol=1e-12)
    assert got.origin.dtype == np.uint8 and got.parent.dtype == np.int64
    np.testing.assert_array_equal(got.origin, [RadarOrigin.DIRECT] * 6)


def test_a_patch_shorter_than_a_metre_still_spreads_over_the_limit_only():
    cfg = replace(CFG, range_spread_max_m=0.3)
    patch = PATCHES[1]  # 0.55 m of range
    q, v_r, k, span = _pieces(cfg, patch)
    assert k == 2 and math.isclose(span, 0.3)
    got = direct_scatterers(cfg, fan_of(cfg), _state(), _returns([patch]), KIN)
    np.testing.assert_allclose(got.position_m, q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.radial_velocity_mps, v_r, rtol=0, atol=1e-12)
