"""Stage 8 with the reference extraction (`extraction="package"`): the labels are `hdbscan.HDBSCAN`'s own
with every setting passed (non-default here, so a dropped or changed setting differs), for scope "all"
(docs/testing.md, mutation testing)."""

from collections import OrderedDict

import hdbscan
import numpy as np
import pytest

import dogflow.stages.lidar_clustering as lc
from dogflow.config import LidarClusteringConfig


def _points() -> np.ndarray:
    rng = np.random.default_rng(12)
    return np.vstack(
        [
            rng.normal([0.0, 0.0, 1.0], 0.3, (70, 3)),
            rng.normal([5.0, 1.0, 1.0], 0.5, (45, 3)),
            rng.normal([-6.0, 4.0, 1.0], 0.1, (9, 3)),  # a cluster at min_cluster_size 5, noise at 10
            rng.uniform(-10.0, 10.0, (40, 3)),
        ]
    )


@pytest.mark.parametrize(("mcs", "ms", "eps"), [(10, 3, 0.0), (10, None, 0.0), (4, 2, 4.0)])
def test_package_extraction_labels_are_the_packages_with_every_setting(monkeypatch, mcs, ms, eps):
    monkeypatch.setattr(lc, "_MEMO", OrderedDict())
    pts = _points()
    every = np.ones(len(pts), bool)
    cfg = LidarClusteringConfig(
        min_cluster_size=mcs, min_samples=ms, cluster_selection_epsilon_m=eps, extraction="package"
    )
    expected = hdbscan.HDBSCAN(
        min_cluster_size=mcs, min_samples=ms, cluster_selection_epsilon=eps, core_dist_n_jobs=1
    ).fit_predict(pts)
    got = lc.cluster_lidar(pts, np.zeros(len(pts)), every, every, cfg)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, expected)
    assert len(np.unique(expected[expected >= 0])) >= 2


@pytest.mark.parametrize("spanning_tree", ["approximate", "exact"])
def test_package_extraction_passes_the_spanning_tree(monkeypatch, spanning_tree):
    """The reference fit runs the package in the configured tree mode: on blobs where the package's
    approximate and exact trees label points differently, each mode's labels are the package's own."""
    monkeypatch.setattr(lc, "_MEMO", OrderedDict())
    rng = np.random.default_rng(8)
    centres, spread = rng.normal(0.0, 6.0, (20, 3)), rng.uniform(0.1, 1.5, 20)
    which = rng.integers(0, 20, 3000)
    pts = centres[which] + rng.normal(0.0, 1.0, (3000, 3)) * spread[which, None]
    every = np.ones(len(pts), bool)
    cfg = LidarClusteringConfig(
        cluster_selection_epsilon_m=0.0, extraction="package", spanning_tree=spanning_tree
    )

    def package(approximate: bool) -> np.ndarray:
        return hdbscan.HDBSCAN(
            min_cluster_size=5,
            cluster_selection_epsilon=0.0,
            approx_min_span_tree=approximate,
            core_dist_n_jobs=1,
        ).fit_predict(pts)

    approximate, exact = package(True), package(False)
    assert not np.array_equal(approximate, exact)  # the input tells the two modes apart
    got = lc.cluster_lidar(pts, np.zeros(len(pts)), every, every, cfg)
    np.testing.assert_array_equal(got, approximate if spanning_tree == "approximate" else exact)
