"""Benchmark (not a test): stages 4 (velocity LSQ) and 5 (ground removal) of this checkout against another
revision's `lsq.py` and `ground.py`, loaded beside them in one process and alternated call by call.

On the benchmark pair of `bench_dogflow.py` and, given a scene file, on its consecutive pairs: the LSQ
inputs from stages 1-3 of this checkout, the next scan for ground removal. Prints per preset whether every
output array of both versions is bit-identical and the median over the repeats of the CPU and wall time
per pair (the repeats alternate the two versions, so a busy machine slows both alike: read the ratios).

    PYTHONPATH=. .venv/bin/python benchmarks/bench_lsq_ground.py --against main [--scene FILE.h5] [--repeat 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "dogflow"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's dogflow

from dogflow_synth import highway, make_pair

import dogflow.stages.ground as this_ground
import dogflow.stages.lsq as this_lsq
from dogflow.config import preset
from dogflow.frame import FramePair
from dogflow.h5io import read_scene
from dogflow.stages.radar import classify_dynamic, cluster_ccl, compensate_doppler

ROOT = Path(__file__).resolve().parents[1]
VELOCITY_FIELDS = [f.name for f in dataclasses.fields(this_lsq.ClusterVelocities)]


def _module_at(revision: str, path: str, name: str, folder: str) -> ModuleType:
    """The file at `path` of `revision`, imported as module `name`."""
    text = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{revision}:{path}"], check=True, capture_output=True, text=True
    ).stdout
    file = Path(folder) / f"{name}.py"
    file.write_text(text)
    spec = importlib.util.spec_from_file_location(name, file)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _work(pairs: list[FramePair], name: str) -> list[tuple[tuple, np.ndarray]]:
    """Per pair: the stage-4 arguments (from stages 1-3) and the next scan's points."""
    cfg = preset(name)
    out = []
    for pair in pairs:
        radar = pair.current.radar
        comp = compensate_doppler(
            radar.points_m,
            radar.vrel_mps,
            radar.radar_id,
            radar.ego_T_radar,
            pair.ego_motion,
            pair.dt_s,
            cfg.radar,
            radar.time_offset_s.astype(np.float64),
            None,
            radar.transform_kind,
        )
        dynamic = classify_dynamic(comp, cfg.radar)
        feature = comp.v_comp_vector_mps if cfg.ccl.velocity_feature == "compensated" else radar.vrel_mps
        labels = cluster_ccl(radar.points_m, feature, dynamic, cfg.ccl, cfg.association.neighbours)
        if cfg.velocity.rhs == "median_ratio":
            rhs = this_lsq.median_ratio_rhs(comp.vrel_vector_mps, comp.los_radar)
        else:
            rhs = comp.v_comp_mps
        out.append(((comp.los_ego, rhs, labels, radar.points_m, cfg.velocity), pair.next.lidar.points_m))
    return out


def _compare(label: str, name: str, work, versions: dict[str, tuple[ModuleType, ModuleType]], repeat: int):
    cfg = preset(name)
    (lsq_a, ground_a), (lsq_b, ground_b) = versions.values()
    same = True
    for args, points in work:
        va, vb = lsq_a.estimate_velocities(*args), lsq_b.estimate_velocities(*args)
        same &= all(getattr(va, f).tobytes() == getattr(vb, f).tobytes() for f in VELOCITY_FIELDS)
        ga, gb = ground_a.remove_ground(points, cfg.ground), ground_b.remove_ground(points, cfg.ground)
        same &= all(np.array_equal(x, y) for x, y in zip(ga, gb, strict=True))
    active = np.mean([this_lsq.estimate_velocities(*a).bound_active.sum() for a, _ in work])
    seconds = {
        (s, v, c): np.zeros(repeat) for s in ("lsq", "ground") for v in versions for c in ("cpu", "wall")
    }
    for r in range(repeat):
        for args, points in work:
            for version, (lsq, ground) in versions.items():
                for stage, call in (
                    ("lsq", lambda lsq=lsq, args=args: lsq.estimate_velocities(*args)),
                    ("ground", lambda ground=ground, points=points: ground.remove_ground(points, cfg.ground)),
                ):
                    wall, cpu = time.perf_counter(), time.process_time()
                    call()
                    seconds[stage, version, "cpu"][r] += time.process_time() - cpu
                    seconds[stage, version, "wall"][r] += time.perf_counter() - wall
    a, b = versions
    cells = []
    for stage in ("lsq", "ground"):
        for clock in ("cpu", "wall"):
            ta, tb = (np.median(seconds[stage, v, clock]) / len(work) * 1e3 for v in (a, b))
            cells.append(f"{stage} {clock} {ta:.1f} / {tb:.1f} ms ({ta / tb:.2f}x)")
    print(
        f"{label} {name}: {len(work)} pairs, {active:.1f} bound-active clusters per pair, load "
        f"{os.getloadavg()[0]:.1f}; {'bit-identical' if same else 'OUTPUTS DIFFER'}; {a} / {b}: "
        + "; ".join(cells),
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", default="main", help="git revision whose lsq.py and ground.py are compared")
    ap.add_argument("--scene", type=Path, help="an OpenSceneFlow .h5 whose consecutive pairs are timed too")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--presets", default="released,paper")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        versions = {
            args.against: (
                _module_at(args.against, "dogflow/stages/lsq.py", "lsq_against", folder),
                _module_at(args.against, "dogflow/stages/ground.py", "ground_against", folder),
            ),
            "this checkout": (this_lsq, this_ground),
        }
        sets = {
            "benchmark pair": [
                make_pair(highway(10, seed=3, doppler_noise_mps=0.05, n_ghosts=15, n_radar_noise=20), seed=1)
            ]
        }
        if args.scene is not None:
            frames = read_scene(args.scene)
            sets[args.scene.stem] = [FramePair(frames[i], frames[i + 1]) for i in range(len(frames) - 1)]
        for label, pairs in sets.items():
            for name in args.presets.split(","):
                _compare(label, name, _work(pairs, name), versions, args.repeat)


if __name__ == "__main__":
    main()
