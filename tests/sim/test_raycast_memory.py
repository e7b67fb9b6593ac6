"""The caster keeps freed memory mapped: a frame's arrays reuse the pages of the frame before
(sim.raycast.memory). Each case runs in a fresh interpreter, so nothing the suite allocated before, and
no earlier setting, can make it pass."""

import platform
import subprocess
import sys

import pytest

# A frame-like pattern: 30 arrays of 0.1-7 MB allocated, each page written, freed; six frames. The minor
# page faults of the last five frames are printed.
FRAMES = """
import resource, sys
import numpy as np
import sim.raycast.memory as memory
memory.ENABLED = sys.argv[1] == "on"
print(memory.retain_freed_memory())
sizes = np.linspace(0.1e6, 7e6, 30).astype(int)
faults = []
for frame in range(6):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    arrays = [np.empty(n, np.uint8) for n in sizes]
    for a in arrays:
        a[::4096] = 1
    del arrays
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(sum(faults[1:]))
"""


def _run(setting: str) -> tuple[bool, int]:
    out = subprocess.run(
        [sys.executable, "-c", FRAMES, setting], capture_output=True, text=True, check=True
    ).stdout.split()
    return out[0] == "True", int(out[1])


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt's thresholds are glibc's")
def test_frames_after_the_first_fault_no_pages_in_with_the_setting_and_many_without():
    pages = int(sum(range(100_000, 7_000_001, (7_000_000 - 100_000) // 29)) / 4096)  # ~26,000 a frame
    applied, kept = _run("on")
    if not applied:
        pytest.skip("mallopt refused the thresholds (another allocator in front of glibc's)")
    unset, defaults = _run("off")
    assert not unset
    assert kept < 0.01 * 5 * pages  # every page of frames 2-6 reused
    assert defaults > 0.05 * 5 * pages  # glibc's defaults hand them back and fault them in again
