"""Overlay figures of several runs of one scenario: bus voltage, δV and unit powers."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from ..results import SimulationResult
from .labels import MW, OVERLAY_STEMS
from .run import finish_axes, unit_power_panels

# ---- figures -------------------------------------------------------------------------------

def overlay_figures(results: Mapping[str, SimulationResult]) -> dict[str, Figure]:
    """The three overlay figures, by file stem (:data:`OVERLAY_STEMS`)."""
    plots = (plot_voltage_overlay, plot_input_overlay, plot_power_overlay)
    return {stem: plot(results) for stem, plot in zip(OVERLAY_STEMS, plots, strict=True)}



def plot_voltage_overlay(results: Mapping[str, SimulationResult]) -> Figure:
    """Bus voltage of every controller (a) above the load (b).

    On a network, the voltage of the bus farthest from V_ref at each sample
    (:attr:`~shipgrid.results.SimulationResult.Vo`).
    """
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    ax, bx = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1.3])
    first = next(iter(results.values()))
    v_ref = first.grid.V_ref
    ax.axhline(v_ref, color="k", lw=0.8, ls=":", label="V$_{ref}$")
    ax.axhspan(0.99 * v_ref, 1.01 * v_ref, color="0.9", zorder=0, label="±1 %")
    for name, r in results.items():
        ax.plot(r.t, r.Vo, lw=1.1, label=name)
    finish_axes(ax, "Vo (V)", xlabel=False)
    ax.legend(fontsize=8, ncol=2)
    ax.set_title("(a) bus voltage at the samples" + (
        ": at each sample the bus farthest from V$_{ref}$" if first.grid.is_network else ""))
    bx.plot(first.t, first.loads.sum(1) * MW, "k", lw=1.2, label="P$_{CPL}$+P$_{PPL}$")
    finish_axes(bx, "load (MW)")
    bx.set_title("(b) load at the samples")
    return fig


def plot_input_overlay(results: Mapping[str, SimulationResult]) -> Figure:
    """Restoration signal δV_i of every controller, one panel per resistive unit."""
    first = next(iter(results.values()))
    names = first.model.input_names
    ncol = 2
    nrow = int(np.ceil(len(names) / ncol))
    fig = Figure(figsize=(9, 2.4 * nrow), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrow, ncol, sharex=True, sharey=True)).ravel()
    for i, inp in enumerate(names):
        for name, r in results.items():
            if r.n_steps:
                axes[i].step(r.t, np.append(r.u[:, i], r.u[-1:, i]), where="post", lw=1,
                             label=name)
        finish_axes(axes[i], "δV (V)", xlabel=i >= len(names) - ncol)
        axes[i].set_title(f"δV$_{{{inp[3:]}}}$", fontsize=10)
    for ax in axes[len(names):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7)
    return fig


def plot_power_overlay(results: Mapping[str, SimulationResult]) -> Figure:
    """Power of every unit, one panel per unit, controllers overlaid."""
    return unit_power_panels(list(results.items()))
