"""scenarios.gate: the default suite passes on its baseline; injected regressions each make it fail."""

import dataclasses
import functools
import json
import shutil
import xml.etree.ElementTree as ET

import pytest

import sim.simulate
from dogflow.errors import InputError
from scenarios import gate as gate_module
from scenarios.cell import simulate_frames
from scenarios.cli import main
from scenarios.gate import GATES, Check, frames_sha256, load_suite, run_gate, update_baseline, verdict

CACHE: dict = {}  # simulated frames by scene, shared by the tests (the simulator is deterministic)


def _run(suite, hook=None):
    return run_gate(suite, config_hook=hook, frames_cache=CACHE)


@pytest.fixture
def suite_copy(tmp_path):
    shutil.copytree(GATES, tmp_path / "gates")
    return load_suite(tmp_path / "gates" / "default.toml")


def _failing(report):
    return {r.check.key: r.verdict for r in report.checks if r.verdict in gate_module.FAILING}


def test_default_suite_passes_on_its_committed_baseline():
    report = _run(load_suite("default"))
    assert [c.verdict for c in report.cells] == ["pass"] * len(report.cells)
    assert report.passed, report.markdown()


def _released_drop(name, config):
    return dataclasses.replace(config, ccl=dataclasses.replace(config.ccl, drop_first_cluster=True))


def _no_split_in_fog(name, config):
    if name != "fog_snow":
        return config
    return dataclasses.replace(config, lidar=dataclasses.replace(config.lidar, intensity_threshold=0.0))


def _delta_dyn_x10(name, config):
    radar = dataclasses.replace(config.radar, dynamic_threshold_mps=10 * config.radar.dynamic_threshold_mps)
    return dataclasses.replace(config, radar=radar)


@pytest.mark.parametrize(
    ("hook", "expected"),
    [
        (_released_drop, "slow_crossing | flow | dynamic IoU | all | all | all"),
        (_no_split_in_fog, "fog_snow | 7 intensity split | objects kept | object | all | all"),
        (_delta_dyn_x10, "slow_crossing | 2 dynamic radar | recall | all | dynamic | all"),
    ],
    ids=["released dropped first cluster", "intensity split off in fog", "delta_dyn x 10"],
)
def test_injected_dogflow_regression_fails_the_gate(hook, expected):
    report = _run(load_suite("default"), hook)
    assert not report.passed
    assert expected in _failing(report)
    assert [c.verdict for c in report.cells] == ["pass"] * len(report.cells)  # the simulation is unchanged


def test_one_sample_lidar_timing_offset_changes_the_simulated_output(monkeypatch):
    original = sim.simulate.rig_sweeps  # every lidar's sweep of a frame (sim.lidar.rig_sweeps)

    def one_sample_late(lidars, ego, frame_time_s, timing):
        spec = lidars[0].spec
        return original(lidars, ego, frame_time_s + spec.sweep_s / spec.azimuth_columns, timing)

    monkeypatch.setattr(sim.simulate, "rig_sweeps", one_sample_late)
    full = load_suite("default")
    suite = dataclasses.replace(
        full, cells=full.cells[:1], checks=[c for c in full.checks if c.cell == full.cells[0].name]
    )
    report = run_gate(suite)  # simulated afresh, not from the cache
    assert [c.verdict for c in report.cells] == ["CHANGED"]
    assert not report.passed
    assert "simulated output changed" in report.markdown()


def test_update_baseline_records_the_change_and_then_passes(suite_copy):
    before = json.loads(suite_copy.baseline_path.read_text())
    failing = _run(suite_copy, _delta_dyn_x10)
    assert not failing.passed
    diff = update_baseline(failing)
    key = "slow_crossing | 2 dynamic radar | recall | all | dynamic | all"
    line = next(row for row in diff.splitlines() if row.startswith(f"| {key} |"))
    assert f"| {before['checks'][key]['value']:.4g} | {failing.measured[key]['value']:.4g} |" in line
    after = json.loads(suite_copy.baseline_path.read_text())
    assert after["checks"][key]["value"] == failing.measured[key]["value"]
    # the updated baseline passes everything but the hard limit the change violates
    again = _run(suite_copy, _delta_dyn_x10)
    assert _failing(again) == {key: "OVER LIMIT"}
    # an update that keeps within every limit passes outright
    relaxed = _run(suite_copy, _released_drop)
    update_baseline(relaxed)
    assert _run(suite_copy, _released_drop).passed


def test_cli_gate_writes_markdown_and_junit_and_exits_on_regression(suite_copy, tmp_path, monkeypatch):
    monkeypatch.setattr(gate_module, "run_gate", functools.partial(run_gate, frames_cache=CACHE))
    out = tmp_path / "out"
    assert main(["gate", str(suite_copy.path), "--out", str(out)]) == 0
    junit = ET.parse(out / "gate-default.xml").getroot()
    assert junit.get("failures") == "0" and int(junit.get("tests")) == len(suite_copy.checks) + 3
    # a baseline 0.2 better than what the code does: the regression is reported and the exit code is 1
    data = json.loads(suite_copy.baseline_path.read_text())
    key = "motorway | flow | dynamic IoU | all | all | all"
    data["checks"][key]["value"] += 0.2
    suite_copy.baseline_path.write_text(json.dumps(data))
    assert main(["gate", str(suite_copy.path), "--out", str(out)]) == 1
    table = (out / "gate-default.md").read_text()
    assert "# Gate `default`: FAIL" in table
    row = next(r for r in table.splitlines() if r.startswith("| motorway | flow | dynamic IoU |"))
    assert row.endswith("| REGRESSED |") and "| -0.2 |" in row
    junit = ET.parse(out / "gate-default.xml").getroot()
    assert junit.get("failures") == "1"
    assert main(["gate", str(suite_copy.path), "--out", str(out), "--update-baseline"]) == 0
    assert (out / "gate-default-baseline-diff.md").is_file()
    assert main(["gate", str(suite_copy.path), "--out", str(out)]) == 0


def _check(direction, limit=None, abs_tol=0.01, rel_tol=0.1, min_count=5):
    return Check("c", "s", "m", "all", "all", "all", direction, abs_tol, rel_tol, limit, min_count)


def test_verdicts_by_hand():
    # tolerance max(0.01, 0.1 * 0.5) = 0.05 around the baseline 0.5
    assert verdict(_check("higher"), 0.5, 0.46, 10) == "pass"
    assert verdict(_check("higher"), 0.5, 0.44, 10) == "REGRESSED"
    assert verdict(_check("higher"), 0.5, 0.56, 10) == "improved"
    assert verdict(_check("lower"), 0.5, 0.56, 10) == "REGRESSED"
    assert verdict(_check("both"), 0.5, 0.56, 10) == "CHANGED"
    assert verdict(_check("higher", limit=0.48), 0.5, 0.47, 10) == "OVER LIMIT"  # within tolerance, below
    assert verdict(_check("lower", limit=0.52), 0.5, 0.53, 10) == "OVER LIMIT"
    assert verdict(_check("higher"), 0.5, 0.5, 4) == "TOO FEW"
    assert verdict(_check("higher"), 0.5, None, 10) == "MISSING"
    assert verdict(_check("higher"), None, 0.5, 10) == "NO BASELINE"


def test_frames_hash_sees_one_changed_value():
    frames = simulate_frames(load_suite("default").cells[-1].spec)
    before = frames_sha256(frames)
    points = frames[0].lidar.points_m.copy()
    points[0, 0] = float(points[0, 0]) + 1e-9
    changed = [dataclasses.replace(frames[0], lidar=dataclasses.replace(frames[0].lidar, points_m=points))]
    assert frames_sha256(changed + frames[1:]) != before
    assert frames_sha256(list(frames)) == before


def test_bad_suites_get_one_clear_error(tmp_path):
    path = tmp_path / "bad.toml"
    head = '[suite]\nname = "bad"\n[[check]]\ncell = "nope"\nstage = "s"\nmetric = "m"\n'
    path.write_text(head + 'direction = "up"\n')
    with pytest.raises(InputError, match=r"check\[0\]\.direction: 'up'; allowed: one of 'higher'"):
        load_suite(path)
    path.write_text(head + 'direction = "higher"\n')
    with pytest.raises(InputError, match=r"check\[0\]\.cell: 'nope' is not a cell"):
        load_suite(path)
    with pytest.raises(InputError, match="no such gate suite"):
        load_suite("missing_suite")
