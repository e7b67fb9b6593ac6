"""Extinction of fog, rain and snow against the formulas and the reference tables."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from sim.weather import Weather, WeatherModel, extinction, two_way_transmission
from sim.weather.extinction import (
    fog_backscatter_per_m_sr,
    fog_extinction_per_m,
    one_way_db_per_km,
    rain_extinction_per_m,
    snow_distribution,
    snow_extinction_per_m,
)

MODEL = WeatherModel()


@pytest.mark.parametrize(("alpha", "range_m"), [(0.0, 100.0), (0.003, 50.0), (0.06, 10.0), (0.2, 1.5)])
def test_two_way_transmission_is_exp_minus_two_alpha_r(alpha, range_m):
    assert two_way_transmission(alpha, range_m) == pytest.approx(math.exp(-2 * alpha * range_m), rel=1e-12)
    r = np.linspace(0, 200, 11)
    np.testing.assert_allclose(two_way_transmission(alpha, r), np.exp(-2 * alpha * r), rtol=1e-12)


@pytest.mark.parametrize(("visibility_m", "expected"), [(1000, 0.74), (200, 0.22), (100, 0.05), (50, 0.003)])
def test_fog_two_way_transmission_to_50_m_matches_the_reference_table(visibility_m, expected):
    alpha = extinction(Weather(fog_visibility_m=visibility_m)).fog_per_m
    assert two_way_transmission(alpha, 50.0) == pytest.approx(expected, abs=max(0.01, 0.2 * expected))
    assert alpha == pytest.approx(math.log(20) / visibility_m)  # MOR: 5 % transmission over V


def test_visibility_conventions_differ_by_ln50_over_ln20():
    mor = fog_extinction_per_m(100.0, "mor")
    kosch = fog_extinction_per_m(100.0, "koschmieder")
    assert kosch / mor == pytest.approx(1.306, abs=1e-3)
    assert kosch == pytest.approx(3.912 / 100.0, rel=1e-4)
    assert math.exp(-mor * 100.0) == pytest.approx(0.05)  # one way over V: 5 % left
    assert fog_extinction_per_m(math.inf) == 0.0


def test_fog_backscatter_is_0_046_over_mor_whatever_the_convention():
    for convention in ("mor", "koschmieder"):
        alpha = fog_extinction_per_m(80.0, convention)
        mor = math.log(20) / alpha
        assert fog_backscatter_per_m_sr(alpha, MODEL) == pytest.approx(0.046 / mor)


@pytest.mark.parametrize(
    ("rate", "db_per_km"), [(1, 1.6), (5, 4.4), (10, 6.8), (25, 12.0), (50, 18.6), (100, 28.8)]
)
def test_rain_extinction_follows_the_marshall_palmer_fit_and_table(rate, db_per_km):
    alpha = rain_extinction_per_m(rate, MODEL)
    assert alpha * 1e3 == pytest.approx(0.36 * rate**0.63, rel=0.03)
    assert one_way_db_per_km(alpha) == pytest.approx(db_per_km, rel=0.04)


def test_rain_extinction_closed_form_equals_the_quadrature_of_the_size_distribution():
    rate = 12.0
    lam = 4.1 * rate**-0.21
    integral, _ = quad(lambda d: d**2 * 8000.0 * math.exp(-lam * d), 0.1, 6.0)
    assert rain_extinction_per_m(rate, MODEL) == pytest.approx(math.pi / 4 * 2.0 * integral * 1e-6, rel=1e-9)


def test_snow_flakes_conserve_mass_and_reach_about_2_cm():
    dist = snow_distribution(1.0, MODEL)
    melted = np.array([0.5, 1.0, 2.0, 4.0])
    flake = dist.optical_mm(melted)
    density = 0.17 / flake  # Holroyd 1971, g/cm^3
    np.testing.assert_allclose(density * flake**3, melted**3, rtol=1e-12)  # same mass as the melted drop
    assert 18.0 < flake[-1] < 21.0
    np.testing.assert_allclose(dist.sampling_mm(flake), melted, rtol=1e-12)
    assert dist.optical_mm(np.array([0.05]))[0] == pytest.approx(0.05)  # never smaller than the melted drop


def test_snow_extinction_equals_the_quadrature_and_gives_plausible_visibilities():
    rate = 1.0
    dist = snow_distribution(rate, MODEL)
    integral, _ = quad(lambda d: dist.optical_mm(np.array([d]))[0] ** 2 * dist.density(np.array([d]))[0],
                       0.05, 4.0, points=[0.17])  # fmt: skip
    alpha = snow_extinction_per_m(rate, MODEL)
    assert alpha == pytest.approx(math.pi / 4 * 2.0 * integral * 1e-6, rel=1e-4)
    # heavy snow (2.5 mm/h w.e.) is a visibility of ~100-200 m, light snow (0.5) several hundred metres
    assert 100.0 < math.log(20) / snow_extinction_per_m(2.5, MODEL) < 200.0
    assert 400.0 < math.log(20) / snow_extinction_per_m(0.5, MODEL) < 1000.0


@settings(max_examples=40, deadline=None)
@given(st.floats(0.1, 299.0), st.floats(1.01, 3.0))
def test_rain_extinction_grows_with_rate(rate, factor):
    assert rain_extinction_per_m(min(rate * factor, 300.0), MODEL) > rain_extinction_per_m(rate, MODEL)


def test_combined_extinction_adds_the_causes():
    e = extinction(Weather(fog_visibility_m=300.0, rain_rate_mmph=5.0, snowfall_rate_mmph=0.5))
    assert e.total_per_m == pytest.approx(e.fog_per_m + e.rain_per_m + e.snow_per_m)
    assert e.fog_per_m > 0 and e.rain_per_m > 0 and e.snow_per_m > 0
