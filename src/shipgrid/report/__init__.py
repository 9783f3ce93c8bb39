"""The self-contained HTML reports of a run, a reproduction and a sweep.

:mod:`~shipgrid.report.html` holds the building blocks (escaped tables, embedded figures,
the page shell), :mod:`~shipgrid.report.pages` the pages (run, reproduction, comparison,
sweep), :mod:`~shipgrid.report.notebook` the HTML of objects in a notebook.
"""

from .pages import (
    write_compare_report,
    write_reproduce_report,
    write_run_report,
    write_sweep_report,
)

__all__ = ["write_compare_report", "write_reproduce_report", "write_run_report",
           "write_sweep_report"]
