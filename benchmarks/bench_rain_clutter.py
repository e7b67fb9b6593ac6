"""Rain clutter: the two samplers of `sim.radar.detection.RAIN_SAMPLER` paired, alternated in one process.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_rain_clutter.py [--rain-mmph 10] [--scans 50] [--frames 6]
        [--repeats 2] [--scenario highway_guardrails]

1. one scan of `rain_clutter` (default RadarConfig, ego at 22 m/s): CPU ms per scan, after the cached grid
   and alarm law are built (their one-off cost is printed first);
2. bench_radar's six-radar rain row (`run_frames`: medians over frames after a warm-up, its "clutter" part
   and the whole frame, as ratios to the warm raw cast of the same run).
Same law, different draws: the thinned sampler's output is not the per-cell reference's bit for bit
(tests/sim/radar/test_radar_rain_sampler.py holds both to the law). Never asserts a time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from bench_radar import run_frames

from scenarios.build import build
from scenarios.spec import parse_scenario, read_toml_document, resolve_scenario_path
from sim.radar import RadarConfig, detection
from sim.rig import truckscenes_rig


def ms_per_scan(config: RadarConfig, rate: float, scans: int) -> float:
    velocity = np.array([22.0, 0.0, 0.0])
    t0 = time.process_time()
    for s in range(scans):
        detection.rain_clutter(config, rate, velocity, np.random.default_rng(s))
    return (time.process_time() - t0) * 1e3 / scans


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rain-mmph", type=float, default=10.0)
    parser.add_argument("--scans", type=int, default=50)
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--scenario", default="highway_guardrails")
    args = parser.parse_args()
    config, rate = RadarConfig(), args.rain_mmph
    t0 = time.process_time()
    grid = detection.rain_cells_cached(config, rate)
    t1 = time.process_time()
    law = detection.rain_alarm_law_cached(config, rate, detection.RAIN_TEXTURE_SHAPE)
    t2 = time.process_time()
    print(
        f"{rate:g} mm/h: {len(grid.live)} live cells, grid {1e3 * (t1 - t0):.0f} ms, alarm law"
        f" {1e3 * (t2 - t1):.0f} ms (once per configuration and rain rate); mean alarms per scan"
        f" {law.probability.sum():.2f}"
    )
    scene = build(
        parse_scenario(read_toml_document(resolve_scenario_path(args.scenario)), args.scenario)
    ).scene
    rig = truckscenes_rig()
    print(f"{'sampler':<9} {'ms/scan':>8} | six radars: {'raw ms':>7} {'clutter ms':>10} {'x raw':>6}"
          f" {'frame ms':>9} {'x raw':>6}")  # fmt: skip
    for _ in range(args.repeats):
        for sampler in ("per_cell", "thinned"):
            detection.RAIN_SAMPLER = sampler
            scan = ms_per_scan(config, rate, args.scans if sampler == "thinned" else max(args.scans // 10, 2))
            r = run_frames(scene, rig, config, rate, args.frames, 2)
            raw, clutter, total = r["raw cast"], r["clutter"], r["total"]
            print(
                f"{sampler:<9} {scan:8.2f} | {'':12} {raw:7.2f} {clutter:10.2f} {clutter / raw:6.2f}"
                f" {total:9.2f} {total / raw:6.2f}",
                flush=True,
            )
    detection.RAIN_SAMPLER = "thinned"


if __name__ == "__main__":
    main()
