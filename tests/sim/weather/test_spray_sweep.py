"""The two shortcuts of the compiled sweep (sim.weather.spray_kernel.sweep_plumes) that the numpy reference
does not take, each checked against the reference's own geometry: the box cull never drops a beam that
meets a plume's wedge, a crossing judged beyond every track's 5 sigma gets 0.0 from every cell, and the
echo decision without its log decides as the numpy one."""

import numpy as np

from sim.lidar import LidarRays
from sim.motion import PosesAt, time_groups
from sim.weather import spray_kernel
from sim.weather.spray import (
    ECHO_SKIP_PROBABILITY,
    QUADRATURE_SPLITS,
    TRACK_TAIL_SIGMAS,
    BodyRays,
    _echo_drawn,
    _kernel_arguments,
    plumes_by_source,
    segment_depth,
    split_uniform_in_sigma,
    track_plumes,
    wedge_interval,
)
from tests.sim.weather.test_spray_kernel import RAIN, SPEC, convoy


def probing_beams(sim, n: int = 6000) -> tuple[LidarRays, np.ndarray]:
    """Beams from around and inside the convoy's plumes aimed at points on and near their boxes' edges
    (the corners of the band, the rear, the far end), so the cull's margins are tested where they act;
    a time group per beam."""
    rng = np.random.default_rng(4)
    o = np.column_stack([rng.uniform(-150, 40, n), rng.uniform(-20, 20, n), rng.uniform(0.3, 4.0, n)])
    x_edges = np.array([-3.0, -108.6, 8.0, -98.0, -6.0, -140.0])  # rears and far ends of the plumes
    aim = np.column_stack(
        [
            rng.choice(x_edges, n) + rng.normal(0, 0.5, n),
            rng.choice([-12.9, 12.9, 16.5, -9.5], n) + rng.normal(0, 0.3, n),
            rng.uniform(-0.5, 3.0, n),
        ]
    )
    d = aim - o
    d /= np.linalg.norm(d, axis=1)[:, None]
    limit = rng.uniform(5.0, 120.0, n)
    limit[rng.random(n) < 0.3] = np.inf
    return LidarRays(o, d, np.sort(rng.uniform(0.0, 0.1, n)), np.zeros(n, np.int16)), limit


def plumes_of(sim):
    return plumes_by_source(track_plumes(sim.scene, RAIN, 0.0))


def test_the_box_cull_never_drops_a_beam_that_meets_a_wedge():
    sim = convoy(RAIN)
    plumes, sources = plumes_of(sim)
    rays, limit = probing_beams(sim)
    args = _kernel_arguments(SPEC, RAIN, plumes, sim.scene, sources, rays, limit)
    columns, group, reach, _, poses, wedge = args[:6]
    cull = spray_kernel._cull(columns, group, poses, wedge)[group]  # (B, P, 4)
    azimuth = np.arctan2(columns[4], columns[3])
    run = reach * np.hypot(columns[3], columns[4])
    times, _ = time_groups(rays.times_s)
    culled_pairs = met_pairs = 0
    for p, (index, plume) in enumerate(zip(sources, plumes, strict=True)):
        off = (azimuth - cull[:, p, 0] + np.pi) % (2 * np.pi) - np.pi
        culled = (off < cull[:, p, 1]) | (off > cull[:, p, 2]) | (run < cull[:, p, 3])
        body = BodyRays(*columns).to_body(PosesAt.of(sim.scene.objects[index].motion, times), group)
        t0, t1 = wedge_interval(plume, body, RAIN.model.overlap_start_m, reach)
        meets = t1 > t0
        assert not np.any(culled & meets), f"plume {p}: a beam that meets the wedge was culled"
        culled_pairs += int(culled.sum())
        met_pairs += int(meets.sum())
    n_pairs = len(rays) * len(plumes)
    assert met_pairs > 0.05 * n_pairs  # the beams do probe the wedges
    assert culled_pairs > 0.15 * n_pairs  # and the cull does cut


def test_a_crossing_beyond_every_track_gets_zero_depth_from_every_cell():
    sim = convoy(RAIN)
    plumes, sources = plumes_of(sim)
    rays, limit = probing_beams(sim)
    times, group = time_groups(rays.times_s)
    flagged = 0
    for index, plume in zip(sources, plumes, strict=True):
        body = BodyRays.of(rays.origins_m, rays.directions).to_body(
            PosesAt.of(sim.scene.objects[index].motion, times), group
        )
        t0, t1 = wedge_interval(plume, body, RAIN.model.overlap_start_m, np.minimum(limit, SPEC.max_range_m))
        rows = np.flatnonzero(t1 > t0)
        on, a, b = body.take(rows), t0[rows], t1[rows]
        p = plume[0]

        def sigma(t, p=p, on=on):
            return p.sigma_y_m(np.clip((p.rear_x_m - (on.x + t * on.dx)) / p.speed_mps, 0.0, None))

        tracks = np.array([q.track_y_m for q in plume])
        beyond = np.array(
            [
                spray_kernel._beyond_tracks(
                    on.y[k], on.dy[k], a[k], b[k], sa, sb, tracks[None, :], 0, len(tracks), TRACK_TAIL_SIGMAS
                )
                for k, (sa, sb) in enumerate(zip(sigma(a), sigma(b), strict=True))
            ],
            bool,
        )
        cells = split_uniform_in_sigma(p, on, a, b, QUADRATURE_SPLITS)
        echo = np.column_stack([a, np.minimum(b, a + RAIN.model.pulse_length_m)])
        depth = segment_depth(plume, on, cells).sum(axis=1) + segment_depth(plume, on, echo)[:, 0]
        assert np.all(depth[beyond] == 0.0)
        # the test is tight: most crossings that get nothing from their cells are flagged
        assert beyond.sum() >= 0.5 * np.count_nonzero(depth == 0.0)
        flagged += int(beyond.sum())
    assert flagged > 200


def test_the_compiled_echo_decision_equals_the_numpy_one_around_the_bound():
    # lam over nine decades and n_min from just above lam to 10 lam: the log-free shortcut of
    # spray_kernel._drawn acts on part of them, the log on the rest, around ln 1e-9 included
    rng = np.random.default_rng(8)
    m = 40000
    lam = 10.0 ** rng.uniform(-3.0, 6.0, m)
    n_min = lam * (1.0 + 10.0 ** rng.uniform(-4.0, 1.0, m))
    q = 10.0 ** rng.uniform(-6.0, -3.0, m)  # Q f: the numpy decision takes depths, not counts
    entry = np.sqrt(n_min * q)  # n_min = floor_depth entry^2 / (Q f) with the floor depth 1
    reference = _echo_drawn(lam * q, q, entry, 1.0)
    skip = np.log(ECHO_SKIP_PROBABILITY)
    counts, needed = (lam * q) / q, 1.0 * (entry * entry) / q  # the kernel's own operands
    compiled = np.array([spray_kernel._drawn(a, b, skip) for a, b in zip(counts, needed, strict=True)])
    assert 0.2 < reference.mean() < 0.8
    np.testing.assert_array_equal(compiled, reference)
