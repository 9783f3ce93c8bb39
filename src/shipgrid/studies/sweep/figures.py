"""Figures of a sweep: metric heatmaps (one panel per controller) and the Pareto plot.

Plot functions only read the rows of ``results.csv`` (:func:`shipgrid.studies.sweep.results_rows`)
and return a :class:`matplotlib.figure.Figure` (no pyplot state), as in :mod:`shipgrid.plots.run`.
"""

from __future__ import annotations

import json
import math
import textwrap
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure

from ...metrics import find_metric
from ...plots.run import controller_label
from .paths import get_field
from .spec import CellRole, CellStatus, HeatmapSpec, ParetoSpec, Sweep, Vary


def metric_label(key: str) -> str:
    """The axis and colour-bar label of a metric column: its registry label and unit."""
    spec = find_metric(key)
    return spec.title if spec else key


DEGRADED_MARK = "*"
"""Appended to the value of a heatmap cell whose run is degraded."""


def _wrap(text: str, fig: Figure, fontsize: float) -> str:
    """``text`` broken into lines that fit the width of ``fig`` at ``fontsize`` points."""
    return textwrap.fill(text, width=max(20, int(fig.get_figwidth() * 72 / (0.55 * fontsize))))


def _key(v: Any) -> str:
    return json.dumps(v, sort_keys=True)


def _number(v: Any) -> float:
    """A cell value as a float (NaN for missing or non-numeric)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return math.nan
    return float(v)


def _tick(v: Any, factor: float) -> str:
    if isinstance(v, int | float) and not isinstance(v, bool):
        return f"{v * factor:g}"
    return controller_label(v) if isinstance(v, str) else _key(v)


def _ok_cells(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in rows if r.get("role") == CellRole.CELL.value]


def heatmap_grid(rows: Sequence[Mapping[str, Any]], x: Vary, y: Vary, metric: str,
                 where: Mapping[str, Any] | None = None) -> np.ndarray:
    """The metric over the (y, x) grid of values.

    NaN where a cell is missing, failed, or has no value (e.g. a voltage that never
    recovered).

    Parameters
    ----------
    rows
        Rows of ``results.csv``.
    x, y
        The fields on the axes (their values, in sweep order, index the columns and rows).
    metric
        The metric column.
    where
        Other fields' values a row must have (e.g. ``{"controller": "primary"}``).
    """
    col = {_key(v): j for j, v in enumerate(x.values)}
    row = {_key(v): i for i, v in enumerate(y.values)}
    z = np.full((len(y.values), len(x.values)), np.nan)
    for r in _ok_cells(rows):
        if where and any(_key(r.get(f)) != _key(v) for f, v in where.items()):
            continue
        if r.get("status") != CellStatus.OK.value:
            continue
        i, j = row.get(_key(r.get(y.field))), col.get(_key(r.get(x.field)))
        if i is not None and j is not None:
            z[i, j] = _number(r.get(metric))
    return z


def degraded_grid(rows: Sequence[Mapping[str, Any]], x: Vary, y: Vary,
                  where: Mapping[str, Any] | None = None) -> np.ndarray:
    """Which cells of the grid of :func:`heatmap_grid` ran to the end, degraded.

    They have a status other than complete (``run_status`` degraded).
    """
    col = {_key(v): j for j, v in enumerate(x.values)}
    row = {_key(v): i for i, v in enumerate(y.values)}
    out = np.zeros((len(y.values), len(x.values)), bool)
    for r in rows:
        if where and any(_key(r.get(f)) != _key(v) for f, v in where.items()):
            continue
        i, j = row.get(_key(r.get(y.field))), col.get(_key(r.get(x.field)))
        if i is not None and j is not None and _degraded(r):
            out[i, j] = True
    return out


def _degraded(row: Mapping[str, Any]) -> bool:
    """Whether a results row is of a run with a status other than complete."""
    return row.get("run_status") not in (None, "", "complete")


def _decimals(z: np.ndarray) -> int | None:
    """Decimals that resolve the spread of a panel's values to about three digits.

    None: three significant digits, for a panel whose values are all equal.
    """
    finite = z[np.isfinite(z)]
    spread = float(finite.max() - finite.min()) if finite.size else 0.0
    if spread <= 0:
        return None
    return int(min(6, max(0, 2 - math.floor(math.log10(spread)))))


def _annotate(ax: Axes, z: np.ndarray, norm: Normalize, degraded: np.ndarray) -> None:
    decimals = _decimals(z)
    for (i, j), v in np.ndenumerate(z):
        if math.isfinite(v):
            text = f"{v:.3g}" if decimals is None else f"{v:.{decimals}f}"
            if degraded[i, j]:
                text += DEGRADED_MARK
            bright = norm(v) > 0.6 if norm.vmax != norm.vmin else False
            ax.text(j, i, text, ha="center", va="center", fontsize=7,
                    color="black" if bright else "white")
        else:
            ax.text(j, i, "–", ha="center", va="center", fontsize=8, color="0.3")


def _norm(z: np.ndarray, metric: str) -> Normalize:
    finite = z[np.isfinite(z)]
    if finite.size == 0:
        return Normalize(0.0, 1.0)
    lo, hi = float(finite.min()), float(finite.max())
    spec = find_metric(metric)
    if spec is not None and spec.log_scale and lo > 0 and hi / lo > 30:
        return LogNorm(lo, hi)
    if lo == hi:
        pad = abs(lo) * 1e-6 or 1e-9
        return Normalize(lo - pad, hi + pad)
    return Normalize(lo, hi)


def plot_heatmap(rows: Sequence[Mapping[str, Any]], sweep: Sweep, spec: HeatmapSpec,
                 metric: str) -> Figure:
    """One metric over the x × y grid, one panel per value of ``spec.panels``.

    The panels share one colour scale (logarithmic where the values span more than 30×
    and the registry allows it), so that a colour means the same value in every panel, its
    bright end the bad one (the registry's better direction); every cell is labelled with
    its value, a degraded run's value marked with :data:`DEGRADED_MARK`; "–" marks a
    missing value (a failed cell, or what the registry says a missing value means, e.g. a
    voltage that never came back within 0.1 % for the recovery time). The title and the
    colour bar name the metric by its registry label.
    """
    by_field = {v.field: v for v in sweep.vary}
    x, y = by_field[spec.x], by_field[spec.y]
    panel_values: Sequence[Any] = by_field[spec.panels].values if spec.panels else [None]
    n = len(panel_values)
    fig = Figure(figsize=(1.2 + 3.9 * n, 3.9), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, n, squeeze=False)).ravel()
    spec_m = find_metric(metric)
    # the bad end bright in every heatmap: reversed where a small value is the bad one
    higher = spec_m is not None and spec_m.better == "higher"
    cmap = colormaps["viridis_r" if higher else "viridis"].with_extremes(bad="0.85")
    wheres = [{spec.panels: pv} if spec.panels else None for pv in panel_values]
    grids = [heatmap_grid(rows, x, y, metric, where) for where in wheres]
    norm = _norm(np.concatenate([g.ravel() for g in grids]), metric)
    any_degraded = False
    for ax, pv, where, z in zip(axes, panel_values, wheres, grids, strict=True):
        degraded = degraded_grid(rows, x, y, where)
        any_degraded |= bool(np.any(degraded & np.isfinite(z)))
        im = ax.imshow(np.ma.masked_invalid(z), origin="lower", aspect="auto", cmap=cmap,
                       norm=norm, interpolation="nearest")
        _annotate(ax, z, norm, degraded)
        ax.set_xticks(range(len(x.values)), [_tick(v, x.factor) for v in x.values])
        ax.set_yticks(range(len(y.values)), [_tick(v, y.factor) for v in y.values])
        ax.set_xlabel(x.display)
        ax.set_ylabel(y.display)
        if pv is not None:
            ax.set_title(_tick(pv, 1.0), fontsize=10)
    bar = fig.colorbar(im, ax=list(axes), shrink=0.9)
    bar.set_label(spec_m.brief_title if spec_m else metric)
    fig.suptitle(_wrap(f"{sweep.name}: {metric_label(metric)}", fig, 12))
    notes = [f"–: {spec_m.missing}, or the cell failed"] if spec_m and spec_m.missing else []
    if any_degraded:
        notes.append(f"{DEGRADED_MARK}: a degraded run (its reasons are in results.csv)")
    if notes:
        fig.supxlabel(_wrap("; ".join(notes), fig, 8), fontsize=8,
                      color="0.3")  # laid out below
    return fig


def pareto_front(points: Sequence[tuple[float, float]], maximize_y: bool
                 ) -> list[tuple[float, float]]:
    """The non-dominated points (x minimised; y maximised or minimised), sorted by x."""
    finite = sorted((p for p in points if all(map(math.isfinite, p))),
                    key=lambda p: (p[0], -p[1] if maximize_y else p[1]))
    front: list[tuple[float, float]] = []
    for px, py in finite:
        if not front or (py > front[-1][1] if maximize_y else py < front[-1][1]):
            front.append((px, py))
    return front


def _labelled_series(sweep: Sweep, spec: ParetoSpec, series: Sequence[Any]) -> Any:
    """The series whose points get labels (one, so that labels do not pile up).

    The one at the base scenario's value, else the first.
    """
    if not spec.series:
        return None
    base_value = get_field(sweep.base.to_dict(), spec.series)
    return next((v for v in series if _key(v) == _key(base_value)), series[0])


def plot_pareto(rows: Sequence[Mapping[str, Any]], sweep: Sweep, spec: ParetoSpec) -> Figure:
    """``spec.y`` against ``spec.x`` for every cell, one line per ``spec.series`` value.

    With the non-dominated front (x minimised, y maximised where the registry says higher
    is better, else minimised) and the reference; the points of one series (the base
    scenario's value) are labelled by ``spec.label``; a degraded run's point is ringed. The
    axes are named by the metrics' registry labels.
    """
    by_field = {v.field: v for v in sweep.vary}
    fig = Figure(figsize=(7, 4.6), layout="constrained")
    ax = fig.add_subplot()
    ok = [r for r in _ok_cells(rows) if r.get("status") == CellStatus.OK.value]
    series = by_field[spec.series].values if spec.series else [None]
    label_vary = by_field.get(spec.label)
    labelled = _labelled_series(sweep, spec, series)
    xs_all: list[tuple[float, float]] = []
    degraded: list[tuple[float, float]] = []
    for sv in series:
        pts = [r for r in ok if sv is None or _key(r.get(spec.series)) == _key(sv)]
        if label_vary is not None:
            order = {_key(v): i for i, v in enumerate(label_vary.values)}
            pts.sort(key=lambda r: order.get(_key(r.get(spec.label)), 0))
        xy = [(_number(r.get(spec.x)), _number(r.get(spec.y))) for r in pts]
        xs_all += xy
        degraded += [p for r, p in zip(pts, xy, strict=True) if _degraded(r)]
        name = None if sv is None else f"{by_field[spec.series].display} = " \
                                       f"{_tick(sv, by_field[spec.series].factor)}"
        ax.plot([p[0] for p in xy], [p[1] for p in xy], "o-", ms=5, lw=1, label=name)
        if label_vary is not None and _key(sv) == _key(labelled):
            short = label_vary.label or spec.label.rsplit(".", 1)[-1]
            for r, (px, py) in zip(pts, xy, strict=True):
                if math.isfinite(px) and math.isfinite(py):
                    ax.annotate(f"{short}={_tick(r.get(spec.label), label_vary.factor)}",
                                (px, py), fontsize=7, textcoords="offset points",
                                xytext=(4, 3))
    if degraded:
        ax.plot([p[0] for p in degraded], [p[1] for p in degraded], "o", ms=10, mfc="none",
                mec="tab:red", label="degraded run (reasons in results.csv)")
    y_spec = find_metric(spec.y)
    maximize = y_spec is not None and y_spec.better == "higher"
    front = pareto_front(xs_all, maximize)
    if len(front) > 1:
        ax.plot([p[0] for p in front], [p[1] for p in front], "k--", lw=0.8, alpha=0.6,
                label="non-dominated front")
    ref = next((r for r in rows if r.get("role") == CellRole.REFERENCE.value
                and r.get("status") == CellStatus.OK.value), None)
    if ref is not None:
        rx, ry = _number(ref.get(spec.x)), _number(ref.get(spec.y))
        if math.isfinite(rx) and math.isfinite(ry):
            ctrl = dict(sweep.reference).get("controller", ref.get("controller"))
            name = controller_label(ctrl) if isinstance(ctrl, str) else "reference"
            ax.plot([rx], [ry], "k*", ms=11, label=f"reference: {name}")
    finite_x = [p[0] for p in xs_all if math.isfinite(p[0]) and p[0] > 0]
    if finite_x and max(finite_x) / min(finite_x) > 30:
        ax.set_xscale("log")
    ax.set_xlabel(metric_label(spec.x))
    ax.set_ylabel(metric_label(spec.y))
    ax.grid(True, alpha=0.3, which="both")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    ax.set_title(_wrap(f"{sweep.name}: {metric_label(spec.y)} against {metric_label(spec.x)}",
                       fig, 10), fontsize=10)
    return fig


def sweep_figures(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> dict[str, Figure]:
    """Every figure the sweep's ``[plots]`` asks for, by file stem.

    The stems are ``heatmap_<metric>`` and ``pareto``; none if no cell has finished.
    """
    if not any(r.get("status") == CellStatus.OK.value for r in rows):
        return {}
    figs: dict[str, Figure] = {}
    if sweep.heatmap is not None:
        for metric in sweep.heatmap.metrics:
            figs[f"heatmap_{metric}"] = plot_heatmap(rows, sweep, sweep.heatmap, metric)
    if sweep.pareto is not None:
        figs["pareto"] = plot_pareto(rows, sweep, sweep.pareto)
    return figs
