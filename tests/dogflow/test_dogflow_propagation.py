"""Stages 10-12: majority vote, candidates, Chamfer disambiguation, flow assembly."""

import numpy as np

from dogflow.config import PropagationConfig
from dogflow.frame import ego_motion_flow
from dogflow.stages.propagation import assemble_flow, candidate_velocities, disambiguate, majority_vote


def test_majority_vote_counts_unique_radar_points_and_tie_is_static():
    labels = np.array([0, 0, 0, 1, 1, 1, 2, -1])
    radar = np.array([0, 0, 1, 2, 3, -1, 4, 0])  # cluster 0: radar 0 twice (counted once) and 1
    dyn = np.array([True, False, True, True, False])
    d, counts = majority_vote(labels, radar, dyn, 0.5)
    assert counts.tolist() == [[1, 2], [2, 2], [0, 1]]
    assert d.tolist() == [False, True, False]  # 1 of 2 is a tie -> static


def test_candidates_with_and_without_static_zero():
    labels = np.array([0, 0, 0, 1])
    radar = np.array([0, 1, 2, 3])
    cdyn = np.array([True, False])
    vel = np.array([[5.0, 0, 0], [5.0, 0, 0], [0.0, 0, 0], [7.0, 0, 0]])
    rdyn = np.array([True, True, False, True])
    c, v = candidate_velocities(labels, radar, cdyn, vel, rdyn, include_static=False)
    assert c.tolist() == [0] and v.tolist() == [[5.0, 0, 0]]
    c, v = candidate_velocities(labels, radar, cdyn, vel, rdyn, include_static=True)
    assert c.tolist() == [0, 0] and v.tolist() == [[0.0, 0, 0], [5.0, 0, 0]]


def test_chamfer_picks_the_velocity_that_matches_the_next_scan():
    rng = np.random.default_rng(0)
    dt = 0.1
    theta = 0.01
    ego_motion = np.eye(4)
    ego_motion[:3, :3] = [[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]]
    ego_motion[:3, 3] = [-2.0, 0.1, 0]
    car = rng.uniform([20, -1, 0.3], [24.5, 1, 1.8], (300, 3))
    v_true = np.array([15.0, 1.0, 0.0])
    next_scan = (car + v_true * dt) @ ego_motion[:3, :3].T + ego_motion[:3, 3]
    next_scan = np.vstack([next_scan, rng.uniform([-50, -50, 0], [50, 50, 3], (2000, 3))])
    labels = np.zeros(300, np.int64)
    cand_c = np.array([0, 0, 0])
    cand_v = np.array([[0.0, 0, 0], [15.0, 1.0, 0.0], [30.0, 0, 0]])
    out = disambiguate(car, labels, 1, cand_c, cand_v, next_scan, ego_motion, dt, PropagationConfig())
    assert out.chosen.tolist() == [1] and out.cost[1] < 1e-20 < out.cost[0]
    np.testing.assert_allclose(out.cluster_velocity_mps[0], v_true)
    single = disambiguate(
        car, labels, 1, np.array([0]), cand_v[:1], next_scan, ego_motion, dt, PropagationConfig()
    )
    assert single.chosen.tolist() == [0] and np.isnan(single.cost[0])


def test_flow_assembly_rigid_and_additive():
    pts = np.array([[10.0, 0, 0], [0, 10.0, 0]])
    theta = 0.02
    m = np.eye(4)
    m[:3, :3] = [[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]]
    m[:3, 3] = [-1.5, 0, 0]
    v = np.array([[10.0, 0, 0], [10.0, 0, 0]])
    dyn = np.array([True, False])
    rigid = assemble_flow(pts, v, dyn, m, 0.1, "rigid")
    expect0 = m[:3, :3] @ (pts[0] + [1.0, 0, 0]) + m[:3, 3] - pts[0]
    np.testing.assert_allclose(rigid[0], expect0)
    np.testing.assert_allclose(rigid[1], ego_motion_flow(pts[1:], m)[0])
    additive = assemble_flow(pts, v, dyn, m, 0.1, "additive")
    np.testing.assert_allclose(additive[0], ego_motion_flow(pts[:1], m)[0] + [1.0, 0, 0])
