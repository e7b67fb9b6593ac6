"""The per-beam competition: clear weather untouched, attenuated hard targets, strongest / last, seeds."""

import dataclasses

import numpy as np
import pytest

from dogflow.frame import ClutterKind
from sim.lidar import detect, hard_target_returns
from sim.weather import CLEAR, Weather, apply_lidar_weather, extinction, two_way_transmission
from tests.sim.weather.weather_synth import SPEC, hits, rays, returns_in


def test_clear_weather_returns_exactly_the_hard_target_returns_and_draws_nothing():
    n = 1000
    h = hits(n, 40.0, 0.7)
    refl = np.full(n, 0.3)
    rng = np.random.default_rng(1)
    state = rng.bit_generator.state
    got = apply_lidar_weather(SPEC, CLEAR, rays(n), h, refl, rng)
    want = hard_target_returns(SPEC, h, refl)
    for field in ("range_m", "power_ratio", "intensity", "object_index", "clutter_kind"):
        np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
    assert rng.bit_generator.state == state
    assert not np.any(got.clutter_kind)


@pytest.mark.parametrize("visibility_m", [1000.0, 200.0])
def test_hard_targets_are_attenuated_by_exp_minus_two_alpha_r(visibility_m):
    weather = Weather(fog_visibility_m=visibility_m)
    n, range_m, rho = 500, 60.0, 0.3
    ret = returns_in(weather, n, range_m, reflectivity=rho)
    t = two_way_transmission(extinction(weather).total_per_m, range_m)
    np.testing.assert_allclose(ret.intensity, rho * t, rtol=1e-12)
    clear = hard_target_returns(SPEC, hits(n, range_m), np.full(n, rho))
    np.testing.assert_allclose(ret.power_ratio, clear.power_ratio * t, rtol=1e-12)
    assert np.all(ret.object_index == 0) and not np.any(ret.clutter_kind)


def test_dark_and_far_targets_vanish_first():
    spec = dataclasses.replace(SPEC, dropout_probability=0.0)

    def detected(weather, rho, range_m):
        """Fraction of beams whose hard target is detected (a fog return replacing it does not count)."""
        ret = returns_in(weather, 4000, range_m, reflectivity=rho)
        return (detect(spec, ret, np.random.default_rng(0)).detected & (ret.clutter_kind == 0)).mean()

    fog = Weather(fog_visibility_m=300.0)  # alpha = 0.01 / m
    assert detected(CLEAR, 0.05, 90.0) > 0.99  # a dark target at 90 m: +4 dB in clear air
    assert detected(fog, 0.05, 90.0) < 0.01  # -3.9 dB in fog
    assert detected(fog, 0.6, 90.0) > 0.99  # a bright one survives
    assert detected(fog, 0.6, 150.0) < 0.5  # and fades further out


def test_rain_hard_returns_keep_their_object_and_clutter_takes_object_minus_one():
    ret = returns_in(Weather(rain_rate_mmph=100.0), 50_000, range_m=30.0)
    clutter = ret.clutter_kind != 0
    assert np.all(ret.object_index[clutter] == -1) and np.all(ret.clutter_kind[clutter] == ClutterKind.RAIN)
    assert np.all(ret.object_index[~clutter] == 0)
    assert np.all(ret.range_m[clutter] < 30.0)  # drops are in front of the target


def test_last_return_reports_the_hard_target_behind_rain_and_snow():
    """A weak but detectable target (P / P_threshold ~ 2-10) behind drops / flakes that are stronger still."""
    for base, range_m in ((Weather(rain_rate_mmph=200.0), 60.0), (Weather(snowfall_rate_mmph=2.5), 25.0)):
        strongest = returns_in(base, 50_000, range_m=range_m, reflectivity=0.05)
        last = returns_in(
            dataclasses.replace(base, clutter_return="last"), 50_000, range_m=range_m, reflectivity=0.05
        )
        assert (strongest.clutter_kind != 0).sum() > 10
        switched = (strongest.clutter_kind != 0) & (last.clutter_kind == 0)
        assert switched.sum() > 10
        assert np.all(last.power_ratio[switched] >= 1.0) and np.all(last.object_index[switched] == 0)
        assert np.all(
            last.power_ratio[switched] < strongest.power_ratio[switched]
        )  # the clutter was stronger
        assert (last.clutter_kind != 0).sum() < (strongest.clutter_kind != 0).sum() / 2


def test_same_seed_same_clutter_other_seed_other_clutter():
    weather = Weather(fog_visibility_m=400.0, rain_rate_mmph=50.0, snowfall_rate_mmph=1.0)
    a, b, c = (returns_in(weather, 20_000, seed=s) for s in (7, 7, 8))
    for field in ("range_m", "power_ratio", "intensity", "object_index", "clutter_kind"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert not np.array_equal(a.range_m, c.range_m)
    kinds = set(np.unique(a.clutter_kind).tolist())
    assert {ClutterKind.FOG, ClutterKind.RAIN, ClutterKind.SNOW} <= kinds  # a combination gives all three
