"""Faster calls inside stages 5 and 11 against their straightforward forms: the Chamfer distances equal
the brute-force distance matrix's minima bit for bit, and the direct linefit call equals
`linefit.ground_seg.run`, and threaded KD-tree queries change no output."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest
from dogflow_synth import highway, make_pair

from dogflow.config import GroundConfig, preset
from dogflow.neighbours import nearest, nearest_distances
from dogflow.pipeline import estimate_flow
from dogflow.stages import ground


@pytest.mark.parametrize("lattice", [False, True])
def test_chamfer_distances_are_brute_force_bit_for_bit(lattice):
    """Queries near the targets (answered within the first 1 m), far from them (the unbounded second
    search) and exactly 1 m from a lattice point (the first bound's edge), with exact ties on a lattice."""
    rng = np.random.default_rng(4)
    if lattice:
        g = np.arange(-5.0, 6.0)
        targets = np.stack(np.meshgrid(g, g, np.arange(3.0)), -1).reshape(-1, 3)
        queries = np.vstack([targets[:40] + np.array([0.5, 0.5, 0.0]), targets[:40] + np.array([0, 0, 1.0])])
    else:
        targets = rng.normal(0.0, 10.0, (3000, 3))
        queries = targets[rng.integers(0, 3000, 500)] + rng.normal(0.0, 0.3, (500, 3))
    queries = np.vstack([queries, rng.normal(0.0, 60.0, (50, 3))])
    expected, _ = nearest(queries, targets, np.inf, "brute_force")
    got = nearest_distances(queries, targets, "kdtree")
    assert (got > 1.0).any() and (got < 1.0).any()  # both searches are exercised
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(nearest_distances(queries, targets, "grid"), expected)
    assert np.isinf(nearest_distances(queries, np.zeros((0, 3)))).all()


@pytest.mark.parametrize("name", ["paper", "released"])
def test_direct_linefit_call_equals_ground_seg_run(name):
    rng = np.random.default_rng(1)
    r, a = np.sqrt(rng.uniform(16, 60**2, 20000)), rng.uniform(-np.pi, np.pi, 20000)
    road = np.column_stack([r * np.cos(a), r * np.sin(a), rng.normal(0.0, 0.02, 20000)])
    things = rng.uniform([10, -20, 0.3], [40, 20, 3.0], (5000, 3))
    pts = np.vstack([road, things])
    config = preset(name).ground
    segmenter = ground._segmenter(config)
    expected = np.asarray(segmenter.run(pts), dtype=bool)
    got = ground._segment(segmenter, pts)
    assert got.dtype == bool and 0.2 < expected.mean() < 0.95
    np.testing.assert_array_equal(got, expected)


def test_linefit_threads_do_not_change_labels():
    """GroundConfig.n_threads says labels do not depend on it."""
    rng = np.random.default_rng(2)
    r, a = np.sqrt(rng.uniform(16, 50**2, 30000)), rng.uniform(-np.pi, np.pi, 30000)
    pts = np.column_stack([r * np.cos(a), r * np.sin(a), rng.normal(0.0, 0.3, 30000)])
    one = ground.remove_ground(pts, GroundConfig(n_threads=1))[0]
    assert 0.05 < one.mean() < 0.95
    for threads in (2, 4):
        np.testing.assert_array_equal(ground.remove_ground(pts, GroundConfig(n_threads=threads))[0], one)


def test_two_query_threads_give_the_reference_outputs():
    """association.workers = 2 (threaded KD-tree queries) changes no output array of the pipeline."""
    pair = make_pair(highway(3, seed=2, lidar_points=4_000, radar_static=150, n_ghosts=4), seed=2)
    cfg = preset("released")
    threaded = replace(cfg, association=replace(cfg.association, workers=2))
    a, b = estimate_flow(pair, threaded), estimate_flow(pair, cfg.as_reference())
    assert a.lidar_dynamic.any()
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
