"""The compiled spanning tree (`lidar.spanning_tree`, "exact" or "approximate") is the `hdbscan` package's
tree in either mode bit for bit: its single-linkage tree (`_hdbscan_boruvka_kdtree(...,
approx_min_span_tree=...)`, the independent expectation, through `package_single_linkage`) and its labels
(`HDBSCAN(approx_min_span_tree=...).fit_predict`), on random blobs, rounded and duplicated points (ties
everywhere), lattices, 4-D features, min_samples unset and set, ε = 0 and > 0, and on input where the two
modes give different trees (so the mode is not ignored); the exact tree's total weight is that of a minimum
spanning tree of the dense mutual-reachability graph (scipy); its neighbour search is a brute-force sort."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Literal

import hdbscan
import numpy as np
import pytest
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial.distance import cdist
from sklearn.neighbors import KDTree

import dogflow.stages.hdbscan_boruvka as hb
import dogflow.stages.lidar_clustering as lc
from dogflow.config import LidarClusteringConfig
from dogflow.stages.hdbscan_boruvka import compiled_single_linkage, package_single_linkage
from dogflow.stages.hdbscan_tree import labels_from_linkage

MODES = [False, True]  # approximate


def _package_labels(x: np.ndarray, mcs: int, ms: int | None, eps: float, approximate: bool) -> np.ndarray:
    return hdbscan.HDBSCAN(
        min_cluster_size=mcs,
        min_samples=ms,
        cluster_selection_epsilon=eps,
        approx_min_span_tree=approximate,
        core_dist_n_jobs=1,
    ).fit_predict(x)


def _tree(approximate: bool) -> Literal["approximate", "exact"]:
    return "approximate" if approximate else "exact"


def _blobs(rng: np.random.Generator, n: int, k: int, dim: int = 3) -> np.ndarray:
    centres = rng.normal(0.0, 6.0, (k, dim))
    spread = rng.uniform(0.1, 1.5, k)
    which = rng.integers(0, k, n)
    return centres[which] + rng.normal(0.0, 1.0, (n, dim)) * spread[which, None]


def _lattice() -> np.ndarray:
    g = np.stack(np.meshgrid(np.arange(7.0), np.arange(6.0), np.arange(3.0)), -1).reshape(-1, 3)
    return np.vstack([g, g + np.array([20.0, 0.0, 0.0]), g[:9] + np.array([0.0, 40.0, 0.0])])


def _inputs(rng: np.random.Generator) -> list[np.ndarray]:
    blobs = [_blobs(rng, int(rng.integers(20, 1500)), int(rng.integers(1, 9))) for _ in range(3)]
    rounded = np.round(_blobs(rng, 800, 4), 1)  # many equal distances
    duplicated = np.vstack([rounded, rounded[:300]])  # zero distances, whole duplicated subsets
    return [*blobs, rounded, duplicated, _lattice(), _blobs(rng, 700, 5, dim=4)]


@pytest.mark.parametrize("approximate", MODES)
@pytest.mark.parametrize("ms", [1, 2, 5, 9])
def test_linkage_is_the_packages_linkage_bit_for_bit(ms, approximate):
    rng = np.random.default_rng(ms)
    for x in _inputs(rng):
        expected = package_single_linkage(x, ms, approximate)
        np.testing.assert_array_equal(compiled_single_linkage(x, ms, approximate), expected)


def test_the_two_modes_differ_and_each_is_the_packages():
    """Blobs where the package's approximate tree is not its exact one (the bounds kept between rounds
    prune lighter edges): each mode of the compiled tree is the package's tree of that mode."""
    rng = np.random.default_rng(21)
    differ = 0
    for x in (_blobs(rng, 2000, 6), np.random.default_rng(34).normal(0.0, 3.0, (300, 3))):
        exact, approx = (package_single_linkage(x, 9, a) for a in MODES)
        assert exact is not None and approx is not None
        differ += not np.array_equal(exact, approx)
        np.testing.assert_array_equal(compiled_single_linkage(x, 9, False), exact)
        np.testing.assert_array_equal(compiled_single_linkage(x, 9, True), approx)
    assert differ == 2


@pytest.mark.parametrize("approximate", MODES)
@pytest.mark.parametrize("eps", [0.0, 0.9])
@pytest.mark.parametrize("ms", [None, 3])
def test_stage_labels_are_the_packages_labels(eps, ms, approximate, monkeypatch):
    """cluster_lidar with either spanning tree, compiled extraction and the reference (package) fit."""
    monkeypatch.setattr(lc, "_MEMO", type(lc._MEMO)())
    rng = np.random.default_rng(17 + (ms or 0))
    for x in _inputs(rng):
        every = np.ones(len(x), bool)
        cfg = LidarClusteringConfig(
            min_samples=ms,
            cluster_selection_epsilon_m=eps,
            spanning_tree=_tree(approximate),
            use_intensity_feature=False,
        )
        expected = _package_labels(x[:, :3], 5, ms, eps, approximate)
        compiled = lc.cluster_lidar(x[:, :3], np.zeros(len(x)), every, every, cfg)
        reference = lc.cluster_lidar(
            x[:, :3], np.zeros(len(x)), every, every, replace(cfg, extraction="package")
        )
        np.testing.assert_array_equal(compiled, expected)
        np.testing.assert_array_equal(reference, expected)


def test_approximate_and_exact_are_told_apart_by_the_memo(monkeypatch):
    """The memo keys on the spanning tree: the exact labels are not served from an approximate run."""
    monkeypatch.setattr(lc, "_MEMO", type(lc._MEMO)())
    rng = np.random.default_rng(8)
    x = _blobs(rng, 3000, 20)
    every = np.ones(len(x), bool)
    cfg = LidarClusteringConfig(cluster_selection_epsilon_m=0.0, spanning_tree="approximate")
    approx = lc.cluster_lidar(x, np.zeros(len(x)), every, every, cfg)
    exact = lc.cluster_lidar(x, np.zeros(len(x)), every, every, replace(cfg, spanning_tree="exact"))
    np.testing.assert_array_equal(approx, _package_labels(x, 5, None, 0.0, True))
    np.testing.assert_array_equal(exact, _package_labels(x, 5, None, 0.0, False))
    assert not np.array_equal(approx, exact)


def test_the_reference_flag_takes_the_packages_routine(monkeypatch):
    """USE_COMPILED off: `single_linkage` is the package's routine (None where it is missing, and the
    stage then runs the package's fit); on: the compiled tree, which needs no private routine."""
    import hdbscan.hdbscan_ as private

    x = _blobs(np.random.default_rng(6), 500, 4)
    for approximate in MODES:
        monkeypatch.setattr(hb, "USE_COMPILED", False)
        np.testing.assert_array_equal(
            hb.single_linkage(x, 5, approximate), package_single_linkage(x, 5, approximate)
        )
        monkeypatch.setattr(hb, "USE_COMPILED", True)
        np.testing.assert_array_equal(
            hb.single_linkage(x, 5, approximate), package_single_linkage(x, 5, approximate)
        )
    expected = package_single_linkage(x, 5, True)
    monkeypatch.delattr(private, "_hdbscan_boruvka_kdtree")
    np.testing.assert_array_equal(hb.single_linkage(x, 5, True), expected)
    monkeypatch.setattr(hb, "USE_COMPILED", False)
    assert hb.single_linkage(x, 5, True) is None


def test_tree_weight_is_the_dense_minimum_spanning_trees():
    """The definition, computed independently: core distance = distance to the min_samples-th neighbour
    counting the point itself; a minimum spanning tree of max(core_p, core_q, |p - q|) over all pairs
    (scipy, dense). Its weights, sorted, are the tree's; the tree spans every point."""
    rng = np.random.default_rng(23)
    for ms in (1, 4, 7):
        x = _blobs(rng, 600, 5)
        d = cdist(x, x)
        core = np.sort(d, axis=1)[:, ms]
        mr = np.maximum(d, np.maximum(core[:, None], core[None, :]))
        np.fill_diagonal(mr, 0.0)  # continuous data: no zero off-diagonal weight for scipy to drop
        dense = np.sort(minimum_spanning_tree(mr).data)
        linkage = compiled_single_linkage(x, ms, False)
        np.testing.assert_allclose(np.sort(linkage[:, 2]), dense, rtol=1e-12)
        assert linkage[-1, 3] == len(x)  # the last merge holds every point


def _tree_arrays(x: np.ndarray) -> tuple[np.ndarray, ...]:
    """The neighbour search's view of scikit-learn's KD-tree of x (leaf size 13)."""
    _, idx_array, node_data, node_bounds = KDTree(x, leaf_size=13).get_arrays()
    return (
        np.asarray(idx_array, np.int64),
        np.asarray(node_data["idx_start"], np.int64),
        np.asarray(node_data["idx_end"], np.int64),
        np.asarray(node_data["is_leaf"], np.bool_),
        np.asarray(node_data["radius"], np.float64),
        np.ascontiguousarray(node_bounds),
    )


def test_neighbours_are_the_brute_force_k_nearest():
    """The neighbour search against numpy's full distance matrix, ordered by (squared distance, index)."""
    rng = np.random.default_rng(4)
    for x in (_blobs(rng, 900, 6), np.round(_blobs(rng, 500, 3)), _lattice()):
        idx, rdist = hb._knn(np.ascontiguousarray(x), *_tree_arrays(x), 7)
        full = ((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=2)
        order = np.lexsort((np.broadcast_to(np.arange(len(x)), full.shape), full), axis=1)[:, :7]
        np.testing.assert_array_equal(idx, order)
        np.testing.assert_array_equal(rdist, np.take_along_axis(full, order, axis=1))


def test_neighbour_search_split_over_threads_is_the_brute_force_k_nearest(monkeypatch):
    """The queries split over 1 and 2 threads (3 asked: the search takes at most one per 1,000 points): each
    split gives numpy's full-matrix answer (squared distances summed dimension by dimension), so the threads
    do not change the neighbours."""
    x = _blobs(np.random.default_rng(8), 2500, 7)
    arrays = _tree_arrays(x)
    full = np.zeros((len(x), len(x)))
    for j in range(x.shape[1]):
        full += (x[:, None, j] - x[None, :, j]) ** 2
    order = np.lexsort((np.broadcast_to(np.arange(len(x)), full.shape), full), axis=1)[:, :6]
    for threads in (1, 2, 3):
        monkeypatch.setattr(hb, "KNN_THREADS", threads)
        idx, rdist = hb._knn(np.ascontiguousarray(x), *arrays, 6)
        np.testing.assert_array_equal(idx, order)
        np.testing.assert_array_equal(rdist, np.take_along_axis(full, order, axis=1))


@pytest.mark.parametrize("approximate", MODES)
def test_equal_distances_take_the_packages_neighbour_order(monkeypatch, approximate):
    """Continuous data takes the compiled neighbour search; a lattice (equal distances that could order the
    first Boruvka round) takes the package's query, and both give the package's tree."""
    calls: list[bool] = []
    original = hb._order_matters

    def recorded(idx: np.ndarray, rdist: np.ndarray, k: int) -> bool:
        calls.append(original(idx, rdist, k))
        return calls[-1]

    monkeypatch.setattr(hb, "_order_matters", recorded)
    rng = np.random.default_rng(9)
    for x in (_blobs(rng, 800, 4), _lattice()):
        expected = package_single_linkage(x, 5, approximate)
        np.testing.assert_array_equal(compiled_single_linkage(x, 5, approximate), expected)
    assert calls == [False, True]


@pytest.mark.parametrize("approximate", MODES)
def test_anchored_scope_equals_the_package_fit(monkeypatch, approximate):
    """Scope "relevant" adds a far anchor line (equal spacings: the package's neighbour query decides)."""
    monkeypatch.setattr(lc, "_MEMO", type(lc._MEMO)())
    rng = np.random.default_rng(5)
    pts = _blobs(rng, 1500, 12)
    cluster_input = rng.uniform(size=len(pts)) < 0.9
    seed = cluster_input & (rng.uniform(size=len(pts)) < 0.02)
    cfg = LidarClusteringConfig(scope="relevant", spanning_tree=_tree(approximate))
    fast = lc.cluster_lidar(pts, np.zeros(len(pts)), cluster_input, seed, cfg)
    ref = lc.cluster_lidar(pts, np.zeros(len(pts)), cluster_input, seed, replace(cfg, extraction="package"))
    np.testing.assert_array_equal(fast, ref)
    assert (fast >= 0).any()


@pytest.mark.slow
@pytest.mark.parametrize("approximate", MODES)
@pytest.mark.parametrize("name", ["paper", "released"])
def test_benchmark_pairs_clustering_input_gives_the_packages_labels(name, approximate):
    """The benchmark's pair (benchmarks/bench_dogflow.py: ~68k clustering-input points, 3-D and 4-D)."""
    from dogflow_synth import highway, make_pair

    from dogflow.config import preset
    from dogflow.pipeline import estimate_flow

    pair = make_pair(highway(10, seed=3, doppler_noise_mps=0.05, n_ghosts=15, n_radar_noise=20), seed=1)
    cfg = preset(name)
    est = estimate_flow(pair, cfg)
    idx = np.flatnonzero(est.cluster_input)
    lidar = pair.current.lidar
    x = lc.clustering_features(lidar.points_m, lidar.intensity, idx, cfg.lidar.use_intensity_feature)
    linkage = compiled_single_linkage(x, 5, approximate)
    np.testing.assert_array_equal(linkage, package_single_linkage(x, 5, approximate))
    eps = cfg.lidar.cluster_selection_epsilon_m
    expected = _package_labels(x, 5, None, eps, approximate)
    np.testing.assert_array_equal(labels_from_linkage(linkage, 5, eps), expected)


def test_fast_box_distance_stays_inside_the_margin_that_sends_it_to_libm():
    """Box-to-box squared distances with h * h against the same sum of libm's pow(h, 2.0) (Python's
    math.pow, computed here): on boxes from 1e-160 to 1e150 apart, including touching and overlapping
    ones, they differ (pow is not always h * h: some sums differ) by far less than `_near`'s margin, so a
    comparison decided outside the margin is decided as with pow, and `_near` sends equal or near-equal
    values back to pow."""
    rng = np.random.default_rng(31)
    differ = 0
    for scale in (1e-160, 1e-3, 1.0, 1e6, 1e150):
        lo = rng.normal(0.0, scale, (2, 400, 4))
        hi = lo + rng.uniform(0.0, scale, (2, 400, 4))
        bounds = np.ascontiguousarray(np.stack([np.concatenate(lo), np.concatenate(hi)]))
        for a, b in rng.integers(0, 800, (300, 2)):
            expected = 0.0
            for j in range(4):
                d1 = float(bounds[0, a, j] - bounds[1, b, j])
                d2 = float(bounds[0, b, j] - bounds[1, a, j])
                expected += math.pow(0.5 * ((d1 + abs(d1)) + (d2 + abs(d2))), 2.0)
            fast = hb._box_rdist_fast(bounds, a, b)
            assert hb._box_rdist(bounds, a, b, 2.0) == expected
            assert abs(fast - expected) <= 1e-14 * expected + 1e-305
            assert hb._near(fast, expected) and not hb._near(fast, expected * (1 + 1e-11) + 1e-290)
            differ += fast != expected
    assert differ > 0
