"""Weather cost: the same lidar frame in clear weather and in every weather preset, side by side in one run.

    python benchmarks/bench_weather.py [--frames N] [--rig truckscenes|minimal] [--road-only]

Scene: the highway_convoy library scenario (motorway, truck convoy, cars, guardrails); rig: TruckScenes-like
(6 lidars, 283k rays per frame). Two measurements of wall time, clear and weather interleaved frame by frame
on the same frames, seed and ray caster (so both see the same machine load; medians over the frames):
  frame   `Simulator.lidar_frame` (ray casting, returns, detection, ground truth of every point): median ms,
          and the ratio weather / clear. Weather that adds points (the fog shell) adds their ground truth too.
  model   the weather model alone: `apply_lidar_weather` vs the clear `hard_target_returns` on the same
          rays and hits of all lidars, as a fraction of the clear frame time ("adds").
The presets run as precipitation / fog only (no spray, dry road), as before the road models. Then the road
and traffic: heavy rain with its wet road (film from the rain rate, mirror images), with spray as well, a
wet road after rain (1 mm film, no rain, no spray) and heavy snow with its snow-covered road and lifted snow,
each against clear ("frame" only); the spray rows also with the numpy reference path of sim.weather.spray
(`USE_COMPILED = False`, bit-identical output) to show the compiled kernels' gain in the same run.
--road-only: the road and traffic rows alone (the spray cost, without the presets before them).
Target: the weather adds at most 50 % to a lidar frame. Prints; asserts nothing about time.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np

from dogflow.frame import ClutterKind
from scenarios.build import build
from scenarios.spec import load_scenario
from sim.lidar import hard_target_returns, sweep_rays
from sim.materials import reflectivity_of
from sim.rig import minimal_rig, truckscenes_rig
from sim.simulate import SimConfig, Simulator
from sim.weather import CLEAR, WEATHER_PRESETS, Weather, apply_lidar_weather, spray


def timed(fn, *args):  # type: ignore[no-untyped-def]
    """(wall seconds, result), after a pause that lets Embree's worker threads go idle (as bench_lidar)."""
    time.sleep(0.2)
    start = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - start, out


def model_seconds(sim: Simulator, weather: Weather, k: int) -> tuple[float, float]:
    """Seconds of the clear return model and of the weather model on the same rays and hits of frame k."""
    t = sim.frame_time_s(k)
    clear_s = weather_s = 0.0
    for i, mounted in enumerate(sim.rig.lidars):
        rays = sweep_rays(mounted, sim.scene.ego, t, sim.config.timing)
        hits = sim.caster.cast(rays.origins_m, rays.directions, rays.times_s, mounted.spec.max_range_m)
        refl = reflectivity_of(sim.scene.hit_material(hits.object_index, hits.triangle_index))
        dt, _ = timed(hard_target_returns, mounted.spec, hits, refl)
        clear_s += dt
        dt, _ = timed(apply_lidar_weather, mounted.spec, weather, rays, hits, refl, sim.rng(k, i, 1))
        weather_s += dt
    return clear_s, weather_s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--rig", choices=("truckscenes", "minimal"), default="truckscenes")
    ap.add_argument("--road-only", action="store_true", help="only the road and traffic rows")
    args = ap.parse_args()
    rig = truckscenes_rig() if args.rig == "truckscenes" else minimal_rig()
    scene = build(load_scenario("highway_convoy")).scene
    clear = Simulator(scene, rig, 0, SimConfig(weather=CLEAR))
    clear.lidar_frame(0)  # build the ray caster and warm caches
    rays = sum(len(sweep_rays(m, scene.ego, 0.0, clear.config.timing)) for m in rig.lidars)
    print(
        f"highway scene, rig {rig.name}: {len(rig.lidars)} lidars, {rays:,} rays/frame, {args.frames} frames"
    )
    presets = {} if args.road_only else {n: p for n, p in WEATHER_PRESETS.items() if not p.is_clear}
    if presets:
        print(
            f"{'weather':15s}{'clear ms':>9s}{'frame ms':>9s}{'ratio':>7s}{'model ms':>9s}{'adds':>7s}"
            f"{'points':>9s}{'clutter':>9s}"
        )
    worst_frame = worst_model = 0.0
    for name, preset in presets.items():
        weather = dataclasses.replace(preset, spray=False, water_film_mm=0.0, road_snow_cover=0.0)
        sim = Simulator(scene, rig, 0, SimConfig(weather=weather))
        sim.caster = clear.caster  # the same scene: share the built BVHs, time only the frame
        sim.lidar_frame(0)  # build the weather tables once (cached per lidar and weather)
        c_times, w_times, c_model, w_model, points, clutter = [], [], [], [], [], []
        for k in range(args.frames):
            dt, _ = timed(clear.lidar_frame, k)
            c_times.append(dt)
            dt, (scan, truth) = timed(sim.lidar_frame, k)
            w_times.append(dt)
            points.append(len(scan))
            clutter.append(int(np.count_nonzero(truth.clutter_kind)))
            a, b = model_seconds(sim, weather, k)
            c_model.append(a)
            w_model.append(b)
        c_ms, w_ms = 1e3 * statistics.median(c_times), 1e3 * statistics.median(w_times)
        model_ms = 1e3 * (statistics.median(w_model) - statistics.median(c_model))
        worst_frame, worst_model = max(worst_frame, w_ms / c_ms), max(worst_model, model_ms / c_ms)
        print(
            f"{name:15s}{c_ms:9.1f}{w_ms:9.1f}{w_ms / c_ms:7.2f}{model_ms:9.1f}{100 * model_ms / c_ms:6.0f}%"
            f"{statistics.median(points):9,.0f}{statistics.median(clutter):9,.0f}"
        )
    if presets:
        print(
            f"largest frame ratio weather / clear: {worst_frame:.2f}; largest model share: {worst_model:.0%}"
        )
    heavy = WEATHER_PRESETS["heavy_rain"]
    surface = {
        "heavy rain, wet road": dataclasses.replace(heavy, spray=False),
        "heavy rain, wet road, spray": dataclasses.replace(heavy, spray=True),
        "wet road after rain": Weather(water_film_mm=1.0, spray=False),
        "heavy snow, snowy road, swirl": dataclasses.replace(WEATHER_PRESETS["heavy_snow"], spray=True),
    }
    rows = [(name, weather, True) for name, weather in surface.items()]
    rows += [(name + " (numpy)", weather, False) for name, weather in surface.items() if weather.spray]
    header = f"{'road and traffic':38s}{'clear ms':>9s}{'frame ms':>9s}{'ratio':>7s}{'points':>9s}"
    print(header + f"{'surface':>9s}")
    for name, weather, compiled in rows:
        spray.USE_COMPILED = compiled
        sim = Simulator(scene, rig, 0, SimConfig(weather=weather))
        sim.caster = clear.caster
        sim.lidar_frame(0)
        c_times, w_times, points, extra = [], [], [], []
        for k in range(args.frames):
            dt, _ = timed(clear.lidar_frame, k)
            c_times.append(dt)
            dt, (scan, truth) = timed(sim.lidar_frame, k)
            w_times.append(dt)
            points.append(len(scan))
            extra.append(int(np.count_nonzero(truth.clutter_kind >= ClutterKind.SPRAY)))
        c_ms, w_ms = 1e3 * statistics.median(c_times), 1e3 * statistics.median(w_times)
        print(
            f"{name:38s}{c_ms:9.1f}{w_ms:9.1f}{w_ms / c_ms:7.2f}"
            f"{statistics.median(points):9,.0f}{statistics.median(extra):9,.0f}"
        )
    spray.USE_COMPILED = True
    print("target: weather adds <= 50 % to a lidar frame (ratio <= 1.5; heavy rain with spray included)")


if __name__ == "__main__":
    main()
