"""Benchmark: all six radars of the TruckScenes-like rig on a guardrail highway (a library scenario).

    .venv/bin/python benchmarks/bench_radar.py [--frames 20] [--scenario highway_guardrails]

Prints, per frame (median over frames, after warm-up): the radar simulation time (ray-cast + physics +
fusion, `simulate_radars`), the raw ray-cast time of exactly the same rays cast alone in the same run, their
ratio, the rays and detections per frame, and the CPU time split of the physics stages. Target: < 50 ms per
frame on 2 cores. Never asserts a time.
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

import sim.radar.simulate as radar_sim
from scenarios.build import build
from scenarios.spec import load_scenario
from sim.radar import RadarConfig, simulate_radars
from sim.radar.simulate import rig_rays
from sim.raycast import make_caster
from sim.rig import truckscenes_rig

STAGES = (
    "surface_returns",
    "direct_scatterers",
    "ghosts",
    "geometry_of",
    "merge",
    "detect_cells",
    "local_maxima",
    "interference",
    "false_alarms",
    "measure",
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--scenario", default="highway_guardrails", help="library scenario or TOML file")
    parser.add_argument("--warmup", type=int, default=3)
    args = parser.parse_args()

    scene = build(load_scenario(args.scenario)).scene
    caster = make_caster(scene)
    rig = truckscenes_rig()
    config = RadarConfig()
    configs = [config] * len(rig.radars)
    n_actors = len(scene.actor_indices)

    radar_ms, cast_ms, detections = [], [], []
    rays_per_frame = 0
    for k in range(args.warmup + args.frames):
        t = 0.1 * k

        def rng_for(i: int, stream: int, k: int = k) -> np.random.Generator:
            return np.random.default_rng([0, k, 100 + i, stream])

        t0 = time.perf_counter()
        scan, _ = simulate_radars(scene, caster, rig, t, config, rng_for)
        t1 = time.perf_counter()
        rays = rig_rays(scene, rig, t, configs)
        t2 = time.perf_counter()
        caster.cast(rays.origins_m, rays.directions, rays.times_s, rays.max_range_m)
        t3 = time.perf_counter()
        if k >= args.warmup:
            radar_ms.append((t1 - t0) * 1e3)
            cast_ms.append((t3 - t2) * 1e3)
            detections.append(len(scan))
            rays_per_frame = len(rays.times_s)

    # CPU split of the physics stages (main thread), from a second pass with the stages wrapped
    split: dict[str, float] = collections.defaultdict(float)
    originals = {name: getattr(radar_sim, name) for name in STAGES}

    def timed(name: str, fn):  # type: ignore[no-untyped-def]
        def wrapper(*a, **kw):  # type: ignore[no-untyped-def]
            c0 = time.thread_time()
            out = fn(*a, **kw)
            split[name] += time.thread_time() - c0
            return out

        return wrapper

    for name, fn in originals.items():
        setattr(radar_sim, name, timed(name, fn))
    try:
        for k in range(args.frames):
            simulate_radars(
                scene, caster, rig, 0.1 * k, config, lambda i, s, k=k: np.random.default_rng([1, k, i, s])
            )
    finally:
        for name, fn in originals.items():
            setattr(radar_sim, name, fn)

    r, c = float(np.median(radar_ms)), float(np.median(cast_ms))
    print(f"scene: {args.scenario}, {n_actors} actors, TruckScenes rig, 6 radars")
    print(f"rays per frame: {rays_per_frame} ({rays_per_frame // len(rig.radars)} per radar)")
    d_med, d_min, d_max = np.median(detections), min(detections), max(detections)
    print(f"detections per frame: median {d_med:.0f} (min {d_min}, max {d_max})")
    p90 = np.percentile(radar_ms, 90)
    print(f"radar simulation per frame: {r:6.1f} ms (median of {args.frames}; p90 {p90:.1f})")
    print(f"raw ray-cast of the same rays: {c:6.1f} ms")
    print(f"ratio radar / ray-cast: {r / c:5.2f}   physics (radar - ray-cast): {r - c:5.1f} ms")
    print(
        "CPU ms per frame by stage: "
        + ", ".join(f"{k} {v / args.frames * 1e3:.1f}" for k, v in split.items())
    )


if __name__ == "__main__":
    main()
