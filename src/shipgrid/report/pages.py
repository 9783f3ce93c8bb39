"""Self-contained HTML reports of a run, of the paper reproduction and of a sweep.

Each report is one ``report.html`` file that a browser opens with no network: the
matplotlib figures are embedded as base64 PNG (``data:`` URIs), the zoomable time series are
plotly figures whose JavaScript library is embedded once per page, and the styles are inline.
The page names no font, stylesheet, script or image outside itself. Every string that comes
from a user (scenario and unit names, descriptions, CSV cells) is HTML-escaped.

The zoomable series are decimated before they are embedded (:func:`decimate`): the dense
output of a 20 s run at 1 ms has 20 001 points per signal, more than a plot needs, so each
trace keeps the extremes of every bucket of samples and every sample near a load event.

Usage::

    from shipgrid.report.pages import write_run_report
    write_run_report(run, "out/nmpc-central/report.html")
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..output import atomic_write
from ..scenario import event_times

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..record import Run
    from ..results import SimulationResult
    from ..scenario import Scenario
from ..markup import esc
from ..metrics import find_metric, metric, saving_key
from ..plots.interactive import (
    estimation_figure,
    load_figure,
    magnitude_duration_figure,
    powers_figure,
    ratings_figure,
    solver_figure,
    voltage_figure,
)
from ..plots.labels import CENTRAL_CASE, LOCAL_CASE, OVERLAY_STEMS, controller_label
from .html import (
    HEADLINE,
    MAX_TABLE_ROWS,
    Num,
    events_html,
    figures_html,
    grouped_metrics_html,
    html_table,
    markdown_table_html,
    metrics_html,
    page,
    plotly_div,
    scenario_html,
    solver_html,
    status_badge,
)
from .network import network_html


def run_status_html(run: Run) -> str:
    """A run's status badge (complete, degraded, incomplete, collapsed) and its reasons."""
    status = run.status.value
    cls = {"complete": "ok", "degraded": "warn"}.get(status, "bad")
    reasons = "".join(f"<li>{esc(r)}</li>" for r in run.status_reasons)
    warnings = "".join(f"<li>warning: {esc(w)}</li>" for w in run.warnings)
    items = f"<ul>{reasons}{warnings}</ul>" if reasons or warnings else ""
    return (f'<span class="status {cls}">{esc(status)}</span> {esc(run.result.message)}'
            + items)


def _series_and_solver(results: Mapping[str, SimulationResult],
                       metrics: Mapping[str, Mapping[str, Any]], events: Sequence[float]
                       ) -> tuple[str, str, str]:
    """The zoomable bus voltage (Vo and δV), the unit powers, and the solver section."""
    solver = solver_html(results, metrics)
    solver_fig = solver_figure(results)
    if solver_fig is not None:
        solver += plotly_div(solver_fig, "plot-solver")
    return (plotly_div(voltage_figure(results, events), "plot-voltage"),
            plotly_div(powers_figure(results, events), "plot-powers"), solver)


def _glance_html(run: Run, compliance: Mapping[str, Any] | None) -> str:
    """What a reader looks for first: the verdict, the headline figures."""
    m = run.metrics
    out = ""
    if compliance is not None:
        env = compliance["envelope"]
        cls = {"compliant": "ok", "non-compliant": "bad"}.get(compliance["verdict"], "warn")
        why = "".join(f"<li>{esc(w)}</li>" for w in compliance["why"])
        out += (f'<p>Tolerance envelope {esc(env["name"])} ({esc(env["source"])}): '
                f'<span class="status {cls}">{esc(compliance["verdict"])}</span></p>'
                + (f"<ul>{why}</ul>" if why else ""))
    rows = [(metric(k).brief_title, Num(metric(k).format(m.get(k))))
            for k in HEADLINE if k in m]
    return out + html_table(["figure", "value"], rows, table_id="headline")


def run_report_html(run: Run, figures: Mapping[str, Figure | str | Path] | None = None,
                    compliance: Mapping[str, Any] | None = None) -> str:
    """The HTML of :func:`write_run_report`."""
    r, m = run.result, run.metrics
    name = r.controller
    events = event_times(run.scenario)
    voltage, series, solver = _series_and_solver({name: r}, {name: m}, events)
    series += plotly_div(load_figure(run.scenario.profile, run.scenario.simulation.t_final),
                         "plot-loads")
    ratings = ratings_figure(r) if r.n_steps else None
    if ratings is not None:
        series += plotly_div(ratings, "plot-ratings")
    if run.estimates is not None and r.n_steps:
        series += plotly_div(estimation_figure(r, run.estimates), "plot-estimation")
    limits = [(lim["lower"], lim["upper"], lim["max_s"])
              for lim in (compliance or {}).get("limits", [])]
    md = magnitude_duration_figure(r, limits) if r.n_steps else None
    if md is not None:
        series += plotly_div(md, "plot-excursions")
    sections = [
        ("summary", "At a glance", _glance_html(run, compliance) + voltage),
        ("metrics", "Metrics", grouped_metrics_html(m) + events_html(m)),
        ("timeseries", "Time series", series),
    ]
    if "buses" in m:
        sections.append(("network", "Buses and islands", network_html(m)))
    if figures:
        sections.append(("figures", "Figures", figures_html(figures)))
    sections += [("solver", "Solver statistics", solver),
                 ("scenario", "Scenario", scenario_html(run.scenario))]
    sub = (f"{esc(run.scenario.name)} under {controller_label(name, html=True)}, T_f = "
           f"{run.scenario.simulation.t_final:g} s: {run_status_html(run)}")
    return page(f"shipgrid run: {run.scenario.name} / {name}", sub, sections, plotly=True)


def write_run_report(run: Run, path: str | Path,
                     figures: Mapping[str, Figure | str | Path] | None = None,
                     compliance: Mapping[str, Any] | None = None) -> Path:
    """Write the self-contained HTML report of one run.

    The page leads with what a reader looks for: the status and its reasons, the verdict of
    an envelope when given, the headline figures and the zoomable bus voltage (Vo with its
    continuous extremes and bands, and δV). Below, every metric (docs/model.md §10) grouped
    (voltage, events, sharing, energy, limits, timing), the other zoomable figures (the unit
    powers, from the dense output, decimated, when the run has one; the load profile; the
    currents against their ratings and the states of charge against their windows, where the
    grid has them; with an estimator, every bus's load as the plant drew it and as
    estimated and the error of the estimated bus voltage; the magnitude and duration of
    every bus's excursions; the solver's time per step), static figures if given, the solver
    statistics and the scenario. The page needs no matplotlib: plotly.js draws its figures in
    the browser.

    Parameters
    ----------
    run
        The run (:func:`shipgrid.run_scenario`).
    path
        The HTML file to write (its folder is created).
    figures
        Static figures to embed, by stem: matplotlib figures or the image files they were
        saved to (``shipgrid run --figures`` embeds its overview); None for none.
    compliance
        The verdict of a tolerance envelope (:func:`~shipgrid.compliance.judge`): shown
        first, and its limits drawn on the magnitude–duration figure; None for none.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    text = run_report_html(run, figures, compliance)
    p = Path(path)
    atomic_write(p, lambda fh: fh.write(text))
    return p


def _paper_table(rows: Sequence[Any]) -> str:
    def verdict(r: Any) -> str:
        return "–" if r.agrees is None else ("agrees" if r.agrees else "differs")

    body = [(r.quantity, r.paper, r.ours, verdict(r), r.note) for r in rows]
    classes = [["", "", "", "" if r.agrees is None else verdict(r), ""] for r in rows]
    return html_table(["quantity", "paper", "ours", "agreement", "note"], body,
                      table_id="metrics", cell_classes=classes)


def reproduce_report_html(res: Mapping[str, Any],
                          figures: Mapping[str, Figure | str | Path] | None = None,
                          scenario: Scenario | None = None) -> str:
    """The HTML of :func:`write_reproduce_report`."""
    runs: Mapping[str, Run] = res["runs"]
    results = {run.result.controller: run.result for run in runs.values()}
    metrics = {run.result.controller: run.metrics for run in runs.values()}
    first = next(iter(runs.values()))
    scenario = scenario or first.scenario
    events = event_times(first.scenario)
    rows = res.get("rows") or []
    agree = sum(1 for r in rows if r.agrees)
    differ = sum(1 for r in rows if r.agrees is False)
    table = _paper_table(rows) if rows else metrics_html(metrics, table_id="metrics")
    tradeoff = res.get("tradeoff") or []
    if tradeoff:
        table += (f"<h3>{LOCAL_CASE} trade-off: the voltage weight Q against the cost "
                  f"saving</h3>")
        head = [metric(k).brief_title for k in ("voltage_mape_pct", "operating_cost",
                                                 saving_key(CENTRAL_CASE))]
        table += html_table(["Q", *head],
                            [(p["Q"], p["voltage_mape_pct"], p["operating_cost"],
                              p["saving_pct"]) for p in tradeoff])
    voltage, powers, solver = _series_and_solver(results, metrics, events)
    series = voltage + "\n" + powers
    sections = [
        ("scenario", "Scenario", scenario_html(scenario, ", ".join(results))),
        ("metrics", "The paper's results beside ours", table),
        ("runs", "Every metric of each run", metrics_html(metrics)),
    ]
    comp = res.get("comparison")
    figs: dict[str, Any] = dict(figures or {})
    if comp is not None:
        text = comp.markdown()
        if getattr(comp, "predictions", None):
            text += "\n" + comp.predictions_markdown()
        sections.append(("comparison", "Baseline controllers", markdown_table_html(text)))

        if any(stem not in figs for stem in OVERLAY_STEMS):  # not given as files
            from ..plots.compare import overlay_figures

            drawn = overlay_figures({n: r.result for n, r in comp.runs.items()})
            figs.update({k: v for k, v in drawn.items() if k not in figs})
    limits = res.get("limits")
    if limits:
        cols = list(limits[0])
        sections.append(("limits", "Ratings, ramp rates and state of charge (paper-limits)",
                         html_table(cols, [[r.get(c) for c in cols] for r in limits])))
    sections.append(("timeseries", "Time series", series))
    if figs:
        sections.append(("figures", "Figures", figures_html(figs)))
    sections.append(("solver", "Solver statistics", solver))
    complete = all(r.complete for r in results.values())
    sub = (f"Putri et al., <i>Voltage Restoration in MVDC Shipboard Microgrids with Economic "
           f"Nonlinear Model Predictive Control</i>: primary, {CENTRAL_CASE} and {LOCAL_CASE} "
           f"on the "
           f"{esc(scenario.name)} scenario. {agree} quantities agree with the paper, "
           f"{differ} differ. "
           + status_badge(complete, "all runs completed" if complete else "a run ended early"))
    return page("shipgrid reproduce: the paper's case studies", sub, sections, plotly=True)


def write_reproduce_report(res: Mapping[str, Any], path: str | Path,
                           figures: Mapping[str, Figure | str | Path] | None = None, *,
                           scenario: Scenario | None = None) -> Path:
    """Write the self-contained HTML report of ``shipgrid reproduce``.

    Parameters
    ----------
    res
        What :func:`shipgrid.studies.reproduce.reproduce` returns: ``rows`` (the table beside the
        paper), ``runs`` (``primary``, ``nmpc-central``, ``nmpc-local``), ``tradeoff`` and,
        optionally, ``comparison`` (its table and overlay figures are added).
    path
        The HTML file to write.
    figures
        The paper figures (:func:`shipgrid.studies.reproduce.figures`), by stem, as matplotlib
        figures or as the image files they were saved to.
    scenario
        The scenario shown (default: that of the first run).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    text = reproduce_report_html(res, figures, scenario)
    p = Path(path)
    atomic_write(p, lambda fh: fh.write(text))
    return p


def compare_report_html(scenario: Scenario, runs: Mapping[str, Run], table: str,
                        figures: Mapping[str, Figure | str | Path] | None = None) -> str:
    """The HTML of :func:`write_compare_report`."""
    results = {name: run.result for name, run in runs.items()}
    metrics = {name: run.metrics for name, run in runs.items()}
    voltage, powers, solver = _series_and_solver(results, metrics, event_times(scenario))
    series = voltage + "\n" + powers
    if figures is None:
        from ..plots.compare import overlay_figures

        figures = overlay_figures(results)
    figs = figures
    statuses = "".join(f"<li>{esc(name)}: {run_status_html(run)}</li>"
                       for name, run in runs.items())
    sections = [
        ("metrics", "The controllers side by side", markdown_table_html(table, "metrics")
         + f"<ul>{statuses}</ul>"),
        ("figures", "Overlaid figures", figures_html(figs)),
        ("timeseries", "Time series", series),
        ("runs", "Every metric of each controller", metrics_html(metrics)),
        ("solver", "Solver statistics", solver),
        ("scenario", "Scenario", scenario_html(scenario, ", ".join(runs))),
    ]
    complete = all(r.complete for r in results.values())
    sub = (f"{esc(scenario.name)} under {len(runs)} controllers, T_f = "
           f"{scenario.simulation.t_final:g} s. "
           + status_badge(complete, "all runs completed" if complete else "a run ended early"))
    return page(f"shipgrid compare: {scenario.name}", sub, sections, plotly=True)


def write_compare_report(scenario: Scenario, runs: Mapping[str, Run], table: str,
                         path: str | Path,
                         figures: Mapping[str, Figure | str | Path] | None = None) -> Path:
    """Write the self-contained HTML report of ``shipgrid compare``.

    Parameters
    ----------
    scenario
        The scenario compared.
    runs
        Its run under each controller, by controller name.
    table
        The comparison table in Markdown (``comparison.md``).
    path
        The HTML file to write.
    figures
        The overlay figures, as matplotlib figures or the image files they were saved to;
        None to draw them (:func:`~shipgrid.plots.compare.overlay_figures`).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    text = compare_report_html(scenario, runs, table, figures)
    p = Path(path)
    atomic_write(p, lambda fh: fh.write(text))
    return p


def _csv_cell(text: str) -> Any:
    """A results.csv cell as a number where it is one (so it is formatted), else text."""
    if text == "":
        return None
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def sweep_table_html(results_csv: str | Path) -> tuple[str, int, dict[str, int]]:
    """A sweep's ``results.csv`` as a table (its first rows), its row count and statuses.

    A metric's column is headed by the registry's name and unit (``Vo min, continuous
    (V)``), a varied field or a cell's record by its key.
    """
    csv_path = Path(results_csv)
    with csv_path.open(newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, [])
        rows = [[_csv_cell(c) for c in row] for row in reader]
    status_col = header.index("status") if "status" in header else None
    counts: dict[str, int] = {}
    if status_col is not None:
        for row in rows:
            s = str(row[status_col]) if status_col < len(row) else "?"
            counts[s] = counts.get(s, 0) + 1
    shown = rows[:MAX_TABLE_ROWS]
    width = len(header)
    shown = [r + [None] * (width - len(r)) for r in shown]
    classes = [["" for _ in r] for r in shown]
    if status_col is not None:
        for c, r in zip(classes, shown, strict=True):
            c[status_col] = "agrees" if r[status_col] == "ok" else "differs"
    titles = [spec.brief_title if (spec := find_metric(key)) else key for key in header]
    table = html_table(titles, shown, table_id="metrics", cell_classes=classes)
    if len(rows) > len(shown):
        table += (f'<p class="neutral">the first {len(shown)} of {len(rows)} rows; '
                  f"{esc(csv_path.name)} holds them all</p>")
    return table, len(rows), counts


def sweep_report_html(results_csv: str | Path,
                      figures: Mapping[str, Figure | str | Path] | Sequence[str | Path] = (),
                      *, title: str | None = None, description: str = "") -> str:
    """The HTML of :func:`write_sweep_report`."""
    csv_path = Path(results_csv)
    table, n_rows, counts = sweep_table_html(csv_path)
    name = title
    definition = csv_path.parent / "sweep.json"
    if definition.is_file():
        try:
            meta = json.loads(definition.read_text(encoding="utf-8"))
            name = name or meta.get("name")
            description = description or meta.get("description") or ""
        except ValueError:
            pass
    name = name or csv_path.parent.name
    summary = ", ".join(f"{n} {esc(s)}" for s, n in counts.items()) or "no cell"
    sections = [("metrics", "Results, one row per cell", table)]
    figs = figures_html(figures)
    if figs:
        sections.insert(0, ("figures", "Figures", figs))
    sub = (f"{esc(description)} — " if description else "") + (
        f"{n_rows} cells ({summary}); table from {esc(csv_path.name)}")
    return page(f"shipgrid sweep: {name}", sub, sections, plotly=False)


def write_sweep_report(results_csv: str | Path,
                       figures: Mapping[str, Figure | str | Path] | Sequence[str | Path],
                       path: str | Path, *, title: str | None = None,
                       description: str = "") -> Path:
    """Write the self-contained HTML report of a sweep: its figures and its results table.

    Parameters
    ----------
    results_csv
        The sweep's ``results.csv`` (one row per cell). A ``sweep.json`` beside it gives the
        title and description when they are not passed.
    figures
        Image files (PNG, SVG; ``figures/*.png``) or matplotlib figures by stem. A PDF file
        cannot be shown in a page: pass the matplotlib figures instead.
    path
        The HTML file to write.
    title, description
        Shown at the top of the page.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    text = sweep_report_html(results_csv, figures, title=title, description=description)
    p = Path(path)
    atomic_write(p, lambda fh: fh.write(text))
    return p
