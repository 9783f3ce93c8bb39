"""Run a scenario end to end: build the controller, simulate, compute the metrics."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .controllers.factory import make_controller
from .errors import VoltageCollapseError
from .events import with_sheds
from .metrics import compute_metrics
from .model import GridModel
from .output import write_run
from .results import SimulationResult
from .scenario import Scenario
from .settings import ControllerKind
from .simulate import IntegratorSettings, simulate
from .uncertainty import UncertaintySettings


@dataclass(frozen=True)
class Run:
    """A finished run: the scenario, its result and its metrics."""

    scenario: Scenario
    result: SimulationResult
    metrics: dict[str, Any]

    def summary(self) -> dict[str, Any]:
        """The content of ``summary.json`` (SPEC §5)."""
        return {
            "scenario": self.scenario.name,
            "controller": self.result.controller,
            "complete": self.result.complete,
            "message": self.result.message,
            **self.metrics,
            "shipgrid_version": __version__,
            "config": self.scenario.to_dict(),
        }

    def write(self, out: str | Path) -> Path:
        """Write the run folder (``summary.json``, ``timeseries.csv``) and return it."""
        path = Path(out)
        write_run(path, self.result, self.summary())
        return path


def check_feasible(scenario: Scenario) -> None:
    """Refuse, before the run, a load the grid cannot carry at any admissible input.

    The peak total load of the profile (sheds included) must not exceed the maximum
    transferable power with every δV at its upper bound (δV = 0 under primary control):
    (Σ g_i (V_ref + δV_max))² / (4 Σ g_i), SPEC §1; nor, when every unit has a power rating,
    the sum of the ratings (supercapacitors included: a load above the generators' and
    batteries' ratings alone may still be carried for a while).

    Raises
    ------
    VoltageCollapseError
        Naming the peak, when it occurs, and the limit.
    """
    sim = scenario.simulation
    profile = with_sheds(scenario.profile, scenario.events)
    edges = [0.0, *profile.breakpoints(0.0, sim.t_final), sim.t_final]
    times = np.array(sorted({*edges, *(b - 1e-9 for b in edges if b > 0)}))
    loads = profile.total(times)  # piecewise affine: its peaks are at these instants
    dv = 0.0 if scenario.controller is ControllerKind.PRIMARY else scenario.nmpc.dv_max
    p_max = GridModel(scenario.grid).max_transferable_power(dv)
    over = np.flatnonzero(loads > p_max)
    if over.size:
        k = int(over[0])
        raise VoltageCollapseError(
            f"profile: the load reaches {loads[k] / 1e6:.3f} MW at t = {times[k]:.3f} s, beyond "
            f"the maximum transferable power of this grid, {p_max / 1e6:.3f} MW with "
            f"δV = {dv:g} V: the bus voltage would collapse")
    rated = sum(u.P_max for u in scenario.grid.units)
    over = np.flatnonzero(loads > rated)
    if over.size:
        k = int(over[0])
        raise VoltageCollapseError(
            f"profile: the load reaches {loads[k] / 1e6:.3f} MW at t = {times[k]:.3f} s, beyond "
            f"the sum of the units' power ratings (P_max), {rated / 1e6:.3f} MW: the bus "
            f"voltage would collapse")


def run_scenario(scenario: Scenario, *, progress: Callable[[int, int], None] | None = None,
                 solver_options: dict[str, Any] | None = None,
                 checkpoint: Callable[[Run], object] | None = None) -> Run:
    """Simulate ``scenario`` under its controller and compute every SPEC §4 metric.

    With uncertainty (noise, model error) the nominal run is made too and the degradation
    is reported under ``metrics["degradation"]``.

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

    Raises
    ------
    VoltageCollapseError
        If the profile asks for more than the grid can ever transfer (:func:`check_feasible`).
    """
    check_feasible(scenario)
    result = _simulate(scenario, scenario.uncertainty, progress, solver_options, checkpoint)
    metrics = compute_metrics(result, event_times(scenario))
    if scenario.uncertainty.active:
        nominal = _simulate(scenario, UncertaintySettings(), None, solver_options, None)
        metrics["degradation"] = degradation(metrics, compute_metrics(nominal,
                                                                      event_times(scenario)))
    return Run(scenario, result, metrics)


def event_times(scenario: Scenario) -> tuple[float, ...]:
    """The load and fault event times inside the run (where the metrics measure recovery)."""
    sim = scenario.simulation
    times = set(with_sheds(scenario.profile, scenario.events).breakpoints(0.0, sim.t_final))
    times |= {e.time for e in scenario.events if 0.0 < e.time < sim.t_final}
    return tuple(sorted(times))


def _simulate(scenario: Scenario, unc: UncertaintySettings,
              progress: Callable[[int, int], None] | None,
              solver_options: dict[str, Any] | None,
              checkpoint: Callable[[Run], object] | None) -> SimulationResult:
    sim = scenario.simulation
    ctrl_model = GridModel(unc.controller_grid(scenario.grid))
    controller = make_controller(scenario.controller, ctrl_model, scenario.nmpc, sim.t_s,
                                 solver_options)
    save = None
    if checkpoint is not None:
        def save(partial: SimulationResult) -> None:
            checkpoint(Run(scenario, partial, compute_metrics(partial, event_times(scenario))))
    return simulate(
        scenario.grid, controller, scenario.profile, t_final=sim.t_final, t_s=sim.t_s,
        dense_dt=sim.dense_dt or None,
        integrator=IntegratorSettings(rtol=sim.rtol, atol=sim.atol), events=scenario.events,
        noise=unc.noise(GridModel(scenario.grid)), progress=progress, checkpoint=save,
    )


def degradation(with_unc: dict[str, Any], nominal: dict[str, Any]) -> dict[str, Any]:
    """How much noise and model error cost: the key metrics with, without, and the change."""
    out = {}
    for key in ("voltage_mape_pct", "Vo_min", "operating_cost", "time_outside_1pct_s"):
        a, b = with_unc[key], nominal[key]
        out[key] = {"with_uncertainty": a, "nominal": b, "change": a - b}
    return out
