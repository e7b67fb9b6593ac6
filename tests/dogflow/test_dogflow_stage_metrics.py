"""Stage metrics against exact truth: known values on a controlled scene; missing without radar truth."""

from dataclasses import replace

import numpy as np
import pytest
from dogflow_synth import Scene, Vehicle, make_pair

from dogflow.config import paper
from dogflow.pipeline import estimate_flow
from dogflow.stage_metrics import StageMetrics, _majority, _split_count


def _row(rows, stage, metric, cls="all", motion=None, rbin="all"):
    hits = [
        r
        for r in rows
        if r.stage == stage
        and r.metric == metric
        and r.cls == cls
        and r.range_bin == rbin
        and (motion is None or r.motion == motion)
    ]
    assert len(hits) == 1
    return hits[0]


def test_majority_and_split_helpers():
    lab = np.array([0, 0, 0, 1, 1, 2])
    cls = np.array([5, 5, 7, 7, 8, 9])
    ulab, maj, cnt, tot = _majority(lab, cls)
    assert ulab.tolist() == [0, 1, 2] and maj.tolist() == [5, 7, 9] and cnt.tolist() == [2, 1, 1]
    assert tot.tolist() == [3, 2, 1]
    _, n = _split_count(lab, cls, 0.1)
    assert n.tolist() == [2, 2, 1]


@pytest.fixture(scope="module")
def scene_pair():
    scene = Scene(
        (Vehicle((130.0, 3.5), 0.0, (25.0, 0.0)), Vehicle((160.0, -3.5), 0.0, (30.0, 0.0))),
        lidar_points=20_000,
        radar_static=300,
        n_ghosts=6,
        n_radar_noise=10,
    )
    return make_pair(scene, seed=3)


def test_stage_metrics_on_exact_truth(scene_pair):
    est = estimate_flow(scene_pair, paper())
    sm = StageMetrics()
    sm.add(est, scene_pair.current)
    rows = sm.rows()
    rt = scene_pair.current.radar_truth
    moving = (rt.instance_id > 0) & (rt.origin == 0)
    # exact Doppler: every real mover is found; ghosts/noise are flagged as the code says
    assert _row(rows, "2 dynamic radar", "recall", motion="dynamic").value == 1.0
    assert _row(rows, "2 dynamic radar", "recall", motion="dynamic").count == int(moving.sum())
    # the ghosts mirror movers at 25-30 m/s: their line-of-sight speed is far above δ_dyn, so all are flagged
    ghost_p = scene_pair.current.radar.points_m[rt.is_ghost]
    ghost_radial = np.einsum(
        "ij,ij->i", ghost_p / np.linalg.norm(ghost_p, axis=1)[:, None], rt.velocity_mps[rt.is_ghost]
    )
    assert (np.abs(ghost_radial) > 1.0).all()
    ghost_rate = _row(rows, "2 dynamic radar", "flagged dynamic", "ghost")
    assert ghost_rate.count == 6 and ghost_rate.value == 1.0
    assert _row(rows, "2 dynamic radar", "flagged dynamic", "static real").value == 0.0
    assert _row(rows, "3 CCL", "purity", motion="dynamic").value == 1.0
    err = _row(rows, "4 velocity LSQ", "velocity error", motion="radial")
    assert err.count >= 2 and err.value < 1e-6  # noise-free Doppler: radial component exact
    assert _row(rows, "5 ground removal", "precision", motion="all").value > 0.95
    assert _row(rows, "10 majority vote", "recall", motion="dynamic").value == 1.0
    assert _row(rows, "12 flow", "moving points flagged dynamic", "object").value > 0.95


def test_radar_metrics_missing_without_radar_truth(scene_pair):
    cur = replace(scene_pair.current, radar_truth=None)
    est = estimate_flow(scene_pair, paper())
    sm = StageMetrics()
    sm.add(est, cur)
    rows = sm.rows()
    r = _row(rows, "2 dynamic radar", "precision", motion="dynamic")
    assert r.value is None and r.count == 0
    assert _row(rows, "6 association", "accuracy", "object").value is None
    assert _row(rows, "5 ground removal", "recall", motion="all").value is not None
