"""Stage 5: ground removal with `linefit` (as the released code) after removing the ego-vehicle box."""

from __future__ import annotations

import functools
import os
import sys
import tempfile
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from dogflow.config import GroundConfig
from dogflow.errors import InputError

Array = np.ndarray
T = TypeVar("T")


def ego_box_mask(points_m: Array, config: GroundConfig) -> Array:
    """(N,) bool: points inside the ego-vehicle footprint (open intervals in x and y, any z)."""
    lo, hi = config.ego_box_min_m, config.ego_box_max_m
    x, y = points_m[:, 0], points_m[:, 1]
    return (x > lo[0]) & (x < hi[0]) & (y > lo[1]) & (y < hi[1])


def _linefit_toml(config: GroundConfig) -> str:
    return "\n".join(
        [
            "[general]",
            "verbose = false",
            f"n_threads = {int(config.n_threads)}",
            "[important]",
            f"height = {-float(config.ground_z_m)!r}",  # sensor height above the road = -(road z)
            "[segments]",
            f"r_min = {float(config.r_min_m)!r}",
            f"r_max = {float(config.r_max_m)!r}",
            f"n_bins = {int(config.n_bins)}",
            f"n_segments = {int(config.n_segments)}",
            "[ground]",
            f"max_fit_error = {float(config.max_fit_error_m)!r}",
            f"min_slope = {float(config.min_slope)!r}",
            f"max_slope = {float(config.max_slope)!r}",
            f"max_dist_to_line = {float(config.max_dist_to_line_m)!r}",
            f"long_threshold = {float(config.long_threshold_m)!r}",
            f"max_long_height = {float(config.max_long_height_m)!r}",
            f"max_start_height = {float(config.max_start_height_m)!r}",
            f"line_search_angle = {float(config.line_search_angle_rad)!r}",
            "",
        ]
    )


def _quietly(fn: Callable[..., T], *args: object) -> T:
    """Call fn with the process's stdout (fd 1) sent to /dev/null: linefit prints while reading its file."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            return fn(*args)
    finally:
        os.dup2(saved, 1)
        os.close(saved)


@functools.lru_cache(maxsize=8)
def _segmenter(config: GroundConfig) -> Any:
    """A linefit segmenter for this config (built once per config; linefit only reads parameter files)."""
    try:
        import linefit
    except ImportError as exc:  # pragma: no cover - linefit is a dependency
        raise InputError("ground.method 'linefit' needs the `linefit` package (pip install linefit)") from exc
    fd, path = tempfile.mkstemp(suffix=".toml", prefix="dogflow-linefit-")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(_linefit_toml(config))
        return _quietly(linefit.ground_seg, path)
    finally:
        os.unlink(path)


def remove_ground(points_m: Array, config: GroundConfig) -> tuple[Array, Array]:
    """Stage 5. points_m (N, 3) ego frame. Returns (ground (N,) bool, ego (N,) bool); ego-box points are not
    ground; both are excluded from every later lidar stage."""
    ego = ego_box_mask(points_m, config)
    ground = np.zeros(len(points_m), bool)
    if config.method == "none" or ego.all():
        return ground, ego
    if not ego.any():
        return _segment(_segmenter(config), points_m), ego
    outside = ~ego
    # np.compress gathers rows several times faster than boolean indexing of a 2-D array
    ground[outside] = _segment(_segmenter(config), np.compress(outside, points_m, axis=0))
    return ground, ego


def _segment(segmenter: Any, points_m: Array) -> Array:
    """(N,) bool ground labels of points_m (N, 3) from a linefit segmenter: its binding called directly on
    the points rounded to float32, as `ground_seg.run` rounds them, but handed over as float64 (the
    binding takes float64 and would convert a float32 array itself: widening is exact, so it sees the same
    values), with the list of bools it returns read as bytes (`run` converts it twice; `bytes` of a list of
    0/1 ints is one C loop, faster than `np.fromiter`)."""
    binding = getattr(segmenter, "linefit_fn", None)
    if binding is None:  # another linefit wrapper: its public call
        return np.asarray(segmenter.run(points_m), dtype=bool)
    rounded = np.asarray(points_m, np.float32).astype(np.float64, order="C")  # the binding copies raw memory
    return np.frombuffer(bytes(binding.run(rounded)), dtype=bool).copy()
