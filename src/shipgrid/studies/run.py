"""Run a scenario end to end: build the controller, simulate, compute the metrics."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..controllers.base import Controller
from ..controllers.factory import make_controller
from ..controllers.solvers import solver_summary
from ..errors import VoltageCollapseError
from ..estimation.base import Estimator
from ..estimation.build import estimation_summary, make_observer
from ..estimation.settings import EstimationSettings
from ..excursions import LEVELS
from ..fmi.plant import scenario_plant
from ..loop.measurement import ALL, Measurement
from ..loop.plan import RunPlan
from ..loop.plant import Plant
from ..loop.timing import one_blas_thread
from ..metrics import DEGRADATION_METRICS, compute_metrics
from ..plant.events import EventKind, beyond_the_run, idle_events
from ..plant.grid import Unit
from ..plant.model import GridModel
from ..plant.profiles import LoadProfile
from ..plant.uncertainty import UncertaintySettings
from ..record import Run
from ..results import SimulationResult
from ..scenario import Scenario
from ..settings import ControllerKind
from ..simulate import COLLAPSE_FRACTION, close_loop


def check_feasible(scenario: Scenario, plan: RunPlan | None = None) -> None:
    """Refuse, before the run, a load the grid cannot carry at any admissible input.

    ``plan``: the scenario's plan (:meth:`~shipgrid.scenario.Scenario.plan`) if made already.

    Three rules, each refusing only what must collapse (the run reports the rest):

    1. The total load of the profile (sheds included) must never exceed the maximum
       transferable power with every δV at its upper bound (δV = 0 under primary control):
       (Σ g_i (V_ref + δV_max))² / (4 Σ g_i), docs/model.md §7.
    2. When every connected unit has a rating, the load must never exceed the sum of what
       the ratings let the units deliver (supercapacitors included): the converters deliver
       no more. A unit's is min(P_max, I_max·(V_ref + δV_max)): its bus never holds above
       V_ref + δV_max, so its current rating caps its power there (:func:`deliverable`).
    3. Above the sum of the connected generators' and batteries' deliverable powers (an
       unrated one counts as unlimited), the excess can only come out of capacitors: the
       bus capacitor C_eq (on a network, every bus's C_b) and the supercapacitors' virtual
       droop capacitors C_j. The supercapacitor
       current decays with the time constant R_j·C_j only while the resistive units can
       take the load up; once they are at their ratings the virtual capacitor keeps
       discharging and Vo follows its voltage down, Vo ≈ V_ref − V_C,j, at
       dVo/dt ≈ −ΔP / (Vo Σ C): no steady state exists, the load is bridged only until Vo
       reaches the collapse threshold COLLAPSE_FRACTION·V_ref. So a fixed hold time
       (such as 3·R·C) is not the limit; the capacitors' energy is. Over each stretch of time
       in which the load stays above the sustained limit, the energy asked above it,
       ∫ (P_load − ΣP_max) dt, must not exceed what the capacitors release from their
       highest steady voltage, V_ref + δV_max, to the collapse threshold:
       E_bridge = ½ (Σ_b C_b + Σ_j C_j) ((V_ref + δV_max)² − (COLLAPSE_FRACTION·V_ref)²),
       with a supercapacitor's share capped by its usable energy (soc0 − soc_min)·E_max
       when it has one. For a constant excess ΔP this is a hold time of E_bridge / ΔP.
       The capacitors are taken to recharge fully between such stretches, so that the rule
       stays on the side of running.

    A unit that trips (an event) adds nothing to the ratings from its trip time on.

    Raises
    ------
    VoltageCollapseError
        Naming the peak, when it occurs, and the limit.
    """
    sim = scenario.simulation
    grid = scenario.grid
    profile = (plan or scenario.plan()).profile
    dv = _dv_max(scenario)
    p_max = GridModel(grid).max_transferable_power(dv)
    beyond = _above(profile, sim.t_final, lambda t: p_max, [])
    if beyond:
        s = beyond[0]
        raise VoltageCollapseError(
            f"profile: the load reaches {s.peak / 1e6:.3f} MW at t = {s.t_peak:.3f} s, beyond "
            f"the maximum transferable power of this grid, {p_max / 1e6:.3f} MW with "
            f"δV = {dv:g} V: the bus voltage would collapse")
    trips = {e.unit: e.time for e in scenario.events if e.kind is EventKind.TRIP}

    v_hi = grid.V_ref + dv

    def rated(units: tuple[Unit, ...]) -> Callable[[float], float]:
        return lambda t: sum(deliverable(u, v_hi) for u in units
                             if trips.get(u.name, math.inf) > t)

    cuts = sorted(t for t in trips.values() if 0.0 < t < sim.t_final)
    beyond = _above(profile, sim.t_final, rated(grid.units), cuts)
    if beyond:
        s = beyond[0]
        raise VoltageCollapseError(
            f"profile: the load reaches {s.peak / 1e6:.3f} MW at t = {s.t_peak:.3f} s, beyond "
            f"what the units' ratings let them deliver (P_max, and I_max at "
            f"V_ref + δV_max = {v_hi:g} V), {s.limit / 1e6:.3f} MW: the bus voltage would "
            f"collapse")
    bridge = bridging_energy(scenario)
    beyond = [s for s in _above(profile, sim.t_final, rated(grid.resistive), cuts)
              if s.energy > bridge]
    if beyond:
        s = beyond[0]
        raise VoltageCollapseError(
            f"profile: the load stays above {s.limit / 1e6:.3f} MW, what the generators' "
            f"and batteries' ratings let them deliver, from t = {s.start:.3f} s "
            f"to {s.end:.3f} s (peak {s.peak / 1e6:.3f} MW at t = {s.t_peak:.3f} s): "
            f"{s.energy / 1e6:.3f} MJ above it, beyond the {bridge / 1e6:.3f} MJ that the "
            f"supercapacitors and the bus capacitor can bridge before Vo falls below "
            f"{COLLAPSE_FRACTION:.0%} of V_ref: the bus voltage would collapse")


def deliverable(unit: Unit, v_max: float) -> float:
    """The most power ``unit`` can deliver to a bus at most ``v_max`` (W).

    min(P_max, I_max·v_max); infinite for a unit without ratings.
    """
    return min(unit.P_max, unit.I_max * v_max)


def _dv_max(scenario: Scenario) -> float:
    """The largest restoration signal the scenario's controller can apply (V): 0 for droop."""
    return 0.0 if scenario.controller is ControllerKind.PRIMARY else scenario.nmpc.dv_max


def bridging_energy(scenario: Scenario) -> float:
    """E_bridge of :func:`check_feasible` (J).

    What the bus capacitor and the supercapacitors' droop capacitors release between
    V_ref + δV_max and the collapse threshold, each supercapacitor's share capped by its
    usable stored energy.
    """
    grid = scenario.grid
    v_hi, v_lo = grid.V_ref + _dv_max(scenario), COLLAPSE_FRACTION * grid.V_ref
    span = 0.5 * (v_hi**2 - v_lo**2)
    total = sum(grid.bus_capacitances) * span
    for u in grid.supercaps:
        c = max([u.C or 0.0, *(e.C for e in scenario.events if e.kind is EventKind.DROOP
                               and e.unit == u.name and e.C is not None)])
        share = c * span
        if u.has_soc:
            share = min(share, max(u.soc0 - u.soc_min, 0.0) * u.E_max)
        total += share
    return total


@dataclass(frozen=True)
class _Stretch:
    """A maximal interval [start, end] in which the load exceeds a limit."""

    start: float
    end: float
    peak: float
    t_peak: float
    limit: float
    energy: float
    """∫ (load − limit) dt over the interval (J)."""


def _above(profile: LoadProfile, t_final: float, limit: Callable[[float], float],
           cuts: Sequence[float]) -> list[_Stretch]:
    """The stretches of [0, t_final] where the total load exceeds ``limit(t)``.

    ``limit`` is a step function that changes only at ``cuts``; the result is exact, the
    load being affine between breakpoints.
    """
    edges = sorted({0.0, *profile.breakpoints(0.0, t_final), *cuts, t_final})
    out: list[_Stretch] = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        lim = limit(0.5 * (a + b))
        if not math.isfinite(lim):
            continue
        d0, slope = profile.affine(a, b)
        la, s = float(np.sum(d0)), float(np.sum(slope))
        lb = la + s * (b - a)
        if max(la, lb) <= lim:
            continue
        t0, t1 = a, b
        if s > 0 and la <= lim:
            t0 = a + (lim - la) / s
        elif s < 0 and lb <= lim:
            t1 = a + (lim - la) / s
        v0, v1 = la + s * (t0 - a), la + s * (t1 - a)
        peak, t_peak = (v0, t0) if v0 >= v1 else (v1, t1)
        energy = 0.5 * (v0 + v1 - 2.0 * lim) * (t1 - t0)
        prev = out[-1] if out else None
        if prev is not None and prev.end >= t0 - 1e-12 * max(1.0, t0):
            if peak <= prev.peak:
                peak, t_peak = prev.peak, prev.t_peak
            out[-1] = _Stretch(prev.start, t1, peak, t_peak, min(prev.limit, lim),
                               prev.energy + energy)
        else:
            out.append(_Stretch(t0, t1, peak, t_peak, lim, energy))
    return out


@one_blas_thread()
def run_scenario(scenario: Scenario, *, progress: Callable[[int, int], None] | None = None,
                 solver_options: dict[str, Any] | None = None,
                 checkpoint: Callable[[Run], None] | None = None,
                 controller: Controller | None = None, bands: Sequence[float] = (),
                 plant: Callable[[RunPlan], Plant] | None = None) -> Run:
    """Simulate ``scenario`` under its controller and compute every metric of docs/model.md §10.

    The controller's build and the run keep BLAS on one thread
    (:func:`~shipgrid.loop.timing.one_blas_thread`), so that a run's figures are the same
    whatever the machine's core count.

    With uncertainty (noise, model error, loads off their schedule) the nominal run is made
    too and the degradation is reported under ``metrics["degradation"]``. With an estimator
    the same run without it (the full state measured) is made too, and what the estimator
    did is reported under ``metrics["estimation"]``
    (:func:`~shipgrid.estimation.build.estimation_summary`); its records are the run's
    ``estimates`` (:meth:`~shipgrid.estimation.base.Estimator.record`), its checkpoints' too.

    Parameters
    ----------
    scenario
        What to run.
    progress
        Called as ``progress(k, N)`` after each step.
    solver_options
        Extra options for the NMPC's solver.
    checkpoint
        Called with the partial run every 50 steps (to save what is computed so far).
    controller
        The controller of the run, instead of the one the scenario names (built here): e.g.
        a controller served over the network (:mod:`shipgrid.service`). The nominal run of
        a scenario with uncertainty is made with the scenario's own, in this process.
    bands
        Bands (fractions of V_ref) whose excursions to record beside
        :data:`~shipgrid.excursions.LEVELS`: those of an envelope the run will be judged by.
    plant
        Builds the plant of a run from its plan, instead of the scenario's (its ``[plant]``:
        shipgrid's own model, or its FMU, :func:`~shipgrid.fmi.plant.scenario_plant`): e.g.
        ``functools.partial(FmuPlant, "ship.fmu")`` (:class:`~shipgrid.fmi.plant.FmuPlant`);
        the nominal run of a scenario with uncertainty gets its own.

    Raises
    ------
    VoltageCollapseError
        If the profile asks for more than the grid can ever transfer (:func:`check_feasible`).
    """
    plan = scenario.plan()
    check_feasible(scenario, plan)
    warnings = scenario_warnings(scenario, plan)
    plant = plant or scenario_plant(scenario)
    result, used, observer = _simulate(scenario, plan, scenario.uncertainty, progress,
                                       solver_options, checkpoint, warnings, controller, bands,
                                       plant)
    tic = time.perf_counter()
    metrics = compute_metrics(result, plan.event_times).with_items(
        solver=solver_summary(used))
    result.wall_time.book("output", time.perf_counter() - tic)
    if observer is not None:
        without, _, _ = _simulate(without_estimator(scenario), plan, scenario.uncertainty, None,
                                  solver_options, None, warnings, plant=plant)
        metrics = metrics.with_items(estimation=estimation_summary(
            observer, result, without, plan.event_times))
    if scenario.uncertainty.active:
        nominal, _, _ = _simulate(scenario, plan.on_schedule(), UncertaintySettings(), None,
                                  solver_options, None, warnings, plant=plant)
        metrics = metrics.with_items(degradation=degradation(
            metrics, compute_metrics(nominal, plan.event_times)))
    return Run(scenario, result, metrics, warnings,
               None if observer is None else observer.record())


MODE_PERIODS_PER_SAMPLE = 20.0
"""A sample time longer than this many periods of the bus's fastest oscillatory mode gets a
warning: the controller sees that ringing only as aliased samples."""


def scenario_warnings(scenario: Scenario, plan: RunPlan | None = None) -> tuple[str, ...]:
    """Warnings about the set-up of a scenario, one sentence each.

    ``plan``: the scenario's plan (:meth:`~shipgrid.scenario.Scenario.plan`) if made already.

    - a load that holds for less than one sample between two of its breakpoints (a pulse
      shorter than t_s): the samples may miss it (the continuous figures do not);
    - a sample time longer than :data:`MODE_PERIODS_PER_SAMPLE` periods of the fastest
      oscillatory mode of the bus at the initial operating point;
    - an operating point at t = 0 that is unstable under droop (an eigenvalue of its
      linearisation with a positive real part): the run leaves it at the first disturbance,
      and one that stays there does so only while rounding leaves the state exactly on it;
    - an event that changes nothing (:func:`~shipgrid.plant.events.idle_events`).
    """
    sim = scenario.simulation
    out = []
    plan = plan or scenario.plan()
    profile = plan.forecast_profile
    edges = np.array(sorted({0.0, *profile.breakpoints(0.0, sim.t_final), sim.t_final}))
    gaps = np.diff(edges)
    short = np.flatnonzero(gaps < sim.t_s * (1 - 1e-9))
    if short.size:
        i = int(short[np.argmin(gaps[short])])
        out.append(f"the load holds for only {gaps[i] * 1e3:.3g} ms from t = {edges[i]:.3f} s, "
                   f"less than the sample time t_s = {sim.t_s * 1e3:g} ms: the sampled "
                   f"figures (and the controller) may miss it; the continuous ones do not")
    model, d0 = plan.model, profile.loads(0.0, scenario.grid)
    lam = model.eigenvalues(plan.x0, np.zeros(model.nu), d0)
    if np.max(lam.real) > 0:
        worst = lam[np.argmax(lam.real)]
        out.append(f"the droop operating point at t = 0 is unstable (an eigenvalue of its "
                   f"linearisation has real part {worst.real:.3g} 1/s, "
                   f"{abs(worst.imag) / (2 * np.pi):.0f} Hz): the bus leaves it at the first "
                   f"disturbance, and a run that stays on it does so only while rounding "
                   f"leaves the state exactly there")
    osc = lam[np.abs(lam.imag) > 1e-9]
    if osc.size:
        period = float(2 * np.pi / np.max(np.abs(osc.imag)))
        if sim.t_s > MODE_PERIODS_PER_SAMPLE * period:
            out.append(f"the sample time t_s = {sim.t_s * 1e3:g} ms is "
                       f"{sim.t_s / period:.0f} periods of the bus's fastest mode "
                       f"({1 / period:.0f} Hz): the controller sees its ringing only as "
                       f"aliased samples")
    return (*out, *idle_events(scenario.events, scenario.grid),
            *beyond_the_run(scenario.events, sim.t_final))


def scenario_controller(scenario: Scenario, unc: UncertaintySettings | None = None,
                        solver_options: dict[str, Any] | None = None) -> Controller:
    """The controller ``scenario`` names, on the grid its model sees (model error included)."""
    unc = scenario.uncertainty if unc is None else unc
    return make_controller(scenario.controller, GridModel(unc.controller_grid(scenario.grid)),
                           scenario.nmpc, scenario.simulation.t_s, solver_options)


def scenario_observer(scenario: Scenario, plan: RunPlan,
                      unc: UncertaintySettings | None = None) -> Estimator | None:
    """The ``[estimation]`` estimator of ``scenario`` on its controller's model, or None.

    Built on the grid the controller's model sees (model error included), for the measured
    states of ``[measurement] signals``, its prior the plan's x_0 and loads at t = 0
    (:func:`~shipgrid.estimation.build.make_observer`, which refuses in one line what it
    cannot estimate), for the measurement's delay and the topologies of the plan's events.
    A run in process and the service (:mod:`shipgrid.service`) build it here alike.
    """
    unc = scenario.uncertainty if unc is None else unc
    return make_observer(
        scenario.estimation, GridModel(unc.controller_grid(scenario.grid)),
        scenario.simulation.t_s, scenario.measurement.rows(plan.model.state_names), plan.x0,
        plan.profile.loads(0.0, scenario.grid), elements=scenario.nmpc.elements,
        degree=scenario.nmpc.degree, delay=scenario.measurement.delay, events=plan.events)


def _simulate(scenario: Scenario, plan: RunPlan, unc: UncertaintySettings,
              progress: Callable[[int, int], None] | None,
              solver_options: dict[str, Any] | None,
              checkpoint: Callable[[Run], None] | None,
              warnings: tuple[str, ...] = (),
              controller: Controller | None = None,
              bands: Sequence[float] = (),
              plant: Callable[[RunPlan], Plant] | None = None
              ) -> tuple[SimulationResult, Controller, Estimator | None]:
    if controller is None:
        controller = scenario_controller(scenario, unc, solver_options)
    rows = scenario.measurement.rows(plan.model.state_names)
    observer = scenario_observer(scenario, plan, unc)
    save = None
    if checkpoint is not None:
        def save(partial: SimulationResult) -> None:
            checkpoint(Run(scenario, partial, compute_metrics(partial, plan.event_times),
                           warnings, None if observer is None else observer.record()))
    measurement = Measurement(unc.noise(plan.model), delay=scenario.measurement.delay,
                              rows=None if len(rows) == plan.model.nx else rows)
    return close_loop(
        plan, controller, measurement=measurement, observer=observer, progress=progress,
        checkpoint=save, levels=sorted({*LEVELS, *bands}),
        plant=plant,
    ), controller, observer


def without_estimator(scenario: Scenario) -> Scenario:
    """``scenario`` with the full state measured and no estimator (its reference run)."""
    return replace(scenario, estimation=EstimationSettings(),
                   measurement=replace(scenario.measurement, signals=ALL))


def degradation(with_unc: Mapping[str, Any], nominal: Mapping[str, Any]) -> dict[str, Any]:
    """How much noise and model error cost: the key metrics with, without, and the change.

    The metrics of :data:`~shipgrid.metrics.DEGRADATION_METRICS`.
    """
    out = {}
    for key in DEGRADATION_METRICS:
        a, b = with_unc[key], nominal[key]
        out[key] = {"with_uncertainty": a, "nominal": b, "change": a - b}
    return out
