"""sim.radar.scatterers kinematics of a braking, yawing target (docs/testing.md, mutation testing).

A body with v0 = 4 m/s braking at 2 m/s^2 stops at t = 2 s: before that it moves at v0 + a t along its
heading yaw0 + w t and turns at w; after it, it neither moves nor turns. Written out from those kinematics,
without the module.
"""

import math

import numpy as np

from sim.motion import RigidMotion
from sim.radar.scatterers import kinematics_at
from sim.scene import SceneObject
from tests.sim.scenes import box_asset, plane_asset, scene_of


def test_a_braking_target_turns_until_it_stops_and_then_stands_still():
    w = 0.4
    car = SceneObject(box_asset(), RigidMotion((10.0, 0.0, 0.0), 0.3, (4.0, 0.0, 0.0), w, accel_mps2=-2.0), 5)
    before, after = kinematics_at(scene_of(SceneObject(plane_asset()), car), np.array([1.0, 3.0]))
    psi = 0.3 + w * 1.0
    np.testing.assert_allclose(
        before.velocity_mps[1], [2.0 * math.cos(psi), 2.0 * math.sin(psi), 0.0], atol=1e-12
    )
    np.testing.assert_array_equal(before.angular_velocity_radps[1], [0.0, 0.0, w])
    np.testing.assert_array_equal(after.velocity_mps[1], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(after.angular_velocity_radps[1], [0.0, 0.0, 0.0])
    assert np.all(after.centre_m[1, :2] != before.centre_m[1, :2])  # it moved on between the two
