"""Small hand-built scenes shared by the simulator tests."""

import numpy as np
import trimesh

from sim.assets import Asset, _combine
from sim.motion import RigidMotion
from sim.scene import Scene, SceneObject


def box_asset(lwh=(4.0, 2.0, 1.5), centre=(0.0, 0.0, 0.75), material="car_paint", category=19) -> Asset:
    box = trimesh.creation.box(extents=lwh)
    box.apply_translation(centre)
    return _combine("box", category, [(box, material)])


def plane_asset(z: float = 0.0, half: float = 500.0, material="asphalt", ground=True) -> Asset:
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    from sim.materials import material_index

    return Asset("plane", v, f, np.full(2, material_index(material), np.uint8), 0, is_ground=ground)


def scene_of(*objects: SceneObject, ego: RigidMotion | None = None) -> Scene:
    return Scene(tuple(objects), ego or RigidMotion())
