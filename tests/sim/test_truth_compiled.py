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


@pytest.mark.parametrize("n", [0, 1, 5_000])
def test_moving_rows_in_one_counting_pass_equal_the_rows_sorted_by_object(n):
    """Clutter (-1), static and moving objects interleaved at random: the one-pass rows are the moving
    objects' rows ascending, object after object, as a stable sort gives them (`_rows_by_object`)."""
    rng = np.random.default_rng(n)
    object_index = rng.integers(-1, 12, n).astype(np.int32)
    is_static = np.arange(12) % 3 == 0  # objects 0, 3, 6, 9 stay put
    rows, starts = groundtruth._moving_rows(object_index, ~is_static)
    expected = groundtruth._rows_by_object(object_index, is_static)
    assert rows.dtype == np.int64 and len(starts) == 13
    got = [(k, rows[starts[k] : starts[k + 1]]) for k in range(12) if starts[k + 1] > starts[k]]
    assert [k for k, _ in got] == [k for k, _ in expected]
    for (_, a), (_, b) in zip(got, expected, strict=True):
        np.testing.assert_array_equal(a, b)
    # and against the definition itself: every moving point once, none of the others
    moving = np.flatnonzero((object_index >= 0) & ~is_static[np.maximum(object_index, 0)])
    np.testing.assert_array_equal(np.sort(rows), moving)
    assert n < 100 or len(got) == 8
