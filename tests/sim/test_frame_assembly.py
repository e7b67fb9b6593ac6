"""A lidar frame's assembly: every lidar's points written once into its rows of the frame's arrays, one
lidar after another or on threads (opt-in sim.lidar.PARALLEL), equal the lidars' own sweeps
(`Simulator.lidar_sweep`, each drawn from its own generator) concatenated in rig order, bit for bit."""

import threading

import numpy as np
import pytest

import sim.lidar as lidar
from scenarios.build import build
from scenarios.spec import load_scenario
from sim.simulate import Simulator


@pytest.fixture(scope="module")
def convoy():
    built = build(load_scenario("highway_convoy"))
    return Simulator(built.scene, built.rig, built.seed, built.config)


def _same(a, b, name):
    assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name


@pytest.mark.parametrize("threaded", [False, True])
def test_frame_equals_the_lidars_sweeps_concatenated(convoy, threaded, monkeypatch):
    sim, k = convoy, 1
    monkeypatch.setattr(lidar, "PARALLEL", threaded)
    threads = set()
    detected = Simulator._detected

    def spy(self, *args):
        threads.add(threading.get_ident())
        return detected(self, *args)

    monkeypatch.setattr(Simulator, "_detected", spy)
    scan, truth = sim.lidar_frame(k)
    assert len(threads) == (2 if threaded else 1)  # threaded: the six lidars went through both threads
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


def test_threaded_frame_equals_the_frame_one_lidar_after_another(convoy, monkeypatch):
    monkeypatch.setattr(lidar, "PARALLEL", True)
    threaded = convoy.lidar_frame(2)
    monkeypatch.setattr(lidar, "PARALLEL", False)
    sequential = convoy.lidar_frame(2)
    for a, b in zip(threaded, sequential, strict=True):
        for name, value in vars(b).items():
            if isinstance(value, np.ndarray):
                _same(getattr(a, name), value, name)
