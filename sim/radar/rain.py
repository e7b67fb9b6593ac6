"""Rain attenuation of radar echoes: ITU-R P.838-3 at 77 GHz, from the weather package.

gamma = k R^alpha dB/km (k_H = 1.132, alpha_H = 0.718 at 77 GHz: 5.9 dB/km at 10 mm/h, 18.8 dB/km at
50 mm/h), `sim.weather.radar_specific_attenuation_db_per_km` being the one implementation. An echo loses
gamma times its whole path through the rain: 2 gamma R for a direct return from range R, and the longer
path for a ghost (2 |M(t) - s| for an image, 4 R for the ego <-> target double bounce).
"""

from __future__ import annotations

import numpy as np

from sim.weather import radar_specific_attenuation_db_per_km

Array = np.ndarray


def specific_attenuation_db_per_km(rain_rate_mmph: float) -> float:
    """gamma (dB/km) at 77 GHz; raises InputError for a rain rate outside the weather package's range."""
    return radar_specific_attenuation_db_per_km(rain_rate_mmph)


def path_loss_db(path_length_m: Array, rain_rate_mmph: float) -> Array:
    """(N,) loss in dB of echoes whose total (out and back) path through rain is `path_length_m` (N,)."""
    return specific_attenuation_db_per_km(rain_rate_mmph) * np.asarray(path_length_m, dtype=np.float64) / 1e3


def two_way_loss_db(range_m: Array, rain_rate_mmph: float) -> Array:
    """(N,) loss in dB of a direct echo from range `range_m` (N,): 2 gamma R."""
    return path_loss_db(2.0 * np.asarray(range_m, dtype=np.float64), rain_rate_mmph)
