"""The ``shipgrid`` command line."""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import tempfile
import tomllib
import traceback
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, suppress
from dataclasses import replace
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .console import LOG_NAME, NativeOutput, capture_native_output, console, progress_bar
from .errors import ConfigError, ShipgridError
from .metrics.lines import summary_lines
from .output import remove_stale
from .scenario import BUILTIN_SCENARIOS, Scenario, load_scenario
from .settings import ControllerKind
from .status import status_lines
from .version import __version__

if TYPE_CHECKING:
    from .record import Run
    from .scenario import Scenario

EXIT_CONFIG = 2
FIGURE_FORMATS = ("png", "svg", "pdf")
"""The formats ``--format`` draws figures in."""


def _out_folder(path: str | Path, flag: str = "--out") -> Path:
    """``path`` as an output folder that exists and can be written, created if need be.

    Raises
    ------
    ConfigError
        Naming ``flag``, the path and why not: an existing file, a folder that cannot be
        created or one that cannot be written.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{flag} {p}: exists and is not a folder")
    new = [q for q in (p, *p.parents) if not q.exists()]
    try:
        p.mkdir(parents=True, exist_ok=True)
        _CREATED.extend(new)
    except OSError as err:
        raise ConfigError(f"{flag} {p}: cannot create the folder: "
                          f"{err.strerror or err}") from None
    try:
        fd, probe = tempfile.mkstemp(dir=p, prefix=".shipgrid-write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ConfigError(f"{flag} {p}: cannot write into the folder: "
                          f"{err.strerror or err}") from None
    return p


_CREATED: list[Path] = []
"""Folders :func:`_out_folder` created, innermost first: removed again, if still empty,
when the command then refuses its input (exit 2)."""


def _remove_created() -> None:
    while _CREATED:
        with suppress(OSError):
            _CREATED.pop(0).rmdir()


def _native_log(out: Path, args: argparse.Namespace, *, fresh: bool = True
                ) -> AbstractContextManager[NativeOutput]:
    """The capture of the solver libraries' output of a command into ``out/solver.log``."""
    stamp = datetime.now().isoformat(timespec="seconds")
    return capture_native_output(out / LOG_NAME, echo=args.debug, fresh=fresh,
                                 header=f"shipgrid {args.command}, {stamp}")


def assignments(texts: Sequence[str] | None) -> list[tuple[str, Any]]:
    """The ``--set PATH=VALUE`` options as (path, value) pairs.

    VALUE is read as a TOML value (``10``, ``true``, ``"x"``, ``[1, 2]``) where it is one,
    else as the text itself (``nmpc-local``, ``0.4 mH``).

    Raises
    ------
    ConfigError
        For an option without ``=``.
    """
    out = []
    for text in texts or ():
        path, eq, value = text.partition("=")
        if not eq or not path.strip():
            raise ConfigError(f"--set {text!r}: expected PATH=VALUE, e.g. nmpc.Q=10 or "
                              f"'grid.units[0].L=0.4 mH'")
        try:
            parsed: Any = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            parsed = value.strip()
        out.append((path.strip(), parsed))
    return out


def with_overrides(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    """``scenario`` with the command's ``--set`` options applied (then validated)."""
    from .studies.sweep import with_assignments

    return with_assignments(scenario, assignments(args.set), "--set")


def _scenario_of(args: argparse.Namespace) -> Scenario:
    """The scenario of ``shipgrid run`` or ``plant``, with the options that change it."""
    scenario = with_overrides(load_scenario(args.scenario), args)
    if getattr(args, "controller", None):
        scenario = scenario.with_controller(args.controller)
    nmpc_changes = {k: v for k in ("solver", "horizon", "preview")
                    if (v := getattr(args, k, None)) is not None}
    if nmpc_changes:
        scenario = replace(scenario, nmpc=replace(scenario.nmpc, **nmpc_changes))
    if getattr(args, "dense_dt", None) is not None:
        scenario = replace(scenario, simulation=replace(scenario.simulation,
                                                        dense_dt=args.dense_dt))
    return scenario


def cmd_run(args: argparse.Namespace) -> int:
    """``shipgrid run``."""
    from .commands.check import report
    from .compliance import excursion_record, load_envelope
    from .scenario import event_times
    from .studies.run import run_scenario

    scenario = _scenario_of(args)
    envelope = load_envelope(args.envelope) if args.envelope else None
    bands = sorted(envelope.bands) if envelope else []
    out = _out_folder(args.out or f"runs/{scenario.name}-{scenario.controller.value}")
    verdict = {"code": 0}

    def judged(run: Run) -> list[str]:  # the envelope's verdict, beside the run's folder
        verdict["code"], lines = report(excursion_record(run.result, event_times(scenario)),
                                        args.envelope, out)
        return lines

    code = _run_and_report(scenario, out, args, lambda progress, save: run_scenario(
        scenario, progress=progress, checkpoint=save, bands=bands),
        judged if envelope else None)
    return code or verdict["code"]


def _run_and_report(scenario: Scenario, out: Path, args: argparse.Namespace,
                    execute: Callable[[Callable[[int, int], None], Callable[[Run], None]],
                                      Run], after: Callable[[Run], list[str]] | None = None
                    ) -> int:
    """Run ``execute(progress, checkpoint)`` and write, draw and print as ``shipgrid run``.

    ``after(run)`` writes what else the command adds to the folder and gives the lines it
    prints before the status.
    """
    from .studies.run import scenario_warnings

    warn(scenario_warnings(scenario))
    update, close = progress_bar(args.quiet)

    def save(partial: Run) -> None:
        partial.write(out)

    with _RunSignals() as signals:
        with _native_log(out, args) as native:
            try:
                # a partial run folder (marked incomplete) is written every 50 steps, and the
                # final one also after SIGINT/SIGTERM: the simulator stops cleanly with what
                # it computed
                run = execute(lambda k, n: update(scenario.controller.value, k, n), save)
            finally:
                close()
        signals.writing = True
        run.write(out)
        extra = after(run) if after is not None else []
        drawn = f"overview.{args.format or 'png'}" if args.figures or args.format else None
        remove_stale(out, [f"overview.{f}" for f in FIGURE_FORMATS if f"overview.{f}" != drawn])
        if drawn:
            from .plots.run import plot_run

            plot_run(run.result).savefig(out / drawn, dpi=130)
        from .report.pages import write_run_report

        verdict = out / "compliance.json"  # written by `after` (run --envelope) only
        write_run_report(run, out / "report.html", {"overview": out / drawn} if drawn else None,
                         json.loads(verdict.read_text("utf-8")) if verdict.exists() else None)
    logged = f", {LOG_NAME}" if native.text else ""
    print(f"{scenario.name}: {run.result.message}; results in {out}/ (report.html{logged})")
    print("\n".join(summary_lines(run.metrics, run.result.controller) + extra))
    print("\n".join(status_lines(run.status.value, run.status_reasons)))
    return run.status.exit_code


def cmd_serve(args: argparse.Namespace) -> int:
    """``shipgrid serve``."""
    import asyncio

    from .service import commands
    from .service.certs import init_certs

    if args.init_certs:
        paths = init_certs(args.init_certs)
        print(f"certificates in {paths.root}/: server.der, server_key.pem, client.der, "
              f"client_key.pem, trusted/client.der")
        return 0
    endpoint, certs = commands.link_of(args, "server", warn)
    from .service.server import build_service, log_to

    scenario = _scenario_of(args)
    log_to(_out_folder(args.out) / "service.log" if args.out else None)
    commands.quiet_asyncua()
    service = build_service(scenario, endpoint, certs, stale_after=commands.stale_after(args))
    try:
        asyncio.run(service.run(lambda line: print(line, flush=True)))
    except OSError as err:
        raise ConfigError(f"--endpoint {args.endpoint}: cannot listen: "
                          f"{err.strerror or err}") from None
    except KeyboardInterrupt:
        print("shipgrid serve: stopped", file=sys.stderr)
    return 0


def cmd_plant(args: argparse.Namespace) -> int:
    """``shipgrid plant``."""
    from .service import commands
    from .service.plant import NetworkRun, run_plant

    endpoint, certs = commands.link_of(args, "client", warn)
    scenario = _scenario_of(args)
    failsafe = commands.failsafe_of(args, scenario.simulation.t_s)
    out = _out_folder(args.out)
    commands.quiet_asyncua()
    done: list[NetworkRun] = []

    def execute(progress: Callable[[int, int], None], save: Callable[[Run], None]) -> Run:
        done.append(run_plant(scenario, endpoint, certs, failsafe=failsafe,
                              realtime=args.realtime, progress=progress, checkpoint=save))
        return done[0].run

    def after(run: Run) -> list[str]:
        done[0].write(out)
        return [commands.network_line(run.metrics["network"])]

    return _run_and_report(scenario, out, args, execute, after)


def warn(lines: Sequence[str]) -> None:
    """Print each warning on stderr, one line each."""
    for line in lines:
        print(f"shipgrid: warning: {line}", file=sys.stderr)


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``shipgrid reproduce``."""
    from .scenario import paper_scenario
    from .studies.reproduce import reproduce

    base = with_overrides(paper_scenario(), args)
    out = _out_folder(args.out)
    update, close = progress_bar(args.quiet)
    with _native_log(out, args):
        try:
            res = reproduce(out, base=base, fmt=args.format, workers=args.workers,
                            scheduler=args.scheduler, progress=update)
        finally:
            close()
    print(f"results in {args.out}/ (report.html, primary, cs1, cs2, figures/, metrics.md, "
          f"metrics.csv)\n")
    print((Path(args.out) / "metrics.md").read_text())
    return 0 if all(r.result.complete for r in res["runs"].values()) else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    """``shipgrid sweep``."""
    from .studies.sweep import SweepInterrupted, load_sweep, run_sweep

    if args.sweep == "show":
        if not args.name:
            raise ShipgridError("sweep show needs a NAME (a built-in sweep) or a TOML path")
        sys.stdout.write(load_sweep(args.name).to_toml())
        return 0
    if args.name:
        raise ShipgridError(f"sweep takes one SWEEP, got {args.sweep!r} and {args.name!r} "
                            f"(to print a sweep: shipgrid sweep show NAME)")
    sweep = load_sweep(args.sweep)
    out = _out_folder(args.out or f"sweeps/{sweep.name}")
    try:
        with _native_log(out, args, fresh=False):  # a sweep folder is resumed: append
            report = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler,
                               keep_runs=args.keep_runs, retry_failed=args.retry_failed,
                               fmt=args.format, progress=not args.quiet,
                               log=lambda msg: print(msg, file=console(), flush=True))
    except SweepInterrupted as stop:
        print(f"shipgrid: {stop}", file=sys.stderr)
        return 130
    from .studies.sweep.report import write_sweep_folder_report

    page = write_sweep_folder_report(report.out, sweep, fmt=args.format)
    print(report.summary())
    print(f"report: {page}")
    return 0 if report.all_ok else 1


def cmd_bench(args: argparse.Namespace) -> int:
    """``shipgrid bench``."""
    import importlib.util

    from .bench.suite import PARTS, markdown, run_suite, summary_ratios
    from .controllers.solvers import parse_solver
    from .output import atomic_write, write_json

    parts = [x.strip() for x in args.parts.split(",") if x.strip()]
    bad = [x for x in parts if x not in PARTS]
    if bad:
        raise ShipgridError(f"--parts: unknown part(s) {bad}; accepted: {list(PARTS)}")
    paths = None
    if args.solvers:
        paths = [parse_solver(x.strip(), "--solvers") for x in args.solvers.split(",")]
    out = _out_folder(args.out)
    with_dompc = not args.no_dompc and importlib.util.find_spec("do_mpc") is not None
    if not args.no_dompc and not with_dompc:
        print("do-mpc is not installed (pip install 'shipgrid[bench]'); leaving it out",
              file=sys.stderr)
    with _native_log(out, args):
        res = run_suite(parts=parts, paths=paths, with_dompc=with_dompc, quick=args.quick,
                        progress=lambda msg: print(f"[bench] {msg}", file=console(),
                                                   flush=True))
    res["ratios"] = summary_ratios(res)
    write_json(out / "bench.json", res)
    if "scale" in res:
        from .bench.scale import scale_figure

        scale_figure(res["scale"], out / "scale.png")
    text = markdown(res)
    atomic_write(out / "bench.md", lambda fh: fh.write(text + "\n"))
    print(text)
    print("ratios:", res["ratios"])
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    """``shipgrid analyze``."""
    from .output import atomic_write, write_json
    from .studies.analysis import analysis_lines, analyze

    scenario = with_overrides(load_scenario(args.scenario), args)
    out = _out_folder(args.out) if args.out else None
    res = analyze(scenario)
    text = "\n".join(analysis_lines(res))
    if out is not None:
        from .report.network import write_analysis_report

        write_json(out / "analysis.json", res)
        atomic_write(out / "analysis.md", lambda fh: fh.write(text + "\n"))
        write_analysis_report(analysis_lines(res), res["cpl_stability_margin_W"], scenario,
                              out / "report.html")
    print(text)
    if out is not None:
        print(f"results in {out}/ (analysis.json, analysis.md, report.html)")
    if any(isl["collapsed"] for isl in res["islands"]):
        return 1
    return 3 if any(isl.get("stable") is False for isl in res["islands"]) else 0


def cmd_compare(args: argparse.Namespace) -> int:
    """``shipgrid compare``."""
    from .compliance import load_envelope
    from .studies.compare import compare, parse_controllers

    names = parse_controllers(args.controllers)
    scenario = with_overrides(load_scenario(args.scenario), args)
    envelope = load_envelope(args.envelope) if args.envelope else None
    out = _out_folder(args.out or f"compare/{scenario.name}")
    update, close = progress_bar(args.quiet)
    with _native_log(out, args):
        try:
            comp = compare(scenario, names, out, fmt=args.format, progress=update,
                           predictions=args.prediction_errors, workers=args.workers,
                           scheduler=args.scheduler, envelope=envelope)
        finally:
            close()
    print(f"{scenario.name}: results in {out}/ ({', '.join(names)}, report.html, "
          f"comparison.csv, comparison.md, compare_*.{args.format})\n")
    print(comp.markdown())
    if comp.predictions:
        print(comp.predictions_markdown())
    return 0 if all(r.result.complete for r in comp.runs.values()) else 1


def _controller_options(parser: argparse.ArgumentParser) -> None:
    """``--controller``, ``--solver``, ``--horizon``, ``--preview``: the controller to run."""
    parser.add_argument("--controller", choices=[k.value for k in ControllerKind],
                        help="controller (default: the scenario's own)")
    parser.add_argument("--solver", help="NMPC optimisation path (default: the scenario's)")
    parser.add_argument("--horizon", type=int, help="NMPC prediction horizon N_p")
    parser.add_argument("--preview", choices=["schedule", "hold"],
                        help="NMPC load preview: the schedule, or the present load held")


def _serve_options(parser: argparse.ArgumentParser) -> None:
    """The controller options of ``shipgrid run`` and ``--set``, for ``shipgrid serve``."""
    _controller_options(parser)
    _set_argument(parser)


def _plant_options(parser: argparse.ArgumentParser) -> None:
    """The run-folder options of ``shipgrid run`` and ``--set``, for ``shipgrid plant``."""
    _run_folder_options(parser)
    _set_argument(parser)


def _run_folder_options(parser: argparse.ArgumentParser) -> None:
    """``--dense-dt``, ``--figures``, ``--format``, ``--quiet``: what a run folder gets."""
    parser.add_argument("--dense-dt", type=float, metavar="S",
                        help="also record the trajectory every S seconds into DIR/dense.csv "
                             "(the timeseries columns; the figures use it too)")
    parser.add_argument("--figures", action="store_true", help="also draw an overview figure")
    parser.add_argument("--format", choices=FIGURE_FORMATS,
                        help="format of the overview figure (default png; implies --figures)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _figure_options(parser: argparse.ArgumentParser) -> None:
    """``--format`` of the figures a study draws and ``--quiet``."""
    parser.add_argument("--format", choices=FIGURE_FORMATS, default="png",
                        help="figure format (default png)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _runner_arguments(parser: argparse.ArgumentParser) -> None:
    """``--workers`` and ``--scheduler``: where the independent runs of a study go.

    See :func:`shipgrid.studies.runner.make_backend`.
    """
    parser.add_argument("--workers", type=int, metavar="N",
                        help="local processes for the independent runs (default: one per "
                             "CPU; 1 runs them here, one after the other)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run them on an existing Dask cluster, e.g. tcp://HOST:8786 "
                             "(pip install 'shipgrid[dask]')")


def _set_argument(parser: argparse.ArgumentParser) -> None:
    """``--set PATH=VALUE``, repeatable: a field of the scenario, before it is validated."""
    parser.add_argument("--set", action="append", metavar="PATH=VALUE",
                        help="set a field of the scenario by its dotted path, as a sweep "
                             "does (nmpc.Q=10, simulation.t_final=2, "
                             "'profile.ppl[0].value=8 MW', 'grid.units[0].L=0.4 mH'); "
                             "repeatable; units allowed; recorded in the config of the "
                             "summary.json (analysis.json for analyze) it writes")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``shipgrid`` command."""
    ap = argparse.ArgumentParser(
        prog="shipgrid",
        description="Simulate an MVDC shipboard microgrid under droop, centralised NMPC "
                    "(CS-I) or localised economic NMPC (CS-II) control.",
    )
    ap.add_argument("--version", action="version", version=f"shipgrid {__version__}")
    ap.add_argument("--debug", action="store_true",
                    help="show the full traceback on errors")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="run one scenario and write its result folder",
                       description="Run SCENARIO (a built-in name or a TOML file) and write "
                                   "summary.json and timeseries.csv into --out.")
    r.add_argument("scenario", metavar="SCENARIO",
                   help=f"built-in name ({', '.join(BUILTIN_SCENARIOS)}) or path to a TOML file")
    r.add_argument("--out", metavar="DIR",
                   help="output folder (default runs/<scenario>-<controller>)")
    r.add_argument("--envelope", metavar="FILE|NAME",
                   help="also judge every bus against this tolerance envelope (as 'shipgrid "
                        "check'): compliance.json; exit 3 if non-compliant, 1 if not "
                        "evaluable, where the run itself is complete")
    _controller_options(r)
    _run_folder_options(r)
    _set_argument(r)
    r.set_defaults(func=cmd_run)

    from .service.commands import add_parsers

    add_parsers(sub, cmd_serve, cmd_plant, _serve_options, _plant_options)

    from .commands import check, scenario

    scenario.add_parser(sub)
    check.add_parsers(sub)

    p = sub.add_parser("reproduce", help="the paper's case studies, figures and metrics table",
                       description="Run primary, CS-I and CS-II on the paper scenario into "
                                   "DIR/primary, DIR/cs1, DIR/cs2; draw the paper's figures "
                                   "into DIR/figures; write DIR/metrics.md and metrics.csv.")
    p.add_argument("--out", metavar="DIR", default="out", help="output folder (default out)")
    _figure_options(p)
    _runner_arguments(p)
    _set_argument(p)
    p.set_defaults(func=cmd_reproduce)

    w = sub.add_parser("sweep", help="many closed loops over a grid or list of settings",
                       description="Run every cell of SWEEP (a built-in name or a sweep TOML "
                                   "file) on a local process pool or a Dask cluster; write "
                                   "DIR/results.csv (one row per cell), DIR/cells/<key>.json "
                                   "as each cell finishes, and DIR/figures. Running the same "
                                   "command again resumes: only missing cells are computed.")
    w.add_argument("sweep", metavar="SWEEP", help="built-in name (ppl, pareto) or sweep TOML; "
                                              "'show NAME' prints it as a TOML to start from")
    w.add_argument("name", nargs="?", metavar="NAME", help=argparse.SUPPRESS)
    w.add_argument("--out", metavar="DIR", help="output folder (default sweeps/<name>)")
    _runner_arguments(w)
    w.add_argument("--keep-runs", action="store_true",
                   help="also write each cell's run folder into DIR/runs/<key>/")
    w.add_argument("--retry-failed", action="store_true",
                   help="compute again the cells recorded with an error")
    _figure_options(w)
    w.set_defaults(func=cmd_sweep)

    b = sub.add_parser("bench", help="benchmarks: solver paths beside do-mpc, scaling",
                       description="Time every NMPC solver path (and do-mpc, if installed: "
                                   "pip install 'shipgrid[bench]') on CS-I and CS-II of the "
                                   "paper scenario, the scaling with the horizon and the grid "
                                   "size, and the whole 'shipgrid reproduce'. Writes "
                                   "bench.json and bench.md into --out.")
    b.add_argument("--out", metavar="DIR", default="bench", help="output folder (default bench)")
    b.add_argument("--parts", default="solvers,horizon,grid,reproduce",
                   help="comma-separated subset of solvers,horizon,grid,reproduce and, not "
                        "in the default, latency (the OPC UA round trip),network (the two-zone "
                        "ship),condensing (symbolic and structured on the paper's ship),qp "
                        "(the QP by its bounds first, or by qpOASES alone),process ('shipgrid "
                        "run paper --controller nmpc-central' as a process, and the import),scale "
                        "(cost against the ship's size: the zonal ship at 2-32 buses, "
                        "scale.png)")
    b.add_argument("--solvers", help="comma-separated solver paths (default: all)")
    b.add_argument("--no-dompc", action="store_true", help="leave do-mpc out")
    b.add_argument("--quick", action="store_true", help="shorter horizon and grid sweeps")
    b.set_defaults(func=cmd_bench)

    a = sub.add_parser("analyze", help="power flow, modes and stability margin of a scenario",
                       description="At SCENARIO's t = 0 loads under droop: the power flow "
                                   "(Newton), the eigenvalues and least-damped modes (with "
                                   "the states that take part) and the constant-power "
                                   "stability margin (the load, scaled up, at which the "
                                   "bus becomes unstable) beside the maximum transferable "
                                   "power, each island on its own. Prints a table; with "
                                   "--out, writes analysis.json, analysis.md and "
                                   "report.html. Exit 1 if an island collapses, 3 if one "
                                   "is unstable at its t = 0 load, else 0.")
    a.add_argument("scenario", metavar="SCENARIO",
                   help=f"built-in name ({', '.join(BUILTIN_SCENARIOS)}) or path to a TOML file")
    a.add_argument("--out", metavar="DIR",
                   help="also write analysis.json, analysis.md and report.html")
    _set_argument(a)
    a.set_defaults(func=cmd_analyze)

    from .studies.compare import DEFAULT_CONTROLLERS, accepted_controllers

    c = sub.add_parser("compare", help="several controllers on one scenario, side by side",
                       description="Run SCENARIO under each controller of --controllers into "
                                   "DIR/<controller>/, write DIR/comparison.csv (every metric of "
                                   "docs/model.md §10 per controller), DIR/comparison.md, overlay "
                                   "figures of voltage, δV and unit powers.")
    c.add_argument("scenario", metavar="SCENARIO",
                   help=f"built-in name ({', '.join(BUILTIN_SCENARIOS)}) or path to a TOML file")
    c.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS),
                   help="comma-separated controllers (default "
                        f"{','.join(DEFAULT_CONTROLLERS)}); accepted: "
                        f"{', '.join(accepted_controllers())}")
    c.add_argument("--out", metavar="DIR",
                   help="output folder (default compare/<scenario>)")
    c.add_argument("--envelope", metavar="FILE|NAME",
                   help="judge every run against this tolerance envelope: a compliance column")
    _figure_options(c)
    _runner_arguments(c)
    c.add_argument("--prediction-errors", action="store_true",
                   help="also write prediction_errors.csv: the open-loop Vo prediction error "
                        "of the linear (current, nominal point) and nonlinear (Radau) models "
                        "along the nmpc-central run (or the first MPC run)")
    _set_argument(c)
    c.set_defaults(func=cmd_compare)
    return ap


class _RunSignals:
    """SIGINT and SIGTERM during a run of ``shipgrid run`` and the commands built on it.

    While it runs, the first stops it after its current step (it keeps and writes what it
    computed). While it stops, one is told to wait; while its results are written (a second
    or two), the first is told to wait and a second abandons them (each file is written whole
    or not at all). Used as a context: installed on entry, the previous handlers back on exit.
    """

    def __init__(self) -> None:
        self.writing = False
        self._noted = False
        self._before: dict[int, Any] = {}

    def __enter__(self) -> _RunSignals:
        self._before = {s: signal.signal(s, self) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._before.items():
            signal.signal(s, handler)

    def __call__(self, signum: int, frame: object) -> None:
        """Handle one signal (see the class)."""
        from .simulate import request_stop, stop_requested

        if not self.writing and not stop_requested():
            request_stop()
            raise KeyboardInterrupt
        if self.writing and self._noted:
            raise KeyboardInterrupt
        self._noted = self.writing
        print("shipgrid: writing what the run computed, a moment"
              + ("; interrupt again to abandon it" if self.writing else ""),
              file=sys.stderr, flush=True)


def _interrupt(signum: int, frame: object) -> None:
    """SIGINT and SIGTERM: the run stops cleanly after its current step.

    It saves what it computed (the flag survives a solver that swallows the
    KeyboardInterrupt).
    """
    from .simulate import request_stop

    request_stop()
    raise KeyboardInterrupt


def _announce_compilations() -> None:
    """Print every compilation of generated C on stderr as it starts and ends (once)."""
    from .controllers.codegen import announcements

    if not announcements.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("shipgrid: %(message)s"))
        announcements.addHandler(handler)
        announcements.setLevel(logging.INFO)
        announcements.propagate = False


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: parse ``argv``, run the command, map errors to exit codes.

    Exit codes: 0 done (every run complete); 3 a run is degraded (its status says why);
    1 a run ended early (collapse, interruption) or an internal error; 2 bad input (one line
    naming the field; ``--debug`` shows the traceback); 130 interrupted outside a run; 141
    the reader of stdout closed it (``| head``), silently, as a shell reports SIGPIPE.
    """
    from .console import quick_exit_collection

    parser = build_parser()
    args = parser.parse_args(argv)
    quick_exit_collection()
    _announce_compilations()
    _CREATED.clear()
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    try:
        return int(args.func(args))
    except ShipgridError as err:
        _remove_created()
        if args.debug:
            traceback.print_exc()
        print(f"shipgrid: error: {err}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        print("shipgrid: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # what was written stays written; nothing is left to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as err:  # a bug, not bad input: say so in one line unless --debug
        if args.debug:
            raise
        print(f"shipgrid: internal error: {type(err).__name__}: {err} "
              f"(run with --debug for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
