"""shipgrid: MVDC shipboard microgrid simulation with nonlinear and economic MPC.

Quick start::

    import shipgrid as sg

    scenario = sg.paper_scenario()
    run = sg.run_scenario(scenario.with_controller("nmpc-central"))
    print(run.metrics["voltage_mape_pct"])
    run.result.to_pandas()

The names that need matplotlib (:func:`plot_run`) are imported on first use (PEP 562), so
that ``import shipgrid`` and the command line load the plotting library only to draw.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .controllers import Action, Controller, Preview, PrimaryControl, StepStats, StepStatus
from .controllers.allocation import Mode
from .controllers.linear_mpc import LinearMPC
from .controllers.nmpc import NMPC
from .controllers.pi import PIControl
from .controllers.settings import NMPCSettings
from .errors import ConfigError, ShipgridError, SolverError, VoltageCollapseError
from .metrics import Metrics, MetricSpec, compute_metrics, metric
from .plant.events import Event, EventKind
from .plant.grid import Grid, Unit, UnitKind
from .plant.model import GridModel
from .plant.paper import paper_grid, paper_limits_grid
from .plant.profiles import LoadProfile, paper_profile
from .plant.signals import Constant, Pulse, PulseTrain, Ramp, Step, Table
from .plant.uncertainty import UncertaintySettings
from .record import Run
from .report import notebook as _notebook  # noqa: F401 - registers the notebook views
from .results import SimulationResult
from .scenario import Scenario, load_scenario, paper_scenario
from .settings import ControllerKind, SimulationSettings
from .simulate import simulate
from .status import RunStatus
from .studies.run import run_scenario
from .version import __version__

if TYPE_CHECKING:
    from .plots.run import plot_run

_LAZY = {"plot_run": ".plots.run"}
"""The public names imported on first use, by the module that defines them."""


def __getattr__(name: str) -> Any:
    """The public name ``name`` of :data:`_LAZY`, imported now (and kept)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The module's names, the lazy ones included."""
    return sorted({*globals(), *__all__})


__all__ = [
    "NMPC", "Action", "ConfigError", "Constant", "Controller", "ControllerKind", "Event",
    "EventKind", "Grid", "GridModel", "LinearMPC", "LoadProfile",
    "MetricSpec", "Metrics", "Mode",
    "NMPCSettings", "PIControl", "Preview", "PrimaryControl", "Pulse", "PulseTrain", "Ramp",
    "Run", "RunStatus", "Scenario", "ShipgridError",
    "SimulationResult", "SimulationSettings", "SolverError", "Step", "StepStats",
    "StepStatus", "Table", "UncertaintySettings", "Unit", "UnitKind", "VoltageCollapseError",
    "__version__",
    "compute_metrics", "load_scenario", "metric", "paper_grid", "paper_limits_grid",
    "paper_profile", "paper_scenario", "plot_run", "run_scenario", "simulate",
]
