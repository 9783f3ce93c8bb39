"""The one runner of independent jobs, for ``reproduce``, ``compare`` and sweeps.

A job is a picklable function and its arguments (a run of a scenario, a sweep's cell). The
jobs run here one after the other (:class:`Serial`), on a local process pool
(:class:`LocalPool`) or on an existing Dask cluster (:class:`DaskCluster`), all behind one
submit / collect / stop interface (:class:`Backend`); :func:`run_jobs` hands each result to
the caller as soon as it is there, so that the caller keeps it at once (a resumed study
computes only what is missing), and stops cleanly on Ctrl-C or SIGTERM: the pending jobs are
dropped, the running ones finish and are handed over, then the interruption is raised.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import pickle
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, CancelledError, Future, ProcessPoolExecutor
from concurrent.futures import as_completed as _futures_completed
from concurrent.futures import wait as _futures_wait
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from types import FrameType
from typing import Any, Protocol

from ..config_check import number
from ..console import capture_native_output, emit_native
from ..errors import ConfigError, ShipgridError
from ..output import atomic_write_bytes
from ..record import Run
from ..scenario import Scenario
from ..simulate import stop_or_interrupt
from ..version import __version__
from .run import run_scenario

DASK_CONNECT_TIMEOUT_S = 20.0
"""How long to wait for the Dask scheduler to answer, and for its first worker."""


# ---- execution backends --------------------------------------------------------------------
class Backend(Protocol):
    """Where jobs run: submit, collect as they finish, stop."""

    description: str

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Start ``fn(*args)``; return its future."""
        ...

    def as_completed(self, futures: list[Any]) -> Iterator[Any]:
        """The futures, each as it finishes."""
        ...

    def stop(self, futures: list[Any], done: Callable[[Any], None]) -> None:
        """Drop the jobs not yet started; let the running ones finish, ``done(f)`` on each.

        A KeyboardInterrupt meanwhile abandons them.
        """
        ...

    def close(self) -> None:
        """Release the workers."""
        ...


PARENT_POLL_S = 2.0
"""How often a local pool worker checks that the process that started it is still alive."""


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent:  # the parent was killed (SIGKILL): do not linger
            os._exit(1)


def _init_worker() -> None:
    """Pool-worker initializer.

    Ctrl-C is for the parent, which stops the jobs cleanly; a worker whose parent died exits
    by itself.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True,
                     name="shipgrid-parent-watch").start()


class LocalPool:
    """A pool of local worker processes (spawned, each reused for many jobs).

    It hands the process pool no more jobs than it has workers: the others wait here, where
    they can still be cancelled (a job in the pool's own queue cannot), so that a stop lets
    only the running jobs finish.
    """

    def __init__(self, workers: int) -> None:
        import multiprocessing

        self.description = f"{workers} local worker{'s' if workers != 1 else ''}"
        self._mp = multiprocessing
        self._others = set(multiprocessing.active_children())
        self._workers: set[Any] = set()
        self._size = workers
        self._waiting: deque[tuple[Future[Any], Callable[..., Any], tuple[Any, ...]]] = deque()
        self._running = 0
        self._stopping = False
        self._lock = threading.Lock()
        self._pool = ProcessPoolExecutor(max_workers=workers,
                                         mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_init_worker)

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        """Queue ``fn(*args)`` for a pool process; its future."""
        fut: Future[Any] = Future()
        with self._lock:
            self._waiting.append((fut, fn, args))
        self._start_waiting()
        return fut

    def _start_waiting(self) -> None:
        """Hand the pool waiting jobs while a worker is free (not once stopping)."""
        with self._lock:
            while self._waiting and self._running < self._size and not self._stopping:
                fut, fn, args = self._waiting.popleft()
                if not fut.set_running_or_notify_cancel():
                    continue  # cancelled while it waited
                self._running += 1
                inner = self._pool.submit(fn, *args)
                inner.add_done_callback(partial(self._finished, fut))
                self._workers |= set(self._mp.active_children()) - self._others

    def _finished(self, fut: Future[Any], inner: Future[Any]) -> None:
        """A pool job ended: its outcome to ``fut``, and the next waiting job to the pool."""
        with self._lock:
            self._running -= 1
        err = inner.exception() if not inner.cancelled() else CancelledError()
        if err is None:
            fut.set_result(inner.result())
        else:
            fut.set_exception(err)
        self._start_waiting()

    def as_completed(self, futures: list[Any]) -> Iterator[Any]:
        """The futures, each as it finishes."""
        return _futures_completed(futures)

    def stop(self, futures: list[Any], done: Callable[[Any], None]) -> None:
        """Drop the waiting jobs; let the running ones finish, ``done(f)`` on each at once.

        A second Ctrl-C abandons them (the workers are terminated).
        """
        with self._lock:
            self._stopping = True
        for f in futures:
            f.cancel()  # a waiting job's future: the running ones cannot be
        self._pool.shutdown(wait=False, cancel_futures=True)
        running = [f for f in futures if not f.done()]
        try:
            while running:
                finished, pending = _futures_wait(running, timeout=1.0,
                                                  return_when=FIRST_COMPLETED)
                for f in finished:
                    done(f)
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

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Start ``fn(*args)`` on the cluster."""
        return self._client.submit(fn, *args, pure=False,
                                   key=f"shipgrid-job-{os.urandom(8).hex()}")

    def as_completed(self, futures: list[Any]) -> Iterator[Any]:
        """The futures, each as it finishes."""
        return iter(self._distributed.as_completed(futures, loop=self._client.loop))

    def stop(self, futures: list[Any], done: Callable[[Any], None]) -> None:
        """Cancel the jobs not yet finished (the cluster drops them at once)."""
        self._client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        """Disconnect from the cluster."""
        self._client.close()


class Serial:
    """The jobs run here, one after the other, at submission (no pickling, no processes)."""

    description = "this process"

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        """Run ``fn(*args)`` now; return its completed future (its error included)."""
        fut: Future[Any] = Future()
        try:
            fut.set_result(fn(*args))
        except KeyboardInterrupt:
            raise
        except BaseException as err:  # noqa: BLE001  (handed over with the future)
            fut.set_exception(err)
        return fut

    def as_completed(self, futures: list[Any]) -> Iterator[Any]:
        """The futures, all finished already."""
        return iter(futures)

    def stop(self, futures: list[Any], done: Callable[[Any], None]) -> None:
        """Nothing is pending: every job ran at its submission."""

    def close(self) -> None:
        """Nothing to release."""


def check_backend(workers: int | None, scheduler: str | None) -> int:
    """The number of local workers asked for (default one per CPU), the arguments checked.

    Raises
    ------
    ConfigError
        ``workers`` and ``scheduler`` both given, a scheduler that is not an address, or a
        worker count that is not a positive whole number.
    """
    if scheduler is not None and workers is not None:
        raise ConfigError("--workers sets the size of the local pool; with --scheduler the "
                          "cluster's own workers run the jobs")
    if scheduler is not None and (not isinstance(scheduler, str) or "://" not in scheduler):
        raise ConfigError(f"--scheduler must be a Dask scheduler address such as "
                          f"tcp://HOST:8786, got {scheduler!r}")
    return int(number(workers if workers is not None else (os.cpu_count() or 1), "--workers",
                      minimum=1, integer=True))


def make_backend(workers: int | None, scheduler: str | None, n_jobs: int) -> Backend:
    """The backend for ``n_jobs`` jobs (arguments as :func:`check_backend`).

    A Dask cluster at ``scheduler``; else a local pool of ``workers`` processes (default one
    per CPU, at most ``n_jobs``), or :class:`Serial` for one worker or one job.
    """
    n = min(check_backend(workers, scheduler), max(n_jobs, 1))
    if scheduler is not None:
        return DaskCluster(scheduler)
    return Serial() if n == 1 else LocalPool(n)


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM stops like Ctrl-C (main thread only).

    A simulation running in this process stops too (:func:`shipgrid.simulate.stop_or_interrupt`).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        stop_or_interrupt()

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_jobs(jobs: Mapping[str, tuple[Callable[..., Any], tuple[Any, ...]]], backend: Backend,
             finished: Callable[[str, Any], None],
             lost: Callable[[str, BaseException], None] | None = None,
             interrupted: Callable[[], None] | None = None) -> None:
    """Run ``jobs`` (name → (function, arguments)) on ``backend``.

    Parameters
    ----------
    jobs
        The jobs, submitted in this order.
    backend
        Where they run (:func:`make_backend`); closed at the end.
    finished
        Called with (name, result) as each job finishes, in the order they finish.
    lost
        Called with (name, error) for a job that raised (for a pool, also a worker that
        died); without it the error is raised.
    interrupted
        Called on Ctrl-C or SIGTERM, before the running jobs are let finish and handed to
        ``finished`` one by one as they do (the pending ones are dropped); the
        KeyboardInterrupt is raised after that.
    """
    futures: list[Any] = []
    name_of: dict[int, str] = {}
    seen: set[int] = set()

    def hand_over(fut: Any) -> None:
        seen.add(id(fut))
        name = name_of[id(fut)]
        try:
            result = fut.result()
        except Exception as err:  # noqa: BLE001  (the caller decides)
            if lost is None:
                raise
            lost(name, err)
            return
        finished(name, result)

    try:
        with sigterm_as_interrupt():
            try:
                for name, (fn, args) in jobs.items():
                    fut = backend.submit(fn, *args)
                    futures.append(fut)
                    name_of[id(fut)] = name
                    if isinstance(backend, Serial):
                        hand_over(fut)  # at once: a later interruption keeps it
                for fut in backend.as_completed(futures):
                    if id(fut) not in seen:
                        hand_over(fut)
            except KeyboardInterrupt:
                if interrupted is not None:
                    interrupted()

                def keep(fut: Any) -> None:
                    if id(fut) not in seen and not fut.cancelled():
                        hand_over(fut)

                backend.stop(futures, keep)  # each running job handed over as it finishes
                for fut in futures:
                    if fut.done():
                        keep(fut)
                raise
    finally:
        backend.close()


def _run_job(scenario: Scenario, solver_options: dict[str, Any] | None = None,
             progress: Callable[[int, int], None] | None = None) -> tuple[Run, str]:
    """One run, with what the solver libraries printed meanwhile.

    The text is handed to the caller, whose capture, if any, takes it (see
    :mod:`shipgrid.console`): a pool worker's output reaches the parent's log.
    """
    with capture_native_output() as native:
        run = run_scenario(scenario, progress=progress, solver_options=solver_options)
    return run, native.text


def run_many(jobs: Mapping[str, Scenario], *, workers: int | None = None,
             scheduler: str | None = None,
             progress: Callable[[str, int, int], None] | None = None,
             store: Path | None = None,
             solver_options: dict[str, Any] | None = None) -> dict[str, Run]:
    """Run independent scenarios (:func:`~shipgrid.studies.run.run_scenario`) by name.

    On the backend of :func:`make_backend`: here one after the other, with per-step
    progress; on a local pool or a Dask cluster, each run reporting once, when it finishes.

    With a ``store`` folder every finished run is kept there at once (:func:`_stored`), and
    a job whose run is already there is not run again: an interrupted study, started again,
    resumes. A run stopped by an interruption is not kept, and the interruption is raised
    (KeyboardInterrupt) instead of being returned as a result.
    """
    runs: dict[str, Run] = {}
    for name, sc in jobs.items():
        kept = None if store is None else _load(_stored(store, name, sc))
        if kept is not None:
            runs[name] = kept
            if progress is not None:
                progress(name, kept.result.n_steps, kept.result.n_steps)
    todo = {name: sc for name, sc in jobs.items() if name not in runs}
    if todo:
        backend = make_backend(workers, scheduler, len(todo))
        here = isinstance(backend, Serial)

        def finished(name: str, out: tuple[Run, str]) -> None:
            run, native = out
            emit_native(native)
            if run.result.message.startswith("interrupted"):
                raise KeyboardInterrupt(f"{name}: {run.result.message}")
            runs[name] = run
            if store is not None:
                atomic_write_bytes(_stored(store, name, jobs[name]), pickle.dumps(run))
            if progress is not None and not here:
                progress(name, run.result.n_steps, run.result.n_steps)

        work = {name: (_run_job, (sc, solver_options,
                                  partial(progress, name) if here and progress else None))
                for name, sc in todo.items()}
        run_jobs(work, backend, finished)
    return {name: runs[name] for name in jobs}


STORE_DIR = ".runs"
"""Where a study keeps its finished runs while it works (removed when it is done)."""


def _stored(store: Path, name: str, scenario: Scenario) -> Path:
    """The file of a job's finished run.

    Named by the job and a digest of its complete scenario and of the package version, so
    that a changed job is run again.
    """
    digest = hashlib.sha256(f"{__version__}\n{scenario.to_toml()}".encode()).hexdigest()[:16]
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
    return store / f"{safe}-{digest}.pickle"


def _load(path: Path) -> Run | None:
    """A run kept by :func:`run_many`, or None if there is none or it cannot be read back.

    The file is one this package wrote into its own output folder.
    """
    try:
        with path.open("rb") as fh:
            run = pickle.load(fh)  # noqa: S301 - a file this package wrote itself
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
        return None
    return run if isinstance(run, Run) else None
