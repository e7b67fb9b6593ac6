"""Resolution cells and peak search: merging, separation, power-weighted means, aliasing, accuracy.

The merges run through the scan's compiled coverage and merge (sim.radar.scan_cells.covered_cells, the code
a scan runs), each checked equal bit for bit to its numpy reference (covered_cells_numpy, cells.merge)."""

import numba
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.radar import RadarConfig
from sim.radar.cells import Cells, cell_indices, local_maxima, local_maxima_numpy, pack, pack_key
from sim.radar.measurement import accuracy_factor, alias, directions_of, geometry_of, in_coverage
from sim.radar.scan_cells import covered_cells, covered_cells_numpy
from sim.radar.scatterers import Scatterers, SensorState

CFG = RadarConfig()
D_SIN = np.deg2rad(CFG.azimuth_resolution_deg)
AT_ORIGIN = SensorState(0.0, np.eye(4), np.zeros(3), np.eye(4))  # sensor frame = world frame


def merged_all(config, keep_all, r, u, v, snr):
    """The cells of returns at range r (N,) along unit u (N, 3), Doppler v (N,), SNR (N,): the compiled
    merge of a scan at the origin (covered_cells), equal bit for bit to its numpy reference; with keep_all,
    every return covered."""
    n = len(r)
    sc = Scatterers(r[:, None] * u, v, snr, np.zeros(n, np.uint8), np.arange(n, dtype=np.int64))
    (keep, got), (keep_ref, want) = (
        covered_cells(config, AT_ORIGIN, sc),
        covered_cells_numpy(config, AT_ORIGIN, sc),
    )
    assert keep.tobytes() == keep_ref.tobytes()
    assert not keep_all or len(keep) == n
    for name in Cells.__dataclass_fields__:
        a, b = getattr(got, name), getattr(want, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name  # signed zeros and NaNs included
    return got


def merge(config, r, u, v, snr):
    """`merged_all` of returns that are all inside the coverage."""
    return merged_all(config, True, r, u, v, snr)


def two_targets(r0, az0, d_range, d_az, v=3.0):
    """Two returns (range, azimuth) apart by (d_range m, d_az rad), same elevation and Doppler."""
    r = np.array([r0, r0 + d_range])
    az = np.array([az0, az0 + d_az])
    u = directions_of(az, np.zeros(2))
    return r, u, np.full(2, v), np.array([100.0, 60.0])


@settings(max_examples=150, deadline=None)
@given(
    phase=st.floats(0.0, 1.0, exclude_max=True),
    frac=st.floats(0.0, 3.0),
    r0=st.floats(5.0, 250.0),
)
def test_returns_merge_iff_they_share_a_cell_and_never_when_a_cell_apart(phase, frac, r0):
    """Range separation `frac` cells at a random grid phase: same cell -> one detection, > 1 cell -> two."""
    start = (np.floor(r0 / CFG.range_resolution_m) + phase) * CFG.range_resolution_m
    r, u, v, snr = two_targets(start, 0.0, frac * CFG.range_resolution_m, 0.0)  # boresight: ranges exact
    assert np.all(np.linalg.norm(r[:, None] * u, axis=1) == r)
    cells = merge(CFG, r, u, v, snr)
    same = np.floor(r[0] / CFG.range_resolution_m) == np.floor(r[1] / CFG.range_resolution_m)
    assert len(cells) == (1 if same else 2)
    if frac > 1.0:
        assert len(cells) == 2
    if len(cells) == 1:  # power-weighted mean and summed power
        assert cells.range_m[0] == np.average(r, weights=snr)
        assert cells.snr[0] == snr.sum()
        assert cells.dominant[0] == 0


@settings(max_examples=150, deadline=None)
@given(sep=st.floats(0.0, 6.0), phase=st.floats(0.0, 1.0, exclude_max=True), r0=st.floats(10.0, 200.0))
def test_peak_search_merges_closer_than_one_cell_and_separates_beyond_two(sep, phase, r0):
    """Two targets side by side at the same range and speed, `sep` azimuth cells apart (in sin(az)).

    Closer than one cell they fall in the same or adjacent cells: one peak (one detection, the stronger).
    More than two cells apart they are never neighbours: two peaks.
    """
    s0 = (np.floor(0.1 / D_SIN) + phase) * D_SIN
    az = np.arcsin(np.array([s0, s0 + sep * D_SIN]))
    r = np.full(2, r0)
    u = directions_of(az, np.zeros(2))
    cells = merge(CFG, r, u, np.full(2, -4.0), np.array([100.0, 60.0]))
    peaks = local_maxima(cells.key, cells.snr)
    if sep < 1.0:
        assert peaks.sum() == 1
        assert cells.dominant[peaks][0] == 0  # the stronger survives
    elif sep > 2.0:
        assert peaks.sum() == 2


def test_local_maxima_match_a_brute_force_neighbourhood_search():
    rng = np.random.default_rng(1)
    for _ in range(30):
        n = int(rng.integers(2, 200))
        idx = np.column_stack(
            [rng.integers(0, 6, n), rng.integers(-3, 3, n), rng.integers(-1, 2, n), rng.integers(0, 8, n)]
        )
        idx = np.unique(idx, axis=0)
        keys = pack(idx)
        order = np.argsort(keys)
        keys, idx = keys[order], idx[order]
        power = rng.integers(0, 5, len(keys)).astype(float)  # many ties
        expected = np.ones(len(keys), bool)
        for i in range(len(keys)):
            for j in range(len(keys)):
                d = idx[j] - idx[i]
                neighbour = i != j and d[2] == 0 and np.all(np.abs(d[[0, 1, 3]]) <= 1)
                stronger = power[j] > power[i] or (power[j] == power[i] and keys[j] < keys[i])
                if neighbour and stronger:
                    expected[i] = False
        np.testing.assert_array_equal(local_maxima(keys, power), expected)
        np.testing.assert_array_equal(local_maxima_numpy(keys, power), expected)


def test_compiled_peak_search_equals_the_numpy_reference_on_dense_maps():
    # thousands of cells packed into a few range and azimuth cells (most have neighbours), ties in power
    rng = np.random.default_rng(5)
    for n in (2, 3, 50, 5000):
        idx = np.column_stack(
            [rng.integers(0, 10, n), rng.integers(-5, 5, n), rng.integers(0, 2, n), rng.integers(0, 20, n)]
        )
        keys = np.unique(pack(idx))
        power = rng.integers(0, 20, len(keys)).astype(float)
        expected = local_maxima_numpy(keys, power)
        np.testing.assert_array_equal(local_maxima(keys, power), expected)
    assert 0 < expected.sum() < 0.5 * len(keys)  # the dense map has both peaks and suppressed cells


def test_different_doppler_separates_returns_in_one_range_angle_cell():
    r, u, _, snr = two_targets(30.0, 0.0, 0.0, 0.0)
    v = np.array([2.0, 2.0 + 2.5 * CFG.doppler_resolution_mps])
    assert len(merge(CFG, r, u, v, snr)) == 2
    # Doppler cells are floor((v + v_max) / dv): two returns inside one cell merge, one either side of an
    # edge stay apart however close they are
    dv = CFG.doppler_resolution_mps
    edge = 40 * dv - CFG.v_max_mps  # a cell edge, with v_max + edge inside the unambiguous interval
    inside = np.array([edge + 0.3 * dv, edge + 0.7 * dv])
    cells = merge(CFG, r, u, inside, snr)
    assert len(cells) == 1 and np.isclose(
        cells.radial_velocity_mps[0], np.average(inside, weights=snr), rtol=1e-12
    )
    assert len(merge(CFG, r, u, np.array([edge - 0.01 * dv, edge + 0.01 * dv]), snr)) == 2


def test_azimuth_cells_widen_off_boresight_as_one_over_cos():
    """The cell is uniform in sin(az): 1.2 deg at boresight, ~1.70 deg at 45 deg (datasheet 1.68)."""
    for az_deg in (0.0, 45.0):
        az = np.deg2rad(az_deg + np.linspace(-3, 3, 60001))
        idx = cell_indices(CFG, np.full(len(az), 10.0), az, np.zeros(len(az)), np.zeros(len(az)))[:, 1]
        edges = az[1:][np.diff(idx) != 0]
        width = np.rad2deg(np.diff(edges))
        np.testing.assert_allclose(width, 1.2 / np.cos(0.5 * (edges[1:] + edges[:-1])), rtol=2e-3)
        centre = np.argmin(np.abs(0.5 * (edges[1:] + edges[:-1]) - np.deg2rad(az_deg)))
        assert abs(width[centre] - {0.0: 1.2, 45.0: 1.68}[az_deg]) < 0.03


@settings(max_examples=300, deadline=None)
@given(v=st.floats(-1000.0, 1000.0), v_max=st.floats(1.0, 100.0))
def test_aliasing_wraps_exactly_into_the_unambiguous_interval(v, v_max):
    m = float(alias(np.array([v]), v_max)[0])
    assert -v_max <= m < v_max + 1e-12
    k = (v - m) / (2 * v_max)
    assert abs(k - round(k)) < 1e-9
    if -v_max <= v < v_max:
        assert abs(m - v) < 1e-9


def test_accuracy_grows_at_low_snr_down_to_a_floor():
    f = accuracy_factor(CFG, np.array([1.0, 10.0, 100.0, 1e6]))
    assert np.all(np.diff(f) < 0)
    assert f[-1] == np.float64(np.sqrt(CFG.accuracy_floor**2 + 1 / (CFG.accuracy_k**2 * 2e6)))
    assert f[0] > 0.4


def test_coverage_applies_range_limits_fov_and_range_dependent_elevation():
    pts = np.array(
        [
            [100.0, 0.0, 100.0 * np.tan(np.deg2rad(10.0))],  # 10 deg up at 100 m: inside +-14
            [250.0, 0.0, 250.0 * np.tan(np.deg2rad(10.0))],  # at 250 m only +-7.1 deg
            [310.0, 0.0, 0.0],  # beyond max range
            [0.3, 0.0, 0.0],  # inside min range
            [10.0, 10.0 * np.tan(np.deg2rad(65.0)), 0.0],  # outside +-60 deg azimuth
            [10.0, 1.0, 0.0],
        ]
    )
    np.testing.assert_array_equal(
        in_coverage(CFG, geometry_of(pts)), [True, False, False, False, False, True]
    )


@settings(max_examples=15, deadline=None)
@given(sep_cells=st.one_of(st.floats(0.12, 0.45), st.floats(2.4, 3.5)), phase=st.floats(0.0, 1.0))
def test_side_by_side_targets_at_one_range_and_speed_merge_or_separate_end_to_end(sep_cells, phase):
    """Two small targets at 30 m moving alike, `sep_cells` azimuth cells apart (ray-cast, full pipeline):
    less than half a cell apart only the brighter one is reported; more than 2.4 cells apart both are."""
    from sim.motion import RigidMotion
    from sim.radar import scan_radar
    from sim.raycast import make_caster
    from sim.scene import SceneObject
    from tests.sim.radar.helpers import FRONT, box, oracle, rng_for, scene

    cfg = oracle(
        azimuth_fov_deg=6.0,
        fan_azimuth_step_deg=0.02,
        fan_elevations_deg=(-0.2, 0.0, 0.2),
        elevation_fov_deg=5.0,
        elevation_fov_far_deg=5.0,
        azimuth_loss_at_edge_db=0.0,
    )
    r = 30.0
    s0 = (phase - 0.5) * D_SIN
    az = np.arcsin(np.array([s0, s0 + sep_cells * D_SIN]))
    motion = RigidMotion((0.0, 0.0, 0.0), 0.0, (5.0, 0.0, 0.0))
    objs = []
    for k, (a, material) in enumerate(zip(az, ("car_paint", "clothing"), strict=True)):
        centre = (r * np.cos(a), r * np.sin(a), 0.5)
        objs.append(SceneObject(box((0.05, 0.05, 0.3), centre=centre, material=material), motion, k + 1))
    sc = scene(*objs)
    det = scan_radar(sc, make_caster(sc), FRONT, 0.0, cfg, rng_for())
    seen = set(det.source_instance[det.source_instance > 0].tolist())
    if sep_cells < 0.5:
        assert seen == {1}
    else:
        assert seen == {1, 2}


def test_compiled_cell_merge_of_crowded_cells_equals_the_numpy_reference_bit_for_bit():
    # many returns per cell (a few ranges and angles), equal SNRs (the dominant's tie-break), float sums
    rng = np.random.default_rng(9)
    n = 20000
    r = 20.0 + rng.integers(0, 30, n) * 0.07 + rng.random(n) * 1e-3
    az, el = rng.integers(-3, 4, n) * 0.01, rng.integers(-1, 2, n) * 0.02
    u = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    v = rng.integers(-5, 5, n) * 0.3 * CFG.doppler_resolution_mps
    snr = np.where(rng.random(n) < 0.5, rng.integers(1, 4, n).astype(float), rng.random(n) * 3.0)
    cells = merged_all(RadarConfig(prune_snr_db=-60.0), True, r, u, v, snr)  # asserts the bits
    assert len(cells) < n / 5  # cells hold several returns each
    assert cells.count.max() > 100


@numba.njit(cache=False)
def _packed(indices):  # pragma: no cover - compiled
    out = np.empty(len(indices), dtype=np.int64)
    for i in range(len(indices)):
        out[i] = pack_key(indices[i, 0], indices[i, 1], indices[i, 2], indices[i, 3])
    return out


def test_the_compiled_key_packing_is_the_numpy_packing_over_the_whole_index_ranges():
    rng = np.random.default_rng(4)
    n = 5000
    idx = np.column_stack(
        [
            rng.integers(0, CFG.range_bins, n),
            rng.integers(-(1 << 11), 1 << 11, n),  # the 12-bit signed azimuth and elevation fields, whole
            rng.integers(-(1 << 11), 1 << 11, n),
            rng.integers(0, CFG.doppler_bins, n),
        ]
    )
    lo, hi = -(1 << 11), (1 << 11) - 1
    idx[:2] = [[0, lo, lo, 0], [CFG.range_bins, hi, hi, CFG.doppler_bins - 1]]  # the extremes
    keys = pack(idx)
    np.testing.assert_array_equal(_packed(idx), keys)
    # the fields come back: range-major keys, each index in its own bits
    back = np.column_stack(
        [keys >> 41, ((keys >> 29) & 0xFFF) - (1 << 11), ((keys >> 17) & 0xFFF) - (1 << 11), keys & 0x1FFFF]
    )
    np.testing.assert_array_equal(back, idx)
