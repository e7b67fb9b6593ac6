"""A hand-built guardrail highway for the radar figure, benchmark and ballpark tests.

Two carriageways of three 3.5 m lanes (ego direction +x at y = -1.75, -5.25, -8.75; oncoming at +1.75,
+5.25, +8.75), a median guardrail at y = 0, outer guardrails at y = +-11, a concrete noise barrier on the
right (y = -13, x 40..260) and lamp posts every 50 m; cars, vans, tractor-trailers and a bus at highway
speeds (oncoming traffic closes at ~50 m/s, beyond the default unambiguous +-44.5 m/s, so it aliases).
Reflector planes for the road, the guardrails and the barrier are attached for the multipath model. The
scenario builder of `scenarios/` is the general way to make scenes; this one only needs `sim`.
"""

from __future__ import annotations

import numpy as np

from sim import assets
from sim.motion import RigidMotion
from sim.scene import ReflectorPlane, Scene, SceneObject

EGO_LANES_Y = (-1.75, -5.25, -8.75)
ONCOMING_LANES_Y = (1.75, 5.25, 8.75)
ROAD_LENGTH_M = 1600.0
EGO_Y = -5.25


def guardrail_highway(n_vehicles: int = 20, seed: int = 0, ego_speed_mps: float = 25.0) -> Scene:
    """Highway scene with about `n_vehicles` actors (a tractor-trailer counts as one vehicle, two actors)."""
    rng = np.random.default_rng(seed)
    half = 0.5 * ROAD_LENGTH_M
    static: list[SceneObject] = [SceneObject(assets.road(ROAD_LENGTH_M, 26.0, segment=100.0))]
    reflectors: list[ReflectorPlane] = [ReflectorPlane("ground", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))]
    for y, ny in ((0.0, -1.0), (-11.0, 1.0), (11.0, -1.0)):
        static.append(
            SceneObject(assets.guardrail(np.array([-half, y]), np.array([half, y]), post_spacing=4.0))
        )
        reflectors.append(
            ReflectorPlane("guardrail", (0.0, y, 0.6), (0.0, ny, 0.0), (-half, y), (half, y), height_m=0.75)
        )
    static.append(SceneObject(assets.wall(np.array([40.0, -13.0]), np.array([260.0, -13.0]), height=4.0)))
    reflectors.append(
        ReflectorPlane("wall", (0.0, -12.85, 2.0), (0.0, 1.0, 0.0), (40.0, -12.85), (260.0, -12.85), 4.0)
    )
    for x in np.arange(-300.0, 400.0, 50.0):
        static.append(SceneObject(assets.pole(np.array([x, -12.0]), height=10.0, radius=0.12)))

    actors: list[SceneObject] = []
    next_id = 1
    kinds = ["car"] * 10 + ["van"] * 3 + ["truck"] * 4 + ["bus"]
    slots: dict[float, list[float]] = {}
    for k in range(n_vehicles):
        oncoming = k % 4 == 3
        lane = float(rng.choice(ONCOMING_LANES_Y if oncoming else EGO_LANES_Y))
        kind = kinds[int(rng.integers(len(kinds)))]
        length = {"car": 4.6, "van": 5.3, "truck": 21.0, "bus": 12.0}[kind]
        for _ in range(50):  # keep vehicles of one lane apart and off the ego truck
            x = float(rng.uniform(-150.0, 250.0))
            clear_of_ego = lane != EGO_Y or not -40.0 < x < 25.0
            clear_of_others = all(abs(x - o) > 0.5 * length + 15.0 for o in slots.get(lane, []))
            if clear_of_ego and clear_of_others:
                break
        slots.setdefault(lane, []).append(x)
        speed = float(rng.uniform(24.0, 30.0) if oncoming else rng.uniform(20.0, 33.0))
        yaw = np.pi if oncoming else 0.0
        if kind == "truck":
            speed = min(speed, 25.0)
            sign = -1.0 if oncoming else 1.0
            trailer_x = x - sign * (0.5 * 6.0 + 0.5 * 13.6 - 1.5)
            for asset, px in ((assets.tractor(), x), (assets.trailer(), trailer_x)):
                actors.append(
                    SceneObject(asset, RigidMotion((px, lane, 0.0), yaw, (speed, 0.0, 0.0)), next_id)
                )
                next_id += 1
            continue
        asset = {"car": assets.car, "van": assets.van, "bus": assets.bus}[kind]()
        actors.append(SceneObject(asset, RigidMotion((x, lane, 0.0), yaw, (speed, 0.0, 0.0)), next_id))
        next_id += 1
    ego = RigidMotion((0.0, EGO_Y, 0.0), 0.0, (ego_speed_mps, 0.0, 0.0))
    return Scene(tuple(static + actors), ego, tuple(reflectors))
