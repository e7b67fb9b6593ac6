"""Mutation survivors of dogflow/h5io.py's writer: the ordered final pass lays the frames into the bytes in
time order (not name order), and a final copy left by a crash inside `close()` is reclaimed by the next."""

import h5py
import numpy as np
from test_h5io import make_frame

from dogflow.h5io import SceneWriter, read_scene, write_ordered


def test_the_ordered_copy_lays_the_frames_into_the_file_in_time_order(tmp_path):
    """Unpadded `100` is the earliest frame but sorts last by name: its group header and datasets come first
    in the copy's bytes, then 200's, then 300's (h5py lists names sorted, so only the addresses tell)."""
    src, dst = tmp_path / "src.h5", tmp_path / "dst.h5"
    with h5py.File(src, "w") as f:
        for name in ("0000000000000300", "100", "0000000000000200"):
            g = f.create_group(name)
            g["a"], g["b"] = np.arange(4.0), np.ones(3)
    write_ordered(src, dst)
    in_time_order = ["100", "0000000000000200", "0000000000000300"]
    with h5py.File(dst) as f:
        headers = [h5py.h5o.get_info(f[name].id).addr for name in in_time_order]
        data = [f[name][key].id.get_offset() for name in in_time_order for key in ("a", "b")]
    assert headers == sorted(headers) and len(set(headers)) == 3
    assert data == sorted(data) and len(set(data)) == 6


def test_a_final_copy_left_by_a_crash_in_close_is_reclaimed(tmp_path):
    """A crash between the ordered pass and the rename leaves `s.h5.partial.final` beside the partial file;
    the next writer's close overwrites it and moves it into place, so only `s.h5` remains."""
    path = tmp_path / "s.h5"
    writer = SceneWriter(path, run_key="K")
    writer.write(make_frame(0))
    writer.abort()
    (tmp_path / "s.h5.partial.final").write_bytes(b"half an ordered copy")
    with SceneWriter(path, run_key="K") as writer:
        writer.write(make_frame(1))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]
    assert [f.timestamp_us for f in read_scene(path)] == [0, 100_000]
