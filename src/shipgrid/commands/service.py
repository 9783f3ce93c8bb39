"""``shipgrid serve`` and ``shipgrid plant``: a controller over OPC UA, and the plant that uses it.

Their options are checked by :mod:`shipgrid.service.commands` (bad input a
:class:`~shipgrid.errors.ConfigError` naming the option: one line, exit 2); the OPC UA
library is loaded only when one of them runs.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from ..errors import ConfigError
from ..service.failsafe import DEFAULT_HOLD, DEFAULT_RAMP, LOCKSTEP_DEADLINE_S
from .folders import out_folder
from .options import (
    SCENARIO_HELP,
    Subcommands,
    controller_options,
    run_folder_options,
    set_option,
)
from .run import run_and_report, scenario_of, warn

if TYPE_CHECKING:
    from ..record import Run


def _security_options(parser: argparse.ArgumentParser) -> None:
    """``--certs`` and ``--insecure``: how ``serve`` and ``plant`` secure their link."""
    parser.add_argument("--certs", metavar="DIR",
                        help="certificate folder (shipgrid serve --init-certs DIR makes one); "
                             "every certificate and key in it is checked at start-up")
    parser.add_argument("--insecure", action="store_true",
                        help="no signing, no encryption, no client authentication (a warning "
                             "is printed)")


def add_serve(sub: Subcommands) -> None:
    """Register ``serve`` on the subparsers ``sub`` of ``shipgrid``."""
    v = sub.add_parser("serve", help="serve a controller over OPC UA",
                       description="Serve SCENARIO's controller as an OPC UA server: one "
                                   "control step per call of its Step method (namespace: "
                                   "docs/opcua.md). Basic256Sha256 SignAndEncrypt with "
                                   "certificate clients only; --insecure to go without.")
    v.add_argument("scenario", metavar="SCENARIO", nargs="?", help=SCENARIO_HELP)
    v.add_argument("--endpoint", metavar="URL", help="where to listen: opc.tcp://HOST:PORT")
    _security_options(v)
    v.add_argument("--init-certs", metavar="DIR",
                   help="write a self-signed server and client pair into DIR, then exit; "
                        "refused if DIR already holds any of its files (remove them to make "
                        "a new pair: clients with the old certificate are then locked out)")
    controller_options(v)
    set_option(v)
    v.add_argument("--stale-after", type=float, default=1.0, metavar="S",
                   help="mark the outputs stale after S seconds without a measurement "
                        "(default 1)")
    v.add_argument("--out", metavar="DIR", help="also write the service's log to DIR/service.log")
    v.set_defaults(func=cmd_serve)


def add_plant(sub: Subcommands) -> None:
    """Register ``plant`` on the subparsers ``sub`` of ``shipgrid``."""
    q = sub.add_parser("plant", help="run the plant against a controller served over OPC UA",
                       description="Run SCENARIO's plant against the service at --connect "
                                   "and write the run folder of 'shipgrid run' plus "
                                   "network.csv. Lock-step (wait for every answer) unless "
                                   "--realtime. A set-point missing at the deadline: the last "
                                   "is held for --hold samples, then δV ramps to zero over "
                                   "--ramp samples (droop alone).")
    q.add_argument("scenario", metavar="SCENARIO", help=SCENARIO_HELP)
    q.add_argument("--connect", metavar="URL", required=True,
                   help="the service's endpoint, opc.tcp://HOST:PORT")
    q.add_argument("--out", metavar="DIR", required=True, help="output folder")
    _security_options(q)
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
    set_option(q)
    q.set_defaults(func=cmd_plant)


def cmd_serve(args: argparse.Namespace) -> int:
    """``shipgrid serve``."""
    import asyncio

    from ..service import commands
    from ..service.certs import init_certs

    if args.init_certs:
        paths = init_certs(args.init_certs)
        print(f"certificates in {paths.root}/: server.der, server_key.pem, client.der, "
              f"client_key.pem, trusted/client.der")
        return 0
    endpoint, certs = commands.link_of(args, "server", warn)
    from ..loop.timing import one_blas_thread
    from ..service.server import build_service, log_to

    scenario = scenario_of(args)
    log_to(out_folder(args.out) / "service.log" if args.out else None)
    commands.quiet_asyncua()
    try:
        with one_blas_thread():  # the served controller's steps, as in process
            service = build_service(scenario, endpoint, certs,
                                    stale_after=commands.stale_after(args))
            asyncio.run(service.run(lambda line: print(line, flush=True)))
    except OSError as err:
        raise ConfigError(f"--endpoint {args.endpoint}: cannot listen: "
                          f"{err.strerror or err}") from None
    except KeyboardInterrupt:
        print("shipgrid serve: stopped", file=sys.stderr)
    return 0


def cmd_plant(args: argparse.Namespace) -> int:
    """``shipgrid plant``."""
    from ..service import commands
    from ..service.plant import NetworkRun, run_plant

    endpoint, certs = commands.link_of(args, "client", warn)
    scenario = scenario_of(args)
    failsafe = commands.failsafe_of(args, scenario.simulation.t_s)
    out = out_folder(args.out)
    commands.quiet_asyncua()
    done: list[NetworkRun] = []

    def execute(progress: Callable[[int, int], None], save: Callable[[Run], None]) -> Run:
        done.append(run_plant(scenario, endpoint, certs, failsafe=failsafe,
                              realtime=args.realtime, progress=progress, checkpoint=save))
        return done[0].run

    def after(run: Run) -> list[str]:
        done[0].write(out)
        return [commands.network_line(run.metrics["network"])]

    return run_and_report(scenario, out, args, execute, after)
