"""Does the run end where it can stay, and does an oscillation grow? (docs/model.md §12).

Two figures, each from something other than the sampled trajectory:

1. **The final operating point.** At the end of the run, the plant's equilibrium under its
   last input u_{N−1} and the loads d(t_N), in its last topology, f(x*, u, d) = 0 (the power
   flow of :meth:`~shipgrid.plant.model.GridModel.operating_point`), and the eigenvalue λ of
   A = ∂f/∂x there with the largest real part, on the states that act on the buses
   (:func:`~shipgrid.plant.modes.least_stable`). Re λ > 0: the point the run ends at cannot
   be held; the mode's frequency |Im λ|/2π and growth rate Re λ name the oscillation.
2. **Growth on the continuous trajectory.** Per sample interval the span of the bus voltage,
   p_k = max V − min V over the interval (the continuous figures of
   :mod:`shipgrid.envelope`, bus by bus, the largest over the live buses), less its net
   change |V(t_{k+1}) − V(t_k)| where an extreme lies at an end of the interval: an interval
   that drifts (a controller raising the bus ahead of a load step) has its extremes at its
   ends and counts only what it swings beyond the drift; an oscillation has them inside and
   counts twice its amplitude. In every stretch
   between load breakpoints and topology changes long enough to judge
   (:data:`MIN_INTERVALS` intervals in its second half, where the stretch's own transient has
   died), the growth rate σ of a least-squares fit log p_k ≈ a + σ t_k over the intervals of
   that second half with a measurable span (above :data:`MEASURABLE` of the floor; at least
   :data:`MIN_INTERVALS` of them). The oscillation grows when the fit explains at least
   :data:`R2` of the variance of log p (exponential growth, not a jump between levels), it
   grows by at least :data:`GROWTH_FACTOR` over that half (σ·T ≥ ln 2) and at the stretch's
   end exceeds :data:`FLOOR_PCT` of V_ref.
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

FLOOR_PCT = 0.1
"""Peak-to-peak voltage below this share of V_ref (%, 12 V at 12 kV) is not an oscillation:
the ripple of a controller's input steps (up to a few volts where it moves ahead of a load
step on ``paper-limits``), or rounding."""

MEASURABLE = 0.1
"""The intervals fitted: those whose span exceeds this share of the floor (an interval that
only drifts has none to measure)."""

R2 = 0.8
"""The fit must explain this share of the variance of log p: the growth is exponential, not a
jump from one level to another (a unit reaching its limit)."""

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
    """p_k: the largest oscillating span (V) over the live buses, per sample interval.

    max V − min V of every bus, less the net change |V(t_{k+1}) − V(t_k)| where an extreme
    lies at an end of the interval (within one envelope grid step: the interval drifts);
    from the continuous figures, empty where none were recorded.
    """
    n = min(result.envelope.n, result.n_steps)  # the intervals that have both ends sampled
    if n == 0:
        return np.zeros(0)
    envelopes = [e.head(n) for e in (result.bus_envelopes or (result.envelope,))]
    v = np.asarray(result.bus_voltages, float)[: n + 1]
    drift = np.nan_to_num(np.abs(np.diff(v, axis=0)))  # a dead bus's samples: NaN
    t = np.asarray(result.t, float)[:n, None]
    edge = envelopes[0].step
    at_end = np.stack([np.minimum(np.minimum(e.t_min - t[:, 0], t[:, 0] + result.t_s - e.t_min),
                                  np.minimum(e.t_max - t[:, 0], t[:, 0] + result.t_s - e.t_max))
                       <= edge for e in envelopes], axis=1)
    spans = np.stack([e.v_max - e.v_min for e in envelopes], axis=1) - np.where(at_end, drift,
                                                                               0.0)
    live = result.bus_live[:n] if len(result.bus_live) else np.ones_like(spans)
    return np.max(np.where(live > 0, spans, 0.0), axis=1)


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
        idx = idx[p[idx] > MEASURABLE * floor]
        if len(idx) < MIN_INTERVALS:
            continue
        tt, lp = t[idx], np.log(p[idx])
        (sigma, icpt), resid, *_ = np.polyfit(tt, lp, 1, full=True)
        span = float(tt[-1] - tt[0])
        total = float(np.sum((lp - lp.mean()) ** 2))
        exponential = total > 0 and 1.0 - float(resid[0] if len(resid) else 0.0) / total >= R2
        if (sigma * span < math.log(GROWTH_FACTOR) or not exponential
                or np.exp(icpt + sigma * tt[-1]) <= floor):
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
