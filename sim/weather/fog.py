"""Fog soft-target return (Hahner et al., ICCV 2021): the pulse integral over the fog along the beam.

The pulse P(t) = P0 sin^2(pi t / (2 tau_H)), 0 <= t <= 2 tau_H, scattered by fog of backscatter beta
(m^-1 sr^-1) at every range r, arrives as the convolution of the pulse with beta xi(r) exp(-2 alpha r) / r^2.
Hahner et al. write it with the range R of the pulse's leading edge,

    P_soft(R) ~ beta integral_0^{2 tau_H} sin^2(pi t / 2 tau_H) xi(r) exp(-2 alpha r) / r^2 dt,  r = R - ct/2.

A hard target is reported at its true range when the sensor times the echo's peak, i.e. R - c tau_H / 2;
with the same convention the soft return reported at range R0 is

    P_soft(R0) / P_threshold = eta pi beta integral cos^2(pi (R0 - r) / (c tau_H)) xi(r) e^(-2 alpha r) / r^2
                               dr / (0.1 / R10^2),   over |R0 - r| <= c tau_H / 2,

in the units of the hard-target power ratio rho cos(theta) T / R^2 / (0.1 / R10^2) (a Lambertian plate of
reflectance rho returns rho / pi per steradian, a fog slice dr returns beta dr). With tau_H = 20 ns
(c tau_H = 6 m) and the overlap ramp 0.9 -> 1.0 m this peaks at R0 = 1.5-1.7 m: the near-range fog
shell. Behind a hard target at R_h there is no fog, so the integral stops at R_h. Reported intensity is the
calibrated reflectivity P_soft R0^2 / eta (the sensor compensates eta like every range effect).

The peak (power ratio, range, intensity) is tabulated once per (lidar, weather) against the hard-target
range and interpolated per ray (no per-ray integration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sim.weather.model import WeatherModel
from sim.weather.particles import overlap

Array = np.ndarray

R_STEP_M = 0.005  # integration step along the beam
R0_STEP_M = 0.01  # reported-range grid of the soft return


def soft_return(
    reported_range_m: Array,
    alpha_per_m: float,
    beta_per_m_sr: float,
    threshold: float,
    model: WeatherModel,
    hard_range_m: float = math.inf,
) -> Array:
    """(M,) soft-target power ratio P_soft / P_threshold at reported ranges (M,) (m), fog up to hard_range_m.

    threshold: P_threshold in units of rho / R^2 (1/m^2), 0.1 / R10^2. Direct quadrature (for tests and
    figures; per-ray use goes through `FogResponse`).
    """
    r0 = np.asarray(reported_range_m, dtype=np.float64)
    half = 0.5 * model.pulse_length_m
    r = np.arange(model.overlap_start_m, r0.max() + half + R_STEP_M, R_STEP_M) + 0.5 * R_STEP_M
    f = _integrand(r, alpha_per_m, model) * (r < hard_range_m)
    x = r0[:, None] - r[None, :]
    kernel = np.where(np.abs(x) <= half, np.cos(math.pi * x / model.pulse_length_m) ** 2, 0.0)
    g = kernel @ f * R_STEP_M
    return model.near_field_coupling * math.pi * beta_per_m_sr * g / threshold


def _integrand(r: Array, alpha_per_m: float, model: WeatherModel) -> Array:
    return overlap(model, r) * np.exp(-2.0 * alpha_per_m * r) / r**2


@dataclass(frozen=True, eq=False)
class FogResponse:
    """Peak of the soft return against the hard-target range of a beam.

    hard_range_m: (H,) grid; power_ratio / peak_range_m / intensity: (H,) the peak's P / P_threshold,
    reported range (m) and reported intensity when the beam's hard target is at that range. Beyond the grid
    (and for beams without a hard target) the fog is untruncated: full_* (scalars).
    """

    hard_range_m: Array
    power_ratio: Array
    peak_range_m: Array
    intensity: Array

    def power_ratio_at(self, hard_range_m: Array) -> Array:
        """(N,) P / P_threshold of the fog return of beams with hard targets at ranges (N,) (inf: none)."""
        return np.interp(
            hard_range_m, self.hard_range_m, self.power_ratio, left=0.0, right=self.power_ratio[-1]
        )

    def range_and_intensity_at(self, hard_range_m: Array) -> tuple[Array, Array]:
        """(N,) reported range (m) and intensity of the fog return for hard-target ranges (N,)."""
        g = self.hard_range_m
        return (
            np.interp(hard_range_m, g, self.peak_range_m, right=self.peak_range_m[-1]),
            np.interp(hard_range_m, g, self.intensity, left=0.0, right=self.intensity[-1]),
        )

    @property
    def full_power_ratio(self) -> float:
        return float(self.power_ratio[-1])

    @property
    def full_peak_range_m(self) -> float:
        return float(self.peak_range_m[-1])


@lru_cache(maxsize=64)
def fog_response(
    alpha_per_m: float, beta_per_m_sr: float, threshold: float, model: WeatherModel
) -> FogResponse:
    """Tabulate the soft-return peak for hard targets from overlap_start_m to where they stop mattering.

    alpha_per_m: total extinction (fog + precipitation); beta_per_m_sr: fog backscatter (m^-1 sr^-1);
    threshold: 0.1 / R10^2.
    """
    half = 0.5 * model.pulse_length_m
    start = model.overlap_start_m
    r0 = np.arange(start, start + half + 2.5, R0_STEP_M)  # reported ranges where a peak can sit
    edges = np.arange(start, r0[-1] + half + R_STEP_M, R_STEP_M)
    r = edges[:-1] + 0.5 * R_STEP_M  # midpoints
    f = _integrand(r, alpha_per_m, model) * R_STEP_M
    x = r0[:, None] - r[None, :]
    kernel = np.where(np.abs(x) <= half, np.cos(math.pi * x / model.pulse_length_m) ** 2, 0.0)
    scale = model.near_field_coupling * math.pi * beta_per_m_sr / threshold
    full = kernel @ f  # (R0,) soft return with fog all along the beam
    full_peak = int(np.argmax(full))
    # hard targets beyond the full peak's kernel do not change the peak: tabulate up to there
    last = min(int(np.searchsorted(edges[1:], r0[full_peak] + half)) + 1, len(r))
    truncated = np.cumsum(kernel[:, :last] * f[None, :last], axis=1)  # column j: fog up to edges[j + 1]
    peak_index = np.argmax(truncated, axis=0)
    ratio = scale * truncated[peak_index, np.arange(last)]
    hard = edges[1 : last + 1]
    peak_r0 = r0[peak_index]
    ratio = np.concatenate([[0.0], ratio, [scale * full[full_peak]]])
    peak_r0 = np.concatenate([[r0[0]], peak_r0, [r0[full_peak]]])
    hard = np.concatenate([[start], hard, [hard[-1] + R_STEP_M]])
    intensity = ratio * threshold * peak_r0**2 / model.near_field_coupling
    return FogResponse(hard, ratio, peak_r0, intensity)
