"""The studies of many runs: ``reproduce``, ``sweep``, ``compare``; and ``analyze``.

``reproduce`` runs the paper's case studies, ``sweep`` the cells of a grid or list of
settings, ``compare`` several controllers on one scenario, each on a local process pool or a
Dask cluster (:func:`~shipgrid.commands.options.runner_options`); ``analyze`` studies one
scenario without a closed loop: its power flow, modes and stability margin.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..console import console, progress_bar
from ..errors import ShipgridError
from ..plots.labels import CENTRAL_CASE, LOCAL_CASE
from ..scenario import load_scenario
from .folders import native_log, out_folder
from .options import (
    SCENARIO_HELP,
    Subcommands,
    figure_options,
    runner_options,
    set_option,
    with_overrides,
)


def add_reproduce(sub: Subcommands) -> None:
    """Register ``reproduce`` on the subparsers ``sub`` of ``shipgrid``."""
    p = sub.add_parser("reproduce", help="the paper's case studies, figures and metrics table",
                       description=f"Run primary, {CENTRAL_CASE} and {LOCAL_CASE} on the paper "
                                   "scenario into DIR/primary, DIR/nmpc-central, "
                                   "DIR/nmpc-local; draw the paper's figures into "
                                   "DIR/figures; write DIR/metrics.md and metrics.csv.")
    p.add_argument("--out", metavar="DIR", default="out", help="output folder (default out)")
    figure_options(p)
    runner_options(p)
    set_option(p)
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``shipgrid reproduce``."""
    from ..scenario import paper_scenario
    from ..studies.reproduce import reproduce

    base = with_overrides(paper_scenario(), args)
    out = out_folder(args.out)
    update, close = progress_bar(args.quiet)
    with native_log(out, args):
        try:
            res = reproduce(out, base=base, fmt=args.format, workers=args.workers,
                            scheduler=args.scheduler, progress=update)
        finally:
            close()
    print(f"results in {args.out}/ (report.html, {', '.join(res['runs'])}, figures/, "
          f"metrics.md, metrics.csv)\n")
    print((Path(args.out) / "metrics.md").read_text())
    return 0 if all(r.result.complete for r in res["runs"].values()) else 1


def add_sweep(sub: Subcommands) -> None:
    """Register ``sweep`` on the subparsers ``sub`` of ``shipgrid``."""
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
    runner_options(w)
    w.add_argument("--keep-runs", action="store_true",
                   help="also write each cell's run folder into DIR/runs/<key>/")
    w.add_argument("--retry-failed", action="store_true",
                   help="compute again the cells recorded with an error")
    figure_options(w)
    w.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    """``shipgrid sweep``."""
    from ..studies.sweep import SweepInterrupted, load_sweep, run_sweep

    if args.sweep == "show":
        if not args.name:
            raise ShipgridError("sweep show needs a NAME (a built-in sweep) or a TOML path")
        sys.stdout.write(load_sweep(args.name).to_toml())
        return 0
    if args.name:
        raise ShipgridError(f"sweep takes one SWEEP, got {args.sweep!r} and {args.name!r} "
                            f"(to print a sweep: shipgrid sweep show NAME)")
    sweep = load_sweep(args.sweep)
    out = out_folder(args.out or f"sweeps/{sweep.name}")
    try:
        with native_log(out, args, fresh=False):  # a sweep folder is resumed: append
            report = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler,
                               keep_runs=args.keep_runs, retry_failed=args.retry_failed,
                               fmt=args.format, progress=not args.quiet,
                               log=lambda msg: print(msg, file=console(), flush=True))
    except SweepInterrupted as stop:
        print(f"shipgrid: {stop}", file=sys.stderr)
        return 130
    from ..studies.sweep.report import write_sweep_folder_report

    page = write_sweep_folder_report(report.out, sweep, fmt=args.format)
    print(report.summary())
    print(f"report: {page}")
    return 0 if report.all_ok else 1


def add_analyze(sub: Subcommands) -> None:
    """Register ``analyze`` on the subparsers ``sub`` of ``shipgrid``."""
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
    a.add_argument("scenario", metavar="SCENARIO", help=SCENARIO_HELP)
    a.add_argument("--out", metavar="DIR",
                   help="also write analysis.json, analysis.md and report.html")
    set_option(a)
    a.set_defaults(func=cmd_analyze)


def cmd_analyze(args: argparse.Namespace) -> int:
    """``shipgrid analyze``."""
    from ..output import atomic_write, write_json
    from ..studies.analysis import analysis_lines, analyze

    scenario = with_overrides(load_scenario(args.scenario), args)
    out = out_folder(args.out) if args.out else None
    res = analyze(scenario)
    text = "\n".join(analysis_lines(res))
    if out is not None:
        from ..report.network import write_analysis_report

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


def add_compare(sub: Subcommands) -> None:
    """Register ``compare`` on the subparsers ``sub`` of ``shipgrid``."""
    from ..studies.compare import DEFAULT_CONTROLLERS, accepted_controllers

    c = sub.add_parser("compare", help="several controllers on one scenario, side by side",
                       description="Run SCENARIO under each controller of --controllers into "
                                   "DIR/<controller>/, write DIR/comparison.csv (every metric of "
                                   "docs/model.md §10 per controller), DIR/comparison.md, overlay "
                                   "figures of voltage, δV and unit powers.")
    c.add_argument("scenario", metavar="SCENARIO", help=SCENARIO_HELP)
    c.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS),
                   help="comma-separated controllers (default "
                        f"{','.join(DEFAULT_CONTROLLERS)}); accepted: "
                        f"{', '.join(accepted_controllers())}")
    c.add_argument("--out", metavar="DIR",
                   help="output folder (default compare/<scenario>)")
    c.add_argument("--envelope", metavar="FILE|NAME",
                   help="judge every run against this tolerance envelope: a compliance column")
    figure_options(c)
    runner_options(c)
    c.add_argument("--prediction-errors", action="store_true",
                   help="also write prediction_errors.csv: the open-loop Vo prediction error "
                        "of the linear (current, nominal point) and nonlinear (Radau) models "
                        "along the nmpc-central run (or the first MPC run)")
    set_option(c)
    c.set_defaults(func=cmd_compare)


def cmd_compare(args: argparse.Namespace) -> int:
    """``shipgrid compare``."""
    from ..compliance import load_envelope
    from ..studies.compare import compare, parse_controllers

    names = parse_controllers(args.controllers)
    scenario = with_overrides(load_scenario(args.scenario), args)
    envelope = load_envelope(args.envelope) if args.envelope else None
    out = out_folder(args.out or f"compare/{scenario.name}")
    update, close = progress_bar(args.quiet)
    with native_log(out, args):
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
