"""The self-contained HTML reports of a run, a reproduction and a sweep.

:mod:`~shipgrid.report.html` holds the building blocks (escaped tables, embedded figures,
the page shell), :mod:`~shipgrid.report.pages` the pages (run, reproduction, comparison,
sweep), :mod:`~shipgrid.report.notebook` the HTML of objects in a notebook.

The writers of the pages are imported on first use (PEP 562): the pages draw with
matplotlib and plotly, which ``import shipgrid`` (it imports :mod:`.notebook`) does not load.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .pages import (
        write_compare_report,
        write_reproduce_report,
        write_run_report,
        write_sweep_report,
    )

__all__ = ["write_compare_report", "write_reproduce_report", "write_run_report",
           "write_sweep_report"]


def __getattr__(name: str) -> Any:
    """The page writer ``name`` of :data:`__all__`, from :mod:`.pages`."""
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(".pages", __name__), name)
