"""The metrics of a network run, per bus and per island (docs/model.md §11.4).

On a grid with buses, ``summary.json`` adds

- ``buses``: for every bus, the continuous-time voltage figures of its own trajectory V_b(t)
  (extremes, time outside ±1 % and ±4 %, mean deviation; from the envelope the plant
  integration records for each bus), its MAPE at the samples, and how long it was dead;
- ``islands``: the islands of the topology at the end of the run (after the last breaker
  event), each with its buses, its units, whether it is live, the load it was carrying, the
  continuous-time voltage figures of its buses since then and the steady-state sharing
  ratios of its resistive units, P_first/P_other, measured in the windows of
  :data:`~shipgrid.metrics.registry.SHARING_WINDOW` before each event after that topology
  took over (and before the end).

Every figure is over the time the bus is live: a dead bus has no voltage to regulate.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..envelope import BANDS
from ..plant.events import Event, EventKind, after
from ..plant.model import GridModel
from ..results import SimulationResult
from .registry import SHARING_WINDOW, band_key, power_ratio


def bus_metrics(result: SimulationResult) -> dict[str, dict[str, Any]]:
    """The voltage figures of every bus (see the module docstring), by bus name."""
    g = result.grid
    v_ref = g.V_ref
    live = result.bus_live.astype(bool) if result.bus_live.size else np.ones(
        (result.n_steps, len(g.bus_names)), bool)
    out: dict[str, dict[str, Any]] = {}
    for b, name in enumerate(g.bus_names):
        row: dict[str, Any] = {"dead_s": float(np.count_nonzero(~live[:, b]) * result.t_s)}
        env = result.bus_envelopes[b] if result.bus_envelopes else None
        on = live[:, b]
        if env is None or env.n != result.n_steps or not on.any():
            row.update({"Vo_min": float("nan"), "Vo_max": float("nan"),
                        **{band_key(x): float("nan") for x in BANDS},
                        "voltage_mape_pct": float("nan"),
                        "voltage_mape_continuous_pct": float("nan")})
            out[name] = row
            continue
        row["Vo_min"] = float(env.v_min[on].min())
        row["Vo_max"] = float(env.v_max[on].max())
        for j, band in enumerate(BANDS):
            row[band_key(band)] = float(env.outside[on, j].sum())
        v = result.bus_voltages[1:, b]
        row["voltage_mape_pct"] = float(np.nanmean(np.abs(v - v_ref)) / v_ref * 100.0)
        row["voltage_mape_continuous_pct"] = float(
            env.abs_dev[on].sum() / (v_ref * np.count_nonzero(on) * result.t_s) * 100.0)
        out[name] = row
    return out


def topologies(result: SimulationResult) -> list[tuple[float, GridModel]]:
    """The plant's topologies over the run: (since when (s), model), in time order.

    The run's first model, then one after each trip and breaker event it applied
    (:func:`~shipgrid.plant.events.after`).
    """
    out = [(float(result.t[0]), result.model)]
    for rec in sorted(result.info.get("events", []), key=lambda e: float(e["time"])):
        if rec.get("kind") in (EventKind.TRIP, EventKind.BREAKER):
            event = Event.from_dict(rec, "events")
            out.append((event.time, after(out[-1][1], event)))
    return out


def same_island(result: SimulationResult) -> Callable[[int, int, float], bool]:
    """A test of whether two units were in one island over a sharing window.

    ``joined(a, b, end)`` for units a, b (``grid.ordered_units`` indices) and the window
    ending at ``end``; always true on a grid without breaker events.
    """
    models = topologies(result)

    def joined(a: int, b: int, end: float) -> bool:
        start = end - SHARING_WINDOW
        for i, (since, m) in enumerate(models):
            until = models[i + 1][0] if i + 1 < len(models) else math.inf
            if until > start + 1e-9 and since < end - 1e-9:
                if m.bus_island[m.unit_bus[a]] != m.bus_island[m.unit_bus[b]]:
                    return False
        return True
    return joined


def island_metrics(result: SimulationResult, events: Sequence[float]) -> list[dict[str, Any]]:
    """The islands of the final topology (see the module docstring)."""
    g = result.grid
    since, model = topologies(result)[-1]
    units = g.ordered_units
    out = []
    for i, buses in enumerate(model.islands):
        members = [k for k, u in enumerate(units) if model.unit_bus[k] in buses]
        ratios = _island_sharing(result, model, buses, since, _run_end(result), events)
        load = result.loads[-1].reshape(-1, 2).sum(axis=1)
        out.append({"buses": [g.bus_names[b] for b in buses],
                    "units": [units[k].name for k in members],
                    "live": bool(model.live_islands[i]),
                    "since_s": since,
                    "load_W": float(sum(load[b] for b in buses)),
                    **_island_voltage(result, buses, since, bool(model.live_islands[i])),
                    "sharing_ratio": ratios})
    return out


def _run_end(result: SimulationResult) -> float:
    """The end of the last sample interval (s): the last window of a run ends there."""
    return float(result.t[-1]) + result.t_s


def _island_sharing(result: SimulationResult, model: GridModel, buses: Sequence[int],
                    since: float, until: float, events: Sequence[float]) -> dict[str, float]:
    """P_first/P_other of an island's connected resistive units, in one topology's time.

    The mean over the steady windows of [since, until]: the last :data:`SHARING_WINDOW`
    seconds before each event and before ``until``, where the previous event (or ``since``)
    lies at least that far back; NaN for a pair with no such window.
    """
    t, p = result.t, result.powers
    units = result.grid.ordered_units
    ends = sorted({e for e in events if since + SHARING_WINDOW - 1e-9 < e < until} | {until})
    starts = [since, *ends[:-1]]
    windows = [np.flatnonzero((t >= e - SHARING_WINDOW - 1e-9) & (t < e - 1e-9))
               for s, e in zip(starts, ends, strict=True) if e - s >= SHARING_WINDOW - 1e-9]
    resistive = [k for k, u in enumerate(units) if model.unit_bus[k] in buses
                 and u.kind.resistive and model.unit_connected[k]]
    ratios: dict[str, float] = {}
    for other in resistive[1:]:
        vals = [power_ratio(np.mean(p[idx, resistive[0]]), np.mean(p[idx, other]))
                for idx in windows if idx.size]
        vals = [v for v in vals if math.isfinite(v)]
        ratios[f"{units[resistive[0]].name}/{units[other].name}"] = (
            float(np.mean(vals)) if vals else float("nan"))
    return ratios


def sharing_by_topology(result: SimulationResult, events: Sequence[float]
                        ) -> list[dict[str, Any]]:
    """The sharing ratios of every topology the run went through, island by island.

    One entry per topology (the run's first, then one after each trip or breaker event; of
    several events at one instant, the topology they leave):
    ``from_s``, ``to_s`` (its time), and per live island its ``buses`` and the
    ``sharing_ratio`` of its connected resistive units, first against each other, in the
    steady windows of that time (:func:`_island_sharing`): the pairs of an intermediate
    topology, which the run's ``sharing_ratio`` (over the windows where a pair shares one
    island) and ``islands`` (the final topology's) leave out.
    """
    models = topologies(result)
    out = []
    for i, (since, model) in enumerate(models):
        until = models[i + 1][0] if i + 1 < len(models) else _run_end(result)
        if until - since <= 1e-9:  # breakers at one instant: the last topology of it holds
            continue
        out.append({"from_s": since, "to_s": min(until, float(result.t[-1])), "islands": [
            {"buses": [result.grid.bus_names[b] for b in buses],
             "sharing_ratio": _island_sharing(result, model, buses, since, until, events)}
            for j, buses in enumerate(model.islands) if model.live_islands[j]]})
    return out


def _island_voltage(result: SimulationResult, buses: Sequence[int], since: float,
                    live: bool) -> dict[str, float]:
    """The continuous-time voltage figures of an island's buses since ``since``.

    ``Vo_min``, ``Vo_max`` (V) of any of its buses, and ``time_outside_1pct_s``,
    ``time_outside_4pct_s`` (s): on each interval the longest time one of its buses spent
    outside, summed (NaN for a dead island or without an envelope).
    """
    envs = [result.bus_envelopes[b] for b in buses] if result.bus_envelopes else []
    keys = ("Vo_min", "Vo_max", *(band_key(x) for x in BANDS))
    if not live or not envs or envs[0].n != result.n_steps:
        return {k: float("nan") for k in keys}
    on = result.t[:-1] >= since - 1e-9 * result.t_s
    if not on.any():
        return {k: float("nan") for k in keys}
    out = {"Vo_min": float(min(e.v_min[on].min() for e in envs)),
           "Vo_max": float(max(e.v_max[on].max() for e in envs))}
    for j, band in enumerate(BANDS):
        out[band_key(band)] = float(np.max([e.outside[on, j] for e in envs], axis=0).sum())
    return out
