"""The options several subcommands share, and the scenario they change.

Each function here adds one family of options to a subcommand's parser, with the same
names, defaults and help wherever it appears; :func:`with_overrides` applies the ``--set``
options to a scenario.
"""

from __future__ import annotations

import argparse
import tomllib
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, TypeAlias

from ..errors import ConfigError
from ..scenario import BUILTIN_SCENARIOS
from ..settings import ControllerKind

if TYPE_CHECKING:
    from ..scenario import Scenario

Subcommands: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"
"""The subparsers of the ``shipgrid`` parser, on which a group adds its subcommands."""

FIGURE_FORMATS = ("png", "svg", "pdf")
"""The formats ``--format`` draws figures in."""

SCENARIO_HELP = f"built-in name ({', '.join(BUILTIN_SCENARIOS)}) or path to a TOML file"
"""The help of a subcommand's SCENARIO argument."""


def controller_options(parser: argparse.ArgumentParser) -> None:
    """``--controller``, ``--solver``, ``--horizon``, ``--preview``: the controller to run."""
    parser.add_argument("--controller", choices=[k.value for k in ControllerKind],
                        help="controller (default: the scenario's own)")
    parser.add_argument("--solver", help="NMPC optimisation path (default: the scenario's)")
    parser.add_argument("--horizon", type=int, help="NMPC prediction horizon N_p")
    parser.add_argument("--preview", choices=["schedule", "hold"],
                        help="NMPC load preview: the schedule, or the present load held")


def run_folder_options(parser: argparse.ArgumentParser) -> None:
    """``--dense-dt``, ``--figures``, ``--format``, ``--quiet``: what a run folder gets."""
    parser.add_argument("--dense-dt", type=float, metavar="S",
                        help="also record the trajectory every S seconds into DIR/dense.csv "
                             "(the timeseries columns; the figures use it too)")
    parser.add_argument("--figures", action="store_true", help="also draw an overview figure")
    parser.add_argument("--format", choices=FIGURE_FORMATS,
                        help="format of the overview figure (default png; implies --figures)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def figure_options(parser: argparse.ArgumentParser) -> None:
    """``--format`` of the figures a study draws and ``--quiet``."""
    parser.add_argument("--format", choices=FIGURE_FORMATS, default="png",
                        help="figure format (default png)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def runner_options(parser: argparse.ArgumentParser) -> None:
    """``--workers`` and ``--scheduler``: where the independent runs of a study go.

    See :func:`shipgrid.studies.runner.make_backend`.
    """
    parser.add_argument("--workers", type=int, metavar="N",
                        help="local processes for the independent runs (default: one per "
                             "CPU; 1 runs them here, one after the other)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run them on an existing Dask cluster, e.g. tcp://HOST:8786 "
                             "(pip install 'shipgrid[dask]')")


def set_option(parser: argparse.ArgumentParser) -> None:
    """``--set PATH=VALUE``, repeatable: a field of the scenario, before it is validated."""
    parser.add_argument("--set", action="append", metavar="PATH=VALUE",
                        help="set a field of the scenario by its dotted path, as a sweep "
                             "does (nmpc.Q=10, simulation.t_final=2, "
                             "'profile.ppl[0].value=8 MW', 'grid.units[0].L=0.4 mH'); "
                             "repeatable; units allowed; recorded in the config of the "
                             "summary.json (analysis.json for analyze) it writes")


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
    from ..studies.sweep import with_assignments

    return with_assignments(scenario, assignments(args.set), "--set")
