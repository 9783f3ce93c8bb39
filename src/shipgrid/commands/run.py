"""``shipgrid run``: one scenario's closed loop, written into its run folder.

:func:`run_and_report` is what ``run`` and ``plant`` share: the progress bar, the signals
that stop a run cleanly, the run folder with its report, and the lines printed after it.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from ..console import LOG_NAME, progress_bar
from ..metrics.lines import summary_lines
from ..output import remove_stale
from ..scenario import load_scenario
from ..status import status_lines
from .folders import native_log, out_folder
from .options import (
    FIGURE_FORMATS,
    SCENARIO_HELP,
    Subcommands,
    controller_options,
    run_folder_options,
    set_option,
    with_overrides,
)

if TYPE_CHECKING:
    from pathlib import Path

    from ..record import Run
    from ..scenario import Scenario


def add_run(sub: Subcommands) -> None:
    """Register ``run`` on the subparsers ``sub`` of ``shipgrid``."""
    r = sub.add_parser("run", help="run one scenario and write its result folder",
                       description="Run SCENARIO (a built-in name or a TOML file) and write "
                                   "summary.json and timeseries.csv into --out.")
    r.add_argument("scenario", metavar="SCENARIO", help=SCENARIO_HELP)
    r.add_argument("--out", metavar="DIR",
                   help="output folder (default runs/<scenario>-<controller>)")
    r.add_argument("--envelope", metavar="FILE|NAME",
                   help="also judge every bus against this tolerance envelope (as 'shipgrid "
                        "check'): compliance.json; exit 3 if non-compliant, 1 if not "
                        "evaluable, where the run itself is complete")
    r.add_argument("--plant", metavar="FILE.fmu",
                   help="close the loop around this FMI 2.0 or 3.0 co-simulation FMU "
                        "instead of shipgrid's own plant (plant.fmu; docs/fmi.md); its "
                        "variables are checked by name and unit before the run")
    controller_options(r)
    run_folder_options(r)
    set_option(r)
    r.set_defaults(func=cmd_run)


def warn(lines: Sequence[str]) -> None:
    """Print each warning on stderr, one line each."""
    for line in lines:
        print(f"shipgrid: warning: {line}", file=sys.stderr)


def scenario_of(args: argparse.Namespace) -> Scenario:
    """The scenario of ``run``, ``serve`` or ``plant``, with the options that change it."""
    scenario = with_overrides(load_scenario(args.scenario), args)
    if getattr(args, "controller", None):
        scenario = scenario.with_controller(args.controller)
    nmpc_changes = {k: v for k in ("solver", "horizon", "preview")
                    if (v := getattr(args, k, None)) is not None}
    if nmpc_changes:
        scenario = replace(scenario, nmpc=replace(scenario.nmpc, **nmpc_changes))
    if getattr(args, "plant", None):
        scenario = replace(scenario, plant=replace(scenario.plant, fmu=args.plant))
    if getattr(args, "dense_dt", None) is not None:
        scenario = replace(scenario, simulation=replace(scenario.simulation,
                                                        dense_dt=args.dense_dt))
    return scenario


def cmd_run(args: argparse.Namespace) -> int:
    """``shipgrid run``."""
    from ..compliance import excursion_record, load_envelope
    from ..scenario import event_times
    from ..studies.run import run_scenario
    from .check import report

    scenario = scenario_of(args)
    envelope = load_envelope(args.envelope) if args.envelope else None
    bands = sorted(envelope.bands) if envelope else []
    out = out_folder(args.out or f"runs/{scenario.name}-{scenario.controller.value}")
    verdict = {"code": 0}

    def judged(run: Run) -> list[str]:  # the envelope's verdict, beside the run's folder
        verdict["code"], lines = report(excursion_record(run.result, event_times(scenario)),
                                        args.envelope, out)
        return lines

    from ..fmi.plant import check_scenario_plant

    check_scenario_plant(scenario)  # its FMU's variables, one line if wrong, before the run
    code = run_and_report(scenario, out, args, lambda progress, save: run_scenario(
        scenario, progress=progress, checkpoint=save, bands=bands),
        judged if envelope else None)
    return code or verdict["code"]


def run_and_report(scenario: Scenario, out: Path, args: argparse.Namespace,
                   execute: Callable[[Callable[[int, int], None], Callable[[Run], None]],
                                     Run], after: Callable[[Run], list[str]] | None = None
                   ) -> int:
    """Run ``execute(progress, checkpoint)`` and write, draw and print as ``shipgrid run``.

    ``after(run)`` writes what else the command adds to the folder and gives the lines it
    prints before the status.
    """
    from ..studies.run import scenario_warnings

    warn(scenario_warnings(scenario))
    update, close = progress_bar(args.quiet)

    def save(partial: Run) -> None:
        partial.write(out)

    with RunSignals() as signals:
        with native_log(out, args) as native:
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
            from ..plots.run import plot_run

            plot_run(run.result).savefig(out / drawn, dpi=130)
        from ..report.pages import write_run_report

        verdict = out / "compliance.json"  # written by `after` (run --envelope) only
        write_run_report(run, out / "report.html", {"overview": out / drawn} if drawn else None,
                         json.loads(verdict.read_text("utf-8")) if verdict.exists() else None)
    logged = f", {LOG_NAME}" if native.text else ""
    print(f"{scenario.name}: {run.result.message}; results in {out}/ (report.html{logged})")
    print("\n".join(summary_lines(run.metrics, run.result.controller) + extra))
    print("\n".join(status_lines(run.status.value, run.status_reasons)))
    return run.status.exit_code


class RunSignals:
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

    def __enter__(self) -> RunSignals:
        self._before = {s: signal.signal(s, self) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._before.items():
            signal.signal(s, handler)

    def __call__(self, signum: int, frame: object) -> None:
        """Handle one signal (see the class)."""
        from ..simulate import stop_or_interrupt, stop_requested

        if not self.writing and not stop_requested():
            stop_or_interrupt()
            return
        if self.writing and self._noted:
            raise KeyboardInterrupt
        self._noted = self.writing
        print("shipgrid: writing what the run computed, a moment"
              + ("; interrupt again to abandon it" if self.writing else ""),
              file=sys.stderr, flush=True)
