"""Lidar frame simulation vs the raw ray cast of the same rays, side by side in one run.

    python benchmarks/bench_lidar.py [SCENARIO] [--frames N]

Reference: one Embree scene holding the static world and every actor placed at the frame time, cast once
with embreex (2 threads, geometry ids only): the bare cost of the rays. Simulated:
all lidars of the rig (`Simulator.lidar_frame`: per-ray times, per-actor casts, float64 refinement,
physics, exact ground truth of every point).
Prints medians and the ratio; asserts nothing about time.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from embreex.mesh_construction import TriangleMesh
from embreex.rtcore_scene import EmbreeScene

from scenarios.build import build
from scenarios.spec import load_scenario
from sim.lidar import sweep_rays
from sim.simulate import Simulator


def raw_scene(built, t: float) -> EmbreeScene:
    scene = EmbreeScene()
    for obj in built.scene.objects:
        v = obj.asset.vertices_m
        if obj.motion is not None:
            v = obj.motion.to_world(v, np.full(len(v), t))
        TriangleMesh(scene, v.astype(np.float32), obj.asset.faces)
    return scene


def raw_cast(
    scene: EmbreeScene, o: np.ndarray, d: np.ndarray, far: np.ndarray, pool: ThreadPoolExecutor
) -> None:
    cuts = np.linspace(0, len(o), 3).astype(int)
    futures = [
        pool.submit(scene.run, o[a:b], d[a:b], far[a:b], "INTERSECT", 1) for a, b in itertools.pairwise(cuts)
    ]
    for f in futures:
        f.result()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", nargs="?", default="highway_convoy")
    ap.add_argument("--frames", type=int, default=5)
    args = ap.parse_args()
    built = build(load_scenario(args.scenario))
    sim = Simulator(built.scene, built.rig, built.seed, built.config)
    pool = ThreadPoolExecutor(2)
    sim.lidar_frame(0)  # warm caches
    sim_times, raw_times, points = [], [], []
    for k in range(args.frames):
        t = sim.frame_time_s(k)
        rays = [sweep_rays(m, built.scene.ego, t, built.config.timing) for m in built.rig.lidars]
        o = np.concatenate([r.origins_m for r in rays]).astype(np.float32)
        d = np.concatenate([r.directions for r in rays]).astype(np.float32)
        far = np.concatenate(
            [np.full(len(r), m.spec.max_range_m) for r, m in zip(rays, built.rig.lidars, strict=True)]
        )
        far = far.astype(np.float32)
        scene = raw_scene(built, t)
        time.sleep(0.2)
        start = time.perf_counter()
        raw_cast(scene, o, d, far, pool)
        raw_times.append(time.perf_counter() - start)
        time.sleep(0.2)  # let embree's build threads go idle before timing the simulator
        start = time.perf_counter()
        scan, _ = sim.lidar_frame(k)
        sim_times.append(time.perf_counter() - start)
        points.append(len(scan))
    n_rays = len(o)
    sim_ms, raw_ms = 1e3 * statistics.median(sim_times), 1e3 * statistics.median(raw_times)
    print(f"{args.scenario}, rig {built.rig.name}: {len(built.rig.lidars)} lidars, {n_rays:,} rays/frame")
    print(f"{'':28s}{'median ms':>12s}")
    print(f"{'raw ray cast (reference)':28s}{raw_ms:12.1f}")
    print(f"{'simulated lidar frame':28s}{sim_ms:12.1f}")
    print(
        f"ratio simulated / raw cast: {sim_ms / raw_ms:.2f}   points/frame: {statistics.median(points):,.0f}"
    )


if __name__ == "__main__":
    main()
