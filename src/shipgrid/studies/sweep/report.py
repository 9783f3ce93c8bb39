"""The report page of a sweep folder."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ...report.pages import write_sweep_report
from .figures import sweep_figures
from .store import SweepFolder, results_rows


def write_sweep_folder_report(out: str | Path, sweep: Any = None, *, fmt: str = "png"
                              ) -> Path:
    """Write ``out/report.html`` for the sweep folder ``out``.

    The page is :func:`shipgrid.report.pages.write_sweep_report`'s. The figures are
    ``out/figures/*.{fmt}`` as written by :func:`shipgrid.studies.sweep.run_sweep`;
    PDF figures cannot be shown in a page, so with ``fmt="pdf"`` and the ``sweep`` given they
    are drawn again from the cells' records and embedded as PNG.

    Parameters
    ----------
    out
        The sweep's results folder (holds ``results.csv``).
    sweep
        The :class:`shipgrid.studies.sweep.Sweep` (its name, description and, for PDF, its figures).
    fmt
        The format of the figure files.

    Returns
    -------
    pathlib.Path
        ``out/report.html``.
    """
    root = Path(out)
    figures: Mapping[str, Any] | Sequence[Path]
    if fmt == "pdf" and sweep is not None:
        folder = SweepFolder(root)
        records = {c.key: rec for c in sweep.cells()
                   if (rec := folder.read_cell(c.key)) is not None}
        figures = sweep_figures(sweep, results_rows(sweep, records))
    else:
        figures = sorted((root / "figures").glob(f"*.{fmt}"))
    return write_sweep_report(root / "results.csv", figures, root / "report.html",
                              title=getattr(sweep, "name", None),
                              description=getattr(sweep, "description", "") or "")
