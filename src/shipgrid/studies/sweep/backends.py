"""Where a sweep's cells run: a local process pool or an existing Dask cluster.

Both behind one submit / collect / stop interface (:class:`Backend`).
"""

from __future__ import annotations

import importlib.metadata
import os
import signal
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import as_completed as _futures_completed
from concurrent.futures import wait as _futures_wait
from typing import Any, Protocol

from ...errors import ConfigError, ShipgridError
from .cells import CellOutcome, run_cell
from .spec import Cell

DASK_CONNECT_TIMEOUT_S = 20.0
"""How long to wait for the Dask scheduler to answer, and for its first worker."""


# ---- execution backends --------------------------------------------------------------------
class Backend(Protocol):
    """Where cells run: submit, collect as they finish, stop."""

    description: str

    def submit(self, base: dict[str, Any], cell: Cell, keep_run: bool) -> Any:
        """Start computing ``cell`` of the scenario ``base``; return its future."""
        ...

    def as_completed(self, futures: list[Any]) -> Iterator[Any]:
        """The futures, each as it finishes."""
        ...

    def stop(self, futures: list[Any]) -> None:
        """Drop the cells not yet finished."""
        ...

    def close(self) -> None:
        """Release the workers."""
        ...


PARENT_POLL_S = 2.0
"""How often a local pool worker checks that the sweep that started it is still alive."""


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent:  # the sweep was killed (SIGKILL): do not linger
            os._exit(1)


def _init_worker() -> None:
    """Pool-worker initializer.

    Ctrl-C is for the parent, which stops the sweep cleanly; a worker whose parent died exits
    by itself.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True,
                     name="shipgrid-parent-watch").start()


class LocalPool:
    """A pool of local worker processes (spawned, each reused for many cells)."""

    def __init__(self, workers: int) -> None:
        import multiprocessing

        self.description = f"{workers} local worker{'s' if workers != 1 else ''}"
        self._mp = multiprocessing
        self._others = set(multiprocessing.active_children())
        self._workers: set[Any] = set()
        self._pool = ProcessPoolExecutor(max_workers=workers,
                                         mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_init_worker)

    def submit(self, base: dict[str, Any], cell: Cell, keep_run: bool) -> Future[CellOutcome]:
        """Start :func:`run_cell` for ``cell`` on a pool process."""
        fut = self._pool.submit(run_cell, base, cell.assignments, keep_run)
        self._workers |= set(self._mp.active_children()) - self._others
        return fut

    def as_completed(self, futures: list[Any]) -> Iterator[Any]:
        """The futures, each as it finishes."""
        return _futures_completed(futures)

    def stop(self, futures: list[Any]) -> None:
        """Drop the pending cells and let the running ones finish (their results are kept).

        A second Ctrl-C abandons them.
        """
        # Cancel here, synchronously: a future that the pool's manager thread cancels later
        # is never marked notified, and concurrent.futures.wait() would wait for it forever.
        for f in futures:
            f.cancel()
        self._pool.shutdown(wait=False, cancel_futures=True)
        running = [f for f in futures if not f.done()]
        try:
            while running:
                _, pending = _futures_wait(running, timeout=1.0)
                running = list(pending)
                if running and not any(p.is_alive() for p in self._workers):
                    break  # no worker left to finish them: they are lost, not waited for
        except KeyboardInterrupt:
            for proc in self._workers:
                proc.terminate()

    def close(self) -> None:
        """Shut the pool down."""
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskCluster:
    """An existing Dask ``distributed`` cluster, reached through its scheduler."""

    def __init__(self, address: str) -> None:
        try:
            import distributed
        except ImportError:
            raise ShipgridError("--scheduler needs Dask: pip install 'shipgrid[dask]' "
                                "(dask[distributed])") from None
        self._distributed = distributed
        try:
            self._client = distributed.Client(address, timeout=DASK_CONNECT_TIMEOUT_S,
                                              set_as_default=False)
        except (OSError, TimeoutError, ValueError) as err:
            raise ConfigError(f"--scheduler {address!r}: cannot connect to a Dask scheduler "
                              f"there ({err}); expected the address of a running scheduler, "
                              f"e.g. tcp://HOST:8786") from None
        try:
            self._check_workers(address)
        except BaseException:
            self._client.close()
            raise
        n = len(self._client.scheduler_info().get("workers", {}))
        self.description = f"Dask cluster {address} ({n} worker{'s' if n != 1 else ''})"

    def _check_workers(self, address: str) -> None:
        try:
            self._client.wait_for_workers(1, timeout=DASK_CONNECT_TIMEOUT_S)
        except TimeoutError:
            raise ShipgridError(f"the Dask scheduler {address} has no workers") from None
        mine = importlib.metadata.version("shipgrid")
        theirs = self._client.run(importlib.metadata.version, "shipgrid", on_error="return")
        bad = {w: (v if isinstance(v, str) else "not installed") for w, v in theirs.items()
               if v != mine}
        if bad:
            raise ShipgridError(f"every Dask worker must run shipgrid {mine} (the same code "
                                f"gives the same results); these do not: {bad}")

    def submit(self, base: dict[str, Any], cell: Cell, keep_run: bool) -> Any:
        """Start :func:`run_cell` for ``cell`` on the cluster."""
        return self._client.submit(run_cell, base, cell.assignments, keep_run, pure=False,
                                   key=f"shipgrid-cell-{cell.key}-{os.urandom(4).hex()}")

    def as_completed(self, futures: list[Any]) -> Iterator[Any]:
        """The futures, each as it finishes."""
        return iter(self._distributed.as_completed(futures, loop=self._client.loop))

    def stop(self, futures: list[Any]) -> None:
        """Cancel the cells not yet finished."""
        self._client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        """Disconnect from the cluster."""
        self._client.close()
