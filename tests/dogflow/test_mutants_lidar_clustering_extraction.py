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
