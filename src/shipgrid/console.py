"""What the solver libraries print, kept off the console and in ``solver.log``.

The solver libraries print by two routes: CasADi hands the messages of CVODES (``At t =
..., mxstep steps taken before reaching tout``) and IPOPT (its banner, iteration tables) to
Python's ``sys.stderr`` / ``sys.stdout``; qpOASES, fatrop and compiled code write straight
to the C-level file descriptors 1 and 2. :func:`capture_native_output` takes both into a
temporary file while a run goes on and appends what it caught to a log file. shipgrid's
own console output (progress bars, messages) goes to :func:`console`, the terminal's
stderr still. :func:`quick_exit_collection` shortens the exit of a command's process.
"""

from __future__ import annotations

import atexit
import ctypes
import gc
import io
import os
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

LOG_NAME = "solver.log"
"""The file of a run (or sweep, comparison, reproduction) folder that holds what the solver
libraries printed."""

_LOCK = threading.RLock()
"""Held while this process captures: the descriptors are per process, so a capture asked
for in another thread meanwhile leaves them alone (its output goes to the active one)."""


@dataclass
class NativeOutput:
    """What one capture caught (filled in when it ends)."""

    text: str = ""


def _libc_flush() -> None:
    """Flush every C stdio stream (a redirected stdout is block-buffered by the C library)."""
    with suppress(Exception):
        ctypes.CDLL(None).fflush(None)


def _writes_to(stream: Any, fd: int) -> bool:
    """Whether the Python stream ``stream`` writes to the descriptor ``fd``."""
    try:
        return stream.fileno() == fd
    except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
        return False


def _text_on(fd: int, like: Any) -> IO[str]:
    """A line-buffered text stream on a duplicate of ``fd``, with the encoding of ``like``."""
    return open(os.dup(fd), "w", encoding=getattr(like, "encoding", None) or "utf-8",
                errors="backslashreplace", buffering=1)


_CONSOLE: list[IO[str]] = []
"""The console's stderr of each active capture, innermost last."""


def console() -> IO[str]:
    """Where shipgrid's own messages and progress bars go.

    The terminal's stderr, also while a capture sends ``sys.stderr`` to the log.
    """
    return _CONSOLE[-1] if _CONSOLE else sys.stderr


def console_is_terminal() -> bool:
    """Whether :func:`console` is a terminal (progress bars are drawn only there)."""
    try:
        return bool(console().isatty())
    except (AttributeError, OSError, ValueError):
        return False


def quick_exit_collection() -> None:
    """At the interpreter's exit, spare the cycle collector's passes over what is alive.

    A command ends with the solver and plotting libraries loaded and its run in memory, and
    the interpreter's shutdown would scan all of it for reference cycles before the process
    ends. :func:`gc.freeze` as an exit handler (registered once; the handlers registered
    after it, the libraries' own, run before it) takes those objects out of the collector's
    sight: the process ends as soon as the modules are cleared. Files are written and
    closed by then; Python never promises the finalizers of objects alive at exit anyway.
    """
    atexit.unregister(gc.freeze)
    atexit.register(gc.freeze)


def append_log(path: Path, text: str, header: str | None = None) -> None:
    """Append ``text`` to the log file ``path``, created with its folder.

    The text follows a line ``== header ==`` when a header is given.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", encoding="utf-8") as fh:
        if header:
            fh.write(f"== {header} ==\n")
        fh.write(text if text.endswith("\n") else text + "\n")


@contextmanager
def capture_native_output(log: str | Path | None = None, *, echo: bool = False,
                          header: str | None = None, fresh: bool = False
                          ) -> Iterator[NativeOutput]:
    """Send what the solver libraries print into ``log``, for the ``with`` block.

    The descriptors 1 and 2 and Python's ``sys.stdout`` and ``sys.stderr`` all point at
    one temporary file meanwhile (child processes started meanwhile inherit the
    descriptors); :func:`console` is the console's stderr, for the progress bar and
    messages. Nested captures in one thread work (the inner one takes what is printed while
    it lasts); one asked for in another thread while a capture is active does nothing.

    Parameters
    ----------
    log
        File to append the caught text to (created when there is something to write);
        None to keep it only in the returned :class:`NativeOutput`.
    echo
        Also copy the caught text to the console when the capture ends (``--debug``).
    header
        A line written before the caught text in ``log``.
    fresh
        Remove ``log`` first (a run folder written anew starts a new log).
    """
    caught = NativeOutput()
    path = None if log is None else Path(log)
    if path is not None and fresh:
        with suppress(OSError):
            path.unlink(missing_ok=True)
    if not _LOCK.acquire(blocking=False):
        yield caught
        return
    try:
        try:
            for fd in (1, 2):
                os.fstat(fd)
        except OSError:  # no descriptor to redirect (a daemon without stdio)
            yield caught
            return
        old_out, old_err = sys.stdout, sys.stderr
        for stream in (old_out, old_err):
            with suppress(Exception):
                stream.flush()
        _libc_flush()
        saved = {fd: os.dup(fd) for fd in (1, 2)}
        own_console = None
        if _CONSOLE:
            shown = _CONSOLE[-1]
        elif _writes_to(old_err, 2):
            shown = own_console = _text_on(saved[2], old_err)
        else:  # not the descriptor (pytest's capsys, a notebook): it stays the console
            shown = old_err
        _CONSOLE.append(shown)
        tmp = tempfile.TemporaryFile(prefix="shipgrid-native-")
        streams = [_text_on(tmp.fileno(), old_out), _text_on(tmp.fileno(), old_err)]
        try:
            for fd in (1, 2):
                os.dup2(tmp.fileno(), fd)
            sys.stdout, sys.stderr = streams
            yield caught
        finally:
            sys.stdout, sys.stderr = old_out, old_err
            for stream in streams:
                with suppress(Exception):
                    stream.close()
            _libc_flush()
            for fd in (1, 2):
                os.dup2(saved[fd], fd)
                os.close(saved[fd])
            out = _CONSOLE.pop()
            tmp.seek(0)
            caught.text = tmp.read().decode("utf-8", "replace")
            tmp.close()
            if caught.text:
                if path is not None:
                    with suppress(OSError):
                        append_log(path, caught.text, header)
                if echo:
                    with suppress(Exception):
                        out.write(caught.text)
                        out.flush()
            if own_console is not None:
                with suppress(Exception):
                    own_console.close()
    finally:
        _LOCK.release()


def emit_native(text: str) -> None:
    """Write ``text`` (what a worker process caught) to this process's descriptor 2.

    An active capture takes it there as if it had been printed here.
    """
    if not text:
        return
    data = text.encode("utf-8", "replace")
    with suppress(OSError):
        while data:
            data = data[os.write(2, data):]


def clipped(text: str, limit: int = 1 << 20) -> str:
    """``text`` cut to about ``limit`` characters, keeping its beginning and its end."""
    if len(text) <= limit:
        return text
    half = limit // 2
    return (f"{text[:half]}\n[... {len(text) - 2 * half} characters left out ...]\n"
            f"{text[-half:]}")


def progress_bar(quiet: bool) -> tuple[Callable[[str, int, int], None], Callable[[], None]]:
    """A progress callback and its closer.

    One tqdm bar per named run on the console's stderr; none when stderr is not a terminal.
    """
    from tqdm import tqdm

    bars: dict[str, tqdm] = {}
    quiet = quiet or not console_is_terminal()

    def update(name: str, k: int, n: int) -> None:
        if quiet:
            return
        bar = bars.get(name)
        if bar is None:
            for other in bars.values():
                other.close()
            bar = bars[name] = tqdm(total=n, desc=f"{name:>12}", unit="step", file=console(),
                                    leave=True, dynamic_ncols=True)
        bar.update(k - bar.n)

    def close() -> None:
        for bar in bars.values():
            bar.close()

    return update, close
