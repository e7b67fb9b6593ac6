"""dogflow.stages.radar stage 2 on hand-built stage 1 outputs (docs/testing.md, mutation testing):
which test runs, which vector it reads, and detections exactly at δ_dyn = 0.05 m/s and one ulp either side."""

import numpy as np

from dogflow.config import RadarConfig
from dogflow.stages.radar import CompensatedRadar, classify_dynamic

AT = 0.05
ABOVE, BELOW = np.nextafter(AT, 1.0), np.nextafter(AT, 0.0)


def _comp(v_comp, los_radar, vector=None):
    v_comp, los_radar = np.asarray(v_comp, float), np.asarray(los_radar, float)
    vector = v_comp[:, None] * los_radar if vector is None else np.asarray(vector, float)
    m = len(v_comp)
    return CompensatedRadar(los_radar, los_radar, np.zeros(m), np.zeros((m, 3)), v_comp, vector)


def test_norm_test_at_the_threshold_and_one_ulp_either_side():
    comp = _comp([AT, ABOVE, BELOW, -AT, -ABOVE], np.tile([1.0, 0.0, 0.0], (5, 1)))
    assert classify_dynamic(comp, RadarConfig()).tolist() == [False, True, False, False, True]


def test_per_axis_test_at_the_threshold_and_one_ulp_either_side():
    """u = (1, 0, 0) or (0, -1, 0): the one nonzero component of v_comp u is ±v_comp, exactly."""
    los = np.array([[1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0], [0, -1.0, 0], [1.0, 0, 0]])
    comp = _comp([AT, ABOVE, AT, ABOVE, BELOW], los)
    cfg = RadarConfig(dynamic_test="any_component")
    assert classify_dynamic(comp, cfg).tolist() == [False, True, False, True, False]


def test_norm_and_per_axis_tests_differ_on_an_oblique_line_of_sight():
    """v_comp = 0.06 m/s along u = (0.6, 0.8, 0): |v_comp| > 0.05, but its components 0.036 and 0.048 are
    not; v_comp = 0.04 along (1, 0, 0) is static to both; 0.5 along (0.6, 0.8, 0) dynamic to both."""
    los = np.array([[0.6, 0.8, 0.0], [1.0, 0.0, 0.0], [0.6, 0.8, 0.0]])
    comp = _comp([0.06, 0.04, 0.5], los)
    assert classify_dynamic(comp, RadarConfig()).tolist() == [True, False, True]
    per_axis = RadarConfig(dynamic_test="any_component")
    assert classify_dynamic(comp, per_axis).tolist() == [False, False, True]


def test_vector_use_reads_the_released_vector_not_v_comp_u():
    """Row 0: v_comp 0 but a 0.3 m/s vrel component across the line of sight; row 1: v_comp 1 m/s with the
    released vector 0 (vrel exactly cancelled by the ego term); row 2: the vector exactly at δ_dyn."""
    los = np.tile([1.0, 0.0, 0.0], (3, 1))
    vector = np.array([[0.0, 0.3, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -AT]])
    comp = _comp([0.0, 1.0, 0.0], los, vector)
    released = RadarConfig(dynamic_test="any_component", vrel_use="vector")
    assert classify_dynamic(comp, released).tolist() == [True, False, False]
    projected = RadarConfig(dynamic_test="any_component", vrel_use="projected")
    assert classify_dynamic(comp, projected).tolist() == [False, True, False]
    # the norm test reads v_comp whatever vrel_use says
    assert classify_dynamic(comp, RadarConfig(vrel_use="vector")).tolist() == [False, True, False]
