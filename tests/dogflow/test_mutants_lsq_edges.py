"""dogflow.stages.lsq thresholds met exactly (docs/testing.md, mutation testing).

Each test puts a value exactly on a strict threshold, where the documented rule decides by hand:
- rank: a singular value counts when it is above eps x max(rows, 3) x s_max (numpy's matrix_rank rule);
  rows diag(1, 1, 3 eps) have s3 exactly on that cut-off, so the rank is 2 and z has an infinite noise gain;
- frame axes: a centroid counts as overhead (radial = +x) unless its horizontal distance is above 1e-9 m;
  a cluster 0.5 nm off the vertical axis is overhead;
- noise gain: an axis counts as orthogonal to an unobservable direction only when its squared component
  along it is below 1e-24; 1e-12 squared is 1e-24 in float64 (checked below), the next float below is not.
"""

import numpy as np

from dogflow.config import VelocityConfig
from dogflow.stages.lsq import estimate_velocities, frame_axes

EPS = np.finfo(np.float64).eps


def _gains(rows, points):
    rows, points = np.asarray(rows, float), np.asarray(points, float)
    return estimate_velocities(
        rows, np.zeros(len(rows)), np.zeros(len(rows), np.int64), points, VelocityConfig()
    )


def test_a_singular_value_exactly_on_the_rank_cut_off_is_not_counted():
    rows = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 3 * EPS]])
    out = _gains(rows, np.tile([20.0, 0, 0], (3, 1)))
    np.testing.assert_array_equal(out.singular_values[0], [1.0, 1.0, 3 * EPS])  # diagonal: exact
    assert np.linalg.matrix_rank(rows) == 2 and out.rank.tolist() == [2]
    assert out.noise_gain[0, :2].tolist() == [1.0, 1.0] and np.isinf(out.noise_gain[0, 2])


def test_horizontal_distance_exactly_at_one_nanometre_is_overhead():
    assert np.linalg.norm([0.0, 1e-9]) == 1e-9
    axes = frame_axes(np.array([[0.0, 1e-9, 5.0], [0.0, np.nextafter(1e-9, 1.0), 5.0]]))
    np.testing.assert_array_equal(axes[0], np.eye(3))  # the +x fallback
    np.testing.assert_array_equal(axes[1], [[0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # radial +y


def test_a_cluster_half_a_nanometre_off_the_axis_is_overhead():
    # rows along the axes with norms 1, 2, 4: gains 1, 1/2, 1/4 along x, y, z; overhead radial = +x
    out = _gains(np.diag([1.0, 2.0, 4.0]), np.tile([0.0, 5e-10, 10.0], (3, 1)))
    np.testing.assert_array_equal(out.noise_gain[0], [1.0, 0.5, 0.25])


def test_an_axis_with_squared_component_exactly_1e_24_along_the_unobserved_direction_is_unobservable():
    assert 1e-12 * 1e-12 == 1e-24 and np.nextafter(1e-12, 0.0) ** 2 < 1e-24
    rows = [[1.0, 0, 0], [0, 0, 1.0]]  # v_y unobserved
    for p, radial in ((1e-12, np.inf), (float(np.nextafter(1e-12, 0.0)), 1.0)):
        gain = _gains(rows, [[1.0, p, 0.0]] * 2).noise_gain[0]  # radial (1, p, 0), lateral (-p, 1, 0)
        assert gain[0] == radial and np.isinf(gain[1]) and gain[2] == 1.0
