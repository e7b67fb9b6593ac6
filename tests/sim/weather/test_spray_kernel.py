"""The compiled spray kernel (sim.weather.spray_kernel) against the numpy reference path of
sim.weather.spray: bit-identical per-beam sums, echo cells (entries, depths, droplet sizes, echo
decisions), echoes, returns and random draws, on hand-built beams (across, along and up the tracks, sky
beams, beams from inside the plume) and on the beams of simulated sweeps in spray and in lifted snow."""

import dataclasses

import numpy as np
import pytest

from sim.lidar import LidarRays, sweep_rays
from sim.motion import RigidMotion
from sim.rig import minimal_rig
from sim.scene import SceneObject
from sim.simulate import SimConfig, Simulator
from sim.weather import Weather
from sim.weather.extinction import extinction
from sim.weather.spray import (
    ECHO_PARTS,
    SprayOnBeams,
    _sweep_compiled,
    _sweep_numpy,
    part_edges,
    plume_returns,
    plumes_by_source,
    profile_echo,
    track_plumes,
)
from sim.weather.surface import SurfaceModel
from tests.sim.scenes import box_asset, plane_asset, scene_of

SPEC = minimal_rig().lidars[0].spec
TRUCK, CAR = 25, 1  # AV2 TRUCK, REGULAR_VEHICLE
FIELDS = ("ray", "range_m", "optical_depth", "power_ratio", "intensity", "kind", "source")


def convoy(weather: Weather, seed: int = 0) -> Simulator:
    """The lidar among a truck 14 m ahead, a car beside it and a truck behind, all at 22 m/s."""
    objects = [SceneObject(plane_asset(half=2000.0), None, 0)]
    for k, (x, y, category, lwh) in enumerate(
        [
            (14.0, 0.0, TRUCK, (12.0, 2.5, 3.8)),
            (2.0, 3.6, CAR, (4.5, 1.8, 1.5)),
            (-25.0, 0.0, TRUCK, (12, 2.5, 3.8)),
        ]
    ):
        body = box_asset(lwh=lwh, centre=(0.0, 0.0, lwh[2] / 2), category=category)
        motion = RigidMotion(position_m=(x, y, 0.0), velocity_body_mps=(22.0, 0.0, 0.0))
        objects.append(SceneObject(body, motion, k + 1))
    scene = scene_of(*objects, ego=RigidMotion(velocity_body_mps=(22.0, 0.0, 0.0)))
    return Simulator(scene, minimal_rig().with_lidar_columns(0.25), seed, SimConfig(weather=weather))


RAIN = Weather(
    rain_rate_mmph=25.0,
    water_film_mm=3.0,
    spray=True,
    surface=dataclasses.replace(SurfaceModel(), spray_fraction=0.05),
)
SNOW = Weather(snowfall_rate_mmph=2.0, road_snow_cover=1.0, spray=True)


def both_paths(sim: Simulator, rays: LidarRays, limit_m: np.ndarray, seed: int = 5):
    """plume_returns by the numpy and the compiled path from one Generator state, and the states after."""
    w = sim.config.weather
    tracks = track_plumes(sim.scene, w, float(rays.times_s[0]))
    assert tracks
    out = []
    for compiled in (False, True):
        rng = np.random.default_rng(seed)
        parts = plume_returns(
            SPEC, w, tracks, sim.scene, rays, limit_m, extinction(w).total_per_m, rng, compiled
        )
        out.append((parts, rng.bit_generator.state))
    return out


def assert_identical(paths) -> None:
    (a, state_a), (b, state_b) = paths
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert state_a == state_b  # the same number of draws from the Generator


def hand_built_beams(n: int = 3000) -> tuple[LidarRays, np.ndarray]:
    """Beams from the lidar's place (0, 0, 1.9) and from behind the trucks: random directions, plus beams
    along x (along the tracks), across (d_x = 0), straight up and back down; a third see the sky."""
    rng = np.random.default_rng(11)
    d = rng.normal(0.0, 1.0, (n, 3))
    d[:, 2] *= 0.2
    d[:50] = [1.0, 0.0, 0.0]
    d[50:100] = [0.0, 1.0, 0.0]
    d[100:120] = [0.0, 0.0, 1.0]
    d[120:140] = [-1.0, 0.0, -0.05]
    d /= np.linalg.norm(d, axis=1)[:, None]
    o = np.tile([0.0, 0.0, 1.9], (n, 1))
    o[n // 2 :] = np.column_stack(
        [rng.uniform(-60, 10, n - n // 2), rng.uniform(-5, 5, n - n // 2), rng.uniform(0.3, 3.5, n - n // 2)]
    )
    limit = rng.uniform(1.0, 90.0, n)
    limit[rng.random(n) < 0.33] = np.inf
    times = np.sort(rng.uniform(0.0, 0.1, n))
    return LidarRays(o, d, times, np.zeros(n, np.int16)), limit


@pytest.mark.parametrize("weather", [RAIN, SNOW], ids=["spray", "snow"])
def test_compiled_returns_and_draws_equal_the_numpy_path_on_hand_built_beams(weather):
    sim = convoy(weather)
    rays, limit = hand_built_beams()
    paths = both_paths(sim, rays, limit)
    assert len(paths[0][0].ray) > 1000 and (paths[0][0].power_ratio > 0).any()  # occluders and echoes
    assert_identical(paths)


@pytest.mark.parametrize("weather", [RAIN, SNOW], ids=["spray", "snow"])
def test_compiled_returns_and_draws_equal_the_numpy_path_on_a_simulated_sweep(weather):
    sim = convoy(weather)
    mounted = sim.rig.lidars[0]
    rays = sweep_rays(mounted, sim.scene.ego, sim.frame_time_s(1), sim.config.timing)
    hits = sim.caster.cast(rays.origins_m, rays.directions, rays.times_s, mounted.spec.max_range_m)
    paths = both_paths(sim, rays, hits.distance_m)
    assert len(paths[0][0].ray) > 1000
    assert_identical(paths)


@pytest.mark.parametrize("weather", [RAIN, SNOW], ids=["spray", "snow"])
def test_compiled_sweep_equals_the_numpy_reference_field_by_field(weather):
    sim = convoy(weather)
    rays, limit = hand_built_beams()
    tracks = track_plumes(sim.scene, weather, 0.0)
    plumes, sources = plumes_by_source(tracks)
    found = [
        find(SPEC, weather, plumes, sim.scene, sources, rays, limit)
        for find in (_sweep_numpy, _sweep_compiled)
    ]
    for name in SprayOnBeams.__dataclass_fields__:
        x, y = getattr(found[0], name), getattr(found[1], name)
        assert x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    a = found[0]
    assert a.hard.sum() > 500 and (a.rest_depth > 0).any() and len(a.echo_rows) > 100
    assert (a.echo_counts > 0).sum() >= 2  # echo cells of several plumes, plume by plume


def test_compiled_peak_echo_equals_the_numpy_reference():
    rng = np.random.default_rng(4)
    start = rng.uniform(1.0, 15.0, 500)
    edges = part_edges(start, start + rng.uniform(0.5, 6.0, 500), ECHO_PARTS)
    parts = rng.exponential(0.05, (500, ECHO_PARTS)) * (rng.random((500, ECHO_PARTS)) < 0.7)
    front = rng.exponential(0.1, 500)
    species, model = RAIN.surface.spray, RAIN.model
    echoes = [profile_echo(model, species, edges, parts, front, 1e-3, compiled) for compiled in (False, True)]
    for x, y in zip(echoes[0], echoes[1], strict=True):
        np.testing.assert_array_equal(x, y)
    assert np.all(echoes[0][0] > 0)
