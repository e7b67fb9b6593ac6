"""Synthetic rays and hits for the weather tests: N identical beams, with or without a hard target."""

from __future__ import annotations

import numpy as np

from sim.lidar import LidarRays, Returns, detect
from sim.raycast.base import RayHits
from sim.rig import LidarSpec, long_range_64
from sim.weather import Weather, apply_lidar_weather

SPEC = long_range_64("L")


def rays(n: int) -> LidarRays:
    """N beams from the origin along +x at t = 0."""
    return LidarRays(np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0], (n, 1)), np.zeros(n), np.zeros(n, np.int16))


def hits(n: int, range_m: float = np.inf, cos_incidence: float = 1.0) -> RayHits:
    """N identical hits of object 0 at range_m (inf: N misses, the beams see the sky)."""
    if not np.isfinite(range_m):
        return RayHits(
            np.full(n, np.inf),
            np.full(n, -1, np.int32),
            np.full(n, -1, np.int32),
            np.zeros((n, 3)),
            np.zeros(n),
        )
    return RayHits(
        np.full(n, range_m),
        np.zeros(n, np.int32),
        np.zeros(n, np.int32),
        np.tile([-1.0, 0.0, 0.0], (n, 1)),
        np.full(n, cos_incidence),
    )


def returns_in(
    weather: Weather,
    n: int,
    range_m: float = np.inf,
    reflectivity: float = 0.1,
    seed: int = 0,
    spec: LidarSpec = SPEC,
) -> Returns:
    h = hits(n, range_m)
    refl = np.where(h.hit, reflectivity, 0.0)
    return apply_lidar_weather(spec, weather, rays(n), h, refl, np.random.default_rng(seed))


def detected_clutter(
    weather: Weather, n: int, range_m: float = np.inf, seed: int = 0, spec: LidarSpec = SPEC
):
    """(detected clutter kinds, their ranges, their reported intensities) of N beams."""
    ret = returns_in(weather, n, range_m, seed=seed, spec=spec)
    det = detect(spec, ret, np.random.default_rng(seed + 1000))
    kind = ret.clutter_kind[det.detected]
    clutter = kind != 0
    return kind[clutter], det.range_m[clutter], det.intensity[clutter]
