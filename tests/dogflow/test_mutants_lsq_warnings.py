"""dogflow.stages.lsq on rank-deficient clusters raises no floating-point warning (docs/testing.md).

A cluster of one or two rows, or of parallel rows, leaves directions unobserved: their singular value is
0 and the noise gain along them is inf by design (0 x inf is resolved to 0 for the axes orthogonal to
them). A pipeline estimates such clusters every frame, so none of this may warn.
"""

import warnings

import numpy as np
import pytest

from dogflow.config import VelocityConfig
from dogflow.stages.lsq import estimate_velocities


@pytest.mark.parametrize("solver", ["batched", "per_cluster"])
def test_rank_deficient_clusters_estimate_without_warnings(solver):
    rows = np.array([[1.0, 0, 0], [0.6, 0.8, 0], [0.8, 0.6, 0], [0, 0, 1.0], [0, 0, 1.0], [0.6, 0.8, 0]])
    labels = np.array([0, 1, 1, 2, 2, 3])  # ranks 1, 2, 1, 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = estimate_velocities(
            rows, np.array([3.0, 1.0, 2.0, 0.5, 0.5, 50.0]), labels, rows * 20, VelocityConfig(solver=solver)
        )
    assert out.rank.tolist() == [1, 2, 1, 1]
    np.testing.assert_array_equal(out.condition, [np.inf] * 4)
    assert np.isinf(out.noise_gain[0, 1:]).all() and out.noise_gain[0, 0] == 1.0  # radial along the row
    np.testing.assert_allclose(out.velocity_mps[2], [0.0, 0.0, 0.5], rtol=0, atol=1e-12)
