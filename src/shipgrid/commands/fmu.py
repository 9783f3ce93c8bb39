"""``shipgrid fmu export SCENARIO --out ship.fmu [--fmi 2|3]``: the plant as an FMU.

Writes the scenario's plant as an FMI 2.0 or 3.0 co-simulation FMU (docs/fmi.md,
:func:`~shipgrid.fmi.export.export_fmu`). Exit 0 written, 2 bad input (one line on stderr
naming what: an unknown scenario, what the FMU cannot carry).
"""

from __future__ import annotations

import argparse
import sys

from ..errors import ConfigError, VoltageCollapseError
from ..fmi.export import export_fmu
from ..scenario import load_scenario
from .options import Subcommands


def cmd_fmu_export(args: argparse.Namespace) -> int:
    """``shipgrid fmu export``: write the FMU, print where; 2 and one line if it cannot."""
    try:
        path = export_fmu(load_scenario(args.scenario), args.out, fmi_version=args.fmi)
    except (ConfigError, VoltageCollapseError) as err:
        print(f"shipgrid fmu export: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path} (FMI {args.fmi}.0 co-simulation)")
    return 0


def add_fmu(sub: Subcommands) -> None:
    """Add ``shipgrid fmu export`` to the subcommands ``sub``."""
    fmu = sub.add_parser("fmu", help="the plant as a Functional Mock-up Unit (FMI)",
                         description="Export a scenario's plant as an FMI co-simulation FMU "
                                     "(docs/fmi.md).")
    actions = fmu.add_subparsers(dest="fmu_action", required=True)
    e = actions.add_parser("export", help="write the scenario's plant as an FMU",
                           description="Write the plant of SCENARIO (its grid, limits and "
                                       "state of charge, started at its t = 0 operating "
                                       "point) as a self-contained FMI 2.0 or 3.0 "
                                       "co-simulation FMU for Linux on x86-64. Exit 0 "
                                       "written, 2 bad input.")
    e.add_argument("scenario", metavar="SCENARIO", help="a built-in name or a TOML file")
    e.add_argument("--out", required=True, metavar="FILE", help="the FMU to write (.fmu)")
    e.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="the FMI version: 2 (FMI 2.0, the default) or 3 (FMI 3.0)")
    e.set_defaults(func=cmd_fmu_export)
