"""Figures of the weather models: one frame in bird's-eye view per preset, and point count vs range.

`simulate_presets(scene, rig)` simulates one frame per preset; `write_bev` and `write_points_vs_range` draw
them (temporary file + rename). `testbed figures` makes the committed examples from a library scenario.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dogflow.frame import ClutterKind
from sim.plotting import save_png_atomic
from sim.rig import Rig
from sim.scene import Scene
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
    scene: Scene, rig: Rig, names: tuple[str, ...] | None = None, seed: int = 0, frame: int = 0
) -> list[WeatherFrame]:
    """One frame of `scene` per weather preset (default FIGURE_PRESETS; same seed, same rays)."""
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


def _scatter(ax: Any, fr: WeatherFrame, hard_size: float, clutter_size: float) -> list[str]:
    p = fr.points_m
    hard = fr.clutter_kind == 0
    ax.scatter(p[hard, 0], p[hard, 1], s=hard_size, c="0.45", linewidths=0, rasterized=True)
    counts = [f"{int(hard.sum())} hard points"]
    for kind, colour in KIND_COLOURS.items():
        sel = fr.clutter_kind == kind
        if sel.any():
            ax.scatter(p[sel, 0], p[sel, 1], s=clutter_size, c=colour, linewidths=0, rasterized=True)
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
    save_png_atomic(fig, path)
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
    save_png_atomic(fig, path)
    plt.close(fig)
    return path


__all__ = ["FIGURE_PRESETS", "WeatherFrame", "simulate_presets", "write_bev", "write_points_vs_range"]
