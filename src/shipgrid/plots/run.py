"""Figures. Plot functions only read results and return a matplotlib Figure (no pyplot state).

They use :class:`matplotlib.figure.Figure` directly (no pyplot state), so they work
headless and in notebooks alike.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..metrics import metric, saving_key
from ..plant.grid import Grid, UnitKind
from ..plant.profiles import LoadProfile
from ..results import SimulationResult, require_result
from .labels import CENTRAL_CASE, LOCAL_CASE, MW, controller_label, profile_curve


def label(result: SimulationResult) -> str:
    """Legend label of a run."""
    return controller_label(result.controller)


def finish_axes(ax: Axes, ylabel: str, xlabel: bool = True) -> None:
    """Label an axis ``ylabel`` (and time on x, with ``xlabel``) and draw a light grid."""
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel("time (s)")
    ax.grid(True, alpha=0.3)


def voltage_bands(ax: Axes, v_ref: float) -> None:
    """V_ref, the ±1 % band (shaded) and the ±4 % limits (dashed) on a bus-voltage axis."""
    ax.axhline(v_ref, color="k", lw=0.8, ls=":", label="V$_{ref}$")
    ax.axhspan(0.99 * v_ref, 1.01 * v_ref, color="0.85", alpha=0.5, lw=0, label="±1 %")
    for side in (-1, 1):
        ax.axhline(v_ref * (1 + side * 0.04), color="0.4", lw=0.8, ls="--",
                   label="±4 %" if side == 1 else None)


def mark_extremes(ax: Axes, result: SimulationResult, color: str | None = None) -> None:
    """The continuous-time extremes of Vo (``Vo_min``, ``Vo_max`` of the summary), marked.

    They come from the Hermite envelope between the samples (:mod:`shipgrid.envelope`):
    the ringing after a load edge, which the sampled curve misses.
    """
    env = result.envelope
    if not env.n:
        return
    lo, hi = int(np.argmin(env.v_min)), int(np.argmax(env.v_max))
    ax.plot([env.t_min[lo]], [env.v_min[lo]], "v", color=color or "C3", ms=6,
            label=f"continuous min {env.v_min[lo]:.0f} V")
    ax.plot([env.t_max[hi]], [env.v_max[hi]], "^", color=color or "C3", ms=6,
            label=f"continuous max {env.v_max[hi]:.0f} V")


def _stairs(ax: Axes, t: np.ndarray, u: np.ndarray, **kw: object) -> None:
    """Inputs held on [t_k, t_k+1) drawn as steps."""
    ax.step(t, np.append(u, u[-1:], axis=0), where="post", **kw)  # type: ignore[arg-type]


def plot_load_profile(profile: LoadProfile, t_final: float) -> Figure:
    """Load profile: P_CPL, P_PPL and their sum (paper Fig. 'load profile')."""
    fig = Figure(figsize=(7, 3.2), layout="constrained")
    ax = fig.add_subplot()
    t, d = profile_curve(profile, t_final)
    ax.plot(t, d[:, 0], label="P$_{CPL}$")
    ax.plot(t, d[:, 1], label="P$_{PPL}$")
    ax.plot(t, d.sum(1), "k--", lw=1, label="total")
    finish_axes(ax, "power (MW)")
    ax.legend(loc="upper left")
    ax.set_title("Load profile")
    return fig


def plot_power_balance(results: Sequence[SimulationResult]) -> Figure:
    """Total generation Σ P_k against total demand, per run (paper Fig. 'power balance')."""
    fig = Figure(figsize=(7, 3.2), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(results[0].t, results[0].loads.sum(1) * MW, "k", lw=2, alpha=0.4,
            label="demand P$_{CPL}$+P$_{PPL}$")
    for r in results:
        ax.plot(r.t, r.powers.sum(1) * MW, lw=1, label=f"generation, {label(r)}")
    finish_axes(ax, "power (MW)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("Power balance")
    return fig


def plot_voltage(results: Sequence[SimulationResult], inputs_of: SimulationResult,
                 title: str) -> Figure:
    """Bus voltage of each run (a) with the δV of ``inputs_of`` beneath it (b)."""
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax, bx = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    voltage_bands(ax, inputs_of.grid.V_ref)
    for r in results:
        line = ax.plot(r.t, r.Vo, label=label(r))[0]
        mark_extremes(ax, r, line.get_color())
    finish_axes(ax, "Vo (V)", xlabel=False)
    ax.legend(fontsize=8)
    ax.set_title(f"(a) {title}")
    names = inputs_of.model.input_names
    distinct = np.unique(inputs_of.u, axis=1).shape[1] == 1
    cols = [0] if distinct else range(len(names))
    for c in cols:
        lbl = "δV (all units)" if distinct else f"δV$_{{{names[c][3:]}}}$"
        _stairs(bx, inputs_of.t, inputs_of.u[:, c], label=lbl)
    finish_axes(bx, "δV (V)")
    bx.legend(fontsize=8, ncol=4)
    bx.set_title(f"(b) restoration signal, {label(inputs_of)}")
    return fig


def plot_unit_powers(results: Sequence[SimulationResult]) -> Figure:
    """Power of every unit, one panel per unit, runs overlaid (paper Fig. 'DGU powers')."""
    return unit_power_panels([(label(r), r) for r in results])


def unit_power_panels(runs: Sequence[tuple[str, SimulationResult]]) -> Figure:
    """Power of every unit of the first run, one panel per unit, the ``(label, run)`` overlaid."""
    units = runs[0][1].unit_names
    ncol = 2
    nrow = int(np.ceil(len(units) / ncol))
    fig = Figure(figsize=(9, 2.2 * nrow), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrow, ncol, sharex=True)).ravel()
    for i, name in enumerate(units):
        for lbl, r in runs:
            axes[i].plot(r.t, r.powers[:, i] * MW, lw=1, label=lbl)
        finish_axes(axes[i], "MW", xlabel=i >= len(units) - ncol)
        axes[i].set_title(f"P$_{{{name}}}$", fontsize=10)
    for ax in axes[len(units):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7)
    return fig


def plot_sharing(result: SimulationResult, title: str) -> Figure:
    """Power sharing of one run: every unit's power on one axis (paper Figs. 'sharing')."""
    fig = Figure(figsize=(7, 3.5), layout="constrained")
    ax = fig.add_subplot()
    for i, name in enumerate(result.unit_names):
        ax.plot(result.t, result.powers[:, i] * MW, lw=1.2, label=f"P$_{{{name}}}$")
    finish_axes(ax, "power (MW)")
    ax.legend(fontsize=8, ncol=3)
    ax.set_title(title)
    return fig


def plot_transient(results: Sequence[SimulationResult], t0: float, t1: float) -> Figure:
    """Zoom on a fast transient from the dense output: Vo (a) and SC powers (b)."""
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax, bx = fig.subplots(2, 1, sharex=True)
    for r in results:
        d = r.dense
        if d is None:
            t, x = r.t, r.x
        else:
            t, x = d.t, d.x
        sel = (t >= t0) & (t <= t1)
        ax.plot(t[sel], x[sel, 0], label=label(r))
        model = r.model
        for u in r.grid.supercaps:
            col = model.state_names.index(f"I_{u.name}")
            bx.plot(t[sel], x[sel, 0] * x[sel, col] * MW, lw=1,
                    label=f"P$_{{{u.name}}}$, {label(r)}")
    finish_axes(ax, "Vo (V)", xlabel=False)
    ax.legend(fontsize=8)
    ax.set_title(f"(a) bus voltage, {t0:g}–{t1:g} s (dense output)")
    finish_axes(bx, "MW")
    bx.legend(fontsize=7, ncol=2)
    bx.set_title("(b) supercapacitor power")
    return fig


def plot_tradeoff(points: Sequence[Mapping[str, float]]) -> Figure:
    """CS-II trade-off: voltage MAPE against operating-cost saving, one point per Q."""
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.add_subplot()
    mape = [p["voltage_mape_pct"] for p in points]
    saving = [p["saving_pct"] for p in points]
    ax.plot(mape, saving, "o-")
    for p in points:
        ax.annotate(f"Q={p['Q']:g}", (p["voltage_mape_pct"], p["saving_pct"]), fontsize=8,
                    textcoords="offset points", xytext=(4, 4))
    ax.set_xscale("log")
    ax.set_xlabel(metric("voltage_mape_pct").title)
    ax.set_ylabel(metric(saving_key(CENTRAL_CASE)).title)
    ax.grid(True, alpha=0.3, which="both")
    ax.set_title(f"{LOCAL_CASE}: voltage restoration against cost saving (ψ fixed, Q varied)")
    return fig


def plot_limits(runs: Mapping[str, SimulationResult], limits: Grid) -> Figure:
    """Runs against the units' limits (docs/model.md §5).

    Bus voltage (a), generator powers with ramp-limited counterparts (b), and the state of
    charge of every storage unit (c), with its bounds. A run of an unlimited grid is measured
    against ``limits``: its SOC is what its controller would have done to the stores.
    """
    from ..metrics import soc_series

    fig = Figure(figsize=(9, 8), layout="constrained")
    ax, bx, cx = fig.subplots(3, 1, sharex=True, height_ratios=[2, 2, 2])
    ax.axhline(limits.V_ref, color="k", lw=0.8, ls=":")
    gens = [i for i, u in enumerate(limits.ordered_units) if u.kind is UnitKind.GENERATOR]
    styles = ["-", "--", ":", "-."]
    for name, r in runs.items():
        line = ax.plot(r.t, r.Vo, lw=1, label=name)[0]
        for j, i in enumerate(gens):
            bx.plot(r.t, r.powers[:, i] * MW, lw=1, color=line.get_color(),
                    ls=styles[j % len(styles)],
                    label=f"{name}: {limits.ordered_units[i].name}")
        for j, (unit, soc) in enumerate(soc_series(r, limits).items()):
            cx.plot(r.t, soc * 100, lw=1, color=line.get_color(), ls=styles[j % len(styles)],
                    label=f"{name}: {unit}")
    for u in limits.ordered_units:
        if u.has_soc:
            for b in (u.soc_min, u.soc_max):
                cx.axhline(b * 100, color="0.6", lw=0.6, ls=":")
    finish_axes(ax, "Vo (V)", xlabel=False)
    ax.legend(fontsize=7, ncol=3)
    ax.set_title("(a) bus voltage")
    finish_axes(bx, "MW", xlabel=False)
    bx.legend(fontsize=6, ncol=3)
    bx.set_title("(b) generator powers (ramp-limited on the limited grid)")
    finish_axes(cx, "SOC (%)")
    cx.legend(fontsize=6, ncol=4)
    cx.set_title("(c) state of charge (bounds dotted)")
    return fig


def plot_run(result: SimulationResult) -> Figure:
    """Overview of one run.

    Vo, δV, unit powers and, for a grid with energy capacities, the states of charge.

    Raises
    ------
    ConfigError
        If ``result`` is not a :class:`~shipgrid.results.SimulationResult` (a ``Run``: pass
        its ``result``).
    """
    require_result(result, "plot_run")
    socs = result.model.soc_units
    fig = Figure(figsize=(8, 9 if socs else 7), layout="constrained")
    axes = fig.subplots(4 if socs else 3, 1, sharex=True)
    ax, bx, cx = axes[:3]
    voltage_bands(ax, result.grid.V_ref)
    if result.grid.is_network:
        for b, bus in enumerate(result.model.bus_state_names):
            ax.plot(result.t, result.bus_voltages[:, b], lw=1, label=f"{bus} (samples)")
    else:
        ax.plot(result.t, result.Vo, color="k", lw=1, label="Vo (samples)")
    mark_extremes(ax, result)
    finish_axes(ax, "Vo (V)", xlabel=False)
    ax.legend(fontsize=7, ncol=3)
    ax.set_title(f"{label(result)}")
    for c, name in enumerate(result.model.input_names):
        _stairs(bx, result.t, result.u[:, c], label=name, color=result.color(name))
    finish_axes(bx, "δV (V)", xlabel=False)
    bx.legend(fontsize=7, ncol=4)
    for i, name in enumerate(result.unit_names):
        cx.plot(result.t, result.powers[:, i] * MW, lw=1, label=name,
                color=result.unit_colors[name])
    finish_axes(cx, "power (MW)", xlabel=not socs)
    cx.legend(fontsize=7, ncol=3)
    if socs:
        dx = axes[3]
        for unit in socs:
            dx.plot(result.t, result.signal(f"SOC_{unit.name}") * 100, lw=1, label=unit.name,
                    color=result.unit_colors[unit.name])
        finish_axes(dx, "SOC (%)")
        dx.legend(fontsize=7, ncol=4)
    return fig
