"""A run's status: whether what it reports can be taken at face value.

A run is

- ``complete`` when it ran to the end and nothing below happened;
- ``degraded`` when it ran to the end but its figures come with a caveat: a controller step
  fell back, a soft constraint of the plans was violated, a solve took longer than t_s, the
  plant's power balance does not close, the continuous bus voltage left the ±4 % band, a
  trip or breaker left a bus without a source (blacked out, its loads shed), the
  estimator diverged (its innovations beyond their χ² bound) or lost sight of a state or
  disturbance after an event (undetectable on the new topology), a unit's
  rating, ramp or state-of-charge window was exceeded, the continuous-time figures are not
  known to :data:`ENVELOPE_TOLERANCE_V`, or (a run over the network) a
  set-point came late or not at all and the plant's fail-safe set δV;
- ``incomplete`` when it stopped early (interrupted, or the integration failed);
- ``collapsed`` when the bus voltage collapsed.

Each caveat is one sentence with its numbers in ``status_reasons``.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from enum import StrEnum
from typing import Any

import numpy as np

from .controllers.base import StepStatus
from .loop.plan import SNAP
from .results import SimulationResult


class RunStatus(StrEnum):
    """How far a run's figures can be trusted (see the module)."""

    COMPLETE = "complete"
    DEGRADED = "degraded"
    INCOMPLETE = "incomplete"
    COLLAPSED = "collapsed"

    @property
    def exit_code(self) -> int:
        """``shipgrid run``'s exit code: 0 complete, 3 degraded, 1 incomplete or collapsed."""
        return {RunStatus.COMPLETE: 0, RunStatus.DEGRADED: 3}.get(self, 1)


NETWORK_MISS = "network: "
"""How a sample's ``solver_status`` begins when the network lost its set-point (the plant's
fail-safe set δV: :mod:`shipgrid.service.remote`)."""

SLACK_TOLERANCE = 0.01
"""Largest soft-constraint violation of a plan (V for the band, A for the limits) still
taken as none: the solvers' tolerances are far below it."""

BALANCE_TOLERANCE_W = 1.0
"""Largest energy-balance residual of an interval (W) still taken as closed: at the default
integrator tolerances it is about a milliwatt."""

ENVELOPE_TOLERANCE_V = 1.0
"""Largest estimated error of the continuous-time voltage figures (V)."""


def assess(result: SimulationResult, metrics: Mapping[str, Any]) -> tuple[RunStatus, list[str]]:
    """The status of a run and the reasons for it, from its result and its metrics.

    Parameters
    ----------
    result
        The run.
    metrics
        Its metrics (:func:`shipgrid.metrics.compute_metrics`).

    Returns
    -------
    status, reasons
        The status, and one sentence with numbers for every caveat found (also for an
        incomplete or collapsed run, after the reason it stopped).
    """
    reasons: list[str] = []
    if not result.complete:
        reasons.append(f"the run stopped early: {result.message}")
    n = len(result.stats)
    # a sample whose set-point the network lost is the plant's fail-safe (its own reason
    # below), not a fallback of the controller
    own = Counter(st.status.value for st in result.stats if st.status is not StepStatus.OK
                  and not st.solver_status.startswith(NETWORK_MISS))
    if own:
        kinds = ", ".join(f"{k} {v}" for k, v in own.items())
        reasons.append(f"{sum(own.values())} of {n} controller steps fell back ({kinds}): the "
                       f"controller's own answer was not applied there")
    for key, what, unit in (("max_slack_V", "the soft voltage band", "V"),
                            ("max_slack_A", "a soft unit limit (rating, ramp or SOC window)",
                             "A")):
        slack = float(metrics.get(key, 0.0))
        if slack > SLACK_TOLERANCE:
            reasons.append(f"the controller's plans violate {what} by up to {slack:.3g} "
                           f"{unit} (tolerance {SLACK_TOLERANCE:g} {unit})"
                           + _before_detection(result, metrics, key, unit))
    over = metrics.get("overruns", {})
    if over.get("count", 0):
        reasons.append(f"{over['count']} of {n} solves took longer than the sample time "
                       f"t_s = {result.t_s * 1e3:g} ms (worst {over['worst_ms']:.1f} ms at "
                       f"t = {over['worst_at_s']:.3f} s)")
    balance = float(metrics.get("power_balance_max_W", 0.0))
    plant = result.info.get("plant_integrator", {})
    if balance > BALANCE_TOLERANCE_W:
        remedy = (f"the plant is an FMU whose quadratures are the {plant['quadratures']}: "
                  f"tighten the FMU's tolerance or the output grid" if "quadratures" in plant
                  else "tighten simulation.rtol/atol")
        reasons.append(f"the plant's power balance does not close: residual up to "
                       f"{balance:.3g} W (tolerance {BALANCE_TOLERANCE_W:g} W; {remedy})")
    if plant.get("output_step_s", 0.0) > plant.get("mode_step_s", math.inf) * (1 + 1e-9):
        reasons.append(f"the continuous figures are at the plant's communication step "
                       f"{plant['output_step_s'] * 1e3:.3g} ms, coarser than the "
                       f"{plant['mode_step_s'] * 1e3:.3g} ms the bus's fastest mode needs: "
                       f"what happens between those points is not seen")
    out4 = metrics.get("time_outside_4pct_s", math.nan)
    if math.isfinite(out4) and out4 > 0:
        reasons.append(f"the bus voltage left the ±4 % band for {out4 * 1e3:.1f} ms in all "
                       f"(continuous Vo {metrics['Vo_min']:.1f}–{metrics['Vo_max']:.1f} V)")
    reasons += (_blackouts(metrics) + _instability(metrics) + _idle(result, metrics)
                + _diverged(metrics) + _undetectable(metrics))
    envelope = metrics.get("voltage_envelope")
    if envelope is None:
        reasons.append("the continuous-time voltage figures are not known (no envelope was "
                       "recorded)")
    elif envelope["error_V"] > ENVELOPE_TOLERANCE_V:
        reasons.append(f"the continuous-time voltage figures are known only to "
                       f"{envelope['error_V']:.3g} V (tolerance {ENVELOPE_TOLERANCE_V:g} V)")
    for name, r in metrics.get("rating", {}).items():
        if r["exceeded_s"] > 0:
            peak = max(r.get("max_current_pct", 0.0), r.get("max_power_pct", 0.0))
            reasons.append(f"{name} ran above its rating for {r['exceeded_s']:.2f} s (up to "
                           f"{peak:.0f} % of it)")
    for name, r in metrics.get("ramp", {}).items():
        if r.get("exceeded_s", 0.0) > 0:
            reasons.append(f"{name} ramped faster than its limit {r['limit_MW_per_s']:.3g} "
                           f"MW/s for {r['exceeded_s']:.2f} s (up to "
                           f"{r['max_MW_per_s']:.3g} MW/s)")
    for name, r in metrics.get("soc", {}).items():
        if r["outside_s"] > 0:
            reasons.append(f"{name}'s state of charge left its window "
                           f"{r['bounds'][0]:g}–{r['bounds'][1]:g} for {r['outside_s']:.2f} s "
                           f"(range {r['min']:.3f}–{r['max']:.3f})")
    network = metrics.get("network")
    if network and network["late"]:
        fs = network["failsafe"]
        causes = Counter(e["cause"] for e in network.get("episodes", ()))
        reasons.append(f"{network['late']} of {network['steps']} set-points came late or not "
                       f"at all over the network ({fs['episodes']} fail-safe episode(s), the "
                       f"longest {fs['longest_s']:.2f} s; held {fs['hold']}, ramped "
                       f"{fs['ramp']}, droop alone {fs['droop']} samples; episodes begun by "
                       + ", ".join(f"{c} ({k})" for c, k in causes.items())
                       + "): the plant's fail-safe, not the controller, set δV there")
    if not result.complete:
        collapsed = result.message.startswith("voltage collapse")
        return (RunStatus.COLLAPSED if collapsed else RunStatus.INCOMPLETE), reasons
    return (RunStatus.DEGRADED if reasons else RunStatus.COMPLETE), reasons


_STEP_SLACK = {"max_slack_V": "slack", "max_slack_A": "limit_slack"}
"""The StepStats field behind each plan-slack metric."""


def _before_detection(result: SimulationResult, metrics: Mapping[str, Any], key: str,
                      unit: str) -> str:
    """Where the plans' slack ``key`` was taken while a fault was not yet detected.

    Between a fault (``faults[].time``) and its detection (``detected_at``; the end of the
    run if never) the controller plans on the grid before the fault: a bus that has gone
    dead is still in its model, and its plan needs the slack to reach the band from 0 V. The
    clause says how many of the violating steps fall there and the largest slack inside and
    outside those windows; empty if none does. A time within ``SNAP``·t_s of a sample is on
    it, as ``simulate`` applies the event and tells the controller.
    """
    snap = SNAP * result.t_s
    slacks = [getattr(st, _STEP_SLACK[key]) for st in result.stats]
    stale = [any(f["time"] - snap <= t < (math.inf if f.get("detected_at") is None
                                          else f["detected_at"]) - snap
                 for f in metrics.get("faults", ()))
             for t in result.t[:len(slacks)]]
    inside = [v for v, s in zip(slacks, stale, strict=True) if s and v > SLACK_TOLERANCE]
    if not inside:
        return ""
    outside = max((v for v, s in zip(slacks, stale, strict=True) if not s), default=0.0)
    count = sum(v > SLACK_TOLERANCE for v in slacks)
    return (f"; of the steps with a violation, {len(inside)} of {count} fall between a fault "
            f"and its detection, when the controller still planned on the grid before it (up "
            f"to {max(inside):.3g} {unit} there, {outside:.3g} {unit} elsewhere)")


IDLE_DEVIATION_PCT = 0.1
"""A controller whose input is zero at every step while the continuous voltage MAPE exceeds
this (%) did nothing where it had something to do."""

IDLE_INPUT_V = 1e-6
"""An input no larger than this (V, a microvolt) is zero: a solver's rounding, not an act."""


def _idle(result: SimulationResult, metrics: Mapping[str, Any]) -> list[str]:
    """Why a controller that never moved its input left the bus to droop, if it did."""
    if (result.controller == "primary" or result.u.size == 0
            or np.any(np.abs(result.u) > IDLE_INPUT_V)):
        return []
    mape = float(metrics.get("voltage_mape_continuous_pct", math.nan))
    if not mape > IDLE_DEVIATION_PCT:
        return []
    return [f"the controller held δV = 0 (within {IDLE_INPUT_V:g} V) at every one of its "
            f"{len(result.u)} steps while the "
            f"bus was on average {mape:.3g} % from V_ref (continuous MAPE; tolerance "
            f"{IDLE_DEVIATION_PCT:g} %): it never acted, and the run is droop's"]


def _diverged(metrics: Mapping[str, Any]) -> list[str]:
    """Why the estimator's figures cannot be trusted, if its innovation test failed."""
    test = (metrics.get("estimation") or {}).get("innovation") or {}
    if not test.get("diverged"):
        return []
    return [f"the estimator diverged: its normalised innovation squared over "
            f"{test['window']} samples exceeded the χ² bound {test['bound']:.3g} in "
            f"{test['exceeded']} of {test['windows']} windows (first at t = "
            f"{test['first_at_s']:.3f} s, worst {test['worst']:.3g}): its model does not "
            f"explain the measurements"]


def _undetectable(metrics: Mapping[str, Any]) -> list[str]:
    """What the estimator could no longer see after an event, one sentence per loss."""
    out = []
    for lost in (metrics.get("estimation") or {}).get("undetectable", ()):
        e = lost["event"]
        what = {"trip": f"the trip of {e.get('unit')}", "droop": f"the droop change of "
                f"{e.get('unit')}", "breaker": f"the breaker of {e.get('line')} "
                f"{'closing' if e.get('closed') else 'opening'}"}[e["kind"]]
        out.append(f"after {what} at t = {e['time']:.3f} s (told at t = {lost['t']:.3f} s) "
                   f"{lost['undetectable']} is undetectable on the new topology: no measured "
                   f"signal corrects its estimate (measure it, or a signal it moves)")
    return out


def _instability(metrics: Mapping[str, Any]) -> list[str]:
    """Why the run ends where it cannot stay, or an oscillation grows (docs/model.md §12)."""
    out = []
    mode = metrics.get("final_mode") or {}
    if mode.get("exists") is False:
        out.append(f"the plant has no operating point at the end of the run (t = "
                   f"{mode['time_s']:.3f} s) under its last input and loads: it cannot carry "
                   f"them")
    elif mode.get("stable") is False:
        rate, freq = mode["growth_per_s"], mode["frequency_Hz"]
        out.append(f"the operating point at the end of the run (t = {mode['time_s']:.3f} s) is "
                   f"unstable: a mode of {freq:.1f} Hz grows at {rate:.3g} 1/s (its amplitude "
                   f"doubles every {math.log(2) / rate:.3g} s)")
    osc = metrics.get("growing_oscillation") or {}
    if osc.get("growth_per_s") is not None:
        out.append(f"an oscillation grows on the continuous trajectory over "
                   f"{osc['from_s']:.2f}–{osc['to_s']:.2f} s: peak to peak "
                   f"{osc['peak_to_peak_start_V']:.3g} → {osc['peak_to_peak_end_V']:.3g} V "
                   f"(growth rate {osc['growth_per_s']:.3g} 1/s)")
    return out


def _blackouts(metrics: Mapping[str, Any]) -> list[str]:
    """One sentence per event that left buses without a source (``faults[].blackout``)."""
    out = []
    buses = metrics.get("buses", {})
    for fault in metrics.get("faults", ()):
        dark = fault.get("blackout")
        if not dark:
            continue
        what = (f"the breaker of {fault['line']} opened" if fault.get("line")
                else f"{fault.get('unit') or 'a unit'} tripped")
        dead = ", ".join(f"{b} (dead {buses[b]['dead_s']:.2f} s)" if b in buses else b
                         for b in dark["buses"])
        out.append(f"at t = {fault['time']:.3f} s {what} and left {dead} without a source: "
                   f"blacked out, {dark['shed_W'] / 1e6:.3g} MW of load shed; the ship's "
                   f"voltage figures leave a dead bus out")
    return out


def status_lines(status: str, reasons: Sequence[str]) -> list[str]:
    """The status line of a run and, indented, its reasons (as ``shipgrid run`` prints them)."""
    head = f"status: {status.upper()}" if status != "complete" else "status: complete"
    return [head, *(f"  - {r}" for r in reasons)]
