"""dogflow.stages.ground._segment (the direct linefit call) against linefit's public `ground_seg.run`, the
independent expectation: bool labels equal to its uint8 ones, for the binding and for a wrapper that only
has the public call (docs/testing.md, mutation testing)."""

import numpy as np

from dogflow.config import GroundConfig
from dogflow.stages.ground import _segment, _segmenter, ego_box_mask, remove_ground


def _road_and_boxes() -> np.ndarray:
    """(N, 3) float64: a flat road 4-60 m around the sensor (2 cm noise) and boxes standing on it."""
    rng = np.random.default_rng(6)
    r, a = np.sqrt(rng.uniform(16.0, 60.0**2, 8000)), rng.uniform(-np.pi, np.pi, 8000)
    road = np.column_stack([r * np.cos(a), r * np.sin(a), -1.8 + rng.normal(0.0, 0.02, 8000)])
    boxes = rng.uniform([8.0, -15.0, -1.2], [30.0, 15.0, 1.5], (2000, 3))
    return np.vstack([road, boxes])


class _PublicCallOnly:
    """A linefit wrapper without the `linefit_fn` binding: only `run`, as `ground_seg.run` answers."""

    def __init__(self, segmenter):
        self._segmenter = segmenter

    def run(self, points):
        return self._segmenter.run(points)


def test_direct_call_equals_the_public_call():
    pts = _road_and_boxes()
    segmenter = _segmenter(GroundConfig(ground_z_m=-1.8))
    expected = np.asarray(segmenter.run(pts)) == 1
    got = _segment(segmenter, pts)
    assert got.dtype == np.bool_ and got.shape == (len(pts),)
    assert expected[:8000].mean() > 0.9 and expected[8000:].mean() < 0.5  # road ground, boxes mostly not
    np.testing.assert_array_equal(got, expected)


def test_a_wrapper_without_the_binding_uses_its_public_call():
    pts = _road_and_boxes()
    segmenter = _segmenter(GroundConfig(ground_z_m=-1.8))
    expected = np.asarray(segmenter.run(pts)) == 1
    got = _segment(_PublicCallOnly(segmenter), pts)
    assert got.dtype == np.bool_
    np.testing.assert_array_equal(got, expected)


def test_a_column_major_cloud_gives_the_same_labels():
    """The binding copies raw memory as (N, 3) rows: a Fortran-ordered cloud must reach it row-major."""
    pts = _road_and_boxes()
    segmenter = _segmenter(GroundConfig(ground_z_m=-1.8))
    expected = np.asarray(segmenter.run(pts)) == 1
    np.testing.assert_array_equal(_segment(segmenter, np.asfortranarray(pts)), expected)


def test_remove_ground_labels_what_the_public_call_labels_outside_the_ego_box():
    """Without ego-box points every point goes to linefit as it is; with some, only the others (in their
    order), the ego-box points not ground: linefit's public call on those points is the expectation."""
    config = GroundConfig(ground_z_m=-1.8)
    pts = _road_and_boxes()
    pts = pts[~ego_box_mask(pts, config)]
    segmenter = _segmenter(config)
    ground, ego = remove_ground(pts, config)
    assert not ego.any()
    np.testing.assert_array_equal(ground, np.asarray(segmenter.run(pts)) == 1)
    rng = np.random.default_rng(2)
    inside = np.column_stack([rng.uniform(-3.0, 6.0, 300), rng.uniform(-1.5, 1.5, 300), np.full(300, -1.8)])
    mixed = np.vstack([pts[:5000], inside, pts[5000:]])  # the box in the middle of the scan
    ground, ego = remove_ground(mixed, config)
    np.testing.assert_array_equal(np.flatnonzero(ego), 5000 + np.arange(300))
    assert not ground[ego].any()
    np.testing.assert_array_equal(ground[~ego], np.asarray(segmenter.run(pts)) == 1)
