"""Sweeps: many closed loops over a grid or list of settings, on a pool or Dask, resumable.

The package's modules, lowest first: :mod:`~shipgrid.studies.sweep.paths` (dotted field
paths, a scenario with fields set by them), :mod:`~shipgrid.studies.sweep.spec` (the
description and its cells),
:mod:`~shipgrid.studies.sweep.cells` (running one cell, on the backends of
:mod:`shipgrid.studies.runner`: this process, a local pool, Dask),
:mod:`~shipgrid.studies.sweep.store` (the folder and ``results.csv``),
:mod:`~shipgrid.studies.sweep.figures` (heatmaps, Pareto plot) and
:mod:`~shipgrid.studies.sweep.run` (:func:`run_sweep`, resuming, signals).
"""

from .cells import CellOutcome, run_cell
from .paths import apply_assignments, get_field, parse_field, set_field, with_assignments
from .run import SweepInterrupted, SweepReport, run_sweep
from .spec import (
    Cell,
    CellRole,
    CellStatus,
    HeatmapSpec,
    ParetoSpec,
    Sweep,
    SweepMode,
    Vary,
    builtin_sweeps,
    load_sweep,
)
from .store import SweepFolder, results_rows, write_results

__all__ = [
    "Cell", "CellOutcome", "CellRole", "CellStatus", "HeatmapSpec", "ParetoSpec", "Sweep",
    "SweepFolder", "SweepInterrupted", "SweepMode", "SweepReport", "Vary", "apply_assignments",
    "builtin_sweeps", "get_field", "load_sweep", "parse_field",
    "results_rows", "run_cell", "run_sweep", "set_field", "with_assignments", "write_results",
]
