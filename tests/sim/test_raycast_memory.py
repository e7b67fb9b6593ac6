"""The caster keeps freed memory mapped: arrays reuse the pages of the last ones (sim.raycast.memory)."""

import resource
import sys

import numpy as np
import pytest

from sim.raycast.memory import retain_freed_memory


def _faults_of_touching(n_bytes: int) -> int:
    """Minor page faults of allocating n_bytes, writing one byte per 4 KiB page and freeing it."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.empty(n_bytes, np.uint8)
    a[::4096] = 1
    del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_an_array_freed_and_allocated_again_faults_no_page_in_again():
    assert retain_freed_memory()
    n_bytes = 20 << 20  # above malloc's default (dynamic) mmap threshold, below the one set
    _faults_of_touching(n_bytes)  # the heap grows once
    assert _faults_of_touching(n_bytes) < 0.01 * n_bytes / 4096  # 5120 pages: all reused, none faulted
