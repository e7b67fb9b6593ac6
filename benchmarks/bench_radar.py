"""Radar simulation vs the raw ray cast of the same rays, part by part, in one run.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_radar.py [--frames 8] [--scenario highway_guardrails]
        [--rain-mmph 10] [--actors 1,10,50,200] [--calls]

Reference (the denominator of every ratio): one Embree scene holding the static world and every object
placed at the frame time, built once and cast once before timing (warm), then cast with exactly the rays
the radars cast, with the thread count the simulator's Embree backend uses for that many rays. Simulated:
`simulate_radars` (ray generation, the SceneCaster cast, scatterers, multipath with its occlusion casts,
resolution cells and CFAR, rain clutter, measurement, fusion), timed per frame right beside the reference.

Tables (medians over frames after a warm-up; ms per frame and as a ratio to the raw cast). Times are the
process's CPU time (all threads, `time.process_time`): on a shared machine wall time mostly counts the wait
for a core, CPU time the work. Both the radars' casts (< 40 k rays) and the reference run on one thread.
1. per part, for one radar (the rig's first) and the six radars of the TruckScenes-like rig, clear and rain;
2. the six radars against the actor count (1 / 10 / 50 / 200 cars on the scenario's road), with the cost
   per actor (slope against the 1-actor scene).
Parts are measured by wrapping the stage functions that `sim.radar.simulate` calls (exclusive time: a part
nested in another counts in the outer one). The occlusion casts of the multipath legs (`cast_legs`) are a
part of their own, and so is the seeding of the random streams (`rng_for`, seeded as the Simulator seeds
them) where no stage holds it. Compare the ratios of one run. Never asserts a time. `--calls` prints instead
the calls into C (numpy) of one frame of the six radars by part.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import copy
import dataclasses
import functools
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from raw_reference import raw_cast, raw_scene

import sim.radar.simulate as radar_sim
from scenarios.build import build
from scenarios.spec import parse_scenario, read_toml_document, resolve_scenario_path
from sim.radar import RadarConfig, simulate_radars
from sim.radar.simulate import rig_rays
from sim.radar.streams import generator_for
from sim.raycast import make_caster
from sim.raycast.embree import THREADS
from sim.rig import Rig, truckscenes_rig
from sim.scene import Scene

PARTS: dict[str, tuple[str, ...]] = {
    # part -> the names in sim.radar.simulate whose calls it covers (names absent in a version are skipped)
    "ray generation": ("rig_rays",),
    "cast": ("cast_fans",),
    "scatterers": (
        "kinematics_at",
        "surface_returns",
        "surface_returns_rig",
        "direct_scatterers",
        "planes_of",
    ),
    "multipath": (
        "ghosts",
        "ghost_candidates",
        "ghosts_of",
        "interference",
        "interference_candidates",
        "interference_of",
    ),
    "occlusion casts": ("cast_legs",),
    "detection/CFAR": (
        "covered_cells",
        "detect_cells",
        "local_maxima",
    ),
    "clutter": ("false_alarms", "rain_clutter"),
    "measurement": ("measure", "reported_rcs_dbsm", "directions_of", "_report_rows"),
    "storage": ("fuse", "_as_reported"),
}
STREAMS = "random streams"  # seeding the generators of every radar and model (rng_for), outside the parts
_POOL = ThreadPoolExecutor(THREADS)


class PartTimer:
    """Exclusive CPU time per part of the functions named in PARTS, by wrapping them in the module."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = collections.defaultdict(float)
        self._stack: list[float] = []  # time spent in nested parts, per open call

    def wrap(self, part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*a: Any, **kw: Any) -> Any:
            if self._stack:  # nested: the outer part owns it
                return fn(*a, **kw)
            self._stack.append(0.0)
            t0 = time.process_time()
            try:
                return fn(*a, **kw)
            finally:
                self.ms[part] += (time.process_time() - t0) * 1e3
                self._stack.pop()

        return timed

    @contextlib.contextmanager
    def installed(self) -> Iterator[None]:
        originals = {
            name: getattr(radar_sim, name)
            for names in PARTS.values()
            for name in names
            if hasattr(radar_sim, name)
        }
        part_of = {name: part for part, names in PARTS.items() for name in names}
        for name, fn in originals.items():
            setattr(radar_sim, name, self.wrap(part_of[name], fn))
        try:
            yield
        finally:
            for name, fn in originals.items():
                setattr(radar_sim, name, fn)


class _FanCaster:
    """The caster, with the fan cast (the first cast of a frame's `rig_scans`) timed as the part "cast"
    where the simulation version has no `cast_fans` of its own."""

    def __init__(self, caster: Any, timer: PartTimer) -> None:
        self._caster, self._timer, self.first = caster, timer, True

    def cast(self, *args: Any) -> Any:
        if not self.first or hasattr(radar_sim, "cast_fans"):
            return self._caster.cast(*args)
        self.first = False
        t0 = time.process_time()
        out = self._caster.cast(*args)
        self._timer.ms["cast"] += (time.process_time() - t0) * 1e3
        return out


def frame_rng(k: int, radar: int, stream: int) -> np.random.Generator:
    return generator_for([0, k, radar, stream])  # as the Simulator seeds them


def run_frames(
    scene: Scene, rig: Rig, config: RadarConfig, rain_mmph: float, frames: int, warmup: int
) -> dict[str, float]:
    """Median ms per frame of the simulation, of each part and of the raw cast (key "raw cast")."""
    caster = make_caster(scene)
    configs = [config] * len(rig.radars)
    rows: dict[str, list[float]] = collections.defaultdict(list)
    for k in range(warmup + frames):
        t = 0.1 * k
        rays = rig_rays(scene, rig, t, configs)
        o = np.ascontiguousarray(rays.origins_m, dtype=np.float32)
        d = np.ascontiguousarray(rays.directions, dtype=np.float32)
        far = np.ascontiguousarray(rays.max_range_m, dtype=np.float32)
        ref = raw_scene(scene, t)
        raw_cast(ref, o, d, far, _POOL)  # warm: Embree builds its BVH on the first cast
        timer = PartTimer()
        fan_caster = _FanCaster(caster, timer)
        rng_for = timer.wrap(STREAMS, functools.partial(frame_rng, k))
        with timer.installed():
            t0 = time.process_time()
            simulate_radars(
                scene,
                fan_caster,
                rig,
                t,
                config,
                rng_for,
                rain_mmph,
            )
            t1 = time.process_time()
        raw_cast(ref, o, d, far, _POOL)
        t2 = time.process_time()
        if k >= warmup:
            rows["total"].append((t1 - t0) * 1e3)
            rows["raw cast"].append((t2 - t1) * 1e3)
            for part in (*PARTS, STREAMS):
                rows[part].append(timer.ms.get(part, 0.0))
            rows["other (glue)"].append(rows["total"][-1] - sum(timer.ms.values()))
            rows["rays"].append(float(len(o)))
    return {name: statistics.median(values) for name, values in rows.items()}


def with_actors(spec_path: str, n: int) -> Scene:
    """The scenario's road and statics with n cars in its six lanes instead of its actors."""
    doc = copy.deepcopy(read_toml_document(resolve_scenario_path(spec_path)))
    lanes = (-8.75, -1.75, 1.75, 5.25, 8.75)  # the ego drives at y = -5.25: keep its lane clear
    per_lane = int(np.ceil(n / len(lanes)))
    spacing = min(600.0 / max(per_lane, 1), 60.0)
    doc["actor"] = [
        {
            "kind": "car",
            "position_m": [-290.0 + spacing * (i // len(lanes)) + 7.0 * (i % 2), lanes[i % len(lanes)]],
            "speed_mps": 20.0 + (i % 7),
            "yaw_deg": 180.0 if lanes[i % len(lanes)] > 0 else 0.0,
        }
        for i in range(n)
    ]
    spec = parse_scenario(doc, f"{spec_path} with {n} actors")
    return build(spec, allow_large=True).scene


def count_calls(scene: Scene, rig: Rig, config: RadarConfig) -> dict[str, int]:
    """Calls into C (numpy functions and methods, builtins) of one frame of the rig, by part (the part whose
    stage function is running; "other" outside them), counted by a profile hook after a warm-up frame."""
    caster, counts = make_caster(scene), collections.Counter[str]()
    current: list[str] = []

    def enter(part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def counted(*a: Any, **kw: Any) -> Any:
            current.append(part)
            try:
                return fn(*a, **kw)
            finally:
                current.pop()

        return counted

    def hook(frame: Any, event: str, arg: Any) -> None:
        if event == "c_call":
            counts[current[-1] if current else "other"] += 1

    timer = PartTimer()
    timer.wrap = enter  # type: ignore[method-assign]  # the same stage functions, counted instead of timed
    with timer.installed():
        for k in range(2):
            rng_for = functools.partial(frame_rng, k)
            sys.setprofile(hook if k == 1 else None)
            try:
                simulate_radars(scene, caster, rig, 0.1 * k, config, rng_for, 0.0)
            finally:
                sys.setprofile(None)
    return dict(counts)


def print_parts(title: str, result: dict[str, float]) -> None:
    raw = result["raw cast"]
    print(f"\n{title}: {result['rays']:.0f} rays, raw cast {raw:.2f} ms")
    print(f"  {'part':<16} {'ms/frame':>9} {'x raw':>7}")
    for name in (*PARTS, STREAMS, "other (glue)", "total"):
        print(f"  {name:<16} {result[name]:9.2f} {result[name] / raw:7.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--scenario", default="highway_guardrails", help="library scenario or TOML file")
    parser.add_argument("--rain-mmph", type=float, default=10.0, help="rain rate of the rain rows")
    parser.add_argument("--actors", default="1,10,50,200", help="actor counts of the sweep ('' for none)")
    parser.add_argument("--calls", action="store_true", help="only count the C calls of one frame, by part")
    args = parser.parse_args()

    spec_scene = build(
        parse_scenario(read_toml_document(resolve_scenario_path(args.scenario)), args.scenario)
    )
    scene = spec_scene.scene
    rig = truckscenes_rig()
    one = dataclasses.replace(rig, radars=rig.radars[:1])
    config = RadarConfig()
    print(
        f"scene: {args.scenario}, {len(scene.actor_indices)} actors; {args.frames} frames after {args.warmup}"
    )
    if args.calls:
        calls = count_calls(scene, rig, config)
        print(f"six radars, clear: {sum(calls.values())} calls into C per frame")
        for name, n in sorted(calls.items(), key=lambda kv: -kv[1]):
            print(f"  {name:<16} {n:7d}")
        return
    six_clear = run_frames(scene, rig, config, 0.0, args.frames, args.warmup)
    for title, r, rain in (
        (f"one radar ({one.radars[0].name}), clear", one, 0.0),
        ("six radars, clear", rig, 0.0),
        (f"one radar ({one.radars[0].name}), rain {args.rain_mmph:g} mm/h", one, args.rain_mmph),
        (f"six radars, rain {args.rain_mmph:g} mm/h", rig, args.rain_mmph),
    ):
        result = (
            six_clear
            if (r is rig and rain == 0.0)
            else run_frames(scene, r, config, rain, args.frames, args.warmup)
        )
        print_parts(title, result)

    counts = [int(c) for c in args.actors.split(",") if c.strip()]
    if counts:
        print("\nsix radars, clear, against the actor count (same road and statics, cars in five lanes)")
        print(f"  {'actors':>6} {'rays':>7} {'raw ms':>8} {'sim ms':>8} {'x raw':>7} {'ms/actor':>9}")
        base: tuple[int, float] | None = None
        for n in counts:
            result = run_frames(with_actors(args.scenario, n), rig, config, 0.0, args.frames, args.warmup)
            per_actor = "" if base is None else f"{(result['total'] - base[1]) / (n - base[0]):9.3f}"
            print(
                f"  {n:6d} {result['rays']:7.0f} {result['raw cast']:8.2f} {result['total']:8.2f}"
                f" {result['total'] / result['raw cast']:7.2f} {per_actor}"
            )
            if base is None:
                base = (n, result["total"])


if __name__ == "__main__":
    main()
