"""Stage 8's HDBSCAN features (`clustering_features`): the chosen points' x, y, z, and with the intensity
feature their intensity as a fourth column, float64 and C-contiguous, whatever the input dtype; checked
against the values written out by hand."""

from __future__ import annotations

import numpy as np

from dogflow.stages.lidar_clustering import clustering_features


def test_features_are_the_chosen_points_with_or_without_intensity():
    points = np.array([[0.0, 1.0, 2.0], [3.0, 4.0, 5.0], [6.0, 7.0, 8.0]], np.float32)
    intensity = np.array([0.25, 0.5, 0.75], np.float32)
    idx = np.array([2, 0])
    xyz = clustering_features(points, intensity, idx, use_intensity=False)
    xyzi = clustering_features(points, intensity, idx, use_intensity=True)
    np.testing.assert_array_equal(xyz, [[6.0, 7.0, 8.0], [0.0, 1.0, 2.0]])
    np.testing.assert_array_equal(xyzi, [[6.0, 7.0, 8.0, 0.75], [0.0, 1.0, 2.0, 0.25]])
    for f in (xyz, xyzi):
        assert f.dtype == np.float64 and f.flags.c_contiguous


def test_no_points_give_an_empty_table_of_the_right_width():
    points = np.zeros((4, 3))
    assert clustering_features(points, np.zeros(4), np.zeros(0, np.int64), True).shape == (0, 4)
    assert clustering_features(points, np.zeros(4), np.zeros(0, np.int64), False).shape == (0, 3)
