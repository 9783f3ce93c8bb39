"""Does the run end where it can stay, and does an oscillation grow? (docs/model.md §12).

Two figures, each from something other than the sampled trajectory:

1. **The final operating point.** At the end of the run, the plant's equilibrium under its
   last input u_{N−1} and the loads d(t_N), in its last topology, f(x*, u, d) = 0 (the power
   flow of :meth:`~shipgrid.plant.model.GridModel.operating_point`), and the eigenvalue λ of
   A = ∂f/∂x there with the largest real part, on the states that act on the buses
   (:func:`~shipgrid.plant.modes.least_stable`). Re λ > 0: the point the run ends at cannot
   be held; the mode's frequency |Im λ|/2π and growth rate Re λ name the oscillation.
2. **Growth on the continuous trajectory.** Per sample interval the peak-to-peak bus voltage
   p_k = max Vo − min Vo over the interval (the continuous figures of
   :mod:`shipgrid.envelope`, bus by bus, the largest over the live buses). In every stretch
   between load breakpoints and topology changes long enough to judge
   (:data:`MIN_INTERVALS` intervals in its second half, where the stretch's own transient has
   died), the growth rate σ of a least-squares fit log p_k ≈ a + σ t_k over that second half.
   The oscillation grows when p at the stretch's end exceeds :data:`FLOOR_PCT` of V_ref and
   the fit says it grows by at least :data:`GROWTH_FACTOR` over that half (σ·T ≥ ln 2).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import VoltageCollapseError
from ..plant.modes import least_stable
from ..results import SimulationResult
from .network import topologies

MIN_INTERVALS = 8
"""Sample intervals the second half of a stretch needs for its growth to be judged."""

FLOOR_PCT = 0.01
"""Peak-to-peak voltage below this share of V_ref (%, 1.2 V at 12 kV) is not an oscillation:
the ripple of a controller's input steps, or rounding."""

GROWTH_FACTOR = 2.0
"""A stretch's oscillation grows when the fit says its peak-to-peak grows at least this much
over the stretch's second half."""

UNSTABLE_RATE = 1e-3
"""Re λ above this (1/s: a mode that would double in under 12 minutes) is unstable; below,
the rounding of a zero eigenvalue (an integrator) is not mistaken for growth."""


def final_mode(result: SimulationResult) -> dict[str, Any]:
    """The least stable mode at the run's final operating point (figure 1 of the module).

    Returns
    -------
    dict
        ``time_s``, ``exists`` (False where no equilibrium exists at the final loads: the
        ship cannot carry them), ``frequency_Hz`` (|Im λ|/2π), ``growth_per_s`` (Re λ) and
        ``stable`` (Re λ ≤ :data:`UNSTABLE_RATE`); every entry null for a run without
        samples, the mode's where no equilibrium exists.
    """
    out: dict[str, Any] = dict.fromkeys(("time_s", "exists", "frequency_Hz", "growth_per_s",
                                         "stable"))
    if result.n_steps == 0:
        return out
    model = topologies(result)[-1][1]
    u, d = np.asarray(result.u[-1], float), np.asarray(result.loads[-1], float)
    out.update(time_s=float(result.t[-1]), exists=False, stable=False)
    try:
        x = model.operating_point(d, u)
    except VoltageCollapseError:
        return out
    lam = least_stable(model, x, u, d)
    return {**out, "exists": True, "frequency_Hz": abs(lam.imag) / (2 * math.pi),
            "growth_per_s": lam.real, "stable": bool(lam.real <= UNSTABLE_RATE)}


def peak_to_peak(result: SimulationResult) -> np.ndarray:
    """p_k: the largest peak-to-peak voltage (V) over the live buses on each sample interval.

    From the continuous figures; empty where none were recorded.
    """
    if result.bus_envelopes:
        spans = np.stack([e.v_max - e.v_min for e in result.bus_envelopes], axis=1)
        live = result.bus_live[: len(spans)] if len(result.bus_live) else np.ones_like(spans)
        return np.max(np.where(live > 0, spans, 0.0), axis=1)
    return result.envelope.v_max - result.envelope.v_min


def growing_oscillation(result: SimulationResult, events: Sequence[float]) -> dict[str, Any]:
    """The fastest-growing oscillation of the run's stretches (figure 2 of the module).

    Parameters
    ----------
    result
        The run.
    events
        Its load breakpoints (s); the topology changes are read from the run.

    Returns
    -------
    dict
        For the stretch whose fit grows fastest among those that grow: ``from_s``, ``to_s``
        (the half judged), ``peak_to_peak_start_V`` and ``peak_to_peak_end_V`` (by the fit)
        and ``growth_per_s`` (σ); every entry null where no stretch grows.
    """
    p = peak_to_peak(result)
    none: dict[str, Any] = dict.fromkeys(("from_s", "to_s", "peak_to_peak_start_V",
                                          "peak_to_peak_end_V", "growth_per_s"))
    if len(p) == 0:
        return none
    t = np.asarray(result.t[: len(p)], float)  # each interval by its start
    cuts = sorted({float(t[0]), float(t[-1]) + result.t_s, *events,
                   *(since for since, _ in topologies(result)[1:])})
    floor = FLOOR_PCT / 100 * result.grid.V_ref
    worst: dict[str, Any] | None = None
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        idx = np.flatnonzero((t >= 0.5 * (a + b)) & (t + result.t_s <= b + 1e-9))
        if len(idx) < MIN_INTERVALS or p[idx[-1]] <= floor:
            continue
        tt, lp = t[idx], np.log(np.maximum(p[idx], floor * 1e-6))
        sigma, icpt = np.polyfit(tt, lp, 1)
        span = float(tt[-1] - tt[0])
        if sigma * span < math.log(GROWTH_FACTOR):
            continue
        if worst is None or sigma > worst["growth_per_s"]:
            worst = {"from_s": float(tt[0]), "to_s": float(tt[-1] + result.t_s),
                     "peak_to_peak_start_V": float(np.exp(icpt + sigma * tt[0])),
                     "peak_to_peak_end_V": float(np.exp(icpt + sigma * tt[-1])),
                     "growth_per_s": float(sigma)}
    return none if worst is None else worst


def stability_metrics(result: SimulationResult, events: Sequence[float]) -> dict[str, Any]:
    """``final_mode`` and ``growing_oscillation`` of a run (docs/outputs.md §2)."""
    return {"final_mode": final_mode(result),
            "growing_oscillation": growing_oscillation(result, events)}
