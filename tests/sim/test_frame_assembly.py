"""A lidar frame's assembly: every lidar's points written once into its rows of the frame's arrays equal
the lidars' own sweeps (`Simulator.lidar_sweep`, each drawn from its own generator) concatenated in rig
order, bit for bit (the splitting into rows; the values themselves are held to the numpy reference by
test_lidar_compiled.py and to the previous code by the scenes' hashes)."""

import numpy as np
import pytest

from scenarios.build import build
from scenarios.spec import load_scenario
from sim.simulate import Simulator


@pytest.fixture(scope="module")
def convoy():
    built = build(load_scenario("highway_convoy"))
    return Simulator(built.scene, built.rig, built.seed, built.config)


def _same(a, b, name):
    assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name


def test_frame_equals_the_lidars_sweeps_concatenated(convoy):
    sim, k = convoy, 1
    scan, truth = sim.lidar_frame(k)
    sweeps = [sim.lidar_sweep(i, k) for i in range(len(sim.rig.lidars))]
    assert all(len(s.times_s) > 1000 for s in sweeps)
    t = sim.frame_time_s(k)
    _same(scan.points_m, np.concatenate([s.stored_m for s in sweeps]), "points")
    _same(scan.intensity, np.concatenate([s.intensity for s in sweeps]), "intensity")
    offsets = np.concatenate([s.times_s for s in sweeps]) - t
    _same(scan.time_offset_s, offsets.astype(np.float32), "time offsets")
    lidar_id = np.concatenate([np.full(len(s.times_s), i, np.uint8) for i, s in enumerate(sweeps)])
    _same(scan.lidar_id, lidar_id, "lidar ids")
    instance = sim.scene.instance_ids[np.concatenate([s.object_index for s in sweeps])]
    hit = np.concatenate([s.object_index for s in sweeps]) >= 0
    np.testing.assert_array_equal(truth.instance_id, np.where(hit, instance, 0))
