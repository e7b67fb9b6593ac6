"""The two samplers of rain clutter draw the same law: each live cell alarms independently with probability
p_i = E_X[max(P(c_i X, c_ref_i) - P_fa, 0)], X ~ Gamma(k, 1 / k), and an alarm cell's texture has the density
g(x) q_i(x) / p_i. The alarm probabilities are checked against adaptive integrals, the samplers' counts
against the Poisson-binomial law, their range histograms against sum p_i per range bin (chi-square), their
textures against the conditional law; the expectations are computed here, by quadratures of our own."""

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, stats

from sim.radar import RadarConfig, detection
from sim.radar.detection import (
    per_cell_rain_alarms,
    rain_alarm_law_cached,
    rain_alarm_probability,
    rain_alarm_textures,
    rain_cells_cached,
    rain_clutter,
    thinned_rain_alarms,
)
from tests.sim.radar.helpers import RAIN_CONFIG, RAIN_V_SENSOR

CONFIG, V_SENSOR = RAIN_CONFIG, RAIN_V_SENSOR
RATE, K, SCANS = 50.0, 4.0, 400
SAMPLERS = ("per_cell", "thinned", "thinned, one skip per round")


def own_q(config, c, ref, x):
    """max((1 + T (1 + c_ref) / (1 + c x))^-N - P_fa, 0), T = P_fa^(-1/N) - 1 (the CA-CFAR's threshold)."""
    n, p_fa = config.cfar_reference_cells, config.false_alarm_probability
    t = p_fa ** (-1.0 / n) - 1.0
    return np.maximum((1.0 + t * (1.0 + ref) / (1.0 + c * x)) ** (-n) - p_fa, 0.0)


def own_expectations(config, c, ref, k, f=None, panels=8, width=2.0):
    """(M,) int_x0^inf g(x) q(x) f(x) dx (f = 1 if None), composite 24-point Gauss-Legendre on [x0, x0 + 16]
    (beyond, the Gamma(4, 1/4) tail is < 1e-20)."""
    nodes, weights = np.polynomial.legendre.leggauss(24)
    x0 = (ref / c)[:, None]
    total = np.zeros(len(c))
    for j in range(panels):
        x = x0 + width * (j + 0.5 * (nodes[None, :] + 1.0))
        value = stats.gamma.pdf(x, k, scale=1.0 / k) * own_q(config, c[:, None], ref[:, None], x)
        if f is not None:
            value = value * f(x)
        total += value @ (0.5 * width * weights)
    return total


@pytest.mark.parametrize(("config", "rate"), [(CONFIG, 50.0), (RadarConfig(), 10.0)])
@pytest.mark.parametrize(("k", "rel"), [(4.0, 1e-10), (1.5, 1e-9), (50.0, 1e-11)])
def test_alarm_probability_equals_an_adaptive_integral_over_the_texture(config, rate, k, rel):
    grid = rain_cells_cached(config, rate)
    c, ref = grid.live_cnr, grid.live_reference
    x0 = ref / c
    rng = np.random.default_rng(1)
    extremes = [np.argmin(x0), np.argmax(x0), np.argmax(c), np.argmin(c)]
    rows = np.unique(np.r_[rng.integers(0, len(c), 25), extremes])
    p = rain_alarm_probability(config, c[rows], ref[rows], k)
    log_norm = k * math.log(k) - math.lgamma(k)
    for i, value in zip(rows, p, strict=True):
        integrand = lambda x, i=i: (  # noqa: E731  the Gamma(k, 1/k) density times q
            math.exp(log_norm + (k - 1.0) * math.log(x) - k * x) * own_q(config, c[i], ref[i], x)
        )
        expected = integrate.quad(integrand, x0[i], np.inf, epsabs=0, epsrel=1e-13)[0]
        assert value == pytest.approx(expected, rel=rel, abs=0)
    # no texture: the law at X = 1
    np.testing.assert_array_equal(
        rain_alarm_probability(config, c[rows], ref[rows], math.inf), own_q(config, c[rows], ref[rows], 1.0)
    )


@pytest.mark.parametrize("k", [0.0, -1.0, 0.2, 200.0, math.nan])
def test_alarm_probability_refuses_a_texture_shape_its_rule_cannot_follow(k):
    grid = rain_cells_cached(CONFIG, 50.0)
    with pytest.raises(ValueError, match="rain texture shape"):
        rain_alarm_probability(CONFIG, grid.live_cnr[:3], grid.live_reference[:3], k)


@pytest.fixture(scope="module")
def law():
    """Per live cell (small radar, 50 mm/h): our own p_i, range bin, and the module's p_i."""
    grid = rain_cells_cached(CONFIG, RATE)
    p = own_expectations(CONFIG, grid.live_cnr, grid.live_reference, K)
    range_bin = np.unravel_index(grid.live, grid.cnr.shape)[0]
    return grid, p, range_bin


@pytest.fixture(scope="module")
def draws(law):
    """SCANS seeded scans of each sampler: per scan its alarm cells (indices into grid.live), textures X."""
    grid, _p, _bin = law
    module_law = rain_alarm_law_cached(CONFIG, RATE, K)
    n_class = len(module_law.class_bound)
    # one skip per class and round: every class runs short of its cells and draws on, round after round
    short_law = dataclasses.replace(
        module_law, class_batch=np.ones(n_class, np.int64), skip_class=np.arange(n_class)
    )
    out = {}
    for name in SAMPLERS:
        cells, textures = [], []
        for s in range(SCANS):
            rng = np.random.default_rng(1000 + s)
            if name == "per_cell":
                chosen, cx = per_cell_rain_alarms(CONFIG, grid, K, rng)
                x = cx / grid.live_cnr[chosen]
            else:
                chosen = thinned_rain_alarms(module_law if name == "thinned" else short_law, rng)
                c, ref = grid.live_cnr[chosen], grid.live_reference[chosen]
                x = rain_alarm_textures(CONFIG, module_law, c, ref, rng)
            cells.append(chosen)
            textures.append(x)
        out[name] = cells, textures
    return out


def test_the_module_alarm_probabilities_equal_our_quadrature_on_every_cell(law):
    _grid, p, _bin = law
    module_p = rain_alarm_law_cached(CONFIG, RATE, K).probability
    np.testing.assert_allclose(module_p, p, rtol=1e-9, atol=0)
    assert p.sum() > 3.0  # enough alarms per scan to test the law


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_alarm_count_mean_and_variance_follow_the_poisson_binomial_law(law, draws, sampler):
    _grid, p, _bin = law
    counts = np.array([len(c) for c in draws[sampler][0]], float)
    mean, var = p.sum(), (p * (1.0 - p)).sum()
    assert abs(counts.mean() - mean) < 4.5 * math.sqrt(var / SCANS)
    # sample variance: its sd is ~ sqrt((var + 2 var^2) / n) for a near-Poisson count; a texture shared by
    # the cells of a scan (correlated alarms) would inflate it several-fold
    assert abs(counts.var(ddof=1) - var) < 4.5 * math.sqrt((var + 2.0 * var**2) / SCANS)
    assert np.all(np.diff(draws[sampler][0][0]) > 0)  # alarm cells in grid order, each once


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_alarms_per_range_bin_follow_the_sum_of_the_cells_probabilities(law, draws, sampler):
    grid, p, range_bin = law
    n_bins = grid.cnr.shape[0]
    observed = np.bincount(range_bin[np.concatenate(draws[sampler][0])], minlength=n_bins)
    expected = SCANS * np.bincount(range_bin, p, minlength=n_bins)
    flat = SCANS * p.sum() * np.bincount(range_bin, minlength=n_bins) / len(p)  # a wrong law: p uniform
    group = np.arange(n_bins) // 10  # 18 groups of 10 range bins, 9-130 expected alarms
    obs, exp, alt = (np.bincount(group, v) for v in (observed, expected, flat))
    assert exp.min() > 5
    dof = len(obs) - 1
    assert stats.chi2.sf(np.sum((obs - exp) ** 2 / exp), dof) > 1e-3
    assert stats.chi2.sf(np.sum((obs - alt) ** 2 / alt), dof) < 1e-6  # the test tells the laws apart


def test_mean_log_texture_of_the_alarms_matches_the_conditional_law_in_both_samplers(law, draws):
    grid, p, _bin = law
    c, ref = grid.live_cnr, grid.live_reference
    expected = own_expectations(CONFIG, c, ref, K, np.log).sum() / p.sum()  # E[log X | alarm], pooled
    unconditioned = stats.gamma(K, scale=1.0 / K).expect(np.log)
    means = {}
    for name, (_cells, textures) in draws.items():
        log_x = np.log(np.concatenate(textures))
        se = log_x.std() / math.sqrt(len(log_x))
        assert abs(log_x.mean() - expected) < 4.5 * se, name
        assert abs(unconditioned - expected) > 20 * se  # alarms are the bright cells: not trivially equal
        means[name] = (log_x.mean(), se)
    (m1, s1), (m2, s2) = means["per_cell"], means["thinned"]
    assert abs(m1 - m2) < 4.5 * math.hypot(s1, s2)


def test_alarm_textures_follow_the_density_g_q_over_p_of_their_cell(law):
    grid, p, _bin = law
    c, ref = grid.live_cnr, grid.live_reference
    module_law = rain_alarm_law_cached(CONFIG, RATE, K)
    gamma = stats.gamma(K, scale=1.0 / K)
    rng = np.random.default_rng(5)
    for i in (int(np.argmax(c)), int(np.argmax(p)), int(np.argsort(p)[len(p) // 2])):
        x = rain_alarm_textures(CONFIG, module_law, np.full(3000, c[i]), np.full(3000, ref[i]), rng)
        x0 = ref[i] / c[i]
        grid_x = np.linspace(x0, x0 + 16.0, 40_001)
        density = gamma.pdf(grid_x) * own_q(CONFIG, c[i], ref[i], grid_x)
        cdf = integrate.cumulative_trapezoid(density, grid_x, initial=0.0)
        cdf /= cdf[-1]
        assert x.min() >= x0
        assert stats.kstest(x, lambda v, cdf=cdf, grid_x=grid_x: np.interp(v, grid_x, cdf)).pvalue > 1e-3
        # the Gamma law above x0 (the texture without the alarm's weight) is rejected
        truncated = lambda v, x0=x0: (gamma.cdf(v) - gamma.cdf(x0)) / gamma.sf(x0)  # noqa: E731
        assert stats.kstest(x, truncated).pvalue < 1e-6


@pytest.mark.parametrize("sampler", ["per_cell", "thinned"])
def test_rain_clutter_reports_the_cells_its_sampler_draws_and_is_deterministic(monkeypatch, sampler):
    monkeypatch.setattr(detection, "RAIN_SAMPLER", sampler)
    grid = rain_cells_cached(CONFIG, RATE)
    for seed in range(3):
        a = rain_clutter(CONFIG, RATE, V_SENSOR, np.random.default_rng(seed), K)
        b = rain_clutter(CONFIG, RATE, V_SENSOR, np.random.default_rng(seed), K)
        for name in detection.FalseAlarms.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        rng = np.random.default_rng(seed)
        if sampler == "per_cell":
            chosen = per_cell_rain_alarms(CONFIG, grid, K, rng)[0]
        else:
            chosen = thinned_rain_alarms(rain_alarm_law_cached(CONFIG, RATE, K), rng)
        ir, ia, ie = np.unravel_index(grid.live[chosen], grid.cnr.shape)
        np.testing.assert_array_equal(a.range_m, grid.range_m[ir])
        np.testing.assert_array_equal(a.azimuth_rad, grid.azimuth_rad[ia])
        np.testing.assert_array_equal(a.elevation_rad, grid.elevation_rad[ie])
    other = rain_clutter(CONFIG, RATE, V_SENSOR, np.random.default_rng(99), K)
    assert not np.array_equal(other.range_m, a.range_m)


def test_an_unknown_rain_sampler_is_refused(monkeypatch):
    monkeypatch.setattr(detection, "RAIN_SAMPLER", "fast")
    with pytest.raises(ValueError, match="RAIN_SAMPLER is 'fast'; allowed: thinned, per_cell"):
        rain_clutter(CONFIG, RATE, V_SENSOR, np.random.default_rng(0))
