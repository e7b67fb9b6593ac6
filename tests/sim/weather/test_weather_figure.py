"""The figure script writes both PNGs (small rig, so this stays fast)."""

from pathlib import Path

from sim.rig import minimal_rig
from sim.weather.figure import main, simulate_presets, write_bev, write_points_vs_range

PNG = b"\x89PNG\r\n\x1a\n"


def test_figures_are_written_as_png(tmp_path: Path):
    frames = simulate_presets(
        ("clear", "heavy_rain", "dense_fog"), rig=minimal_rig().with_lidar_columns(0.05)
    )
    assert frames[0].clutter_kind.sum() == 0 and frames[2].clutter_kind.any()
    bev = write_bev(frames, tmp_path / "sub" / "bev.png")
    curve = write_points_vs_range(frames, tmp_path / "range.png")
    for p in (bev, curve):
        assert p.read_bytes()[:8] == PNG and p.stat().st_size > 10_000
    assert sorted(q.name for q in tmp_path.rglob("*")) == [
        "bev.png",
        "range.png",
        "sub",
    ]  # no temp files left


def test_command_line_regenerates_both_figures(tmp_path: Path, capsys, monkeypatch):
    import sim.weather.figure as figure

    monkeypatch.setattr(figure, "FIGURE_PRESETS", ("clear", "light_snow"))
    monkeypatch.setattr(figure, "minimal_rig", lambda: minimal_rig().with_lidar_columns(0.05))
    main([str(tmp_path)])
    out = capsys.readouterr().out
    assert "weather_bev.png" in out and "weather_points_vs_range.png" in out
    assert (tmp_path / "weather_bev.png").read_bytes()[:8] == PNG
