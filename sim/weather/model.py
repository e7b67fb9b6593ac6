"""Physical constants of the weather models, written once, each with its source (see docs/weather.md).

`WeatherModel` is the one config of the weather physics: size distributions, optics of drops and flakes,
the fog backscatter law, the lidar pulse and receiver near field, the Monte Carlo limits and the radar
rain coefficients. Conditions (visibility, rates) live in `Weather`; sweeps vary this with
`dataclasses.replace`.
"""

from __future__ import annotations

from dataclasses import dataclass

from dogflow.errors import InputError


def fresnel_normal_reflectance(refractive_index: float) -> float:
    """Power reflectance ((n - 1) / (n + 1))^2 of a smooth dielectric surface at normal incidence."""
    return ((refractive_index - 1.0) / (refractive_index + 1.0)) ** 2


@dataclass(frozen=True, kw_only=True)
class WeatherModel:
    """Parameters of the rain, snow and fog models and their lidar / radar coupling.

    Fog (Hahner et al., ICCV 2021):
      fog_backscatter_times_mor: beta * MOR = 0.046 (1/sr), so beta = 0.046 / MOR (m^-1 sr^-1).
      pulse_half_power_s: tau_H of the pulse P(t) = P0 sin^2(pi t / (2 tau_H)), 0 <= t <= 2 tau_H: 20 ns.
      overlap_start_m / overlap_full_m: transmitter / receiver overlap xi(r), 0 below 0.9 m, linear to 1 at
      1.0 m (the blind zone of a bistatic unit).
      near_field_coupling: eta, the fraction of the far-field receiver sensitivity that applies to the
      backscatter of the first metres of the beam, where the beam and the narrow receiver field of view of a
      bistatic long-range unit overlap only partly and the near image is defocused. Not published per sensor:
      0.01 is calibrated (docs/weather.md) so that the fog shell appears below a visibility of about 500 m
      and dominates below 100 m, and rain clutter stays rare (~4e-4 of beams at 10 mm/h). With eta = 1 the
      200 m @ 10 % sensor of this simulator would see the fog shell at any visibility below ~40 km and a
      drop in most beams in moderate rain, which real sensors do not. The sensor's range calibration of
      intensity compensates eta (reported intensity is calibrated reflectivity at every range), so eta
      lowers detectability, not reported intensity. Hard targets are modelled with full coupling.
    Rain (Marshall & Palmer 1948; LISA, Kilic et al. 2021):
      N(D) = rain_n0 exp(-Lambda D) m^-3 mm^-1, Lambda = rain_slope_coeff R^rain_slope_exponent mm^-1,
      D in [rain_min_diameter_mm, rain_max_diameter_mm] (drops above ~6 mm break up).
      water_refractive_index: 1.328 at 905 nm (Hale & Querry 1973); its Fresnel reflectance 0.0199 is the
      drop reflectance of LISA's return model rho_eq = 0.0199 min((D / D_beam)^2, 1).
      rain_envelope_rate_mmph: drops are sampled from the distribution at this rate and thinned to the
      actual rate with per-drop uniforms, so for one seed the drop sets of lower rates are subsets of those
      of higher rates (common random numbers; clutter grows monotonically with the rate). Must be >= the
      largest allowed rain rate.
    Snow (Gunn & Marshall 1958 as used by Hahner et al., CVPR 2022):
      N(D) = snow_n0_coeff R^snow_n0_exponent exp(-Lambda D), Lambda = snow_slope_coeff R^snow_slope_exponent,
      R the water-equivalent snowfall rate (mm/h) and D the melted (equal-mass drop) diameter in
      [snow_min_diameter_mm, snow_max_diameter_mm].
      Flake diameter from mass conservation with the snow density law rho_s = snow_density_coeff D_s^-b
      (g/cm^3, D_s in mm; Holroyd 1971: 0.17 / D_s): D_s = (D^3 / 0.17)^(1 / (3 - b)), at least D. A 4 mm
      melted drop is a 19 mm flake ("flakes up to ~2 cm").
      ice_refractive_index: 1.303 at 905 nm (Warren & Brandt 2008); a flake's single-scattering backscatter
      is modelled like a drop's, rho_eq = 0.017 min((D_s / D_beam)^2, 1). (The ~0.9 often quoted is the
      albedo of a snow pack, a multiple-scattering property; with 0.9 per flake most beams would return a
      flake, see docs/weather.md.)
    Shared:
      extinction_efficiency: Q_ext = 2, the large-particle limit (van de Hulst) for drops and flakes at
      905 / 1550 nm.
      particle_max_range_m: particles are sampled per beam up to this range (or the hard target); beyond it
      only their mean extinction acts.
      occlusion_min_fraction: particles covering at least this fraction of the beam cross-section (each
      removes at least 1 - exp(-2 Q_ext f) = 33 % of the two-way power) are sampled individually for the
      per-beam occlusion of the hard target; smaller ones act through the mean extinction. 0.1 (0.01
      samples millions of flakes per frame in heavy snow for little change).
      candidate_sigma_multiple: particles whose deterministic margin is below -k sigma (sigma: the lidar's
      detection_sigma_db) can never be detected and are not sampled for their returns; 5.
    Radar (ITU-R P.838-3 at 77 GHz): gamma = k R^alpha dB/km, horizontal polarisation k = 1.132,
      alpha = 0.718 (vertical 1.128, 0.707).
    """

    fog_backscatter_times_mor: float = 0.046
    pulse_half_power_s: float = 20e-9
    overlap_start_m: float = 0.9
    overlap_full_m: float = 1.0
    near_field_coupling: float = 0.01

    rain_n0_per_m3_mm: float = 8000.0
    rain_slope_coeff_per_mm: float = 4.1
    rain_slope_exponent: float = -0.21
    rain_min_diameter_mm: float = 0.1
    rain_max_diameter_mm: float = 6.0
    water_refractive_index: float = 1.328
    rain_envelope_rate_mmph: float = 300.0

    snow_n0_coeff: float = 7.6e3
    snow_n0_exponent: float = -0.87
    snow_slope_coeff_per_mm: float = 2.55
    snow_slope_exponent: float = -0.48
    snow_min_diameter_mm: float = 0.05
    snow_max_diameter_mm: float = 4.0
    snow_density_coeff: float = 0.17
    snow_density_exponent: float = 1.0
    ice_refractive_index: float = 1.303

    extinction_efficiency: float = 2.0
    particle_max_range_m: float = 30.0
    occlusion_min_fraction: float = 0.1
    candidate_sigma_multiple: float = 5.0

    radar_k: float = 1.132
    radar_alpha: float = 0.718

    def __post_init__(self) -> None:
        positive = (
            "fog_backscatter_times_mor",
            "pulse_half_power_s",
            "rain_n0_per_m3_mm",
            "rain_slope_coeff_per_mm",
            "snow_n0_coeff",
            "snow_slope_coeff_per_mm",
            "snow_density_coeff",
            "extinction_efficiency",
            "particle_max_range_m",
            "candidate_sigma_multiple",
            "radar_k",
            "radar_alpha",
        )
        for name in positive:
            value = getattr(self, name)
            if not value > 0 or value == float("inf"):
                raise InputError(f"weather model: {name} = {value!r}; allowed: a finite value > 0")
        if not 0 <= self.overlap_start_m < self.overlap_full_m:
            raise InputError("weather model: need 0 <= overlap_start_m < overlap_full_m")
        if not 0 < self.near_field_coupling <= 1:
            raise InputError(
                f"weather model: near_field_coupling = {self.near_field_coupling!r}; allowed: (0, 1]"
            )
        if not 0 < self.rain_min_diameter_mm < self.rain_max_diameter_mm:
            raise InputError("weather model: need 0 < rain_min_diameter_mm < rain_max_diameter_mm")
        if not 0 < self.snow_min_diameter_mm < self.snow_max_diameter_mm:
            raise InputError("weather model: need 0 < snow_min_diameter_mm < snow_max_diameter_mm")
        if not 0 <= self.snow_density_exponent < 3:
            raise InputError("weather model: snow_density_exponent allowed in [0, 3)")
        if not 0 < self.occlusion_min_fraction <= 1:
            raise InputError("weather model: occlusion_min_fraction allowed in (0, 1]")
        for name in ("water_refractive_index", "ice_refractive_index"):
            if not 1 < getattr(self, name) < 3:
                raise InputError(f"weather model: {name} allowed in (1, 3)")

    @property
    def drop_reflectance(self) -> float:
        """Fresnel reflectance of water at normal incidence (0.0199 at n = 1.328)."""
        return fresnel_normal_reflectance(self.water_refractive_index)

    @property
    def flake_reflectance(self) -> float:
        """Fresnel reflectance of ice at normal incidence (0.0173 at n = 1.303)."""
        return fresnel_normal_reflectance(self.ice_refractive_index)

    @property
    def pulse_length_m(self) -> float:
        """c tau_H (6 m at 20 ns): the pulse's echo kernel spans +-c tau_H / 2 around the reported range."""
        return 299_792_458.0 * self.pulse_half_power_s


DEFAULT_MODEL = WeatherModel()
