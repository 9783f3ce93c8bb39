"""Result files of docs/outputs.md, written atomically (temporary file, then rename)."""

from __future__ import annotations

import csv
import glob
import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from .compliance import RECORD_FILE, excursion_record
from .estimation.base import EstimatorRecord
from .results import SimulationResult

if TYPE_CHECKING:
    import pandas as pd


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _umask()


def atomic_write(path: Path, write: Callable[[IO[str]], object]) -> None:
    """Write a text file through ``write(fh)`` atomically.

    The text goes into a temporary file beside ``path``, which is then renamed over ``path``:
    readers see the old file or the new one, never half of one.
    """
    _atomic(path, write, binary=False)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically, as :func:`atomic_write` does text."""
    _atomic(path, lambda fh: fh.write(data), binary=True)


def _atomic(path: Path, write: Callable[[Any], object], *, binary: bool) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes it 0600; results are meant to be shared
    try:
        with (os.fdopen(fd, "wb") if binary
              else os.fdopen(fd, "w", encoding="utf-8", newline="")) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _json_safe(obj: Any) -> Any:
    """Replace NaN/inf (not JSON) by None, recursively."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Mapping):  # a dict, or a run's Metrics
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    return obj


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Atomically write ``data`` as indented JSON (NaN written as null)."""
    atomic_write(path, lambda fh: json.dump(_json_safe(data), fh, indent=2))


def write_timeseries(path: Path, result: SimulationResult) -> None:
    """Write ``timeseries.csv``: one row per sample, columns of docs/outputs.md §3.

    dV is empty on the last row.
    """
    write_columns(path, result.columns())


_FLOAT_FORMAT = "%.10g"
"""How a number is written in a CSV of signals: 10 significant digits."""


def write_frame(path: Path, df: pd.DataFrame) -> None:
    """Write a table of signals as CSV atomically (10 significant digits, NaN empty)."""
    atomic_write(path, lambda fh: df.to_csv(fh, index=False, float_format=_FLOAT_FORMAT,
                                            na_rep=""))


def write_columns(path: Path, columns: Mapping[str, Any]) -> None:
    """Write equally long columns of numbers as CSV atomically, as :func:`write_frame` does.

    The same bytes as the columns' DataFrame through :func:`write_frame` (10 significant
    digits, NaN empty, the header quoted where a name needs it, the platform's line end),
    without pandas, whose import and per-value formatting cost more than the file.
    """
    names = list(columns)
    table = np.column_stack([np.asarray(columns[n], dtype=float) for n in names]) if names \
        else np.zeros((0, 0))
    # the float_format of write_frame, applied by pandas as `float_format % value`
    row = ",".join([_FLOAT_FORMAT] * len(names))

    def write(fh: IO[str]) -> None:
        csv.writer(fh, lineterminator=os.linesep).writerow(names)
        lines = []
        for values in table.tolist():
            if any(v != v for v in values):  # a NaN is written as an empty field
                lines.append(",".join("" if v != v else _FLOAT_FORMAT % v for v in values))
            else:
                lines.append(row % tuple(values))
        if lines:
            fh.write(os.linesep.join(lines) + os.linesep)

    atomic_write(path, write)


def _ms(seconds: float) -> str:
    """Seconds as milliseconds (6 significant digits), empty for NaN."""
    return f"{seconds * 1e3:.6g}" if math.isfinite(seconds) else ""


def write_solver_steps(path: Path, result: SimulationResult,
                       estimator_times: Sequence[float] = ()) -> None:
    """``solver.csv``: one row per control step with its solver statistics.

    ``estimator_times``: the estimator's wall time of every step (s), its column
    ``estimator_ms``; empty where there is none (no estimator).
    """
    def write(fh: IO[str]) -> None:
        w = csv.writer(fh)
        w.writerow(["t", "status", "solver_status", "iterations", "solve_time_ms", "objective",
                    "slack", "limit_slack", "prepare_ms", "feedback_ms", "estimator_ms"])
        for k, (t, s) in enumerate(zip(result.t, result.stats, strict=False)):
            w.writerow([f"{t:.10g}", s.status.value, s.solver_status, s.iterations,
                        f"{s.solve_time * 1e3:.6g}", f"{s.objective:.10g}", f"{s.slack:.6g}",
                        f"{s.limit_slack:.6g}", _ms(s.prepare_time), _ms(s.feedback_time),
                        _ms(estimator_times[k]) if k < len(estimator_times) else ""])
    atomic_write(path, write)


RUN_FILES = ("timeseries.csv", "dense.csv", "solver.csv", "estimation.csv", "excursions.json",
             "summary.json", "compliance.json")
"""The data files of a run folder (:func:`write_run`)."""


def write_run(out: Path, result: SimulationResult,
              summary: Callable[[float], dict[str, Any]], *, dense: bool = True,
              events: Sequence[float] = (), estimates: EstimatorRecord | None = None) -> None:
    """Write a run folder into ``out``.

    ``timeseries.csv``, ``dense.csv`` (with dense output, unless ``dense`` is False: the same
    columns at its step), ``solver.csv`` (controllers with a solver; with ``estimates``,
    the estimator's time per step too), ``estimation.csv`` (with ``estimates``, what the
    estimator of the run recorded: its estimates beside the plant's truth,
    :meth:`~shipgrid.estimation.base.EstimatorRecord.columns`), ``excursions.json``
    (with excursions recorded: what ``shipgrid check`` judges) and then ``summary.json``:
    ``summary(s)``, told the seconds the other files took. A file of :data:`RUN_FILES` that
    this run does not write, left in ``out`` by an earlier run, is removed (so is a
    temporary file an interrupted write left), so that the folder holds one run. ``events``
    are the run's load events, which ``excursions.json`` keeps for recovery limits.
    """
    tic = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    write_timeseries(out / "timeseries.csv", result)
    written = {"timeseries.csv", "summary.json"}
    if dense and result.dense is not None:
        write_columns(out / "dense.csv", result.dense_columns())
        written.add("dense.csv")
    if result.stats:
        write_solver_steps(out / "solver.csv", result,
                           () if estimates is None else estimates.times.tolist())
        written.add("solver.csv")
    if estimates is not None:
        write_columns(out / "estimation.csv", estimates.columns(result))
        written.add("estimation.csv")
    if result.excursions:
        write_json(out / RECORD_FILE, excursion_record(result, events))
        written.add(RECORD_FILE)
    remove_stale(out, [n for n in RUN_FILES if n not in written], RUN_FILES)
    write_json(out / "summary.json", summary(time.perf_counter() - tic))


def remove_stale(out: Path, files: Sequence[str], written: Sequence[str] = ()) -> None:
    """Remove ``files`` from ``out``, and the temporary files of interrupted writes.

    Those an interrupted :func:`atomic_write` of any of ``files`` or ``written`` left there.
    """
    for name in files:
        (out / name).unlink(missing_ok=True)
    for name in {*files, *written}:
        for tmp in out.glob(f".{glob.escape(name)}.*.tmp"):
            tmp.unlink(missing_ok=True)
