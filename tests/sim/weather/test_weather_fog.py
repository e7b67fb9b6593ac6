"""Fog soft-target return (Hahner et al.): the near-range shell, its tabulation, and fog in a sweep."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from dogflow.frame import ClutterKind
from sim.weather import Weather, WeatherModel, extinction
from sim.weather.fog import fog_response, soft_return
from sim.weather.particles import detection_threshold
from tests.sim.weather.weather_synth import SPEC, detected_clutter, returns_in

MODEL = WeatherModel()
THR = detection_threshold(SPEC)


def reference_soft_return(r0: float, alpha: float, beta: float, model: WeatherModel, hard: float = math.inf):
    """Independent quadrature of the pulse integral in Hahner's form (time over the pulse, leading edge)."""
    tau = model.pulse_half_power_s
    c = 299_792_458.0
    leading_edge = r0 + c * tau / 2  # the sensor reports the echo's peak

    def integrand(t):
        r = leading_edge - c * t / 2
        if r <= model.overlap_start_m or r >= hard:
            return 0.0
        xi = min((r - model.overlap_start_m) / (model.overlap_full_m - model.overlap_start_m), 1.0)
        return math.sin(math.pi * t / (2 * tau)) ** 2 * xi * math.exp(-2 * alpha * r) / r**2

    breaks = [2 * (leading_edge - x) / c for x in (model.overlap_full_m, model.overlap_start_m, hard)]
    value, _ = quad(integrand, 0.0, 2 * tau, points=[b for b in breaks if 0 < b < 2 * tau], limit=200)
    # c dt / 2 = dr; a fog slice dr returns beta dr per steradian, a Lambertian plate rho / pi
    return model.near_field_coupling * math.pi * beta * value * c / 2 / THR


@pytest.mark.parametrize("r0", [1.2, 1.6, 2.5, 4.0])
def test_soft_return_equals_the_pulse_integral(r0):
    alpha, beta = 0.03, 0.046 * 0.03 / math.log(20)
    got = soft_return(np.array([r0]), alpha, beta, THR, MODEL)[0]
    assert got == pytest.approx(reference_soft_return(r0, alpha, beta, MODEL), rel=2e-3)
    truncated = soft_return(np.array([r0]), alpha, beta, THR, MODEL, hard_range_m=2.0)[0]
    assert truncated == pytest.approx(
        reference_soft_return(r0, alpha, beta, MODEL, hard=2.0), rel=5e-3, abs=1e-9
    )


@pytest.mark.parametrize("visibility_m", [15.0, 50.0, 100.0, 300.0, 600.0])
def test_the_fog_shell_peaks_at_1_5_to_1_7_m(visibility_m):
    e = extinction(Weather(fog_visibility_m=visibility_m))
    r0 = np.arange(0.9, 8.0, 0.01)
    curve = soft_return(r0, e.total_per_m, e.fog_backscatter_per_m_sr, THR, MODEL)
    assert 1.5 <= r0[np.argmax(curve)] <= 1.72
    table = fog_response(e.total_per_m, e.fog_backscatter_per_m_sr, THR, MODEL)
    assert table.full_peak_range_m == pytest.approx(r0[np.argmax(curve)], abs=0.011)
    assert table.full_power_ratio == pytest.approx(curve.max(), rel=5e-3)


def test_fog_return_scales_with_backscatter_and_coupling_and_stops_at_the_hard_target():
    e = extinction(Weather(fog_visibility_m=50.0))
    a = fog_response(e.total_per_m, e.fog_backscatter_per_m_sr, THR, MODEL)
    b = fog_response(e.total_per_m, 2 * e.fog_backscatter_per_m_sr, THR, MODEL)
    half = fog_response(
        e.total_per_m, e.fog_backscatter_per_m_sr, THR, WeatherModel(near_field_coupling=0.005)
    )
    assert b.full_power_ratio == pytest.approx(2 * a.full_power_ratio)
    assert half.full_power_ratio == pytest.approx(0.5 * a.full_power_ratio)
    p = a.power_ratio_at(np.array([0.5, 1.2, 2.0, 10.0, np.inf]))
    assert p[0] == 0.0  # hard target inside the blind zone: no fog in front of it
    assert p[1] < p[2] < p[3] == p[4] == pytest.approx(a.full_power_ratio)
    direct = soft_return(
        np.arange(0.9, 6.0, 0.01), e.total_per_m, e.fog_backscatter_per_m_sr, THR, MODEL, 1.2
    )
    assert p[1] == pytest.approx(direct.max(), rel=0.02)


def test_dense_fog_replaces_sky_beams_by_a_shell_of_low_intensity_points():
    kind, range_m, intensity = detected_clutter(Weather(fog_visibility_m=50.0), 20_000)
    assert len(kind) > 19_000 and np.all(kind == ClutterKind.FOG)  # almost every beam
    counts, edges = np.histogram(range_m, np.arange(1.0, 3.0, 0.05))
    assert 1.5 <= edges[np.argmax(counts)] <= 1.7
    assert np.mean(intensity < 0.008) > 0.99


def test_light_fog_gives_no_shell_and_the_shell_fades_with_visibility():
    counts = [len(detected_clutter(Weather(fog_visibility_m=v), 20_000)[0]) for v in (2000.0, 500.0, 200.0)]
    assert counts[0] < 20 and counts[0] < counts[1] < counts[2]


def test_strongest_return_keeps_bright_targets_and_loses_dark_far_ones_to_fog():
    fog = Weather(fog_visibility_m=50.0)
    near_bright = returns_in(fog, 2000, range_m=10.0, reflectivity=0.6)
    assert np.all(near_bright.clutter_kind == 0) and np.all(near_bright.object_index == 0)
    far_dark = returns_in(fog, 2000, range_m=25.0, reflectivity=0.1)
    assert np.all(far_dark.clutter_kind == ClutterKind.FOG) and np.all(far_dark.object_index == -1)
    # last return: the hard target when it is above the threshold, even though fog is stronger
    last = returns_in(Weather(fog_visibility_m=50.0, clutter_return="last"), 2000, range_m=25.0)
    assert np.all(last.clutter_kind == 0) and np.all(last.power_ratio >= 1.0)
