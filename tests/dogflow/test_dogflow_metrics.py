"""Flow metrics on hand-built arrays with known values; empty bins are missing, not zero."""

import numpy as np
import pytest

from dogflow.metrics import EvalConfig, FlowMetrics


def _get(rows, metric, cls, motion, rbin):
    hits = [r for r in rows if (r.metric, r.cls, r.motion, r.range_bin) == (metric, cls, motion, rbin)]
    assert len(hits) == 1, (metric, cls, motion, rbin)
    return hits[0]


def _frame():
    """Four points, no ego motion, dt 0.1: a car point at 10 m moving 1.0 m/frame (est 0.7 -> EPE 0.3),
    a car point at 40 m moving 0.5 m/frame (est 0.5 -> EPE 0), a static background point at 60 m with
    est 0.1 (EPE 0.1, predicted dynamic), a static car point at 20 m (EPE 0)."""
    pts = np.array([[10.0, 0, 0], [40.0, 0, 0], [60.0, 0, 0], [0, 20.0, 0]])
    gt = np.array([[1.0, 0, 0], [0.5, 0, 0], [0, 0, 0], [0, 0, 0]])
    est = np.array([[0.7, 0, 0], [0.5, 0, 0], [0.1, 0, 0], [0, 0, 0]])
    cat = np.array([19, 19, 0, 19], np.uint8)
    return pts, est, gt, np.eye(4), np.ones(4, bool), cat, 0.1


def test_range_wise_epe_iou_and_missing_bins():
    m = FlowMetrics()
    m.add(*_frame())
    rows = m.rows()
    assert _get(rows, "range-wise EPE", "all", "dynamic", "0-35").value == pytest.approx(0.3)
    assert _get(rows, "range-wise EPE", "all", "dynamic", "35-50").value == pytest.approx(0.0)
    miss = _get(rows, "range-wise EPE", "all", "dynamic", "75-100")
    assert miss.value is None and miss.count == 0
    assert _get(rows, "range-wise EPE", "all", "static", "50-75").value == pytest.approx(0.1)
    mean = _get(rows, "range-wise EPE", "all", "dynamic", "mean")
    assert mean.value is None and mean.count == 2  # the five-bin mean is missing while bins are empty
    assert _get(rows, "range-wise EPE", "all", "dynamic", "35+ summary").value == pytest.approx(0.0)
    # IoU: predicted dynamic {0, 1, 2}, true dynamic {0, 1}
    assert _get(rows, "dynamic IoU", "all", "all", "all").value == pytest.approx(2 / 3)
    assert _get(rows, "dynamic IoU", "all", "all", "50-75").value == pytest.approx(0.0)
    assert _get(rows, "dynamic IoU", "all", "all", "100+").value is None


def test_count_weighted_accumulation_and_three_way():
    m = FlowMetrics()
    m.add(*_frame())
    pts, est, gt, em, valid, cat, dt = _frame()
    est2 = est.copy()
    est2[0] = [1.0, 0, 0]  # perfect on the near mover in frame 2
    m.add(pts, est2, gt, em, valid, cat, dt)
    rows = m.rows()
    assert _get(rows, "range-wise EPE", "all", "dynamic", "0-35").value == pytest.approx(0.15)
    assert _get(rows, "range-wise EPE", "all", "dynamic", "0-35").count == 2
    fd = _get(rows, "three-way EPE", "FD", "", "all")
    assert fd.value == pytest.approx(np.mean([0.15, 0.0])) and fd.count == 2
    assert _get(rows, "three-way EPE", "FS", "", "all").value == pytest.approx(0.0)
    assert _get(rows, "three-way EPE", "BS", "", "all").value == pytest.approx(0.1)
    assert _get(rows, "three-way EPE", "mean", "", "all").value == pytest.approx((0.075 + 0 + 0.1) / 3)


def test_three_way_radius_and_ego_motion_removed():
    cfg = EvalConfig(three_way_radius_m=35.0)
    m = FlowMetrics(cfg)
    pts, est, gt, _, valid, cat, dt = _frame()
    em = np.eye(4)
    em[:3, 3] = [-2.0, 0, 0]  # ego drives 2 m: both flows include it
    m.add(pts, est + em[:3, 3], gt + em[:3, 3], em, valid, cat, dt)
    rows = m.rows()
    assert _get(rows, "three-way EPE", "FD", "", "xy<=35").value == pytest.approx(0.3)  # 40 m point left out
    assert _get(rows, "three-way EPE", "BS", "", "xy<=35").value is None
    assert _get(rows, "dynamic IoU", "all", "all", "all").value == pytest.approx(2 / 3)


def test_bucket_normalized_epe():
    m = FlowMetrics()
    pts = np.array([[10.0, 0, 0], [12.0, 0, 0], [5.0, 5, 0], [50.0, 0, 0]])
    gt = np.array([[1.0, 0, 0], [1.0, 0, 0], [0, 0, 0], [1.0, 0, 0]])
    est = np.array([[0.8, 0, 0], [0.9, 0, 0], [0, 0.02, 0], [0, 0, 0]])
    cat = np.array([19, 19, 0, 19], np.uint8)
    m.add(pts, est, gt, np.eye(4), np.ones(4, bool), cat, 0.1)
    rows = m.rows()
    # CAR bucket [1.0, 1.04): mean EPE 0.15 / mean speed 1.0 (the 50 m point is outside |xy| <= 35)
    assert _get(rows, "bucket-normalized EPE", "CAR", "dynamic", "xy<=35").value == pytest.approx(0.15)
    assert _get(rows, "bucket-normalized EPE", "BACKGROUND", "static", "xy<=35").value == pytest.approx(0.02)
    assert _get(rows, "bucket-normalized EPE", "PEDESTRIAN", "dynamic", "xy<=35").value is None
    assert _get(rows, "bucket-normalized EPE", "mean", "dynamic", "xy<=35").value == pytest.approx(0.15)


def test_invalid_and_ground_points_are_excluded():
    pts, est, gt, em, valid, cat, dt = _frame()
    valid = np.array([False, True, True, True])
    m = FlowMetrics()
    m.add(pts, est, gt, em, valid, cat, dt)
    assert _get(m.rows(), "range-wise EPE", "all", "dynamic", "0-35").value is None
