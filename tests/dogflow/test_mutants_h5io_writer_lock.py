"""Mutation survivors of dogflow/h5io.py's writer lock: what a held or stale lock file names (its first 64
bytes, undecodable bytes replaced) and a lock on file descriptor 0 (a writer started with stdin closed)."""

import fcntl
import logging
import os

import pytest

from dogflow.errors import InputError
from dogflow.h5io import WriterLock


def refusal(target) -> str:
    with pytest.raises(InputError) as info:
        WriterLock(target)
    return str(info.value)


def held_lock_holding(tmp_path, content: bytes) -> int:
    """A lock file beside `tmp_path/s.h5` holding `content`, flock'ed by another descriptor (returned)."""
    fd = os.open(tmp_path / "s.h5.lock", os.O_RDWR | os.O_CREAT)
    os.write(fd, content)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    return fd


def test_a_held_lock_names_the_first_64_bytes_of_its_holder(tmp_path):
    target = tmp_path / "s.h5"
    fd = held_lock_holding(tmp_path, b"1234567890" * 7)  # 70 digits: more than any pid
    try:
        message = refusal(target)
    finally:
        os.close(fd)
    assert message == (
        f"{target}: another writer (pid {'1234567890' * 6}1234) is writing it (lock {target}.lock); "
        "wait for it to finish or stop it"
    )


def test_a_held_lock_with_undecodable_bytes_names_them_replaced(tmp_path):
    target = tmp_path / "s.h5"
    fd = held_lock_holding(tmp_path, b"12\xff34\n")
    try:
        message = refusal(target)
    finally:
        os.close(fd)
    assert message.startswith(f"{target}: another writer (pid 12\ufffd34) is writing it")


def test_a_stale_lock_is_named_by_its_first_64_bytes(tmp_path, caplog):
    target = tmp_path / "s.h5"
    (tmp_path / "s.h5.lock").write_bytes(b"9876543210" * 7)
    with caplog.at_level(logging.WARNING, logger="dogflow.h5io"):
        lock = WriterLock(target)
    lock.release()
    assert [r.getMessage() for r in caplog.records] == [
        f"{target}: took over the lock of writer pid {'9876543210' * 6}9876, which is gone"
    ]


def test_a_lock_on_descriptor_zero_is_released(tmp_path):
    """A writer started with stdin closed gets descriptor 0 for its lock: release must still free it."""
    target = tmp_path / "s.h5"
    saved = os.dup(0)
    os.close(0)
    try:
        lock = WriterLock(target)  # the lowest free descriptor: 0
        assert lock._fd == 0
        lock.release()
        assert not (tmp_path / "s.h5.lock").exists()
        with pytest.raises(OSError):
            os.fstat(0)  # closed by release
    finally:
        os.dup2(saved, 0)
        os.close(saved)
    WriterLock(target).release()  # and the output is free for the next writer


def test_a_second_release_closes_no_other_descriptor(tmp_path):
    """After release the lock's descriptor number is free for reuse; a second release must leave alone both
    the file that reuses it and every standard descriptor (here stdout, pointed at a file of ours)."""
    saved = os.dup(1)
    with open(tmp_path / "stdout", "w") as stdout:
        os.dup2(stdout.fileno(), 1)
    try:
        lock = WriterLock(tmp_path / "s.h5")
        lock.release()
        reuser = os.open(tmp_path / "other", os.O_RDWR | os.O_CREAT)
        try:
            lock.release()
            os.fstat(reuser)  # still open
            os.fstat(1)
        finally:
            os.close(reuser)
    finally:
        os.dup2(saved, 1)
        os.close(saved)
