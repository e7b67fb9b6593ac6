"""`testbed`: the one command-line entry point. Heavy imports happen inside the subcommands.

User errors (bad scenario, missing file, bad values) print one line `testbed: error: ...` and exit 2.
Ctrl-C at any moment prints one line `testbed: interrupted; ...` and exits 130.
"""

from __future__ import annotations

import signal
import sys

# Ctrl-C is held back from here until main() runs: dependencies import behind guards that catch
# BaseException (trimesh), which would swallow the KeyboardInterrupt and let the run go on.
_interrupts: list[int] = []


def _set_sigint(handler: object) -> object:
    """Install a SIGINT handler; the previous one (None where signals cannot be set: not the main thread)."""
    try:
        return signal.signal(signal.SIGINT, handler)  # type: ignore[arg-type]
    except ValueError:
        return None


def _defer(signum: int, frame: object) -> None:
    _interrupts.append(signum)


# only where this module is the program (`testbed`, `python -m scenarios.cli`), not where it is imported
_STARTUP_HANDLER = _set_sigint(_defer) if __name__ == "__main__" or sys.argv[0].endswith("testbed") else None

import argparse  # noqa: E402
import contextlib  # noqa: E402
import threading  # noqa: E402
import typing  # noqa: E402
from collections.abc import Iterator, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

from dogflow import __version__  # noqa: E402
from dogflow.config import PRESETS  # noqa: E402
from dogflow.errors import InputError  # noqa: E402

PRESET_NAMES = tuple(PRESETS)  # paper, corrected, released

if typing.TYPE_CHECKING:
    from scenarios.run_result import RunResult

DEMO_SCENARIO = "highway_convoy"


@contextlib.contextmanager
def _imports() -> Iterator[None]:
    """Ctrl-C held back while dependencies import (their guards would swallow it), then delivered."""
    previous = _set_sigint(_defer)
    try:
        yield
    finally:
        if previous is not None:
            _set_sigint(previous)
    if _interrupts:
        raise KeyboardInterrupt


def _on_sigint(signum: int, frame: object) -> None:
    _interrupts.append(signum)  # remembered: a dependency that swallows the exception cannot hide it
    raise KeyboardInterrupt


def _unraisable(info: typing.Any) -> None:
    """A KeyboardInterrupt raised where Python cannot raise it (a weakref callback, a __del__): sent again
    to the main thread a moment later, once that code has returned, instead of printed as a traceback."""
    if isinstance(info.exc_value, KeyboardInterrupt):
        main = threading.main_thread().ident
        threading.Timer(0.01, signal.pthread_kill, (main, signal.SIGINT)).start()
        return
    sys.__unraisablehook__(info)


def _simulate(args: argparse.Namespace) -> int:
    with _imports():
        from scenarios.build import build
        from scenarios.simulate_run import simulate_to_h5
        from scenarios.spec import load_scenario

    spec = load_scenario(args.scenario).with_overrides(frames=args.frames, seed=args.seed)
    summary = simulate_to_h5(build(spec, args.allow_large), Path(args.out), progress=not args.quiet)
    print(summary.text())
    return 0


def _run(args: argparse.Namespace) -> int:
    with _imports():
        from scenarios.build import build
        from scenarios.run_dogflow import run_h5
        from scenarios.run_tables import format_tables
        from scenarios.schema import config_with
        from scenarios.simulate_run import simulate_to_h5
        from scenarios.spec import load_scenario

    source = Path(args.input)
    out = Path(args.out)
    config = config_with(args.preset, args.set)  # checked before any simulation starts
    if source.suffix == ".h5":
        h5_path = source
    else:
        spec = load_scenario(source).with_overrides(frames=args.frames, seed=args.seed)
        summary = simulate_to_h5(build(spec, args.allow_large), out, progress=not args.quiet)
        print(summary.text())
        h5_path = summary.h5_path
    result = run_h5(h5_path, args.preset, out, config=config, progress=not args.quiet, protocol=args.protocol)
    print(format_tables(result))
    print("wrote " + ", ".join(str(p) for p in result.written))
    if args.plot:
        print(f"picture: {_plot_first_pair(h5_path, result, out)}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    """The main job on the embedded default scenario: simulate the motorway, run DoGFlow, report."""
    args.input, args.preset, args.seed, args.set, args.plot = DEMO_SCENARIO, "paper", None, [], True
    args.protocol, args.allow_large = "dogflow", False
    return _run(args)


def _figures(args: argparse.Namespace) -> int:
    with _imports():
        from scenarios.figures import write_figures

    for path in write_figures(Path(args.out)):
        print(path)
    return 0


def _scenarios(args: argparse.Namespace) -> int:
    with _imports():
        from scenarios.spec import LIBRARY, library_names, load_scenario

    for name in library_names():
        spec = load_scenario(LIBRARY / f"{name}.toml")
        print(f"{name:28s} {spec.scenario['description']}")
    return 0


# --- TruckScenes: export, convert, evaluate (scenarios/truckscenes.py) ---


def _export_truckscenes(args: argparse.Namespace) -> int:
    from scenarios.truckscenes import export_scenario

    root = export_scenario(args.scenario, Path(args.out), args.version, args.frames, args.seed, args.tag)
    print(f"wrote TruckScenes {args.version} dataset {root}")
    return 0


def _convert_truckscenes(args: argparse.Namespace) -> int:
    from scenarios.truckscenes import convert_dataroot

    paths = convert_dataroot(
        Path(args.dataroot), args.version, Path(args.out), args.split, args.weather, args.truth
    )
    for path in paths:
        print(f"wrote {path}")
    return 0


def _eval_truckscenes(args: argparse.Namespace) -> int:
    from scenarios.truckscenes import eval_dataroot, format_runs

    runs = eval_dataroot(
        Path(args.dataroot),
        args.version,
        Path(args.out),
        args.split,
        args.weather,
        args.preset,
        args.set,
        progress=not args.quiet,
        truth=args.truth,
    )
    print(format_runs(runs))
    return 0


def _add_truckscenes_commands(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser("export-truckscenes", help="simulate a scenario and write it as a TruckScenes dataset")
    e.add_argument("scenario", help="scenario TOML file, or the name of a library scenario")
    e.add_argument("--out", required=True, help="dataset root folder (DATAROOT) to write")
    e.add_argument("--version", default="v1.0-mini", help="table folder name (default: v1.0-mini)")
    e.add_argument("--frames", type=int, help="override the scenario's frame count")
    e.add_argument("--seed", type=int, help="override the scenario's seed")
    e.add_argument("--tag", action="append", default=[], help="scene tag, e.g. area.highway; repeatable")
    e.set_defaults(func=_export_truckscenes)
    for name, func, what in (
        ("convert-truckscenes", _convert_truckscenes, "convert a TruckScenes dataset into scene files (.h5)"),
        ("eval-truckscenes", _eval_truckscenes, "DoGFlow on a TruckScenes dataset, tables per weather tag"),
    ):
        c = sub.add_parser(name, help=what)
        c.add_argument("--dataroot", required=True, help="TruckScenes dataset root")
        c.add_argument("--version", required=True, help="dataset version, e.g. v1.0-mini")
        c.add_argument("--split", help="a devkit split (mini_train, mini_val, train, val, test)")
        c.add_argument("--weather", help="only scenes with this weather tag (clear, rain, snow, fog, ...)")
        c.add_argument("--out", default="out", help="output folder (default: out)")
        c.add_argument(
            "--truth",
            default="translation",
            choices=("translation", "rotation"),
            help="box-based truth: OpenSceneFlow's recipe (translation) or with the annotated yaw rate",
        )
        c.set_defaults(func=func)
        if name == "eval-truckscenes":
            c.add_argument("--preset", default="paper", choices=PRESET_NAMES, help="DoGFlow preset")
            c.add_argument("--quiet", action="store_true", help="no progress bars")
            c.add_argument(
                "--set",
                action="append",
                default=[],
                metavar="SECTION.FIELD=VALUE",
                help="override a DoGFlow config field, as for `testbed run`; repeatable",
            )


# --- sweeps, reports and the bird's-eye picture ---------------------------------------------------


def _sweep(args: argparse.Namespace) -> int:
    from scenarios.sweep import load_sweep, run_sweep

    summary = run_sweep(
        load_sweep(args.sweep),
        Path(args.out),
        workers=args.workers,
        executor=args.executor,
        scheduler=args.scheduler,
        keep_h5=args.keep_h5,
        progress=not args.quiet,
    )
    print(summary.text())
    print(f"wrote {summary.results_path}, {summary.cells_path}")
    if not args.no_report:
        from scenarios.report import write_report

        print(f"report: {write_report(Path(args.out))}")
    return 0


def _report(args: argparse.Namespace) -> int:
    from scenarios.report import write_report

    print(f"report: {write_report(Path(args.dir), Path(args.out) if args.out else None)}")
    return 0


def _plot_first_pair(h5_path: Path, result: RunResult, out: Path) -> Path:
    """out/bev.png: the first pair's lidar flow error, object velocities, radar kinds, range-wise EPE."""
    from dogflow.h5io import read_scene
    from scenarios.bev import draw_pair

    first, second = read_scene(h5_path)[:2]
    flow = next(iter(result.outputs.values()))["dogflow"].astype(float)  # outputs are in frame order
    dt_s = (second.timestamp_us - first.timestamp_us) * 1e-6
    title = f"{h5_path.stem}: first frame pair, DoGFlow [{result.config.name}]"
    return draw_pair(first, flow, dt_s, result.flow_rows, out / "bev.png", title)


def _add_sweep_commands(sub: argparse._SubParsersAction) -> None:
    w = sub.add_parser("sweep", help="run a sweep file's cells into a folder of Parquet tables, then report")
    w.add_argument("sweep", help="sweep TOML file (scenarios/sweeps/*.toml)")
    w.add_argument("--out", required=True, help="output folder; rerunning into it resumes")
    w.add_argument("--workers", type=int, help="worker processes (default: the number of cores)")
    w.add_argument("--executor", default="local", choices=("local", "dask"), help="local processes or Dask")
    w.add_argument("--scheduler", help="Dask scheduler address (default: a local Dask cluster)")
    w.add_argument("--keep-h5", action="store_true", help="keep the simulated frames: DIR/h5/KEY.h5")
    w.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    w.add_argument("--quiet", action="store_true", help="no progress bar")
    w.set_defaults(
        func=_sweep, interrupted="interrupted; rerun the same command to resume: finished cells are kept"
    )

    rp = sub.add_parser("report", help="figures and a Markdown report from a sweep folder")
    rp.add_argument("dir", help="a sweep's output folder (holding results.parquet)")
    rp.add_argument("--out", help="report folder (default: DIR/report)")
    rp.set_defaults(func=_report)


# --- the testbed layer: properties and gates --------------------------------------------------------
def _explore(args: argparse.Namespace) -> int:
    try:
        from scenarios.explore import explore
    except ModuleNotFoundError as exc:
        if exc.name != "hypothesis":
            raise
        raise InputError("explore: needs Hypothesis (install the dev extra: pip install '.[dev]')") from None

    finding = explore(args.property, args.examples, Path(args.out))
    if finding is None:
        print(f"{args.property}: no counterexample in {args.examples} scenes")
        return 0
    print(f"{args.property}: counterexample found ({len(finding.violations)} violations), shrunk")
    print(f"wrote {finding.scenario_path}, {finding.report_path}")
    return 1


def _gate(args: argparse.Namespace) -> int:
    from scenarios.gate import load_suite, run_gate, update_baseline, write_reports
    from scenarios.outputs import write_text_atomic

    suite = load_suite(args.suite)
    report = run_gate(suite)
    out = Path(args.out)
    if args.update_baseline:
        diff = update_baseline(report)
        path = write_text_atomic(out / f"gate-{suite.name}-baseline-diff.md", diff)
        print(diff)
        print(f"wrote {path}")
        return 0
    written = write_reports(report, out)
    print(report.markdown())
    print("wrote " + ", ".join(str(p) for p in written))
    return 0 if report.passed else 1


def _add_testbed_layer(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser("explore", help="search scenes for a counterexample to a velocity-recovery property")
    e.add_argument("property", help="radial, dynamic, vector, static or aliasing (docs/properties.md)")
    e.add_argument("--examples", type=int, default=50, help="scenes to try (default: 50)")
    e.add_argument("--out", default="out/explore", help="output folder (default: out/explore)")
    e.set_defaults(func=_explore)

    g = sub.add_parser("gate", help="run a gate suite against its baseline; exit 1 on a regression")
    g.add_argument("suite", nargs="?", default="default", help="suite file or name in scenarios/gates/")
    g.add_argument("--update-baseline", action="store_true", help="record the current results as baseline")
    g.add_argument("--out", default="out/gate", help="folder for the Markdown and JUnit reports")
    g.set_defaults(func=_gate)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> typing.NoReturn:  # one line, like every other error
        self.exit(2, f"testbed: error: {message} (see testbed --help)\n")


RESUMABLE = "interrupted; rerun the same command to resume from the frames already written"
NOT_RESUMABLE = (
    "interrupted; simulated frames are kept and resume on a rerun, the DoGFlow run itself starts over"
)
ALLOW_LARGE = "simulate beyond the work limits per frame (rays, triangles, memory; docs/scenarios.md)"


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="testbed", description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--version", action="version", version=f"testbed {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="simulate a scenario into an OpenSceneFlow-layout h5 file")
    s.add_argument("scenario", help="scenario TOML file, or the name of a library scenario")
    s.add_argument("--out", default="out", help="output folder (default: out)")
    s.add_argument("--frames", type=int, help="override the scenario's frame count")
    s.add_argument("--seed", type=int, help="override the scenario's seed")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--allow-large", action="store_true", help=ALLOW_LARGE)
    s.set_defaults(func=_simulate, interrupted=RESUMABLE)

    r = sub.add_parser("run", help="run DoGFlow on a scenario or a scene file; print and write its metrics")
    r.add_argument("input", help="scenario TOML or library name (simulated first), or an OpenSceneFlow .h5")
    r.add_argument("--preset", default="paper", choices=PRESET_NAMES, help="DoGFlow configuration")
    r.add_argument("--out", default="out", help="output folder for metrics (and the simulated h5)")
    r.add_argument("--frames", type=int, help="override the scenario's frame count")
    r.add_argument("--seed", type=int, help="override the scenario's seed")
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    r.add_argument("--allow-large", action="store_true", help=ALLOW_LARGE)
    r.add_argument(
        "--protocol",
        default="dogflow",
        choices=("dogflow", "osf", "pooled"),
        help="how per-point errors combine (docs/metrics.md): dogflow (the paper's evaluation, default), "
        "osf (OpenSceneFlow's), pooled (points pooled over frames)",
    )
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override a DoGFlow config field (TOML value), e.g. ground.ground_z_m=-0.4; repeatable",
    )
    r.add_argument("--plot", action="store_true", help="also draw a bird's-eye picture of the first pair")
    r.set_defaults(func=_run, interrupted=NOT_RESUMABLE)

    d = sub.add_parser("demo", help=f"simulate the {DEMO_SCENARIO} library scenario and run DoGFlow on it")
    d.add_argument("--out", default="out", help="output folder (default: out)")
    d.add_argument("--frames", type=int, default=5, help="frames to simulate (default: 5)")
    d.add_argument("--quiet", action="store_true", help="no progress bars")
    d.set_defaults(func=_demo, interrupted=NOT_RESUMABLE)

    fg = sub.add_parser("figures", help="draw the example radar and weather pictures (docs/images)")
    fg.add_argument("out", nargs="?", default="docs/images", help="output folder (default: docs/images)")
    fg.set_defaults(func=_figures, interrupted="interrupted")

    ls = sub.add_parser("scenarios", help="list the library scenarios")
    ls.set_defaults(func=_scenarios, interrupted="interrupted")
    _add_truckscenes_commands(sub)
    _add_sweep_commands(sub)
    _add_testbed_layer(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    interrupted = "interrupted"
    previous = _set_sigint(_defer)
    try:
        args = parser().parse_args(argv)  # still deferred: the message depends on the command
        interrupted = getattr(args, "interrupted", interrupted)
        _set_sigint(_on_sigint)
        sys.unraisablehook = _unraisable
        if _interrupts:  # Ctrl-C while this module was importing
            raise KeyboardInterrupt
        status = int(args.func(args))
        if _interrupts:  # a dependency swallowed the KeyboardInterrupt; the run still was interrupted
            raise KeyboardInterrupt
        return status
    except InputError as exc:
        return _fail(str(exc))
    except OSError as exc:  # an output folder that is a file, a full disk, no permission, ...
        where = f" {exc.filename}" if exc.filename else ""
        return _fail(f"cannot read or write{where}: {exc.strerror or exc}")
    except KeyboardInterrupt:
        return _stopped(interrupted)
    except Exception:
        if _interrupts:  # a C extension turned the KeyboardInterrupt into its own error (numba's cache
            return _stopped(interrupted)  # loader: SystemError): the run still was interrupted
        raise
    finally:  # in-process callers (tests) get their own handler back; the program exits undisturbed
        _set_sigint(previous if _STARTUP_HANDLER is None else signal.SIG_IGN)
        sys.unraisablehook = sys.__unraisablehook__
        _interrupts.clear()


def _stopped(message: str) -> int:
    _set_sigint(signal.SIG_IGN)  # a second Ctrl-C does not interrupt the message
    print(f"testbed: {message}", file=sys.stderr)
    return 130


def _fail(message: str) -> int:
    print(f"testbed: error: {' '.join(message.splitlines())}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
