"""Where a subcommand writes: its output folder, checked, and the solver libraries' log in it.

The folders :func:`out_folder` creates are remembered, so that a command that then refuses
its input (exit 2) leaves none of them behind (:func:`remove_created`).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from contextlib import AbstractContextManager, suppress
from datetime import datetime
from pathlib import Path

from ..console import LOG_NAME, NativeOutput, capture_native_output
from ..errors import ConfigError

_CREATED: list[Path] = []
"""Folders :func:`out_folder` created, innermost first: removed again, if still empty,
when the command then refuses its input (exit 2)."""


def out_folder(path: str | Path, flag: str = "--out") -> Path:
    """``path`` as an output folder that exists and can be written, created if need be.

    Raises
    ------
    ConfigError
        Naming ``flag``, the path and why not: an existing file, a folder that cannot be
        created or one that cannot be written.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{flag} {p}: exists and is not a folder")
    new = [q for q in (p, *p.parents) if not q.exists()]
    try:
        p.mkdir(parents=True, exist_ok=True)
        _CREATED.extend(new)
    except OSError as err:
        raise ConfigError(f"{flag} {p}: cannot create the folder: "
                          f"{err.strerror or err}") from None
    try:
        fd, probe = tempfile.mkstemp(dir=p, prefix=".shipgrid-write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ConfigError(f"{flag} {p}: cannot write into the folder: "
                          f"{err.strerror or err}") from None
    return p


def forget_created() -> None:
    """Start a command: no folder created yet."""
    _CREATED.clear()


def remove_created() -> None:
    """Remove the folders :func:`out_folder` created, those still empty."""
    while _CREATED:
        with suppress(OSError):
            _CREATED.pop(0).rmdir()


def native_log(out: Path, args: argparse.Namespace, *, fresh: bool = True
               ) -> AbstractContextManager[NativeOutput]:
    """The capture of the solver libraries' output of a command into ``out/solver.log``."""
    stamp = datetime.now().isoformat(timespec="seconds")
    return capture_native_output(out / LOG_NAME, echo=args.debug, fresh=fresh,
                                 header=f"shipgrid {args.command}, {stamp}")
