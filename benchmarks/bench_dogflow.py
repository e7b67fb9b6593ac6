"""Benchmark (not a test): DoGFlow per-stage time per frame pair, fast path vs the straightforward reference.

Reference path = the same config with `as_reference()`: lsq_linear on every radar cluster, the `hdbscan`
package's own fit on every clustering-input point, brute-force nearest neighbours everywhere (the fast path
builds the spanning tree of `lidar.spanning_tree`, exact or approximate, compiled, and extracts the
clusters with a compiled kernel). Both run on the same synthetic frame pair (~150k lidar points, ~3k radar
points) in the same process, the HDBSCAN memo emptied before every run, the current scan's ground handed
over as a sequence runner does (one ground segmentation per pair: the next scan's). The script prints per
stage the best wall time of the repeats, their ratio and whether every array that stage produces is
bit-identical; the stages other than HDBSCAN together; then on that pair's clustering input, for either
spanning tree, each timed once per repeat and alternated: the `hdbscan` package's own fit (in the preset's
mode: the floor), its tree alone against the compiled tree, the whole pair with the package's tree
(`hdbscan_boruvka.USE_COMPILED` off) against the pair with the compiled tree, whether those outputs are
bit-identical and the labels the package fit's; a rerun that finds the labels memoised; whether every array
of the two outputs is bit-identical (and any difference). It never asserts a time. On a shared machine take
the ratios, not the absolute times.

    .venv/bin/python benchmarks/bench_dogflow.py [--repeat 3] [--ref-repeat 1] [--presets paper,released]
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "dogflow"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's dogflow, not an installed one

from dogflow_synth import highway, make_pair

import dogflow.stages.hdbscan_boruvka as hdbscan_boruvka
import dogflow.stages.lidar_clustering as lidar_clustering
from dogflow.config import DoGFlowConfig, preset
from dogflow.pipeline import FlowEstimate, StageTimer, estimate_flow
from dogflow.stages.ground import remove_ground
from dogflow.stages.hdbscan_boruvka import compiled_single_linkage, package_single_linkage
from dogflow.stages.lidar_clustering import clustering_features

HDBSCAN = "8 HDBSCAN"
Tree = Literal["approximate", "exact"]  # lidar.spanning_tree


def _stage_outputs(est: FlowEstimate) -> dict[str, tuple[np.ndarray, ...]]:
    """The arrays each stage produces (the timer's stage names)."""
    comp, vel, cands = est.compensation, est.cluster_velocities, est.candidates
    return {
        "1 ego compensation": tuple(_arrays(comp).values()),
        "2 dynamic radar": (est.radar_dynamic,),
        "3 CCL": (est.radar_cluster,),
        "4 velocity LSQ": (*_arrays(vel).values(), est.radar_velocity_mps),
        "5 ground removal": (est.ground, est.ego_box, est.next_ground, est.next_ego_box),
        "6 association": (est.vote_radar, est.noise_radar),
        "7 intensity split": (est.cluster_input, est.low, est.seed),
        HDBSCAN: (est.cluster_label,),
        "9 reassignment": (est.cluster_label,),
        "10 majority vote": (est.cluster_dynamic, est.vote_counts),
        "11 disambiguation": tuple(_arrays(cands).values()),
        "12 flow assembly": (est.flow_m, est.lidar_dynamic, est.point_velocity_mps),
    }


def _arrays(obj: object, prefix: str = "") -> dict[str, np.ndarray]:
    """Every array of a (nested) output dataclass, by dotted name."""
    out: dict[str, np.ndarray] = {}
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray):
            out[prefix + f.name] = v
        elif dataclasses.is_dataclass(v) and f.name != "config":
            out.update(_arrays(v, prefix + f.name + "."))
    return out


def _identical(a: FlowEstimate, b: FlowEstimate, stage: str) -> str:
    xa, xb = _stage_outputs(a).get(stage, ()), _stage_outputs(b).get(stage, ())
    same = len(xa) == len(xb) and all(
        np.array_equal(u, v, equal_nan=u.dtype.kind == "f") for u, v in zip(xa, xb, strict=True)
    )
    return "yes" if same else "no"


def _differing_arrays(a: FlowEstimate, b: FlowEstimate) -> list[str]:
    """Names of the output arrays that are not bit-identical (NaN equal to NaN)."""
    xa, xb = _arrays(a), _arrays(b)
    return [k for k in xa if not np.array_equal(xa[k], xb[k], equal_nan=xa[k].dtype.kind == "f")]


def _hdbscan_rows(pair, cfg: DoGFlowConfig, fast: FlowEstimate, repeat: int, ground) -> None:
    """On this pair's clustering input, for either spanning tree (`lidar.spanning_tree`), alternated, best
    of `repeat`, each run once per repeat: the `hdbscan` package's whole fit (`fit_predict`; in the
    preset's mode the floor of the pair), its spanning + single-linkage tree alone (the reference tree),
    the compiled tree, and the whole pair with the package's tree (`hdbscan_boruvka.USE_COMPILED` off: the
    pair before the compiled tree) and with the compiled one; whether the two pairs' outputs are
    bit-identical and their labels the package fit's, and how many points the two trees label apart."""
    import hdbscan

    idx = np.flatnonzero(fast.cluster_input)
    lidar = pair.current.lidar
    x = clustering_features(lidar.points_m, lidar.intensity, idx, cfg.lidar.use_intensity_feature)
    ms = cfg.lidar.min_samples or cfg.lidar.min_cluster_size
    modes: dict[Tree, bool] = {"approximate": True, "exact": False}
    configs = {
        m: dataclasses.replace(cfg, lidar=dataclasses.replace(cfg.lidar, spanning_tree=m)) for m in modes
    }
    labels: dict[Tree, np.ndarray] = {}
    pairs: dict[tuple[Tree, bool], FlowEstimate] = {}

    def fit(mode: Tree) -> None:
        labels[mode] = hdbscan.HDBSCAN(
            min_cluster_size=cfg.lidar.min_cluster_size,
            min_samples=cfg.lidar.min_samples,
            cluster_selection_epsilon=cfg.lidar.cluster_selection_epsilon_m,
            approx_min_span_tree=modes[mode],
            core_dist_n_jobs=1,
        ).fit_predict(x)

    def pipeline(mode: Tree, compiled: bool) -> None:
        lidar_clustering._MEMO.clear()
        hdbscan_boruvka.USE_COMPILED = compiled
        try:
            pairs[mode, compiled] = estimate_flow(pair, configs[mode], current_ground=ground)
        finally:
            hdbscan_boruvka.USE_COMPILED = True

    runs: dict[tuple[Tree, str], Callable[[], object]] = {}
    for mode, approximate in modes.items():
        runs[mode, "fit"] = functools.partial(fit, mode)
        runs[mode, "package tree"] = functools.partial(package_single_linkage, x, ms, approximate)
        runs[mode, "compiled tree"] = functools.partial(compiled_single_linkage, x, ms, approximate)
        runs[mode, "pair, package tree"] = functools.partial(pipeline, mode, False)
        runs[mode, "pair, compiled tree"] = functools.partial(pipeline, mode, True)
    best = dict.fromkeys(runs, np.inf)
    for _ in range(repeat):
        for key, run in runs.items():
            start = time.perf_counter()
            run()
            best[key] = min(best[key], time.perf_counter() - start)
    print(
        f"HDBSCAN on this input ({len(idx)} points; alternated, best of {repeat}, load "
        f"{os.getloadavg()[0]:.1f}; the preset's tree: {cfg.lidar.spanning_tree}), ms; tree ratio = package "
        "tree / compiled; pair ratio = pair with the package's tree / with the compiled one"
    )
    print(
        f"{'tree':<12}{'package fit':>12}{'package tree':>13}{'compiled':>9}{'ratio':>7}"
        f"{'pair, package':>14}{'pair, compiled':>15}{'ratio':>7}{'pair / fit':>11}  outputs"
    )
    for mode in modes:
        fit_s, tree_s, compiled_s = (best[mode, k] for k in ("fit", "package tree", "compiled tree"))
        before, after = best[mode, "pair, package tree"], best[mode, "pair, compiled tree"]
        same_pairs = not _differing_arrays(pairs[mode, False], pairs[mode, True])
        same_fit = cfg.lidar.scope == "all" and np.array_equal(
            labels[mode], pairs[mode, True].cluster_label[idx]
        )
        print(
            f"{mode:<12}{fit_s * 1e3:>12.1f}{tree_s * 1e3:>13.1f}{compiled_s * 1e3:>9.1f}"
            f"{tree_s / compiled_s:>7.2f}{before * 1e3:>14.1f}{after * 1e3:>15.1f}"
            f"{before / after:>7.2f}{after / fit_s:>11.2f}  "
            f"{'bit-identical' if same_pairs else 'DIFFER'} with either tree, labels "
            f"{'bit-identical to' if same_fit else 'NOT compared with / DIFFER from'} the package fit's"
        )
    approx, exact = pairs["approximate", True], pairs["exact", True]
    apart = _points_apart(approx.cluster_label[idx], exact.cluster_label[idx])
    print(
        f"  {apart} of {len(idx)} points in another cluster with the approximate tree; mean EPE on moving "
        f"points approximate / exact {_moving_epe(pair, approx):.4f} / {_moving_epe(pair, exact):.4f} m"
    )


def _points_apart(a: np.ndarray, b: np.ndarray) -> int:
    """Points whose cluster differs between two labelings up to renaming: each cluster of b matched to the
    label of a most of its points carry (noise only to noise), the others counted."""
    apart = 0
    for label in np.unique(b):
        inside = b == label
        if label < 0:
            apart += int((a[inside] >= 0).sum())
            continue
        _, counts = np.unique(a[inside], return_counts=True)
        apart += int(inside.sum() - counts.max())
    return apart


def _moving_epe(pair, est: FlowEstimate) -> float:
    tr = pair.current.truth
    moving = tr.instance_id > 0
    return float(np.linalg.norm(est.flow_m - tr.flow_m, axis=1)[moving].mean())


def _run(pair, cfg, repeat: int, ground) -> tuple[FlowEstimate, dict[str, float], float]:
    """Best wall time of `repeat` runs, per stage and in total (the least disturbed by other load)."""
    runs: list[dict[str, float]] = []
    totals = []
    est = None
    for _ in range(repeat):
        lidar_clustering._MEMO.clear()  # time HDBSCAN itself, not the memo
        timer = StageTimer()
        start = time.perf_counter()
        est = estimate_flow(pair, cfg, timer, current_ground=ground)
        totals.append(time.perf_counter() - start)
        runs.append(timer.seconds)
    assert est is not None
    best = {k: min(r[k] for r in runs) for k in runs[0]}
    return est, best, min(totals)


def _same_partition(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> bool:
    """Do two labelings agree (up to renaming) on the points of `mask` (clusters >= 0, others < 0)?"""
    x, y = a[mask], b[mask]
    if ((x >= 0) != (y >= 0)).any():
        return False
    m = x >= 0
    pairs = np.unique(np.column_stack([x[m], y[m]]), axis=0)
    return len(np.unique(pairs[:, 0])) == len(pairs) == len(np.unique(pairs[:, 1]))


def compare(fast: FlowEstimate, ref: FlowEstimate) -> list[str]:
    """Every difference between the two outputs, as readable lines (empty = identical)."""
    out = []
    dv = np.abs(fast.cluster_velocities.velocity_mps - ref.cluster_velocities.velocity_mps)
    if dv.size and dv.max() > 1e-9:
        out.append(f"radar cluster velocity: max |Δ| {dv.max():.2e} m/s")
    if not np.array_equal(fast.radar_cluster, ref.radar_cluster):
        out.append("radar CCL labels differ")
    for name in ("vote_radar", "noise_radar", "cluster_input", "ground"):
        a, b = getattr(fast, name), getattr(ref, name)
        if not np.array_equal(a, b):
            out.append(f"{name}: {(a != b).sum()} points differ")
    relevant = fast.lidar_dynamic | ref.lidar_dynamic
    if not _same_partition(fast.cluster_label, ref.cluster_label, relevant):
        out.append("lidar clusters differ on points dynamic in either output")
    nd = int((fast.lidar_dynamic != ref.lidar_dynamic).sum())
    if nd:
        out.append(f"dynamic mask: {nd} of {int(relevant.sum())} dynamic points differ")
    df = np.abs(fast.flow_m - ref.flow_m).max()
    if df > 1e-9:
        n = int((np.abs(fast.flow_m - ref.flow_m).max(axis=1) > 1e-9).sum())
        out.append(f"flow: {n} points differ, max |Δ| {df:.3f} m")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs of the fast path (best taken)")
    ap.add_argument("--ref-repeat", type=int, default=1, help="runs of the reference path (best taken)")
    ap.add_argument("--noise", type=float, default=0.05, help="Doppler noise, m/s")
    ap.add_argument("--presets", default="paper,corrected,released")
    ap.add_argument("--seeds", default="1", help="comma-separated scene seeds")
    ap.add_argument(
        "--scope",
        choices=("all", "relevant"),
        default="all",
        help="lidar.scope of the fast path (relevant: opt-in)",
    )
    args = ap.parse_args()
    estimate_flow(
        make_pair(highway(2, lidar_points=5000, radar_static=100)), preset("paper")
    )  # imports, warm-up
    for seed in [int(s) for s in args.seeds.split(",")]:
        scene = highway(10, seed=seed + 2, doppler_noise_mps=args.noise, n_ghosts=15, n_radar_noise=20)
        pair = make_pair(scene, seed=seed)
        print(
            f"\nscene seed {seed}: {len(pair.current.lidar)} lidar points, {len(pair.current.radar)} radar "
            f"points, Doppler noise {args.noise} m/s"
        )
        for name in args.presets.split(","):
            cfg = preset(name)
            cfg = dataclasses.replace(cfg, lidar=dataclasses.replace(cfg.lidar, scope=args.scope))
            ground = remove_ground(pair.current.lidar.points_m, cfg.ground)  # the previous pair's
            fast, t_fast, total_fast = _run(pair, cfg, args.repeat, ground)
            # the labels of this input are memoised now (the reference run empties the memo)
            start = time.perf_counter()
            memo = estimate_flow(pair, cfg)
            rerun = time.perf_counter() - start
            same = np.array_equal(memo.flow_m, fast.flow_m)
            ref, t_ref, total_ref = _run(pair, cfg.as_reference(), args.ref_repeat, ground)
            vel = fast.cluster_velocities
            print(
                f"\n[{name}] {int(fast.cluster_input.sum())} clustering-input points, "
                f"{int((fast.cluster_label >= -1).sum())} clustered on the fast path; "
                f"{len(vel.size)} radar clusters, {int(vel.bound_active.sum())} bound-active (lsq_linear on "
                f"both paths); best of {args.repeat} fast / {args.ref_repeat} reference runs"
            )
            print(f"{'stage':<22}{'fast ms':>10}{'reference ms':>14}{'ratio':>8}{'identical':>11}")
            for k in t_fast:
                ratio = t_ref[k] / t_fast[k] if t_fast[k] > 0 else float("nan")
                print(
                    f"{k:<22}{t_fast[k] * 1e3:>10.1f}{t_ref[k] * 1e3:>14.1f}{ratio:>8.1f}"
                    f"{_identical(fast, ref, k):>11}"
                )
            other_fast = sum(v for k, v in t_fast.items() if k != HDBSCAN)
            other_ref = sum(v for k, v in t_ref.items() if k != HDBSCAN)
            print(f"{'all but HDBSCAN':<22}{other_fast * 1e3:>10.1f}{other_ref * 1e3:>14.1f}")
            print(
                f"{'total':<22}{total_fast * 1e3:>10.1f}{total_ref * 1e3:>14.1f}"
                f"{total_ref / total_fast:>8.1f}"
            )
            _hdbscan_rows(pair, cfg, fast, args.repeat, ground)
            print(
                f"rerun with memoised labels {rerun * 1e3:.1f} ms, "
                f"flow {'bit-identical' if same else 'DIFFERS'}"
            )
            differing = _differing_arrays(fast, ref)
            print(
                f"all {len(_arrays(fast))} output arrays bit-identical to the reference path"
                if not differing
                else f"arrays not bit-identical: {', '.join(differing)}"
            )
            diffs = compare(fast, ref)
            print("outputs identical to the reference path" if not diffs else "differences vs reference:")
            for line in diffs:
                print("  " + line)
            tr = pair.current.truth
            assert tr is not None
            moving = tr.instance_id > 0
            for label, est in (("fast", fast), ("reference", ref)):
                epe = np.linalg.norm(est.flow_m - tr.flow_m, axis=1)
                print(
                    f"  {label:<10} mean EPE on moving points {epe[moving].mean():.4f} m, "
                    f"dynamic points {int(est.lidar_dynamic.sum())}"
                )


if __name__ == "__main__":
    main()
