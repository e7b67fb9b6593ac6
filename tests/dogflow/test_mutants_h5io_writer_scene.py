"""Mutation survivors of dogflow/h5io.py's `write_scene`: two frames already give the frame interval
(their one spacing), and the file attributes passed are written."""

import dataclasses

import h5py
import numpy as np
from test_h5io import make_frame

from dogflow.h5io import write_scene


def test_two_frames_give_their_own_spacing_for_radar_flow_raw(tmp_path):
    frames = [dataclasses.replace(make_frame(k), timestamp_us=t) for k, t in enumerate((0, 50_000))]
    path = write_scene(tmp_path / "s.h5", frames)
    with h5py.File(path) as f:
        raw = f[f"{50_000:016d}"]["radar_flow_raw"][()]
    np.testing.assert_array_equal(raw, (frames[1].radar.vrel_mps * 0.05).astype(np.float32))


def test_the_file_attributes_passed_are_written(tmp_path):
    path = write_scene(tmp_path / "s.h5", [make_frame(0)], attrs={"scenario": "a.toml", "seed": "7"})
    with h5py.File(path) as f:
        assert set(f.attrs) == {"frame_count", "run_key", "scenario", "seed"}
        assert (f.attrs["scenario"], f.attrs["seed"], f.attrs["frame_count"]) == ("a.toml", "7", 1)
