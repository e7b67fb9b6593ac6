"""The compiled truth pass (planar motions, every moving point in one pass) equals the numpy reference
object by object, bit for bit, on library scenarios' frames: flow, velocity and labels of every point."""

import dataclasses

import numpy as np
import pytest

import sim.groundtruth as groundtruth
from scenarios.build import build
from scenarios.spec import load_scenario
from sim.simulate import Simulator


@pytest.mark.parametrize(
    ("scenario", "planar"), [("turning_truck_alongside", True), ("crest_car_beyond", False)]
)
def test_compiled_truth_equals_the_numpy_reference(scenario, planar, monkeypatch):
    """turning_truck_alongside: yawing actors and the hitched ego trailer, all planar (the compiled pass);
    crest_car_beyond: every body tilted by the road profile (the numpy path inside the compiled one)."""
    built = build(load_scenario(scenario))
    sim = Simulator(built.scene, built.rig, built.seed, built.config)
    compiled_points = []
    kernel = groundtruth._planar_motion

    def counted(*args):
        compiled_points.append(len(args[1]))
        return kernel(*args)

    monkeypatch.setattr(groundtruth, "_planar_motion", counted)
    monkeypatch.setattr(groundtruth, "USE_COMPILED", True)
    _, fast = sim.lidar_frame(1)
    monkeypatch.setattr(groundtruth, "USE_COMPILED", False)
    _, reference = sim.lidar_frame(1)
    assert (sum(compiled_points) > 1000) == planar  # which path moved the points
    moving = np.flatnonzero(np.any(reference.velocity_mps != 0, axis=1))
    assert len(moving) > 1000
    for f in dataclasses.fields(reference):  # flow, velocity and every label (the compiled truth pass)
        a, b = getattr(fast, f.name), getattr(reference, f.name)
        assert (a is None and b is None) or (a.dtype == b.dtype and a.tobytes() == b.tobytes()), f.name
