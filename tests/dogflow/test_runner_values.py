"""`testbed run`'s outputs hold the pipeline's values, not only the right keys: the written `dogflow`,
`pc_cluster_label` and `pc_dynamic_mask` equal an independent run of `estimate_flow` on each pair, and the
CSV / JSON rows equal metric rows accumulated here from those estimates and the file's own truth."""

import csv
import json
import math

import h5py
import numpy as np
import pytest

from dogflow.config import preset
from dogflow.frame import Frame, FramePair
from dogflow.h5io import read_scene, write_scene
from dogflow.metrics import EvalConfig, FlowMetrics
from dogflow.pipeline import estimate_flow
from dogflow.stage_metrics import StageMetrics
from scenarios.run_dogflow import run_h5
from tests.dogflow.dogflow_synth import Scene, Vehicle, three_frames


def _three_frames() -> list[Frame]:
    return three_frames(
        Scene((Vehicle((125.0, 3.5), 0.0, (25.0, 0.0)),), lidar_points=6000, radar_static=150), (11, 12)
    )


def _value(text: str) -> float | None:
    return None if text == "" else float(text)


def _as_tuples(rows) -> list[tuple]:
    return [(r.stage, r.metric, r.cls, r.motion, r.range_bin, r.count, r.value) for r in rows]


def _csv_tuples(path) -> list[tuple]:
    with open(path) as f:
        return [
            (
                r["stage"],
                r["metric"],
                r["cls"],
                r["motion"],
                r["range_bin"],
                int(r["count"]),
                _value(r["value"]),
            )
            for r in csv.DictReader(f)
        ]


def _same(a: list[tuple], b: list[tuple]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x[:6] == y[:6]
        if x[6] is None or y[6] is None:
            assert x[6] is None and y[6] is None, x
        else:
            assert x[6] == y[6] or (math.isnan(x[6]) and math.isnan(y[6])), x


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    path = write_scene(tmp / "scene.h5", _three_frames())
    result = run_h5(path, "released", tmp / "out", progress=False)
    return path, tmp / "out", result


def test_written_estimates_are_the_pipelines_values_per_pair(run):
    path, out, _ = run
    frames = read_scene(path)
    config = preset("released")
    previous = None
    with h5py.File(out / "scene_dogflow.h5") as f:
        names = sorted(f.keys())
        assert len(names) == 3
        for k in range(2):
            pair = FramePair(frames[k], frames[k + 1])
            est = estimate_flow(pair, config, None, None, previous)
            previous = (pair.ego_motion, pair.dt_s)
            g = f[names[k]]
            np.testing.assert_array_equal(g["dogflow"][()], est.flow_m.astype(np.float32))
            label = np.where(est.cluster_label >= 0, est.cluster_label + 1, 0)
            np.testing.assert_array_equal(g["pc_cluster_label"][()], label)
            np.testing.assert_array_equal(g["pc_dynamic_mask"][()], est.lidar_dynamic)
            assert est.lidar_dynamic.any() and (label > 0).any()  # the comparison is not of empty arrays


def test_csv_and_json_rows_are_the_metric_rows_of_the_estimates(run):
    path, out, result = run
    frames = read_scene(path)
    config = preset("released")
    eval_cfg = EvalConfig()
    flow, stages = FlowMetrics(eval_cfg), StageMetrics()
    previous = None
    for k in range(2):
        pair = FramePair(frames[k], frames[k + 1])
        est = estimate_flow(pair, config, None, None, previous)
        previous = (pair.ego_motion, pair.dt_s)
        tr = frames[k].truth
        flow.add(
            frames[k].lidar.points_m,
            est.flow_m,
            tr.flow_m,
            pair.ego_motion,
            tr.flow_is_valid & (eval_cfg.includes_ground | ~tr.is_ground),
            tr.category,
            pair.dt_s,
        )
        stages.add(est, frames[k])
    expected_flow, expected_stage = _as_tuples(flow.rows()), _as_tuples(stages.rows())
    assert any(t[6] not in (None, 0.0) for t in expected_flow)  # real values to compare
    _same(_csv_tuples(out / "flow_metrics.csv"), expected_flow)
    _same(_csv_tuples(out / "stage_metrics.csv"), expected_stage)
    _same(_as_tuples(result.flow_rows), expected_flow)
    doc = json.loads((out / "metrics.json").read_text())
    keys = ("stage", "metric", "cls", "motion", "range_bin", "count", "value")
    _same([tuple(r[k] for k in keys) for r in doc["flow_metrics"]], expected_flow)
    _same([tuple(r[k] for k in keys) for r in doc["stage_metrics"]], expected_stage)
