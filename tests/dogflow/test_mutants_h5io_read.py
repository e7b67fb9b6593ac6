"""Mutation survivors of dogflow/h5io.py, reading: hand-built h5 groups with exact contents, the defaults of
every optional key, the checks on read exactly at their limits and one step past them, and the exact
messages (file, frame group and key named; docs/h5-layout.md "Checks on reading")."""

import h5py
import numpy as np
import pytest

from dogflow.errors import InputError
from dogflow.h5io import frame_from_group, read_scene

NAME = "0000000000100000"
POSE = np.array([[0.0, -1.0, 0.0, 5.0], [1.0, 0.0, 0.0, -2.0], [0.0, 0.0, 1.0, 0.5], [0.0, 0.0, 0.0, 1.0]])
LIDAR4 = np.array([[1.0, 2.0, 3.0, 0.25], [4.0, 5.0, 6.0, 0.5], [-1.0, 0.0, 2.5, 1.0]], np.float32)


def scene(tmp_path, datasets, attrs=None, name=NAME):
    """A one-frame scene file holding exactly `datasets` (key -> array) and group `attrs`."""
    path = tmp_path / "hand.h5"
    with h5py.File(path, "w") as f:
        group = f.create_group(name)
        for key, value in datasets.items():
            group[key] = value
        for key, value in (attrs or {}).items():
            group.attrs[key] = value
    return path


def only_frame(path):
    (frame,) = read_scene(path)
    return frame


def refused(path, message):
    """read_scene refuses `path` with exactly `message` after the file and group label."""
    with pytest.raises(InputError) as info:
        read_scene(path)
    assert str(info.value) == f"{path}:{NAME}: {message}"


def base(**extra):
    return {"lidar": LIDAR4, "pose": POSE, **extra}


def test_a_minimal_group_reads_with_every_documented_default(tmp_path):
    frame = only_frame(scene(tmp_path, base()))
    assert frame.timestamp_us == 100_000
    assert frame.pose.dtype == np.float64
    np.testing.assert_array_equal(frame.pose, POSE)
    lidar = frame.lidar
    assert lidar.points_m.dtype == np.float64 and lidar.intensity.dtype == np.float32
    np.testing.assert_array_equal(lidar.points_m, LIDAR4[:, :3])
    np.testing.assert_array_equal(lidar.intensity, [0.25, 0.5, 1.0])
    assert lidar.lidar_id.dtype == np.uint8 and lidar.time_offset_s.dtype == np.float32
    np.testing.assert_array_equal(lidar.lidar_id, [0, 0, 0])
    np.testing.assert_array_equal(lidar.time_offset_s, [0, 0, 0])
    np.testing.assert_array_equal(lidar.ego_T_lidar, np.eye(4)[None])
    assert len(frame.radar) == 0 and frame.radar.ego_T_radar.shape == (1, 4, 4)
    assert frame.ego_motion is None and frame.truth is None and frame.radar_truth is None


def test_three_lidar_columns_read_with_zero_intensity_and_two_are_refused(tmp_path):
    frame = only_frame(scene(tmp_path, {"lidar": LIDAR4[:, :3], "pose": POSE}))
    assert frame.lidar.intensity.dtype == np.float32
    np.testing.assert_array_equal(frame.lidar.intensity, [0, 0, 0])
    refused(
        scene(tmp_path, {"lidar": LIDAR4[:, :2], "pose": POSE}), "`lidar` has shape (3, 2), expected (N, >=3)"
    )
    refused(scene(tmp_path, {"lidar": LIDAR4[0], "pose": POSE}), "`lidar` has shape (4,), expected (N, >=3)")


def test_a_missing_lidar_or_pose_is_named(tmp_path):
    need = "every frame group needs `lidar` and `pose`"
    refused(scene(tmp_path, {"pose": POSE}), f"missing `lidar`; {need}")
    refused(scene(tmp_path, {"lidar": LIDAR4}), f"missing `pose`; {need}")
    refused(scene(tmp_path, {"ego_motion": POSE}), f"missing `lidar`; {need}")


def test_a_group_name_that_is_not_digits_reads_as_time_zero(tmp_path):
    path = scene(tmp_path, base(), name="extra")
    with h5py.File(path) as f:
        frame = frame_from_group("extra", f["extra"], "where")
    assert frame.timestamp_us == 0


def test_six_lidar_columns_give_lidar_id_and_dt_unless_their_keys_exist(tmp_path):
    six = np.column_stack([LIDAR4, [1, 0, 1], [-0.05, 0.0, 0.025]]).astype(np.float32)
    centers = np.stack([np.eye(4), POSE])
    frame = only_frame(scene(tmp_path, base(lidar=six, lidar_center=centers)))
    np.testing.assert_array_equal(frame.lidar.lidar_id, [1, 0, 1])
    assert frame.lidar.lidar_id.dtype == np.uint8 and frame.lidar.time_offset_s.dtype == np.float32
    np.testing.assert_array_equal(frame.lidar.time_offset_s, np.float32([-0.05, 0.0, 0.025]))
    np.testing.assert_array_equal(frame.lidar.intensity, [0.25, 0.5, 1.0])
    keys = {"lidar_id": np.uint8([0, 1, 0]), "lidar_dt": np.float32([0.01, 0.02, 0.03])}
    frame = only_frame(scene(tmp_path, base(lidar=six, lidar_center=centers, **keys)))
    np.testing.assert_array_equal(frame.lidar.lidar_id, [0, 1, 0])
    np.testing.assert_array_equal(frame.lidar.time_offset_s, np.float32([0.01, 0.02, 0.03]))
    five = six[:, :5]  # a fifth column alone is not DoGFlow's layout: ids stay 0
    frame = only_frame(scene(tmp_path, base(lidar=five, lidar_center=centers)))
    np.testing.assert_array_equal(frame.lidar.lidar_id, [0, 0, 0])
    np.testing.assert_array_equal(frame.lidar.time_offset_s, [0, 0, 0])


def test_a_lidar_id_column_must_hold_integers_within_uint8(tmp_path):
    six = np.column_stack([LIDAR4, [0.5, 0, 0], [0, 0, 0]]).astype(np.float32)
    refused(scene(tmp_path, base(lidar=six)), "`lidar_id` holds non-integer values; allowed: integers 0..255")
    six[0, 4] = 256
    refused(scene(tmp_path, base(lidar=six)), "`lidar_id` holds 256; allowed: 0..255")


def test_stored_extrinsics_are_read_as_float64_and_an_empty_stack_as_identity(tmp_path):
    centers = np.stack([np.eye(4), POSE]).astype(np.float32)
    frame = only_frame(scene(tmp_path, base(lidar_center=centers, lidar_id=np.uint8([1, 1, 0]))))
    assert frame.lidar.ego_T_lidar.dtype == np.float64
    np.testing.assert_array_equal(frame.lidar.ego_T_lidar, centers)
    frame = only_frame(scene(tmp_path, base(lidar_center=np.zeros((0, 4, 4)))))
    np.testing.assert_array_equal(frame.lidar.ego_T_lidar, np.eye(4)[None])
    assert frame.lidar.ego_T_lidar.dtype == np.float64


RADAR = np.array(
    [[10.0, 1.0, 0.5, -1.0, 0.25, 0.0, 3.5], [20.0, -2.0, 1.0, 2.0, -0.5, 0.125, -7.0]], np.float32
)


def test_radar_columns_and_defaults(tmp_path):
    frame = only_frame(scene(tmp_path, base(radar=RADAR)))
    radar = frame.radar
    assert radar.points_m.dtype == np.float64 and radar.vrel_mps.dtype == np.float64
    np.testing.assert_array_equal(radar.points_m, RADAR[:, :3])
    np.testing.assert_array_equal(radar.vrel_mps, RADAR[:, 3:6])
    assert radar.rcs_dbsm.dtype == np.float32
    np.testing.assert_array_equal(radar.rcs_dbsm, [3.5, -7.0])
    assert radar.radar_id.dtype == np.uint8 and radar.time_offset_s.dtype == np.float32
    np.testing.assert_array_equal(radar.radar_id, [0, 0])
    np.testing.assert_array_equal(radar.time_offset_s, [0, 0])
    np.testing.assert_array_equal(radar.ego_T_radar, np.eye(4)[None])
    assert radar.transform_kind == "per_sweep"  # no attribute, no sim_ keys: DoGFlow's preprocessing
    dt = np.float32([0.01, 0.03])
    frame = only_frame(
        scene(tmp_path, base(radar=RADAR, radar_dt=dt, radar_to_refego_tf=np.zeros((0, 4, 4))))
    )
    np.testing.assert_array_equal(frame.radar.time_offset_s, dt)
    assert frame.radar.time_offset_s.dtype == np.float32
    np.testing.assert_array_equal(frame.radar.ego_T_radar, np.eye(4)[None])
    assert frame.radar.ego_T_radar.dtype == np.float64


def test_a_radar_of_the_wrong_width_is_refused(tmp_path):
    refused(scene(tmp_path, base(radar=RADAR[:, :6])), "`radar` has shape (2, 6), expected (M, 7)")
    refused(scene(tmp_path, base(radar=RADAR[0])), "`radar` has shape (7,), expected (M, 7)")


def test_radar_ids_are_bounded_by_the_stored_transforms(tmp_path):
    tfs = np.stack([np.eye(4)] * 3).astype(np.float32)
    frame = only_frame(scene(tmp_path, base(radar=RADAR, radar_to_refego_tf=tfs, radar_id=np.int32([2, 0]))))
    np.testing.assert_array_equal(frame.radar.radar_id, [2, 0])
    assert frame.radar.radar_id.dtype == np.uint8
    assert frame.radar.ego_T_radar.dtype == np.float64 and frame.radar.ego_T_radar.shape == (3, 4, 4)
    path = scene(tmp_path, base(radar=RADAR, radar_to_refego_tf=tfs, radar_id=np.int32([3, 0])))
    refused(path, "`radar_id` holds 3; allowed: 0..2")
    # without transforms (or with more than 256) the bound is uint8's: 256 would wrap to 0
    refused(
        scene(tmp_path, base(radar=RADAR, radar_id=np.int32([256, 0]))),
        "`radar_id` holds 256; allowed: 0..255",
    )
    many = np.broadcast_to(np.eye(4, dtype=np.float32), (300, 4, 4))
    path = scene(tmp_path, base(radar=RADAR, radar_to_refego_tf=many, radar_id=np.int32([256, 0])))
    refused(path, "`radar_id` holds 256; allowed: 0..255")
    path = scene(tmp_path, base(radar=RADAR, radar_to_refego_tf=many, radar_id=np.int32([255, 0])))
    np.testing.assert_array_equal(only_frame(path).radar.radar_id, [255, 0])


def test_the_transform_kind_attribute_and_its_default(tmp_path):
    sim = {"sim_velocity": np.zeros((3, 3), np.float32)}
    path = scene(tmp_path, base(radar=RADAR, flow=np.zeros((3, 3), np.float32), **sim))
    assert only_frame(path).radar.transform_kind == "static"  # simulator files before the attribute
    path = scene(tmp_path, base(radar=RADAR), attrs={"radar_tf_kind": np.bytes_(b"static")})
    assert only_frame(path).radar.transform_kind == "static"
    path = scene(tmp_path, base(radar=RADAR), attrs={"radar_tf_kind": "static"})
    assert only_frame(path).radar.transform_kind == "static"
    path = scene(
        tmp_path,
        base(radar=RADAR, **sim, flow=np.zeros((3, 3), np.float32)),
        attrs={"radar_tf_kind": "per_sweep"},
    )
    assert only_frame(path).radar.transform_kind == "per_sweep"
    path = scene(tmp_path, base(radar=RADAR), attrs={"radar_tf_kind": "sweep"})
    refused(path, "attribute `radar_tf_kind` is 'sweep'; allowed: per_sweep, static")


def test_a_group_where_a_dataset_belongs_is_refused(tmp_path):
    path = scene(tmp_path, base())
    with h5py.File(path, "a") as f:
        f[NAME].create_group("flow")
    refused(path, "`flow` is a group, expected a dataset")


def test_dtypes_allowed_for_float_integer_and_bool_keys(tmp_path):
    refused(
        scene(tmp_path, base(pose=POSE.astype(np.int64))),
        "`pose` has dtype int64; allowed: floating-point numbers",
    )
    refused(
        scene(tmp_path, base(pose=POSE.astype(bool))),
        "`pose` has dtype bool; allowed: floating-point numbers",
    )
    path = scene(tmp_path, base(flow=np.zeros((3, 3), np.float32), ground_mask=np.bytes_([b"a", b"b", b"c"])))
    refused(path, "`ground_mask` has dtype |S1; allowed: real numbers")
    # integer and bool keys accept any real numbers holding their values (OpenSceneFlow writes float ids)
    flags = {"flow_is_valid": np.float32([1, 0, 1]), "ground_mask": np.uint8([0, 1, 0])}
    ids = {"flow_category_indices": np.float64([30, 0, 1]), "flow_instance_id": np.bool_([True, False, True])}
    frame = only_frame(scene(tmp_path, base(flow=np.zeros((3, 3), np.float32), **flags, **ids)))
    assert frame.truth is not None
    np.testing.assert_array_equal(frame.truth.flow_is_valid, [True, False, True])
    np.testing.assert_array_equal(frame.truth.is_ground, [False, True, False])
    np.testing.assert_array_equal(frame.truth.category, [30, 0, 1])
    np.testing.assert_array_equal(frame.truth.instance_id, [1, 0, 1])
    assert frame.truth.flow_is_valid.dtype == bool and frame.truth.is_ground.dtype == bool


def truth_group(**keys):
    return base(flow=np.float32([[0.5, 0, 0], [0, 0.25, 0], [0, 0, -1]]), **keys)


def test_integer_values_exactly_at_their_limits_pass_and_one_past_is_refused(tmp_path):
    frame = only_frame(scene(tmp_path, truth_group(flow_category_indices=np.int64([0, 30, 7]))))
    np.testing.assert_array_equal(frame.truth.category, [0, 30, 7])
    assert frame.truth.category.dtype == np.uint8
    message = "`flow_category_indices` holds {}; allowed: 0..30"
    refused(scene(tmp_path, truth_group(flow_category_indices=np.int64([0, 31, 7]))), message.format(31))
    refused(scene(tmp_path, truth_group(flow_category_indices=np.int64([-1, 30, 7]))), message.format(-1))
    refused(scene(tmp_path, truth_group(flow_category_indices=np.int64([-1, 31, 7]))), message.format(31))
    low, high = -(2**31), 2**31 - 1  # instance ids: the contract's int32, wider than the int16 written
    frame = only_frame(scene(tmp_path, truth_group(flow_instance_id=np.int64([low, high, 40_000]))))
    np.testing.assert_array_equal(frame.truth.instance_id, [low, high, 40_000])
    assert frame.truth.instance_id.dtype == np.int32
    message = "`flow_instance_id` holds {}; allowed: -2147483648..2147483647"  # the value as %g
    refused(
        scene(tmp_path, truth_group(flow_instance_id=np.int64([0, high + 1, 0]))),
        message.format("2.14748e+09"),
    )
    refused(
        scene(tmp_path, truth_group(flow_instance_id=np.int64([low - 1, 0, 0]))),
        message.format("-2.14748e+09"),
    )


def test_float_values_of_an_integer_key_must_be_finite_integers(tmp_path):
    message = "`flow_category_indices` holds non-integer values; allowed: integers 0..30"
    for bad in (np.inf, np.nan, 2.5):
        refused(scene(tmp_path, truth_group(flow_category_indices=np.float32([1, bad, 2]))), message)


def test_lidar_truth_defaults_and_simulator_keys(tmp_path):
    flow = np.float32([[0.5, 0, 0], [0, 0.25, 0], [0, 0, -1]])
    frame = only_frame(scene(tmp_path, base(flow=flow.astype(np.float64))))
    truth = frame.truth
    assert truth is not None and truth.flow_m.dtype == np.float32
    np.testing.assert_array_equal(truth.flow_m, flow)
    np.testing.assert_array_equal(truth.flow_is_valid, [True, True, True])
    np.testing.assert_array_equal(truth.is_ground, [False, False, False])
    assert truth.category.dtype == np.uint8 and truth.instance_id.dtype == np.int32
    np.testing.assert_array_equal(truth.category, [0, 0, 0])
    np.testing.assert_array_equal(truth.instance_id, [0, 0, 0])
    assert truth.velocity_mps is None and truth.clutter_kind is None and truth.ego_body is None
    assert truth.clutter_source_instance is None and truth.mixed_pixel is None
    sim = {
        "sim_velocity": np.float64([[1, 2, 3], [4, 5, 6], [7, 8, 9]]),
        "sim_clutter_kind": np.int64([0, 4, 6]),
        "sim_ego_body": np.uint8([1, 0, 0]),
        "sim_clutter_source_instance": np.int64([0, 12, 2**31 - 1]),
        "sim_mixed_pixel": np.float64([0.0, 0.5, 0.125]),
    }
    truth = only_frame(scene(tmp_path, base(flow=flow, **sim))).truth
    assert truth.velocity_mps.dtype == np.float32 and truth.clutter_kind.dtype == np.uint8
    assert truth.ego_body.dtype == bool and truth.clutter_source_instance.dtype == np.int32
    assert truth.mixed_pixel.dtype == np.float32
    np.testing.assert_array_equal(truth.velocity_mps, sim["sim_velocity"])
    np.testing.assert_array_equal(truth.clutter_kind, [0, 4, 6])
    np.testing.assert_array_equal(truth.ego_body, [True, False, False])
    np.testing.assert_array_equal(truth.clutter_source_instance, [0, 12, 2**31 - 1])
    np.testing.assert_array_equal(truth.mixed_pixel, [0.0, 0.5, 0.125])
    refused(
        scene(tmp_path, base(flow=flow, sim_clutter_kind=np.int64([0, 256, 0]))),
        "`sim_clutter_kind` holds 256; allowed: 0..255",
    )


RADAR_TRUTH = {
    "sim_radar_instance_id": np.int64([5, 2**31 - 1]),
    "sim_radar_category": np.int64([30, 0]),
    "sim_radar_velocity": np.float32([[1.5, -2.0, 0.0], [0.0, 0.25, 3.0]]),
    "sim_radar_origin": np.int64([0, 6]),
    "sim_radar_source_instance": np.int64([-(2**31), 7]),
}


def test_radar_truth_is_read_with_its_contract_dtypes(tmp_path):
    truth = only_frame(scene(tmp_path, base(radar=RADAR, **RADAR_TRUTH))).radar_truth
    assert truth is not None
    dtypes = (truth.instance_id.dtype, truth.category.dtype, truth.velocity_mps.dtype, truth.origin.dtype)
    assert dtypes == (np.int32, np.uint8, np.float64, np.uint8) and truth.source_instance.dtype == np.int32
    np.testing.assert_array_equal(truth.instance_id, [5, 2**31 - 1])
    np.testing.assert_array_equal(truth.category, [30, 0])
    np.testing.assert_array_equal(truth.velocity_mps, RADAR_TRUTH["sim_radar_velocity"])
    np.testing.assert_array_equal(truth.origin, [0, 6])
    np.testing.assert_array_equal(truth.source_instance, [-(2**31), 7])
    assert truth.ego_T_radar_rig is None
    rig = np.stack([POSE, np.eye(4)]).astype(np.float32)
    truth = only_frame(
        scene(tmp_path, base(radar=RADAR, sim_radar_extrinsics=rig, **RADAR_TRUTH))
    ).radar_truth
    assert truth.ego_T_radar_rig.dtype == np.float64
    np.testing.assert_array_equal(truth.ego_T_radar_rig, rig)
    bad = RADAR_TRUTH | {"sim_radar_category": np.int64([31, 0])}
    refused(scene(tmp_path, base(radar=RADAR, **bad)), "`sim_radar_category` holds 31; allowed: 0..30")


def test_incomplete_radar_truth_names_every_missing_key(tmp_path):
    part = {k: v for k, v in RADAR_TRUTH.items() if k not in ("sim_radar_velocity", "sim_radar_origin")}
    refused(
        scene(tmp_path, base(radar=RADAR, **part)),
        "radar truth keys incomplete, missing ['sim_radar_origin', 'sim_radar_velocity']; "
        "give all of them or none",
    )
    # the extrinsics are optional (None by default), so they alone are no radar truth
    frame = only_frame(scene(tmp_path, base(sim_radar_extrinsics=np.eye(4)[None])))
    assert frame.radar_truth is None


def test_a_contract_error_gets_the_label_once(tmp_path):
    lidar = LIDAR4.copy()
    lidar[1, 2] = np.nan
    refused(
        scene(tmp_path, base(lidar=lidar)),
        "lidar.points_m: holds NaN or infinite values; all values must be finite",
    )
    ego = POSE.copy()
    ego[3, 0] = 1e-3
    with pytest.raises(InputError) as info:
        read_scene(scene(tmp_path, base(ego_motion=ego)))
    assert str(info.value).startswith(f"{tmp_path / 'hand.h5'}:{NAME}: frame 100000 ego_motion: not a rigid")


def test_a_group_read_without_a_file_name_is_labelled_by_its_name_alone(tmp_path):
    path = scene(tmp_path, {"lidar": LIDAR4})
    with h5py.File(path) as f, pytest.raises(InputError) as info:
        frame_from_group(NAME, f[NAME])
    assert str(info.value) == f":{NAME}: missing `pose`; every frame group needs `lidar` and `pose`"
