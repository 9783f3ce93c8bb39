"""Start ``shipgrid serve`` as a process of its own and wait until it listens.

For a test bench, a benchmark or a test: the service then runs, and can be killed, apart
from the plant.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Sequence

from ..errors import ShipgridError

READY_TIMEOUT_S = 60.0
"""How long the service may take to build its controller and listen (s)."""


def free_port() -> int:
    """A TCP port on the loopback interface that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_service(args: Sequence[str], timeout: float = READY_TIMEOUT_S
                  ) -> subprocess.Popen[str]:
    """``python -m shipgrid.cli serve ARGS...`` once it has printed that it listens.

    Its standard error goes to the caller's; its standard output is read here up to the
    line that says it listens.

    Raises
    ------
    ShipgridError
        If it exits or does not listen within ``timeout`` seconds (it is then killed).
    """
    proc = subprocess.Popen([sys.executable, "-m", "shipgrid.cli", "serve", *args],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if " listening on " in line:
            return proc
        if not line and proc.poll() is not None:
            break
    proc.kill()
    proc.wait()
    raise ShipgridError(f"shipgrid serve {' '.join(args)} did not start (exit code "
                        f"{proc.returncode})")
