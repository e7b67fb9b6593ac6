"""dogflow.stages.radar stage 3 on hand-placed points (docs/testing.md, mutation testing): a lone dynamic
point, and pairs exactly at the linkage distances δ_spatial = 3 m, δ_velocity = 1.5 m/s (strict, Eq. 3)."""

import numpy as np

from dogflow.config import CCLConfig
from dogflow.stages.radar import cluster_ccl


def test_a_single_dynamic_point_is_its_own_cluster():
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    dyn = np.array([False, True, False])
    assert cluster_ccl(pts, np.zeros((3, 3)), dyn, CCLConfig()).tolist() == [-1, 0, -1]


def test_velocity_edge_exactly_at_the_threshold_and_one_ulp_below():
    """Point pairs 1 m apart; |Δv| = 1.5 exactly is no edge, one ulp below it is (sqrt(x²) = x in IEEE)."""
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [50.0, 0.0, 0.0], [51.0, 0.0, 0.0]])
    vel = np.zeros((4, 3))
    vel[1, 0] = 1.5
    vel[3, 1] = -np.nextafter(1.5, 0.0)
    assert cluster_ccl(pts, vel, np.ones(4, bool), CCLConfig()).tolist() == [0, 1, 2, 2]


def test_spatial_edge_exactly_at_the_threshold_and_one_ulp_below():
    below = np.nextafter(3.0, 0.0)
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0], [50.0, 0.0, 0.0], [50.0, 0.0, below]])
    for backend in ("kdtree", "brute_force"):
        labels = cluster_ccl(pts, np.zeros((4, 3)), np.ones(4, bool), CCLConfig(), backend)
        assert labels.tolist() == [0, 1, 2, 2]
