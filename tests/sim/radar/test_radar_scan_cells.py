"""The compiled coverage and cell merge of a scan (sim.radar.scan_cells) equals its numpy reference bit for
bit, the radix order equals numpy's stable argsort, the libm functions the kernels use equal numpy's here,
and the whole rig's scans through the compiled stages (simulate.USE_COMPILED) equal the numpy references'."""

import numba
import numpy as np
import pytest

from scenarios.build import build
from scenarios.spec import parse_scenario, read_toml_document, resolve_scenario_path
from sim.motion import RigidMotion
from sim.radar import RadarConfig, simulate
from sim.radar.cells import Cells
from sim.radar.scan_cells import AZIMUTH_EDGE, covered_cells, covered_cells_numpy, radix_order
from sim.radar.scatterers import Scatterers, kinematics_at, sensor_state, sensor_states
from sim.raycast import make_caster
from sim.rig import truckscenes_rig


def _same_bits(a: np.ndarray, b: np.ndarray, name: str) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape, name
    assert a.tobytes() == b.tobytes(), name  # signed zeros and NaN payloads included


@numba.njit(cache=False)
def _libm(x, y):  # pragma: no cover - compiled
    out = np.empty((5, len(x)))
    for i in range(len(x)):
        out[0, i] = np.sqrt(abs(x[i]))
        out[1, i] = np.hypot(x[i], y[i])
        out[2, i] = np.fmod(x[i], y[i])
        out[3, i] = np.sin(x[i])
        out[4, i] = np.cos(x[i])
    return out


def test_numbas_sqrt_hypot_fmod_sin_and_cos_equal_numpys_on_large_random_arrays():
    # the kernels take these from numba; arctan2 and arcsin stay numpy's (its SIMD loops differ in the last
    # bit)
    rng = np.random.default_rng(3)
    x = rng.uniform(-1.0, 1.0, 1_000_003) * 10.0 ** rng.uniform(-8, 3, 1_000_003)  # angles to +-1000 rad
    y = rng.uniform(-1.0, 1.0, 1_000_003) * 10.0 ** rng.uniform(-8, 3, 1_000_003)
    got = _libm(x, y)
    wanted = (np.sqrt(np.abs(x)), np.hypot(x, y), np.fmod(x, y), np.sin(x), np.cos(x))
    for row, want in enumerate(wanted):
        _same_bits(got[row], want, ("sqrt", "hypot", "fmod", "sin", "cos")[row])


def test_radix_order_is_numpys_stable_argsort_across_the_whole_int64_range():
    rng = np.random.default_rng(5)
    cases = [
        np.zeros(0, np.int64),
        np.array([7], np.int64),
        np.array([-5, 3, np.iinfo(np.int64).min, np.iinfo(np.int64).max, 0, 3, -5], np.int64),
        rng.integers(np.iinfo(np.int64).min, np.iinfo(np.int64).max, 5000),
        rng.integers(0, 40, 5000) << 41,  # many ties, one busy digit
        np.full(100, 12345, np.int64),
    ]
    for keys in cases:
        np.testing.assert_array_equal(radix_order(keys), np.argsort(keys, kind="stable"))


def _scatterers(rng: np.random.Generator, n: int, cfg: RadarConfig) -> Scatterers:
    # points over and beyond the FoV and range limits, on cell edges, Doppler beyond +-v_max, equal SNRs
    r = np.concatenate([rng.uniform(0.0, cfg.max_range_m * 1.1, n - 200), np.full(200, 30.0)])
    r[:100] = rng.integers(1, 400, 100) * cfg.range_resolution_m  # exact range-cell edges
    az = rng.uniform(-1.3, 1.3, n)
    el = rng.uniform(-0.4, 0.4, n)
    az[-200:] = rng.integers(-3, 4, 200) * 0.01  # crowded cells
    el[-200:] = 0.0
    az[100:300] = np.arcsin(rng.integers(-40, 41, 200) * np.deg2rad(cfg.azimuth_resolution_deg))  # az edges
    u = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    snr = np.where(rng.random(n) < 0.3, 2.0, 10.0 ** rng.uniform(-1.0, 4.0, n))
    v = rng.uniform(-3.0, 3.0, n) * cfg.v_max_mps
    v[:50] = cfg.v_max_mps  # aliasing edges: +v_max, -v_max, 0 (signed zeros of the remainder)
    v[50:100] = -cfg.v_max_mps
    return Scatterers(r[:, None] * u, v, snr, np.zeros(n, np.uint8), np.arange(n, dtype=np.int64))


@pytest.mark.parametrize(
    "cfg",
    [
        RadarConfig(),
        RadarConfig(blind_sectors_deg=((-50.0, -40.0), (10.0, 12.0)), prune_snr_db=3.0),
    ],
)
def test_compiled_covered_cells_equal_the_numpy_reference_bit_for_bit(cfg):
    scene = build(parse_scenario(read_toml_document(resolve_scenario_path("highway_convoy")), "x")).scene
    state = sensor_state(scene.ego, truckscenes_rig().radars[0], 0.05)
    sc = _scatterers(np.random.default_rng(11), 20000, cfg)
    world = Scatterers(
        sc.position_m @ state.world_R_sensor.T + state.position_m,
        *(sc.radial_velocity_mps, sc.snr),
        sc.origin,
        sc.parent,
    )
    (keep, got), (keep_ref, want) = covered_cells(cfg, state, world), covered_cells_numpy(cfg, state, world)
    _same_bits(keep, keep_ref, "keep")
    assert 0 < len(keep) < len(sc)  # some rows outside the coverage or pruned
    assert len(want) < len(keep)  # cells merge several returns
    for name in Cells.__dataclass_fields__:
        _same_bits(getattr(got, name), getattr(want, name), name)
    u = state.to_sensor(world.position_m)[keep]
    q = u[:, 1] / np.hypot(u[:, 0], u[:, 1]) / np.deg2rad(cfg.azimuth_resolution_deg)
    assert np.count_nonzero(np.abs(q - np.round(q)) < AZIMUTH_EDGE) > 50  # the exact hypot path taken
    none = world.subset(np.zeros(0, np.int64))
    beyond = world.subset(np.flatnonzero(np.linalg.norm(sc.position_m, axis=1) > cfg.max_range_m))
    for sub in (none, beyond):  # no scatterers; scatterers but none covered
        (keep, got), (keep_ref, want) = covered_cells(cfg, state, sub), covered_cells_numpy(cfg, state, sub)
        _same_bits(keep, keep_ref, "keep")
        assert len(want) == 0
        for name in Cells.__dataclass_fields__:
            _same_bits(getattr(got, name), getattr(want, name), name)
    assert len(beyond) > 100


@pytest.mark.parametrize("name", ["highway_convoy", "multipath_walls"])
@pytest.mark.parametrize("rain_mmph", [0.0, 10.0])
def test_the_rigs_scans_through_the_compiled_stages_equal_the_numpy_references(name, rain_mmph, monkeypatch):
    scene = build(parse_scenario(read_toml_document(resolve_scenario_path(name)), name)).scene
    caster, rig = make_caster(scene), truckscenes_rig()
    scans = []
    for compiled in (True, False):
        monkeypatch.setattr(simulate, "USE_COMPILED", compiled)
        scans.append(
            simulate.rig_scans(
                scene,
                caster,
                rig,
                0.1,
                RadarConfig(),
                lambda i, s: np.random.default_rng([2, i, s]),
                rain_mmph,
            )
        )
    assert sum(len(s) for s in scans[1]) > 1000
    for got, want in zip(*scans, strict=True):
        for field in simulate.RadarDetections.__dataclass_fields__:
            a, b = getattr(got, field), getattr(want, field)
            if isinstance(b, np.ndarray):
                _same_bits(a, b, field)
            else:
                assert a == b, field


@pytest.mark.parametrize(
    "ego",
    [
        build(parse_scenario(read_toml_document(resolve_scenario_path("highway_convoy")), "c")).scene.ego,
        RigidMotion((3.0, -2.0, 0.0), 0.3, (15.0, 0.0, 0.0), 0.2, -1.0),  # turning and braking
    ],
)
def test_the_rigs_sensor_states_from_one_motion_call_equal_each_radars_own(ego):
    radars = truckscenes_rig().radars
    times = [0.013 * i + 0.4 for i in range(len(radars))]  # a different scan time per radar
    for got, radar, t in zip(sensor_states(ego, radars, times), radars, times, strict=True):
        want = sensor_state(ego, radar, t)
        assert got.scan_time_s == want.scan_time_s
        for field in ("world_T_sensor", "velocity_mps", "world_T_ego"):
            _same_bits(getattr(got, field), getattr(want, field), field)
        assert np.linalg.norm(want.velocity_mps) > 1.0  # a moving ego


def test_kinematics_of_the_hit_objects_only_equal_the_full_rows_there_and_are_never_read_elsewhere():
    """The compiled rig computes the motion of the objects its rays hit only: those rows equal the full
    kinematics bit for bit, the skipped moving objects (highway_convoy has some no radar sees, so the rig
    test above runs through the skip) are zero and no ray hit them."""
    scene = build(parse_scenario(read_toml_document(resolve_scenario_path("highway_convoy")), "c")).scene
    rig, cfg = truckscenes_rig(), RadarConfig()
    rays = simulate.rig_rays(scene, rig, 0.1, [cfg] * len(rig.radars))
    hits = simulate.cast_fans(make_caster(scene), rays)
    hit = np.unique(hits.object_index[hits.hit])
    times = np.array([st.scan_time_s for st in rays.states])
    skipped = sorted(set(scene.moving_indices) - set(hit.tolist()))
    assert skipped and set(hit.tolist()) & set(scene.moving_indices)  # both kinds of moving object
    for full, part in zip(kinematics_at(scene, times), kinematics_at(scene, times, hit), strict=True):
        for field in ("centre_m", "velocity_mps", "angular_velocity_radps"):
            a, b = getattr(part, field), getattr(full, field)
            _same_bits(a[hit], b[hit], field)
            assert not a[skipped].any(), field
        assert np.abs(full.centre_m[skipped]).sum(axis=1).all()  # the skipped rows are real motion in full
