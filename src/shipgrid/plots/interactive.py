"""Zoomable plotly figures of runs: bus voltage and δV, unit powers, solver statistics.

The series are decimated before they are embedded (:func:`decimate`): the dense output of a
20 s run at 1 ms has 20 001 points per signal, more than a plot needs, so each trace keeps
the extremes of every bucket of samples and every sample near a load event.
"""

from __future__ import annotations

import base64
import json
import pkgutil
from collections.abc import Mapping, Sequence
from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from plotly.graph_objects import Figure as PlotlyFigure

    from ..estimation.base import EstimatorRecord
    from ..plant.profiles import LoadProfile
    from ..results import SimulationResult
from ..estimation.base import ESTIMATE_SUFFIX
from ..markup import esc
from ..plant.grid import UnitKind
from ..results import UNIT_COLORS
from .labels import ESTIMATION_TITLE, MW, controller_label, profile_curve

PLOT_BUCKETS = 1000
"""Buckets of the min–max decimation of a zoomable trace (at most two points each)."""


EVENT_WINDOW_S = (0.02, 0.25)
"""Seconds before and after each load event in which every dense sample is kept."""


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


# ---- plotly figures, as the plain dicts plotly.js reads ------------------------------------
# The figures are built as dicts, not through plotly's graph objects: those validate every
# property as it is set, which costs far more than the figure (their first use in a process
# also loads the validators). The dicts are what the graph objects would hold: each
# ``plot_*_interactive`` function wraps its dict in a ``plotly.graph_objects.Figure``, and the
# tests check that the wrapping, which validates, changes nothing.
PlotlyDict = dict[str, Any]
"""A plotly figure as plotly.js reads it: ``{"data": [trace, ...], "layout": {...}}``."""

TEMPLATE = "plotly_white"
"""The plotly template of the figures."""


@cache
def _template_json(name: str) -> str:
    """The JSON of plotly's template ``name``, as plotly ships it."""
    try:
        raw = pkgutil.get_data("plotly", f"package_data/templates/{name}.json")
    except OSError:  # pragma: no cover - a plotly that keeps its templates elsewhere
        raw = None
    if raw is None:  # pragma: no cover - (slower) plotly's own template object
        import plotly.io as pio

        return json.dumps(pio.templates[name].to_plotly_json())
    return raw.decode("utf-8")


def _series(values: NDArray[Any]) -> Any:
    """A series as float32, in plotly.js's base64 typed-array form.

    As plotly writes a numpy array; an empty one as an empty list.
    """
    a = np.ascontiguousarray(values, dtype=np.float32)
    if a.size == 0:
        return []
    return {"dtype": "f4", "bdata": base64.b64encode(a.tobytes()).decode("ascii")}


def _stacked_layout(rows: int, spacing: float, heights: Sequence[float] | None = None,
                    titles: Sequence[str] = ()) -> PlotlyDict:
    """The layout of ``rows`` panels one above the other sharing the time axis.

    What ``plotly.subplots.make_subplots(rows, 1, shared_xaxes=True, vertical_spacing=
    spacing, row_heights=heights, subplot_titles=titles)`` lays out, computed as it does:
    panel r (1 at the top) on x axis ``x<r>`` and y axis ``y<r>``, the upper x axes matching
    the bottom one without tick labels, each title centred above its panel.
    """
    free = 1.0 - spacing * (rows - 1)
    if heights is None:
        h = [free / rows] * rows
    else:
        total = float(sum(heights))
        h = [free * (x / total) for x in heights][::-1]  # bottom panel first
    layout: PlotlyDict = {}
    tops = []
    for r in range(rows):  # r = 0 is the top panel
        below = rows - 1 - r
        y0 = sum(h[:below]) + below * spacing
        # [y0, y0 + height], rounding outside [0, 1] clipped
        domain = [min(max(y0, 0.0), 1.0), min(max(y0 + h[-1 - r], 0.0), 1.0)]
        n = "" if r == 0 else str(r + 1)
        layout[f"xaxis{n}"] = {"anchor": f"y{n}", "domain": [0.0, 1.0]}
        layout[f"yaxis{n}"] = {"anchor": f"x{n}", "domain": domain}
        tops.append(domain[1])
    for r in range(rows - 1):  # the x axes of the upper panels follow the bottom one's
        layout[f"xaxis{'' if r == 0 else r + 1}"].update(matches=f"x{rows}",
                                                         showticklabels=False)
    notes = [{"font": {"size": 16}, "showarrow": False, "text": text, "x": 0.5,
              "xanchor": "center", "xref": "paper", "y": top, "yanchor": "bottom",
              "yref": "paper"} for text, top in zip(titles, tops, strict=False) if text]
    if notes:
        layout["annotations"] = notes
    return layout


def _axis(row: int) -> str:
    """The axis suffix of panel ``row`` (1 at the top): ``""``, ``"2"``, ..."""
    return "" if row == 1 else str(row)


def _line(x: NDArray[Any], y: NDArray[Any], row: int, **props: Any) -> PlotlyDict:
    """A scatter trace of panel ``row`` with the properties ``props`` (name, mode, line...)."""
    n = _axis(row)
    return {"type": "scatter", "x": _series(x), "y": _series(y), **props,
            "xaxis": f"x{n}", "yaxis": f"y{n}"}


def _hline(y: float, line: Mapping[str, Any]) -> PlotlyDict:
    """A horizontal line across the top panel at ``y`` (plotly's ``add_hline``)."""
    return {"line": dict(line), "type": "line", "x0": 0, "x1": 1, "xref": "x domain",
            "y0": y, "y1": y, "yref": "y"}


def _finish(data: list[PlotlyDict], layout: PlotlyDict, height: int,
            title: str) -> PlotlyDict:
    """The figure: ``data`` and ``layout`` with the page's template, title, margins, legend."""
    return {"data": data, "layout": {
        **layout, "title": {"font": {"size": 15}, "text": title, "x": 0.01},
        "template": json.loads(_template_json(TEMPLATE)),
        "margin": {"l": 70, "r": 20, "t": 50, "b": 45},
        "legend": {"orientation": "h", "y": -0.08, "yanchor": "top"},
        "height": height, "hovermode": "x unified"}}


def _html_label(name: str) -> str:
    return controller_label(name, html=True)


def _extremes(r: SimulationResult, name: str, of: str, color: str,
              events: Sequence[float]) -> list[PlotlyDict]:
    """The continuous-time extremes of each sample interval (the summary's envelope), dotted.

    max_{t ∈ [t_k, t_k+1]} V(t) at its time and likewise the min, over the live buses of a
    network: the ringing between the samples that the sampled curve misses. None without an
    envelope.
    """
    env = r.envelope
    if not env.n:
        return []
    out = []
    for side, tt, v in (("max", env.t_max, env.v_max), ("min", env.t_min, env.v_min)):
        ok = np.isfinite(v)
        tx, y = _xy(tt[ok], v[ok], event_mask(tt[ok], events))
        out.append(_line(tx, y, 1, name=f"continuous {side} of {of} between the samples, "
                         f"{_html_label(name)}", mode="lines", legendgroup=name,
                         line={"width": 0.8, "dash": "dot", "color": color}))
    return out


def voltage_figure(results: Mapping[str, SimulationResult],
                   events: Sequence[float] = ()) -> PlotlyDict:
    """The figure of :func:`plot_voltage_interactive`, as a plain dict."""
    first = next(iter(results.values()))
    v_ref = first.grid.V_ref
    data = []
    i = 0
    for name, r in results.items():
        t, x, _ = _trajectory(r)
        where = "samples" if len(t) == len(r.t) else f"every {(t[1] - t[0]) * 1e3:.3g} ms"
        buses = r.model.bus_state_names  # "Vo", or "Vo_<bus>" on a network
        for b, bus in enumerate(buses):
            tx, vo = _xy(t, x[:, b], event_mask(t, events))
            data.append(_line(tx, vo, 1, name=f"{esc(bus)} ({where}), {_html_label(name)}",
                              mode="lines", legendgroup=name,
                              line={"width": 1.4, "color": UNIT_COLORS[i % len(UNIT_COLORS)]}))
            i += 1
        data += _extremes(r, name, "Vo" if len(buses) == 1 else "the buses",
                          UNIT_COLORS[(i - 1) % len(UNIT_COLORS)] if len(buses) == 1
                          else "black", events)
    shapes = [_hline(v_ref, {"dash": "dot", "color": "black", "width": 1})]
    for s in (-1, 1):  # the ±1 % band and the ±4 % limits
        shapes.append(_hline(v_ref * (1 + 0.01 * s), {"dash": "dash", "color": "#999",
                                                       "width": 1}))
        shapes.append(_hline(v_ref * (1 + 0.04 * s), {"dash": "dashdot", "color": "#666",
                                                       "width": 1}))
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
            data.append(_line(t_u, np.append(r.u[:, c], r.u[-1, c]), 2,
                              name=f"{what}, {_html_label(name)}", mode="lines",
                              line={"width": 1.2, "shape": "hv",
                                    "color": UNIT_COLORS[(k + 3) % len(UNIT_COLORS)]}))
            k += 1
    layout = _stacked_layout(2, 0.06, heights=[0.62, 0.38])
    layout["yaxis"]["title"] = {"text": "Vo (V)"}
    layout["yaxis2"]["title"] = {"text": "δV (V)"}
    layout["xaxis2"]["title"] = {"text": "time (s)"}
    layout["shapes"] = shapes
    return _finish(data, layout, 620, "Bus voltage (with its continuous extremes between the "
                                      "samples) and restoration signal (drag to zoom, "
                                      "double-click to reset)")


def powers_figure(results: Mapping[str, SimulationResult],
                  events: Sequence[float] = ()) -> PlotlyDict:
    """The figure of :func:`plot_powers_interactive`, as a plain dict."""
    n = len(results)
    layout = _stacked_layout(n, 0.08 / max(n, 1), titles=[_html_label(k) for k in results])
    data = []
    for row, r in enumerate(results.values(), start=1):
        t, x, loads = _trajectory(r)
        keep = event_mask(t, events)
        p = x[:, r.model.current_slice] * x[:, list(r.model.unit_bus)]  # V_b(k)·I_k
        for i, unit in enumerate(r.unit_names):
            tx, y = _xy(t, p[:, i] * MW, keep)
            data.append(_line(tx, y, row, name=f"P<sub>{esc(unit)}</sub>", legendgroup=unit,
                              showlegend=row == 1, mode="lines",
                              line={"width": 1.2, "color": r.unit_colors[unit]}))
        tx, y = _xy(t, loads.sum(axis=1) * MW, keep)
        data.append(_line(tx, y, row, name="demand P<sub>CPL</sub>+P<sub>PPL</sub>",
                          legendgroup="demand", showlegend=row == 1, mode="lines",
                          line={"width": 1.5, "color": "black", "dash": "dot"}))
        layout[f"yaxis{_axis(row)}"]["title"] = {"text": "MW"}
    layout[f"xaxis{_axis(n)}"]["title"] = {"text": "time (s)"}
    return _finish(data, layout, 260 + 230 * n, "Unit powers and demand")


def solver_figure(results: Mapping[str, SimulationResult]) -> PlotlyDict | None:
    """The figure of :func:`plot_solver_interactive`, as a plain dict (None likewise)."""
    runs = {k: r for k, r in results.items() if r.stats}
    if not runs:
        return None
    data = []
    for i, (name, r) in enumerate(runs.items()):
        t = r.t[:len(r.stats)].astype(np.float32)
        ms = np.array([s.solve_time * 1e3 for s in r.stats], dtype=np.float32)
        it = np.array([s.iterations for s in r.stats], dtype=np.float32)
        colour = UNIT_COLORS[i % len(UNIT_COLORS)]
        data.append(_line(t, ms, 1, name=f"solve time, {_html_label(name)}", mode="lines",
                          line={"width": 1, "color": colour}))
        data.append(_line(t, it, 2, name=f"iterations, {_html_label(name)}", mode="lines",
                          line={"width": 1, "color": colour, "dash": "dot"}))
        bad = np.array([s.status.value != "ok" for s in r.stats])
        if bad.any():
            data.append(_line(t[bad], ms[bad], 1, name=f"fallback, {_html_label(name)}",
                              mode="markers", marker={"symbol": "x", "size": 8,
                                                      "color": "#d62728"}))
    layout = _stacked_layout(2, 0.08)
    layout["yaxis"].update(title={"text": "solve time (ms)"}, type="log")
    layout["yaxis2"]["title"] = {"text": "iterations"}
    layout["xaxis2"]["title"] = {"text": "time (s)"}
    return _finish(data, layout, 480, "Solver: wall time and iterations per step")


def load_figure(profile: LoadProfile, t_final: float) -> PlotlyDict:
    """The load profile: P_CPL, P_PPL and their sum (MW), its steps drawn at their times.

    The profile as the scenario defines it (:func:`~shipgrid.plots.labels.profile_curve`,
    as :func:`~shipgrid.plots.run.plot_load_profile` draws it), not the loads sampled.
    """
    t, d = profile_curve(profile, t_final)
    data = [_line(t, d[:, 0], 1, name="P<sub>CPL</sub>", mode="lines",
                  line={"width": 1.4, "color": UNIT_COLORS[0]}),
            _line(t, d[:, 1], 1, name="P<sub>PPL</sub>", mode="lines",
                  line={"width": 1.4, "color": UNIT_COLORS[1]}),
            _line(t, d.sum(axis=1), 1, name="total", mode="lines",
                  line={"width": 1, "color": "black", "dash": "dash"})]
    layout = _stacked_layout(1, 0.0)
    layout["yaxis"]["title"] = {"text": "power (MW)"}
    layout["xaxis"]["title"] = {"text": "time (s)"}
    return _finish(data, layout, 340, "Load profile, as the scenario defines it (each step at "
                                      "its time)")


def ratings_figure(result: SimulationResult) -> PlotlyDict | None:
    """Unit currents against their ratings and states of charge against their windows.

    Each unit in its colour, at the samples, its rating ±I_max dashed (+I_max only for a
    generator); SOC, at the samples, with its window [soc_min, soc_max] shaded. None when no
    unit has a rating or a state of charge.
    """
    rated = [(i, u) for i, u in enumerate(result.grid.ordered_units) if np.isfinite(u.I_max)]
    socs = result.model.soc_units
    if not rated and not socs:
        return None
    rows = bool(rated) + bool(socs)
    layout = _stacked_layout(rows, 0.1)
    data, shapes = [], []
    if rated:
        for i, u in rated:
            c = result.unit_colors[u.name]
            data.append(_line(result.t, result.currents[:, i] * 1e-3, 1, name=esc(u.name),
                              legendgroup=u.name, mode="lines",
                              line={"width": 1.2, "color": c}))
            for sign in (1, -1) if u.kind is not UnitKind.GENERATOR else (1,):
                shapes.append(_hline(sign * u.I_max * 1e-3,
                                     {"dash": "dash", "color": c, "width": 0.8}))
        layout["yaxis"]["title"] = {"text": "current (kA)"}
    if socs:
        row = rows
        for u in socs:
            c = result.unit_colors[u.name]
            data.append(_line(result.t, result.signal(f"SOC_{u.name}") * 100, row,
                              name=f"SOC {esc(u.name)}", legendgroup=u.name, mode="lines",
                              line={"width": 1.2, "color": c}))
            shapes.append({"fillcolor": c, "opacity": 0.08, "line": {"width": 0},
                           "type": "rect", "x0": 0, "x1": 1, "xref": f"x{_axis(row)} domain",
                           "y0": u.soc_min * 100, "y1": u.soc_max * 100,
                           "yref": f"y{_axis(row)}"})
        layout[f"yaxis{_axis(row)}"]["title"] = {"text": "SOC (%)"}
    layout[f"xaxis{_axis(rows)}"]["title"] = {"text": "time (s)"}
    layout["shapes"] = shapes
    return _finish(data, layout, 200 + 260 * rows,
                   "Unit currents at the samples against their ratings (dashed)"
                   + (" and states of charge at the samples against their windows (shaded)"
                      if socs else ""))


def estimation_figure(result: SimulationResult, estimates: EstimatorRecord) -> PlotlyDict:
    """Every bus's load, the plant's and the estimator's, and the error of its bus voltages.

    At the samples the estimator estimated, from the columns of ``estimation.csv``
    (:meth:`~shipgrid.estimation.base.EstimatorRecord.columns`): top, each bus's load in its
    colour, as the plant drew it just after t_k (solid) and as the estimator has it, the
    forecast's plus p̂ (dashed), each held over its interval (MW); bottom, the estimated
    bus voltage less the plant's, V̂_b − V_b (V).
    """
    cols = estimates.columns(result)
    t = cols["t"]
    data = []
    for b, bus in enumerate(result.grid.bus_names):
        c, name = UNIT_COLORS[b % len(UNIT_COLORS)], f"P_load_{bus}"
        for what, col, dash in (("as the plant drew it", name, "solid"),
                                ("estimated", name + ESTIMATE_SUFFIX, "dash")):
            data.append(_line(t, cols[col] * MW, 1, name=f"load of {esc(bus)}, {what}",
                              legendgroup=bus, mode="lines",
                              line={"width": 1.4, "color": c, "dash": dash, "shape": "hv"}))
    for b, vo in enumerate(result.model.bus_state_names):
        data.append(_line(t, cols[vo + ESTIMATE_SUFFIX] - cols[vo], 2,
                          name=f"{esc(vo)}: estimated − plant's", mode="lines+markers",
                          line={"width": 1.2, "color": UNIT_COLORS[b % len(UNIT_COLORS)]},
                          marker={"size": 3}))
    layout = _stacked_layout(2, 0.08)
    layout["yaxis"]["title"] = {"text": "bus load (MW)"}
    layout["yaxis2"]["title"] = {"text": "estimate − plant (V)"}
    layout["xaxis2"]["title"] = {"text": "time (s)"}
    return _finish(data, layout, 560, ESTIMATION_TITLE)


def plot_voltage_interactive(results: Mapping[str, SimulationResult],
                             events: Sequence[float] = ()) -> PlotlyFigure:
    """Zoomable bus voltage Vo(t) of each run (top) and the restoration signals δV (bottom).

    Vo comes from the dense output when the run has one, else from the samples (each trace's
    name says which); the thin dotted traces are the continuous extremes of each sample
    interval (over the live buses of a network), the figures ``Vo_min`` and ``Vo_max`` of the
    summary come from. The dotted line is V_ref, the dashed ones the ±1 % band
    |Vo − V_ref| ≤ 0.01 V_ref, the dash-dotted ones ±4 %. δV_i is drawn as held on
    [t_k, t_k+1); a run whose inputs are all equal (CS-I, droop) is drawn as one line.
    """
    from plotly.graph_objects import Figure

    return Figure(voltage_figure(results, events))


def plot_powers_interactive(results: Mapping[str, SimulationResult],
                            events: Sequence[float] = ()) -> PlotlyFigure:
    """Zoomable unit powers P_k = Vo·I_k (MW), one panel per run.

    With the demand P_CPL + P_PPL; from the dense output when the run has one.
    """
    from plotly.graph_objects import Figure

    return Figure(powers_figure(results, events))


def plot_solver_interactive(results: Mapping[str, SimulationResult]) -> PlotlyFigure | None:
    """Per-step solve time (ms, log axis) and iterations of the runs that have a solver.

    Fallback steps are marked with a cross. None if no run has solver statistics.
    """
    from plotly.graph_objects import Figure

    spec = solver_figure(results)
    return None if spec is None else Figure(spec)


def magnitude_duration_figure(result: SimulationResult,
                              limits: Sequence[tuple[float, float, float]] = ()
                              ) -> PlotlyDict | None:
    """Magnitude against duration: each bus's longest excursion beyond each recorded band.

    For every bus and band b (docs/compliance.md) the point (longest excursion beyond ±b, b),
    on the continuous trajectory; with ``limits`` ((lower, upper, max_s): an envelope's), each
    limit drawn at (max_s, band) with the durations it allows shaded: a bus's point to the
    right of its limit's mark breaks it. None when the run recorded no excursions.
    """
    if not result.excursions:
        return None
    names = result.model.bus_state_names
    data: list[PlotlyDict] = []
    for k, (name, recorded) in enumerate(zip(names, result.excursions, strict=False)):
        worst: dict[float, float] = {}
        for e in recorded:
            if len(e.start):
                worst[e.band] = max(worst.get(e.band, 0.0), float(e.duration.max()))
        if not worst:
            continue
        bands = sorted(worst)
        data.append({"type": "scatter", "mode": "lines+markers", "name": _html_label(name),
                     "x": [worst[b] for b in bands], "y": [100 * b for b in bands],
                     "line": {"width": 1.2, "color": UNIT_COLORS[k % len(UNIT_COLORS)]}})
    for lower, upper, max_s in limits:
        sides = ((upper, "±"),) if lower == upper else ((upper, "+"), (lower, "−"))
        for band, side in sides:
            data.append({"type": "scatter", "mode": "markers+text", "showlegend": False,
                         "x": [max(max_s, 1e-5)], "y": [100 * band],
                         "text": [f"{side}{100 * band:g} % ≤ {max_s:g} s"],
                         "textposition": "middle right",
                         "marker": {"symbol": "line-ns-open", "size": 18, "color": "#d62728",
                                    "line": {"width": 2}}})
    layout = {"xaxis": {"title": {"text": "longest excursion beyond the band (s), continuous"},
                        "type": "log"},
              "yaxis": {"title": {"text": "band (% of V_ref)"}}}
    return _finish(data, layout, 420, "Magnitude and duration of the excursions, bus by bus"
                   + (" (red: the envelope's limits)" if limits else ""))
