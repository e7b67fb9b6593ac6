"""Stage 8's HDBSCAN on non-finite features: the `hdbscan` package labels a NaN or infinite row noise and
clusters the rest, while the spanning-tree routine the compiled extraction reads rejects such input. With
the default (compiled) extraction the stage must take the package fit there, so its labels are the
package's own `fit_predict` labels (docs/testing.md, mutation testing)."""

from collections import OrderedDict

import hdbscan
import numpy as np
import pytest

import dogflow.stages.lidar_clustering as lc
from dogflow.config import LidarClusteringConfig


def _two_groups_with_a_bad_row(bad: float) -> np.ndarray:
    rng = np.random.default_rng(31)
    x = np.vstack([rng.normal([0.0, 0.0, 1.0], 0.3, (60, 3)), rng.normal([6.0, 2.0, 1.0], 0.4, (50, 3))])
    x[17, 1] = bad
    return x


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_row_gives_the_packages_labels_with_the_compiled_extraction(monkeypatch, bad):
    monkeypatch.setattr(lc, "_MEMO", OrderedDict())
    x = _two_groups_with_a_bad_row(bad)
    cfg = LidarClusteringConfig(min_cluster_size=8, min_samples=4)
    assert cfg.extraction == "compiled"
    expected = hdbscan.HDBSCAN(min_cluster_size=8, min_samples=4, core_dist_n_jobs=1).fit_predict(x)
    assert expected[17] == -1 and len(np.unique(expected[expected >= 0])) == 2  # the case is not trivial
    got = lc._hdbscan_fit(x, cfg, anchor=False)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, expected)
