"""Parameter sweeps: many closed loops of one base scenario, run in parallel, resumable.

A sweep is a pure description (:class:`Sweep`, read from TOML): a base scenario, the fields
to vary and how to combine them (a cartesian ``grid`` or a zipped ``list``), an optional
reference cell (e.g. CS-I, for the cost saving of every cell against it) and the figures to
draw. :func:`run_sweep` runs it into a folder::

    DIR/sweep.json          the definition used (a folder made by another one is refused)
    DIR/cells/<key>.json    one file per finished cell, written atomically at once
    DIR/runs/<key>/         the cell's run folder (docs/outputs.md), with ``keep_runs``
    DIR/results.csv         one row per cell: the varied fields, then every metric
    DIR/figures/            heatmaps and the Pareto plot the sweep asks for

Every cell is computed by the same pure function, :func:`run_cell`, on a local process pool
or on an existing Dask ``distributed`` cluster; both give the same results (only the wall
times of the solver, ``solve_time_ms.*``, differ from run to run). Running a sweep again into
the same folder resumes it: only the cells without a file are computed.

Fields are addressed by dotted paths into the scenario's TOML form
(:meth:`~shipgrid.scenario.Scenario.to_dict`), e.g. ``controller``, ``nmpc.Q``,
``profile.ppl[0].value``, ``grid.units[3].psi``. Every cell is built through
:meth:`Scenario.from_dict`, so it is validated exactly like a user's scenario file.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from operator import methodcaller
from pathlib import Path
from typing import Any

from ...console import (
    LOG_NAME,
    append_log,
    console,
    console_is_terminal,
)
from ...errors import ConfigError
from ...output import atomic_write, write_json
from ..runner import check_backend, make_backend, run_jobs
from .cells import CellOutcome, run_cell
from .spec import (
    Cell,
    CellStatus,
    Sweep,
)
from .store import SweepFolder, cell_record, results_rows, write_results

RESULTS_EVERY_S = 2.0
"""While a sweep runs, ``results.csv`` is rewritten at most this often (the cell files are
the durable record; the table is rewritten from them at the end, and on an interruption)."""


# ---- running a sweep -----------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class SweepReport:
    """What a call of :func:`run_sweep` did.

    Attributes
    ----------
    out
        The results folder.
    total
        Cells in the sweep (the reference included).
    skipped
        Cells already on disk, not computed again.
    computed
        Cells computed by this call.
    failed
        Keys of the cells recorded with status error (this call's and earlier ones).
    lost
        (key, reason) of cells whose worker was lost: not recorded, computed on the next run.
    elapsed_s
        Wall time of the call (s).
    executor
        Where the cells ran.
    """

    out: Path
    total: int
    skipped: int
    computed: int
    failed: tuple[str, ...] = ()
    lost: tuple[tuple[str, str], ...] = ()
    elapsed_s: float = 0.0
    executor: str = ""

    @property
    def done(self) -> int:
        """Cells recorded on disk."""
        return self.skipped + self.computed

    @property
    def all_ok(self) -> bool:
        """Every cell recorded, none with an error."""
        return self.done == self.total and not self.failed and not self.lost

    def _repr_html_(self) -> str:
        """The sweep in a notebook: its figures and its results table, from its folder."""
        from ...markup import esc
        from ...report.html import figures_html
        from ...report.pages import sweep_table_html

        figs = sorted(p for p in (self.out / "figures").glob("*") if p.suffix in (".png", ".svg"))
        table = (sweep_table_html(self.out / "results.csv")[0]
                 if (self.out / "results.csv").is_file() else "")
        return f"<p>{esc(self.summary())}</p>" + figures_html(figs) + table

    def summary(self) -> str:
        """A few lines for the terminal."""
        how = (f"{self.computed} computed on {self.executor} in {self.elapsed_s:.1f} s, "
               f"{self.skipped} already done" if self.computed or self.lost
               else "all already done, nothing computed")
        lines = [f"{self.done}/{self.total} cells in {self.out}/ ({how}); results.csv, "
                 f"figures/"]
        if self.failed:
            lines.append(f"{len(self.failed)} cell(s) failed (status error in results.csv, "
                         f"details in cells/<key>.json): {', '.join(self.failed[:8])}"
                         + (" ..." if len(self.failed) > 8 else "")
                         + "; rerun with --retry-failed to compute them again")
        if self.lost:
            lines.append(f"{len(self.lost)} cell(s) not computed (worker lost: "
                         f"{self.lost[0][1]}); run the same command again to compute them")
        return "\n".join(lines)


class SweepInterrupted(KeyboardInterrupt):
    """The sweep was interrupted (Ctrl-C, SIGTERM); every finished cell is on disk."""

    def __init__(self, report: SweepReport) -> None:
        super().__init__(f"sweep interrupted: {report.done} of {report.total} cells done and "
                         f"saved in {report.out}/; run the same command again to resume")
        self.report = report


def _to_compute(folder: SweepFolder, cells: Sequence[Cell], keep_runs: bool,
                retry_failed: bool) -> tuple[dict[str, dict[str, Any]], list[Cell]]:
    """(records already on disk to keep, cells to compute)."""
    records: dict[str, dict[str, Any]] = {}
    todo = []
    for c in cells:
        rec = folder.read_cell(c.key)
        missing_run = keep_runs and not (folder.run_dir(c.key) / "summary.json").exists()
        if rec is None or (retry_failed and rec["status"] == CellStatus.ERROR.value) or (
                missing_run and rec["status"] == CellStatus.OK.value):
            todo.append(c)
        else:
            records[c.key] = rec
    return records, todo


def _save(folder: SweepFolder, cell: Cell, outcome: CellOutcome) -> dict[str, Any]:
    """Write a finished cell (run folder first, then its JSON).

    Return its record as read back from disk.
    """
    if outcome.files:
        run_dir = folder.run_dir(cell.key)
        names = sorted(outcome.files, key=lambda n: n == "summary.json")
        for name in names:
            text = outcome.files[name]
            atomic_write(run_dir / name, methodcaller("write", text))
    if outcome.solver_log:
        append_log(folder.root / LOG_NAME, outcome.solver_log,
                   f"cell {cell.key} on {outcome.worker}")
    path = folder.cell_file(cell.key)
    write_json(path, cell_record(cell, outcome))
    return json.loads(path.read_text(encoding="utf-8"))


def _order(cells: Sequence[Cell]) -> list[Cell]:
    """Submission order: by key, i.e. a fixed shuffle.

    So that slow and fast cells mix and the progress bar's ETA is fair from the start.
    """
    return sorted(cells, key=lambda c: c.key)


def run_sweep(sweep: Sweep, out: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, keep_runs: bool = False,
              retry_failed: bool = False, figures: bool = True, fmt: str = "png",
              progress: bool = False, log: Callable[[str], None] | None = None,
              on_cell: Callable[[dict[str, Any]], None] | None = None) -> SweepReport:
    """Run every missing cell of ``sweep`` into ``out`` and write its results.

    Parameters
    ----------
    sweep
        What to run.
    out
        Results folder; a folder of the same sweep is resumed, one of another is refused.
    workers
        Local worker processes (default ``os.cpu_count()``); not with ``scheduler``.
    scheduler
        Address of an existing Dask scheduler (``tcp://HOST:PORT``) to run the cells on.
    keep_runs
        Also write every cell's run folder into ``out/runs/<key>/``.
    retry_failed
        Compute again the cells recorded with status error (by default they are kept).
    figures
        Draw the sweep's figures into ``out/figures/``.
    fmt
        Figure format (png, svg, pdf).
    progress
        Show a progress bar with an ETA on stderr.
    log
        Called with one-line messages (what is run where).
    on_cell
        Called with each cell's record as soon as it is on disk.

    Returns
    -------
    SweepReport
        Counts of skipped, computed, failed and lost cells.

    Raises
    ------
    ConfigError
        Bad arguments, a cell that is not a valid scenario, or a folder of another sweep.
    SweepInterrupted
        On Ctrl-C or SIGTERM, after the finished cells are saved.
    """
    tic = time.perf_counter()
    check_backend(workers, scheduler)
    if fmt not in ("png", "svg", "pdf"):
        raise ConfigError(f"figure format must be png, svg or pdf, got {fmt!r}")
    say = log or (lambda _m: None)
    cells = sweep.validate_cells()
    folder = SweepFolder(Path(out))
    folder.claim(sweep)
    records, todo = _to_compute(folder, cells, keep_runs, retry_failed)
    backend = make_backend(workers, scheduler, len(todo)) if todo else None
    failed: set[str] = set()
    lost: list[tuple[str, str]] = []
    computed = 0
    executor = backend.description if backend is not None else ""

    def report() -> SweepReport:
        fails = {k for k, r in records.items() if r["status"] == CellStatus.ERROR.value}
        return SweepReport(out=folder.root, total=len(cells), skipped=len(cells) - len(todo),
                           computed=computed, failed=tuple(sorted(fails | failed)),
                           lost=tuple(lost), elapsed_s=time.perf_counter() - tic,
                           executor=executor)

    write_results(folder.results, sweep, results_rows(sweep, records))
    if backend is not None:
        say(f"{sweep.name}: {len(cells)} cells, {len(cells) - len(todo)} already done, "
            f"computing {len(todo)} on {executor}")
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=sweep.name, unit="cell", file=console(),
                   disable=not progress or not console_is_terminal(), dynamic_ncols=True)
        base = sweep.base.to_dict()
        by_key = {c.key: c for c in todo}
        last_table = time.perf_counter()

        def finish(key: str, outcome: CellOutcome) -> None:
            nonlocal computed, last_table
            rec = _save(folder, by_key[key], outcome)
            records[key] = rec
            computed += 1
            if rec["status"] == CellStatus.ERROR.value:
                failed.add(key)
            if time.perf_counter() - last_table >= RESULTS_EVERY_S:
                write_results(folder.results, sweep, results_rows(sweep, records))
                last_table = time.perf_counter()
            bar.update(1)
            bar.set_postfix(failed=len(failed), refresh=False)
            if on_cell is not None:
                on_cell(rec)

        def interrupted() -> None:
            bar.close()
            say(f"{sweep.name}: interrupted; letting the running cells finish and saving "
                f"them (Ctrl-C again to abandon them) ...")

        envelope = None if sweep.envelope is None else sweep.envelope.to_dict()
        jobs = {c.key: (run_cell, (base, c.assignments, keep_runs, envelope))
                for c in _order(todo)}
        try:
            run_jobs(jobs, backend, finish,  # a lost worker, not the cell's own error:
                     lost=lambda key, err: lost.append((key, f"{type(err).__name__}: {err}")),
                     interrupted=interrupted)
        except KeyboardInterrupt:
            write_results(folder.results, sweep, results_rows(sweep, records))
            raise SweepInterrupted(report()) from None
        finally:
            bar.close()
    rows = results_rows(sweep, records)
    write_results(folder.results, sweep, rows)
    if figures:
        from .figures import sweep_figures

        figs = sweep_figures(sweep, rows)
        if figs:
            folder.figures.mkdir(parents=True, exist_ok=True)
        for stem, fig in figs.items():
            fig.savefig(folder.figures / f"{stem}.{fmt}", dpi=130)
    return report()
