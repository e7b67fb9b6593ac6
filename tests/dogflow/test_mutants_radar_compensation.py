"""dogflow.stages.radar stage 1 on hand-computed detections (docs/testing.md, mutation testing).

Two radars: radar 0 looks forward from (1, 0, 0.5), radar 1 is yawed +90° (its x axis is ego y) at
(2, 1, 0.5). The ego moves with a constant body twist v = (10, 0, 0) m/s, ω = (0, 0, 0.5) rad/s over
Δt = 0.1 s, so a radar at r moves with v + ω × r = (10 - 0.5 r_y, 0.5 r_x, 0). Every expected value below
is worked out by hand from that geometry.
"""

import numpy as np
import pytest
from scipy.linalg import expm

from dogflow.config import Compensation, RadarConfig
from dogflow.errors import InputError
from dogflow.stages.radar import compensate_doppler, compensated_vrel_vector

V_EGO, W_EGO, DT = np.array([10.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.5]), 0.1


def _hat(v, w):
    m = np.zeros((4, 4))
    m[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    m[:3, 3] = v
    return m


def _ego_motion(v, w, dt):
    """inv(pose_next) @ pose_current of a constant body twist: pose_next = exp(dt [ω, v]^)."""
    return np.linalg.inv(expm(_hat(v, w) * dt))


def _mounts():
    tfs = np.stack([np.eye(4), np.eye(4)])
    tfs[1, :3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    tfs[0, :3, 3] = [1.0, 0.0, 0.5]
    tfs[1, :3, 3] = [2.0, 1.0, 0.5]
    return tfs


# row 0: radar 0, p - r = (4, 3, 0), u = (0.8, 0.6, 0) in both frames; a target moving (2, 0, 0) m/s,
#   v_r = (2 - 10) 0.8 + (0 - 0.5) 0.6 = -6.7, vrel with 0.5 m/s across the line of sight (-0.6, 0.8, 0)
# row 1: radar 1, p - r = (0, 4, 0): u_ego = (0, 1, 0), u_radar = (1, 0, 0); a target moving (0, -3, 0),
#   v_r = (-3 - 1) 1 = -4, vrel with 0.2 m/s along the radar's z
# row 2: radar 0, 0.5 m from it, p - r = (0.3, 0.4, 0), u = (0.6, 0.8, 0); static, v_r = -(6 + 0.4) = -6.4
POINTS = np.array([[5.0, 3.0, 0.5], [2.0, 5.0, 0.5], [1.3, 0.4, 0.5]])
RID = np.array([0, 1, 0], np.uint8)
VREL = np.array([[-5.66, -3.62, 0.0], [-4.0, 0.0, 0.2], [-3.84, -5.12, 0.0]])
LOS_RADAR = np.array([[0.8, 0.6, 0.0], [1.0, 0.0, 0.0], [0.6, 0.8, 0.0]])
LOS_EGO = np.array([[0.8, 0.6, 0.0], [0.0, 1.0, 0.0], [0.6, 0.8, 0.0]])
V_MEAS = np.array([-6.7, -4.0, -6.4])


def _compensate(cfg, points=POINTS, **kw):
    return compensate_doppler(points, VREL, RID, _mounts(), _ego_motion(V_EGO, W_EGO, DT), DT, cfg, **kw)


def test_rigid_compensation_of_hand_computed_detections_every_field():
    comp = _compensate(RadarConfig())
    np.testing.assert_allclose(comp.los_radar, LOS_RADAR, atol=1e-12)
    np.testing.assert_allclose(comp.los_ego, LOS_EGO, atol=1e-12)
    np.testing.assert_allclose(comp.v_meas_mps, V_MEAS, atol=1e-12)
    # v + ω × r: radar 0 (10, 0.5, 0), radar 1 (10 - 0.5, 1, 0)
    v_sensor = np.array([[10.0, 0.5, 0.0], [9.5, 1.0, 0.0], [10.0, 0.5, 0.0]])
    np.testing.assert_allclose(comp.sensor_velocity_mps, v_sensor, atol=1e-9)
    # ego term u_ego·v_sensor = 8.3, 1, 6.4: v_comp is the target's own velocity along u (2·0.8, -3, 0)
    np.testing.assert_allclose(comp.v_comp_mps, [1.6, -3.0, 0.0], atol=1e-9)
    # the released vector vrel + (u_ego·v_sensor) u_radar keeps the across-the-line-of-sight parts
    vector = np.array([[0.98, 1.36, 0.0], [-3.0, 0.0, 0.2], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(comp.vrel_vector_mps, vector, atol=1e-9)


def test_the_other_compensation_modes_on_the_same_detections():
    theta = W_EGO[2] * DT  # the yaw over the pair; a yawing body's chord is (v/ω)(sin θ, 1 - cos θ, 0)
    chord_x, chord_y = 10.0 * np.sin(theta) / theta, 10.0 * (1 - np.cos(theta)) / theta
    expected: dict[Compensation, list[float]] = {
        "ego_velocity": [10.0, 0.0, 0.0],  # the reference point's velocity only
        "translation": [chord_x, chord_y, 0.0],  # the chord over Δt, ego axes at t
        "translation_next": [chord_x, -chord_y, 0.0],  # the same chord in the axes at t + Δt
    }
    for mode, v_sensor in expected.items():
        comp = _compensate(RadarConfig(compensation=mode))
        np.testing.assert_allclose(comp.sensor_velocity_mps, np.tile(v_sensor, (3, 1)), atol=1e-9)
        np.testing.assert_allclose(comp.v_meas_mps, V_MEAS, atol=1e-12)
        ego_term = LOS_EGO @ np.array(v_sensor)
        np.testing.assert_allclose(comp.v_comp_mps, V_MEAS + ego_term, atol=1e-9)
        np.testing.assert_allclose(comp.vrel_vector_mps, VREL + ego_term[:, None] * LOS_RADAR, atol=1e-9)


def test_vrel_vector_rule_on_a_tiny_input():
    vrel = np.array([[1.0, 2.0, 3.0], [0.0, -1.0, 0.5]])
    los = np.array([[0.6, 0.0, 0.8], [0.0, 1.0, 0.0]])
    out = compensated_vrel_vector(vrel, np.array([5.0, -2.0]), los)
    np.testing.assert_array_equal(out, [[4.0, 2.0, 7.0], [0.0, -3.0, 0.5]])


# the previous pair: (8, 0, 0) m/s, 0.2 rad/s over 0.2 s, its mean twist at t - 0.1 s; this pair's at
# t + 0.05 s, so the interpolation fraction at offset δ is s = (δ + 0.1) / 0.15
PREVIOUS = (_ego_motion(np.array([8.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.2]), 0.2), 0.2)


def test_twist_interpolation_with_a_turning_ego_and_the_lever_arm():
    """Scan offsets 20 ms and -40 ms: s = 0.8 gives v = 9.6 m/s, ω = 0.44 rad/s; s = 0.4 gives 8.8, 0.32.
    Without scan-time geometry the positions stay where they are (the same lines of sight)."""
    cfg = RadarConfig(scan_time_geometry=False)
    offsets = np.array([0.02, -0.04, 0.02])
    comp = _compensate(cfg, time_offset_s=offsets, previous=PREVIOUS)
    # v + ω × r with r = (1, 0, 0.5) -> (0, ω, 0), r = (2, 1, 0.5) -> (-ω, 2 ω, 0)
    v_sensor = np.array([[9.6, 0.44, 0.0], [8.8 - 0.32, 0.64, 0.0], [9.6, 0.44, 0.0]])
    np.testing.assert_allclose(comp.sensor_velocity_mps, v_sensor, atol=1e-9)
    np.testing.assert_allclose(comp.los_radar, LOS_RADAR, atol=1e-12)
    np.testing.assert_allclose(comp.v_comp_mps, V_MEAS + np.einsum("mi,mi->m", LOS_EGO, v_sensor), atol=1e-9)


def test_twist_interpolation_without_offsets_is_taken_at_the_frame_time():
    """No offsets: every radar at t, s = 0.1 / 0.15 = 2/3: v = 8 + 2 (2/3), ω = 0.2 + 0.3 (2/3) = 0.4."""
    comp = _compensate(RadarConfig(), previous=PREVIOUS)
    v = 8.0 + 2.0 * 2.0 / 3.0
    v_sensor = np.array([[v, 0.4, 0.0], [v - 0.4, 0.8, 0.0], [v, 0.4, 0.0]])
    np.testing.assert_allclose(comp.sensor_velocity_mps, v_sensor, atol=1e-9)


def test_float32_offsets_are_interpolated_in_float64():
    """A RadarScan stores its offsets as float32; the fraction s is computed from their float64 values."""
    offsets = np.array([0.02, -0.04, 0.02], np.float32)
    comp = _compensate(RadarConfig(scan_time_geometry=False), time_offset_s=offsets, previous=PREVIOUS)
    s = (offsets.astype(np.float64) + 0.1) / 0.15
    v, w = 8.0 + 2.0 * s, 0.2 + 0.3 * s
    r_y = np.array([0.0, 1.0, 0.0])
    r_x = np.array([1.0, 2.0, 1.0])
    v_sensor = np.column_stack([v - w * r_y, w * r_x, np.zeros(3)])
    np.testing.assert_allclose(comp.sensor_velocity_mps, v_sensor, rtol=0, atol=1e-11)


def test_scan_time_move_of_each_offset_and_none_for_a_zero_offset():
    """Ego translating at (2, 0, 0) m/s, Δt = 1 s; one radar at (1, 0, 0). Offsets 1 s, 0 and -0.5 s: at its
    scan time the ego has moved v δ, so the fused positions are the scan-time ones plus v δ."""
    tfs = np.eye(4)[None].copy()
    tfs[0, :3, 3] = [1.0, 0.0, 0.0]
    v = np.array([2.0, 0.0, 0.0])
    offsets = np.array([1.0, 0.0, -0.5])
    at_scan = np.array(
        [[4.0, 4.0, 0.0], [5.0, -3.0, 0.0], [1.0, 0.0, 2.0]]
    )  # p - r = (3,4,0), (4,-3,0), (0,0,2)
    fused = at_scan + offsets[:, None] * v
    los = np.array([[0.6, 0.8, 0.0], [0.8, -0.6, 0.0], [0.0, 0.0, 1.0]])
    vrel = -(los @ v)[:, None] * los  # a static world seen by a radar moving with v
    rid = np.zeros(3, np.uint8)
    motion = _ego_motion(v, np.zeros(3), 1.0)
    comp = compensate_doppler(fused, vrel, rid, tfs, motion, 1.0, RadarConfig(), offsets)
    np.testing.assert_allclose(comp.los_radar, los, atol=1e-12)
    np.testing.assert_allclose(comp.v_comp_mps, 0.0, atol=1e-12)
    # without scan-time geometry nothing moves: the lines of sight from the fused positions
    plain = compensate_doppler(
        fused, vrel, rid, tfs, motion, 1.0, RadarConfig(scan_time_geometry=False), offsets
    )
    d = fused - [1.0, 0.0, 0.0]
    np.testing.assert_allclose(plain.los_radar, d / np.linalg.norm(d, axis=1, keepdims=True), atol=1e-12)


def test_float32_positions_are_moved_in_float64():
    """A float32 position moved to its scan time keeps float64 precision (not rounded back to float32)."""
    tfs = np.eye(4)[None].copy()
    v, w, delta = np.array([22.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.1]), 0.025
    fused = np.array([[10.0, 3.0, 0.5], [-7.0, 12.0, 1.0]], np.float32)
    at_scan = (np.linalg.inv(expm(_hat(v, w) * delta)) @ np.c_[fused.astype(np.float64), np.ones(2)].T).T[
        :, :3
    ]
    comp = compensate_doppler(
        fused,
        np.zeros((2, 3)),
        np.zeros(2, np.uint8),
        tfs,
        _ego_motion(v, w, DT),
        DT,
        RadarConfig(),
        np.full(2, delta),
    )
    expected = at_scan / np.linalg.norm(at_scan, axis=1, keepdims=True)
    np.testing.assert_allclose(comp.los_radar, expected, rtol=0, atol=1e-13)


def _per_sweep(offset_of_radar):
    """Per-sweep transforms ref_T_scan @ ego_T_radar, ref_T_scan = exp(δ [ω, v]^) (the scan-time ego frame in
    the frame-time one), and detections given in each radar's frame: p_ref = per_sweep @ d."""
    ref_T_scan = np.stack([expm(_hat(V_EGO, W_EGO) * o) for o in offset_of_radar])
    per_sweep = ref_T_scan @ _mounts()
    d = np.array([[4.0, 3.0, 0.0], [4.0, 0.0, 3.0], [0.3, 0.4, 0.0]])  # radar frame
    p_ref = np.einsum("mij,mj->mi", per_sweep[RID, :3, :3], d) + per_sweep[RID, :3, 3]
    return per_sweep, p_ref, d / np.linalg.norm(d, axis=1, keepdims=True)


def test_per_sweep_rigid_sensor_velocity_is_rotated_into_the_frame_time_axes():
    """Radar 0 scans 20 ms late, radar 1 40 ms early: the lever arm is the mount itself (v + ω × r as at
    t), the scan-time ego axes are yawed ω δ = 0.01 and -0.02 rad from the frame-time ones."""
    offset_of = np.array([0.02, -0.04])
    per_sweep, p_ref, los = _per_sweep(offset_of)
    offsets = offset_of[RID]
    motion = _ego_motion(V_EGO, W_EGO, DT)
    comp = compensate_doppler(
        p_ref, VREL, RID, per_sweep, motion, DT, RadarConfig(), offsets, None, "per_sweep"
    )
    np.testing.assert_allclose(comp.los_radar, los, atol=1e-12)
    at_t = np.array([[10.0, 0.5, 0.0], [9.5, 1.0, 0.0], [10.0, 0.5, 0.0]])
    yaw = W_EGO[2] * offsets
    c, s = np.cos(yaw), np.sin(yaw)
    rotated = np.column_stack([c * at_t[:, 0] - s * at_t[:, 1], s * at_t[:, 0] + c * at_t[:, 1], np.zeros(3)])
    np.testing.assert_allclose(comp.sensor_velocity_mps, rotated, atol=1e-9)
    # the paper's v_ego is the pair's, for every detection: not rotated
    paper = RadarConfig(compensation="ego_velocity")
    plain = compensate_doppler(p_ref, VREL, RID, per_sweep, motion, DT, paper, offsets, None, "per_sweep")
    np.testing.assert_allclose(plain.sensor_velocity_mps, np.tile(V_EGO, (3, 1)), atol=1e-9)


@pytest.mark.parametrize("mode", ["rigid", "ego_velocity", "translation", "translation_next"])
def test_no_detection_gives_empty_outputs(mode):
    comp = compensate_doppler(
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        np.zeros(0, np.uint8),
        _mounts(),
        _ego_motion(V_EGO, W_EGO, DT),
        DT,
        RadarConfig(compensation=mode),
        np.zeros(0),
        PREVIOUS,
    )
    for field in (comp.los_radar, comp.los_ego, comp.sensor_velocity_mps, comp.vrel_vector_mps):
        assert field.shape == (0, 3)
    assert comp.v_meas_mps.shape == comp.v_comp_mps.shape == (0,)


def test_unknown_transform_kind_is_one_clear_error():
    with pytest.raises(InputError, match=r"^radar transform kind 'sweep'; allowed: per_sweep, static$"):
        _compensate(RadarConfig(), transform_kind="sweep")
