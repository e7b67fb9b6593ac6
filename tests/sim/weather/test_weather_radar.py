"""Rain attenuation at 77 GHz against ITU-R P.838-3."""

import numpy as np
import pytest

from dogflow.errors import InputError
from sim.weather import radar_specific_attenuation_db_per_km, radar_two_way_attenuation_db
from sim.weather.radar import radar_two_way_transmission


@pytest.mark.parametrize(("rate", "db_per_km"), [(10.0, 5.9), (50.0, 18.8)])
def test_p838_specific_attenuation(rate, db_per_km):
    assert radar_specific_attenuation_db_per_km(rate) == pytest.approx(db_per_km, abs=0.05)
    assert radar_specific_attenuation_db_per_km(rate) == pytest.approx(1.132 * rate**0.718, rel=1e-12)


def test_two_way_loss_over_300_m_at_10_mm_per_h_is_3_5_db():
    assert radar_two_way_attenuation_db(10.0, 300.0) == pytest.approx(3.5, abs=0.1)
    r = np.array([0.0, 100.0, 200.0])
    loss = radar_two_way_attenuation_db(25.0, r)
    np.testing.assert_allclose(loss, 2 * 1.132 * 25.0**0.718 * r / 1e3)
    np.testing.assert_allclose(radar_two_way_transmission(25.0, r), 10 ** (-loss / 10))


def test_no_rain_no_loss_and_bad_rates_are_rejected():
    assert radar_two_way_attenuation_db(0.0, 250.0) == 0.0
    with pytest.raises(InputError, match=r"rain_rate_mmph .* allowed: \[0, 300\] mm/h"):
        radar_two_way_attenuation_db(-1.0, 10.0)
    with pytest.raises(InputError):
        radar_specific_attenuation_db_per_km(float("nan"))
