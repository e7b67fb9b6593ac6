"""Figures of the weather models: one frame in bird's-eye view per preset, and point count vs range.

    python -m sim.weather.figure OUT_DIR [--rig minimal|truckscenes] [--seed S]

writes OUT_DIR/weather_bev.png and OUT_DIR/weather_points_vs_range.png (temporary file + rename) from a
hand-built motorway scene: the ego truck in the right lane behind a truck, a car in the next lane, a dark
car ahead, guardrails on both sides.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dogflow.frame import ClutterKind
from sim import assets
from sim.motion import RigidMotion
from sim.rig import Rig, minimal_rig, truckscenes_rig
from sim.scene import Scene, SceneObject
from sim.simulate import SimConfig, Simulator
from sim.weather.conditions import WEATHER_PRESETS, Weather

Array = np.ndarray

FIGURE_PRESETS = (
    "clear",
    "light_rain",
    "heavy_rain",
    "violent_rain",
    "light_snow",
    "heavy_snow",
    "fog",
    "dense_fog",
)
KIND_COLOURS = {ClutterKind.FOG: "tab:blue", ClutterKind.RAIN: "tab:green", ClutterKind.SNOW: "tab:red"}


def highway_scene(ego_speed_mps: float = 22.0) -> Scene:
    """Motorway: road, guardrails at y = -8 m and y = +9 m, ego in the right lane (y = -5.25 m), a truck
    (tractor + trailer) 40 m ahead, a car in the middle lane 15 m ahead, a dark car 70 m ahead on the left."""
    objects = [
        SceneObject(assets.road(800.0, 40.0)),
        SceneObject(assets.guardrail(np.array([-400.0, -8.0]), np.array([400.0, -8.0]))),
        SceneObject(assets.guardrail(np.array([-400.0, 9.0]), np.array([400.0, 9.0]))),
    ]
    shift = np.eye(4)
    shift[0, 3] = -8.0  # trailer centre behind the tractor centre
    truck_motion = RigidMotion((40.0, -5.25, 0.0), 0.0, (20.0, 0.0, 0.0))
    objects += [
        SceneObject(assets.tractor(), truck_motion, 1),
        SceneObject(assets.trailer().transformed(shift), truck_motion, 2),
        SceneObject(assets.car(), RigidMotion((15.0, -1.75, 0.0), 0.0, (26.0, 0.0, 0.0)), 3),
        SceneObject(assets.car(paint="dark_paint"), RigidMotion((70.0, 1.75, 0.0), 0.0, (30.0, 0.0, 0.0)), 4),
    ]
    return Scene(tuple(objects), RigidMotion((0.0, -5.25, 0.0), 0.0, (ego_speed_mps, 0.0, 0.0)))


@dataclass(frozen=True, eq=False)
class WeatherFrame:
    """One simulated frame's lidar points: ego frame (D, 3), intensity (D,), clutter kind (D,)."""

    name: str
    weather: Weather
    points_m: Array
    intensity: Array
    clutter_kind: Array
    sensor_m: Array  # (L, 3) lidar positions in the ego frame

    @property
    def range_m(self) -> Array:
        """(D,) distance of each point from the nearest lidar (m)."""
        d = self.points_m[:, None, :] - self.sensor_m[None, :, :]
        return np.sqrt((d**2).sum(-1)).min(axis=1)


def simulate_presets(
    names: tuple[str, ...] | None = None, rig: Rig | None = None, seed: int = 0, frame: int = 0
) -> list[WeatherFrame]:
    """One frame of `highway_scene` per weather preset (default FIGURE_PRESETS; same seed, same rays)."""
    rig = rig or minimal_rig()
    scene = highway_scene()
    out = []
    for name in FIGURE_PRESETS if names is None else names:
        weather = WEATHER_PRESETS[name]
        sim = Simulator(scene, rig, seed, SimConfig(weather=weather))
        f = sim.frame(frame)
        assert f.truth is not None  # the simulator always attaches ground truth
        out.append(
            WeatherFrame(
                name,
                weather,
                f.lidar.points_m,
                f.lidar.intensity,
                np.asarray(f.truth.clutter_kind),
                rig.ego_T_lidar[:, :3, 3],
            )
        )
    return out


def _label(frame: WeatherFrame) -> str:
    w = frame.weather
    parts = []
    if np.isfinite(w.fog_visibility_m):
        parts.append(f"V = {w.fog_visibility_m:g} m")
    if w.rain_rate_mmph:
        parts.append(f"{w.rain_rate_mmph:g} mm/h")
    if w.snowfall_rate_mmph:
        parts.append(f"{w.snowfall_rate_mmph:g} mm/h w.e.")
    return f"{frame.name}" + (f" ({', '.join(parts)})" if parts else "")


def _save_atomic(fig: object, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110)  # type: ignore[attr-defined]
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; a figure is for everyone to read
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _scatter(ax: object, fr: WeatherFrame, hard_size: float, clutter_size: float) -> list[str]:
    p = fr.points_m
    hard = fr.clutter_kind == 0
    ax.scatter(p[hard, 0], p[hard, 1], s=hard_size, c="0.45", linewidths=0, rasterized=True)  # type: ignore[attr-defined]
    counts = [f"{int(hard.sum())} hard points"]
    for kind, colour in KIND_COLOURS.items():
        sel = fr.clutter_kind == kind
        if sel.any():
            ax.scatter(p[sel, 0], p[sel, 1], s=clutter_size, c=colour, linewidths=0, rasterized=True)  # type: ignore[attr-defined]
            counts.append(f"{kind.name.lower()} clutter {int(sel.sum())}")
    return counts


def write_bev(frames: list[WeatherFrame], path: Path, zoom_m: float = 4.0) -> Path:
    """PNG grid, two presets per row, each as a BEV of the scene and a zoom of +-zoom_m around the first lidar
    (where the clutter lives): hard-target points grey, clutter coloured by kind, counts in the corner."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pairs = 2
    rows = int(np.ceil(len(frames) / pairs))
    fig, axes = plt.subplots(
        rows, 2 * pairs, figsize=(17.0, 3.9 * rows), squeeze=False, width_ratios=[1.45, 1.0] * pairs
    )
    for i, fr in enumerate(frames):
        ax, zoom = axes[i // pairs, 2 * (i % pairs)], axes[i // pairs, 2 * (i % pairs) + 1]
        counts = _scatter(ax, fr, 0.3, 2.0)
        if len(counts) == 1:
            counts.append("no clutter")
        ax.set_xlim(-15.0, 50.0)
        ax.set_ylim(-20.0, 25.0)
        ax.set_aspect("equal")
        ax.set_title(_label(fr), fontsize=10, loc="left")
        box = {"facecolor": "white", "alpha": 0.85, "edgecolor": "none"}
        text = "\n".join(counts)
        ax.text(0.02, 0.97, text, transform=ax.transAxes, va="top", fontsize=8, family="monospace", bbox=box)
        cx, cy = fr.sensor_m[0, :2]
        _scatter(zoom, fr, 1.5, 3.0)
        zoom.set_xlim(cx - zoom_m, cx + zoom_m)
        zoom.set_ylim(cy - zoom_m, cy + zoom_m)
        zoom.set_aspect("equal")
        zoom.set_title(f"zoom: +-{zoom_m:g} m around the lidar", fontsize=9)
        for a in (ax, zoom):
            a.tick_params(labelsize=7)
            a.set_xlabel("x ego (m)", fontsize=8)
        ax.set_ylabel("y ego (m)", fontsize=8)
    for a in axes.ravel()[2 * len(frames) :]:
        a.axis("off")
    fig.suptitle(
        "One lidar frame per weather preset, bird's-eye view (grey: hard targets; "
        "blue: fog, green: rain, red: snow clutter)",
        fontsize=12,
    )
    fig.tight_layout()
    _save_atomic(fig, path)
    plt.close(fig)
    return path


def write_points_vs_range(frames: list[WeatherFrame], path: Path, max_range_m: float = 150.0) -> Path:
    """PNG: hard-target points and clutter points per range bin, one line per weather (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_hard, ax_clutter) = plt.subplots(1, 2, figsize=(14, 5.2))
    edges_hard = np.arange(0.0, max_range_m + 5.0, 5.0)
    edges_clutter = np.arange(0.0, 6.01, 0.1)
    for i, fr in enumerate(frames):
        colour, style = f"C{i % 10}", "-" if i < 10 else "--"
        r = fr.range_m
        hard = fr.clutter_kind == 0
        h, _ = np.histogram(r[hard], edges_hard)
        ax_hard.stairs(np.maximum(h, 0.8), edges_hard, color=colour, ls=style, lw=1.4, label=_label(fr))
        c, _ = np.histogram(r[~hard], edges_clutter)
        label = _label(fr) if (~hard).any() else f"{_label(fr)}: none"
        ax_clutter.stairs(np.maximum(c, 0.8), edges_clutter, color=colour, ls=style, lw=1.4, label=label)
    ax_hard.set_yscale("log")
    ax_hard.set_xlabel("range from the lidar (m)")
    ax_hard.set_ylabel("hard-target points per 5 m")
    ax_hard.set_title("Hard targets: attenuation removes far / dark points")
    ax_hard.legend(fontsize=7)
    ax_clutter.set_yscale("log")
    ax_clutter.set_xlabel("range from the lidar (m)")
    ax_clutter.set_ylabel("clutter points per 0.1 m")
    ax_clutter.set_title("Weather clutter: near range (fog shell, drops, flakes)")
    ax_clutter.legend(fontsize=7)
    for ax in (ax_hard, ax_clutter):
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0.8)
    fig.tight_layout()
    _save_atomic(fig, path)
    plt.close(fig)
    return path


def write_figures(out_dir: Path, rig: Rig | None = None, seed: int = 0) -> tuple[Path, Path]:
    """Both figures into out_dir; returns their paths."""
    frames = simulate_presets(rig=rig, seed=seed)
    out = Path(out_dir)
    return (
        write_bev(frames, out / "weather_bev.png"),
        write_points_vs_range(frames, out / "weather_points_vs_range.png"),
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m sim.weather.figure", description=__doc__.splitlines()[0])
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("--rig", choices=("minimal", "truckscenes"), default="minimal")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rig = minimal_rig() if args.rig == "minimal" else truckscenes_rig()
    for p in write_figures(args.out_dir, rig, args.seed):
        print(p)


if __name__ == "__main__":
    main()

__all__ = ["highway_scene", "simulate_presets", "write_bev", "write_figures", "write_points_vs_range"]
