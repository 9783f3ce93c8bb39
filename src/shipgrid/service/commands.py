"""The command-line side of ``shipgrid serve`` and ``shipgrid plant``: their options' checks.

The commands and their parsers are in :mod:`shipgrid.commands.service`; bad input here is a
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
from .certs import CertPaths
from .failsafe import LOCKSTEP_DEADLINE_S, FailSafeSettings

if TYPE_CHECKING:
    from .security import Endpoint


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
