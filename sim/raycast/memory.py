"""Keep freed memory mapped, so that a frame's arrays reuse the pages of the frame before.

A lidar frame of the TruckScenes-like rig allocates and frees ~30 MB of arrays of 0.1-7 MB (rays, hits,
the backend's outputs, detection and truth). glibc's malloc serves those by mmap or returns them to the
kernel when freed (its trim and mmap thresholds), so every frame faults its pages in again, one 4 KiB
page at a time: ~8000 faults a frame, ~3.5 us each on these machines, a tenth of the frame
(benchmarks/bench_lidar.py). Raising both thresholds makes malloc keep the pages (resident memory stays
at the largest frame's, as it would with a buffer pool), and changes no value anywhere.
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 32 << 20  # glibc's largest: allocations above it are mapped and unmapped each time
TRIM_THRESHOLD_BYTES = 1 << 30  # free memory at the heap's top kept, up to this much

ENABLED = True  # off: malloc's defaults (to measure what this saves)
_done = False


def retain_freed_memory() -> bool:
    """Set malloc's thresholds once per process (a fork inherits them); False where the C library has no
    mallopt (not glibc): nothing changes there."""
    global _done
    if _done or not ENABLED:
        return _done
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c")).mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _done = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    )
    return _done
