"""`testbed report`: pooled numbers, findings and figures from a hand-made sweep folder with known rows."""

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from dogflow.errors import InputError
from scenarios.cli import main
from scenarios.report import DYNAMIC_IOU, STAGES, load, pooled, write_report

RANGES = [20.0, 60.0, 100.0, 140.0]
WEATHERS = ["clear", "fog"]
IOU = {"clear": [0.9, 0.8, 0.7, 0.6], "fog": [0.9, 0.6, 0.4, 0.2]}  # per range, seed 0; seed 1 is 0.1 lower


def _folder(tmp_path):
    rows, cells = [], []
    for r_i, r in enumerate(RANGES):
        for w in WEATHERS:
            for seed in (0, 1):
                key = f"k{r_i}{w}{seed}"
                iou = IOU[w][r_i] - 0.1 * seed
                recall = 1.0 if r < 100 else 0.3  # the radar stage fails from 100 m on
                for stage, metric, cls, motion, rbin, count, value in (
                    ("flow", "dynamic IoU", "all", "all", "all", 100, iou),
                    ("flow", "dynamic IoU", "all", "all", "all", 0, None),  # a row without data is skipped
                    ("2 dynamic radar", "recall", "all", "dynamic", "all", 10, recall),
                ):
                    params = {"scenario": "s", "range_m": r, "weather": w, "seed": seed, "preset": "paper"}
                    labels = {"stage": stage, "metric": metric, "class": cls, "motion": motion}
                    row = {"source": "flow", **labels, "range_bin": rbin, "count": count, "value": value}
                    rows.append({**params, "key": key, **row})
                cells.append(
                    {
                        **params,
                        "key": key,
                        "status": "done",
                        "error": None,
                        "simulate_s": 1.0,
                        "dogflow_s": 1.0,
                    }
                )
    pq.write_table(pa.Table.from_pylist(rows), tmp_path / "results.parquet")
    pq.write_table(pa.Table.from_pylist(cells), tmp_path / "cells.parquet")
    axes = [{"name": "range_m", "labels": RANGES}, {"name": "weather", "labels": WEATHERS}]
    sweep = {"name": "t", "description": "", "axes": axes, "seeds": [0, 1], "frames": 2, "presets": ["paper"]}
    (tmp_path / "sweep.json").write_text(json.dumps(sweep))
    return tmp_path


def test_pooling_is_count_weighted_within_a_seed_and_spread_over_seeds(tmp_path):
    data = load(_folder(tmp_path))
    assert data.axes == ["range_m", "weather"]
    by_weather = pooled(data, DYNAMIC_IOU, ["weather"])
    # seed 0 of fog pools 4 cells of equal count: mean of 0.9, 0.6, 0.4, 0.2; seed 1 is 0.1 lower
    fog = by_weather[("fog",)]
    assert fog.hi == pytest.approx(0.525) and fog.lo == pytest.approx(0.425)
    assert fog.mean == pytest.approx(0.475) and fog.seeds == 2


def test_report_finds_where_iou_and_the_radar_stage_fail(tmp_path):
    folder = _folder(tmp_path)
    path = write_report(folder)
    text = path.read_text()
    # fog, mean over seeds: 0.85, 0.55, 0.35, 0.15 -> below 0.5 from 100 m; clear: 0.85 ... 0.55 never
    assert "dynamic IoU falls below 0.5 from range_m = 100 in fog" in text
    assert "in clear" not in text
    assert f"the first stage to fall below 0.5 is {STAGES[0].label} (at 100)" in text
    figures = sorted(p.name for p in path.parent.glob("*.png"))
    assert figures == [
        "heatmap_range_m_weather.png",
        "metrics_vs_range_m.png",
        "metrics_vs_weather.png",
        "stages_range_m.png",
        "stages_weather.png",
    ]
    for name in figures:
        assert f"]({name})" in text


def test_report_of_a_folder_without_results_is_one_line(tmp_path, capsys):
    with pytest.raises(InputError, match="not a sweep folder"):
        write_report(tmp_path)
    assert main(["report", str(tmp_path)]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_report_of_a_damaged_sweep_folder_is_one_line(tmp_path, capsys):
    for name in ("results.parquet", "cells.parquet"):
        (tmp_path / name).write_bytes(b"PAR1 not really")
    (tmp_path / "sweep.json").write_text("{")
    with pytest.raises(InputError, match="not a readable sweep output"):
        write_report(tmp_path)
    assert main(["report", str(tmp_path)]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_a_one_axis_sweep_reports_its_headline_metrics_per_range_bin(tmp_path):
    # weather only; range-wise EPE in two bins with counts 30 / 10 (count-weighted within a seed)
    rows, cells = [], []
    epe = {"clear": (0.2, 0.6), "rain": (0.4, 1.0)}  # (0-35, 35-50) for seed 0; seed 1 adds 0.1
    for w in ("clear", "rain"):
        for seed in (0, 1):
            params = {"scenario": "s", "weather": w, "seed": seed, "preset": "paper", "key": f"{w}{seed}"}
            for rbin, count, value in (("0-35", 30, epe[w][0]), ("35-50", 10, epe[w][1])):
                labels = {"stage": "flow", "metric": "range-wise EPE", "class": "all", "motion": "dynamic"}
                rows.append(
                    {
                        **params,
                        "source": "flow",
                        **labels,
                        "range_bin": rbin,
                        "count": count,
                        "value": value + 0.1 * seed,
                    }
                )
            cells.append({**params, "status": "done", "error": None, "simulate_s": 1.0, "dogflow_s": 1.0})
    pq.write_table(pa.Table.from_pylist(rows), tmp_path / "results.parquet")
    pq.write_table(pa.Table.from_pylist(cells), tmp_path / "cells.parquet")
    sweep = {
        "name": "t",
        "description": "",
        "axes": [{"name": "weather", "labels": ["clear", "rain"]}],
        "seeds": [0, 1],
        "frames": 2,
        "presets": ["paper"],
    }
    (tmp_path / "sweep.json").write_text(json.dumps(sweep))
    lines = write_report(tmp_path).read_text().splitlines()
    assert "| metric \\ weather | clear | rain |" in lines
    # mean over seeds of 0.2 and 0.3 -> 0.25 (range 0.2-0.3); rain 35-50: 1.0 and 1.1 -> 1.05
    assert "| dynamic EPE 0-35 m (m) | 0.250 (0.200–0.300) | 0.450 (0.400–0.500) |" in lines
    assert "| dynamic EPE 35-50 m (m) | 0.650 (0.600–0.700) | 1.050 (1.000–1.100) |" in lines
    assert not any(line.startswith("| dynamic IoU") for line in lines)  # no cell has IoU rows: none printed
