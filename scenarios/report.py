"""`testbed report DIR`: figures (PNG) and a Markdown report from a sweep folder's tidy tables.

Reads DIR/results.parquet, DIR/cells.parquet and DIR/sweep.json. Every number is pooled the way the
metrics define it: within one seed, the cells of a group are combined count-weighted (sum count * value /
sum count over rows with data); across seeds the report shows the mean and the min-max spread.

Figures: range-wise dynamic EPE and dynamic IoU per weather (or per the first categorical axis), each
headline metric against each axis, a heatmap of the first two axes, and a stage breakdown per axis that
shows which DoGFlow stage fails first. Findings are sentences computed from the same pooled numbers.
"""

from __future__ import annotations

import io
import json
import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dogflow.errors import InputError
from scenarios.outputs import write_bytes_atomic, write_text_atomic

THRESHOLD = 0.5  # a stage fraction (recall, accuracy, completeness) below this counts as failing
DPI = 72


@dataclass(frozen=True)
class Metric:
    """One selector of the long-form rows; `good_high`: whether larger values are better."""

    label: str
    stage: str
    metric: str
    cls: str
    motion: str
    range_bin: str = "all"
    good_high: bool = True

    def matches(self, row: dict[str, Any]) -> bool:
        key = (row["stage"], row["metric"], row["class"], row["motion"], row["range_bin"])
        return key == (self.stage, self.metric, self.cls, self.motion, self.range_bin)


DYNAMIC_EPE = Metric("dynamic EPE (m)", "flow", "three-way EPE", "FD", "", good_high=False)
DYNAMIC_IOU = Metric("dynamic IoU", "flow", "dynamic IoU", "all", "all")
LSQ_ERROR = Metric(
    "LSQ velocity error (m/s)", "4 velocity LSQ", "velocity error", "all", "vector", good_high=False
)
# the stage fractions in pipeline order (1 = perfect), for the stage breakdown
STAGES = (
    Metric("radar dynamic recall", "2 dynamic radar", "recall", "all", "dynamic"),
    Metric("radar dynamic precision", "2 dynamic radar", "precision", "all", "dynamic"),
    Metric("CCL completeness", "3 CCL", "completeness", "all", "dynamic"),
    Metric("association accuracy", "6 association", "accuracy", "object", "all"),
    Metric("intensity split: objects kept", "7 intensity split", "objects kept", "object", "all"),
    Metric("HDBSCAN completeness", "8 HDBSCAN", "completeness", "object", "all", "clustered"),
    Metric("majority vote recall", "10 majority vote", "recall", "all", "dynamic"),
    Metric("closest candidate chosen", "11 disambiguation", "closest candidate chosen", "all", "dynamic"),
    Metric("moving points flagged dynamic", "12 flow", "moving points flagged dynamic", "object", "dynamic"),
)
HEADLINE = (DYNAMIC_EPE, DYNAMIC_IOU, STAGES[0], LSQ_ERROR)


@dataclass(frozen=True)
class Stat:
    """Pooled value: mean over seeds, with the min and max over seeds, and the number of seeds with data."""

    mean: float
    lo: float
    hi: float
    seeds: int


@dataclass
class Data:
    sweep: dict[str, Any]
    rows: list[dict[str, Any]]
    cells: list[dict[str, Any]]
    axes: list[str]  # swept columns with more than one value (scenario included when several)
    values: dict[str, list[Any]]  # each axis's values in sweep order

    def numeric(self, axis: str) -> bool:
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in self.values[axis])


def load(folder: Path) -> Data:
    paths = [folder / n for n in ("results.parquet", "cells.parquet", "sweep.json")]
    for p in paths:
        if not p.is_file():
            raise InputError(f"{folder}: not a sweep folder ({p.name} missing; run testbed sweep first)")
    try:
        sweep = json.loads(paths[2].read_text(encoding="utf-8"))
        rows = pq.read_table(paths[0]).to_pylist()
        cells = pq.read_table(paths[1]).to_pylist()
        columns = ["scenario", *(a["name"] for a in sweep["axes"])]
        missing = [c for c in columns if cells and c not in cells[0]]
        if missing:
            raise KeyError(missing[0])
    except (OSError, ValueError, KeyError, TypeError, pa.ArrowException) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{folder}: not a readable sweep output ({message}); rerun testbed sweep") from None
    values: dict[str, list[Any]] = {}
    for column in columns:
        seen: list[Any] = []
        for c in cells:
            if c[column] not in seen:
                seen.append(c[column])
        values[column] = seen
    axes = [c for c, v in values.items() if len(v) > 1]
    return Data(sweep, rows, cells, axes, values)


def pooled(data: Data, metric: Metric, by: Sequence[str]) -> dict[tuple[Any, ...], Stat]:
    """The metric per group of `by` columns: count-weighted within each seed, then mean/min/max over seeds."""
    sums: dict[tuple[Any, ...], list[float]] = defaultdict(lambda: [0.0, 0.0])
    for r in data.rows:
        if r["value"] is None or r["count"] <= 0 or not metric.matches(r):
            continue
        s = sums[(*(r[c] for c in by), r["seed"])]
        s[0] += r["count"] * r["value"]
        s[1] += r["count"]
    per_group: dict[tuple[Any, ...], list[float]] = defaultdict(list)
    for key, (total, count) in sums.items():
        per_group[key[:-1]].append(total / count)
    return {k: Stat(float(np.mean(v)), min(v), max(v), len(v)) for k, v in per_group.items()}


def _hue(data: Data, axis: str | None = None) -> str | None:
    """The categorical axis that colours lines: 'weather' if swept, else the first categorical one."""
    candidates = [a for a in data.axes if a != axis and not data.numeric(a)]
    return "weather" if "weather" in candidates else (candidates[0] if candidates else None)


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    """Write the figure atomically as a small palette PNG (64 colours suffice for line plots and heatmaps)."""
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, dpi=DPI, bbox_inches="tight")
    _plt().close(fig)
    buf.seek(0)
    png = io.BytesIO()
    Image.open(buf).convert("RGB").quantize(colors=64).save(png, format="PNG", optimize=True)
    return write_bytes_atomic(path, png.getvalue())


def _line(ax: Any, xs: list[Any], stats: list[Stat | None], label: str | None, numeric: bool) -> None:
    pos = list(xs) if numeric else list(range(len(xs)))
    m = [s.mean if s else math.nan for s in stats]
    lo = [s.lo if s else math.nan for s in stats]
    hi = [s.hi if s else math.nan for s in stats]
    (line,) = ax.plot(pos, m, marker="o", ms=3, label=label)
    ax.fill_between(pos, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    if not numeric:
        ax.set_xticks(pos, [str(x) for x in xs], rotation=30, ha="right")


def range_figure(data: Data, out: Path) -> Path | None:
    """Range-wise dynamic EPE and dynamic IoU per range bin, one line per weather, seed spread shaded."""
    bins = [b for b in _bins(data) if b != "mean" and "summary" not in b]
    if not bins:
        return None
    hue = _hue(data)
    groups = data.values[hue] if hue else [None]
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(9, 3.2))
    for ax, base in zip(axs, (DYNAMIC_EPE, DYNAMIC_IOU), strict=True):
        epe = base is DYNAMIC_EPE
        metric = Metric(
            base.label, "flow", "range-wise EPE" if epe else "dynamic IoU", "all", "dynamic" if epe else "all"
        )
        for g in groups:
            stats = [
                pooled(data, Metric(**{**metric.__dict__, "range_bin": b}), [hue] if hue else []).get(
                    (g,) if hue else ()
                )
                for b in bins
            ]
            _line(ax, bins, stats, str(g) if hue else None, numeric=False)
        ax.set_xlabel("range bin (m)")
        ax.set_ylabel(base.label)
        ax.grid(alpha=0.3)
    if hue:
        axs[1].legend(fontsize=7, title=hue, title_fontsize=7)
    fig.suptitle("range-wise dynamic EPE and IoU (shaded: min-max over seeds)", fontsize=9)
    return _save(fig, out / "rangewise.png")


def _bins(data: Data) -> list[str]:
    seen: list[str] = []
    for r in data.rows:
        if r["metric"] == "range-wise EPE" and r["motion"] == "dynamic" and r["range_bin"] not in seen:
            seen.append(r["range_bin"])
    return seen


def axis_figure(data: Data, axis: str, out: Path) -> Path:
    """Each headline metric against one axis; lines per weather (or another categorical axis)."""
    hue = _hue(data, axis)
    groups = data.values[hue] if hue else [None]
    xs = data.values[axis]
    plt = _plt()
    fig, axs = plt.subplots(1, len(HEADLINE), figsize=(3.2 * len(HEADLINE), 3.0))
    for ax, metric in zip(axs, HEADLINE, strict=True):
        table = pooled(data, metric, [axis, hue] if hue else [axis])
        for g in groups:
            stats = [table.get((x, g) if hue else (x,)) for x in xs]
            _line(ax, xs, stats, str(g) if hue else None, data.numeric(axis))
        ax.set_xlabel(axis)
        ax.set_title(metric.label, fontsize=9)
        ax.grid(alpha=0.3)
    if hue:
        axs[-1].legend(fontsize=7, title=hue, title_fontsize=7)
    return _save(fig, out / f"metrics_vs_{_safe(axis)}.png")


def heatmap_figure(data: Data, a: str, b: str, out: Path) -> Path:
    """Dynamic EPE and dynamic IoU over two axes (pooled over seeds and the other axes)."""
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(10, 0.6 + 0.35 * len(data.values[a]) + 1.5))
    for ax, metric in zip(axs, (DYNAMIC_EPE, DYNAMIC_IOU), strict=True):
        table = pooled(data, metric, [a, b])
        cell = [[table.get((x, y)) for y in data.values[b]] for x in data.values[a]]
        grid = np.array([[s.mean if s else np.nan for s in row] for row in cell])
        cmap = "viridis_r" if not metric.good_high else "viridis"
        im = ax.imshow(grid, aspect="auto", cmap=cmap, interpolation="nearest")
        ax.set_xticks(range(len(data.values[b])), [str(v) for v in data.values[b]], rotation=30, ha="right")
        ax.set_yticks(range(len(data.values[a])), [str(v) for v in data.values[a]])
        ax.set_xlabel(b)
        ax.set_ylabel(a)
        ax.set_title(metric.label, fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8)
    return _save(fig, out / f"heatmap_{_safe(a)}_{_safe(b)}.png")


def stage_figure(data: Data, axis: str, out: Path) -> Path:
    """The stage fractions along one axis (lines for a numeric axis, a stage x value heatmap otherwise)."""
    xs = data.values[axis]
    tables = [pooled(data, m, [axis]) for m in STAGES]
    plt = _plt()
    if data.numeric(axis):
        fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.4), gridspec_kw={"width_ratios": [2, 1]})
        for m, t in zip(STAGES, tables, strict=True):
            _line(ax, xs, [t.get((x,)) for x in xs], m.label, numeric=True)
        ax.axhline(THRESHOLD, color="k", lw=0.8, ls="--")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel(axis)
        ax.set_ylabel("fraction (1 = perfect)")
        ax.legend(fontsize=6, ncol=3, loc="upper center", bbox_to_anchor=(0.75, -0.18))
        ax.grid(alpha=0.3)
        lsq = pooled(data, LSQ_ERROR, [axis])
        _line(ax2, xs, [lsq.get((x,)) for x in xs], None, numeric=True)
        ax2.set_xlabel(axis)
        ax2.set_title(LSQ_ERROR.label, fontsize=9)
        ax2.grid(alpha=0.3)
    else:
        grid = np.array([[t[(x,)].mean if (x,) in t else np.nan for x in xs] for t in tables])
        fig, ax = plt.subplots(figsize=(2.5 + 0.6 * len(xs), 3.6))
        im = ax.imshow(grid, aspect="auto", cmap="RdYlGn", vmin=0, vmax=1, interpolation="nearest")
        for (i, j), v in np.ndenumerate(grid):
            if np.isfinite(v):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=6)
        ax.set_xticks(range(len(xs)), [str(x) for x in xs], rotation=30, ha="right")
        ax.set_yticks(range(len(STAGES)), [m.label for m in STAGES], fontsize=7)
        ax.set_xlabel(axis)
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle(f"stage breakdown along {axis} (pooled over seeds and other axes)", fontsize=9)
    return _save(fig, out / f"stages_{_safe(axis)}.png")


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in name).strip("_")


def _fmt(s: Stat | None, digits: int = 3) -> str:
    if s is None:
        return "—"
    spread = f" ({s.lo:.{digits}f}–{s.hi:.{digits}f})" if s.seeds > 1 else ""
    return f"{s.mean:.{digits}f}{spread}"


def findings(data: Data) -> list[str]:
    """Short sentences computed from the pooled numbers."""
    out = []
    failed = [c for c in data.cells if c["status"] != "done"]
    if failed:
        out.append(f"{len(failed)} of {len(data.cells)} cells failed; the first: {failed[0]['error']}")
    for axis in [a for a in data.axes if data.numeric(a)]:
        hue = _hue(data, axis)
        table = pooled(data, DYNAMIC_IOU, [axis, hue] if hue else [axis])
        for g in data.values[hue] if hue else [None]:
            series = [(x, table.get((x, g) if hue else (x,))) for x in data.values[axis]]
            beyond = _falls_below(series, THRESHOLD)
            where = f" in {g}" if hue else ""
            if beyond is not None:
                out.append(f"dynamic IoU falls below {THRESHOLD} from {axis} = {beyond:g}{where}")
            blind = _no_data_from(series)
            if blind is not None:
                out.append(f"no lidar point is judged for dynamic IoU from {axis} = {blind:g}{where}")
        first = []
        for m in STAGES:
            t = pooled(data, m, [axis])
            x = _falls_below([(v, t.get((v,))) for v in data.values[axis]], THRESHOLD)
            if x is not None:
                first.append((x, m.label))
        if first:
            first.sort(key=lambda p: p[0])
            order = ", then ".join(f"{label} (at {x:g})" for x, label in first[:3])
            out.append(f"along {axis}, the first stage to fall below {THRESHOLD} is {order}")
    for axis in [a for a in data.axes if not data.numeric(a)]:
        tables = [(m, pooled(data, m, [axis])) for m in STAGES]
        for x in data.values[axis]:
            scored = [(t[(x,)].mean, m.label) for m, t in tables if (x,) in t]
            if scored:
                value, label = min(scored)
                if value < THRESHOLD:
                    out.append(f"{axis} = {x}: weakest stage {label} ({value:.2f})")
    lsq = pooled(data, LSQ_ERROR, data.axes)
    if len(lsq) > 1:
        key, worst_lsq = max(lsq.items(), key=lambda kv: kv[1].mean)
        name = ", ".join(f"{a} = {v}" for a, v in zip(data.axes, key, strict=True))
        median = float(np.median([s.mean for s in lsq.values()]))
        out.append(f"largest LSQ velocity error {worst_lsq.mean:.2f} m/s at {name} (median {median:.2f} m/s)")
    epe = pooled(data, DYNAMIC_EPE, data.axes)
    if len(epe) > 1:
        worst = max(epe.items(), key=lambda kv: kv[1].mean)
        best = min(epe.items(), key=lambda kv: kv[1].mean)
        name = ", ".join(f"{a} = {v}" for a, v in zip(data.axes, worst[0], strict=True))
        out.append(f"largest dynamic EPE {worst[1].mean:.3f} m at {name} (smallest {best[1].mean:.3f} m)")
    return out


def _falls_below(series: list[tuple[Any, Stat | None]], threshold: float) -> Any:
    """The first x from which the value stays below `threshold` (None if it never does or never rises)."""
    known = [(x, s.mean) for x, s in series if s is not None]
    if not known or known[0][1] < threshold:
        return None
    for i, (x, _) in enumerate(known):
        if all(v < threshold for _, v in known[i:]):
            return x
    return None


def _no_data_from(series: list[tuple[Any, Stat | None]]) -> Any:
    """The first x from which no value exists (after at least one that does), else None."""
    for i, (x, s) in enumerate(series):
        if i and s is None and all(t is None for _, t in series[i:]) and series[0][1] is not None:
            return x
    return None


def _pivot(data: Data, metric: Metric, a: str, b: str) -> list[str]:
    table = pooled(data, metric, [a, b])
    head = f"| {metric.label}: {a} \\ {b} | " + " | ".join(str(v) for v in data.values[b]) + " |"
    lines = [head, "|" + "---|" * (len(data.values[b]) + 1)]
    for x in data.values[a]:
        lines.append(f"| {x} | " + " | ".join(_fmt(table.get((x, y)), 3) for y in data.values[b]) + " |")
    return lines


def _headline_table(data: Data, axis: str) -> list[str]:
    """DoGFlow's headline metrics along one axis: dynamic EPE and IoU over all ranges, then per range bin
    that holds data."""
    xs = data.values[axis]
    rows = [DYNAMIC_EPE, DYNAMIC_IOU]
    for b in (b for b in _bins(data) if b != "mean" and "summary" not in b):
        rows.append(Metric(f"dynamic EPE {b} m (m)", "flow", "range-wise EPE", "all", "dynamic", b, False))
        rows.append(Metric(f"dynamic IoU {b} m", "flow", "dynamic IoU", "all", "all", b))
    lines = [f"| metric \\ {axis} | " + " | ".join(str(x) for x in xs) + " |", "|" + "---|" * (len(xs) + 1)]
    for m in rows:
        t = pooled(data, m, [axis])
        if t:  # a range bin no cell reaches is left out
            lines.append(f"| {m.label} | " + " | ".join(_fmt(t.get((x,)), 3) for x in xs) + " |")
    return lines


def _stage_table(data: Data, axis: str) -> list[str]:
    xs = data.values[axis]
    lines = [f"| stage \\ {axis} | " + " | ".join(str(x) for x in xs) + " |", "|" + "---|" * (len(xs) + 1)]
    for m in (*STAGES, LSQ_ERROR):
        t = pooled(data, m, [axis])
        lines.append(f"| {m.label} | " + " | ".join(_fmt(t.get((x,)), 2) for x in xs) + " |")
    return lines


def write_report(folder: Path, out: Path | None = None) -> Path:
    """Figures and report.md for the sweep in `folder`; returns the report's path."""
    data = load(folder)
    dest = out if out is not None else folder / "report"
    dest.mkdir(parents=True, exist_ok=True)
    figures: list[tuple[str, Path]] = []
    rng = range_figure(data, dest)
    if rng is not None:
        figures.append(("Range-wise dynamic EPE and IoU", rng))
    for axis in data.axes:
        figures.append((f"Headline metrics against {axis}", axis_figure(data, axis, dest)))
    if len(data.axes) >= 2:
        a, b = data.axes[0], data.axes[1]
        if len(data.values[a]) < len(data.values[b]):
            a, b = b, a
        figures.append((f"{a} × {b}", heatmap_figure(data, a, b, dest)))
    for axis in data.axes:
        figures.append((f"Stage breakdown along {axis}", stage_figure(data, axis, dest)))
    done = sum(c["status"] == "done" for c in data.cells)
    sweep = data.sweep
    lines = [
        f"# Sweep report: {sweep['name']}",
        "",
        sweep.get("description", ""),
        "",
        f"{len(data.cells)} cells ({done} done), {len(sweep['seeds']) or 1} seed(s), "
        f"{sweep['frames'] or 'scenario'} frames per cell, DoGFlow preset(s) {', '.join(sweep['presets'])}; "
        f"axes: " + (", ".join(f"{a} ({len(data.values[a])} values)" for a in data.axes) or "none") + ".",
        "Values: mean over seeds (min–max over seeds in brackets), each seed's cells pooled count-weighted.",
        "",
        "## Findings",
        "",
        *(f"- {f}" for f in findings(data) or ["nothing crossed the thresholds"]),
        "",
        "## Tables",
        "",
    ]
    if len(data.axes) >= 2:
        a, b = (data.axes[0], data.axes[1])
        if len(data.values[a]) < len(data.values[b]):
            a, b = b, a
        for metric in (DYNAMIC_EPE, DYNAMIC_IOU):
            lines += [*_pivot(data, metric, a, b), ""]
    if len(data.axes) == 1:  # two axes have their pivots above
        lines += [*_headline_table(data, data.axes[0]), ""]
    for axis in data.axes[:1]:
        lines += [*_stage_table(data, axis), ""]
    lines += ["## Figures", ""]
    for title, path in figures:
        lines += [f"### {title}", "", f"![{title}]({path.name})", ""]
    failed = [c for c in data.cells if c["status"] != "done"]
    if failed:
        lines += ["## Failed cells", "", "| key | error |", "|---|---|"]
        lines += [f"| {c['key']} | {c['error']} |" for c in failed]
    return write_text_atomic(dest / "report.md", "\n".join(lines) + "\n")
