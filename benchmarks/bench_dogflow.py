"""Benchmark (not a test): DoGFlow per-stage time per frame pair, fast path vs the straightforward reference.

Reference path = the same config with `as_reference()`: lsq_linear on every radar cluster, the `hdbscan`
package's own fit on every clustering-input point, brute-force nearest neighbours everywhere (the fast path
builds the spanning tree of `lidar.spanning_tree`, the package's approximate or the compiled exact
one, and extracts the clusters with a compiled kernel). Both run on the same
synthetic frame pair (~150k lidar points, ~3k radar points) in the same process, the HDBSCAN memo emptied
before every run, the current scan's ground handed over as a sequence runner does (one ground
segmentation per pair: the next scan's). The script prints per stage the best wall time of the repeats,
their ratio and whether every array that stage produces is bit-identical; the stages other than HDBSCAN
together; the whole pair against the `hdbscan` package's own fit on that pair's clustering input in the
preset's tree mode, its approximate spanning tree alone (what an `approximate` pipeline keeps: its
floor) and whether its labels are the pipeline's; `lidar.spanning_tree`: the compiled exact tree
against the package's exact and approximate trees and the whole pair with either tree (alternated),
and whether the exact labels are the package's exact-mode labels; a rerun that finds the labels
memoised; whether every array of the two outputs is bit-identical (and any difference). It never asserts
a time. On a shared machine take the ratios, not the absolute times.

    .venv/bin/python benchmarks/bench_dogflow.py [--repeat 3] [--ref-repeat 1] [--presets paper,released]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "dogflow"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's dogflow, not an installed one

from dogflow_synth import highway, make_pair

import dogflow.stages.lidar_clustering as lidar_clustering
from dogflow.config import DoGFlowConfig, preset
from dogflow.pipeline import FlowEstimate, StageTimer, estimate_flow
from dogflow.stages.ground import remove_ground
from dogflow.stages.hdbscan_exact import exact_single_linkage
from dogflow.stages.hdbscan_tree import single_linkage

HDBSCAN = "8 HDBSCAN"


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


def _hdbscan_floor(pair, cfg: DoGFlowConfig, est: FlowEstimate, repeat: int) -> tuple[float, float, bool]:
    """On this pair's clustering input: best seconds of `repeat` runs of the `hdbscan` package's fit alone
    with the preset's spanning tree (`lidar.spanning_tree`: the package's exact or approximate mode), of
    its approximate spanning + single-linkage tree alone (the part an `approximate` pipeline keeps), and
    whether the package's labels are the pipeline's bit for bit."""
    import hdbscan

    idx = np.flatnonzero(est.cluster_input)
    x = pair.current.lidar.points_m[idx]
    if cfg.lidar.use_intensity_feature:
        x = np.column_stack([x, pair.current.lidar.intensity[idx].astype(np.float64)])
    x = np.ascontiguousarray(x, np.float64)
    fit = tree = np.inf
    labels = np.zeros(0)
    for _ in range(repeat):
        start = time.perf_counter()
        labels = hdbscan.HDBSCAN(
            min_cluster_size=cfg.lidar.min_cluster_size,
            min_samples=cfg.lidar.min_samples,
            cluster_selection_epsilon=cfg.lidar.cluster_selection_epsilon_m,
            approx_min_span_tree=cfg.lidar.spanning_tree == "approximate",
            core_dist_n_jobs=1,
        ).fit_predict(x)
        fit = min(fit, time.perf_counter() - start)
        start = time.perf_counter()
        single_linkage(x, cfg.lidar.min_samples or cfg.lidar.min_cluster_size)
        tree = min(tree, time.perf_counter() - start)
    same = cfg.lidar.scope == "all" and np.array_equal(labels, est.cluster_label[idx])
    return fit, tree, same


def _spanning_trees(pair, cfg: DoGFlowConfig, repeat: int, ground) -> None:
    """`lidar.spanning_tree`: on this pair's clustering input, the compiled exact tree, the package's exact
    mode (`approx_min_span_tree=False`) and its approximate tree (the default), alternated, best of
    `repeat`; then the whole pair with either tree, alternated; whether the exact pipeline's labels are the
    package's exact-mode `fit_predict` labels bit for bit, and how many points the two trees label apart."""
    import hdbscan
    from hdbscan.hdbscan_ import _hdbscan_boruvka_kdtree

    exact_cfg = dataclasses.replace(cfg, lidar=dataclasses.replace(cfg.lidar, spanning_tree="exact"))
    approx_cfg = dataclasses.replace(cfg, lidar=dataclasses.replace(cfg.lidar, spanning_tree="approximate"))
    est = estimate_flow(pair, exact_cfg, current_ground=ground)
    idx = np.flatnonzero(est.cluster_input)
    x = pair.current.lidar.points_m[idx]
    if cfg.lidar.use_intensity_feature:
        x = np.column_stack([x, pair.current.lidar.intensity[idx].astype(np.float64)])
    x = np.ascontiguousarray(x, np.float64)
    ms = cfg.lidar.min_samples or cfg.lidar.min_cluster_size

    def package_tree(approx: bool) -> None:
        _hdbscan_boruvka_kdtree(
            x, min_samples=ms, alpha=1.0, metric="euclidean", p=None, leaf_size=40,
            approx_min_span_tree=approx, gen_min_span_tree=False, core_dist_n_jobs=1,
        )  # fmt: skip

    def pipeline(c: DoGFlowConfig) -> None:
        lidar_clustering._MEMO.clear()
        estimate_flow(pair, c, current_ground=ground)

    runs = {
        "compiled exact tree": lambda: exact_single_linkage(x, ms),
        "package exact tree": lambda: package_tree(False),
        "package approximate tree": lambda: package_tree(True),
        "pair, exact tree": lambda: pipeline(exact_cfg),
        "pair, approximate tree": lambda: pipeline(approx_cfg),
    }
    best = dict.fromkeys(runs, np.inf)
    for _ in range(repeat):
        for name, run in runs.items():
            start = time.perf_counter()
            run()
            best[name] = min(best[name], time.perf_counter() - start)
    package = hdbscan.HDBSCAN(
        min_cluster_size=cfg.lidar.min_cluster_size,
        min_samples=cfg.lidar.min_samples,
        cluster_selection_epsilon=cfg.lidar.cluster_selection_epsilon_m,
        approx_min_span_tree=False,
        core_dist_n_jobs=1,
    ).fit_predict(x)
    same = cfg.lidar.scope == "all" and np.array_equal(package, est.cluster_label[idx])
    lidar_clustering._MEMO.clear()
    approx = estimate_flow(pair, approx_cfg, current_ground=ground)
    apart = _points_apart(approx.cluster_label[idx], est.cluster_label[idx])
    print(
        f"spanning tree on this input (alternated, best of {repeat}, load {os.getloadavg()[0]:.1f}): "
        + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in best.items())
    )
    print(
        f"  compiled exact / package exact {best['compiled exact tree'] / best['package exact tree']:.2f}, "
        f"/ package approximate {best['compiled exact tree'] / best['package approximate tree']:.2f}; "
        f"exact-tree labels {'bit-identical to' if same else 'DIFFER from'} the package's exact mode; "
        f"{apart} of {len(idx)} points in another cluster with the approximate tree; mean EPE on moving "
        f"points approximate / exact {_moving_epe(pair, approx):.4f} / {_moving_epe(pair, est):.4f} m"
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
            floor, tree, labels_same = _hdbscan_floor(pair, cfg, fast, args.repeat)
            print(
                f"hdbscan package alone on this input, best of {args.repeat}: {floor * 1e3:.1f} ms "
                f"(pair / package {total_fast / floor:.2f}; its {cfg.lidar.spanning_tree} tree), "
                f"its approximate spanning + single-linkage tree alone {tree * 1e3:.1f} ms; its labels "
                f"{'bit-identical to' if labels_same else 'NOT compared with / differ from'} the pipeline's"
            )
            _spanning_trees(pair, cfg, args.repeat, ground)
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
