"""The weather figures are written as PNGs, atomically (small rig, so this stays fast)."""

from pathlib import Path

from sim.rig import minimal_rig
from sim.weather.figure import simulate_presets, write_bev, write_points_vs_range
from tests.library_scenes import library_scene

PNG = b"\x89PNG\r\n\x1a\n"


def test_figures_are_written_as_png(tmp_path: Path):
    frames = simulate_presets(
        library_scene("highway_convoy"),
        minimal_rig().with_lidar_columns(0.05),
        ("clear", "heavy_rain", "dense_fog"),
    )
    assert frames[0].clutter_kind.sum() == 0 and frames[2].clutter_kind.any()
    bev = write_bev(frames, tmp_path / "sub" / "bev.png")
    curve = write_points_vs_range(frames, tmp_path / "range.png")
    for p in (bev, curve):
        assert p.read_bytes()[:8] == PNG and p.stat().st_size > 10_000
    assert sorted(q.name for q in tmp_path.rglob("*")) == ["bev.png", "range.png", "sub"]  # no temp files
