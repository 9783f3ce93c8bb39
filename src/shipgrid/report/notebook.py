"""How a scenario, a result and a run show in a Jupyter notebook (``_repr_html_``).

The classes sit below the reports, so they inherit :class:`~shipgrid.markup.HtmlView` and
the views are registered here (:func:`~shipgrid.markup.html_view`); the package imports this
module, so ``import shipgrid`` is enough. A comparison and a sweep's report show their own
HTML (:class:`~shipgrid.studies.compare.Comparison`,
:class:`~shipgrid.studies.sweep.SweepReport`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from ..markup import esc, html_view
from ..metrics import compute_metrics, metric
from ..record import Run
from ..results import SimulationResult
from ..scenario import Scenario
from ..status import assess
from .html import HEADLINE, figure_data_uri, html_table, scenario_html

NOTEBOOK_DPI = 80
"""Resolution of a result's small figure in a notebook."""


def result_html(result: SimulationResult, metrics: Mapping[str, Any], status: str,
                reasons: Sequence[str], title: str = "") -> str:
    """A run in a notebook: its status and reasons, the headline metrics, a small Vo figure."""
    rows = [(metric(k).label, metric(k).unit, metric(k).format(metrics.get(k)))
            for k in HEADLINE if k in metrics]
    fig = result.plot(list(result.model.bus_state_names), figsize=(6, 2.2))
    reasons_html = "".join(f"<li>{esc(r)}</li>" for r in reasons)
    return (f"<div><p><b>{esc(title or result.controller)}</b>: <b>{esc(status)}</b> — "
            f"{esc(result.message)}, {result.n_steps} steps of {result.t_s:g} s</p>"
            + (f"<ul>{reasons_html}</ul>" if reasons_html else "")
            + html_table(["metric", "unit", "value"], rows)
            + f'<img alt="Vo" src="{figure_data_uri(fig, dpi=NOTEBOOK_DPI)}"></div>')


@html_view(Scenario)
def scenario_view(scenario: Scenario) -> str:
    """A scenario in a notebook: its table (settings, units, loads, events)."""
    return scenario_html(scenario)


@html_view(SimulationResult)
def result_view(result: SimulationResult) -> str:
    """A result in a notebook; the metrics that need the load's event times are left out."""
    metrics = compute_metrics(result, ())
    status, reasons = assess(result, metrics)
    return result_html(result, metrics, status.value, reasons)


@html_view(Run)
def run_view(run: Run) -> str:
    """A run in a notebook, with its scenario's name."""
    return result_html(run.result, run.metrics, run.status.value, run.status_reasons,
                       f"{run.scenario.name} under {run.result.controller}")
