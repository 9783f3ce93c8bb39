"""Nonlinear MPC controllers: centralised NMPC (CS-I) and localised economic NMPC (CS-II).

The NLP of :class:`~shipgrid.controllers.ocp.OCP` is built and handed to the solver once per
configuration; every step only changes its parameters (measured state, load forecast,
previously applied input) and its warm start (the shifted previous solution).

A failed solve never stops the run: the controller applies the next input of the shifted
previous plan, or, if no plan is left, δV = 0 (droop only); the step's
:class:`~shipgrid.controllers.base.StepStats` records which.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..config_check import enum_value, number
from ..errors import ConfigError
from ..plant.grid import Grid
from ..plant.model import GridModel
from .allocation import Mode
from .base import Action, SettingsForecast, StepStats, StepStatus, adapted_to, prepared, restoring
from .evaluation import OCPSolver
from .ocp import OCP
from .settings import NMPCSettings
from .solvers import SolverRecord, SolverStrategy, chosen_strategy


@dataclass(frozen=True)
class NMPCMemory:
    """What the NMPC carries from one step to the next.

    Attributes
    ----------
    u_prev
        The decision input applied at the previous sample (for Δu).
    w
        The last accepted solution (warm start after shifting), or None.
    lam_g, lam_x
        Its multipliers, or None.
    plan
        Remaining planned inputs for the fallback, shape (k, nu); may be empty.
    """

    u_prev: FloatArray
    w: FloatArray | None = None
    lam_g: FloatArray | None = None
    lam_x: FloatArray | None = None
    plan: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))


@dataclass(frozen=True)
class NMPC(SettingsForecast):
    """NMPC for the MVDC bus, solved at every sample.

    Parameters
    ----------
    model
        The prediction model (normally the plant's grid).
    settings
        OCP weights, bounds, horizon, preview and solver.
    t_s
        Sampling interval (s).
    mode
        ``Mode.CENTRAL`` (CS-I, one δV) or ``Mode.LOCAL`` (CS-II, one δV per unit).
    solver_options
        Raw options added to the strategy's own (its ``options``: of the ``nlpsol`` plugin,
        e.g. ``{"ipopt.max_iter": 1}``, or of qpOASES for the SQP, e.g. ``{"nWSR": 1}``).
    strategy
        The solver strategy (:mod:`shipgrid.controllers.solvers`); None: the one
        ``settings.solver`` names.
    prepared
        Controllers already built for other plant models (:meth:`prepare`), by model; one
        table shared by the controller and its copies, filled by :meth:`prepare`.
    """

    model: GridModel
    settings: NMPCSettings
    t_s: float
    mode: Mode
    solver_options: Mapping[str, Any] = field(default_factory=dict)
    strategy: SolverStrategy | None = None
    prepared: dict[GridModel, NMPC] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.model, GridModel):
            raise ConfigError(f"NMPC: model must be a GridModel (GridModel(grid)), got "
                              f"{type(self.model).__name__}")
        object.__setattr__(self, "mode", enum_value(Mode, self.mode, "NMPC: mode"))
        object.__setattr__(self, "t_s", number(self.t_s, "NMPC: t_s", minimum=0.0,
                                               strict=True, unit="s"))

    @property
    def name(self) -> str:
        """``nmpc-central`` or ``nmpc-local``."""
        return f"nmpc-{self.mode.value}"

    @cached_property
    def ocp(self) -> OCP:
        """The transcribed problem."""
        return OCP(self.model, self.settings, self.t_s, self.mode)

    @property
    def solver_strategy(self) -> SolverStrategy:
        """``strategy`` (else the one ``settings.solver`` names) with ``solver_options``."""
        strategy = self.strategy or chosen_strategy(self.settings)
        return strategy.with_options(self.solver_options) if self.solver_options else strategy

    @cached_property
    def _built(self) -> tuple[OCPSolver, SolverRecord]:
        return self.solver_strategy.build(self.ocp)

    @property
    def solver(self) -> OCPSolver:
        """The solver of :attr:`solver_strategy`, built (and compiled) once."""
        return self._built[0]

    @property
    def solver_record(self) -> SolverRecord:
        """The path asked for and the path in use.

        ``auto`` is resolved; a compiled path without a compiler falls back, and says why.
        """
        return self._built[1]

    def adapted(self, plant: GridModel) -> NMPC:
        """The controller after the plant changed (a trip, a re-tuned droop).

        With ``settings.follow_plant`` its prediction model becomes the plant's new model (the OCP
        is rebuilt); otherwise it keeps its model — a deliberate plant–model mismatch.
        """
        return adapted_to(self, plant)

    def prepare(self, models: Sequence[GridModel]) -> NMPC:
        """The controller with its problems for the plant ``models`` built now (:func:`prepared`).

        :meth:`adapted` then finds them built instead of building at the fault's detection.
        """
        return prepared(self, models, lambda c: c.solver)

    def start(self, grid: Grid, x0: FloatArray, t0: float) -> NMPCMemory:
        """Start with δV = 0 applied before t0 (the grid is under droop control), warmed.

        Solves the OCP at x0 under the loads that x0 serves (:meth:`~shipgrid.plant.model.
        GridModel.served_loads`: x0 is the droop equilibrium of the t0 loads) held over the
        horizon, twice, the second from the first's answer, as a ship's controller runs
        before it is switched in: the solver's one-off set-up (memory allocation, the first
        factorisation, the first full QP) happens here, and the first sample starts warm
        from that answer, as every later one does from the last.
        """
        u0 = np.zeros(self.ocp.nu)
        loads = np.tile(self.model.served_loads(x0), (self.horizon, 1))
        x_hat = self.ocp.measured(x0)
        p = self.ocp.parameters(x_hat, u0, loads)
        sol = self.solver.solve(self.ocp.initial_guess(x_hat, u0, loads), p)
        if sol.success:
            sol = self.solver.solve(sol.w, p)
        return NMPCMemory(u_prev=u0, w=sol.w if sol.success else None,
                          plan=np.zeros((0, self.ocp.nu)))

    def step(self, t: float, x: FloatArray, forecast: FloatArray,
             memory: NMPCMemory) -> Action:
        """Solve the OCP at (t, x) and return the first input of the plan.

        The solve starts from the shifted previous solution (the real-time iteration takes
        one SQP step). ``solve_time`` is the wall time of the whole step, from the
        measurement to the input: the OCP's parameters and initial guess, the solver's
        computation and the plan read off its answer; a solver split into preparation and
        feedback (the RTI and SQP) gives the preparation's time, and the feedback is the
        rest.
        """
        tic = time.perf_counter()
        ocp = self.ocp
        if memory.u_prev.shape != (ocp.nu,):  # the islands changed: a new problem
            memory = NMPCMemory(u_prev=ocp.decision_inputs(memory.u_prev),
                                plan=np.zeros((0, ocp.nu)))
        x_hat = ocp.measured(x)
        p = ocp.parameters(x_hat, memory.u_prev, forecast)
        if memory.w is None:
            w0 = ocp.initial_guess(x_hat, memory.u_prev, forecast)
        else:
            w0 = ocp.shift(memory.w)
        sol = self.solver.solve(w0, p)
        solver_status, iterations = sol.status, sol.iterations
        phases = getattr(self.solver, "last_phases", None)
        if sol.success:
            w = sol.w
            # interior-point solvers may overshoot a bound by their tolerance (~1e-6 V)
            plan = np.clip(ocp.inputs(w), -self.settings.dv_max, self.settings.dv_max)
            u, rest, status = plan[0], plan[1:], StepStatus.OK
            band, limits = ocp.slacks(w)
            answer = {"objective": sol.objective, "slack": band, "limit_slack": limits}
            new = NMPCMemory(u_prev=u, w=w, lam_g=sol.lam_g, lam_x=sol.lam_x, plan=rest)
        else:
            if memory.plan.shape[0] > 0:
                u = restoring(memory.plan[0], ocp.input_voltages(x), self.model.grid.V_ref)
                rest, status = memory.plan[1:], StepStatus.FALLBACK_SHIFT
            else:
                u, rest, status = np.zeros(ocp.nu), memory.plan, StepStatus.FALLBACK_DROOP
            answer = {}
            new = NMPCMemory(u_prev=u, w=None if memory.w is None else ocp.shift(memory.w),
                             plan=rest)
        applied = np.asarray(ocp.unit_inputs(u), float)
        elapsed = time.perf_counter() - tic
        split = ({} if phases is None else
                 {"prepare_time": phases.prepare, "feedback_time": elapsed - phases.prepare})
        stats = StepStats(status=status, solver_status=solver_status, iterations=iterations,
                          solve_time=elapsed, **split, **answer)
        return Action(u=applied, memory=new, stats=stats)
