"""HTML building blocks of the reports.

Escaping, tables, embedded figures, the page shell, and the scenario, metrics and solver
sections.

Every string that comes from a user (scenario and unit names, descriptions, CSV cells) is
HTML-escaped; figures are embedded as ``data:`` URIs, so a page fetches nothing.
"""

from __future__ import annotations

import base64
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..markup import esc
from ..metrics import MetricSpec, find_metric, flatten_metrics, metric, table_rank
from ..plant.events import Event
from ..plots.labels import CENTRAL_CASE, LOCAL_CASE
from ..units import engineering, in_engineering
from ..version import __version__

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from plotly.graph_objects import Figure as PlotlyFigure

    from ..results import SimulationResult
    from ..scenario import Scenario


FIGURE_DPI = 100
"""Resolution of the PNG figures embedded in a page."""


MAX_TABLE_ROWS = 2000
"""Rows of a sweep's results shown in its page (the CSV holds them all)."""


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial,
       sans-serif; margin: 0 auto; max-width: 1200px; padding: 0 1.2em 3em; color: #1b1f23;
       line-height: 1.45; }
h1 { font-size: 1.6em; margin: 0.8em 0 0.2em; }
h2 { font-size: 1.25em; margin-top: 1.8em; border-bottom: 1px solid #d0d7de;
     padding-bottom: 0.2em; }
h3 { font-size: 1.05em; margin-top: 1.2em; }
.sub { color: #57606a; margin: 0 0 0.8em; }
nav { margin: 0.6em 0 1em; font-size: 0.95em; }
nav a { margin-right: 1em; color: #0969da; text-decoration: none; }
.status { display: inline-block; padding: 0.1em 0.6em; border-radius: 0.8em;
          font-size: 0.9em; }
.ok { background: #dafbe1; color: #116329; }
.bad { background: #ffebe9; color: #a40e26; }
.warn { background: #fff8c5; color: #7d4e00; }
.neutral { color: #57606a; }
.scroll { overflow-x: auto; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.92em; }
th, td { border: 1px solid #d0d7de; padding: 0.25em 0.6em; text-align: left;
         vertical-align: top; }
th { background: #f6f8fa; position: sticky; top: 0; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.agrees { background: #dafbe1; }
td.differs { background: #ffebe9; }
figure { margin: 1.2em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #eaeef2; }
figcaption { color: #57606a; font-size: 0.9em; margin-top: 0.3em; }
pre { background: #f6f8fa; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
details { margin: 0.6em 0; }
footer { margin-top: 3em; color: #57606a; font-size: 0.85em; }
"""


# ---- small HTML helpers ---------------------------------------------------------------------
def fmt_value(value: Any, digits: int = 4) -> str:
    """A metric value as text: ``digits`` significant digits, ``–`` for none or NaN."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if not math.isfinite(v):
            return "–" if math.isnan(v) else ("∞" if v > 0 else "−∞")
        text = f"{v:.{digits}g}"
        if "e" in text and 1.0 <= abs(v) < 1e12:  # 42847 rather than 4.285e+04
            text = f"{v:.0f}"
        return text
    return str(value)


class Num(str):
    """A number already formatted as text: shown as it is, right-aligned as a number."""

    __slots__ = ()


def _is_number(value: Any) -> bool:
    return isinstance(value, Num | int | float | np.integer | np.floating) and not isinstance(
        value, bool)


def html_table(header: Sequence[str] | None, rows: Iterable[Sequence[Any]], *,
               table_id: str | None = None, digits: int = 4,
               cell_classes: Sequence[Sequence[str]] | None = None) -> str:
    """An HTML table; every cell is formatted (:func:`fmt_value`) and escaped.

    Parameters
    ----------
    header
        Column titles; None for a table without a header row.
    rows
        Cell values; numbers are right-aligned.
    table_id
        ``id`` attribute of the table.
    digits
        Significant digits of the numbers.
    cell_classes
        Extra CSS class per cell (same shape as ``rows``).
    """
    id_attr = f' id="{esc(table_id)}"' if table_id else ""
    out = [f'<div class="scroll"><table{id_attr}>']
    if header is not None:
        out.append("<thead><tr>" + "".join(f"<th>{esc(h)}</th>" for h in header)
                   + "</tr></thead>")
    out.append("<tbody>")
    for i, row in enumerate(rows):
        cells = []
        for j, v in enumerate(row):
            cls = ["num"] if _is_number(v) else []
            if cell_classes is not None and cell_classes[i][j]:
                cls.append(cell_classes[i][j])
            attr = f' class="{" ".join(cls)}"' if cls else ""
            cells.append(f"<td{attr}>{esc(fmt_value(v, digits))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table></div>")
    return "\n".join(out)


def markdown_table_html(text: str, table_id: str | None = None) -> str:
    """The pipe tables of a Markdown text as HTML tables (other lines as paragraphs).

    Enough for the tables this package writes (``comparison.md``): one header row, one
    separator row, cells without ``|``.
    """
    blocks: list[str] = []
    lines = [ln.rstrip() for ln in text.splitlines()]
    i = 0
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and set(lines[i + 1]) <= set("|-: "):
            header = [c.strip() for c in lines[i].strip("|").split("|")]
            rows = []
            i += 2
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip("|").split("|")])
                i += 1
            blocks.append(html_table(header, rows, table_id=table_id))
            table_id = None
            continue
        if lines[i].strip() and not lines[i].startswith("#"):
            blocks.append(f"<p>{esc(lines[i].replace('`', ''))}</p>")
        i += 1
    return "\n".join(blocks)


def figure_data_uri(fig: Figure, dpi: int = FIGURE_DPI) -> str:
    """A matplotlib figure as a ``data:image/png;base64,...`` URI (no metadata)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


_MIME = {".png": "image/png", ".svg": "image/svg+xml", ".jpg": "image/jpeg",
         ".jpeg": "image/jpeg", ".gif": "image/gif", ".webp": "image/webp"}


def file_data_uri(path: str | Path) -> str | None:
    """An image file as a ``data:`` URI.

    None for a format a browser cannot show in an ``<img>`` (PDF).
    """
    p = Path(path)
    mime = _MIME.get(p.suffix.lower())
    if mime is None:
        return None
    return f"data:{mime};base64," + base64.b64encode(p.read_bytes()).decode("ascii")


def _img_figure(uri: str, caption: str, stem: str) -> str:
    return (f'<figure class="static" id="fig-{esc(stem)}"><img src="{uri}" '
            f'alt="{esc(caption)}"><figcaption>{esc(caption)}</figcaption></figure>')


def figures_html(figures: Mapping[str, Figure | str | Path] | Sequence[str | Path]) -> str:
    """``<figure>`` elements for matplotlib figures (by stem) or image files.

    PNG, SVG and JPEG files are embedded as they are; a PDF file, which an ``<img>`` cannot
    show, is named with a note (pass the matplotlib figure instead to embed it).
    """
    items = (figures.items() if isinstance(figures, Mapping)
             else ((Path(f).stem, f) for f in figures))
    out = []
    for stem, fig in items:
        caption = _caption(stem)
        if isinstance(fig, str | Path):
            uri = file_data_uri(fig)
            if uri is None:
                out.append(f'<p class="neutral">{esc(Path(fig).name)}: a '
                           f'{esc(Path(fig).suffix)} file, not embedded (a browser shows '
                           f'PNG or SVG figures in a page).</p>')
                continue
        else:
            uri = figure_data_uri(fig)
        out.append(_img_figure(uri, caption, stem))
    return "\n".join(out)


_CAPTIONS = {
    "fig1_load_profile": "Load profile: P_CPL, P_PPL and their sum",
    "fig2_power_balance": f"Power balance: generation against demand, droop and {CENTRAL_CASE}",
    "fig3_cs1_voltage": f"{CENTRAL_CASE}: bus voltage (droop and δVc-NMPC) and its δV",
    "fig4_cs2_voltage": f"{LOCAL_CASE}: bus voltage (droop and δVl-ENMPC) and its δV_i",
    "fig5_unit_powers": f"Unit powers, droop against {CENTRAL_CASE}",
    "fig6_cs1_sharing": f"{CENTRAL_CASE}: power sharing",
    "fig7_cs2_sharing": f"{LOCAL_CASE}: power sharing",
    "fig8_transient_zoom": "Fast transient at the first pulse (dense output)",
    "fig9_cs2_tradeoff": f"{LOCAL_CASE}: voltage MAPE against cost saving as Q grows",
    "overview": "Overview: bus voltage at the samples with its continuous extremes marked, δV "
                "and unit powers",
    "ratings": "Unit currents at the samples against their ratings ±I_max (dashed), and "
               "states of charge against their windows",
    "load_profile": "Load profile",
    "compare_voltage": "Bus voltage at the samples, every controller",
    "compare_dv": "Restoration signals δV (held over each sample), every controller",
    "compare_powers": "Unit powers at the samples, every controller",
    "fig10_limits_overview": "paper-limits against paper: bus voltage, generator powers "
                             "(ramp-limited) and states of charge against their bounds",
    "fig11_limits_voltage": "paper-limits: bus voltage at the samples with its continuous "
                            f"extremes marked (droop, {CENTRAL_CASE}, {LOCAL_CASE}) and "
                            f"{LOCAL_CASE}'s δV",
    "fig12_limits_cs1_sharing": f"paper-limits {CENTRAL_CASE}: power sharing",
    "fig13_limits_cs2_sharing": f"paper-limits {LOCAL_CASE}: power sharing",
    "pareto": "Pareto front",
}


def _caption(stem: str) -> str:
    if stem in _CAPTIONS:
        return _CAPTIONS[stem]
    if stem.startswith("heatmap_"):
        return f"Heatmap of {stem[len('heatmap_'):]}"
    return stem.replace("_", " ")


def plotly_div(fig: PlotlyFigure | Mapping[str, Any], div_id: str, caption: str = "") -> str:
    """A plotly figure as a ``<figure>`` holding its div and the script that draws it.

    ``fig`` is a plotly figure or one as a plain dict (:mod:`shipgrid.plots.interactive`),
    written as it is, without the validation of plotly's graph objects. The plotly library
    itself is embedded once per page by :func:`page`.
    """
    import plotly.io as pio

    if isinstance(fig, Mapping):
        height, spec, validate = fig.get("layout", {}).get("height"), dict(fig), False
    else:
        height, spec, validate = fig.layout.height, fig, True
    div = pio.to_html(spec, validate=validate, include_plotlyjs=False, full_html=False,
                      div_id=div_id, default_height=f"{height or 500}px",
                      config={"displaylogo": False, "responsive": True,
                              "toImageButtonOptions": {"format": "png", "filename": div_id}})
    cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
    return f'<figure class="plot">{div}{cap}</figure>'


# ---- sections -------------------------------------------------------------------------------
def _kv(rows: Sequence[tuple[str, Any]]) -> str:
    return html_table(None, rows)


def scenario_html(scenario: Scenario, controllers: str | None = None) -> str:
    """The scenario section.

    Settings, the units of the grid, the loads, the events, and the full TOML (folded).
    """
    sim, nm = scenario.simulation, scenario.nmpc
    rows: list[tuple[str, Any]] = [
        ("name", scenario.name), ("description", scenario.description or "–"),
        ("controller", controllers or scenario.controller.value),
        ("T_f", engineering(sim.t_final, "s")), ("t_s", engineering(sim.t_s, "s")),
        ("control steps", int(round(sim.t_final / sim.t_s))),
        ("dense output step", engineering(sim.dense_dt, "s") if sim.dense_dt else "none"),
        ("V_ref", engineering(scenario.grid.V_ref, "V")),
        *(() if scenario.grid.is_network else (("C_eq", engineering(scenario.grid.C_eq, "F")),)),
        ("NMPC: N_p (nmpc.horizon), Q (1/V²), R (1/V²)", f"{nm.horizon}, {nm.Q:g}, {nm.R:g}"),
        ("NMPC: |δV| ≤, preview, solver",
         f"{engineering(nm.dv_max, 'V')}, {nm.preview}, {nm.solver}"),
    ]

    def rated(value: float | None, scale: float) -> Any:
        return value * scale if value is not None and math.isfinite(value) else "–"

    grid = scenario.grid
    units = [(u.name, u.kind.value, *((u.bus,) if grid.is_network else ()), u.R, u.L * 1e3,
              rated(u.C, 1.0), u.psi, rated(u.I_max, 1e-3), rated(u.P_max, 1e-6),
              rated(u.E_max, 1e-6)) for u in grid.units]
    loads = []
    for channel, sigs in (("P_CPL", scenario.profile.cpl), ("P_PPL", scenario.profile.ppl)):
        for s in sigs:
            d = in_engineering(type(s), s.to_dict(), {"value": "value_W"})
            text = ", ".join(f"{k} = " + (f"[{', '.join(map(str, v))}]" if isinstance(v, list)
                                          else str(v)) for k, v in d.items() if k != "kind")
            loads.append((channel, d.get("kind", ""), text[:160] + ("…" if len(text) > 160
                                                                      else "")))
    network = []
    if grid.is_network:
        network = ["<h3>Buses</h3>",
                   html_table(["bus", "C (mF)", "weight"],
                              [(b.name, b.C * 1e3, b.weight) for b in grid.buses]),
                   "<h3>Lines</h3>",
                   html_table(["line", "from", "to", "R (mΩ)", "L (µH)", "closed at t = 0"],
                              [(ln.name, ln.src, ln.dst, ln.R * 1e3, ln.L * 1e6,
                                "yes" if ln.closed else "no") for ln in grid.lines])]
    parts = [_kv(rows), *network, "<h3>Units</h3>",
             html_table(["unit", "kind", *(["bus"] if grid.is_network else []), "R (Ω)",
                         "L (mH)", "C (F)", "ψ (1/(A²·s))", "I_max (kA)", "P_max (MW)",
                         "E_max (MJ)"], units),
             "<h3>Loads</h3>",
             html_table(["channel", "signal", "parameters"], loads) if loads
             else "<p>no load</p>"]
    if scenario.profile.source:
        parts.append(f'<p class="neutral">profile source: {esc(scenario.profile.source)}</p>')
    if scenario.events:
        ev = []
        for e in scenario.events:
            d = in_engineering(Event, e.to_dict())
            ev.append((d.pop("kind", ""), d.pop("time", ""),
                       ", ".join(f"{k} = {v}" for k, v in d.items())))
        parts += ["<h3>Events</h3>", html_table(["event", "time", "parameters"], ev)]
    parts.append(f"<details><summary>Full scenario (TOML)</summary><pre>"
                 f"{esc(scenario.to_toml())}</pre></details>")
    return "\n".join(parts)


_SOLVER_GROUPS = frozenset({"solver", "solve_time_ms", "iterations", "fallbacks"})
"""Metrics shown in the solver table (:func:`solver_html`) rather than the metrics table."""


def _metric_rows(metrics_by_run: Mapping[str, Mapping[str, Any]]
                 ) -> list[tuple[str, MetricSpec | None, list[Any]]]:
    runs = [flatten_metrics(m) for m in metrics_by_run.values()]
    keys: dict[str, None] = {}
    for flat in runs:
        keys.update(dict.fromkeys(k for k in flat if k.split(".", 1)[0] not in _SOLVER_GROUPS))
    return [(key, find_metric(key), [flat.get(key) for flat in runs])
            for key in sorted(keys, key=table_rank)]


def metrics_rows(metrics_by_run: Mapping[str, Mapping[str, Any]]
                 ) -> list[tuple[str, str, list[Any]]]:
    """(quantity, unit, value per run) of every scalar metric of docs/model.md §10.

    The quantity and unit from the registry (:func:`shipgrid.metrics.metric`), in its
    order; a metric it does not know (added later) follows under its key, so none is left
    out. The solver statistics are left to :func:`solver_html`.
    """
    return [(spec.label if spec else key, spec.unit if spec else "", values)
            for key, spec, values in _metric_rows(metrics_by_run)]


HEADLINE = ("voltage_mape_continuous_pct", "voltage_mape_pct", "Vo_min", "Vo_max",
            "time_outside_1pct_s", "time_outside_4pct_s", "operating_cost")
"""The handful of figures a run leads with (its page's summary, a notebook's view)."""

METRIC_GROUPS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("voltage", "Bus voltage",
     ("voltage_", "Vo_", "time_outside_", "final_mode", "growing_oscillation")),
    ("events", "After the load events", ("recovery_", "events_", "power_settling_",
                                         "sc_return_")),
    ("sharing", "Power sharing", ("sharing_",)),
    ("energy", "Energy, cost and balance", ("energy_", "operating_cost", "power_balance")),
    ("limits", "Ratings, ramps and states of charge", ("rating", "ramp", "soc", "max_slack")),
    ("solver", "Controller and timing", ("overruns", "wall_time", "plant_integrator",
                                         "solver_failures")),
)
"""The groups of a run page's metrics (id, title, key prefixes), in the page's order; a
metric no prefix claims goes under "Other"."""


def grouped_metrics_html(metrics: Mapping[str, Any]) -> str:
    """One run's metrics as :data:`METRIC_GROUPS`' tables, each under its title."""
    rows = _metric_rows({"value": metrics})
    out: list[str] = []
    taken: set[str] = set()
    for gid, title, prefixes in (*METRIC_GROUPS, ("other", "Other", ("",))):
        mine = [r for r in rows if r[0] not in taken and r[0].startswith(prefixes)]
        taken.update(r[0] for r in mine)
        if mine:
            out.append(f"<h3>{esc(title)}</h3>" + html_table(
                ["quantity", "unit", "value"],
                [(spec.label if spec else key, spec.unit if spec else "",
                  *(_shown(spec, v) for v in values)) for key, spec, values in mine],
                table_id=f"metrics-{gid}"))
    return "".join(out)


def metrics_html(metrics_by_run: Mapping[str, Mapping[str, Any]],
                 table_id: str | None = None) -> str:
    """The metrics of one or more runs as a table, one column per run.

    Each value in the registry's format.
    """
    header = ["quantity", "unit", *(metrics_by_run if len(metrics_by_run) > 1 else ["value"])]
    rows = [(spec.label if spec else key, spec.unit if spec else "",
             *(_shown(spec, v) for v in values))
            for key, spec, values in _metric_rows(metrics_by_run)]
    return html_table(header, rows, table_id=table_id)


def _shown(spec: MetricSpec | None, value: Any) -> Any:
    """A metric value as its spec formats it (a :class:`Num`), or as it is."""
    if spec is None or value is None or not _is_number(value):
        return value
    return Num(spec.format(value))


def events_html(metrics: Mapping[str, Any]) -> str:
    """Per-event recovery, settling and SC return times ('' without events)."""
    events = metrics.get("events") or []
    if not events:
        return ""
    rows = [(e.get("time"), e.get("window_end"), e.get("recovery_time"),
             e.get("power_settling_time"), e.get("sc_return_time")) for e in events]
    return ("<h3>After each load event</h3>"
            + html_table(["event (s)", "window end (s)", "recovery (s)",
                          "power settling (s)", "SC return (s)"], rows))


def solver_html(results: Mapping[str, SimulationResult],
                metrics_by_run: Mapping[str, Mapping[str, Any]]) -> str:
    """Solver statistics of each run.

    The solver path used, steps, how each step's input was obtained, wall time per step
    (median, p95, max), iterations.
    """
    from ..controllers.solvers import describe_solver

    header = ["", *results]
    names = list(results)

    def row(what: str, f: Any) -> tuple[Any, ...]:
        return (what, *(f(results[n], metrics_by_run[n]) for n in names))

    def stat(key: str) -> tuple[Any, ...]:  # a metric of the solver, by the registry
        spec = metric(key)
        return row(spec.title, lambda r, m: _shown(spec, flatten_metrics(m).get(key))
                   if r.stats else None)

    rows = [
        row("controller", lambda r, m: r.controller),
        row(metric("solver.used").short, lambda r, m: describe_solver(m["solver"])
            if m.get("solver") else None),
        row("steps simulated", lambda r, m: r.n_steps),
        row("steps with solver statistics", lambda r, m: len(r.stats)),
        *(row(f"steps {s}", (lambda r, m, s=s: r.status_counts()[s] if r.stats else None))
          for s in ("ok", "fallback_shift", "fallback_droop")),
        *(stat(f"solve_time_ms.{q}") for q in ("median", "p95", "max")),
        stat("iterations.mean"),
        stat("iterations.max"),
        row("run", lambda r, m: r.message),
    ]
    return html_table(header if len(names) > 1 else ["", "value"], rows, table_id="solver")


# ---- the page -------------------------------------------------------------------------------
def page(title: str, subtitle: str, sections: Sequence[tuple[str, str, str]], *,
         plotly: bool) -> str:
    """A complete HTML page.

    Title, navigation, the ``(id, heading, html)`` sections, and, if ``plotly``, the
    plotly.js library embedded once in the head.
    """
    js = ""
    if plotly:
        from plotly.offline import get_plotlyjs

        js = (f'<script id="plotlyjs">window.PlotlyConfig = {{MathJaxConfig: "local"}};'
              f"\n{get_plotlyjs()}\n</script>")
    nav = "".join(f'<a href="#{esc(sid)}">{esc(head)}</a>' for sid, head, _ in sections)
    body = "\n".join(f'<section id="{esc(sid)}"><h2>{esc(head)}</h2>\n{content}\n</section>'
                     for sid, head, content in sections)
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="shipgrid {esc(__version__)}">
<title>{esc(title)}</title>
<link rel="icon" href="data:,">
<style>{_CSS}</style>
{js}
</head>
<body>
<header><h1>{esc(title)}</h1><p class="sub">{subtitle}</p><nav>{nav}</nav></header>
<main>
{body}
</main>
<footer>Written by shipgrid {esc(__version__)} on {stamp}. A self-contained page: every
figure and script is embedded, nothing is fetched.</footer>
</body>
</html>
"""


def status_badge(complete: bool, message: str) -> str:
    """A coloured badge: green for ``complete``, red otherwise, with ``message``."""
    cls = "ok" if complete else "bad"
    return f'<span class="status {cls}">{esc(message)}</span>'
