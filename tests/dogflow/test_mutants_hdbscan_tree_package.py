"""The two halves of the compiled HDBSCAN against the `hdbscan` package, each on its own: the spanning tree
equals the one the package's fit keeps (`single_linkage_tree_`), and the extraction of the package's own
tree gives the package's labels, with non-default settings so that a setting dropped or changed differs."""

from __future__ import annotations

import hdbscan
import numpy as np
import pytest

from dogflow.stages.hdbscan_boruvka import package_single_linkage
from dogflow.stages.hdbscan_tree import labels_from_linkage


def single_linkage(x: np.ndarray, ms: int) -> np.ndarray | None:
    """The package's approximate tree through the module's helper (what the stage's reference reads)."""
    return package_single_linkage(x, ms, approximate=True)


def _fit(x: np.ndarray, mcs: int, ms: int | None, eps: float) -> hdbscan.HDBSCAN:
    return hdbscan.HDBSCAN(
        min_cluster_size=mcs, min_samples=ms, cluster_selection_epsilon=eps, core_dist_n_jobs=1
    ).fit(x)


def _scene(seed: int) -> np.ndarray:
    """Three blobs of different spread, a sparse one and uniform clutter (200 points, 3-D)."""
    rng = np.random.default_rng(seed)
    return np.vstack(
        [
            rng.normal([0.0, 0.0, 1.0], 0.4, (80, 3)),
            rng.normal([7.0, 0.0, 1.0], 0.2, (50, 3)),
            rng.normal([-5.0, 6.0, 1.0], 1.0, (40, 3)),
            rng.uniform(-12.0, 12.0, (30, 3)),
        ]
    )


@pytest.mark.parametrize("ms", [1, 4, 11])
def test_the_spanning_tree_is_the_one_the_package_fit_keeps(ms):
    x = _scene(ms)
    expected = _fit(x, 5, ms, 0.0).single_linkage_tree_.to_numpy()
    got = single_linkage(x, ms)
    assert got is not None and got.dtype == np.float64
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("n", [2, 3, 6])
def test_a_min_samples_above_the_input_size_is_clamped_as_the_package_does(n):
    """min_samples 9 on n <= 6 points: the package uses min(n - 1, 9)."""
    x = _scene(0)[:: 200 // n][:n]
    np.testing.assert_array_equal(single_linkage(x, 9), _fit(x, 2, 9, 0.0).single_linkage_tree_.to_numpy())


@pytest.mark.parametrize(("mcs", "eps"), [(3, 0.0), (7, 0.0), (7, 0.6), (12, 1.5), (40, 0.3)])
def test_the_extraction_of_the_packages_tree_gives_the_packages_labels(mcs, eps):
    x = _scene(mcs)
    fit = _fit(x, mcs, 4, eps)
    labels = labels_from_linkage(fit.single_linkage_tree_.to_numpy(), mcs, eps)
    assert labels.dtype == np.int64 and labels.shape == (len(x),)
    np.testing.assert_array_equal(labels, fit.labels_)


def test_the_extraction_reads_size_and_epsilon_given_as_other_numbers():
    """min_cluster_size as a numpy integer and ε as an int: the same labels as the package's."""
    x = _scene(3)
    fit = _fit(x, 6, 4, 1.0)
    labels = labels_from_linkage(fit.single_linkage_tree_.to_numpy(), np.int32(6), 1)
    np.testing.assert_array_equal(labels, fit.labels_)


def test_the_tree_is_the_approximate_one_the_package_builds():
    """On this input the exact minimum spanning tree orders the merges differently from the approximate
    Boruvka tree the package's fit uses (checked here), and single_linkage is the package's."""
    from hdbscan.hdbscan_ import _hdbscan_boruvka_kdtree

    x = np.random.default_rng(34).normal(0.0, 3.0, (300, 3))
    expected = _fit(x, 5, 9, 0.0).single_linkage_tree_.to_numpy()
    exact, _ = _hdbscan_boruvka_kdtree(x, min_samples=9, metric="euclidean", approx_min_span_tree=False)
    assert not np.array_equal(exact, expected)
    np.testing.assert_array_equal(single_linkage(x, 9), expected)
