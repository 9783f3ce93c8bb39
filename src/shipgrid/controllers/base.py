"""The one controller interface: every controller answers ``step(t, x, forecast, memory)``.

A controller is called once per sample t_k with the measured state and the load forecast,
and returns the inputs to hold on [t_k, t_k + t_s). Whatever it carries from one step to the
next (warm start, previously applied input) is passed in and returned explicitly as
``memory``; the controller object itself is immutable.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..arrays import FloatArray
from ..plant.grid import Grid
from ..plant.model import GridModel
from .settings import NMPCSettings, Preview


class SettingsForecast:
    """The forecast a predictive controller asks for, read from its ``settings``.

    A mixin of the controllers that carry NMPC settings (the NMPC, the linear MPC, do-mpc's):
    :attr:`horizon` and :attr:`preview` of the :class:`Controller` protocol.
    """

    settings: NMPCSettings

    @property
    def horizon(self) -> int:
        """N_p (``settings.horizon``)."""
        return self.settings.horizon

    @property
    def preview(self) -> Preview:
        """Schedule or hold (``settings.preview``)."""
        return self.settings.preview


class StepStatus(StrEnum):
    """How a step's input was obtained."""

    OK = "ok"
    """The controller's own answer (for an NMPC: a converged solve, or for a real-time
    iteration a solved QP step)."""
    FALLBACK_SHIFT = "fallback_shift"
    """The solve failed; the shifted previous plan was applied."""
    FALLBACK_DROOP = "fallback_droop"
    """The solve failed and no plan was left; δV = 0 (droop only) was applied."""


@dataclass(frozen=True, kw_only=True)
class StepStats:
    """Per-step solver statistics.

    Parameters
    ----------
    status
        How the applied input was obtained.
    solver_status
        The solver's own return status (e.g. IPOPT's ``Solve_Succeeded``).
    iterations
        Solver iterations.
    solve_time
        Wall time of the step (s), from the measurement to the input: what the controller
        computes to answer it, its solver's work and what it builds around it.
    objective
        Optimal cost of the OCP.
    slack
        Largest violation of the soft voltage band over the horizon (V).
    limit_slack
        Largest violation of a soft unit limit over the horizon (A: a current or power
        rating, a ramp or a state-of-charge window, each row in amperes).
    prepare_time, feedback_time
        For a solver split as the real-time iteration is (preparation before the
        measurement, feedback after it), the wall time (s) of each phase, summing to
        ``solve_time``; NaN for one that is not split.
    """

    status: StepStatus = StepStatus.OK
    solver_status: str = ""
    iterations: int = 0
    solve_time: float = 0.0
    objective: float = float("nan")
    slack: float = 0.0
    limit_slack: float = 0.0
    prepare_time: float = float("nan")
    feedback_time: float = float("nan")


@dataclass(frozen=True, kw_only=True)
class Action:
    """A controller's answer at one sample.

    Parameters
    ----------
    u
        δV for every resistive unit (V), in ``grid.resistive`` order, held over the interval.
    memory
        What the controller needs at the next step; handed back to it unchanged.
    stats
        Solver statistics, or None for a controller without a solver.
    """

    u: FloatArray
    memory: Any = None
    stats: StepStats | None = None


def adapted_to(controller: Any, plant: GridModel) -> Any:
    """A model-based controller (fields ``model``, ``settings``, ``prepared``) after a change.

    With ``settings.follow_plant`` its model becomes the plant's (:func:`followed_model`):
    the copy built for it in advance (``prepared``) if there is one, else a new copy, which
    builds its problem on first use; without, the controller itself.
    """
    model = followed_model(controller.model, plant, controller.settings.follow_plant)
    if model is controller.model:
        return controller
    return controller.prepared.get(model) or replace(controller, model=model)


def prepared(controller: Any, models: Sequence[GridModel], build: Callable[[Any], object]
             ) -> Any:
    """``controller`` with its problems for the plant ``models`` built in advance.

    With ``settings.prebuild`` and ``settings.follow_plant``; else nothing is built ahead.
    The copies built for the other models go into ``controller``'s own table ``prepared``
    (model → controller built for it), which every copy shares (``replace`` carries the
    table) and :func:`adapted_to` looks the plant's new model up in; ``build`` builds one
    copy. ``controller`` itself is returned, so that what it builds for its own model is
    built once, whoever asks (the run, then its solver record).
    """
    if controller.settings.prebuild and controller.settings.follow_plant:
        table = controller.prepared
        table.setdefault(controller.model, controller)
        for m in models:
            if m not in table:
                c = replace(controller, model=m)
                build(c)
                table[m] = c
    return controller


def restoring(u: FloatArray, vo: float | FloatArray, v_ref: float) -> FloatArray:
    """The components of a fallback input that restore the bus, the others set to zero.

    A failed solve leaves a plan made for an earlier state. δV_i > 0 raises the bus voltage
    and δV_i < 0 lowers it, so a component is kept only where sign(δV_i) = sign(V_ref − Vo)
    at the measured Vo (on a network, that of the bus or island the input acts on, one per
    component): the fallback never drives the bus further from V_ref than droop alone
    (δV = 0) would.
    """
    u = np.asarray(u, float)
    return np.where(u * (v_ref - vo) > 0, u, 0.0)


def followed_model(model: GridModel, plant: GridModel, follow: bool) -> GridModel:
    """The prediction model a model-based controller uses after the plant changed.

    The plant's own when ``follow`` (and it differs), else the one it had.
    """
    return plant if follow and plant != model else model


@runtime_checkable
class Controller(Protocol):
    """What the simulator needs of a controller."""

    @property
    def name(self) -> str:
        """Short name used in results (``primary``, ``nmpc-central``...)."""
        ...

    @property
    def horizon(self) -> int:
        """Number of future samples of load forecast the controller wants (≥ 1)."""
        ...

    @property
    def preview(self) -> Preview:
        """Whether the forecast is the schedule or the held present load."""
        ...

    def start(self, grid: Grid, x0: FloatArray, t0: float) -> Any:
        """Return the initial memory for a run that starts at ``t0`` in state ``x0``."""
        ...

    def step(self, t: float, x: FloatArray, forecast: FloatArray, memory: Any) -> Action:
        """Inputs for [t, t + t_s).

        Parameters
        ----------
        t
            Sample time t_k (s).
        x
            Measured plant state at t_k.
        forecast
            Loads [P_CPL, P_PPL] (W), shape ``(horizon, 2)``: row j is the mean load over
            [t_k + j t_s, t_k + (j+1) t_s) (schedule) or the present load (hold).
        memory
            What the previous step returned (or :meth:`start`).
        """
        ...


@runtime_checkable
class ModelBased(Protocol):
    """A controller that predicts with a model of its own (the plant's, or one in error)."""

    @property
    def model(self) -> GridModel:
        """The controller's prediction model."""
        ...


@runtime_checkable
class Adaptive(Protocol):
    """A controller that follows the plant's faults once it is told of them."""

    def adapted(self, plant: GridModel) -> Controller:
        """The controller after the plant became ``plant`` (itself if nothing changes).

        The time it takes (rebuilding a problem) counts in the step at which it is told.
        """
        ...


@runtime_checkable
class Preparing(Protocol):
    """A controller that builds, before t = 0, its problems for the topologies ahead."""

    def prepare(self, models: Sequence[GridModel]) -> Controller:
        """The controller with its problems for the plant ``models`` built in advance."""
        ...
