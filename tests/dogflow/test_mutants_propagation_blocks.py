"""dogflow.stages.propagation.disambiguate's query blocks: every multi-candidate cluster, the last one
included, is moved with its own points. Hand-built: four clusters 50 m apart, the next scan is each cluster
moved by its true velocity (exact binary values, so the true candidate's cost is exactly 0)."""

import numpy as np

from dogflow.config import PropagationConfig
from dogflow.stages.propagation import disambiguate


def test_every_multi_candidate_cluster_takes_the_velocity_of_its_own_points():
    rng = np.random.default_rng(3)
    centres = np.array([[0.0, 0, 0], [50.0, 0, 0], [0.0, 50, 0], [50.0, 50, 0]])
    sizes = [4, 6, 5, 7]
    labels = np.repeat(np.arange(4), sizes)
    # integer offsets (0-3 m): every sum below is exact in float64
    points = centres[labels] + rng.integers(0, 4, (len(labels), 3)).astype(float)
    order = rng.permutation(len(labels))  # clusters interleaved in point order
    points, labels = points[order], labels[order]
    true_v = np.array([[1.0, 0, 0], [0.0, 2, 0], [-1.0, 0.5, 0], [0.5, 0.5, 0]])
    next_points = points + true_v[labels]
    # cluster 0: one candidate; clusters 1, 2, 3: the truth and a decoy, sorted by (cluster, vx, vy, vz)
    cand_cluster = np.array([0, 1, 1, 2, 2, 3, 3])
    cand_v = np.array([true_v[0], true_v[1], [3.0, 0, 0], true_v[2], [0.0, -3, 0], [-2.0, 0, 0], true_v[3]])
    out = disambiguate(
        points, labels, 4, cand_cluster, cand_v, next_points, np.eye(4), 1.0, PropagationConfig()
    )
    assert out.chosen.tolist() == [0, 1, 3, 6]
    np.testing.assert_array_equal(out.cluster_velocity_mps, true_v)
    assert np.isnan(out.cost[0])  # a single candidate is not scored
    assert out.cost[[1, 3, 6]].tolist() == [0.0, 0.0, 0.0]
    assert (out.cost[[2, 4, 5]] > 1.0).all()
