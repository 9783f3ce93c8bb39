"""``shipgrid scenario``: list the built-in scenarios, show one as TOML, or build a zonal ship.

``scenario zonal --zones N [--buses-per-zone 2]`` prints the notional zonal ship of N zones
(docs/model.md §11.5) as a complete, editable scenario, so that a scale study is one command
and a sweep over the ship's size a loop over ``--zones``.
"""

from __future__ import annotations

import argparse
import sys

from ..errors import ConfigError, ShipgridError
from ..plant.zonal import MAX_ZONES
from ..scenario import BUILTIN_SCENARIOS, load_scenario, zonal_scenario
from .options import Subcommands

ACTIONS = ("show", "list", "zonal")


def cmd_scenario(args: argparse.Namespace) -> int:
    """``shipgrid scenario show|list|zonal``."""
    if args.action == "list":
        for name, make in BUILTIN_SCENARIOS.items():
            print(f"{name:16s} {make().description}")
        return 0
    if args.action == "zonal":
        if args.name:
            raise ConfigError(f"scenario zonal takes no NAME (got {args.name!r}): the ship is "
                              "set by --zones and --buses-per-zone")
        if args.zones is None:
            raise ConfigError(f"scenario zonal needs --zones N (an integer in [1, {MAX_ZONES}])")
        scenario = zonal_scenario(args.zones, args.buses_per_zone)
    else:
        if args.zones is not None or args.buses_per_zone != 2:
            raise ConfigError("--zones and --buses-per-zone belong to 'scenario zonal'")
        if not args.name:
            raise ShipgridError("scenario show needs a NAME or a TOML path")
        scenario = load_scenario(args.name)
    sys.stdout.write(scenario.to_toml(args.units))
    return 0


def add_scenario(sub: Subcommands) -> None:
    """Register ``scenario`` on the subparsers ``sub`` of ``shipgrid``."""
    s = sub.add_parser("scenario", help="show or list scenarios, or build a zonal ship",
                       description="'show NAME' prints a complete scenario TOML that can be "
                                   "saved, edited and run; 'list' names the built-ins; "
                                   "'zonal --zones N' prints a notional zonal ship of N "
                                   "zones (two buses a zone by default) the same way.")
    s.add_argument("action", choices=ACTIONS)
    s.add_argument("name", nargs="?", metavar="NAME", help="built-in name or TOML path")
    s.add_argument("--units", choices=["si", "eng"], default="si",
                   help="write plain SI numbers (si, default) or engineering quantities "
                        "with their units, \"30 MW\", \"0.4 mH\" (eng); both load to the "
                        "same scenario")
    s.add_argument("--zones", type=_count, metavar="N",
                   help=f"zonal: the number of zones, 1 to {MAX_ZONES}")
    s.add_argument("--buses-per-zone", type=_count, default=2, metavar="K",
                   help="zonal: 2 (port and starboard buses with a cross-tie, a ring; "
                        "default) or 1 (one bus a zone, a chain)")
    s.set_defaults(func=cmd_scenario)


def _count(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
