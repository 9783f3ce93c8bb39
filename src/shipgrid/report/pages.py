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
    write_run_report(run, "out/cs1/report.html")
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..output import atomic_write
from ..studies.run import event_times
from ..version import __version__

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from plotly.graph_objects import Figure as PlotlyFigure

    from ..results import SimulationResult
    from ..scenario import Scenario
    from ..studies.run import Run

MW = 1e-6
PLOT_BUCKETS = 1000
"""Buckets of the min–max decimation of a zoomable trace (at most two points each)."""
EVENT_WINDOW_S = (0.02, 0.25)
"""Seconds before and after each load event in which every dense sample is kept."""
FIGURE_DPI = 100
"""Resolution of the PNG figures embedded in a page."""
MAX_TABLE_ROWS = 2000
"""Rows of a sweep's results shown in its page (the CSV holds them all)."""

CONTROLLER_LABELS = {"primary": "primary (droop)", "nmpc-central": "δV<sup>c</sup>-NMPC (CS-I)",
                     "nmpc-local": "δV<sup>l</sup>-ENMPC (CS-II)"}
"""Legend labels of the paper's controllers (plotly's pseudo-HTML)."""

_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
            "#7f7f7f", "#bcbd22", "#17becf")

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
def esc(value: Any) -> str:
    """``str(value)`` with ``& < > " '`` escaped for HTML text and attribute values."""
    return html.escape(str(value), quote=True)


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


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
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
    "fig2_power_balance": "Power balance: generation against demand, droop and CS-I",
    "fig3_cs1_voltage": "CS-I: bus voltage (droop and δVc-NMPC) and its δV",
    "fig4_cs2_voltage": "CS-II: bus voltage (droop and δVl-ENMPC) and its δV_i",
    "fig5_unit_powers": "Unit powers, droop against CS-I",
    "fig6_cs1_sharing": "CS-I: power sharing",
    "fig7_cs2_sharing": "CS-II: power sharing",
    "fig8_transient_zoom": "Fast transient at the first pulse (dense output)",
    "fig9_cs2_tradeoff": "CS-II: voltage MAPE against cost saving as Q grows",
    "overview": "Overview: bus voltage, δV and unit powers",
    "load_profile": "Load profile",
    "compare_voltage": "Bus voltage, every controller",
    "compare_inputs": "Restoration signals δV, every controller",
    "compare_powers": "Unit powers, every controller",
    "pareto": "Pareto front",
}


def _caption(stem: str) -> str:
    if stem in _CAPTIONS:
        return _CAPTIONS[stem]
    if stem.startswith("heatmap_"):
        return f"Heatmap of {stem[len('heatmap_'):]}"
    return stem.replace("_", " ")


# ---- decimation of the zoomable series ------------------------------------------------------
def event_mask(t: NDArray[np.float64], events: Sequence[float],
               window: tuple[float, float] = EVENT_WINDOW_S) -> NDArray[np.bool_]:
    """True at the samples within ``[e − window[0], e + window[1]]`` of any event time e."""
    keep = np.zeros(t.shape, dtype=bool)
    for e in events:
        keep |= (t >= e - window[0]) & (t <= e + window[1])
    return keep


def decimate(y: NDArray[np.float64], buckets: int = PLOT_BUCKETS,
             keep: NDArray[np.bool_] | None = None) -> NDArray[np.intp]:
    """Indices of the samples of ``y`` worth drawing: min–max decimation.

    The N samples are cut into ``buckets`` runs of consecutive samples
    B_b = {⌊bN/M⌋, …, ⌊(b+1)N/M⌋ − 1}, M = ``buckets``, and of each run the indices
    argmin_{k∈B_b} y_k and argmax_{k∈B_b} y_k are kept, with the first and last sample and every
    sample where ``keep`` is true. So max and min of y over any bucket are drawn exactly,
    peaks are never lost, and the result has at most 2M + 2 + Σ keep points.

    Parameters
    ----------
    y
        The samples, shape ``(N,)``.
    buckets
        M; if N ≤ 2M every index is returned.
    keep
        Samples kept whatever their value (e.g. :func:`event_mask`).

    Returns
    -------
    numpy.ndarray
        Sorted, distinct indices into ``y``.
    """
    n = len(y)
    if n <= 2 * buckets:
        return np.arange(n)
    edges = (np.arange(buckets + 1) * n) // buckets
    finite = np.where(np.isfinite(y), y, 0.0)  # a NaN (no input on the last row) is no peak
    spans = list(zip(edges[:-1], edges[1:], strict=True))
    idx_min = np.array([a + np.argmin(finite[a:b]) for a, b in spans])
    idx_max = np.array([a + np.argmax(finite[a:b]) for a, b in spans])
    parts = [idx_min, idx_max, np.array([0, n - 1])]
    if keep is not None:
        parts.append(np.flatnonzero(keep))
    return np.unique(np.concatenate(parts))


def _xy(t: NDArray[np.float64], y: NDArray[np.float64],
        keep: NDArray[np.bool_] | None) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """(t, y) decimated, as float32 (what a screen needs; halves the page)."""
    idx = decimate(y, keep=keep)
    return t[idx].astype(np.float32), y[idx].astype(np.float32)


def _trajectory(result: SimulationResult) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                   NDArray[np.float64]]:
    """(t, x, loads) of the dense output if there is one, else of the samples."""
    d = result.dense
    if d is not None and len(d.t) > len(result.t):
        return d.t, d.x, d.loads
    return result.t, result.x, result.loads


def _label(name: str) -> str:
    return CONTROLLER_LABELS.get(name, esc(name))


# ---- plotly figures -------------------------------------------------------------------------
def _plotly_layout(fig: PlotlyFigure, height: int, title: str) -> PlotlyFigure:
    fig.update_layout(height=height, title={"text": title, "x": 0.01, "font": {"size": 15}},
                      template="plotly_white", hovermode="x unified",
                      margin={"l": 70, "r": 20, "t": 50, "b": 45},
                      legend={"orientation": "h", "y": -0.08, "yanchor": "top"})
    return fig


def plot_voltage_interactive(results: Mapping[str, SimulationResult],
                             events: Sequence[float] = ()) -> PlotlyFigure:
    """Zoomable bus voltage Vo(t) of each run (top) and the restoration signals δV (bottom).

    Vo comes from the dense output when the run has one. The dotted line is V_ref, the
    dashed ones the ±1 % band |Vo − V_ref| ≤ 0.01 V_ref. δV_i is drawn as held on
    [t_k, t_k+1); a run whose inputs are all equal (CS-I, droop) is drawn as one line.
    """
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, row_heights=[0.62, 0.38],
                        vertical_spacing=0.06)
    first = next(iter(results.values()))
    v_ref = first.grid.V_ref
    for i, (name, r) in enumerate(results.items()):
        t, x, _ = _trajectory(r)
        tx, vo = _xy(t, x[:, 0], event_mask(t, events))
        fig.add_scatter(x=tx, y=vo, name=f"Vo, {_label(name)}", mode="lines",
                        line={"width": 1.4, "color": _COLOURS[i % len(_COLOURS)]},
                        row=1, col=1)
    fig.add_hline(y=v_ref, line={"dash": "dot", "color": "black", "width": 1}, row=1, col=1)
    for s in (-1, 1):
        fig.add_hline(y=v_ref * (1 + 0.01 * s), line={"dash": "dash", "color": "#999",
                                                        "width": 1}, row=1, col=1)
    k = 0
    for name, r in results.items():
        if r.u.size == 0 or (len(results) > 1 and not np.any(r.u)):
            continue  # droop beside an NMPC: δV ≡ 0 adds nothing
        names = r.model.input_names
        equal = bool(np.all(r.u == r.u[:, :1]))
        cols = [0] if equal else list(range(len(names)))
        t_u = r.t[:len(r.u) + 1]
        for c in cols:
            what = "δV (all units)" if equal else f"δV<sub>{esc(names[c][3:])}</sub>"
            fig.add_scatter(x=t_u.astype(np.float32),
                            y=np.append(r.u[:, c], r.u[-1, c]).astype(np.float32),
                            name=f"{what}, {_label(name)}", mode="lines", line_shape="hv",
                            line={"width": 1.2, "color": _COLOURS[(k + 3) % len(_COLOURS)]},
                            row=2, col=1)
            k += 1
    fig.update_yaxes(title_text="Vo (V)", row=1, col=1)
    fig.update_yaxes(title_text="δV (V)", row=2, col=1)
    fig.update_xaxes(title_text="time (s)", row=2, col=1)
    return _plotly_layout(fig, 620, "Bus voltage and restoration signal (drag to zoom, "
                                    "double-click to reset)")


def plot_powers_interactive(results: Mapping[str, SimulationResult],
                            events: Sequence[float] = ()) -> PlotlyFigure:
    """Zoomable unit powers P_k = Vo·I_k (MW), one panel per run.

    With the demand P_CPL + P_PPL; from the dense output when the run has one.
    """
    from plotly.subplots import make_subplots

    n = len(results)
    fig = make_subplots(rows=n, cols=1, shared_xaxes=True, vertical_spacing=0.08 / max(n, 1),
                        subplot_titles=[_label(k) for k in results])
    for row, r in enumerate(results.values(), start=1):
        t, x, loads = _trajectory(r)
        keep = event_mask(t, events)
        p = x[:, r.model.current_slice] * x[:, :1]
        for i, unit in enumerate(r.unit_names):
            tx, y = _xy(t, p[:, i] * MW, keep)
            fig.add_scatter(x=tx, y=y, name=f"P<sub>{esc(unit)}</sub>", legendgroup=unit,
                            showlegend=row == 1, mode="lines",
                            line={"width": 1.2, "color": _COLOURS[i % len(_COLOURS)]},
                            row=row, col=1)
        tx, y = _xy(t, loads.sum(axis=1) * MW, keep)
        fig.add_scatter(x=tx, y=y, name="demand P<sub>CPL</sub>+P<sub>PPL</sub>",
                        legendgroup="demand", showlegend=row == 1, mode="lines",
                        line={"width": 1.5, "color": "black", "dash": "dot"}, row=row, col=1)
        fig.update_yaxes(title_text="MW", row=row, col=1)
    fig.update_xaxes(title_text="time (s)", row=n, col=1)
    return _plotly_layout(fig, 260 + 230 * n, "Unit powers and demand")


def plot_solver_interactive(results: Mapping[str, SimulationResult]) -> PlotlyFigure | None:
    """Per-step solve time (ms, log axis) and iterations of the runs that have a solver.

    Fallback steps are marked with a cross. None if no run has solver statistics.
    """
    from plotly.subplots import make_subplots

    runs = {k: r for k, r in results.items() if r.stats}
    if not runs:
        return None
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.08)
    for i, (name, r) in enumerate(runs.items()):
        t = r.t[:len(r.stats)].astype(np.float32)
        ms = np.array([s.solve_time * 1e3 for s in r.stats], dtype=np.float32)
        it = np.array([s.iterations for s in r.stats], dtype=np.float32)
        colour = _COLOURS[i % len(_COLOURS)]
        fig.add_scatter(x=t, y=ms, name=f"solve time, {_label(name)}", mode="lines",
                        line={"width": 1, "color": colour}, row=1, col=1)
        fig.add_scatter(x=t, y=it, name=f"iterations, {_label(name)}", mode="lines",
                        line={"width": 1, "color": colour, "dash": "dot"}, row=2, col=1)
        bad = np.array([s.status.value != "ok" for s in r.stats])
        if bad.any():
            fig.add_scatter(x=t[bad], y=ms[bad], name=f"fallback, {_label(name)}",
                            mode="markers", marker={"symbol": "x", "size": 8,
                                                    "color": "#d62728"}, row=1, col=1)
    fig.update_yaxes(title_text="solve time (ms)", type="log", row=1, col=1)
    fig.update_yaxes(title_text="iterations", row=2, col=1)
    fig.update_xaxes(title_text="time (s)", row=2, col=1)
    return _plotly_layout(fig, 480, "Solver: wall time and iterations per step")


def plotly_div(fig: PlotlyFigure, div_id: str, caption: str = "") -> str:
    """A plotly figure as a ``<figure>`` holding its div and the script that draws it.

    The plotly library itself is embedded once per page by :func:`page`.
    """
    import plotly.io as pio

    div = pio.to_html(fig, include_plotlyjs=False, full_html=False, div_id=div_id,
                      default_height=f"{fig.layout.height or 500}px",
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
        ("T_f (s)", sim.t_final), ("t_s (s)", sim.t_s),
        ("control steps", int(round(sim.t_final / sim.t_s))),
        ("dense output step (s)", sim.dense_dt or "none"),
        ("V_ref (V)", scenario.grid.V_ref), ("C_eq (F)", scenario.grid.C_eq),
        ("NMPC: N_p, Q, R", f"{nm.horizon}, {nm.Q:g}, {nm.R:g}"),
        ("NMPC: |δV| ≤ (V), preview, solver", f"{nm.dv_max:g}, {nm.preview}, {nm.solver}"),
    ]
    units = [(u.name, u.kind.value, u.R, u.L, u.C if u.C is not None else "–", u.psi,
              u.I_max if math.isfinite(u.I_max) else "–") for u in scenario.grid.units]
    loads = []
    for channel, sigs in (("P_CPL", scenario.profile.cpl), ("P_PPL", scenario.profile.ppl)):
        for s in sigs:
            d = s.to_dict()
            text = ", ".join(f"{k} = {v}" for k, v in d.items() if k != "kind")
            loads.append((channel, d.get("kind", ""), text[:160] + ("…" if len(text) > 160
                                                                      else "")))
    parts = [_kv(rows), "<h3>Units</h3>",
             html_table(["unit", "kind", "R (Ω)", "L (H)", "C (F)", "ψ", "I_max (A)"], units),
             "<h3>Loads</h3>",
             html_table(["channel", "signal", "parameters"], loads) if loads
             else "<p>no load</p>"]
    if scenario.profile.source:
        parts.append(f'<p class="neutral">profile source: {esc(scenario.profile.source)}</p>')
    if scenario.events:
        ev = []
        for e in scenario.events:
            d = e.to_dict()
            ev.append((d.pop("kind", ""), d.pop("time", ""),
                       ", ".join(f"{k} = {v}" for k, v in d.items())))
        parts += ["<h3>Events</h3>", html_table(["event", "time (s)", "parameters"], ev)]
    parts.append(f"<details><summary>Full scenario (TOML)</summary><pre>"
                 f"{esc(scenario.to_toml())}</pre></details>")
    return "\n".join(parts)


_METRIC_ROWS: tuple[tuple[str, str, str], ...] = (
    ("voltage_mape_pct", "voltage MAPE at the samples (paper eq. 8)", "%"),
    ("voltage_mape_continuous_pct", "voltage MAPE of the continuous Vo(t)", "%"),
    ("Vo_min", "Vo minimum, continuous", "V"),
    ("Vo_max", "Vo maximum, continuous", "V"),
    ("time_outside_1pct_s", "time outside ±1 %, continuous", "s"),
    ("time_outside_4pct_s", "time outside ±4 %, continuous", "s"),
    ("Vo_min_sampled", "Vo minimum at the samples", "V"),
    ("Vo_max_sampled", "Vo maximum at the samples", "V"),
    ("time_outside_1pct_s_sampled", "time outside ±1 % at the samples", "s"),
    ("time_outside_4pct_s_sampled", "time outside ±4 % at the samples", "s"),
    ("recovery_time_mean_s", "recovery time (|Vo − V_ref| < 0.1 %), mean over events", "s"),
    ("events_not_recovered", "events not recovered", ""),
    ("power_settling_time_mean_s", "DGU power settling (within 2 %), mean over events", "s"),
    ("sc_return_time_mean_s", "SC return (|P_SC| < 0.05 MW), mean over events", "s"),
    ("power_balance_max_W", "power balance residual, max", "W"),
    ("operating_cost", "operating cost ∫ Σ ψ_k I_k² dt", "ψ·A²·s"),
    ("max_slack_V", "largest soft-constraint slack", "V"),
    ("solver_failures", "solver failures (fallback steps)", ""),
)
_SOLVER_KEYS = frozenset({"solve_time_ms", "iterations", "fallbacks"})
_SKIP_KEYS = frozenset({"events", "sharing_ratio_windows"})


def _flat(value: Any, prefix: str) -> list[tuple[str, Any]]:
    if isinstance(value, Mapping):
        return [kv for k, v in value.items() for kv in _flat(v, f"{prefix}.{k}")]
    if isinstance(value, list | tuple):
        return []
    return [(prefix, value)]


def metrics_rows(metrics_by_run: Mapping[str, Mapping[str, Any]]
                 ) -> list[tuple[str, str, list[Any]]]:
    """(quantity, unit, value per run) of every metric of docs/model.md §10.

    Metrics not known here (added later, or ``degradation``) follow, flattened, so none is
    left out.
    """
    runs = list(metrics_by_run.values())
    rows: list[tuple[str, str, list[Any]]] = []
    for key, what, unit in _METRIC_ROWS:
        if any(key in m for m in runs):
            rows.append((what, unit, [m.get(key) for m in runs]))
        if key == "sc_return_time_mean_s":
            pairs: dict[str, None] = {}
            for m in runs:
                pairs.update(dict.fromkeys(m.get("sharing_ratio", {})))
            for pair in pairs:
                rows.append((f"sharing ratio P_{pair.replace('/', ' / P_')}, steady state",
                             "", [m.get("sharing_ratio", {}).get(pair) for m in runs]))
    known = {k for k, _, _ in _METRIC_ROWS} | _SOLVER_KEYS | _SKIP_KEYS | {"sharing_ratio"}
    extra: dict[str, None] = {}
    for m in runs:
        extra.update(dict.fromkeys(k for k in m if k not in known))
    for key in extra:
        flat: dict[str, list[Any]] = {}
        for j, m in enumerate(runs):
            for name, v in _flat(m.get(key), key):
                flat.setdefault(name, [None] * len(runs))[j] = v
        rows += [(name, "", vals) for name, vals in flat.items()]
    return rows


def metrics_html(metrics_by_run: Mapping[str, Mapping[str, Any]],
                 table_id: str | None = None) -> str:
    """The metrics of one or more runs as a table, one column per run."""
    header = ["quantity", "unit", *(metrics_by_run if len(metrics_by_run) > 1 else ["value"])]
    return html_table(header, [(q, u, *v) for q, u, v in metrics_rows(metrics_by_run)],
                      table_id=table_id)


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

    Steps, how each step's input was obtained, wall time per step (median, p95, max),
    iterations.
    """
    header = ["", *results]
    names = list(results)

    def row(what: str, f: Any) -> tuple[Any, ...]:
        return (what, *(f(results[n], metrics_by_run[n]) for n in names))

    def st(key: str) -> Any:
        return lambda r, m: (m.get("solve_time_ms") or {}).get(key) if r.stats else None

    rows = [
        row("controller", lambda r, m: r.controller),
        row("steps simulated", lambda r, m: r.n_steps),
        row("steps with solver statistics", lambda r, m: len(r.stats)),
        *(row(f"steps {s}", (lambda r, m, s=s: r.status_counts()[s] if r.stats else None))
          for s in ("ok", "fallback_shift", "fallback_droop")),
        row("solve time median (ms)", st("median")),
        row("solve time p95 (ms)", st("p95")),
        row("solve time max (ms)", st("max")),
        row("iterations mean", lambda r, m: (m.get("iterations") or {}).get("mean")
            if r.stats else None),
        row("iterations max", lambda r, m: (m.get("iterations") or {}).get("max")
            if r.stats else None),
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


def _status(complete: bool, message: str) -> str:
    cls = "ok" if complete else "bad"
    return f'<span class="status {cls}">{esc(message)}</span>'


def run_status_html(run: Run) -> str:
    """A run's status badge (complete, degraded, incomplete, collapsed) and its reasons."""
    status = run.status.value
    cls = {"complete": "ok", "degraded": "warn"}.get(status, "bad")
    reasons = "".join(f"<li>{esc(r)}</li>" for r in run.status_reasons)
    warnings = "".join(f"<li>warning: {esc(w)}</li>" for w in run.warnings)
    items = f"<ul>{reasons}{warnings}</ul>" if reasons or warnings else ""
    return (f'<span class="status {cls}">{esc(status)}</span> {esc(run.result.message)}'
            + items)


def run_figures(run: Run) -> dict[str, Figure]:
    """The static figures of a run's report: the overview and the load profile."""
    from ..plots.run import plot_load_profile, plot_run

    return {"overview": plot_run(run.result),
            "load_profile": plot_load_profile(run.scenario.profile,
                                              run.scenario.simulation.t_final)}


def run_report_html(run: Run, figures: Mapping[str, Figure] | None = None) -> str:
    """The HTML of :func:`write_run_report`."""
    r, m = run.result, run.metrics
    name = r.controller
    events = event_times(run.scenario)
    figs: Mapping[str, Figure]
    if figures is None:
        figs = run_figures(run) if r.n_steps else {}  # nothing to draw before one step
    else:
        figs = figures
    plots = [plotly_div(plot_voltage_interactive({name: r}, events), "plot-voltage"),
             plotly_div(plot_powers_interactive({name: r}, events), "plot-powers")]
    solver_fig = plot_solver_interactive({name: r})
    solver = solver_html({name: r}, {name: m})
    if solver_fig is not None:
        solver += plotly_div(solver_fig, "plot-solver")
    sections = [
        ("scenario", "Scenario", scenario_html(run.scenario)),
        ("metrics", "Metrics", metrics_html({name: m}, table_id="metrics") + events_html(m)),
        ("timeseries", "Time series", "\n".join(plots)),
    ]
    if figs:
        sections.append(("figures", "Figures", figures_html(figs)))
    sections.append(("solver", "Solver statistics", solver))
    sub = (f"{esc(run.scenario.name)} under {_label(name)}, T_f = "
           f"{run.scenario.simulation.t_final:g} s: {run_status_html(run)}")
    return page(f"shipgrid run: {run.scenario.name} / {name}", sub, sections, plotly=True)


def write_run_report(run: Run, path: str | Path,
                     figures: Mapping[str, Figure] | None = None) -> Path:
    """Write the self-contained HTML report of one run.

    The page holds the scenario, every metric (docs/model.md §10), zoomable Vo/δV and unit-power
    series (the dense output, decimated, when the run has one), the static figures and the
    solver statistics.

    Parameters
    ----------
    run
        The run (:func:`shipgrid.run_scenario`).
    path
        The HTML file to write (its folder is created).
    figures
        Matplotlib figures to embed, by stem; None for :func:`run_figures`.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    text = run_report_html(run, figures)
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
        table += "<h3>CS-II trade-off: the voltage weight Q against the cost saving</h3>"
        table += html_table(["Q", "voltage MAPE (%)", "operating cost", "saving vs CS-I (%)"],
                            [(p["Q"], p["voltage_mape_pct"], p["operating_cost"],
                              p["saving_pct"]) for p in tradeoff])
    plots = [plotly_div(plot_voltage_interactive(results, events), "plot-voltage"),
             plotly_div(plot_powers_interactive(results, events), "plot-powers")]
    solver = solver_html(results, metrics)
    solver_fig = plot_solver_interactive(results)
    if solver_fig is not None:
        solver += plotly_div(solver_fig, "plot-solver")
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
        from ..studies.compare import OVERLAY_STEMS, overlay_figures

        if any(stem not in figs for stem in OVERLAY_STEMS):  # not given as files
            drawn = overlay_figures({n: r.result for n, r in comp.runs.items()})
            figs.update({k: v for k, v in drawn.items() if k not in figs})
    limits = res.get("limits")
    if limits:
        cols = list(limits[0])
        sections.append(("limits", "Ratings, ramp rates and state of charge (paper-limits)",
                         html_table(cols, [[r.get(c) for c in cols] for r in limits])))
    sections.append(("timeseries", "Time series", "\n".join(plots)))
    if figs:
        sections.append(("figures", "Figures", figures_html(figs)))
    sections.append(("solver", "Solver statistics", solver))
    complete = all(r.complete for r in results.values())
    sub = (f"Putri et al., <i>Voltage Restoration in MVDC Shipboard Microgrids with Economic "
           f"Nonlinear Model Predictive Control</i>: primary, CS-I and CS-II on the "
           f"{esc(scenario.name)} scenario. {agree} quantities agree with the paper, "
           f"{differ} differ. "
           + _status(complete, "all runs completed" if complete else "a run ended early"))
    return page("shipgrid reproduce: the paper's case studies", sub, sections, plotly=True)


def write_reproduce_report(res: Mapping[str, Any], path: str | Path,
                           figures: Mapping[str, Figure | str | Path] | None = None, *,
                           scenario: Scenario | None = None) -> Path:
    """Write the self-contained HTML report of ``shipgrid reproduce``.

    Parameters
    ----------
    res
        What :func:`shipgrid.studies.reproduce.reproduce` returns: ``rows`` (the table beside the
        paper), ``runs`` (``primary``, ``cs1``, ``cs2``), ``tradeoff`` and, optionally,
        ``comparison`` (its table and overlay figures are added).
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


def sweep_report_html(results_csv: str | Path,
                      figures: Mapping[str, Figure | str | Path] | Sequence[str | Path] = (),
                      *, title: str | None = None, description: str = "") -> str:
    """The HTML of :func:`write_sweep_report`."""
    csv_path = Path(results_csv)
    with csv_path.open(newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, [])
        rows = [[_csv_cell(c) for c in row] for row in reader]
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
    table = html_table(header, shown, table_id="metrics", cell_classes=classes)
    if len(rows) > len(shown):
        table += (f'<p class="neutral">the first {len(shown)} of {len(rows)} rows; '
                  f"{esc(csv_path.name)} holds them all</p>")
    summary = ", ".join(f"{n} {esc(s)}" for s, n in counts.items()) or "no cell"
    sections = [("metrics", "Results, one row per cell", table)]
    figs = figures_html(figures)
    if figs:
        sections.insert(0, ("figures", "Figures", figs))
    sub = (f"{esc(description)} — " if description else "") + (
        f"{len(rows)} cells ({summary}); table from {esc(csv_path.name)}")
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


def write_sweep_folder_report(out: str | Path, sweep: Any = None, *, fmt: str = "png"
                              ) -> Path:
    """Write ``out/report.html`` for the sweep folder ``out`` (:func:`write_sweep_report`).

    The figures are ``out/figures/*.{fmt}`` as written by :func:`shipgrid.studies.sweep.run_sweep`;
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
        from ..studies.sweep import SweepFolder, results_rows
        from ..studies.sweep.figures import sweep_figures

        folder = SweepFolder(root)
        records = {c.key: rec for c in sweep.cells()
                   if (rec := folder.read_cell(c.key)) is not None}
        figures = sweep_figures(sweep, results_rows(sweep, records))
    else:
        figures = sorted((root / "figures").glob(f"*.{fmt}"))
    return write_sweep_report(root / "results.csv", figures, root / "report.html",
                              title=getattr(sweep, "name", None),
                              description=getattr(sweep, "description", "") or "")


__all__ = [
    "decimate", "event_mask", "html_table", "metrics_rows", "page", "plot_powers_interactive",
    "plot_solver_interactive", "plot_voltage_interactive", "run_figures",
    "write_reproduce_report", "write_run_report", "write_sweep_folder_report",
    "write_sweep_report",
]
