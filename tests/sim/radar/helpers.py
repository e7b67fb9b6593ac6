"""Hand-built scenes and configurations for the radar tests."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import trimesh

from sim.assets import Asset, _combine
from sim.materials import material_index
from sim.motion import RigidMotion
from sim.radar import MultipathConfig, RadarConfig
from sim.rig import MountedRadar, mount
from sim.scene import ReflectorPlane, Scene, SceneObject


def box(lwh=(0.5, 0.5, 0.5), centre=(0.0, 0.0, 0.25), material="car_paint", category=19) -> Asset:
    mesh = trimesh.creation.box(extents=lwh)
    mesh.apply_translation(centre)
    return _combine("box", category, [(mesh, material)])


def ground(half: float = 600.0) -> Asset:
    v = np.array([[-half, -half, 0.0], [half, -half, 0.0], [half, half, 0.0], [-half, half, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    return Asset("ground", v, f, np.full(2, material_index("asphalt"), np.uint8), 0, is_ground=True)


def scene(*objects: SceneObject, ego: RigidMotion | None = None, reflectors=()) -> Scene:
    return Scene(tuple(objects), ego or RigidMotion(), tuple(reflectors))


def actor(
    asset: Asset, instance: int, position, velocity=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0
) -> SceneObject:
    return SceneObject(asset, RigidMotion(tuple(position), yaw, tuple(velocity), yaw_rate), instance)


FRONT = MountedRadar("RADAR_FRONT", mount(0.0, 0.0, 0.5))

ORACLE = RadarConfig(
    noise_scale=0.0,
    false_alarms=False,
    swerling_case=0,
    multipath=MultipathConfig.off(),
    fan_azimuth_step_deg=0.25,
    fan_elevations_deg=tuple(float(e) for e in np.arange(-6.0, 6.01, 0.5)),
)
"""Deterministic, noise-free radar: steady targets, no false alarms, no multipath; a fine fan."""


def oracle(**changes) -> RadarConfig:
    return replace(ORACLE, **changes)


def rng_for(seed: int = 0):
    """(stream) -> Generator for scan_radar; (radar, stream) -> Generator via `rig_rng`."""
    return lambda stream: np.random.default_rng([seed, stream])


def rig_rng(seed: int = 0):
    return lambda radar, stream: np.random.default_rng([seed, radar, stream])


def wall_plane(y: float, x0: float = -500.0, x1: float = 500.0, height: float = 10.0) -> ReflectorPlane:
    return ReflectorPlane("wall", (0.0, y, 0.0), (0.0, -1.0 if y > 0 else 1.0, 0.0), (x0, y), (x1, y), height)


GROUND_PLANE = ReflectorPlane("ground", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))

# a small radar for the rain-clutter tests (40 m, +-8 deg: a few thousand rain cells), on a sensor at 22 m/s
RAIN_CONFIG = replace(RadarConfig(), max_range_m=40.0, elevation_fov_near_range_m=40.0, azimuth_fov_deg=8.0)
RAIN_V_SENSOR = np.array([22.0, 0.0, 0.0])
