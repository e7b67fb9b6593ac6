"""Weather conditions in physical units, and named presets of real intensity classes.

Fog is given by the visibility V (m). Convention (`visibility_convention`):
  "mor" (default): V is the meteorological optical range, the distance at which a collimated beam keeps
      5 % of its power (WMO), alpha = ln(20) / V = 2.996 / V. Weather reports (METAR, road weather
      stations) give MOR, and the fog backscatter law beta = 0.046 / MOR of Hahner et al. is written for it.
  "koschmieder": V is the 2 % contrast visual range, alpha = ln(50) / V = 3.912 / V (a factor 1.31 denser
      fog for the same number).
Rain: rain rate (mm/h). Snow: snowfall rate in mm/h of water equivalent. Any combination is allowed;
clear (no fog, no precipitation) is the default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dogflow.errors import InputError
from dogflow.validation import bounded, choice, flag, real, validate
from sim.weather.model import DEFAULT_MODEL, WeatherModel
from sim.weather.surface import DEFAULT_SURFACE, SurfaceModel, water_film_depth_mm

VISIBILITY_CONVENTIONS = ("mor", "koschmieder")
CLUTTER_RETURNS = ("strongest", "last")
FOG_VISIBILITY_RANGE_M = (10.0, math.inf)
RAIN_RATE_RANGE_MMPH = (0.0, 300.0)
SNOWFALL_RATE_RANGE_MMPH = (0.0, 10.0)
WATER_FILM_RANGE_MM = (0.0, 10.0)
SNOW_COVER_RANGE = (0.0, 1.0)


@dataclass(frozen=True)
class Weather:
    """Conditions of one scenario.

    fog_visibility_m: visibility V (m, see `visibility_convention`), inf = no fog; allowed [10, inf].
    rain_rate_mmph: rain rate R (mm/h); allowed [0, 300]. snowfall_rate_mmph: water-equivalent snowfall
    rate (mm/h); allowed [0, 10] (the Gunn-Marshall fit was made for <= ~2.5 mm/h).
    clutter_return: which return a lidar beam reports when particles / fog compete with the hard target:
    "strongest" (default) or "last" (the farthest return above the detection threshold).
    visibility_convention: "mor" (alpha = ln20 / V, default) or "koschmieder" (alpha = 3.912 / V).
    model: the physical constants (sim.weather.model.WeatherModel).

    Road and traffic (sim.weather.road, sim.weather.spray; parameters in `surface`):
    water_film_mm: water film above the road texture (mm), allowed [0, 10]; None = derived from the rain
    rate (Gallaway's law, 0 without rain). A film without rain is a wet road after rain.
    road_snow_cover: fraction of the road covered by snow, allowed [0, 1]; None = 1 while snow falls,
    else 0 [ASSUMED: falling snow settles on the road].
    spray: whether vehicles throw up spray on a wet road and lift snow from a covered one (False: opt-in,
    as its Monte Carlo droplets cost ~7x a clear lidar frame in a convoy in heavy rain, docs/weather.md).
    surface: the road / spray constants (sim.weather.surface.SurfaceModel).
    """

    fog_visibility_m: float = bounded(math.inf, real(*FOG_VISIBILITY_RANGE_M, unit="m", special=(math.inf,)))
    rain_rate_mmph: float = bounded(0.0, real(*RAIN_RATE_RANGE_MMPH, unit="mm/h"))
    snowfall_rate_mmph: float = bounded(0.0, real(*SNOWFALL_RATE_RANGE_MMPH, unit="mm/h"))
    clutter_return: str = bounded("strongest", choice(*CLUTTER_RETURNS))
    visibility_convention: str = bounded("mor", choice(*VISIBILITY_CONVENTIONS))
    model: WeatherModel = DEFAULT_MODEL
    water_film_mm: float | None = bounded(None, real(*WATER_FILM_RANGE_MM, unit="mm", optional=True))
    road_snow_cover: float | None = bounded(None, real(*SNOW_COVER_RANGE, optional=True))
    spray: bool = bounded(False, flag())
    surface: SurfaceModel = DEFAULT_SURFACE

    def __post_init__(self) -> None:
        validate(self, "weather")
        if not isinstance(self.model, WeatherModel):
            raise InputError(f"weather.model: {self.model!r}; allowed: a sim.weather.WeatherModel")
        if not isinstance(self.surface, SurfaceModel):
            raise InputError(f"weather.surface: {self.surface!r}; allowed: a sim.weather.SurfaceModel")
        if self.rain_rate_mmph > self.model.rain_envelope_rate_mmph:
            raise InputError(
                f"weather.rain_rate_mmph: {self.rain_rate_mmph!r}; allowed: at most the model's "
                f"rain_envelope_rate_mmph ({self.model.rain_envelope_rate_mmph!r})"
            )

    @property
    def has_fog(self) -> bool:
        return math.isfinite(self.fog_visibility_m)

    @property
    def film_mm(self) -> float:
        """Water film above the road texture (mm): as given, else from the rain rate (Gallaway)."""
        if self.water_film_mm is not None:
            return float(self.water_film_mm)
        return water_film_depth_mm(self.rain_rate_mmph, self.surface)

    @property
    def is_wet(self) -> bool:
        """The road is wet: rain falls or a water film is given."""
        return self.rain_rate_mmph > 0.0 or (self.water_film_mm or 0.0) > 0.0

    @property
    def snow_cover(self) -> float:
        """Fraction of the road under snow: as given, else 1 while snow falls."""
        if self.road_snow_cover is not None:
            return float(self.road_snow_cover)
        return 1.0 if self.snowfall_rate_mmph > 0 else 0.0

    @property
    def is_clear(self) -> bool:
        """No fog, no precipitation, dry bare road: the lidar runs its clear-weather path unchanged."""
        return not (self.has_fog or self.rain_rate_mmph > 0.0 or self.snowfall_rate_mmph > 0.0) and not (
            self.is_wet or self.snow_cover > 0.0
        )


CLEAR = Weather()

WEATHER_PRESETS: dict[str, Weather] = {
    "clear": CLEAR,
    # Rain classes by rate (AMS Glossary: light <= 2.5 mm/h, moderate 2.6-7.6, heavy > 7.6;
    # UK Met Office: heavy 10-50 mm/h, violent > 50 mm/h).
    "light_rain": Weather(rain_rate_mmph=1.0),
    "moderate_rain": Weather(rain_rate_mmph=5.0),
    "heavy_rain": Weather(rain_rate_mmph=25.0),
    "violent_rain": Weather(rain_rate_mmph=100.0),
    # Snowfall classes by liquid-equivalent rate (SAE / FAA de-icing holdover-time guidance:
    # light 0.4-1.0 mm/h, moderate 1.0-2.5 mm/h, heavy > 2.5 mm/h).
    "light_snow": Weather(snowfall_rate_mmph=0.5),
    "moderate_snow": Weather(snowfall_rate_mmph=1.5),
    "heavy_snow": Weather(snowfall_rate_mmph=2.5),
    # Fog by visibility (WMO: fog below 1 km; UK Met Office "dense fog" below 50 m).
    "fog": Weather(fog_visibility_m=500.0),
    "dense_fog": Weather(fog_visibility_m=50.0),
}
"""Named conditions with their physical values; classes and sources in the comments and docs/weather.md."""


def weather_preset(name: str) -> Weather:
    """The preset called `name`; InputError listing the names otherwise."""
    try:
        return WEATHER_PRESETS[name]
    except KeyError:
        raise InputError(f"weather preset {name!r} unknown; allowed: {', '.join(WEATHER_PRESETS)}") from None
