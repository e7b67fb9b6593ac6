"""Parameters of what the road and the traffic on it add to the weather: water film, wet and snowy road
reflectance, tire spray and lifted snow (one config, each field with its unit, bounds and source).

`SurfaceModel` is the config; `PlumeSpecies` describes one kind of plume (water spray, lifted snow).
Models: sim.weather.road (film depth, wet / snowy road, road mirror), sim.weather.spray (plumes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from dogflow.categories import AV2
from dogflow.errors import InputError

HEAVY_VEHICLES = frozenset(
    int(c)
    for c in (
        AV2.TRUCK,
        AV2.TRUCK_CAB,
        AV2.BOX_TRUCK,
        AV2.BUS,
        AV2.ARTICULATED_BUS,
        AV2.SCHOOL_BUS,
        AV2.LARGE_VEHICLE,
        AV2.VEHICULAR_TRAILER,
    )
)
"""AV2 classes with twin tyres / wide single tyres and a tall wake (a truck's plume dwarfs a car's)."""
LIGHT_VEHICLES = frozenset(int(c) for c in (AV2.REGULAR_VEHICLE, AV2.MOTORCYCLE))


def _check(owner: str, obj: object) -> None:
    """Every float field must be finite and > 0 unless its name is in `_zero_ok` (then >= 0)."""
    zero_ok = getattr(obj, "_zero_ok", ())
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if not isinstance(value, float):
            continue
        low_ok = value >= 0 if f.name in zero_ok else value > 0
        if not (math.isfinite(value) and low_ok):
            bound = ">= 0" if f.name in zero_ok else "> 0"
            raise InputError(f"{owner}: {f.name} = {value!r}; allowed: a finite value {bound}")


@dataclass(frozen=True, kw_only=True)
class PlumeSpecies:
    """A plume of particles lifted behind vehicles (water spray or snow), as sim.weather.spray models it.

    diameter_mm: particle diameter D (mm), one size (the Sauter mean that sets extinction). Spray: 0.2 mm
      [ASSUMED: the smallest droplets of a tyre's water sheet are of the order of the sheet thickness,
      ~100 um (Plocher, Browand & Radovich, tyre spray rig), ligaments break into larger ones].
      Lifted snow: 0.3 mm ice grains [ASSUMED: the broken crystals of a trafficked snow cover, between
      fresh-snow grain sizes 0.1-1 mm].
    fall_speed_mps: terminal fall speed v_t (m/s). Spray: 0.72 m/s at D = 0.2 mm (Gunn & Kinzer 1949;
      Stokes' law would give 1.2 m/s, invalid at this particle Reynolds number ~10). Snow grains:
      0.5 m/s [ASSUMED: between single crystals ~0.3 m/s and aggregates ~1 m/s, Locatelli & Hobbs 1974].
    particle_density_kg_m3: 1000 (water) or 917 (ice).
    lidar_ratio_sr: extinction-to-backscatter ratio S = alpha / beta (sr) at 905 nm. Spray: 65 sr, the
      ratio of this simulator's fog law (alpha = ln20 / MOR, beta = 0.046 / MOR, Hahner et al. 2021), so a
      cloud of fine droplets backscatters as fog does (cloud-lidar studies give 18.8 sr for water clouds at
      905 nm, O'Connor et al. 2004: 3.5x brighter; the fog law keeps the two models consistent). Snow:
      25 sr [ASSUMED: ice-cloud lidar ratios are reported around 20-30 sr].
    kind: the ClutterKind of its returns (4 spray, 6 snow swirl).
    """

    diameter_mm: float
    fall_speed_mps: float
    particle_density_kg_m3: float
    lidar_ratio_sr: float
    kind: int

    def __post_init__(self) -> None:
        _check("plume species", self)

    def extinction_per_kg(self) -> float:
        """alpha per mass concentration (m^2/kg): (pi/4) D^2 Q / (rho pi D^3 / 6) = 3 / (rho D) with Q = 2."""
        return 3.0 / (self.particle_density_kg_m3 * self.diameter_mm * 1e-3)


WATER_SPRAY = PlumeSpecies(
    diameter_mm=0.2, fall_speed_mps=0.72, particle_density_kg_m3=1000.0, lidar_ratio_sr=65.0, kind=4
)
LIFTED_SNOW = PlumeSpecies(
    diameter_mm=0.3, fall_speed_mps=0.5, particle_density_kg_m3=917.0, lidar_ratio_sr=25.0, kind=6
)


@dataclass(frozen=True, kw_only=True)
class SurfaceModel:
    """Road water film, wet / snowy road optics and the spray / snow plumes of vehicles.

    Water film (Gallaway et al. 1971, TTI; the water above the texture asperities):
      WFD = film_coeff TXD^0.11 L^0.43 I^0.59 S^-0.42 - TXD (mm; TXD mm, L m, I mm/h, S m/m), 0 when negative.
      film_coeff: 0.01485, the metric form of Gallaway's law as quoted in pavement-drainage guidance
        (0.003726 with inches and feet) [ASSUMED: the metric constant is quoted from secondary sources, not
        checked against the original report]. texture_depth_mm: mean texture depth TXD 1.0 mm (dense
        asphalt 0.5-1.5 mm; the sand-patch MTD is by definition the void volume per area, ASTM E965, so a
        saturated texture holds TXD mm of water). drainage_length_m: 7.0 m (two 3.5 m lanes drain across the
        carriageway). cross_slope: 0.025 (2.5 % crossfall, the common motorway value). Bounds: all > 0.
    Wet road (Lekner & Dorf 1988, "Why some things are darker when wet", Appl. Opt. 27):
      the fraction `min(WFD / TXD, 1)` of the road is flooded (a smooth water film over the asperities;
      [ASSUMED] linear in WFD / TXD, patches larger than a beam footprint). A beam on a flooded patch sees the
      pavement through the film: rho_eff = rho (1 - R(theta))^2 / (n^2 (1 - rho r_int)) with R the Fresnel
      reflectance of water at the beam's incidence, n = 1.328 and r_int = 1 - (1 - r_ext) / n^2 the internal
      reflectance of diffuse light; on the rest (damp texture) R(theta) is replaced by the diffuse average
      r_ext. diffuse_water_reflectance: r_ext = 0.066 (Lekner & Dorf). The flooded patch also mirrors the
      beam (power R(theta)) to whatever lies along the reflected ray (sim.weather.road).
    Snow cover: snow_road_reflectance 0.8 at 905 nm (fresh snow albedo falls from ~0.95 in the visible to
      ~0.8 at 0.9 um, Warren 1982), used on the covered fraction of the road.
    Spray emitters (sim.weather.spray):
      spray_fraction: the share of the water a tyre picks up that becomes airborne fine spray at
        spray_reference_speed_mps, growing linearly with speed [ASSUMED: 0.003 at 25 m/s, so the near wake of
        a truck at 90 km/h in heavy rain has an optical visibility (MOR) of the order of 100 m; the splash
        (large
        drops) falls back ballistically and is not modelled, Dumas & Lemay]. spray_reference_speed_mps: 25
        m/s. min_spray_speed_mps: 5 m/s [ASSUMED: no spray
        cloud at walking pace].
      heavy_track_width_m / light_track_width_m: width of water picked up per wheel track, 0.6 m (twin
        295-315 mm tyres) and 0.2 m (a 205 mm car tyre) (tyre sizes of ETRTO classes).
      lateral_sigma_m: initial lateral spread of a track's plume 0.3 m (about a tyre width) [ASSUMED];
      eddy_diffusivity_m2_s: K of the wake turbulence, sigma_y(t)^2 = sigma_0^2 + 2 K t, 0.5 m^2/s [ASSUMED:
        wake velocity ~1 m/s times eddy size ~0.5 m].
      wake_height_factor: the spray is mixed up to this fraction of the vehicle height in the near wake
        (1.0 [ASSUMED]: spray clouds reach the top of a truck's trailer, Dumas & Lemay's Fig. 1).
      Plume lifetime T = H / v_t (the cloud's top settles at the fall speed), length v T: arXiv 2108.10800
      reports perception disturbed up to ~4 s after a cutting car; here a 1.5 m car wake lives 2.1 s, a
      4 m truck's 5.6 s.
      snow_lift_we_mm: loose snow (water equivalent, mm) lifted per metre of wheel track on a snow-covered
        road at the reference speed, 0.003 mm [ASSUMED: a fraction of a per cent of a
        ~1 mm w.e. loose layer].
      spray_echo_range_m: the plume's echo is computed within this range of the lidar, 15 m: an optically
        thick cloud (rho_eq = pi / (2 S) = 0.024) with the near-field coupling eta that all atmospheric
        returns share (sim.weather.model) reaches a 200 m @
        10 % lidar's threshold at 9.8 m (R10 sqrt(eta rho_eq / 0.1)); the margin covers the detection
        fluctuation. The plume's occlusion (its drawn droplets) acts at every range.
    """

    film_coeff: float = 0.01485
    texture_depth_mm: float = 1.0
    drainage_length_m: float = 7.0
    cross_slope: float = 0.025
    diffuse_water_reflectance: float = 0.066
    snow_road_reflectance: float = 0.8

    spray_fraction: float = 0.003
    spray_reference_speed_mps: float = 25.0
    min_spray_speed_mps: float = 5.0
    heavy_track_width_m: float = 0.6
    light_track_width_m: float = 0.2
    lateral_sigma_m: float = 0.3
    eddy_diffusivity_m2_s: float = 0.5
    wake_height_factor: float = 1.0
    snow_lift_we_mm: float = 0.003

    spray_echo_range_m: float = 15.0

    spray: PlumeSpecies = field(default=WATER_SPRAY)
    snow: PlumeSpecies = field(default=LIFTED_SNOW)

    _zero_ok = ("spray_fraction", "snow_lift_we_mm", "min_spray_speed_mps")

    def __post_init__(self) -> None:
        _check("surface model", self)
        if not 0 < self.diffuse_water_reflectance < 1 or not 0 < self.snow_road_reflectance <= 1:
            raise InputError("surface model: reflectances allowed in (0, 1]")
        if not 0 < self.wake_height_factor <= 2:
            raise InputError("surface model: wake_height_factor allowed in (0, 2]")


DEFAULT_SURFACE = SurfaceModel()


def water_film_depth_mm(rain_rate_mmph: float, surface: SurfaceModel) -> float:
    """Gallaway's water film depth above the texture (mm) for a rain rate (mm/h); 0 when dry or negative."""
    if rain_rate_mmph <= 0:
        return 0.0
    s = surface
    depth = (
        s.film_coeff
        * s.texture_depth_mm**0.11
        * s.drainage_length_m**0.43
        * rain_rate_mmph**0.59
        * s.cross_slope**-0.42
        - s.texture_depth_mm
    )
    return max(float(depth), 0.0)
