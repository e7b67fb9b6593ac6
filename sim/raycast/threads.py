"""Row-split work on the caster's threads: the compiled per-ray kernels release the GIL (nogil), so a pass
over N independent rows runs as THREADS slices at once, the first on the calling thread. Each row's result
does not depend on the slice it falls in, so the split changes no bit. The pool's workers never wait on the
pool, so callers on several threads at once cannot deadlock it. A forked child (the sweep's workers) gets
a pool of its own: the parent's worker threads do not exist there."""

from __future__ import annotations

import itertools
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import numpy as np

T = TypeVar("T")

THREADS = 2
MIN_ROWS_PER_THREAD = 8_000  # below this, handing a slice to another thread costs more than it saves
_POOL: ThreadPoolExecutor | None = None
_POOL_PID = -1  # the process that made _POOL
_POOL_LOCK = threading.Lock()


def _pool() -> ThreadPoolExecutor:
    global _POOL, _POOL_PID
    with _POOL_LOCK:
        if _POOL is None or os.getpid() != _POOL_PID:
            _POOL, _POOL_PID = ThreadPoolExecutor(max_workers=THREADS - 1), os.getpid()
        return _POOL


def row_cuts(n: int, min_rows: int = MIN_ROWS_PER_THREAD) -> list[tuple[int, int]]:
    """Slices (lo, hi) covering rows 0..n in order: THREADS equal ones, or one where n < 2 min_rows."""
    if n < 2 * min_rows:
        return [(0, n)]
    cuts = np.linspace(0, n, THREADS + 1).astype(int).tolist()
    return list(itertools.pairwise(cuts))


def in_slices(work: Callable[[int, int], T], cuts: list[tuple[int, int]]) -> list[T]:
    """work(a, b) for every pair of `cuts` (row slices lo, hi, or a share and the number of shares), the
    first on the calling thread; results in order."""
    futures = [_pool().submit(work, lo, hi) for lo, hi in cuts[1:]]
    first = work(*cuts[0])
    return [first] + [f.result() for f in futures]
