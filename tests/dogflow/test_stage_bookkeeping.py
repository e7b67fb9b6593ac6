"""Bookkeeping shortcuts of stages 3, 11 and 12 against straightforward forms computed here: CCL's
radius pairs in (i, j) order, candidate rows
deduplicated by (cluster, radar point) first, and stage 12's compiled per-point tables against their numpy
reference (`propagation.USE_COMPILED = False`), bit for bit."""

import itertools

import numpy as np
import pytest

from dogflow.neighbours import pairs_within
from dogflow.stages import propagation
from dogflow.stages.propagation import candidate_velocities, point_tables


@pytest.mark.parametrize("backend", ["kdtree", "brute_force"])
def test_radius_pairs_are_every_strictly_closer_pair_in_index_order(backend):
    """Points on a unit lattice (many pairs exactly at the radius, which are left out) plus random ones."""
    rng = np.random.default_rng(3)
    g = np.arange(4.0)
    lattice = np.stack(np.meshgrid(g, g, g[:2]), -1).reshape(-1, 3)
    pts = np.vstack([lattice, rng.uniform(0.0, 3.0, (40, 3))])
    want = [
        (i, j)
        for i, j in itertools.combinations(range(len(pts)), 2)
        if np.sqrt(((pts[i] - pts[j]) ** 2).sum()) < 1.0
    ]
    got = pairs_within(pts, 1.0, backend)
    assert got.dtype == np.int64 and got.shape == (len(want), 2)
    assert [tuple(p) for p in got.tolist()] == want  # every pair once, sorted by i then j
    assert pairs_within(pts[:1], 1.0, backend).shape == (0, 2)
    assert pairs_within(np.array([[0.0, 0, 0], [5.0, 0, 0]]), 1.0, backend).shape == (0, 2)


def _straight_candidates(labels, radar_idx, cluster_dynamic, radar_velocity, radar_dynamic, include_static):
    rows = {
        (int(c), *map(float, radar_velocity[r]))
        for c, r in zip(labels, radar_idx, strict=True)
        if c >= 0 and r >= 0 and cluster_dynamic[c] and (include_static or radar_dynamic[r])
    }
    ordered = sorted(rows)
    return [r[0] for r in ordered], [list(r[1:]) for r in ordered]


@pytest.mark.parametrize("include_static", [False, True])
def test_candidate_rows_are_the_sorted_distinct_velocities_of_each_dynamic_cluster(include_static):
    """Many lidar points per (cluster, radar point), radar points sharing a velocity, static ones with the
    zero vector, clusters that are not dynamic, and unassociated or unclustered points."""
    rng = np.random.default_rng(5)
    m = 30
    radar_velocity = np.round(rng.normal(0.0, 5.0, (m, 3)), 1)
    radar_velocity[5:10] = radar_velocity[0]  # equal velocities from distinct radar points
    radar_dynamic = rng.random(m) < 0.6
    radar_velocity[~radar_dynamic] = 0.0
    labels = rng.integers(-2, 12, 4000)
    radar_idx = rng.integers(-1, m, 4000)
    cluster_dynamic = rng.random(12) < 0.7
    args = (labels, radar_idx, cluster_dynamic, radar_velocity, radar_dynamic, include_static)
    cl, vel = candidate_velocities(*args)
    want_cl, want_vel = _straight_candidates(*args)
    assert cl.dtype == np.int64 and vel.dtype == np.float64
    assert cl.tolist() == want_cl and vel.tolist() == want_vel
    assert len(set(want_cl)) >= 5 and len(want_cl) > len(set(want_cl))  # several candidates per cluster


def _tables(seed: int):
    rng = np.random.default_rng(seed)
    c = 50
    labels = rng.integers(-2, c, 20000)
    dynamic = rng.random(c) < 0.5
    velocity = rng.normal(0.0, 10.0, (c, 3))
    velocity[::9] = -0.0
    return labels, dynamic, velocity


@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_point_tables_equal_the_numpy_reference_bit_for_bit(seed, monkeypatch):
    labels, dynamic, velocity = _tables(seed)
    got_dyn, got_vel = point_tables(labels, dynamic, velocity)
    monkeypatch.setattr(propagation, "USE_COMPILED", False)
    ref_dyn, ref_vel = point_tables(labels, dynamic, velocity)
    assert got_dyn.dtype == bool and got_vel.dtype == np.float64 and got_vel.shape == (len(labels), 3)
    assert np.array_equal(got_dyn, ref_dyn)
    assert np.array_equal(got_vel.view(np.uint64), ref_vel.view(np.uint64))  # signed zeros too


@pytest.mark.parametrize("compiled", [True, False])
def test_point_tables_give_a_dynamic_clusters_velocity_and_zero_elsewhere(compiled, monkeypatch):
    """Independent expectation, point by point; no cluster at all and an empty scan too."""
    monkeypatch.setattr(propagation, "USE_COMPILED", compiled)
    labels, dynamic, velocity = _tables(2)
    got_dyn, got_vel = point_tables(labels, dynamic, velocity)
    for k in range(0, len(labels), 97):
        c = labels[k]
        on = c >= 0 and dynamic[c]
        assert got_dyn[k] == on
        assert got_vel[k].tolist() == (velocity[c].tolist() if on else [0.0, 0.0, 0.0])
    none_dyn, none_vel = point_tables(np.full(4, -1), np.zeros(0, bool), np.zeros((0, 3)))
    assert not none_dyn.any() and none_vel.tolist() == [[0.0] * 3] * 4
    empty_dyn, empty_vel = point_tables(np.zeros(0, np.int64), dynamic, velocity)
    assert empty_dyn.shape == (0,) and empty_vel.shape == (0, 3)
