"""Detection: RCS by material and incidence, the radar equation, Swerling fluctuation, CA-CFAR, false alarms.

Radar equation [RADEQ] (sim.radar.config): the mean SNR of a scatterer of RCS sigma at range R is
    SNR = K sigma / R^4 * 10^(-(L_az(az) + L_el(el) + L_hp(R) + L_rain) / 10),
    K = P_t G_t G_r lambda^2 (N_chirps N_tx T_c) N_rx / ((4 pi)^3 k T0 F L)
(`RadarConfig.snr_per_m2_at_1m`), with a two-way antenna pattern loss quadratic in angle, the IF high-pass
filter of FMCW receivers (beat frequency proportional to range; an order-n filter with |H|^2 = x^2n/(1+x^2n),
x = R / R_corner, flattens the R^-4 law below the corner and keeps near-range road clutter from saturating
the detection list) and the two-way rain loss of ITU-R P.838-3 (sim.weather.radar) over the echo's path.

Detection of a resolution cell [CFAR]: the cell's mean SNR s is the sum over the scatterers in it
(incoherent sum: random relative phases); its target power fluctuates per scan (Swerling case 0: steady;
1: exponential, chi^2 with 2 dof; 3: chi^2 with 4 dof) and adds to complex Gaussian noise of unit power:
    P = |sqrt(S) e^{i phi} + n|^2,  S = s X,  X ~ Gamma(k, 1/k),  n ~ CN(0, 1)
(for Swerling 1 this is exactly exponential with mean 1 + s, drawn as such).
A cell-averaging CFAR with N reference cells sums Z ~ Gamma(N, 1) noise powers and detects when
P > T Z, T = P_fa^(-1/N) - 1, so a noise-only cell is detected with probability P_fa exactly, and a
Swerling-1 cell with P_d = (1 + T / (1 + s))^(-N) (`detection_probability_swerling1`, the oracle).
The measured SNR is P / (Z / N) - 1 (what the radar knows), used for accuracy and the reported RCS.

False alarms: the CFAR runs on the range-Doppler map, range_bins x doppler_bins cells per scan, so the number
of noise detections is Poisson with mean P_fa x that count; each gets a uniformly random cell, an angle
uniform over the (range-dependent) FoV outside the blind sectors, and the power of a noise cell that crossed
the threshold, P = T Z + E with E ~ Exp(1) (memorylessness of the exponential).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import special

from sim.materials import RadarClass
from sim.radar.config import RadarConfig
from sim.radar.measurement import directions_of, elevation_limit_rad, in_blind_sector
from sim.weather import radar_path_attenuation_db

Array = np.ndarray


@lru_cache(maxsize=64)
def scattering_table(config: RadarConfig) -> Array:
    """(C, 4) float64 per RadarClass: gamma (linear), cos exponent, glint (linear), glint width (rad).

    Cached per configuration (read-only)."""
    table = np.zeros((max(RadarClass) + 1, 4))
    table[:, 3] = 1.0
    for cls in RadarClass:
        model = config.scattering(cls)
        if model is None:
            continue
        glint = 0.0 if model.glint_db == -np.inf else 10.0 ** (model.glint_db / 10.0)
        table[cls] = (
            10.0 ** (model.gamma_db / 10.0),
            model.cos_exponent,
            glint,
            np.deg2rad(model.glint_width_deg),
        )
    table.setflags(write=False)
    return table


def patch_rcs_m2(
    config: RadarConfig, radar_class: Array, cos_incidence: Array, projected_area_m2: Array
) -> Array:
    """(N,) RCS of surface patches: A_proj gamma cos^p (1 + glint exp(-(theta / w)^2)), see ScatteringModel.

    radar_class (N,) uint8 RadarClass, cos_incidence (N,) in [0, 1], projected_area_m2 (N,) = R^2 dOmega.
    """
    table = scattering_table(config)
    c = np.clip(cos_incidence, 0.0, 1.0)
    out = np.zeros(len(c))
    for cls in np.unique(radar_class):
        gamma, p, glint, width = table[cls]
        if gamma == 0.0:
            continue
        rows = np.flatnonzero(radar_class == cls)
        cc = c[rows]
        value = gamma * projected_area_m2[rows]
        if p != 0.0:
            value *= cc if p == 1.0 else cc**p
        if glint > 0.0:
            value *= 1.0 + glint * np.exp(-((np.arccos(cc) / width) ** 2))
        out[rows] = value
    return out


def antenna_loss_db(config: RadarConfig, azimuth_rad: Array, elevation_rad: Array) -> Array:
    """(N,) two-way antenna pattern loss, quadratic in angle, `*_loss_at_edge_db` at the FoV edges."""
    a = np.asarray(azimuth_rad) / np.deg2rad(config.azimuth_fov_deg)
    e = np.asarray(elevation_rad) / np.deg2rad(config.elevation_fov_deg)
    return config.azimuth_loss_at_edge_db * a**2 + config.elevation_loss_at_edge_db * e**2


def antenna_gain(config: RadarConfig, azimuth_rad: Array, elevation_rad: Array) -> Array:
    """(N,) two-way pattern gain 10^(-loss/10) relative to boresight, in (0, 1]."""
    return 10.0 ** (-0.1 * antenna_loss_db(config, azimuth_rad, elevation_rad))


def highpass_gain(config: RadarConfig, range_m: Array) -> Array:
    """(N,) power response of the IF high-pass filter: |H|^2 = x^2n / (1 + x^2n), x = R / R_corner."""
    if config.if_highpass_order == 0 or config.if_highpass_corner_m == 0.0:
        return np.ones(np.shape(range_m))
    x2n = (np.asarray(range_m) / config.if_highpass_corner_m) ** (2 * config.if_highpass_order)
    return x2n / (1.0 + x2n)


def mean_snr(
    config: RadarConfig,
    rcs_m2: Array,
    range_m: Array,
    azimuth_rad: Array | None,
    elevation_rad: Array | None,
    path_length_m: Array,
    rain_rate_mmph: float,
    pattern_gain: Array | None = None,
) -> Array:
    """(N,) mean SNR (linear) of scatterers: radar equation, antenna pattern, IF high-pass at the apparent
    range, rain over the echo's path. `pattern_gain` (N,) replaces the pattern computed from the angles."""
    r = np.asarray(range_m)
    if pattern_gain is None:
        assert azimuth_rad is not None and elevation_rad is not None
        gain = antenna_gain(config, azimuth_rad, elevation_rad)
    else:
        gain = pattern_gain
    snr = config.snr_per_m2_at_1m * rcs_m2 * gain * highpass_gain(config, r) / (r * r) ** 2
    if rain_rate_mmph > 0:
        snr = snr * 10.0 ** (-0.1 * radar_path_attenuation_db(rain_rate_mmph, path_length_m))
    return snr


def reported_rcs_dbsm(
    config: RadarConfig, snr: Array, range_m: Array, azimuth_rad: Array, elevation_rad: Array
) -> Array:
    """(N,) RCS the radar reports: the radar equation inverted at the measured SNR, range and angles.

    The radar knows its own pattern but not the rain, so rain lowers the reported RCS.
    """
    gain = antenna_gain(config, azimuth_rad, elevation_rad) * highpass_gain(config, range_m)
    sigma = np.maximum(snr, 1e-12) * np.asarray(range_m) ** 4 / (config.snr_per_m2_at_1m * gain)
    return 10.0 * np.log10(sigma)


def detection_probability_swerling1(config: RadarConfig, snr: Array) -> Array:
    """(N,) analytic CA-CFAR detection probability of a Swerling-1 cell of mean SNR (N,): (1 + T/(1+s))^-N."""
    t = config.cfar_threshold_factor
    return (1.0 + t / (1.0 + np.asarray(snr))) ** (-config.cfar_reference_cells)


@dataclass(frozen=True, eq=False)
class CellDetection:
    """Outcome of the CFAR test of C cells: detected (C,) bool, measured SNR (C,) linear."""

    detected: Array
    measured_snr: Array


def detect_cells(config: RadarConfig, snr: Array, rng: np.random.Generator) -> CellDetection:
    """Swerling fluctuation + complex noise + CA-CFAR for cells of mean SNR (C,); fixed draw order."""
    n = len(snr)
    k = config.swerling_case
    if k == 1:  # |sqrt(s X) e^{i phi} + n|^2 with X ~ Exp(1) is exponential with mean 1 + s: one draw
        power = (1.0 + np.asarray(snr)) * rng.standard_exponential(n)
    else:
        strength = np.asarray(snr, dtype=np.float64) if k == 0 else snr * rng.gamma(2.0, 0.5, n)
        noise = rng.standard_normal((n, 2)) * np.sqrt(0.5)
        power = (np.sqrt(strength) + noise[:, 0]) ** 2 + noise[:, 1] ** 2
    reference = rng.gamma(config.cfar_reference_cells, 1.0, n)
    detected = power > config.cfar_threshold_factor * reference
    measured = np.maximum(power / (reference / config.cfar_reference_cells) - 1.0, 1e-3)
    return CellDetection(detected, measured)


@dataclass(frozen=True, eq=False)
class FalseAlarms:
    """F noise detections: true-cell geometry (sensor frame) and measured SNR, all (F,)."""

    range_m: Array
    azimuth_rad: Array
    elevation_rad: Array
    radial_velocity_mps: Array
    measured_snr: Array

    def __len__(self) -> int:
        return len(self.range_m)


def false_alarms(config: RadarConfig, rng: np.random.Generator) -> FalseAlarms:
    """CFAR false alarms of one scan (module docstring); none when `config.false_alarms` is False."""
    if not config.false_alarms:
        z = np.zeros(0)
        return FalseAlarms(z, z, z, z, z)
    expected = config.false_alarm_probability * config.range_bins * config.doppler_bins
    count = int(rng.poisson(expected))
    u = rng.random((count, 5))
    r = config.min_range_m + u[:, 0] * (config.max_range_m - config.min_range_m)
    s_max = np.sin(np.deg2rad(config.azimuth_fov_deg))
    az = np.arcsin((2.0 * u[:, 1] - 1.0) * s_max)
    el = (2.0 * u[:, 2] - 1.0) * elevation_limit_rad(config, r)
    v = (2.0 * u[:, 3] - 1.0) * config.v_max_mps
    reference = rng.gamma(config.cfar_reference_cells, 1.0, count)
    power = config.cfar_threshold_factor * reference - np.log1p(-u[:, 4])
    snr = np.maximum(power / (reference / config.cfar_reference_cells) - 1.0, 1e-3)
    keep = ~in_blind_sector(config, az)
    return FalseAlarms(r[keep], az[keep], el[keep], v[keep], snr[keep])


RAIN_TEXTURE_SHAPE = 4.0
"""[ASSUMED] shape k of the cell-to-cell texture of rain reflectivity (Gamma, mean 1, variance 1 / k): rain
backscatter measured at automotive frequencies is heavy-tailed (inverse-gamma / Weibull fits, Gupta, Varga &
Hein, Int. J. Microwave Wireless Technol.), not the exponential-power limit of a homogeneous cell."""


@dataclass(frozen=True, eq=False)
class RainCells:
    """The radar's resolution cells in rain, as a (range, azimuth, elevation) grid (R, A, E): all that depends
    on the configuration and the rain rate alone (not on the sensor's motion), see `rain_clutter_cells`.

    range_m (R,), azimuth_rad (A,), elevation_rad (E,): cell centres. cnr (R, A, E): clutter-to-noise ratio.
    reference_cnr (R, A, E): mean c of each cell's CA-CFAR reference window. live (M,): flat indices of the
    cells with c > 1e-3 (grid order), live_cnr and live_reference (M,) their c and window mean.
    window_ratio_min: min over the live cells of (1 + c_ref) / (1 + c), the brightest cell against its CFAR
    window (inf without live cells; the bound of `rain_alarm_cells`).
    """

    range_m: Array
    azimuth_rad: Array
    elevation_rad: Array
    cnr: Array
    reference_cnr: Array
    live: Array
    live_cnr: Array
    live_reference: Array
    window_ratio_min: float


def rain_cells(config: RadarConfig, rain_rate_mmph: float) -> RainCells:
    """The rain-filled cells of `config` at a rain rate, computed afresh (`rain_cells_cached` keeps them)."""
    from sim.weather.radar import rain_volume_reflectivity

    eta = rain_volume_reflectivity(rain_rate_mmph)
    dr = config.range_resolution_m
    r = config.min_range_m + (np.arange(config.range_bins) + 0.5) * dr
    r = r[r <= config.max_range_m]
    daz = np.deg2rad(config.azimuth_resolution_deg)
    s_max = np.sin(np.deg2rad(config.azimuth_fov_deg))
    n_az = max(1, round(2 * s_max / daz))
    az = np.arcsin(-s_max + (np.arange(n_az) + 0.5) * (2 * s_max / n_az))
    de = np.deg2rad(config.elevation_resolution_deg)
    e_max = np.deg2rad(config.elevation_fov_deg)
    n_el = max(1, round(2 * e_max / de))
    el = -e_max + (np.arange(n_el) + 0.5) * (2 * e_max / n_el)
    rr, aa, ee = np.meshgrid(r, az, el, indexing="ij")
    ok = (np.abs(ee) <= elevation_limit_rad(config, rr)) & ~in_blind_sector(config, aa)
    volume = rr**2 * dr * (daz / np.cos(aa)) * de
    shape = rr.shape
    flat = mean_snr(
        config, (eta * volume).ravel(), rr.ravel(), aa.ravel(), ee.ravel(), 2 * rr.ravel(), rain_rate_mmph
    )
    cnr = np.where(ok, flat.reshape(shape), 0.0)
    half = max(config.cfar_reference_cells // 2, 1)
    csum = np.concatenate([np.zeros((1, *shape[1:])), np.cumsum(cnr, axis=0)], axis=0)
    i = np.arange(shape[0])
    lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, shape[0])
    total = csum[hi] - csum[lo] - cnr
    count = (hi - lo - 1).astype(float)[:, None, None]
    reference = total / np.maximum(count, 1.0)
    live = np.flatnonzero(cnr.ravel() > 1e-3)
    live_cnr, live_reference = cnr.ravel()[live], reference.ravel()[live]
    ratio_min = float(np.min((1.0 + live_reference) / (1.0 + live_cnr), initial=np.inf))
    return RainCells(r, az, el, cnr, reference, live, live_cnr, live_reference, ratio_min)


@lru_cache(maxsize=16)
def rain_cells_cached(config: RadarConfig, rain_rate_mmph: float) -> RainCells:
    """`rain_cells`, kept per (configuration, rain rate) (read-only arrays): every scan in the same rain
    shares the grid, only the texture and the draws are new."""
    cells = rain_cells(config, rain_rate_mmph)
    for name in RainCells.__dataclass_fields__:
        value = getattr(cells, name)
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return cells


def rain_radial_velocity_mps(cells: RainCells, rain_rate_mmph: float, sensor_velocity_mps: Array) -> Array:
    """(A, E) radial velocity (v_drop - v_sensor) . u of the drops in each cell direction, v_drop = (0, 0,
    -V_t) (sensor_velocity_mps (3,) in the sensor frame of a level radar)."""
    a2, e2 = np.meshgrid(cells.azimuth_rad, cells.elevation_rad, indexing="ij")
    relative = drop_velocity_mps(rain_rate_mmph) - np.asarray(sensor_velocity_mps, float)
    return (directions_of(a2.ravel(), e2.ravel()) @ relative).reshape(a2.shape)


def drop_velocity_mps(rain_rate_mmph: float) -> Array:
    """(3,) velocity of the drops (0, 0, -V_t): at rest horizontally, falling at the fall speed V_t."""
    from sim.weather.radar import rain_fall_speed_mps

    return np.array([0.0, 0.0, -rain_fall_speed_mps(rain_rate_mmph)])


def rain_clutter_cells(
    config: RadarConfig, rain_rate_mmph: float, sensor_velocity_mps: Array
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """The radar's resolution cells in rain, as a (range, azimuth, elevation) grid (R, A, E).

    Returns range (R,), azimuth (A,), elevation (E,) of the cell centres, the clutter-to-noise ratio c
    (R, A, E) (0 outside the FoV and in blind sectors), the drops' radial velocity (A, E) and the mean c of
    each cell's CA-CFAR reference window (R, A, E). A cell holds V = R^2 dR daz del of rain with RCS
    eta V (eta: sim.weather.radar.rain_volume_reflectivity); the radar equation gives its c with the
    antenna pattern, the IF high-pass and the two-way rain loss. Cells are uniform in sin(az) as the
    radar's are (width daz / cos(az)). Drops are at rest horizontally and fall at the reflectivity-weighted
    fall speed V_t, so a cell in direction u shows v_r = (v_drop - v_sensor) . u, v_drop = (0, 0, -V_t)
    (sensor_velocity_mps (3,) in the sensor frame of a level radar). All cells of one direction share that
    Doppler bin at every range, so the reference window runs along range through the same rain [ASSUMED:
    cfar_reference_cells / 2 adjacent cells on each side, one-sided at the ends of the range axis].
    The grid is the cached one (`rain_cells_cached`, read-only); the Doppler is computed per call.
    """
    cells = rain_cells_cached(config, rain_rate_mmph)
    v_r = rain_radial_velocity_mps(cells, rain_rate_mmph, sensor_velocity_mps)
    return cells.range_m, cells.azimuth_rad, cells.elevation_rad, cells.cnr, v_r, cells.reference_cnr


def rain_false_alarm_probability(config: RadarConfig, cnr: Array, reference_cnr: Array) -> Array:
    """CA-CFAR false-alarm probability of a rain cell of clutter-to-noise c whose reference cells hold c_ref:
    (1 + T (1 + c_ref) / (1 + c))^-N (exponential powers, reference cells replaced by their mean level;
    = P_fa when the rain is homogeneous, more where the cell is brighter than its window)."""
    t, n = config.cfar_threshold_factor, config.cfar_reference_cells
    return (1.0 + t * (1.0 + np.asarray(reference_cnr)) / (1.0 + np.asarray(cnr))) ** (-n)


RAIN_BOUND_MARGIN = 1e-9
"""Relative margin of the bound on the rain cells' excess alarm probability (`rain_alarm_cells`): far wider
than the rounding of the few operations it bounds (a few ulp each)."""


def rain_alarm_cells(
    config: RadarConfig, grid: RainCells, texture: Array | float, uniform: Array
) -> tuple[Array, Array]:
    """The live cells of `grid` (indices into grid.live, ascending) that add an alarm and their clutter-to-
    noise c X: uniform (M,) < rain_false_alarm_probability(c X, c_ref) - P_fa, texture X (M,) or one value.

    The law (1 + T (1 + c_ref) / (1 + c X))^-N is at most that of 1 + T r_min / max(X_max, 1), r_min the
    grid's least (1 + c_ref) / (1 + c), so a cell whose uniform is above that bound cannot alarm (94 % of
    them at 10 mm/h in the default configuration); the law is evaluated on the others only, with the same
    expression, so the outcome is the full evaluation's bit for bit
    (tests/sim/radar/test_radar_fast_paths.py)."""
    t, n, p_fa = config.cfar_threshold_factor, config.cfar_reference_cells, config.false_alarm_probability
    x_max = float(np.max(texture, initial=1.0))
    base_lo = 1.0 + t * grid.window_ratio_min * (1.0 - RAIN_BOUND_MARGIN) / x_max
    rows = np.flatnonzero(uniform < base_lo ** (-n) * (1.0 + RAIN_BOUND_MARGIN))
    c = grid.live_cnr[rows] * (texture[rows] if isinstance(texture, np.ndarray) else texture)
    alarm = uniform[rows] < rain_false_alarm_probability(config, c, grid.live_reference[rows]) - p_fa
    return rows[alarm], c[alarm]


RAIN_SAMPLER = "thinned"
"""How `rain_clutter` draws the rain alarms of a scan (same law, different draws): "thinned" (default) draws
only the alarms, O(alarms) per scan (`thinned_rain_alarms`); "per_cell" is the numpy reference, one texture
value and one uniform per live cell (`per_cell_rain_alarms`)."""
RAIN_SAMPLERS = ("thinned", "per_cell")

RAIN_QUADRATURE_NODES = (20, 40)
"""Gauss-Laguerre nodes of the alarm probability's expectation over the texture (`rain_alarm_probability`)
for an integer texture shape k (the density's x^(k-1) a polynomial) and for any other: relative error
< 1e-12 at k = 4 (tested), <= 2e-13 up to k = 50 and ~1e-8 at k = 1 on the default radar's cells, against
adaptive integrals; outside RAIN_TEXTURE_SHAPES the rule no longer follows the density's peak."""
RAIN_TEXTURE_SHAPES = (1.0, 50.0)
"""The finite texture shapes k the alarm law accepts (inclusive; k = inf, no texture, too)."""
RAIN_THINNING_CLASSES = 24
"""Probability classes of the thinning (`RainAlarmLaw`): class j holds the cells with p_max 2^-(j+1) < p <=
p_max 2^-j, the last one every smaller p."""
RAIN_THINNING_FLOOR = 1e-12
"""Least candidate rate of a class (its bound: max(class max, floor)): keeps the geometric skips in int64."""
RAIN_TEXTURE_PIECES = 128
"""Pieces of the texture's envelope (`rain_alarm_textures`), equal in x on [0, x_max], S(x_max) = 1e-20."""


@dataclass(frozen=True, eq=False)
class RainAlarmLaw:
    """What the thinned sampler needs of a rain grid's M live cells at one texture shape k (read-only).

    probability (M,): p_i = E_X[max(P(c_i X, c_ref_i) - P_fa, 0)], the chance that cell i adds an alarm in
    a scan. order (K,): the cells with p > 0 (indices into grid.live), by class, in grid order within one.
    class_start (J + 1,): class j is order[class_start[j]:class_start[j + 1]]. class_bound (J,): its
    candidate rate, >= every p in it. class_batch (J,): geometric skips drawn per class at once (mean number
    of candidates + 8 sd + 8); skip_class (S,) = each skip's class, S = sum of class_batch.
    texture_x (B + 1,): the texture envelope's breakpoints; piece_mass, piece_upper, piece_lower (B + 1,):
    the Gamma(k, 1 / k) mass of each piece (the last: beyond texture_x[-1]) and its survival function S at
    the piece's lower and upper end (empty when k = inf).
    """

    texture_shape: float
    probability: Array
    order: Array
    class_start: Array
    class_bound: Array
    class_batch: Array
    skip_class: Array
    texture_x: Array
    piece_mass: Array
    piece_upper: Array
    piece_lower: Array


def rain_alarm_probability(
    config: RadarConfig, cnr: Array, reference_cnr: Array, texture_shape: float
) -> Array:
    """(M,) probability that a rain cell (c, c_ref) (M,) adds an alarm: E_X[q(X)], X ~ Gamma(k, 1 / k),
    q(x) = max(rain_false_alarm_probability(c x, c_ref) - P_fa, 0) (q(1) when k = inf).

    q is 0 up to x0 = c_ref / c (where c x = c_ref) and smooth above, so the integral starts at x0:
    x = x0 + s / k turns it into int_0^inf e^-s h(s) ds with h(s) = g(x) e^(k (x - x0)) q(x) / k, g the
    Gamma density, by RAIN_QUADRATURE_NODES-point Gauss-Laguerre, in chunks of cells."""
    c, ref = np.asarray(cnr, float), np.asarray(reference_cnr, float)
    p_fa = config.false_alarm_probability
    if texture_shape == np.inf:
        return np.maximum(rain_false_alarm_probability(config, c, ref) - p_fa, 0.0)
    lo_k, hi_k = RAIN_TEXTURE_SHAPES
    if not lo_k <= texture_shape <= hi_k:
        raise ValueError(f"rain texture shape {texture_shape}: allowed {lo_k} to {hi_k}, or inf (no texture)")
    k = float(texture_shape)
    s, w = special.roots_genlaguerre(RAIN_QUADRATURE_NODES[0 if k.is_integer() else 1], 0.0)
    log_norm = k * np.log(k) - special.gammaln(k)
    threshold = config.cfar_threshold_factor
    out = np.empty(len(c))
    step = 1 << 15
    for lo in range(0, len(c), step):
        cc, rr = c[lo : lo + step, None], ref[lo : lo + step, None]
        x0 = rr / cc
        x = x0 + s / k
        z = 1.0 + cc * x  # the law (1 + T (1 + c_ref) / z)^-N as (z / (z + T (1 + c_ref)))^N
        q = _integer_power(z / (z + threshold * (1.0 + rr)), config.cfar_reference_cells) - p_fa
        np.maximum(q, 0.0, out=q)
        density = _integer_power(x, int(k) - 1) if k.is_integer() else x ** (k - 1.0)
        # g(x) e^(k (x - x0)) = k^k / Gamma(k) x^(k - 1) e^(-k x0)
        out[lo : lo + step] = ((density * q) @ (w / k)) * np.exp(log_norm - k * x0[:, 0])
    return out


def _integer_power(base: Array, n: int) -> Array:
    """base^n (n >= 0) by repeated squaring: a few multiplications instead of a pow call per element."""
    result, square = np.ones_like(base), base
    while n:
        if n & 1:
            result = result * square
        n >>= 1
        if n:
            square = square * square
    return result


def rain_alarm_law(config: RadarConfig, grid: RainCells, texture_shape: float) -> RainAlarmLaw:
    """The thinned sampler's law of the live cells of `grid` (`RainAlarmLaw`), computed afresh."""
    p = rain_alarm_probability(config, grid.live_cnr, grid.live_reference, texture_shape)
    alive = np.flatnonzero(p > 0.0)
    p_max = float(np.max(p, initial=0.0))
    with np.errstate(over="ignore"):  # a subnormal p: its class is the last one either way
        level = np.floor(np.log2(p_max / p[alive])) if len(alive) else np.zeros(0)
    cls = np.clip(level, 0, RAIN_THINNING_CLASSES - 1).astype(np.int64)
    order = alive[np.argsort(cls, kind="stable")]
    counts = np.bincount(cls, minlength=RAIN_THINNING_CLASSES)
    start = np.concatenate([[0], np.cumsum(counts)])
    keep = np.flatnonzero(counts > 0)
    bound = np.array([max(float(p[order[start[j] : start[j + 1]]].max()), RAIN_THINNING_FLOOR) for j in keep])
    start = np.concatenate([start[keep], [start[-1]]])
    mean = counts[keep] * bound
    batch = np.ceil(mean + 8.0 * np.sqrt(mean) + 8.0).astype(np.int64)
    skip_class = np.repeat(np.arange(len(keep)), batch)
    x = upper = lower = np.zeros(0)
    if np.isfinite(texture_shape):
        k = float(texture_shape)
        x = np.linspace(0.0, float(special.gammainccinv(k, 1e-20)) / k, RAIN_TEXTURE_PIECES + 1)
        survival = special.gammaincc(k, k * x)
        upper, lower = survival, np.concatenate([survival[1:], [0.0]])
    law = RainAlarmLaw(
        float(texture_shape), p, order, start, bound, batch, skip_class, x, upper - lower, upper, lower
    )
    for name in RainAlarmLaw.__dataclass_fields__:
        value = getattr(law, name)
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return law


@lru_cache(maxsize=16)
def rain_alarm_law_cached(config: RadarConfig, rain_rate_mmph: float, texture_shape: float) -> RainAlarmLaw:
    """`rain_alarm_law` of the cached grid, kept per (configuration, rain rate, texture shape)."""
    return rain_alarm_law(config, rain_cells_cached(config, rain_rate_mmph), texture_shape)


def thinned_rain_alarms(law: RainAlarmLaw, rng: np.random.Generator) -> Array:
    """(A,) ascending indices into grid.live of the cells that alarm in one scan: independent Bernoulli(p_i).

    Per class j (bound b_j), the candidates are the successes of a Bernoulli(b_j) sequence over its cells,
    found by geometric skips; a candidate i is kept with probability p_i / b_j (exact thinning). Draws: one
    geometric array of class_batch[j] skips per class (all classes at once, class order); then, for every
    class whose skips ended before its last cell, class_batch[j] more (class order, repeated until none);
    then one uniform per candidate (class order, ascending position)."""
    size = np.diff(law.class_start)
    total = np.cumsum(rng.geometric(law.class_bound[law.skip_class]))
    ends = np.cumsum(law.class_batch)
    before = np.concatenate([[0], total[ends[:-1] - 1]])
    cls, position = law.skip_class, total - before[law.skip_class] - 1  # position within the class's cells
    last = position[ends - 1] if len(ends) else np.zeros(0, np.int64)
    short = np.flatnonzero(last < size - 1)
    if len(short):  # rare (8 sd): draw on for the classes not yet past their last cell
        more_cls, more_position = [cls], [position]
        while len(short):
            for j in short:
                more = last[j] + np.cumsum(rng.geometric(law.class_bound[j], law.class_batch[j]))
                more_cls.append(np.full(len(more), j))
                more_position.append(more)
                last[j] = more[-1]
            short = np.flatnonzero(last < size - 1)
        cls, position = np.concatenate(more_cls), np.concatenate(more_position)
        by_class = np.lexsort((position, cls))
        cls, position = cls[by_class], position[by_class]
    inside = position < size[cls]
    cls = cls[inside]
    candidate = law.order[law.class_start[cls] + position[inside]]
    u = rng.random(len(candidate))
    return np.sort(candidate[u * law.class_bound[cls] < law.probability[candidate]])


def rain_alarm_textures(
    config: RadarConfig, law: RainAlarmLaw, cnr: Array, reference_cnr: Array, rng: np.random.Generator
) -> Array:
    """(A,) textures X of A alarm cells (c, c_ref) (A,): X has the density g(x) q(x) / p (g the Gamma(k,
    1 / k) density, q as in `rain_alarm_probability`), drawn exactly by rejection.

    Envelope: q is increasing, so on the piece [x_j, x_j+1] of law.texture_x it is at most q(x_j+1), and at
    most 1 - P_fa beyond the last point; a try picks a piece with probability proportional to that bound
    times the piece's Gamma mass, draws X from the Gamma law within the piece (inverse survival function) and
    keeps it with probability q(X) / bound. Draws: per round, one (pending, 3) uniform array (piece, X,
    acceptance) for the alarms not yet drawn, in their order, until none is left."""
    k, p_fa = law.texture_shape, config.false_alarm_probability
    c, ref = np.asarray(cnr, float), np.asarray(reference_cnr, float)
    x, upper, lower = law.texture_x, law.piece_upper, law.piece_lower
    bound = np.empty((len(c), len(x)))  # (A, B + 1): q at each piece's upper end, 1 - P_fa for the last
    bound[:, :-1] = rain_false_alarm_probability(config, c[:, None] * x[None, 1:], ref[:, None]) - p_fa
    bound[:, -1] = 1.0 - p_fa
    np.maximum(bound, 0.0, out=bound)
    cumulative = np.cumsum(bound * law.piece_mass, axis=1)
    out = np.empty(len(c))
    pending = np.arange(len(c))
    while len(pending):
        u = rng.random((len(pending), 3))
        cum = cumulative[pending]
        piece = np.minimum((cum < u[:, :1] * cum[:, -1:]).sum(axis=1), len(x) - 1)
        s = lower[piece] + u[:, 1] * (upper[piece] - lower[piece])
        draw = special.gammainccinv(k, s) / k
        q = np.maximum(rain_false_alarm_probability(config, c[pending] * draw, ref[pending]) - p_fa, 0.0)
        ok = u[:, 2] * bound[pending, piece] < q
        out[pending[ok]] = draw[ok]
        pending = pending[~ok]
    return out


def per_cell_rain_alarms(
    config: RadarConfig, grid: RainCells, texture_shape: float, rng: np.random.Generator
) -> tuple[Array, Array]:
    """The reference sampler: (A,) ascending indices into grid.live of the alarm cells and (A,) their c X.
    Draws: one texture value per live cell (none when k = inf) and one uniform per live cell (grid order)."""
    m = len(grid.live)
    texture = rng.gamma(texture_shape, 1.0 / texture_shape, m) if np.isfinite(texture_shape) else 1.0
    return rain_alarm_cells(config, grid, texture, rng.random(m))


def rain_clutter(
    config: RadarConfig,
    rain_rate_mmph: float,
    sensor_velocity_mps: Array,
    rng: np.random.Generator,
    texture_shape: float = RAIN_TEXTURE_SHAPE,
) -> FalseAlarms:
    """CFAR false alarms on rain-filled cells (one scan), with the drops' Doppler; none without rain.

    Rain is not homogeneous from cell to cell: each cell's reflectivity is eta X with a texture
    X ~ Gamma(k, 1 / k) (compound-Gaussian clutter, K-distributed amplitude; k = texture_shape, inf = none),
    while the CFAR window averages the texture out. Noise false alarms (P_fa per cell) are drawn by
    `false_alarms`; a rain cell adds one with probability q(X) = max(rain_false_alarm_probability(c X,
    c_ref) - P_fa, 0). As X is independent from cell to cell, the cells alarm independently with probability
    p_i = E_X[q(X)], and an alarm cell's texture has the density g(x) q(x) / p_i. RAIN_SAMPLER chooses the
    draws of this law: "thinned" draws the alarm cells (`thinned_rain_alarms`), then their textures
    (`rain_alarm_textures`, in grid order); "per_cell" one texture and one uniform per live cell
    (`per_cell_rain_alarms`). Then, either way, per alarm in grid order the CFAR reference (A Gamma draws)
    and the excess power (A exponential draws)."""
    if RAIN_SAMPLER not in RAIN_SAMPLERS:
        raise ValueError(f"RAIN_SAMPLER is {RAIN_SAMPLER!r}; allowed: {', '.join(RAIN_SAMPLERS)}")
    if rain_rate_mmph <= 0 or not config.false_alarms:
        z = np.zeros(0)
        return FalseAlarms(z, z, z, z, z)
    grid = rain_cells_cached(config, rain_rate_mmph)
    if RAIN_SAMPLER == "per_cell":
        chosen, c = per_cell_rain_alarms(config, grid, texture_shape, rng)
    else:
        law = rain_alarm_law_cached(config, rain_rate_mmph, float(texture_shape))
        chosen = thinned_rain_alarms(law, rng)
        c = grid.live_cnr[chosen]
        if np.isfinite(texture_shape):
            c = c * rain_alarm_textures(config, law, c, grid.live_reference[chosen], rng)
    hit = grid.live[chosen]
    ir, ia, ie = np.unravel_index(hit, grid.cnr.shape)
    n = config.cfar_reference_cells
    ref = rng.gamma(n, 1.0, len(hit)) * (1.0 + grid.live_reference[chosen])
    power = config.cfar_threshold_factor * ref + (1.0 + c) * rng.standard_exponential(len(hit))
    snr = np.maximum(power / (ref / n) - 1.0, 1e-3)  # what the radar measures against its reference
    az, el = grid.azimuth_rad[ia], grid.elevation_rad[ie]
    relative = drop_velocity_mps(rain_rate_mmph) - np.asarray(sensor_velocity_mps, float)
    return FalseAlarms(grid.range_m[ir], az, el, directions_of(az, el) @ relative, snr)
