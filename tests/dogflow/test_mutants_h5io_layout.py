"""Mutation survivors of dogflow/h5io.py, the layout table and the writer's arrays: group names at their
limits, the integer ranges of the table's rows, checked casts exactly at a dtype's ends and one past, and
`frame_arrays` of a hand-built frame compared value by value with the columns docs/h5-layout.md gives."""

import dataclasses

import numpy as np
import pytest

from dogflow.errors import InputError
from dogflow.frame import Frame, LidarScan, LidarTruth, RadarScan, RadarTruth
from dogflow.h5io import KEYS, checked_cast, frame_arrays, frame_attrs, frame_order, group_name


def test_group_names_are_sixteen_digits_within_their_range():
    assert group_name(0) == "0" * 16
    assert group_name(10**16 - 1) == "9" * 16
    assert group_name(1_700_000_000_000_000) == "1700000000000000"
    with pytest.raises(InputError) as info:
        group_name(10**16)
    assert str(info.value) == "frame timestamp 10000000000000000 us; allowed: 0..9999999999999999"
    with pytest.raises(InputError) as info:
        group_name(-1)
    assert str(info.value) == "frame timestamp -1 us; allowed: 0..9999999999999999"


def test_frame_order_is_numeric_then_by_name_with_other_names_last():
    names = ["b", "10", "a", "9", "0010", "0000000000000002"]
    assert sorted(names, key=frame_order) == ["0000000000000002", "9", "0010", "10", "a", "b"]


def test_the_rows_kinds_and_allowed_integer_values():
    kinds = [KEYS[k].kind for k in ("flow", "ground_mask", "lidar_id", "sim_radar_instance_id")]
    assert kinds == ["f", "b", "u", "i"]
    assert KEYS["lidar_id"].allowed_values() == (0, 255)
    assert KEYS["sim_clutter_source_instance"].allowed_values() == (-(2**31), 2**31 - 1)
    assert KEYS["flow_category_indices"].allowed_values() == (0, 30)
    assert KEYS["sim_radar_category"].allowed_values() == (0, 30)
    assert KEYS["flow_instance_id"].allowed_values() == (-(2**31), 2**31 - 1)  # read as int32, written int16
    for key, row in KEYS.items():
        assert row.optional == (key not in ("lidar", "pose")), key


def cast_error(values, dtype):
    with pytest.raises(InputError) as info:
        checked_cast("some_key", np.asarray(values), dtype)
    return str(info.value)


def test_checked_cast_at_the_ends_of_the_dtype_and_one_past():
    out = checked_cast("some_key", np.array([-32768, 0, 32767], np.int64), "int16")
    assert out.dtype == np.int16
    np.testing.assert_array_equal(out, [-32768, 0, 32767])
    tail = "(int16, the OpenSceneFlow layout)"
    assert cast_error([0, 32768], "int16") == f"some_key: 32768; allowed: -32768..32767 {tail}"
    assert cast_error([-32769, 0], "int16") == f"some_key: -32769; allowed: -32768..32767 {tail}"
    assert cast_error([-32769, 32767], "int16") == f"some_key: -32769; allowed: -32768..32767 {tail}"
    assert cast_error([-40000, 40000], "int16") == f"some_key: 40000; allowed: -32768..32767 {tail}"
    np.testing.assert_array_equal(checked_cast("k", np.array([0, 255]), "uint8"), [0, 255])
    assert cast_error([256], "uint8") == "some_key: 256; allowed: 0..255 (uint8, the OpenSceneFlow layout)"
    assert cast_error([-1], "uint8") == "some_key: -1; allowed: 0..255 (uint8, the OpenSceneFlow layout)"


def test_checked_cast_of_empty_integers_and_of_floats():
    empty = checked_cast("k", np.zeros(0, np.int64), "int16")
    assert empty.dtype == np.int16 and empty.shape == (0,)
    big = checked_cast("k", np.array([1e10, -1e10]), "float32")  # floats are never range-checked
    assert big.dtype == np.float32
    np.testing.assert_array_equal(big, np.float32([1e10, -1e10]))
    flags = checked_cast("k", np.array([0, 2, 1]), "bool")
    np.testing.assert_array_equal(flags, [False, True, True])


def rot_z(yaw: float, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.eye(4)
    out[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    out[:3, 3] = t
    return out


def hand_frame() -> Frame:
    """Three lidar points and two detections with round values (exact in float32)."""
    return Frame(
        timestamp_us=2_000_000,
        pose=rot_z(0.5, (10.0, -4.0, 1.0)),
        lidar=LidarScan(
            points_m=np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [-7.0, 8.5, -9.25]]),
            intensity=np.float32([0.25, 0.5, 1.0]),
            lidar_id=np.uint8([0, 1, 1]),
            time_offset_s=np.float32([-0.5, 0.0, 0.25]),
            ego_T_lidar=np.stack([np.eye(4), rot_z(1.0, (1.0, 0.0, 2.0))]),
        ),
        radar=RadarScan(
            points_m=np.array([[10.0, 1.0, 0.5], [20.0, -2.0, 1.0]]),
            vrel_mps=np.array([[-4.0, 2.0, 0.5], [8.0, -1.0, 0.0]]),
            rcs_dbsm=np.float32([3.5, -7.0]),
            radar_id=np.uint8([1, 0]),
            ego_T_radar=np.stack([np.eye(4), rot_z(-0.25)]),
            time_offset_s=np.float32([0.0, 0.0625]),
            transform_kind="per_sweep",
        ),
        ego_motion=rot_z(0.01, (1.5, 0.0, 0.0)),
        truth=LidarTruth(
            flow_m=np.float32([[0.5, 0, 0], [0, 0.25, 0], [0, 0, -1]]),
            flow_is_valid=np.array([True, False, True]),
            category=np.uint8([0, 30, 19]),
            instance_id=np.int32([0, -32768, 32767]),
            is_ground=np.array([False, False, True]),
            velocity_mps=np.float32([[1, 2, 3], [4, 5, 6], [7, 8, 9]]),
            clutter_kind=np.uint8([0, 1, 6]),
            ego_body=np.array([True, False, False]),
            clutter_source_instance=np.int32([0, 5, 2**31 - 1]),
            mixed_pixel=np.float32([0.0, 0.5, 0.125]),
        ),
        radar_truth=RadarTruth(
            instance_id=np.int32([3, -(2**31)]),
            category=np.uint8([1, 30]),
            velocity_mps=np.array([[1.5, 0, 0], [0, -2.5, 0]]),
            origin=np.uint8([0, 6]),
            source_instance=np.int32([3, 9]),
            ego_T_radar_rig=np.stack([rot_z(0.1), rot_z(0.2)]),
        ),
    )


def test_frame_arrays_hold_the_documented_columns_value_by_value():
    frame = hand_frame()
    out = frame_arrays(frame, frame_interval_s=0.05)
    lidar = np.float32([[1, 2, 3, 0.25], [4, 5, 6, 0.5], [-7, 8.5, -9.25, 1.0]])
    radar = np.float32([[10, 1, 0.5, -4, 2, 0.5, 3.5], [20, -2, 1, 8, -1, 0, -7]])
    expected = {
        "lidar": lidar,
        "lidar_id": np.uint8([0, 1, 1]),
        "lidar_dt": np.float32([-0.5, 0.0, 0.25]),
        "lidar_center": frame.lidar.ego_T_lidar,
        "ground_mask": np.array([False, False, True]),
        "pose": frame.pose,
        "ego_motion": frame.ego_motion,
        "flow": np.float32([[0.5, 0, 0], [0, 0.25, 0], [0, 0, -1]]),
        "flow_is_valid": np.array([True, False, True]),
        "flow_category_indices": np.uint8([0, 30, 19]),
        "flow_instance_id": np.int16([0, -32768, 32767]),
        "radar": radar,
        "radar_flow_raw": np.float32([[-0.2, 0.1, 0.025], [0.4, -0.05, 0.0]]),  # vrel x 0.05 s
        "radar_rcs": np.float32([3.5, -7.0]),
        "radar_id": np.uint8([1, 0]),
        "radar_to_refego_tf": frame.radar.ego_T_radar.astype(np.float32),
        "radar_dt": np.float32([0.0, 0.0625]),
        "sim_velocity": np.float32([[1, 2, 3], [4, 5, 6], [7, 8, 9]]),
        "sim_clutter_kind": np.uint8([0, 1, 6]),
        "sim_ego_body": np.array([True, False, False]),
        "sim_clutter_source_instance": np.int32([0, 5, 2**31 - 1]),
        "sim_mixed_pixel": np.float32([0.0, 0.5, 0.125]),
        "sim_radar_instance_id": np.int32([3, -(2**31)]),
        "sim_radar_category": np.uint8([1, 30]),
        "sim_radar_velocity": np.float32([[1.5, 0, 0], [0, -2.5, 0]]),
        "sim_radar_origin": np.uint8([0, 6]),
        "sim_radar_source_instance": np.int32([3, 9]),
        "sim_radar_extrinsics": frame.radar_truth.ego_T_radar_rig,
    }
    assert sorted(out) == sorted(expected)
    for key, value in expected.items():
        assert out[key].dtype == value.dtype and out[key].shape == value.shape, key
        np.testing.assert_array_equal(out[key], value, err_msg=key)
    assert frame_attrs(frame) == {"radar_tf_kind": "per_sweep"}


def test_radar_flow_raw_scales_with_the_frame_interval_and_a_bad_interval_is_refused():
    frame = hand_frame()
    raw = frame_arrays(frame, 0.25)["radar_flow_raw"]
    np.testing.assert_array_equal(raw, np.float32([[-1.0, 0.5, 0.125], [2.0, -0.25, 0.0]]))
    np.testing.assert_array_equal(
        frame_arrays(frame)["radar_flow_raw"], (frame.radar.vrel_mps * 0.1).astype(np.float32)
    )
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(InputError) as info:
            frame_arrays(frame, bad)
        assert str(info.value) == f"frame interval {bad} s; allowed: > 0"


def test_a_frame_without_truth_gets_an_all_false_ground_mask_and_no_truth_keys():
    frame = dataclasses.replace(hand_frame(), truth=None, radar_truth=None, ego_motion=None)
    out = frame_arrays(frame)
    assert out["ground_mask"].dtype == bool and out["ground_mask"].shape == (3,)
    assert not out["ground_mask"].any()
    assert not any(k.startswith("sim_") or k.startswith("flow") for k in out) and "ego_motion" not in out
    no_sim = dataclasses.replace(hand_frame().truth, velocity_mps=None, mixed_pixel=None)
    out = frame_arrays(dataclasses.replace(hand_frame(), truth=no_sim))
    assert "sim_velocity" not in out and "sim_mixed_pixel" not in out and "sim_ego_body" in out
    np.testing.assert_array_equal(out["ground_mask"], [False, False, True])


def test_a_single_point_frame_keeps_its_documented_shapes():
    frame = hand_frame()
    one = Frame(
        timestamp_us=0,
        pose=np.eye(4),
        lidar=LidarScan(np.array([[1.0, 2.0, 3.0]]), np.float32([0.5]), np.uint8([0]), np.float32([0.0])),
        radar=RadarScan.empty(),
        truth=dataclasses.replace(
            frame.truth,
            **{f.name: getattr(frame.truth, f.name)[:1] for f in dataclasses.fields(frame.truth)},
        ),
    )
    out = frame_arrays(one)
    assert out["lidar"].shape == (1, 4) and out["flow"].shape == (1, 3) and out["flow_is_valid"].shape == (1,)
    assert out["radar"].shape == (0, 7) and out["radar_flow_raw"].shape == (0, 3)
    assert out["radar_to_refego_tf"].shape == (1, 4, 4) and out["pose"].shape == (4, 4)


def test_an_instance_id_beyond_int16_is_refused_naming_its_key():
    frame = hand_frame()
    ids = frame.truth.instance_id.copy()
    ids[2] = 32768
    wide = dataclasses.replace(frame, truth=dataclasses.replace(frame.truth, instance_id=ids))
    with pytest.raises(InputError) as info:
        frame_arrays(wide)
    assert (
        str(info.value) == "flow_instance_id: 32768; allowed: -32768..32767 (int16, the OpenSceneFlow layout)"
    )
