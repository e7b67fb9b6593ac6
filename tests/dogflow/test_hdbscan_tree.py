"""The compiled HDBSCAN extraction gives the `hdbscan` package's labels bit for bit (the package's
`HDBSCAN(...).fit_predict` is the independent expectation), on random blobs, exact ties and duplicated
points, lattices whose distances sit exactly at ε, ε = 0 and > 0, min_samples unset and set, inputs just
above the minimum cluster size, 4-D features, and the anchored clustering of scope "relevant"."""

from __future__ import annotations

from dataclasses import replace

import hdbscan
import numpy as np
import pytest

import dogflow.stages.hdbscan_boruvka as hb
import dogflow.stages.lidar_clustering as lc
from dogflow.config import LidarClusteringConfig
from dogflow.stages.hdbscan_boruvka import package_single_linkage
from dogflow.stages.hdbscan_tree import labels_from_linkage


def _package(x: np.ndarray, mcs: int, ms: int | None, eps: float) -> np.ndarray:
    return hdbscan.HDBSCAN(
        min_cluster_size=mcs, min_samples=ms, cluster_selection_epsilon=eps, core_dist_n_jobs=1
    ).fit_predict(x)


def _compiled(x: np.ndarray, mcs: int, ms: int | None, eps: float) -> np.ndarray:
    # the package's own (approximate) tree: the extraction alone is under test
    linkage = package_single_linkage(np.ascontiguousarray(x, np.float64), ms if ms is not None else mcs, True)
    assert linkage is not None  # the installed hdbscan has the routine
    return labels_from_linkage(linkage, mcs, eps)


def _blobs(rng: np.random.Generator, n: int, k: int, dim: int = 3) -> np.ndarray:
    centres = rng.normal(0.0, 6.0, (k, dim))
    spread = rng.uniform(0.1, 1.5, k)
    which = rng.integers(0, k, n)
    return centres[which] + rng.normal(0.0, 1.0, (n, dim)) * spread[which, None]


@pytest.mark.parametrize("eps", [0.0, 0.5, 0.9, 3.0])
@pytest.mark.parametrize("ms", [None, 1, 3, 9])
def test_random_blobs_match_the_package(eps, ms):
    rng = np.random.default_rng(int(eps * 10) + 100 * (ms or 0))
    for _ in range(6):
        x = _blobs(rng, int(rng.integers(20, 600)), int(rng.integers(1, 9)))
        mcs = int(rng.integers(2, 15))
        np.testing.assert_array_equal(_compiled(x, mcs, ms, eps), _package(x, mcs, ms, eps))


@pytest.mark.parametrize("eps", [0.0, 1.0, 2.0, 0.9])
def test_exact_ties_and_duplicates_match_the_package(eps):
    """Rounded coordinates (many equal distances, several exactly ε), whole duplicated subsets
    (zero distances: λ = inf) and a regular lattice (every edge of length 1 or √2)."""
    rng = np.random.default_rng(7)
    for trial in range(8):
        x = np.round(_blobs(rng, int(rng.integers(30, 400)), int(rng.integers(1, 6))))
        x = np.vstack([x, x[: len(x) // 3]])
        mcs = int(rng.integers(2, 10))
        ms = None if trial % 2 else int(rng.integers(1, 8))
        np.testing.assert_array_equal(_compiled(x, mcs, ms, eps), _package(x, mcs, ms, eps))
    g = np.stack(np.meshgrid(np.arange(6.0), np.arange(5.0), np.arange(2.0)), -1).reshape(-1, 3)
    lattice = np.vstack([g, g + np.array([20.0, 0.0, 0.0]), g[:7] + np.array([0.0, 40.0, 0.0])])
    for mcs in (2, 5, 8):
        np.testing.assert_array_equal(_compiled(lattice, mcs, None, eps), _package(lattice, mcs, None, eps))


def test_tiny_inputs_near_the_minimum_cluster_size_match_the_package():
    rng = np.random.default_rng(3)
    for mcs in (2, 3, 5):
        for n in range(mcs, mcs + 8):
            x = _blobs(rng, n, 2)
            for eps in (0.0, 0.9):
                np.testing.assert_array_equal(_compiled(x, mcs, None, eps), _package(x, mcs, None, eps))


def test_four_dimensional_features_match_the_package():
    rng = np.random.default_rng(11)
    for _ in range(4):
        x = _blobs(rng, 300, 5, dim=4)
        np.testing.assert_array_equal(_compiled(x, 5, None, 0.9), _package(x, 5, None, 0.9))


def test_two_separated_blobs_are_two_clusters():
    """A case with a known answer: two tight blobs 100 m apart are clusters 0 and 1, in point order."""
    rng = np.random.default_rng(0)
    x = np.vstack([rng.normal(0, 0.1, (20, 3)), rng.normal(0, 0.1, (20, 3)) + 100.0])
    labels = _compiled(x, 5, None, 0.0)
    assert set(labels[:20]) == {0} and set(labels[20:]) == {1}


@pytest.mark.parametrize("scope", ["all", "relevant"])
def test_cluster_lidar_compiled_equals_package_extraction(scope, monkeypatch):
    """The stage with either extraction (scope "relevant" adds the far anchor blob), memo bypassed."""
    monkeypatch.setattr(lc, "_MEMO", type(lc._MEMO)())
    rng = np.random.default_rng(5)
    pts = _blobs(rng, 1500, 12)
    intensity = rng.uniform(0, 0.05, len(pts))
    cluster_input = rng.uniform(size=len(pts)) < 0.9
    seed = cluster_input & (rng.uniform(size=len(pts)) < 0.02)
    for feature in (False, True):
        cfg = LidarClusteringConfig(scope=scope, use_intensity_feature=feature)
        fast = lc.cluster_lidar(pts, intensity, cluster_input, seed, cfg)
        ref = lc.cluster_lidar(pts, intensity, cluster_input, seed, replace(cfg, extraction="package"))
        np.testing.assert_array_equal(fast, ref)
        assert (fast >= 0).any()


def test_without_the_private_routine_the_reference_tree_takes_the_package_fit(monkeypatch):
    """The reference tree (USE_COMPILED off) on an `hdbscan` lacking the spanning-tree routine (the
    package's tree None, as `package_single_linkage` gives then): the stage falls back to the public fit."""
    monkeypatch.setattr(lc, "_MEMO", type(lc._MEMO)())
    monkeypatch.setattr(hb, "USE_COMPILED", False)
    monkeypatch.setattr(hb, "package_single_linkage", lambda *a: None)
    called = []
    monkeypatch.setattr(lc, "labels_from_linkage", lambda *a: called.append(1))
    rng = np.random.default_rng(2)
    pts = _blobs(rng, 400, 4)
    every = np.ones(len(pts), bool)
    cfg = LidarClusteringConfig(spanning_tree="approximate")
    labels = lc.cluster_lidar(pts, np.zeros(len(pts)), every, every, cfg)
    np.testing.assert_array_equal(labels, _package(pts, 5, None, cfg.cluster_selection_epsilon_m))
    assert not called


def test_non_finite_features_take_the_package_fit(monkeypatch):
    """The package labels non-finite rows noise and clusters the rest; the stage then runs the package
    (its Boruvka routine, which the compiled extraction reads, must never see a NaN)."""
    monkeypatch.setattr(lc, "_MEMO", type(lc._MEMO)())
    called = []
    monkeypatch.setattr(lc, "single_linkage", lambda *a: called.append(1))
    rng = np.random.default_rng(4)
    x = _blobs(rng, 300, 3)
    x[7, 1] = np.nan
    cfg = LidarClusteringConfig(spanning_tree="approximate")
    labels = lc._hdbscan_fit(x, cfg, anchor=False)
    np.testing.assert_array_equal(labels, _package(x, 5, None, cfg.cluster_selection_epsilon_m))
    assert labels[7] == -1 and not called
