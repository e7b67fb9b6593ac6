"""Mutation survivors of dogflow/h5io.py, writing: the writer's lock (its file, pid, take-over and retry),
resuming and discarding partial files, the ordered final pass (no object times in the bytes), the frame
interval `write_scene` derives, and the copies `add_datasets` makes (mode, temporaries, errors)."""

import logging
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from test_h5io import make_frame

import dogflow.h5io as h5io
from dogflow.errors import InputError
from dogflow.h5io import (
    SceneWriter,
    WriterLock,
    add_datasets,
    check_writable,
    copy_with_datasets,
    read_scene,
    remove_stale_temporaries,
    write_ordered,
    write_scene,
)


def error(call, *args):
    with pytest.raises(InputError) as info:
        call(*args)
    return str(info.value)


def test_the_lock_file_holds_the_writers_pid_and_goes_with_release(tmp_path):
    target = tmp_path / "s.h5"
    old = os.umask(0o022)
    try:
        lock = WriterLock(target)
    finally:
        os.umask(old)
    path = tmp_path / "s.h5.lock"
    assert lock.path == path and path.read_text() == f"{os.getpid()}\n"
    assert path.stat().st_mode & 0o777 == 0o644
    assert error(WriterLock, target) == (
        f"{target}: another writer (pid {os.getpid()}) is writing it (lock {path}); "
        "wait for it to finish or stop it"
    )
    lock.release()
    assert not path.exists()
    lock.release()  # a second release is a no-op
    lock = WriterLock(target)
    path.unlink()  # someone removed the lock file meanwhile: release still succeeds
    lock.release()


def test_a_locked_empty_lock_file_names_an_unknown_holder(tmp_path):
    import fcntl

    target = tmp_path / "s.h5"
    fd = os.open(tmp_path / "s.h5.lock", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert "another writer (pid ?) is writing it" in error(WriterLock, target)
    finally:
        os.close(fd)


def test_a_stale_lock_is_taken_over_with_one_warning_and_rewritten(tmp_path, caplog):
    target = tmp_path / "s.h5"
    (tmp_path / "s.h5.lock").write_bytes(b"123456789012345\n")  # longer than any pid of ours
    with caplog.at_level(logging.WARNING, logger="dogflow.h5io"):
        lock = WriterLock(target)
    records = [(r.name, r.levelno, r.getMessage()) for r in caplog.records]
    assert records == [
        (
            "dogflow.h5io",
            logging.WARNING,
            f"{target}: took over the lock of writer pid 123456789012345, which is gone",
        )
    ]
    assert (tmp_path / "s.h5.lock").read_bytes() == f"{os.getpid()}\n".encode()
    lock.release()
    (tmp_path / "s.h5.lock").write_bytes(b"\xff\n")  # not utf-8: replaced, not an exception
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="dogflow.h5io"):
        WriterLock(target).release()
    assert "writer pid \ufffd, which is gone" in caplog.text


def test_a_lock_file_replaced_under_every_try_is_given_up_after_ten(tmp_path, monkeypatch):
    opened = []

    class ReplacingOs:
        """os, but the lock file is gone again after every open (as when a holder unlinks it)."""

        def __getattr__(self, name):
            return getattr(os, name)

        def open(self, *args):
            fd = os.open(*args)
            opened.append(fd)
            return fd

        def stat(self, path):
            raise FileNotFoundError(path)

    monkeypatch.setattr(h5io, "os", ReplacingOs())
    target = tmp_path / "s.h5"
    assert error(WriterLock, target) == (
        f"{target}: could not take the lock {tmp_path / 's.h5.lock'}; another writer keeps replacing it"
    )
    assert len(opened) == 10
    for fd in opened:  # every try closed its descriptor
        with pytest.raises(OSError):
            os.fstat(fd)


def test_a_writer_that_fails_to_open_releases_its_lock(tmp_path):
    path = tmp_path / "s.h5"
    with pytest.raises(TypeError):
        SceneWriter(path, run_key="A", attrs={"scenario": object()})  # type: ignore[dict-item]
    assert not (tmp_path / "s.h5.lock").exists()
    SceneWriter(path, run_key="A").abort()


def test_the_output_folder_is_made_with_its_parents(tmp_path):
    path = tmp_path / "a" / "b" / "c" / "s.h5"
    with SceneWriter(path, run_key="A") as writer:
        writer.write(make_frame(0))
    assert read_scene(path)[0].timestamp_us == 0
    with SceneWriter(path, run_key="B") as writer:  # the folder exists now
        writer.write(make_frame(1))
    assert [f.timestamp_us for f in read_scene(path)] == [100_000]


def test_a_damaged_partial_file_is_discarded(tmp_path):
    (tmp_path / "s.h5.partial").write_bytes(b"not hdf5: a crash during the first write")
    with SceneWriter(tmp_path / "s.h5", run_key="A") as writer:
        assert not writer.has(0)
        writer.write(make_frame(0))
    assert [f.timestamp_us for f in read_scene(tmp_path / "s.h5")] == [0]


def test_a_half_written_group_is_dropped_on_resume_and_a_complete_one_kept(tmp_path):
    path = tmp_path / "s.h5"
    writer = SceneWriter(path, run_key="K", attrs={"scenario": "toml", "seed": "7"})
    writer.write(make_frame(0))
    writer.write(make_frame(1))
    writer.abort()
    with h5py.File(tmp_path / "s.h5.partial", "a") as f:
        assert f.attrs["run_key"] == "K" and f.attrs["scenario"] == "toml"
        assert bool(f[f"{0:016d}"].attrs["complete"]) and bool(f[f"{100_000:016d}"].attrs["complete"])
        del f[f"{100_000:016d}"].attrs["complete"]  # as if the crash came before the flag
    writer = SceneWriter(path, run_key="K", attrs={"scenario": "toml", "seed": "7"})
    assert writer.has(0) and not writer.has(100_000)
    writer.write(make_frame(0))  # written again: replaces the group
    writer.write(make_frame(2))
    final = writer.close()
    assert final == path and sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]
    with h5py.File(path) as f:
        assert dict(f.attrs) == {"frame_count": 2, "run_key": "K", "scenario": "toml", "seed": "7"}
        assert list(f) == [f"{0:016d}", f"{200_000:016d}"]
        assert dict(f[f"{0:016d}"].attrs) == {"complete": True, "radar_tf_kind": "static"}


def test_leaving_the_writer_on_an_exception_keeps_the_partial_file(tmp_path):
    path = tmp_path / "s.h5"
    with pytest.raises(RuntimeError), SceneWriter(path, run_key="K") as writer:
        writer.write(make_frame(0))
        raise RuntimeError("interrupted")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5.partial"]
    with SceneWriter(path, run_key="K") as writer:
        assert writer.has(0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]


def time_stamps_in(data: bytes, start: int, end: int) -> bool:
    """Whether the bytes hold an HDF5 object time (uint32 seconds) between `start` and `end`."""
    return any(struct.pack("<I", t) in data for t in range(start - 1, end + 2))


def test_the_ordered_copy_is_sorted_counted_and_holds_no_object_times(tmp_path):
    src, dst = tmp_path / "src.h5", tmp_path / "dst.h5"
    start = int(time.time())
    with h5py.File(src, "w") as f:
        f.attrs["zeta"], f.attrs["alpha"] = "z", "a"
        for name in ("0000000000000300", "100", "0000000000000200"):
            g = f.create_group(name)
            g.create_dataset("b", data=np.arange(3), track_times=True)  # times in the source's bytes
            g["a"] = np.ones(2)
            g.attrs["y"], g.attrs["x"] = 1, 2
    write_ordered(src, dst)
    end = int(time.time())
    assert not time_stamps_in(dst.read_bytes(), start, end) and time_stamps_in(src.read_bytes(), start, end)
    with h5py.File(dst) as f:
        assert list(f.attrs) == ["alpha", "frame_count", "zeta"] and f.attrs["frame_count"] == 3
        assert list(f) == ["0000000000000200", "0000000000000300", "100"]  # h5py lists names sorted
        g = f["100"]
        assert list(g.attrs) == ["x", "y"] and list(g) == ["a", "b"]
        np.testing.assert_array_equal(g["b"][()], [0, 1, 2])


def test_a_failed_ordered_copy_leaves_no_destination(tmp_path):
    junk, dst = tmp_path / "junk.h5", tmp_path / "dst.h5"
    junk.write_bytes(b"no hdf5")
    with pytest.raises(OSError) as info:
        write_ordered(junk, dst)
    assert not isinstance(info.value, FileNotFoundError) and not dst.exists()
    src = tmp_path / "nested.h5"
    with h5py.File(src, "w") as f:
        f.create_group("0").create_group("inner")  # a group where datasets belong: fails midway
    with pytest.raises((TypeError, AttributeError)):  # a group is not sliced like a dataset
        write_ordered(src, dst)
    assert not dst.exists()


def test_write_scene_takes_the_median_frame_spacing_for_radar_flow_raw(tmp_path):
    frames = [make_frame(k) for k in range(4)]
    stamps = [0, 50_000, 100_000, 250_000]  # spacings 0.05, 0.05, 0.15 s: median 0.05 s
    frames = [type(f)(**{**f.__dict__, "timestamp_us": t}) for f, t in zip(frames, stamps, strict=True)]
    path = write_scene(tmp_path / "s.h5", frames)
    with h5py.File(path) as f:
        raw = f[f"{250_000:016d}"]["radar_flow_raw"][()]
        assert str(f.attrs["run_key"]).startswith("write_scene ")
    np.testing.assert_array_equal(raw, (frames[3].radar.vrel_mps * 0.05).astype(np.float32))
    one = write_scene(tmp_path / "one.h5", frames[:1])  # one frame: the nominal 0.1 s
    with h5py.File(one) as f:
        np.testing.assert_array_equal(
            f[f"{0:016d}"]["radar_flow_raw"][()], (frames[0].radar.vrel_mps * 0.1).astype(np.float32)
        )
    with h5py.File(write_scene(tmp_path / "two.h5", frames[:1])) as f, h5py.File(one) as g:
        assert f.attrs["run_key"] != g.attrs["run_key"]  # every call its own run: never resumed


def dead_pid() -> int:
    proc = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, check=True
    )
    return int(proc.stdout)


def test_only_temporaries_of_gone_writers_are_removed(tmp_path):
    dst = tmp_path / "s_dogflow.h5"
    gone = dead_pid()
    stale = tmp_path / f".s_dogflow.h5.{gone}.abc123.adding"
    mine = tmp_path / f".s_dogflow.h5.{os.getpid()}.xyz.adding"
    odd = tmp_path / ".s_dogflow.h5.x12.adding"
    other = tmp_path / f".t.h5.{gone}.abc.adding"
    for p in (stale, mine, odd, other):
        p.write_bytes(b"")
    assert remove_stale_temporaries(dst) == [stale]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in (mine, odd, other))
    assert h5io._pid_alive(os.getpid()) and not h5io._pid_alive(gone)


def test_check_writable_makes_the_folder_and_leaves_nothing(tmp_path):
    folder = tmp_path / "x" / "y"
    check_writable(folder)
    assert folder.is_dir() and list(folder.iterdir()) == []
    check_writable(folder)  # exists already
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert error(check_writable, blocker / "out") == (
        f"{blocker / 'out'}: cannot write there (Not a directory); choose a writable --out"
    )


def small_scene(path: Path) -> Path:
    return write_scene(path, [make_frame(0, n=4, m=2), make_frame(1, n=4, m=2)], attrs={"scenario": "s"})


def test_a_copy_with_datasets_gets_the_usual_file_mode_and_keeps_the_source(tmp_path, monkeypatch):
    src = small_scene(tmp_path / "s.h5")
    before = src.read_bytes()
    name = f"{100_000:016d}"
    temporaries = []
    copy = h5io._copy_adding

    def copy_and_record(source, tmp, arrays):
        temporaries.append(tmp)
        copy(source, tmp, arrays)

    monkeypatch.setattr(h5io, "_copy_adding", copy_and_record)
    old = os.umask(0o022)
    try:
        assert h5io._umask() == 0o022 and os.umask(0o022) == 0o022  # read without changing it
        out = copy_with_datasets(
            src, tmp_path / "out.h5", {name: {"dogflow": np.full((4, 3), 0.5, np.float32)}}
        )
    finally:
        os.umask(old)
    (tmp,) = temporaries  # beside the output, named so that a later run recognises a killed one's
    assert (
        tmp.parent == tmp_path and tmp.name.startswith(f".out.h5.{os.getpid()}.") and tmp.suffix == ".adding"
    )
    assert out == tmp_path / "out.h5" and out.stat().st_mode & 0o777 == 0o644
    assert src.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.h5", "s.h5"]
    with h5py.File(out) as f, h5py.File(src) as g:
        assert dict(f.attrs) == dict(g.attrs) and list(f) == list(g)
        np.testing.assert_array_equal(f[name]["dogflow"][()], np.full((4, 3), 0.5))
        np.testing.assert_array_equal(f[name]["lidar"][()], g[name]["lidar"][()])
        assert "dogflow" not in f[f"{0:016d}"]


def test_add_datasets_replaces_a_dataset_in_place(tmp_path):
    path = small_scene(tmp_path / "s.h5")
    name = f"{0:016d}"
    add_datasets(path, {name: {"flow": np.zeros((4, 3), np.float64), "extra": np.arange(4)}})
    with h5py.File(path) as f:
        assert f[name]["flow"].dtype == np.float64 and not f[name]["flow"][()].any()
        np.testing.assert_array_equal(f[name]["extra"][()], np.arange(4))
    assert error(add_datasets, path, {"42": {"b": np.ones(1), "a": np.ones(1)}}) == (
        f"{path}: no frame group '42' to add ['a', 'b'] to"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]


def test_a_copy_that_cannot_be_written_is_one_error(tmp_path):
    src = small_scene(tmp_path / "s.h5")
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert error(copy_with_datasets, src, blocker / "out.h5", {}) == (
        f"{blocker / 'out.h5'}: cannot write the results there (Not a directory)"
    )
    bad = {f"{0:016d}": {"dogflow": np.array([object()])}}
    message = error(copy_with_datasets, src, tmp_path / "out.h5", bad)
    assert message.startswith(f"{src}: cannot be copied with the estimates, the file is damaged (")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "s.h5"]


def test_asking_whether_a_writer_lives_sends_it_no_signal(tmp_path, monkeypatch):
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        assert h5io._pid_alive(child.pid)
        with pytest.raises(subprocess.TimeoutExpired):
            child.wait(timeout=0.5)  # still running: signal 0 only probes
    finally:
        child.kill()
        child.wait()

    class OtherUsersOs:
        """os, but every pid belongs to another user (kill refused)."""

        def __getattr__(self, name):
            return getattr(os, name)

        def kill(self, pid, sig):
            raise PermissionError(pid)

    monkeypatch.setattr(h5io, "os", OtherUsersOs())
    assert h5io._pid_alive(12345)  # a process we may not signal exists


def test_the_write_check_is_made_inside_the_folder(tmp_path, monkeypatch):
    made = []
    mkstemp = h5io.tempfile.mkstemp

    def recording_mkstemp(**kwargs):
        fd, name = mkstemp(**kwargs)
        made.append(Path(name))
        return fd, name

    monkeypatch.setattr(h5io.tempfile, "mkstemp", recording_mkstemp)
    check_writable(tmp_path / "out")
    (name,) = made
    assert name.parent == tmp_path / "out" and not name.exists()


def test_a_temporary_removed_meanwhile_by_another_run_is_no_error(tmp_path, monkeypatch):
    dst = tmp_path / "s_dogflow.h5"
    stale = tmp_path / ".s_dogflow.h5.4242.abc.adding"
    stale.write_bytes(b"")

    def gone_and_removed_by_another_run(pid):
        stale.unlink()  # the other run cleans it between our glob and our unlink
        return False

    monkeypatch.setattr(h5io, "_pid_alive", gone_and_removed_by_another_run)
    assert remove_stale_temporaries(dst) == [stale]
