"""One cell of a sweep: the pure function :func:`run_cell` and what it returns.

It builds the cell's scenario and runs it, on a local process or a Dask worker alike.
"""

from __future__ import annotations

import os
import socket
import tempfile
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ...compliance import ToleranceEnvelope, excursion_record, judge
from ...console import (
    LOG_NAME,
    capture_native_output,
    clipped,
)
from ...errors import ShipgridError
from ...scenario import Scenario, event_times
from .paths import apply_assignments
from .spec import CellStatus


# ---- one cell ------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class CellOutcome:
    """What :func:`run_cell` returns (picklable, so it travels back from any worker).

    Attributes
    ----------
    status
        OK, or ERROR if the run raised or did not complete.
    error
        The error text (``Type: message``), or the simulator's message for an incomplete run.
    metrics
        Every metric of docs/model.md §10 (None if the run raised).
    complete, message
        The simulation's own completion flag and message.
    traceback
        The traceback of an unexpected exception (not a ShipgridError), for bug reports.
    elapsed_s
        Wall time of the cell on its worker (s).
    worker
        ``host:pid`` of the process that ran it.
    files
        The run folder's files (name → text) when asked for, else None.
    compliance
        The verdict of the sweep's tolerance envelope on the run, if it has one.
    solver_log
        What the solver libraries printed while the cell ran (see
        :func:`shipgrid.console.capture_native_output`); appended to the sweep's
        ``solver.log``, not kept in the cell's record.
    """

    status: CellStatus
    error: str | None = None
    metrics: Mapping[str, Any] | None = None
    complete: bool = False
    message: str = ""
    traceback: str | None = None
    elapsed_s: float = 0.0
    worker: str = ""
    files: dict[str, str] | None = None
    solver_log: str = ""
    run_status: str = ""
    status_reasons: tuple[str, ...] = ()
    compliance: str | None = None


class CellInterrupted(KeyboardInterrupt):
    """A cell's simulation was interrupted (a signal reached its worker); not a result.

    A KeyboardInterrupt, so that the runner stops the sweep as on Ctrl-C, whether the cell
    ran here or on a pool worker (whose future hands it back).
    """


def _run_files(run: Any) -> dict[str, str]:
    """The files of a run folder, written to a temporary folder and read back as text."""
    with tempfile.TemporaryDirectory(prefix="shipgrid-cell-") as tmp:
        run.write(tmp)
        return {p.name: p.read_text(encoding="utf-8") for p in sorted(Path(tmp).iterdir())
                if p.is_file()}


def run_cell(base: Mapping[str, Any], assignments: Sequence[tuple[str, Any]],
             keep_run: bool = False, envelope: Mapping[str, Any] | None = None) -> CellOutcome:
    """Run one cell: ``base`` with ``assignments`` set, through :func:`run_scenario`.

    A pure function of its arguments (the metrics are deterministic; only solver wall times
    vary), so it gives the same result on a local process or on a Dask worker. Errors of the
    cell (a bad value, a voltage collapse, a solver failure) are returned, not raised.

    Parameters
    ----------
    base
        The base scenario in TOML form.
    assignments
        (field path, value) pairs to set on it.
    keep_run
        Also return the run folder's files (``summary.json``, ``timeseries.csv``...).
    envelope
        A tolerance envelope's TOML table: the run is judged by it, and recorded with the
        envelope's bands (:func:`~shipgrid.compliance.judge`).
    """
    with capture_native_output() as native:  # never on the worker's console
        outcome = _run_cell(base, assignments, keep_run, envelope)
    if not native.text:
        return outcome
    text = clipped(native.text)
    files = None if outcome.files is None else {**outcome.files, LOG_NAME: text}
    return replace(outcome, solver_log=text, files=files)


def _run_cell(base: Mapping[str, Any], assignments: Sequence[tuple[str, Any]],
              keep_run: bool, envelope: Mapping[str, Any] | None) -> CellOutcome:
    from ..run import run_scenario

    tic = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    judged = None if envelope is None else ToleranceEnvelope.from_dict(envelope, "envelope")
    try:
        scenario = Scenario.from_dict(apply_assignments(base, assignments))
        run = run_scenario(scenario, bands=sorted(judged.bands) if judged else ())
        files = _run_files(run) if keep_run else None
    except Exception as err:  # noqa: BLE001  (every failure of a cell is its result)
        tb = None if isinstance(err, ShipgridError) else traceback.format_exc()
        return CellOutcome(status=CellStatus.ERROR, error=f"{type(err).__name__}: {err}",
                           traceback=tb, elapsed_s=time.perf_counter() - tic, worker=worker)
    res = run.result
    if not res.complete and res.message.startswith("interrupted"):
        raise CellInterrupted(res.message)
    return CellOutcome(
        status=CellStatus.OK if res.complete else CellStatus.ERROR,
        error=None if res.complete else res.message, metrics=run.metrics,
        complete=res.complete, message=res.message, elapsed_s=time.perf_counter() - tic,
        worker=worker, files=files, run_status=run.status.value,
        status_reasons=tuple(run.status_reasons),
        compliance=None if judged is None else judge(
            excursion_record(res, event_times(scenario)), judged)["verdict"])
