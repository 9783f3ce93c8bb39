"""The command-line side of ``shipgrid serve`` and ``shipgrid plant``: options and checks.

The commands themselves are in :mod:`shipgrid.cli`; bad input here is a
:class:`~shipgrid.errors.ConfigError` naming the option (one line, exit 2).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..config_check import number
from ..errors import ConfigError
from ..scenario import BUILTIN_SCENARIOS
from .certs import CertPaths
from .failsafe import DEFAULT_HOLD, DEFAULT_RAMP, LOCKSTEP_DEADLINE_S, FailSafeSettings

if TYPE_CHECKING:
    from .security import Endpoint

Command = Callable[[argparse.Namespace], int]
Options = Callable[[argparse.ArgumentParser], None]


def link_of(args: argparse.Namespace, side: str, warn: Callable[[Sequence[str]], None]
            ) -> tuple[Endpoint, CertPaths | None]:
    """The endpoint and certificate folder of ``serve`` or ``plant`` (``side``).

    None for the certificates with ``--insecure``, after ``warn`` has printed why not.
    """
    from .security import INSECURE_WARNING, Endpoint  # loads OPC UA: only serve and plant

    flag = "--endpoint" if side == "server" else "--connect"
    url = getattr(args, flag[2:])
    if not getattr(args, "scenario", None) or not url:
        raise ConfigError(f"needs a SCENARIO and {flag} opc.tcp://HOST:PORT")
    endpoint = Endpoint.parse(url, flag)
    if args.insecure:
        if args.certs:
            raise ConfigError("--certs and --insecure: choose one")
        warn([INSECURE_WARNING])
        return endpoint, None
    if not args.certs:
        raise ConfigError("--certs DIR is required (make a test bench's pair with 'shipgrid "
                          "serve --init-certs DIR'), or --insecure")
    return endpoint, CertPaths(Path(args.certs)).checked(side)


def stale_after(args: argparse.Namespace) -> float:
    """``--stale-after``, checked (s)."""
    return number(args.stale_after, "--stale-after", minimum=0.0, strict=True, unit="s")


def failsafe_of(args: argparse.Namespace, t_s: float) -> FailSafeSettings:
    """``--deadline``, ``--hold`` and ``--ramp``, checked; the deadline's default by mode."""
    if args.deadline is not None:
        deadline = number(args.deadline, "--deadline", minimum=0.0, strict=True, unit="ms") / 1e3
    else:
        deadline = 0.5 * t_s if args.realtime else LOCKSTEP_DEADLINE_S
    return FailSafeSettings(
        deadline=deadline,
        hold=int(number(args.hold, "--hold", minimum=0, integer=True)),
        ramp=int(number(args.ramp, "--ramp", minimum=1, integer=True)))


def network_line(network: dict[str, Any]) -> str:
    """The line ``shipgrid plant`` prints about the link."""
    lat = network["latency_ms"]

    def ms(v: float | None) -> str:
        return "–" if v is None else f"{v:.2f}"

    return (f"  network               {network['mode']}, {network['steps']} steps, "
            f"{network['late']} late; round trip median {ms(lat['median'])}, p99 "
            f"{ms(lat['p99'])} ms (network.csv)")


def quiet_asyncua() -> None:
    """The asyncua library's log: errors only, one line each (no traceback), on stderr."""
    class OneLine(logging.Formatter):
        def formatException(self, ei: Any) -> str:
            return ""

    handler = logging.StreamHandler()
    handler.setFormatter(OneLine("asyncua: %(levelname)s: %(message)s"))
    for name in ("asyncua", "asyncuagds"):  # the library's loggers
        log = logging.getLogger(name)
        log.setLevel(logging.ERROR)
        log.addHandler(handler)
        log.propagate = False


def add_parsers(sub: Any, serve: Command, plant: Command, controller_options: Options,
                run_folder_options: Options) -> None:
    """Add ``shipgrid serve`` (running ``serve``) and ``plant`` to the subparsers ``sub``.

    ``controller_options`` adds to ``serve`` the options of ``shipgrid run`` that choose the
    controller, ``run_folder_options`` to ``plant`` those that shape its run folder.
    """
    scen = f"built-in name ({', '.join(BUILTIN_SCENARIOS)}) or path to a TOML file"

    def security(p: argparse.ArgumentParser) -> None:
        p.add_argument("--certs", metavar="DIR",
                       help="certificate folder (shipgrid serve --init-certs DIR makes one); "
                            "every certificate and key in it is checked at start-up")
        p.add_argument("--insecure", action="store_true",
                       help="no signing, no encryption, no client authentication (a warning "
                            "is printed)")

    v = sub.add_parser("serve", help="serve a controller over OPC UA",
                       description="Serve SCENARIO's controller as an OPC UA server: one "
                                   "control step per call of its Step method (namespace: "
                                   "docs/opcua.md). Basic256Sha256 SignAndEncrypt with "
                                   "certificate clients only; --insecure to go without.")
    v.add_argument("scenario", metavar="SCENARIO", nargs="?", help=scen)
    v.add_argument("--endpoint", metavar="URL", help="where to listen: opc.tcp://HOST:PORT")
    security(v)
    v.add_argument("--init-certs", metavar="DIR",
                   help="write a self-signed server and client pair into DIR, then exit; "
                        "refused if DIR already holds any of its files (remove them to make "
                        "a new pair: clients with the old certificate are then locked out)")
    controller_options(v)
    v.add_argument("--stale-after", type=float, default=1.0, metavar="S",
                   help="mark the outputs stale after S seconds without a measurement "
                        "(default 1)")
    v.add_argument("--out", metavar="DIR", help="also write the service's log to DIR/service.log")
    v.set_defaults(func=serve)

    q = sub.add_parser("plant", help="run the plant against a controller served over OPC UA",
                       description="Run SCENARIO's plant against the service at --connect "
                                   "and write the run folder of 'shipgrid run' plus "
                                   "network.csv. Lock-step (wait for every answer) unless "
                                   "--realtime. A set-point missing at the deadline: the last "
                                   "is held for --hold samples, then δV ramps to zero over "
                                   "--ramp samples (droop alone).")
    q.add_argument("scenario", metavar="SCENARIO", help=scen)
    q.add_argument("--connect", metavar="URL", required=True,
                   help="the service's endpoint, opc.tcp://HOST:PORT")
    q.add_argument("--out", metavar="DIR", required=True, help="output folder")
    security(q)
    q.add_argument("--realtime", action="store_true",
                   help="pace the samples to the wall clock; apply what arrived by the deadline")
    q.add_argument("--deadline", type=float, metavar="MS",
                   help="answer deadline after sending (ms; default "
                        f"{LOCKSTEP_DEADLINE_S * 1e3:g} in lock-step, half a sample with "
                        "--realtime)")
    q.add_argument("--hold", type=int, default=DEFAULT_HOLD, metavar="N",
                   help="missed samples on which the last set-point is held (default "
                        f"{DEFAULT_HOLD})")
    q.add_argument("--ramp", type=int, default=DEFAULT_RAMP, metavar="N",
                   help=f"samples over which δV then ramps to zero (default {DEFAULT_RAMP})")
    run_folder_options(q)
    q.set_defaults(func=plant)
