"""The ``shipgrid`` command line: its parser, assembled from :mod:`shipgrid.commands`.

Each group of :mod:`shipgrid.commands` registers its subcommands and what they do; here they
are put together, and the errors of any of them mapped to the exit codes of :func:`main`.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import traceback
from collections.abc import Callable, Sequence

from .commands import bench, check, fmu, run, scenario, service, studies
from .commands.folders import forget_created, remove_created
from .commands.options import Subcommands
from .errors import ShipgridError
from .plots.labels import CENTRAL_CASE, LOCAL_CASE
from .version import __version__

EXIT_CONFIG = 2
"""The exit code of bad input."""

SUBCOMMANDS: tuple[Callable[[Subcommands], None], ...] = (
    run.add_run, service.add_serve, service.add_plant, scenario.add_scenario,
    check.add_check, check.add_envelope, studies.add_reproduce, studies.add_sweep,
    bench.add_bench, studies.add_analyze, studies.add_compare, fmu.add_fmu,
)
"""What registers each subcommand, in the order ``shipgrid --help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``shipgrid`` command."""
    ap = argparse.ArgumentParser(
        prog="shipgrid",
        description="Simulate an MVDC shipboard microgrid under droop, centralised NMPC "
                    f"({CENTRAL_CASE}) or localised economic NMPC ({LOCAL_CASE}) control.",
    )
    ap.add_argument("--version", action="version", version=f"shipgrid {__version__}")
    ap.add_argument("--debug", action="store_true",
                    help="show the full traceback on errors")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    return ap


def _interrupt(signum: int, frame: object) -> None:
    """SIGINT and SIGTERM: a run stops after its step; outside one, KeyboardInterrupt.

    The run saves what it computed (:func:`shipgrid.simulate.stop_or_interrupt`).
    """
    from .simulate import stop_or_interrupt

    stop_or_interrupt()


class _ConsoleHandler(logging.Handler):
    """Writes each record to :func:`~.console.console`, looked up when the record comes.

    The console's stderr also while a run's capture sends descriptor 2 and ``sys.stderr``
    to its solver log (where a handler bound to ``sys.stderr`` at start-up would write).
    """

    def emit(self, record: logging.LogRecord) -> None:
        """Write ``record``, formatted, on the console."""
        from .console import console

        try:
            out = console()
            out.write(self.format(record) + "\n")
            out.flush()
        except Exception:  # a closed console: logging's own report, not a crash
            self.handleError(record)


def _announce_compilations() -> None:
    """Print every compilation of generated C on the console as it starts and ends (once)."""
    from .controllers.codegen import announcements

    if not announcements.handlers:
        handler = _ConsoleHandler()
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
    forget_created()
    before = {s: signal.signal(s, _interrupt) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        return int(args.func(args))
    except ShipgridError as err:
        remove_created()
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
    finally:  # a caller in the same process (a notebook, a test) gets its handlers back
        for s, handler in before.items():
            signal.signal(s, handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
