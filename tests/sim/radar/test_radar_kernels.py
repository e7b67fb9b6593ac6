"""The compiled per-point passes (sim.radar.kernels) equal their numpy references bit for bit: the range
spread on random patches (tilted and yaw-only spins, zero relative velocity, every piece count from 1 to the
cap), and the surface patches and range spread of every radar scan of library scenarios, with the scene's
own motion and with every object given a tilted spin."""

import numpy as np
import pytest

from scenarios.build import build
from scenarios.spec import parse_scenario, read_toml_document, resolve_scenario_path
from sim.radar import RadarConfig, simulate
from sim.radar.scatterers import (
    Kinematics,
    Scatterers,
    SensorState,
    SurfaceReturns,
    direct_scatterers,
    direct_scatterers_numpy,
    fan_of,
    surface_returns,
    surface_returns_numpy,
    surface_returns_rig,
)
from sim.raycast import make_caster
from sim.raycast.base import RayHits
from sim.rig import truckscenes_rig

CFG = RadarConfig(range_spread_max_subscatterers=6, prune_snr_db=3.0)


def _assert_same_bits(got: Scatterers | SurfaceReturns, want: Scatterers | SurfaceReturns) -> None:
    assert type(got) is type(want)
    for name in type(want).__dataclass_fields__:
        a, b = getattr(got, name), getattr(want, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert a.tobytes() == b.tobytes(), name  # signed zeros included


def _random_patches(rng: np.random.Generator, n: int, fan_size: int) -> SurfaceReturns:
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    r = rng.uniform(0.5, 250.0, n)
    velocity = rng.normal(0.0, 10.0, (n, 3))
    velocity[: n // 4] = [12.0, 0.5, 0.0]  # moving with the sensor: v - v_s = 0, v_r a signed zero
    return SurfaceReturns(
        ray=rng.integers(0, fan_size, n).astype(np.int32),
        range_m=r,
        position_m=r[:, None] * u,
        velocity_mps=velocity,
        normal=normal,
        cos_incidence=rng.uniform(0.0, 1.0, n),
        radar_class=np.ones(n, np.uint8),
        material=np.full(n, 4, np.int16),
        object_index=rng.integers(0, 3, n).astype(np.int32),
        instance_id=np.zeros(n, np.int32),
        rcs_m2=np.ones(n),
        snr=10.0 ** rng.uniform(0.0, 4.0, n),
        radial_velocity_mps=rng.normal(size=n),
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_spread_equals_numpy_on_random_patches(seed):
    rng = np.random.default_rng(seed)
    fan = fan_of(CFG)
    ret = _random_patches(rng, 3000, len(fan))
    kin = Kinematics(
        centre_m=rng.normal(size=(3, 3)),
        velocity_mps=rng.normal(size=(3, 3)),
        # static, yaw only, tilted (np.cross rows)
        angular_velocity_radps=np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -0.6], [0.05, -0.1, 0.3]]),
    )
    pose = np.eye(4)
    c, s = np.cos(0.7), np.sin(0.7)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = [1.0, -2.0, 0.8]
    state = SensorState(0.0, pose, np.array([12.0, 0.5, 0.0]), np.eye(4))
    got = direct_scatterers(CFG, fan, state, ret, kin)
    want = direct_scatterers_numpy(CFG, fan, state, ret, kin)
    pieces = np.bincount(want.parent, minlength=len(ret))
    assert set(np.unique(pieces)) == set(range(1, 7))  # every count from unsplit to the cap is exercised
    _assert_same_bits(got, want)
    _assert_same_bits(
        direct_scatterers(CFG, fan, state, ret.subset(np.flatnonzero(pieces == 1)), kin),
        direct_scatterers_numpy(CFG, fan, state, ret.subset(np.flatnonzero(pieces == 1)), kin),
    )  # no patch split: the patches as they are


@pytest.mark.parametrize("name", ["highway_convoy", "multipath_walls"])
def test_compiled_patches_and_spread_equal_numpy_on_library_scans(name, monkeypatch):
    scene = build(parse_scenario(read_toml_document(resolve_scenario_path(name)), name)).scene
    compared, compared_patches = [], []

    def tilted(kin):  # every object pitching and rolling as well: the np.cross rows
        omega = kin.angular_velocity_radps + np.array([0.02, -0.03, 0.1])
        return Kinematics(kin.centre_m, kin.velocity_mps, omega)

    def rig_patches(scene, config, fan, states, hits, kins, rain):  # all radars' patches in one pass
        f = len(fan)
        for tilt in (False, True):
            ks = [tilted(k) if tilt else k for k in kins]
            fused = surface_returns_rig(scene, config, fan, states, hits, ks, rain)
            for i, (state, k) in enumerate(zip(states, ks, strict=True)):
                one = RayHits(*(getattr(hits, n)[i * f : (i + 1) * f] for n in RayHits.__dataclass_fields__))
                want = surface_returns_numpy(scene, config, fan, state, one, k, rain)
                _assert_same_bits(fused[i], want)
                _assert_same_bits(surface_returns(scene, config, fan, state, one, k, rain), want)  # one scan
                compared_patches.append(len(fused[i]))
        return surface_returns_rig(scene, config, fan, states, hits, kins, rain)

    def spread(config, fan, state, ret, kin):
        for k in (kin, tilted(kin)):
            _assert_same_bits(
                direct_scatterers(config, fan, state, ret, k),
                direct_scatterers_numpy(config, fan, state, ret, k),
            )
        compared.append(len(ret))
        return direct_scatterers(config, fan, state, ret, kin)

    monkeypatch.setattr(simulate, "direct_scatterers", spread)
    monkeypatch.setattr(simulate, "surface_returns_rig", rig_patches)
    rig = truckscenes_rig()
    simulate.simulate_radars(
        scene, make_caster(scene), rig, 0.0, RadarConfig(), lambda i, s: np.random.default_rng([1, i, s])
    )
    assert len(compared) == len(rig.radars) and sum(compared) > 1000
    assert len(compared_patches) == 2 * len(rig.radars) and sum(compared_patches) > 1000
