"""The caster's row slices (sim.raycast.threads): they cover every row once in order, results come back in
slice order, and the work of a split really runs on a second thread."""

import threading

import numpy as np

from sim.raycast.threads import MIN_ROWS_PER_THREAD, THREADS, in_slices, row_cuts


def test_row_cuts_cover_every_row_once_in_order():
    for n in (0, 1, 2 * MIN_ROWS_PER_THREAD - 1, 2 * MIN_ROWS_PER_THREAD, 283_137):
        cuts = row_cuts(n)
        assert len(cuts) == (1 if n < 2 * MIN_ROWS_PER_THREAD else THREADS)
        covered = np.concatenate([np.arange(lo, hi) for lo, hi in cuts])
        np.testing.assert_array_equal(covered, np.arange(n))
    assert row_cuts(20, 7) == [(0, 10), (10, 20)]  # a smaller minimum: the chunk tables' super-chunks


def test_in_slices_returns_results_in_order_from_two_threads():
    seen: list[tuple[int, int, int]] = []
    barrier = threading.Barrier(THREADS, timeout=10)  # passes only if the slices run at the same time

    def work(lo: int, hi: int) -> int:
        barrier.wait()
        seen.append((lo, hi, threading.get_ident()))
        return hi - lo

    cuts = row_cuts(100_000)
    assert in_slices(work, cuts) == [hi - lo for lo, hi in cuts]
    assert len({ident for *_, ident in seen}) == THREADS
    assert threading.get_ident() in {ident for *_, ident in seen}  # the first slice: the calling thread


def test_a_forked_child_after_the_parent_used_the_pool_still_splits():
    """The sweep forks its workers: a child must not hand slices to the parent's (absent) pool thread."""
    import multiprocessing

    cuts = row_cuts(100_000)
    assert in_slices(lambda lo, hi: hi - lo, cuts) == [50_000, 50_000]  # the parent's pool has a thread now
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        result = pool.apply_async(in_slices, (_width, cuts))
        assert result.get(timeout=30) == [50_000, 50_000]


def _width(lo: int, hi: int) -> int:
    return hi - lo
