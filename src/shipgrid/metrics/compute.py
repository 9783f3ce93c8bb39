"""The metrics of docs/model.md §10, computed from a :class:`~shipgrid.results.SimulationResult`.

The voltage figures ``Vo_min``, ``Vo_max``, ``time_outside_1pct_s``, ``time_outside_4pct_s``
and ``voltage_mape_continuous_pct`` are those of the continuous trajectory Vo(t), from the
envelope that the plant integration records (:mod:`shipgrid.envelope`); the same figures at
the samples t_k = k·t_s carry a ``_sampled`` suffix, and ``voltage_mape_pct`` is the paper's
MAPE at the samples (eq. 8). The event metrics (recovery, settling, sharing) use the samples.
What each key means, its label, unit and format: :mod:`shipgrid.metrics.registry`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..arrays import FloatArray
from ..controllers.base import StepStatus
from ..envelope import BANDS
from ..errors import ConfigError
from ..plant.grid import Grid, UnitKind
from ..results import SimulationResult, require_result
from .network import bus_metrics, island_metrics, same_island, sharing_by_topology
from .registry import (
    RATING_TOLERANCE,
    RECOVERY_BAND,
    SC_RETURN_W,
    SETTLING_BAND,
    SHARING_WINDOW,
    SOC_TOLERANCE,
    band_key,
    power_ratio,
)
from .stability import stability_metrics
from .values import Metrics

SETTLING_FLOOR_W = 1e3
"""Smallest settling band (W), so that a unit whose final power is ~0 has a finite band."""


def voltage_mape(result: SimulationResult) -> float:
    """Voltage MAPE, paper eq. 8: (1/N) Σ_{k=1..N} |Vo(k) − V_ref| / V_ref × 100 (%).

    On a network, the mean over the live buses and the samples.
    """
    v = result.bus_voltages[1:] if result.grid.is_network else result.Vo[1:]
    if v.size == 0 or np.all(np.isnan(v)):
        return float("nan")
    return float(np.nanmean(np.abs(v - result.grid.V_ref)) / result.grid.V_ref * 100.0)


def sampled_voltage(result: SimulationResult) -> dict[str, float]:
    """The voltage figures at the samples k = 1..N (as the MAPE).

    ``Vo_min_sampled``, ``Vo_max_sampled`` (V) and ``time_outside_1pct_s_sampled``,
    ``time_outside_4pct_s_sampled`` (s), a sample outside a band counting for t_s. On a
    network, over every live bus: a sample counts when any bus is outside. A run that
    stopped before its first sample has none: NaN extremes, no time outside.
    """
    if not result.n_steps:
        return {"Vo_min_sampled": math.nan, "Vo_max_sampled": math.nan,
                **{band_key(band) + "_sampled": 0.0 for band in BANDS}}
    v = result.bus_voltages[1:]
    dev = np.nanmax(np.abs(v - result.grid.V_ref), axis=1) / result.grid.V_ref
    out = {"Vo_min_sampled": float(np.nanmin(v)), "Vo_max_sampled": float(np.nanmax(v))}
    for band in BANDS:
        out[band_key(band) + "_sampled"] = float(np.count_nonzero(dev > band) * result.t_s)
    return out


def continuous_voltage(result: SimulationResult) -> dict[str, Any]:
    """The voltage figures of the continuous trajectory Vo(t) over [0, t_N].

    From the envelope of :mod:`shipgrid.envelope`: ``Vo_min``, ``Vo_max`` (V) and when they
    occur (``Vo_min_time_s``, ``Vo_max_time_s``); ``time_outside_1pct_s`` and
    ``time_outside_4pct_s``, the measure of {t: |Vo(t) − V_ref| > b·V_ref} (s);
    ``voltage_mape_continuous_pct`` = ∫₀^T |Vo − V_ref| / V_ref dt / T × 100; and
    ``voltage_envelope``: the envelope's grid step (s) and its estimated error (V). All NaN
    (and ``voltage_envelope`` None) for a result without an envelope.
    """
    env = result.envelope
    keys = ("Vo_min", "Vo_max", "Vo_min_time_s", "Vo_max_time_s",
            *(band_key(b) for b in BANDS),
            "voltage_mape_continuous_pct")
    if result.n_steps == 0 or env.n != result.n_steps:
        return {**{k: float("nan") for k in keys}, "voltage_envelope": None}
    v_ref = result.grid.V_ref
    i_min, i_max = int(np.argmin(env.v_min)), int(np.argmax(env.v_max))
    out: dict[str, Any] = {
        "Vo_min": float(env.v_min[i_min]), "Vo_max": float(env.v_max[i_max]),
        "Vo_min_time_s": float(env.t_min[i_min]), "Vo_max_time_s": float(env.t_max[i_max]),
    }
    for j, band in enumerate(BANDS):
        out[band_key(band)] = float(np.sum(env.outside[:, j]))
    out["voltage_mape_continuous_pct"] = float(
        np.sum(env.abs_dev) / (v_ref * result.n_steps * result.t_s) * 100.0)
    out["voltage_envelope"] = {"step_s": env.step, "error_V": float(np.max(env.error_V))}
    return out


def _stays_after(t: FloatArray, ok: NDArray[np.bool_]) -> float | None:
    """First time from which ``ok`` holds through the end of ``t``; None if it never does."""
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0] if bad.size == 0 else t[bad[-1] + 1])


def event_windows(result: SimulationResult, events: Sequence[float]
                  ) -> list[tuple[float, float, np.ndarray]]:
    """(event time, end of its window, sample indices in [event, end]) for each event."""
    t = result.t
    if not events:
        return []
    ends = [*events[1:], float(t[-1])]
    out = []
    for e, end in zip(events, ends, strict=True):
        idx = np.flatnonzero((t >= e - 1e-9) & (t <= end + 1e-9))
        if idx.size >= 2:
            out.append((e, end, idx))
    return out


def _since(t: float | None, event: float) -> float | None:
    """The time t − event, rounded to 1 ns to drop the round-off of k·t_s; None stays None."""
    return None if t is None else round(t - event, 9)


def _per_event(result: SimulationResult, events: Sequence[float]) -> dict[str, Any]:
    t, vo, p = result.t, result.Vo, result.powers
    v_ref = result.grid.V_ref
    res_cols = [i for i, u in enumerate(result.grid.ordered_units) if u.kind.resistive]
    sc_cols = [i for i, u in enumerate(result.grid.ordered_units) if not u.kind.resistive]
    rows = []
    for e, end, idx in event_windows(result, events):
        tw = t[idx]
        rec = _stays_after(tw, np.abs(vo[idx] - v_ref) < RECOVERY_BAND * v_ref)
        settle = []
        for c in res_cols:
            final = p[idx[-1], c]
            band = max(SETTLING_BAND * abs(final), SETTLING_FLOOR_W)
            settle.append(_stays_after(tw, np.abs(p[idx, c] - final) <= band))
        settled = [s for s in settle if s is not None]
        sc_ret: float | None = e
        if sc_cols:
            sc_p = np.abs(p[np.ix_(idx, np.asarray(sc_cols))])
            sc_ret = _stays_after(tw, np.all(sc_p < SC_RETURN_W, 1))
        rows.append({
            "time": e,
            "window_end": end,
            "recovery_time": _since(rec, e),
            "power_settling_time": (None if len(settled) < len(settle)
                                    else _since(max(settled), e)),
            "sc_return_time": _since(sc_ret, e),
        })
    return {"events": rows}


def _mean_defined(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return round(float(np.mean(vals)), 9) if vals else None


def sharing_ratios(result: SimulationResult, events: Sequence[float]) -> dict[str, Any]:
    """Steady-state ratios P_first/P_other within each resistive kind (e.g. SGa/SGb, Ba/Bb).

    Each ratio is the mean over the last :data:`SHARING_WINDOW` seconds before an event (and
    before the end of the run), over the windows where the previous event lies at least that
    far back (a steady window) and both units are connected (a tripped unit shares nothing:
    a window after its trip has no ratio for its pairs). Returns the per-window values and
    their mean (NaN for a pair with no such window).
    """
    t, p = result.t, result.powers
    units = result.grid.ordered_units
    trips = trip_times(result)
    joined = same_island(result)
    pairs = []
    for kind in (UnitKind.GENERATOR, UnitKind.BATTERY):
        cols = [i for i, u in enumerate(units) if u.kind is kind]
        pairs += [(cols[0], c) for c in cols[1:]]
    ends = [*events, float(t[-1]) + result.t_s]
    starts = [0.0, *events]
    windows = []
    for s, e in zip(starts, ends, strict=True):
        if e - s < SHARING_WINDOW - 1e-9:
            continue
        idx = np.flatnonzero((t >= e - SHARING_WINDOW - 1e-9) & (t < e - 1e-9))
        if idx.size == 0:
            continue
        windows.append((e, {f"{units[a].name}/{units[b].name}":
                            power_ratio(np.mean(p[idx, a]), np.mean(p[idx, b]))
                            for a, b in pairs
                            if _connected(trips, units[a].name, units[b].name, e)
                            and joined(a, b, e)}))
    names = [f"{units[a].name}/{units[b].name}" for a, b in pairs]
    mean = {}
    for n in names:
        vals = [w[n] for _, w in windows if n in w and math.isfinite(w[n])]
        mean[n] = float(np.mean(vals)) if vals else float("nan")
    return {"sharing_ratio": mean,
            "sharing_ratio_windows": [{"before": min(e, float(t[-1])), **w} for e, w in windows]}


def trip_times(result: SimulationResult) -> dict[str, float]:
    """When each tripped unit of the run disconnected (s)."""
    return {e["unit"]: float(e["time"]) for e in result.info.get("events", [])
            if e.get("kind") == "trip"}


def _connected(trips: dict[str, float], a: str, b: str, end: float) -> bool:
    """Whether units ``a`` and ``b`` are both connected throughout a window ending at ``end``."""
    return all(trips.get(u, math.inf) >= end - 1e-9 for u in (a, b))


def solver_metrics(result: SimulationResult) -> dict[str, Any]:
    """Per-step solve time (median, p95, max, in ms), iterations, failures and fallbacks.

    And the ``overruns``: the steps whose solve took longer than t_s (their count, the worst
    in ms and when it happened; the first step after a fault includes the controller's
    rebuild). A run without solver statistics (droop, PI) has the same keys, at 0, and a
    count of 0 for every fallback kind.
    """
    if not result.stats:  # no solver (or no step): the same keys, at 0
        return {"solve_time_ms": {"median": 0.0, "p95": 0.0, "max": 0.0},
                "iterations": {"mean": 0.0, "max": 0}, "solver_failures": 0,
                "fallbacks": {s.value: 0 for s in StepStatus if s is not StepStatus.OK},
                "max_slack_V": 0.0, "max_slack_A": 0.0,
                "overruns": {"count": 0, "worst_ms": 0.0, "worst_at_s": None}}
    times = np.array([s.solve_time for s in result.stats]) * 1e3
    over = np.flatnonzero(times > result.t_s * 1e3)
    worst = int(np.argmax(times))
    iters = np.array([s.iterations for s in result.stats])
    counts = result.status_counts()
    fallbacks = {k: v for k, v in counts.items() if k != StepStatus.OK.value}
    return {
        "solve_time_ms": {"median": float(np.median(times)),
                          "p95": float(np.percentile(times, 95)), "max": float(times.max())},
        "iterations": {"mean": float(iters.mean()), "max": int(iters.max())},
        "solver_failures": int(sum(fallbacks.values())),
        "fallbacks": fallbacks,
        "max_slack_V": float(max(s.slack for s in result.stats)),
        "max_slack_A": float(max(s.limit_slack for s in result.stats)),
        "overruns": {"count": int(over.size),
                     "worst_ms": float(times[worst]) if over.size else 0.0,
                     "worst_at_s": float(result.t[worst]) if over.size else None},
    }


RAMP_TOLERANCE = 1e-6
"""Relative margin above a ramp limit before a sampled ramp counts as a violation (the
plant's limiter holds it exactly; this absorbs the integrator's round-off)."""


def energy_delivered(result: SimulationResult) -> FloatArray:
    """Cumulative energy ∫_0^{t_k} Vo·I_k dt (J) each unit delivered, shape (N+1, n_units).

    From the plant's quadrature (trapezoidal rule on the samples if none was recorded).
    """
    if result.energy.shape == (result.n_steps, len(result.unit_names)):
        per_step = result.energy
    else:
        p = result.powers
        per_step = 0.5 * (p[1:] + p[:-1]) * result.t_s
    return np.vstack([np.zeros((1, per_step.shape[1])), np.cumsum(per_step, axis=0)])


def soc_series(result: SimulationResult, limits: Grid | None = None) -> dict[str, FloatArray]:
    """State of charge of every unit that has an energy capacity in ``limits``.

    SOC_k(t_j) = SOC_0 − ∫_0^{t_j} Vo·I_k dt / E_max for the units with an energy capacity in
    ``limits`` (default the run's grid): the lossless store of the model, evaluated from the
    energy the unit delivered in the run.
    """
    grid = limits if limits is not None else result.grid
    energy = energy_delivered(result)
    out = {}
    for k, unit in enumerate(result.grid.ordered_units):
        lim = grid.unit(unit.name)
        if lim.has_soc:
            out[unit.name] = lim.soc0 - energy[:, k] / lim.E_max
    return out


def over_rating(result: SimulationResult, limits: Grid | None = None) -> NDArray[np.bool_]:
    """Whether each unit is above its current or power rating at the samples k = 1..N.

    Above by more than :data:`RATING_TOLERANCE` of the rating: |I_k| > (1 + tol)·I_max or
    |P_k| > (1 + tol)·P_max. Shape (N, n_units), ``grid.ordered_units`` order; ``limits`` as
    in :func:`limit_metrics`.
    """
    grid = limits if limits is not None else result.grid
    names = [u.name for u in result.grid.ordered_units]
    i_max = np.array([grid.unit(n).I_max for n in names])
    p_max = np.array([grid.unit(n).P_max for n in names])
    with np.errstate(invalid="ignore"):  # an unrated unit: |x|/∞ = 0
        return ((np.abs(result.currents[1:]) > (1 + RATING_TOLERANCE) * i_max)
                | (np.abs(result.powers[1:]) > (1 + RATING_TOLERANCE) * p_max))


def limit_metrics(result: SimulationResult, limits: Grid | None = None) -> dict[str, Any]:
    """Energy per unit, and the ramp rates and states of charge against the units' limits.

    Parameters
    ----------
    result
        The run.
    limits
        The grid whose limits the run is measured against; default the run's own grid. A
        run of an unlimited grid measured against a limited one shows what its controller
        would have asked of the real units.

    Returns
    -------
    dict
        ``energy_delivered_MJ`` per unit; ``ramp`` per generator: the largest sampled rate
        V_ref·|I_{k+1} − I_k|/t_s (MW/s, the plant's measure of the ramp, see
        :meth:`~shipgrid.plant.model.GridModel.plant_rhs`) and, for a ramp-limited one, its limit,
        the time above it and the largest excess (%), from the samples while the unit is
        connected (a trip's drop to zero is not a ramp); ``soc`` per storage unit with an
        energy capacity: SOC_k(t) = SOC_0 − ∫ Vo·I_k dt / E_max (the lossless store of the
        model), its minimum, maximum and final value, its bounds, the largest violation
        and the time outside them by more than :data:`SOC_TOLERANCE`; ``rating`` per unit
        with a current (I_max) or power (P_max) rating: the largest |I|/I_max and |P|/P_max
        (%) at the samples k = 1..N and the time above either (:func:`over_rating`).
    """
    grid = limits if limits is not None else result.grid
    units = result.grid.ordered_units
    v_ref, t_s = result.grid.V_ref, result.t_s
    energy = energy_delivered(result)
    trips = trip_times(result)
    ramps: dict[str, Any] = {}
    for k, unit in enumerate(units):
        lim = grid.unit(unit.name)
        if unit.kind is UnitKind.GENERATOR and result.n_steps:
            rate = np.abs(np.diff(result.currents[:, k])) * v_ref / t_s
            if unit.name in trips:  # the disconnection itself is not a ramp
                rate[result.t[1:] >= trips[unit.name] - 1e-9 * t_s] = 0.0
            entry: dict[str, Any] = {"max_MW_per_s": float(rate.max()) * 1e-6}
            if math.isfinite(lim.ramp_max):
                over = rate > lim.ramp_max * (1 + RAMP_TOLERANCE)
                entry.update(limit_MW_per_s=lim.ramp_max * 1e-6,
                             exceeded_s=float(np.count_nonzero(over) * t_s),
                             max_excess_pct=max(0.0, float(rate.max() / lim.ramp_max - 1) * 100))
            ramps[unit.name] = entry
    socs: dict[str, Any] = {}
    for name, soc in soc_series(result, grid).items():
        lim = grid.unit(name)
        low, high = lim.soc_min - soc, soc - lim.soc_max
        socs[name] = {
            "min": float(soc.min()), "max": float(soc.max()), "final": float(soc[-1]),
            "bounds": [lim.soc_min, lim.soc_max],
            "violation": max(0.0, float(low.max()), float(high.max())),
            "outside_s": float(np.count_nonzero((low[1:] > SOC_TOLERANCE)
                                                | (high[1:] > SOC_TOLERANCE)) * t_s),
        }
    ratings: dict[str, Any] = {}
    over = over_rating(result, grid)
    for k, unit in enumerate(units):
        lim = grid.unit(unit.name)
        entry = {}
        for key, rating, values in (("max_current_pct", lim.I_max, result.currents),
                                    ("max_power_pct", lim.P_max, result.powers)):
            if math.isfinite(rating):
                load = np.abs(values[1:, k]) / rating
                entry[key] = float(load.max()) * 100 if load.size else math.nan
        if entry:
            entry["exceeded_s"] = float(np.count_nonzero(over[:, k]) * t_s)
            ratings[unit.name] = entry
    return {"energy_delivered_MJ": {u.name: float(energy[-1, k]) * 1e-6
                                    for k, u in enumerate(units)},
            "ramp": ramps, "soc": socs, "rating": ratings}


def compute_metrics(result: SimulationResult, events: Sequence[float]) -> Metrics:
    """Every metric of docs/model.md §10 for one run.

    Parameters
    ----------
    result
        The run.
    events
        Load-event times (the profile's breakpoints inside the run).

    Returns
    -------
    Metrics
        A read-only mapping with the keys of docs/outputs.md §2, the same for every
        controller: ``voltage_mape_pct`` (at the samples k = 1..N), the continuous-time
        voltage figures of :func:`continuous_voltage` and the sampled ones of
        :func:`sampled_voltage`, per-event recovery / settling / SC return times and their
        means, sharing ratios, ``power_balance_max_W``, ``operating_cost``, solver statistics,
        and the energies, ramp rates and states of charge of :func:`limit_metrics`.

    Raises
    ------
    ConfigError
        If ``result`` is not a :class:`~shipgrid.results.SimulationResult` (a ``Run``: pass
        its ``result``) or ``events`` not a sequence of times (s).
    """
    require_result(result, "compute_metrics")
    try:
        events = [float(e) for e in events]
    except (TypeError, ValueError):
        raise ConfigError(f"compute_metrics: events must be a sequence of times (s), got "
                          f"{events!r}") from None
    events = [e for e in events if result.t[0] < e < result.t[-1]]
    per_event = _per_event(result, events)
    rows = per_event["events"]
    out: dict[str, Any] = {
        "voltage_mape_pct": voltage_mape(result),
        **continuous_voltage(result),
        **sampled_voltage(result),
        "recovery_time_mean_s": _mean_defined([r["recovery_time"] for r in rows]),
        "events_not_recovered": sum(1 for r in rows if r["recovery_time"] is None),
        "power_settling_time_mean_s": _mean_defined([r["power_settling_time"] for r in rows]),
        "sc_return_time_mean_s": _mean_defined([r["sc_return_time"] for r in rows]),
        **sharing_ratios(result, events),
        "sharing_by_topology": sharing_by_topology(result, events),
        "power_balance_max_W": float(np.max(np.abs(result.balance))) if result.n_steps else 0.0,
        "operating_cost": float(np.sum(result.cost)),
        **solver_metrics(result),
        **limit_metrics(result),
        **stability_metrics(result, events),
        "faults": list(result.info.get("faults", [])),
        "plant_integrator": dict(result.info.get("plant_integrator", {})),
        **per_event,
    }
    if result.grid.is_network:
        out.update(buses=bus_metrics(result), islands=island_metrics(result, events))
    return Metrics(out)


def saving_pct(cost: float, reference: float) -> float:
    """Operating-cost saving of a run against a reference run: (1 − cost/reference) × 100.

    Only of two runs that ran to the end: the cost of one that stopped early is of the part
    it ran (the callers give NaN for it).
    """
    if reference == 0 or not math.isfinite(reference):
        return float("nan")
    return (1.0 - cost / reference) * 100.0
