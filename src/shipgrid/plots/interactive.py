"""Zoomable plotly figures of runs: bus voltage and δV, unit powers, solver statistics.

The series are decimated before they are embedded (:func:`decimate`): the dense output of a
20 s run at 1 ms has 20 001 points per signal, more than a plot needs, so each trace keeps
the extremes of every bucket of samples and every sample near a load event.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from plotly.graph_objects import Figure as PlotlyFigure

    from ..results import SimulationResult
from ..markup import esc
from ..results import UNIT_COLORS
from .run import MW, controller_label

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




# ---- plotly figures -------------------------------------------------------------------------
def _html_label(name: str) -> str:
    return controller_label(name, html=True)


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
    i = 0
    for name, r in results.items():
        t, x, _ = _trajectory(r)
        for b, bus in enumerate(r.model.bus_state_names):  # "Vo", or "Vo_<bus>" on a network
            tx, vo = _xy(t, x[:, b], event_mask(t, events))
            fig.add_scatter(x=tx, y=vo, name=f"{esc(bus)}, {_html_label(name)}", mode="lines",
                            line={"width": 1.4, "color": UNIT_COLORS[i % len(UNIT_COLORS)]},
                            row=1, col=1)
            i += 1
    fig.add_hline(y=v_ref, line={"dash": "dot", "color": "black", "width": 1}, row=1, col=1)
    for s in (-1, 1):  # the ±1 % band and the ±4 % limits
        fig.add_hline(y=v_ref * (1 + 0.01 * s), line={"dash": "dash", "color": "#999",
                                                        "width": 1}, row=1, col=1)
        fig.add_hline(y=v_ref * (1 + 0.04 * s), line={"dash": "dashdot", "color": "#666",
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
                            name=f"{what}, {_html_label(name)}", mode="lines", line_shape="hv",
                            line={"width": 1.2, "color": UNIT_COLORS[(k + 3) % len(UNIT_COLORS)]},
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
                        subplot_titles=[_html_label(k) for k in results])
    for row, r in enumerate(results.values(), start=1):
        t, x, loads = _trajectory(r)
        keep = event_mask(t, events)
        p = x[:, r.model.current_slice] * x[:, list(r.model.unit_bus)]  # V_b(k)·I_k
        for i, unit in enumerate(r.unit_names):
            tx, y = _xy(t, p[:, i] * MW, keep)
            fig.add_scatter(x=tx, y=y, name=f"P<sub>{esc(unit)}</sub>", legendgroup=unit,
                            showlegend=row == 1, mode="lines",
                            line={"width": 1.2, "color": r.unit_colors[unit]},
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
        colour = UNIT_COLORS[i % len(UNIT_COLORS)]
        fig.add_scatter(x=t, y=ms, name=f"solve time, {_html_label(name)}", mode="lines",
                        line={"width": 1, "color": colour}, row=1, col=1)
        fig.add_scatter(x=t, y=it, name=f"iterations, {_html_label(name)}", mode="lines",
                        line={"width": 1, "color": colour, "dash": "dot"}, row=2, col=1)
        bad = np.array([s.status.value != "ok" for s in r.stats])
        if bad.any():
            fig.add_scatter(x=t[bad], y=ms[bad], name=f"fallback, {_html_label(name)}",
                            mode="markers", marker={"symbol": "x", "size": 8,
                                                    "color": "#d62728"}, row=1, col=1)
    fig.update_yaxes(title_text="solve time (ms)", type="log", row=1, col=1)
    fig.update_yaxes(title_text="iterations", row=2, col=1)
    fig.update_xaxes(title_text="time (s)", row=2, col=1)
    return _plotly_layout(fig, 480, "Solver: wall time and iterations per step")
