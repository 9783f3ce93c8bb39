"""The service's controller, without the network: one control step per accepted measurement.

:class:`ServiceCore` holds the scenario's controller and its memory between steps. A session
begins with :meth:`ServiceCore.start` (the plant's ``Start`` call: the controller's own
``start`` at the measured state, a fresh warm start) and goes on with one
:meth:`ServiceCore.step` per measurement whose sequence number rises. A measurement that
fails :meth:`~shipgrid.service.namespace.Namespace.check` never reaches the controller.

When no measurement came for ``stale_after`` seconds the outputs are stale
(:meth:`ServiceCore.watch`): the service stops answering with set-points from the old
session's memory, and the next measurement starts a fresh one from the measured state.

The scenario's faults (trips, droop changes, breakers) reach the controller by the fault
schedule ``simulate`` follows (:class:`~shipgrid.loop.faults.FaultSchedule`): at each
fault's detection time, read from the measurement's time, the controller is handed its
model with the faults it has been told of applied (built in advance); a schedule forecast
leaves out the loads of a bus the faults have blacked out. The served controller answers as
the one in process.

**Reduced measurement.** Where the scenario's ``[measurement] signals`` select fewer states,
a measurement carries only those (then the loads), and the ``[estimation]`` estimator the
run in process builds (:func:`~shipgrid.studies.run.scenario_observer`) runs here, before
each controller step, and is told of the input answered after it, and of the faults when
the controller is; with a ``[measurement] delay`` the plant sends the measurement of
t_{k−delay} at t_k, which the estimator predicts forward, as in process. Without an
estimator the service refuses to start, as ``shipgrid run`` does. A session's start resets the
estimator's prior: the measured states at their measured values; the others at the
scenario's operating point x_0 for a session at t = 0 (a run from its beginning, as in
process), later at the estimator's last estimate where it has one (a plant that reconnects
mid-run), else at x_0. The controller starts at that prior.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..arrays import FloatArray
from ..controllers.base import Adaptive, Controller, ModelBased, Preparing, Preview, StepStats
from ..errors import ConfigError
from ..estimation.base import Estimator
from ..loop.faults import FaultSchedule
from ..loop.plan import RunPlan
from ..scenario import Scenario
from ..simulate import unobserved
from ..studies.run import scenario_observer
from .namespace import Namespace, Rejected

LOG = logging.getLogger("shipgrid.service")

ESTIMATES_KEPT = 1000
"""The estimator's records (estimates, innovations, times) the service keeps: the latest
this many, so that a service running for days does not grow."""


@dataclass(frozen=True)
class Answer:
    """The service's answer to one measurement.

    Parameters
    ----------
    seq
        The sequence number answered.
    u
        δV for every resistive unit (V), in the namespace's set-point order.
    status
        The step's status: the controller's (``ok``, ``fallback_shift``, ``fallback_droop``).
    stats
        The controller's statistics, or None for a controller without a solver.
    """

    seq: int
    u: FloatArray
    status: str
    stats: StepStats | None


@dataclass
class ServiceCore:
    """The controller of ``scenario`` served one step at a time (see the module).

    Parameters
    ----------
    scenario
        What the plant runs: its grid, t_s and load schedule (the forecast of a controller
        with the schedule preview is the scenario's, as in process).
    controller
        The controller.
    stale_after
        Seconds without a measurement after which the outputs are stale.
    clock
        Monotonic time (s).

    Attributes
    ----------
    plan
        The scenario's plan (:meth:`~shipgrid.scenario.Scenario.plan`): its schedule, the
        topologies and detection times of its faults.
    rows
        The measured states (``[measurement] signals``), in state order.
    observer
        The scenario's estimator, or None (see the module).
    estimate
        Its last state estimate x̂ (None before its first).

    Raises
    ------
    ConfigError
        A reduced measurement without an estimator, or one the estimator refuses.
    """

    scenario: Scenario
    controller: Controller
    stale_after: float = 1.0
    clock: Callable[[], float] = time.monotonic
    plan: RunPlan = field(init=False)
    namespace: Namespace = field(init=False)
    rows: tuple[int, ...] = field(init=False)
    observer: Estimator | None = field(init=False, default=None)
    estimate: FloatArray | None = field(init=False, default=None)
    memory: object = field(init=False, default=None)
    last_seq: int | None = field(init=False, default=None)
    last_t: float = field(init=False, default=-np.inf)
    last_time: float = field(init=False, default=-np.inf)
    stale: bool = field(init=False, default=True)
    steps: int = field(init=False, default=0)
    rejected: int = field(init=False, default=0)
    stale_episodes: int = field(init=False, default=0)
    last_rejection: str = field(init=False, default="")
    last_answer: Answer | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.plan = self.scenario.plan()
        model = self.plan.model
        self.rows = self.scenario.measurement.rows(model.state_names)
        self.observer = scenario_observer(self.scenario, self.plan)
        if self.observer is None and len(self.rows) != model.nx:
            raise ConfigError(unobserved(model, self.rows))
        self.namespace = Namespace.of(model, self.scenario.nmpc.dv_max,
                                      None if len(self.rows) == model.nx else self.rows)
        self._faults = FaultSchedule(self.plan, self.controller.model
                                     if isinstance(self.controller, ModelBased)
                                     else self.plan.model)
        if self._faults.believed and isinstance(self.controller, Preparing):
            self.controller = self.controller.prepare(self._faults.believed)
        self._base = self.controller
        self._told = 0
        self._snap = self.plan.snap  # a time this close to a sample is on it, as in simulate

    def _follow(self, t: float) -> None:
        """Hand the controller the model of the faults it has been told of by ``t``.

        The estimator follows them too (:meth:`~shipgrid.estimation.base.Estimator.follow`).
        """
        told = self._faults.told_by(t)
        if told != self._told and isinstance(self._base, Adaptive):
            self.controller = (self._base.adapted(self._faults.believed[told - 1]) if told
                               else self._base)
            LOG.info("t = %.3f s: the controller follows %d fault(s) of the scenario", t, told)
        if told != self._told and self.observer is not None:
            self.observer.follow(self.plan.events[:told], t)
        self._told = told

    def start(self, t: object, state: object) -> None:
        """Begin a session at sample time ``t`` in the measured ``state``."""
        try:
            t0, x = self.namespace.check_time(t), self.namespace.check_state(state)
        except Rejected as err:
            raise self.reject("Start", err) from None
        self._begin(t0, x, "Start")

    def _begin(self, t: float, y: FloatArray, why: str) -> None:
        x = y
        if self.observer is not None:  # its prior: the measured states, the others (module)
            later = t > self._snap and self.estimate is not None
            x = np.array(self.estimate if later else self.plan.x0, float)
            x[list(self.rows)] = y
            self.observer.reset(x)
        self._follow(t)
        self.memory = self.controller.start(self.scenario.grid, x, t)
        self.last_seq = None
        self.last_t = t
        self.stale = False
        self.last_time = self.clock()
        LOG.info("session started (%s) at t = %.3f s: fresh warm start at the measured state",
                 why, t)

    def step(self, seq: object, t: object, values: object) -> Answer:
        """One control step for a measurement (``Step``); :class:`Rejected` if it is bad."""
        try:
            # after stale outputs the next measurement starts a session: any sequence number
            k, tk, y = self.namespace.check(seq, t, values,
                                            None if self.stale else self.last_seq)
        except Rejected as err:
            raise self.reject("Step", err) from None
        fresh = self.stale or self.memory is None
        if not fresh and tk < self.last_t - self._snap:
            raise self.reject("Step", Rejected(
                f"time {tk:g} s is before the session's last step at {self.last_t:g} s: the "
                f"sample times of a session must not go back (Start begins a new one)",
                "BadOutOfRange"))
        n = self.namespace.n_states
        x, loads = y[:n], y[n:]
        if fresh:
            self._begin(tk, x, "measurement after stale outputs")
        self._follow(tk)
        forecast = self._forecast(tk, loads)
        if self.observer is not None:
            x, forecast = self.observer.estimate(x, forecast)
            self.estimate = x
            self._trim(self.observer)
        action = self.controller.step(tk, x, forecast, self.memory)
        if self.observer is not None:
            self.observer.applied(np.asarray(action.u, float))
        self.memory = action.memory
        self.last_seq = k
        self.last_t = tk
        self.last_time = self.clock()
        self.steps += 1
        status = action.stats.status.value if action.stats is not None else "ok"
        answer = Answer(seq=k, u=np.asarray(action.u, float), status=status,
                        stats=action.stats)
        self.last_answer = answer
        return answer

    @staticmethod
    def _trim(observer: Estimator) -> None:
        """Keep the latest :data:`ESTIMATES_KEPT` of the estimator's records."""
        for record in (observer.times, observer.nis, observer.lags, observer.states,
                       observer.filtered, observer.disturbances, observer.loads):
            if len(record) > ESTIMATES_KEPT:
                del record[:-ESTIMATES_KEPT]

    def _forecast(self, t: float, loads: FloatArray) -> FloatArray:
        """The load forecast ``simulate`` would give the controller at ``t``.

        The scenario's schedule (mean load per interval) or the measured loads held, without
        the loads of a bus the scenario's faults have blacked out by then.
        """
        horizon = max(1, int(self.controller.horizon))
        if self.controller.preview is Preview.SCHEDULE:
            t_s = self.plan.t_s
            k = round(t / t_s)
            forecast = self.plan.forecast_profile.means(
                np.arange(k, k + horizon + 1) * t_s, self.plan.grid)
        else:
            forecast = np.repeat(loads[None, :], horizon, axis=0)
        live = self._faults.plant_at(t).bus_live
        return forecast * np.repeat(live, 2)  # what a dead bus would draw is shed

    def reject(self, where: str, err: Rejected) -> Rejected:
        """Count and log ``err``, a refused call of ``where``; returns it."""
        self.rejected += 1
        self.last_rejection = f"{where}: {err}"
        LOG.warning("rejected %s (%d so far): %s", where, self.rejected, err)
        return err

    def watch(self) -> bool:
        """Mark the outputs stale if no measurement came for ``stale_after`` s; True if so."""
        if not self.stale and self.clock() - self.last_time > self.stale_after:
            self.stale = True
            self.memory = None
            self.stale_episodes += 1
            LOG.warning("no measurement for %.1f s after sequence number %s: outputs stale "
                        "(episode %d); the next measurement starts afresh",
                        self.stale_after, self.last_seq, self.stale_episodes)
        return self.stale
