"""Stage 4: bounded least squares per cluster; properties of velocity recovery."""

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

from dogflow.config import RadarConfig, VelocityConfig
from dogflow.stages.lsq import estimate_velocities
from dogflow.stages.radar import compensate_doppler

CFG = VelocityConfig()


def _unit(a):
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def test_known_bearings_recover_velocity():
    u = _unit(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0]]))
    v = np.array([12.0, -3.0, 0.5])
    out = estimate_velocities(u, u @ v, np.zeros(4, np.int64), u * 20, CFG)
    np.testing.assert_allclose(out.velocity_mps[0], v, atol=1e-12)
    assert out.rank[0] == 3 and np.isfinite(out.condition[0]) and not out.bound_active[0]


def test_single_point_cluster_gives_the_radial_component():
    u = _unit(np.array([[3.0, 4.0, 0.0]]))
    out = estimate_velocities(u, np.array([10.0]), np.zeros(1, np.int64), u * 30, CFG)
    np.testing.assert_allclose(out.velocity_mps[0], 10.0 * u[0], atol=1e-12)  # minimum-norm solution
    assert out.rank[0] == 1 and out.condition[0] == np.inf
    assert np.isinf(out.noise_gain[0, 1]) and np.isfinite(out.noise_gain[0, 0])  # lateral unobservable


def test_bound_active_cluster_matches_lsq_linear_and_clipping_would_be_wrong():
    rng = np.random.default_rng(3)
    u = _unit(rng.normal(size=(8, 3)) + np.array([3.0, 0, 0]))
    v_true = np.array([30.0, 5.0, 6.0])  # vz beyond the ±2 m/s bound
    b = u @ v_true
    out = estimate_velocities(u, b, np.zeros(8, np.int64), u * 20, CFG)
    ref = lsq_linear(u, b, bounds=(CFG.lower_mps, CFG.upper_mps)).x
    assert out.bound_active[0]
    np.testing.assert_allclose(out.velocity_mps[0], ref, atol=1e-12)
    assert abs(out.velocity_mps[0, 2] - 2.0) < 1e-6
    clipped = np.clip(np.linalg.lstsq(u, b, rcond=None)[0], CFG.lower_mps, CFG.upper_mps)
    assert np.abs(clipped - ref).max() > 1e-3


def test_released_max_speed_rejects_and_empty_input():
    u = _unit(np.array([[1.0, 0, 0], [0.9, 0.1, 0], [0.9, -0.1, 0.05]]))
    out = estimate_velocities(
        u, u @ [39.9, 0, 0], np.zeros(3, np.int64), u, VelocityConfig(max_speed_mps=40.0)
    )
    assert not out.rejected[0]
    out = estimate_velocities(
        u, u @ [40.5, 0, 0], np.zeros(3, np.int64), u, VelocityConfig(max_speed_mps=40.0)
    )
    assert out.rejected[0] and (out.velocity_mps[0] == 0).all()
    empty = estimate_velocities(np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3)), CFG)
    assert empty.velocity_mps.shape == (0, 3)


@st.composite
def clusters(draw):
    k = draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2**31))
    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, 40, k)
    labels = np.repeat(np.arange(k), sizes)
    centre = rng.uniform([-80, -80, -1], [80, 80, 2], (k, 3))
    spread = rng.uniform(0.5, 8.0, k)
    pts = centre[labels] + rng.normal(size=(len(labels), 3)) * spread[labels, None]
    v = rng.uniform([-30, -30, -1.5], [30, 30, 1.5], (k, 3))
    rng.shuffle(labels)  # interleave clusters
    return pts, labels, v


@settings(max_examples=40, deadline=None)
@given(clusters())
def test_recovery_in_observable_subspace_and_batched_equals_reference(data):
    pts, labels, v = data
    u = _unit(pts)
    b = np.einsum("mi,mi->m", u, v[labels])
    fast = estimate_velocities(u, b, labels, pts, CFG)
    ref = estimate_velocities(u, b, labels, pts, VelocityConfig(solver="per_cluster"))
    np.testing.assert_allclose(fast.velocity_mps, ref.velocity_mps, atol=1e-7)
    for c in range(len(v)):
        a = u[labels == c]
        _, s, vt = np.linalg.svd(a, full_matrices=False)
        obs = vt[s > 1e-6 * s[0]]
        err = fast.velocity_mps[c] - v[c]
        np.testing.assert_allclose(obs @ err, 0.0, atol=1e-6)  # exact where observable


@settings(max_examples=25, deadline=None)
@given(clusters(), st.floats(0.1, 1.0))
def test_scaling_and_permutation(data, scale):
    pts, labels, v = data
    u = _unit(pts)
    b = np.einsum("mi,mi->m", u, v[labels])
    out = estimate_velocities(u, b, labels, pts, CFG)
    assume(not out.bound_active.any())  # an active bound makes the solution non-linear in b
    base = out.velocity_mps
    scaled = estimate_velocities(u, scale * b, labels, pts, CFG).velocity_mps
    np.testing.assert_allclose(scaled, scale * base, atol=1e-8)
    perm = np.random.default_rng(1).permutation(len(b))
    permuted = estimate_velocities(u[perm], b[perm], labels[perm], pts[perm], CFG).velocity_mps
    np.testing.assert_allclose(permuted, base, atol=1e-8)


@settings(max_examples=25, deadline=None)
@given(clusters(), st.floats(0.0, 35.0), st.floats(-0.3, 0.3))
def test_result_independent_of_ego_motion(data, ego_speed, yaw_rate):
    """Doppler measured from a moving, turning ego and compensated (rigid): same velocities as a still ego."""
    pts, labels, v = data
    pts = pts + np.array([10.0, 0, 0])
    tfs = np.eye(4)[None].repeat(2, axis=0)
    tfs[1, :3, 3] = [5.0, 1.5, 1.0]
    rid = (np.arange(len(pts)) % 2).astype(np.uint8)
    dt = 0.1
    w = np.array([0, 0, yaw_rate])
    ve = np.array([ego_speed, 0, 0])
    theta = yaw_rate * dt
    rot = np.array([[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]])
    # planar constant twist: exact pose change (SE(2) exponential)
    if abs(yaw_rate) > 1e-12:
        tr = np.array([np.sin(theta), 1 - np.cos(theta), 0]) * ego_speed / yaw_rate
    else:
        tr = ve * dt
    step = np.eye(4)
    step[:3, :3], step[:3, 3] = rot, tr
    ego_motion = np.linalg.inv(step)
    r = tfs[rid, :3, 3]
    u = _unit(pts - r)
    vs = ve + np.cross(w, r)
    vrel = (np.einsum("mi,mi->m", v[labels] - vs, u))[:, None] * u
    comp = compensate_doppler(pts, vrel, rid, tfs, ego_motion, dt, RadarConfig())
    moving = estimate_velocities(comp.los_ego, comp.v_comp_mps, labels, pts, CFG).velocity_mps
    vrel0 = (np.einsum("mi,mi->m", v[labels], u))[:, None] * u
    comp0 = compensate_doppler(pts, vrel0, rid, tfs, np.eye(4), dt, RadarConfig())
    still = estimate_velocities(comp0.los_ego, comp0.v_comp_mps, labels, pts, CFG).velocity_mps
    np.testing.assert_allclose(moving, still, atol=1e-6)
