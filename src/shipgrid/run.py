"""Run a scenario end to end: build the controller, simulate, compute the metrics."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import __version__
from .controllers.factory import make_controller
from .metrics import compute_metrics
from .model import GridModel
from .output import write_run
from .results import SimulationResult
from .scenario import Scenario
from .simulate import IntegratorSettings, simulate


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


def run_scenario(scenario: Scenario, *, progress: Callable[[int, int], None] | None = None,
                 solver_options: dict[str, Any] | None = None) -> Run:
    """Simulate ``scenario`` under its controller and compute every SPEC §4 metric.

    Parameters
    ----------
    scenario
        What to run.
    progress
        Called as ``progress(k, N)`` after each step.
    solver_options
        Extra options for the NMPC's solver.
    """
    sim = scenario.simulation
    model = GridModel(scenario.grid)
    controller = make_controller(scenario.controller, model, scenario.nmpc, sim.t_s,
                                 solver_options)
    result = simulate(
        scenario.grid, controller, scenario.profile, t_final=sim.t_final, t_s=sim.t_s,
        dense_dt=sim.dense_dt or None,
        integrator=IntegratorSettings(rtol=sim.rtol, atol=sim.atol), progress=progress,
    )
    events = scenario.profile.breakpoints(0.0, sim.t_final)
    return Run(scenario, result, compute_metrics(result, events))
