"""The BEV figure writes a readable PNG for simulated frames (with truth) and for frames without truth."""

import dataclasses

import numpy as np

from sim.radar.figure import compensated_radial_velocity_mps, radar_bev_png
from sim.rig import Rig, minimal_rig, truckscenes_rig
from sim.simulate import Simulator
from tests.library_scenes import library_scene


def test_bev_png_is_written_atomically_with_and_without_truth(tmp_path):
    rig = Rig("mini", minimal_rig().lidars, truckscenes_rig().radars).with_lidar_columns(0.05)
    frame = Simulator(library_scene("highway_guardrails"), rig, seed=0).frame(0)
    out = radar_bev_png(frame, tmp_path / "figs" / "bev.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert sorted(p.name for p in out.parent.iterdir()) == ["bev.png"]  # no temporary file left
    bare = dataclasses.replace(frame, radar_truth=None, truth=None, ego_motion=None)
    assert compensated_radial_velocity_mps(bare, 0.1) is None
    assert radar_bev_png(bare, tmp_path / "bare.png").stat().st_size > 20_000


def test_compensation_zeroes_static_detections():
    rig = Rig("mini", minimal_rig().lidars, truckscenes_rig().radars).with_lidar_columns(0.05)
    frame = Simulator(library_scene("highway_guardrails", with_actors=False), rig, seed=0).frame(0)
    v = compensated_radial_velocity_mps(frame, 0.1)
    assert v is not None
    static = frame.radar_truth.origin == 0
    # static world, straight driving: |v_comp| is Doppler noise plus the small time-offset residual
    assert np.median(np.abs(v[static])) < 0.5
    assert np.median(np.abs(frame.radar.radial_velocity_mps()[static])) > 5.0
