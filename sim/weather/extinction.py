"""Extinction alpha (1/m) of fog, rain and snow at lidar wavelengths, and two-way transmission.

Fog: alpha = ln(20) / V (V the meteorological optical range, "mor") or ln(50) / V = 3.912 / V
(Koschmieder's 2 % contrast, "koschmieder"); backscatter beta = 0.046 / MOR (m^-1 sr^-1) with
MOR = ln(20) / alpha (Hahner et al. 2021).
Rain and snow: alpha = (pi / 4) Q_ext integral D_opt^2 N(D) dD over the size distribution, Q_ext = 2
(large-particle limit). For Marshall-Palmer rain this is, in closed form,
alpha = (pi / 4) Q N0 (2 / Lambda^3) [P(3, Lambda D_max) - P(3, Lambda D_min)] (P: regularised lower
incomplete gamma), about 0.36 R^0.63 1/km. Snow: Gunn-Marshall in melted diameter, flake diameter from
the snow density law, integrated numerically.
Two-way transmission of an echo from range R: T(R) = exp(-2 alpha R).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.integrate import simpson
from scipy.special import gammainc

from sim.weather.conditions import Weather
from sim.weather.model import WeatherModel

Array = np.ndarray

LN20 = math.log(20.0)  # 5 % transmission: meteorological optical range (WMO)
LN50 = math.log(50.0)  # 2 % contrast: Koschmieder's visual range
DB_PER_NEPER_POWER = 10.0 / math.log(10.0)  # 4.343 dB per unit of alpha * path (power)


def fog_extinction_per_m(visibility_m: float, convention: str = "mor") -> float:
    """Fog alpha (1/m) from visibility V (m): ln20 / V ("mor") or 3.912 / V ("koschmieder"); 0 for V = inf."""
    if not math.isfinite(visibility_m):
        return 0.0
    return (LN20 if convention == "mor" else LN50) / visibility_m


def fog_backscatter_per_m_sr(alpha_fog_per_m: float, model: WeatherModel) -> float:
    """Fog beta (m^-1 sr^-1) = 0.046 / MOR with MOR = ln20 / alpha (Hahner et al. 2021)."""
    return model.fog_backscatter_times_mor * alpha_fog_per_m / LN20


def two_way_transmission(alpha_per_m: float | Array, range_m: float | Array) -> Array:
    """T = exp(-2 alpha R): power left of an echo from range R (m) after crossing the medium twice."""
    return np.exp(-2.0 * np.asarray(alpha_per_m, dtype=np.float64) * np.asarray(range_m, dtype=np.float64))


def one_way_db_per_km(alpha_per_m: float) -> float:
    """One-way specific attenuation in dB/km of an extinction coefficient alpha (1/m)."""
    return DB_PER_NEPER_POWER * alpha_per_m * 1e3


@dataclass(frozen=True)
class SizeDistribution:
    """Exponential size distribution N(D) = n0 exp(-slope D) (m^-3 mm^-1) on [d_min, d_max] (mm).

    D is the sampling diameter (raindrop diameter; for snow the melted diameter). The optical diameter
    D_opt (what intercepts the beam) is D for rain and the flake diameter for snow: see `optical_mm`.
    density_coeff / density_exponent: snow density law rho_s = a D_s^-b (g/cm^3); None for rain.
    """

    n0_per_m3_mm: float
    slope_per_mm: float
    d_min_mm: float
    d_max_mm: float
    density_coeff: float | None = None
    density_exponent: float = 1.0

    def density(self, d_mm: Array) -> Array:
        """(N,) number density per mm of diameter, m^-3 mm^-1 (0 outside [d_min, d_max])."""
        d = np.asarray(d_mm, dtype=np.float64)
        inside = (d >= self.d_min_mm) & (d <= self.d_max_mm)
        return np.where(inside, self.n0_per_m3_mm * np.exp(-self.slope_per_mm * d), 0.0)

    def count_above(self, d_mm: Array) -> Array:
        """(N,) number per m^3 of particles with sampling diameter in [max(d, d_min), d_max]."""
        d = np.clip(np.asarray(d_mm, dtype=np.float64), self.d_min_mm, self.d_max_mm)
        lam = self.slope_per_mm
        return self.n0_per_m3_mm / lam * (np.exp(-lam * d) - np.exp(-lam * self.d_max_mm))

    def optical_mm(self, d_mm: Array) -> Array:
        """(N,) optical diameter (mm): D for rain; flake diameter (D^3 / a)^(1 / (3 - b)) >= D for snow."""
        d = np.asarray(d_mm, dtype=np.float64)
        if self.density_coeff is None:
            return d
        flake = (d**3 / self.density_coeff) ** (1.0 / (3.0 - self.density_exponent))
        return np.maximum(flake, d)

    def sampling_mm(self, optical_mm: Array) -> Array:
        """(N,) inverse of `optical_mm`: the sampling diameter whose optical diameter is `optical_mm`."""
        s = np.asarray(optical_mm, dtype=np.float64)
        if self.density_coeff is None:
            return s
        melted = np.cbrt(self.density_coeff * s ** (3.0 - self.density_exponent))
        return np.minimum(melted, s)


def rain_distribution(rate_mmph: float, model: WeatherModel) -> SizeDistribution:
    """Marshall-Palmer: N0 = 8000 m^-3 mm^-1, Lambda = 4.1 R^-0.21 mm^-1."""
    return SizeDistribution(
        model.rain_n0_per_m3_mm,
        model.rain_slope_coeff_per_mm * rate_mmph**model.rain_slope_exponent,
        model.rain_min_diameter_mm,
        model.rain_max_diameter_mm,
    )


def snow_distribution(rate_mmph: float, model: WeatherModel) -> SizeDistribution:
    """Gunn-Marshall (melted diameter): N0 = 7.6e3 R^-0.87 m^-3 mm^-1, Lambda = 2.55 R^-0.48 mm^-1."""
    return SizeDistribution(
        model.snow_n0_coeff * rate_mmph**model.snow_n0_exponent,
        model.snow_slope_coeff_per_mm * rate_mmph**model.snow_slope_exponent,
        model.snow_min_diameter_mm,
        model.snow_max_diameter_mm,
        model.snow_density_coeff,
        model.snow_density_exponent,
    )


def rain_extinction_per_m(rate_mmph: float, model: WeatherModel) -> float:
    """Marshall-Palmer rain alpha (1/m) in closed form over [d_min, d_max] with Q_ext (~0.36 R^0.63 /km)."""
    if rate_mmph <= 0:
        return 0.0
    dist = rain_distribution(rate_mmph, model)
    lam = dist.slope_per_mm
    moment2 = 2.0 / lam**3 * (gammainc(3.0, lam * dist.d_max_mm) - gammainc(3.0, lam * dist.d_min_mm))
    return float(math.pi / 4.0 * model.extinction_efficiency * dist.n0_per_m3_mm * moment2 * 1e-6)


@lru_cache(maxsize=256)
def snow_extinction_per_m(rate_mmph: float, model: WeatherModel) -> float:
    """Snow alpha (1/m): (pi / 4) Q integral D_flake^2 N(D) dD (Simpson on 4001 points of melted diameter)."""
    if rate_mmph <= 0:
        return 0.0
    dist = snow_distribution(rate_mmph, model)
    d = np.linspace(dist.d_min_mm, dist.d_max_mm, 4001)
    integrand = dist.optical_mm(d) ** 2 * dist.density(d)
    return float(math.pi / 4.0 * model.extinction_efficiency * simpson(integrand, x=d) * 1e-6)


@dataclass(frozen=True)
class Extinction:
    """Extinction coefficients (1/m) of one weather by cause, and the fog backscatter (m^-1 sr^-1)."""

    fog_per_m: float
    rain_per_m: float
    snow_per_m: float
    fog_backscatter_per_m_sr: float

    @property
    def total_per_m(self) -> float:
        return self.fog_per_m + self.rain_per_m + self.snow_per_m


def extinction(weather: Weather) -> Extinction:
    """alpha of every cause present in `weather` (0 for absent ones)."""
    m = weather.model
    fog = fog_extinction_per_m(weather.fog_visibility_m, weather.visibility_convention)
    return Extinction(
        fog,
        rain_extinction_per_m(weather.rain_rate_mmph, m),
        snow_extinction_per_m(weather.snowfall_rate_mmph, m),
        fog_backscatter_per_m_sr(fog, m),
    )
