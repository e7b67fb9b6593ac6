"""sim.groundtruth.lidar_truth's compiled pass and numpy reference give the same fields with the same
dtypes (the boolean masks stay bool), on hand-placed points of every kind (docs/testing.md)."""

import dataclasses

import numpy as np

import sim.groundtruth as groundtruth
from sim.groundtruth import lidar_truth
from sim.motion import RigidMotion
from sim.scene import SceneObject
from tests.sim.scenes import box_asset, plane_asset, scene_of


def test_both_truth_paths_give_the_same_fields_and_dtypes(monkeypatch):
    car = SceneObject(box_asset(), RigidMotion((20.0, -4.0, 0.0), 0.0, (8.0, 0.0, 0.0), 0.5), 3)
    ego_part = SceneObject(
        box_asset(category=20), RigidMotion((0.0, 0.0, 0.0), 0.0, (10.0, 0.0, 0.0)), 0, True
    )
    scene = scene_of(SceneObject(plane_asset()), car, ego_part)
    world = np.array([[5.0, 1.0, 0.0], [21.0, -3.5, 1.0], [2.0, 0.0, 1.0], [7.0, 7.0, 0.5]])
    object_index = np.array([0, 1, 2, -1], np.int32)
    t = np.array([0.0, 0.02, 0.03, 0.05])
    clutter = np.array([0, 0, 0, 1], np.uint8)
    pose, next_pose = np.eye(4), np.eye(4)
    next_pose[0, 3] = 1.0
    truths = []
    for compiled in (True, False):
        monkeypatch.setattr(groundtruth, "USE_COMPILED", compiled)
        truths.append(lidar_truth(scene, object_index, world, t, world, pose, next_pose, 0.1, clutter, True))
    fast, reference = truths
    for name in ("flow_is_valid", "is_ground", "ego_body"):
        assert getattr(fast, name).dtype == np.bool_, name
    assert fast.is_ground.tolist() == [True, False, False, False]
    assert fast.ego_body.tolist() == [False, False, True, False]
    assert fast.flow_is_valid.tolist() == [True, True, False, True]
    for f in dataclasses.fields(reference):
        a, b = getattr(fast, f.name), getattr(reference, f.name)
        if b is None:
            assert a is None, f.name
        else:
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), f.name
