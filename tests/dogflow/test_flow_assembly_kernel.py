"""Stage 12's compiled assembly against its numpy reference `object_flow` (v = 0 for static points), bit for
bit: random rotations and translations, both compositions, signed zeros and large coordinates."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dogflow.stages.propagation import assemble_flow, object_flow


def _case(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = 5000
    pts = rng.normal(0.0, 40.0, (n, 3))
    pts[:50] = 0.0
    pts[50:100] = -0.0
    pts[100:110] = 1e6 * rng.normal(size=(10, 3))
    vel = rng.normal(0.0, 15.0, (n, 3))
    vel[::7] = -0.0
    dynamic = rng.random(n) < 0.4
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rng.normal(0.0, 0.05, 3)).as_matrix()
    m[:3, 3] = rng.normal(0.0, 2.0, 3)
    return pts, vel, dynamic, m


@pytest.mark.parametrize("compose", ["rigid", "additive"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_assembly_is_object_flow_bit_for_bit(compose, seed):
    pts, vel, dynamic, m = _case(seed)
    dt = 0.1 + 0.013 * seed
    expected = object_flow(pts, np.where(dynamic[:, None], vel, 0.0), m, dt, compose)
    got = assemble_flow(pts, vel, dynamic, m, dt, compose)
    assert got.dtype == np.float64 and got.shape == pts.shape
    assert np.array_equal(got.view(np.uint64), expected.view(np.uint64))  # signed zeros too


def test_static_points_get_the_ego_flow_and_dynamic_ones_their_displacement():
    """Independent expectation: under a pure translation tau, a static point moves by tau; a dynamic one by
    tau + v dt in both compositions (no rotation to tell them apart)."""
    m = np.eye(4)
    m[:3, 3] = [-2.0, 0.5, 0.0]
    pts = np.array([[10.0, 0.0, 0.0], [0.0, 5.0, 1.0]])
    vel = np.array([[3.0, -1.0, 0.0], [20.0, 20.0, 20.0]])
    for compose in ("rigid", "additive"):
        flow = assemble_flow(pts, vel, np.array([True, False]), m, 0.5, compose)
        np.testing.assert_allclose(flow, [[-0.5, 0.0, 0.0], [-2.0, 0.5, 0.0]], atol=1e-15)
