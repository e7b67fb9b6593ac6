"""Mutation survivors of dogflow/h5io.py, whole files: opening, frame names and times, the spacing warning
exactly at its factor 1.5 and one microsecond past, and the statement `scene_contents` makes of a file
(field by field and word by word)."""

from pathlib import Path

import h5py
import numpy as np
import pytest

from dogflow.errors import InputError
from dogflow.h5io import (
    SceneContents,
    frame_names,
    frame_times_us,
    iter_frames,
    scene_contents,
    spacing_warning,
)

POSE = np.eye(4)


def error(call, *args):
    with pytest.raises(InputError) as info:
        call(*args)
    return str(info.value)


def test_a_missing_file_a_folder_and_a_non_hdf5_file_are_refused(tmp_path):
    missing = tmp_path / "none.h5"
    tail = "no such file; expected an OpenSceneFlow-layout .h5 scene file"
    assert error(frame_names, missing) == f"{missing}: {tail}"
    assert error(frame_names, tmp_path) == f"{tmp_path}: {tail}"
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    assert error(frame_names, junk).startswith(f"{junk}: not a readable HDF5 file (")


def test_unreadable_file_attributes_are_refused_when_opened(tmp_path, monkeypatch):
    path = tmp_path / "s.h5"
    with h5py.File(path, "w") as f:
        f.create_group("0")
    closed = []

    class DamagedAttrs:
        def keys(self):
            raise OSError("bad attribute message")

    class File:
        def __init__(self, *args):
            self.attrs = DamagedAttrs()

        def close(self):
            closed.append(True)

    monkeypatch.setattr(h5py, "File", File)
    assert error(frame_names, path) == f"{path}: unreadable file attributes (bad attribute message)"
    assert closed == [True]


def names_file(path: Path, names, frame_count=None):
    with h5py.File(path, "w") as f:
        for name in names:
            f.create_group(name)
        if frame_count is not None:
            f.attrs["frame_count"] = frame_count
    return path


def test_frame_names_in_time_order_and_a_frame_count_that_disagrees(tmp_path):
    path = names_file(tmp_path / "s.h5", ["300000", "0000000000200000", "100000"], frame_count=3)
    assert frame_names(path) == ["100000", "0000000000200000", "300000"]
    assert frame_names(names_file(tmp_path / "n.h5", ["5", "3"])) == ["3", "5"]  # no count recorded
    path = names_file(tmp_path / "c.h5", ["1", "2"], frame_count=3)
    assert error(frame_names, path) == (
        f"{path}: holds 2 frame groups but records 3 (`frame_count`); the file is incomplete or was edited"
    )
    assert frame_names(names_file(tmp_path / "z.h5", [], frame_count=0)) == []


def test_frame_times_refuse_names_that_are_not_times_and_times_that_do_not_increase():
    assert frame_times_us("p", ["0", "5", "0000000000000007"]) == [0, 5, 7]
    assert frame_times_us("p", []) == []
    assert error(frame_times_us, "p", ["0", "x1", "y"]) == (
        "p: group 'x1' is not a frame; frame groups are named by µs timestamps"
    )
    assert error(frame_times_us, "p", ["1", "2", "02"]) == (
        "p: groups '2' and '02' have the same time; frame times must increase"
    )
    assert (
        error(frame_times_us, "p", ["3", "2"])
        == "p: groups '3' and '2' have the same time; frame times must increase"
    )


def test_the_spacing_warning_starts_just_past_a_factor_of_one_and_a_half():
    # nominal 0.75 s: the limits 1.125 s and 0.5 s are exact in binary, and so are these gaps
    assert spacing_warning("p", [0, 1_125_000, 1_625_000], 0.75) is None
    assert spacing_warning("p", [0], 0.75) is None and spacing_warning("p", [], 0.75) is None
    assert spacing_warning("p", [0, 1_125_001], 0.75) == (
        "p: 1 of 1 frame spacing(s) far from 0.75 s (from 1.125 s to 1.125 s); the metrics take each pair's "
        "own spacing"
    )
    assert spacing_warning("p", [0, 499_999, 1_249_999, 2_749_999], 0.75) == (
        "p: 2 of 3 frame spacing(s) far from 0.75 s (from 0.499999 s to 1.5 s); the metrics take each pair's "
        "own spacing"
    )


def scene_file(path: Path, groups: dict[str, dict[str, np.ndarray]], attrs=None):
    with h5py.File(path, "w") as f:
        for name, datasets in groups.items():
            g = f.create_group(name)
            for key, value in datasets.items():
                g[key] = value
            for key, value in (attrs or {}).get(name, {}).items():
                g.attrs[key] = value
    return path


def lidar(columns: int) -> np.ndarray:
    return np.zeros((2, columns), np.float32)


RADAR = np.zeros((1, 7), np.float32)


def test_scene_contents_of_a_converted_file(tmp_path):
    path = scene_file(
        tmp_path / "osf.h5",
        {
            "0": {"lidar": lidar(4), "pose": POSE, "flow": np.zeros((2, 3), np.float32)},
            "100000": {"lidar": lidar(4), "pose": POSE},
            "200000": {"lidar": lidar(4), "pose": POSE, "flow": np.zeros((2, 3), np.float32)},
        },
    )
    assert scene_contents(path) == SceneContents(
        path=path,
        n_frames=3,
        flow_frames=2,
        lidar_columns=4,
        lidar_dt=False,
        radar_frames=0,
        transform_kinds=(),
        simulated=False,
        warning=None,
    )


def test_scene_contents_of_preprocessed_and_simulated_files(tmp_path):
    path = scene_file(
        tmp_path / "pre.h5",
        {
            "0": {"lidar": lidar(6), "pose": POSE, "radar": RADAR},
            "100000": {"lidar": lidar(6), "pose": POSE},
            "200000": {"lidar": lidar(6), "pose": POSE, "radar": RADAR},
        },
        attrs={"0": {"radar_tf_kind": "static"}},
    )
    contents = scene_contents(path)
    assert (contents.lidar_columns, contents.lidar_dt, contents.radar_frames) == (6, True, 2)
    assert contents.transform_kinds == ("per_sweep", "static") and not contents.simulated
    path = scene_file(
        tmp_path / "sim.h5",
        {
            "0": {"lidar": lidar(4), "pose": POSE, "lidar_dt": np.zeros(2, np.float32)},
            "100000": {"lidar": lidar(4), "pose": POSE, "radar": RADAR, "sim_velocity": np.zeros((2, 3))},
            "300000": {"lidar": lidar(4), "pose": POSE},
        },
    )
    contents = scene_contents(path)
    assert (contents.lidar_columns, contents.lidar_dt, contents.simulated) == (4, True, True)
    assert contents.transform_kinds == ("static",) and contents.flow_frames == 0
    assert contents.warning == (
        f"{path}: 1 of 2 frame spacing(s) far from 0.1 s (from 0.1 s to 0.2 s); the metrics take each pair's "
        "own spacing"
    )
    empty = scene_file(tmp_path / "empty.h5", {})
    assert scene_contents(empty) == SceneContents(empty, 0, 0, 0, False, 0, (), False, None)
    flat = scene_file(tmp_path / "flat.h5", {"0": {"lidar": np.zeros(8, np.float32), "pose": POSE}})
    assert scene_contents(flat).lidar_columns == 0


def test_a_bad_transform_kind_is_refused_by_the_statement_too(tmp_path):
    path = scene_file(
        tmp_path / "s.h5",
        {"0": {"lidar": lidar(4), "pose": POSE, "radar": RADAR}},
        {"0": {"radar_tf_kind": "x"}},
    )
    assert (
        error(scene_contents, path)
        == f"{path}:0: attribute `radar_tf_kind` is 'x'; allowed: per_sweep, static"
    )


def contents(**fields) -> SceneContents:
    base = dict(
        path=Path("s.h5"),
        n_frames=3,
        flow_frames=2,
        lidar_columns=4,
        lidar_dt=True,
        radar_frames=0,
        transform_kinds=(),
        simulated=False,
    )
    return SceneContents(**(base | fields))


def test_the_statement_word_by_word():
    no_radar = "no radar: stages 1-4 see no detections, so no point can be flagged dynamic"
    stage_missing = "simulator-truth stage metrics missing"
    assert contents().describe() == (
        "s.h5: 3 frames, OpenSceneFlow-converted (lidar x y z intensity, no radar); "
        f"{no_radar}; flow metrics on the 2 of 2 pair(s) whose first frame has ground-truth flow; "
        f"{stage_missing}"
    )
    assert contents(lidar_columns=6, flow_frames=3, lidar_dt=False).describe() == (
        "s.h5: 3 frames, DoGFlow-preprocessed (lidar x y z intensity id dt, radar keys); "
        f"{no_radar}; flow metrics on the 2 of 2 pair(s) whose first frame has ground-truth flow; "
        f"{stage_missing}; no per-point lidar times (lidar_dt taken as 0)"
    )
    radar = contents(radar_frames=2, transform_kinds=("per_sweep", "static"), flow_frames=0, n_frames=1)
    assert radar.describe() == (
        "s.h5: 1 frames, DoGFlow-preprocessed (lidar x y z intensity id dt, radar keys); "
        "radar on 2 frame(s), transforms per_sweep/static; no ground-truth flow: no flow metrics; "
        f"{stage_missing}"
    )
    simulated = contents(
        simulated=True, radar_frames=3, transform_kinds=("static",), n_frames=0, flow_frames=1
    )
    assert simulated.describe() == (
        "s.h5: 0 frames, simulated (exact truth on every frame, `sim_` keys); "
        "radar on 3 frame(s), transforms static; flow metrics on the 0 of 0 pair(s) whose first frame has "
        "ground-truth flow; stage metrics against exact truth"
    )
    warned = contents(warning="far", lidar_dt=False)
    assert warned.describe().endswith(
        f"{stage_missing}; no per-point lidar times (lidar_dt taken as 0)\nwarning: far"
    )
    assert contents(warning="far").describe().endswith(f"{stage_missing}\nwarning: far")


def test_iter_frames_reads_in_time_order_and_checks_the_times_first(tmp_path):
    frames = {
        name: {"lidar": lidar(4), "pose": POSE}
        for name in ("0000000000000200", "0000000000000100", "0000000000000300")
    }
    path = scene_file(tmp_path / "s.h5", frames)
    assert [f.timestamp_us for f in iter_frames(path)] == [100, 200, 300]
    bad = scene_file(tmp_path / "b.h5", frames | {"meta": {"lidar": lidar(4), "pose": POSE}})
    with pytest.raises(InputError) as info:
        next(iter_frames(bad))
    assert str(info.value) == f"{bad}: group 'meta' is not a frame; frame groups are named by µs timestamps"


def test_the_statement_refuses_a_group_that_is_not_a_frame_naming_the_file(tmp_path):
    path = scene_file(tmp_path / "s.h5", {"0": {"lidar": lidar(4), "pose": POSE}, "notes": {}})
    assert error(scene_contents, path) == (
        f"{path}: group 'notes' is not a frame; frame groups are named by µs timestamps"
    )
