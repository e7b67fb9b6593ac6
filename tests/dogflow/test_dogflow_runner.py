"""scenarios.run_dogflow: every pair run, tables, CSV/JSON, estimates written back into the h5."""

import csv
import json

import h5py
import numpy as np
from dogflow_synth import Scene, Vehicle, three_frames

from dogflow.h5io import read_scene, write_scene
from scenarios.run_dogflow import run_frames, run_h5
from scenarios.run_tables import format_tables


def _frames():
    return three_frames(
        Scene((Vehicle((130.0, 3.5), 0.0, (25.0, 0.0)),), lidar_points=12_000, radar_static=200), (5, 6)
    )


def test_run_frames_outputs_and_h5(tmp_path):
    frames = _frames()
    h5 = write_scene(tmp_path / "scene.h5", frames)
    res = run_h5(h5, "released", tmp_path / "out", progress=False)
    assert res.n_pairs == 2 and len(res.outputs) == 3  # the last frame: labels and mask, no flow
    text = format_tables(res)
    assert "range-wise" in text and "3 CCL" in text and "released" in text
    with open(tmp_path / "out" / "flow_metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert any(r["metric"] == "three-way EPE" for r in rows)
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert doc["config"]["name"] == "released" and len(doc["seconds_per_pair"]) == 2
    assert not list((tmp_path / "out").glob("*.partial"))
    estimates = tmp_path / "out" / "scene_dogflow.h5"
    assert estimates in res.written
    with h5py.File(h5) as f:  # the input is never modified
        assert not any("dogflow" in f[n] for n in f)
    with h5py.File(estimates) as f:
        names = sorted(f.keys())
        assert sorted(res.outputs) == names
        for name in names:  # every frame, the last too: the released loader reads the next frame's labels
            g = f[name]
            n = len(g["lidar"])
            assert g["pc_cluster_label"].dtype == np.int16 and g["pc_cluster_label"].shape == (n,)
            assert g["pc_dynamic_mask"].dtype == bool and g["pc_dynamic_mask"].shape == (n,)
        for name in names[:-1]:
            g = f[name]
            assert g["dogflow"].dtype == np.float32 and g["dogflow"].shape == (len(g["lidar"]), 3)
        assert "dogflow" not in f[names[-1]]
        assert (f[names[-1]]["pc_cluster_label"][:] > 0).any()  # the last frame is really clustered
    again = read_scene(estimates)
    assert len(again) == 3  # the output is a complete scene file


def test_run_without_truth_has_no_flow_rows(tmp_path):
    frames = [f.__class__(f.timestamp_us, f.pose, f.lidar, f.radar) for f in _frames()]
    res = run_frames(frames, "paper", None, None, progress=False)
    assert res.flow_rows == [] and "no lidar ground truth" in format_tables(res)
    assert all(r.value is None for r in res.stage_rows if r.stage == "2 dynamic radar")


def test_frames_without_radar_detections_run_and_report_missing_radar_metrics():
    """A scan with radar truth but zero detections (e.g. every radar blind) must not crash any metric."""
    import dataclasses

    from dogflow.frame import RadarScan, RadarTruth
    from scenarios.run_dogflow import run_frames
    from sim.rig import minimal_rig
    from sim.simulate import Simulator
    from tests.library_scenes import library_scene

    sim = Simulator(library_scene("highway_convoy"), minimal_rig().with_lidar_columns(0.2), seed=1)
    frames = [sim.frame(k) for k in range(3)]
    frames = [
        dataclasses.replace(f, radar=RadarScan.empty(f.radar.ego_T_radar), radar_truth=RadarTruth.empty())
        for f in frames
    ]
    result = run_frames(frames, "paper", progress=False)
    rows = {(r.stage, r.metric, r.cls): r for r in result.stage_rows}
    assert rows[("6 association", "accuracy", "object")].count == 0
    assert rows[("2 dynamic radar", "precision", "all")].value is None
    assert not any(np.asarray(o["pc_dynamic_mask"]).any() for o in result.outputs.values())


def test_reference_protocols_score_ground_points_and_pooled_leaves_them_out():
    from dogflow.metrics import EvalConfig

    frames = _frames()
    rows = {
        protocol: run_frames(frames, "paper", eval_config=EvalConfig(protocol=protocol), progress=False)
        for protocol in ("dogflow", "pooled")
    }

    def static_near(result):
        return next(
            r.count
            for r in result.flow_rows
            if (r.metric, r.motion, r.range_bin) == ("range-wise EPE", "static", "0-35")
        )

    ground_near = sum(
        int(
            (
                f.truth.flow_is_valid & f.truth.is_ground & (np.linalg.norm(f.lidar.points_m, axis=1) < 35)
            ).sum()
        )
        for f in frames[:-1]
    )
    assert ground_near > 0
    assert static_near(rows["dogflow"]) - static_near(rows["pooled"]) == ground_near
    assert rows["dogflow"].protocol == "dogflow" and "protocol dogflow" in format_tables(rows["dogflow"])


def test_run_never_modifies_its_input_even_read_only_or_symlinked(tmp_path):
    import hashlib
    import os

    src = write_scene(tmp_path / "data" / "scene.h5", _frames())
    link = tmp_path / "link.h5"
    link.symlink_to(src)
    digest = hashlib.sha256(src.read_bytes()).hexdigest()
    os.chmod(src, 0o444)
    os.chmod(src.parent, 0o555)  # (root ignores the mode: the listing below is the check that holds)
    beside = sorted(src.parent.iterdir())
    try:
        res = run_h5(link, "released", tmp_path / "out", progress=False)
    finally:
        os.chmod(src.parent, 0o755)
    assert sorted(src.parent.iterdir()) == beside  # not even a temporary appeared beside the input
    assert hashlib.sha256(src.read_bytes()).hexdigest() == digest and link.is_symlink()
    assert (tmp_path / "out" / "link_dogflow.h5") in res.written
    # a stale temporary of a killed run is cleaned up by the next; a read-only --out fails before running
    stale = tmp_path / "out" / ".link_dogflow.h5.999999999.x.adding"
    stale.write_bytes(b"")
    run_h5(link, "released", tmp_path / "out", progress=False)
    assert not stale.exists()


def test_an_unwritable_out_fails_before_dogflow_runs(tmp_path, monkeypatch):
    import pytest

    import scenarios.run_dogflow as runner
    from dogflow.errors import InputError

    src = write_scene(tmp_path / "scene.h5", _frames())
    blocked = tmp_path / "a_file"
    blocked.write_text("")  # --out names a file: no folder can be made there (also for root)
    monkeypatch.setattr(runner, "run_frames", lambda *a, **k: pytest.fail("DoGFlow ran"))
    with pytest.raises(InputError, match="cannot write there"):
        run_h5(src, "released", blocked / "sub", progress=False)
