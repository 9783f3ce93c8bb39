"""``shipgrid check`` and ``shipgrid envelope``: does every bus meet its tolerance envelope.

``check RUNDIR --envelope FILE|NAME`` judges a run folder's excursions (``excursions.json``,
written by every run) against a magnitude–duration envelope (docs/compliance.md), writes
``RUNDIR/compliance.json`` and exits 0 compliant, 3 non-compliant, 1 not evaluable, 2 bad
input. ``envelope list`` names the built-in envelopes, ``envelope show NAME`` prints one as
a TOML file to start one's own from.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..compliance import (
    BUILTIN_ENVELOPES,
    RECORD_FILE,
    exit_code,
    judge,
    load_envelope,
    verdict_lines,
)
from ..errors import ConfigError
from ..output import write_json
from .options import Subcommands

COMPLIANCE_FILE = "compliance.json"
"""What ``check`` (and ``run --envelope``) writes into the run folder."""


def cmd_check(args: argparse.Namespace) -> int:
    """``shipgrid check RUNDIR --envelope FILE|NAME``."""
    folder = Path(args.rundir)
    path = folder / RECORD_FILE
    if not folder.is_dir():
        raise ConfigError(f"check: {folder} is not a run folder (no such directory)")
    if not path.is_file():
        raise ConfigError(f"check: {folder} holds no {RECORD_FILE}: it is not a run folder, or "
                          f"its run recorded no continuous trajectory; run it again")
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"check: {path} is not a readable record ({err})") from None
    code, lines = report(record, args.envelope, folder)
    print("\n".join(lines))
    return code


def report(record: dict[str, Any], envelope: str, folder: Path) -> tuple[int, list[str]]:
    """Judge ``record`` by ``envelope`` and write the verdict into ``folder``.

    Returns the exit code of the verdict and the lines that say it.
    """
    res = judge(record, load_envelope(envelope))
    write_json(folder / COMPLIANCE_FILE, res)
    return exit_code(res["verdict"]), [*verdict_lines(res),
                                       f"verdict in {folder / COMPLIANCE_FILE}"]


def cmd_envelope(args: argparse.Namespace) -> int:
    """``shipgrid envelope list|show NAME``."""
    if args.action == "list":
        for name in BUILTIN_ENVELOPES:
            env = load_envelope(name)
            flag = "" if env.verified else " (placeholder, verified = false)"
            print(f"{name:12s} {env.source}{flag}")
        return 0
    if args.name not in BUILTIN_ENVELOPES:
        raise ConfigError(f"envelope show needs one of {list(BUILTIN_ENVELOPES)}, got "
                          f"{args.name!r}")
    sys.stdout.write(BUILTIN_ENVELOPES[args.name])
    return 0


def add_check(sub: Subcommands) -> None:
    """Register ``check`` on the subparsers ``sub`` of ``shipgrid``."""
    c = sub.add_parser("check", help="judge a run folder against a tolerance envelope",
                       description="Judge the continuous bus voltages of the run in RUNDIR "
                                   "against a magnitude-duration envelope (a TOML file or a "
                                   "built-in name, 'shipgrid envelope list'); writes "
                                   "RUNDIR/compliance.json. Exit 0 compliant, 3 "
                                   "non-compliant, 1 not evaluable, 2 bad input.")
    c.add_argument("rundir", metavar="RUNDIR", help="a folder written by shipgrid run")
    c.add_argument("--envelope", required=True, metavar="FILE|NAME",
                   help="the envelope: a TOML file or a built-in name")
    c.set_defaults(func=cmd_check)


def add_envelope(sub: Subcommands) -> None:
    """Register ``envelope`` on the subparsers ``sub`` of ``shipgrid``."""
    e = sub.add_parser("envelope", help="list or show the built-in tolerance envelopes",
                       description="'list' names the built-in envelopes with their sources; "
                                   "'show NAME' prints one as TOML, to start one's own.")
    e.add_argument("action", choices=("list", "show"))
    e.add_argument("name", nargs="?", metavar="NAME", help="a built-in envelope")
    e.set_defaults(func=cmd_envelope)
