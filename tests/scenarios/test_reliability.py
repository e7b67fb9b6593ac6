"""Reliability of the scenario side: safe output names, nonsense refused with one line, bounded work,
round trips of resolved scenarios, odd files given as scenarios, output modes, and Ctrl-C."""

import copy
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
import trimesh

from dogflow.errors import InputError
from scenarios import budget, cli
from scenarios.build import build
from scenarios.outputs import file_mode, output_path
from scenarios.spec import LIBRARY, library_names, load_scenario, parse_scenario

BASE = {
    "scenario": {"name": "t", "frames": 2, "rig": "minimal"},
    "road": {"length_m": 200.0, "width_m": 20.0},
    "actor": [{"kind": "car", "position_m": [20.0, 0.0], "speed_mps": 12.0}],
    "lidar": {"azimuth_columns_scale": 0.01},
}


def with_key(path, value, doc=BASE):
    out = copy.deepcopy(doc)
    node = out
    *parents, leaf = path.split(".")
    for part in parents:
        name, _, index = part.partition("[")
        node = node.setdefault(name, {}) if not index else node[name][int(index[:-1])]
    node[leaf] = value
    return out


def refused(doc, base_dir="."):
    with pytest.raises(InputError) as info:
        build(parse_scenario(doc, "t.toml", base_dir))
    text = str(info.value)
    assert text.startswith("t.toml: ") and "\n" not in text and "; allowed: " in text, text
    return text


@pytest.mark.parametrize(
    "name", ["../../escaped", "/tmp/abs", "", ".", "..", "a/b", "x\n", "a\x00b", ".hidden", "a" * 65, "a\\b"]
)
def test_a_scenario_name_is_a_plain_file_stem(name):
    assert refused(with_key("scenario.name", name)).startswith("t.toml: scenario.name: ")


def test_every_output_path_stays_directly_inside_out(tmp_path):
    assert output_path(tmp_path, "a.h5") == (tmp_path / "a.h5").resolve()
    for name in ("../a.h5", "/etc/a.h5", "sub/a.h5", "", "."):
        with pytest.raises(InputError, match=r"allowed: a file directly inside"):
            output_path(tmp_path, name)


@pytest.mark.parametrize(
    ("path", "value", "key"),
    [
        ("ego.x_m", 1e300, "ego.x_m: 1e+300"),
        ("ego.x_m", float("inf"), "ego.x_m: inf"),
        ("actor[0].position_m", [1e300, 0.0], "actor[0].position_m[0]"),
        ("lidar.dropout_probability", 2.0, "lidar.dropout_probability: 2.0"),
        ("lidar.dropout_probability", -0.1, "lidar.dropout_probability: -0.1"),
        ("lidar.range_noise_m", -0.02, "lidar.range_noise_m: -0.02"),
        ("lidar.rotation_hz", 1e-9, "lidar.rotation_hz: 1e-09"),
        ("lidar.azimuth_fov_deg", [90.0, -90.0], "lidar.azimuth_fov_deg[1]: -90.0"),
        ("building", [{"position_m": [50.0, 15.0], "size_m": [0.0, 5.0, 5.0]}], "building[0].size_m[0]: 0.0"),
        ("building", [{"position_m": [50.0, 15.0], "size_m": [1e9, 5.0, 5.0]}], "building[0].size_m[0]"),
        ("actor[0].mesh", "car.obj", "actor[0].mesh: 'car.obj'; allowed: only with kind = 'mesh'"),
        ("ego.y_m", 15.0, "ego: at frame 0 at x = 0.0 m, y = 15.0 m, off the road"),
        ("radar.multipath", {"wall_probability": 1.5}, "radar.multipath.wall_probability: 1.5"),
        ("weather.preset", "drizzle", "weather.preset: 'drizzle'; allowed: one of '', 'clear'"),
        (
            "weather.rain_rate_mmph",
            400.0,
            "weather.rain_rate_mmph: 400.0; allowed: a number in [0, 300] mm/h",
        ),
        (
            "guardrail",
            [{"start_m": [-1e7, 6.0], "end_m": [1e7, 6.0]}],
            "guardrail[0].start_m[0]: -10000000.0",
        ),
        ("scenario.frames", 1, "scenario.frames: 1; allowed: an integer in [2, 100000]"),
    ],
)
def test_nonsense_is_refused_naming_the_key_and_what_is_allowed(path, value, key):
    assert key in refused(with_key(path, value))


def test_an_ego_leaving_the_road_before_the_last_frame_is_refused():
    # 30 m/s from x = 0 on a 200 m road (ends at x = 100 m): off the road after 100 / 30 = 3.33 s = frame 34
    doc = with_key("ego.speed_mps", 30.0, with_key("scenario.frames", 40))
    assert "ego: at frame 34 at x = 102.0 m" in refused(doc)
    build(parse_scenario(with_key("scenario.frames", 34, doc), "t.toml"))  # frames 0..33 stay on it


def _mesh_doc(tmp_path, vertices, faces):
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in vertices] + [
        f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces
    ]
    (tmp_path / "m.obj").write_text("\n".join(lines) + "\n")
    return with_key("actor[0].mesh", "m.obj", with_key("actor[0].kind", "mesh"))


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        (lambda v: np.where(v > 0, np.nan, v), "holds no readable triangle mesh"),  # NaN faces dropped
        (lambda v: v * 1e3, "is 4e+03 m across; allowed: a mesh 0.05 to 100 m across"),
        (lambda v: np.zeros_like(v), "is 0 m across; allowed: a mesh 0.05 to 100 m across"),
        (lambda v: v * [1.0, 0.0, 0.0], "has only degenerate triangles"),  # all on one line
    ],
)
def test_bad_meshes_are_refused_naming_the_actor(tmp_path, change, problem):
    box = trimesh.creation.box(extents=(4.0, 2.0, 1.5))
    doc = _mesh_doc(tmp_path, change(np.asarray(box.vertices)), np.asarray(box.faces))
    text = refused(doc, str(tmp_path))
    assert "actor[0].mesh: 'm.obj'" in text and problem in text, text


def test_work_beyond_the_limits_is_refused_with_the_estimate_unless_allowed():
    columns = with_key("lidar", {"azimuth_columns": 1_000_000})
    text = refused(columns)
    # 64 channels x 1e6 columns = 64 M rays per sweep: the estimate is in the message
    assert (
        "too large to simulate (64 M lidar" in text
        and "rays per frame 6.4" in text
        and "--allow-large" in text
    )
    rails = [{"start_m": [-9000.0, y], "end_m": [9000.0, y], "post_spacing_m": 0.5} for y in range(-9, 10)]
    spec = parse_scenario(with_key("road.length_m", 20_000.0, with_key("guardrail", rails)), "t.toml")
    # 19 rails of a 12-triangle beam and 36001 12-triangle posts, road 2 per 50 m: 8.2 M triangles, counted
    # without building a rail
    assert budget.static_triangles(spec.road, spec.statics) == 19 * (12 + 36_001 * 12) + 2 * 20_000 // 50
    with pytest.raises(InputError, match=r"triangles 8\.2\de\+06 > 5e\+06"):
        build(spec)
    budget.check(budget.WorkEstimate(10**10, 0, 10**10, 1), "t.toml", allow_large=True)  # lifted


@pytest.mark.parametrize("name", [*library_names(), "nested"])
def test_resolved_scenarios_round_trip_through_tomli_w(name):
    if name == "nested":
        doc = with_key(
            "radar", {"multipath": {"ground_probability": 0.0}, "blind_sectors_deg": [[-5.0, 5.0]]}
        )
        doc = with_key("lidar.azimuth_fov_deg", [-90.0, 90.0], doc)
        spec = parse_scenario(doc, "t.toml")
    else:
        spec = load_scenario(LIBRARY / f"{name}.toml")
    again = parse_scenario(tomllib.loads(spec.as_toml()), spec.source, spec.base_dir)
    assert again == spec


def test_odd_files_given_as_a_scenario_get_one_line(tmp_path):
    (tmp_path / "folder").mkdir()
    os.mkfifo(tmp_path / "fifo")
    cases = {
        "folder": "a folder; allowed: a scenario TOML file",
        "fifo": "not a regular file",
        "utf16.toml": "is not UTF-8; allowed: a UTF-8 TOML text file",
        "deep.toml": "not valid TOML (nested too deeply)",
        "nul.toml": "not valid TOML",
    }
    (tmp_path / "utf16.toml").write_bytes(tomli_w.dumps(BASE).encode("utf-16"))
    (tmp_path / "deep.toml").write_text("a = " + "[" * 50_000 + "]" * 50_000)
    (tmp_path / "nul.toml").write_bytes(b'[scenario]\nname = "a\x00b"\n')
    for name, text in cases.items():
        with pytest.raises(InputError, match=r"^.*" + name) as info:
            load_scenario(tmp_path / name)
        assert text in str(info.value) and "\n" not in str(info.value)


def test_outputs_get_the_same_umask_respecting_mode(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(tomli_w.dumps(with_key("lidar.azimuth_columns_scale", 0.01)))
    old = os.umask(0o027)
    try:
        assert cli.main(["simulate", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 0
        modes = {p.name: p.stat().st_mode & 0o777 for p in (tmp_path / "out").iterdir()}
        assert modes == {"t.h5": 0o640, "t.scenario.toml": 0o640}
        assert file_mode() == 0o640
    finally:
        os.umask(old)


def test_argument_errors_are_one_line(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["simulate", "x.toml", "--frames", "many"])
    assert info.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def _interrupt(tmp_path, when, *args):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    proc = subprocess.Popen(
        [sys.executable, "-m", "scenarios.cli", *args],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    when(proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def _after_loading(library):
    """Wait until the process has mapped a shared library: a point inside its imports."""

    def wait(proc):
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            maps = Path(f"/proc/{proc.pid}/maps")
            if library in maps.read_text(errors="replace"):
                return
            time.sleep(0.01)

    return wait


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc to see the imports progress")
def test_ctrl_c_during_start_up_and_mid_run_exits_130_with_one_line(tmp_path):
    doc = with_key("scenario.frames", 400, with_key("ego.speed_mps", 0.0))
    (tmp_path / "s.toml").write_text(tomli_w.dumps(with_key("lidar.azimuth_columns_scale", 0.2, doc)))
    args = ("simulate", "s.toml", "--out", "out", "--quiet")
    expected = (130, ["testbed: " + cli.RESUMABLE])
    # start-up: numpy loaded (the CLI module is importing), then Embree (trimesh's imports, whose guards
    # catch BaseException and used to swallow the KeyboardInterrupt)
    for library in ("_multiarray_umath", "embree"):
        code, err = _interrupt(tmp_path, _after_loading(library), *args)
        assert (code, err.strip().splitlines()) == expected, (library, err)

    def first_frame_written(proc):
        """Mid-run: the partial file has grown since it was first seen (a frame group was flushed)."""
        deadline, first_size = time.monotonic() + 120, None
        while time.monotonic() < deadline and proc.poll() is None:
            partial = list((tmp_path / "out").glob("*.h5.partial"))
            if partial:
                size = partial[0].stat().st_size
                if first_size is not None and size > first_size:
                    return
                first_size = size if first_size is None else first_size
            time.sleep(0.01)
        raise AssertionError("the run never wrote a frame to its partial file")

    code, err = _interrupt(tmp_path, first_frame_written, *args)
    assert (code, err.strip().splitlines()) == expected, err
    assert not (tmp_path / "out" / "t.h5").exists() and not (tmp_path / "out" / "t.scenario.toml").exists()


def test_an_interrupt_a_c_extension_turned_into_another_error_still_exits_130(monkeypatch, capsys):
    """numba's cache loader turns a KeyboardInterrupt raised inside it into a SystemError; the run was
    still interrupted. The same error without a Ctrl-C is a bug and propagates."""

    def interrupted_inside_an_extension(args):
        cli._interrupts.append(signal.SIGINT)
        raise SystemError("<function _numba_unpickle> returned a result with an exception set")

    monkeypatch.setattr(cli, "_simulate", interrupted_inside_an_extension)
    assert cli.main(["simulate", "x.toml"]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["testbed: " + cli.RESUMABLE]

    def broken(args):
        raise SystemError("a real bug")

    monkeypatch.setattr(cli, "_simulate", broken)
    with pytest.raises(SystemError, match="a real bug"):
        cli.main(["simulate", "x.toml"])
