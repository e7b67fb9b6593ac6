"""Lidar frame simulation vs the warm raw ray cast of the same rays, part by part, paired in one run.

    python benchmarks/bench_lidar.py [SCENARIO] [--reps N] [--actors 1,10,50,200] [--mode fast]

Reference ("raw"): one Embree scene holding every object of the simulated scene (static world, actors and
the ego's own body placed at the frame time), built and cast once before timing (warm), then cast with
the frame's rays (all lidars of the rig, the same float32 rays) on the simulator's thread count. Each
repetition times the raw cast and then `Simulator.lidar_frame` back to back (paired); the tables give
medians over repetitions and ratios against the raw cast of the same repetition.

The frame is split into its parts by timing the functions that do them (wrapped for the run; the wall
time during which any of a part's functions runs, so nested or overlapping calls count once):
sweep generation (`sweep_rays`, `rig_sweeps`), Embree (every intersector call), float64 refinement
(`_refine`), culling and transforms (the rest of `caster.cast`), detection (reflectivity, returns or
`clear_returns`, `detect`),
truth (`lidar_truth`) and storage (the rest: stored coordinates, fusing the sweeps); then "truth numpy":
the same truth inputs through the numpy reference path (`sim.groundtruth.USE_COMPILED` off), timed
after the frame.

Configurations: the scenario's rig (six lidars of the TruckScenes-like rig), the same without the ego's
own body (what casting against it costs), and its first lidar alone; then the scenario's static world and
rig with 1 / 10 / 50 / 200 synthetic cars around the ego, whose slope gives the cost per actor per frame.
--mode picks the caster's mode (sim.raycast.base.MODES: "instanced" casts every actor in one Embree call);
--malloc-defaults leaves malloc's thresholds alone (sim.raycast.memory: every frame faults its pages in).
Prints tables; asserts nothing about time.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

import numpy as np
from raw_reference import raw_cast, raw_scene

import sim.groundtruth as groundtruth
import sim.simulate as simulate
from scenarios.build import build
from scenarios.spec import load_scenario
from sim import assets
from sim.motion import RigidMotion
from sim.raycast import base, memory
from sim.raycast.embree import THREADS, EmbreeCaster, EmbreeIntersector
from sim.rig import Rig
from sim.scene import Scene, SceneObject

PARTS = ("sweep", "cull+transform", "embree", "refine", "detection", "truth", "storage", "truth numpy")
"""The frame's parts; "truth numpy": the same truth through its numpy reference path (not in the frame)."""


class PartTimer:
    """Wall seconds during which at least one wrapped function of a part runs, by part (nested or
    overlapping calls count once)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self._running: dict[str, int] = defaultdict(int)
        self._since: dict[str, float] = {}
        self._lock = threading.Lock()

    def wrap(self, part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            with self._lock:
                if self._running[part] == 0:
                    self._since[part] = time.perf_counter()
                self._running[part] += 1
            try:
                return fn(*args, **kwargs)
            finally:
                with self._lock:
                    self._running[part] -= 1
                    if self._running[part] == 0:
                        self.seconds[part] += time.perf_counter() - self._since[part]

        return timed


@contextmanager
def instrumented(sim: simulate.Simulator) -> Iterator[PartTimer]:
    """Wrap the simulator's frame parts (module functions, the caster, Embree and refinement) for timing."""
    timer = PartTimer()
    patches: list[tuple[Any, str, Any]] = [
        (simulate, "sweep_rays", "sweep"),
        (simulate, "rig_sweeps", "sweep"),
        (simulate, "reflectivity_of", "detection"),
        (simulate, "hard_target_returns", "detection"),
        (simulate, "clear_returns", "detection"),
        (simulate, "detect", "detection"),
        (simulate, "lidar_truth", "truth"),
        (EmbreeIntersector, "first_hit", "embree"),
        (base.SceneCaster, "_refine", "refine"),
        (sim.caster, "cast", "cast"),
    ]
    saved = [(owner, name, owner.__dict__.get(name)) for owner, name, _ in patches]
    try:
        for owner, name, part in patches:
            setattr(owner, name, timer.wrap(part, getattr(owner, name)))
        yield timer
    finally:
        for owner, name, old in saved:
            if old is None:
                delattr(owner, name)
            else:
                setattr(owner, name, old)


def with_cars(scene: Scene, n: int) -> Scene:
    """The static world of `scene` with n cars in six lanes around the ego (ahead and behind, 15-30 m/s)."""
    static = tuple(o for o in scene.objects if o.is_static)
    ex, ey = scene.ego.center_m(np.zeros(1))[0, :2]  # the ego at t = 0
    lanes_y = (-9.0, -5.25, -1.5, 7.0, 10.5, 14.0)
    car = assets.car()
    cars = []
    for i in range(n):
        row, lane = divmod(i, len(lanes_y))
        side = 1.0 if row % 2 == 0 else -1.0
        x = ex + side * (18.0 + 9.0 * (row // 2)) + 1.5 * lane
        yaw = 0.0 if lanes_y[lane] < 4.0 else math.pi  # the far lanes are oncoming
        speed = 15.0 + (7 * i) % 16
        motion = RigidMotion((x, ey + lanes_y[lane] + 5.25, 0.0), yaw, (speed, 0.0, 0.0), 0.002 * (i % 3))
        cars.append(SceneObject(car, motion, i + 1))
    return Scene(static + tuple(cars), scene.ego, scene.reflectors)


def measure(sim: simulate.Simulator, reps: int) -> dict[str, float]:
    """Median ms of the raw cast, the frame and each part, and the median per-repetition ratios."""
    pool = ThreadPoolExecutor(THREADS)
    rows: list[dict[str, float]] = []
    truth_args: list[tuple[Any, ...]] = []  # the frame's truth inputs, to time the numpy reference on
    real_truth = simulate.lidar_truth

    def capture(*args: Any) -> Any:
        truth_args.append(args)
        return real_truth(*args)

    for rep in range(reps + 1):
        k = rep % 3
        t = sim.frame_time_s(k)
        rays = [simulate.sweep_rays(m, sim.scene.ego, t, sim.config.timing) for m in sim.rig.lidars]
        o = np.concatenate([r.origins_m for r in rays]).astype(np.float32)
        d = np.concatenate([r.directions for r in rays]).astype(np.float32)
        far = np.concatenate(
            [np.full(len(r), m.spec.max_range_m) for r, m in zip(rays, sim.rig.lidars, strict=True)]
        )
        far = far.astype(np.float32)
        scene = raw_scene(sim.scene, t)
        raw_cast(scene, o, d, far, pool)  # warm: Embree builds its BVH on the first cast
        time.sleep(0.05)  # let Embree's build threads go idle
        start = time.perf_counter()
        raw_cast(scene, o, d, far, pool)
        raw_s = time.perf_counter() - start
        truth_args.clear()
        simulate.lidar_truth = capture  # type: ignore[assignment]
        try:
            with instrumented(sim) as timer:
                start = time.perf_counter()
                sim.lidar_frame(k)
                frame_s = time.perf_counter() - start
        finally:
            simulate.lidar_truth = real_truth
        groundtruth.USE_COMPILED = False
        start = time.perf_counter()
        real_truth(*truth_args[0])
        truth_numpy_s = time.perf_counter() - start
        groundtruth.USE_COMPILED = True
        if rep == 0:
            continue  # the first frame warms the simulator's caches
        s = timer.seconds
        parts = {
            "sweep": s["sweep"],
            "cull+transform": s["cast"] - s["embree"] - s["refine"],
            "embree": s["embree"],
            "refine": s["refine"],
            "detection": s["detection"],
            "truth": s["truth"],
        }
        parts["storage"] = frame_s - sum(parts.values())
        parts["truth numpy"] = truth_numpy_s
        row = {"raw": raw_s, "frame": frame_s, "rays": float(len(o))}
        row.update(parts)
        rows.append(row)
    out = {key: 1e3 * statistics.median(r[key] for r in rows) for key in rows[0] if key != "rays"}
    out["rays"] = rows[0]["rays"]
    out["ratio"] = statistics.median(r["frame"] / r["raw"] for r in rows)
    for part in PARTS:
        out[f"ratio {part}"] = statistics.median(r[part] / r["raw"] for r in rows)
    return out


def print_tables(results: dict[str, dict[str, float]]) -> None:
    head = f"{'configuration':24s}{'rays':>9s}{'raw ms':>9s}{'frame ms':>10s}{'ratio':>7s}"
    print(head)
    for name, r in results.items():
        print(f"{name:24s}{r['rays']:9,.0f}{r['raw']:9.1f}{r['frame']:10.1f}{r['ratio']:7.2f}")
    print("\nparts, ratio to the raw cast of the same repetition (median):")
    print(f"{'configuration':24s}" + "".join(f"{p:>15s}" for p in PARTS))
    for name, r in results.items():
        print(f"{name:24s}" + "".join(f"{r['ratio ' + p]:15.2f}" for p in PARTS))
    actors = {int(n.split()[0]): r for n, r in results.items() if n.endswith("actors")}
    if len(actors) >= 2:
        lo, hi = min(actors), max(actors)
        frame = (actors[hi]["frame"] - actors[lo]["frame"]) / (hi - lo)
        excess = (actors[hi]["frame"] - actors[hi]["raw"] - actors[lo]["frame"] + actors[lo]["raw"]) / (
            hi - lo
        )
        print(
            f"\ncost per actor per frame ({lo} -> {hi} actors): {frame:.3f} ms "
            f"(beyond the raw cast's own growth: {excess:.3f} ms)"
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", nargs="?", default="highway_convoy")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--actors", default="1,10,50,200", help="comma-separated car counts ('' for none)")
    ap.add_argument("--mode", default="fast", choices=base.MODES, help="the caster's mode")
    ap.add_argument(
        "--malloc-defaults",
        action="store_true",
        help="leave malloc's thresholds (sim.raycast.memory) as they are",
    )
    args = ap.parse_args()
    memory.ENABLED = not args.malloc_defaults
    built = build(load_scenario(args.scenario))
    rig: Rig = built.rig
    configs: dict[str, tuple[Scene, Rig]] = {
        f"rig ({len(rig.lidars)} lidars)": (built.scene, rig),
        "rig, no own body": (built.scene, dataclasses.replace(rig, ego_body="none")),
        "one lidar": (built.scene, dataclasses.replace(rig, lidars=rig.lidars[:1])),
    }
    for n in [int(a) for a in args.actors.split(",") if a]:
        configs[f"{n} actors"] = (with_cars(built.scene, n), rig)
    results = {}
    for name, (scene, r) in configs.items():
        sim = simulate.Simulator(scene, r, built.seed, built.config)
        sim.caster = EmbreeCaster(sim.scene, mode=args.mode)
        results[name] = measure(sim, args.reps)
    print(
        f"{args.scenario}, rig {rig.name}, caster mode {args.mode}, "
        f"{args.reps} paired repetitions per configuration"
        + (", malloc's default thresholds" if args.malloc_defaults else "")
    )
    print_tables(results)


if __name__ == "__main__":
    main()
