"""What every estimator of the package does around its own correction, records and tests.

:class:`Estimator` runs the estimator's own step (the EKF's correction, the MHE's window)
at the time of the measurement that arrives, predicts its estimate forward to the present,
follows the plant's events, keeps the records of the
:class:`~shipgrid.loop.measurement.Observer` steps (estimates, the forecast's loads,
innovations, wall times), completes the forecast by the estimated load deviation, and holds
the innovation test.

**Delayed measurements.** With ``measurement.delay`` = d samples the measurement that
arrives at t_k is y_{k−d} (:class:`~shipgrid.loop.measurement.Measurement`). The estimator's
own step runs at the measurement's time: from y_{k−d} it estimates z_{k−d|k−d}, its model
carried over [t_{k−d−1}, t_{k−d}) by the input applied then and the forecast's load of that
interval (both kept from d samples before). The controller receives that estimate predicted
over the d intervals since, through the same interval map (the controller's own Radau
discretisation, :mod:`.model`), under the inputs applied on them and the forecast's loads
plus the estimated deviation:

    z_{i+1|k−d} = f(z_{i|k−d}, u_i, d_i)   (i = k−d … k−1),   x̂_{k|k−d} = z_{k|k−d}[:nx],

d_i the forecast's load of interval i (f adds E p̂, and p̂, b̂ are random walks, held). With
the model exact and the measurements exact the prediction is exact. The first measurement
after the start (or a :meth:`Estimator.reset`) is taken as of that sample: the loop delivers
y_0 at t_0 … t_d (the plant at rest in x_0 before t = 0), which the estimator corrects by
once, at t_0, and predicts forward over [t_0, t_k) until y_1 arrives at t_{d+1}; the samples
in between have no innovation (ε recorded as NaN).

**Events.** :meth:`Estimator.follow` re-forms the augmented model on the topology the
events told so far produce from the estimator's model at t = 0
(:func:`~shipgrid.plant.events.planned_models`, as the controller's own model is), built
before the run for the run's events; the estimate and covariance are carried across by the
augmented states' names (:func:`carried`), and the new model's detectability is tested
again at the estimate: a loss is recorded (:attr:`Estimator.lost`; the run is degraded),
and the estimator goes on. Like the controller it takes the new topology from the sample it
is told: with a delay, the d intervals before are predicted on it too.

**Innovation test.** ε_j = νᵀ S⁻¹ ν (the normalised innovation squared) is χ²(n_y) for a
consistent filter; its sum over ``window`` measurements, χ²(window · n_y). A sum beyond the
(1 − alpha) quantile says the filter's model does not explain the measurements there; when
more than :data:`DIVERGED_FRACTION` of the run's windows do, the estimate has diverged
(:meth:`Estimator.innovation_test`), and the run is degraded. A transient (the
disturbances converging from their prior, a load step the model's error mis-predicts)
exceeds the bound in a few windows and is not divergence.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from ..arrays import FloatArray, IntArray
from ..config_check import number
from ..controllers.codegen import compiled_functions
from ..plant.events import Event, planned_models
from ..results import SimulationResult
from .model import AugmentedModel, prior_variances
from .settings import EstimationSettings

DIVERGED_FRACTION = 0.5
"""The estimate has diverged when more than this fraction of the windows exceed the bound."""
ESTIMATE_SUFFIX = "_est"
"""What ends the name of an estimate's column in ``estimation.csv``: ``Vo_est`` beside ``Vo``."""

Interval = tuple[FloatArray, FloatArray]
"""One sampling interval as the estimator's model takes it: (u, d), the input applied and
the forecast's load."""


@dataclass(frozen=True, kw_only=True)
class EstimatorRecord:
    """What an estimator recorded, one row per sample it estimated (t_0, t_1, …).

    A copy of the :class:`Estimator`'s records (:meth:`Estimator.record`), which a
    :class:`~shipgrid.record.Run` carries into its folder and its report.

    Attributes
    ----------
    estimator
        Its name (``ekf``, ``mhe``).
    delay
        The measurement delay d it estimated under (samples).
    times
        The wall time of every estimate (s), shape ``(n,)``.
    nis
        The normalised innovation squared ε of the measurement each sample corrected by,
        NaN where none arrived (:mod:`.base`), shape ``(n,)``.
    lags
        For every sample t_k, the samples back to the measurement its estimate is from:
        x̂_{k|k−lag} (``min(k, d)`` in a run from t = 0), shape ``(n,)``.
    states
        The estimates handed to the controller, x̂_{k|k−lag}, shape ``(n, nx)``, in the
        model's state order: estimates of the state at t_k.
    filtered
        The estimates at the measurement's time, x̂_{k−lag|k−lag}, shape ``(n, nx)``.
    loads
        Every bus's load as the estimator has it (W), shape ``(n, n_b)``: the forecast's
        P_CPL,b + P_PPL,b of the interval plus the estimated deviation p̂_b.
    lost
        The losses of detectability after events (:attr:`Estimator.lost`).
    """

    estimator: str
    delay: int
    times: FloatArray
    nis: FloatArray
    lags: IntArray
    states: FloatArray
    filtered: FloatArray
    loads: FloatArray
    lost: tuple[dict[str, Any], ...]

    def samples(self, result: SimulationResult) -> int:
        """How many samples of ``result`` have an estimate: at most its steps.

        A run that stops at step k after its estimate has one estimate more than steps.
        """
        return min(len(self.times), result.n_steps)

    def measured_at(self, result: SimulationResult) -> IntArray:
        """The sample index k − lag of the measurement behind every estimate of ``result``."""
        n = self.samples(result)
        return np.arange(n, dtype=np.int64) - self.lags[:n]

    def columns(self, result: SimulationResult) -> dict[str, FloatArray]:
        """``estimation.csv`` by column (docs/outputs.md §7): the estimates beside the truth.

        ``t``; ``t_measured``, the time of the measurement the estimate is from,
        t_{k−lag}; every state of :meth:`~shipgrid.plant.model.GridModel.state_names`, the
        plant's at t_k (``result.x``) then the estimate of it handed to the controller (its
        name and :data:`ESTIMATE_SUFFIX`); every bus's load ``P_load_<bus>``, the plant's
        just after t_k (:attr:`~shipgrid.results.SimulationResult.bus_loads`) then the
        estimate; ``nis``. One row per sample of :meth:`samples`.
        """
        n = self.samples(result)
        cols = {"t": result.t[:n], "t_measured": result.t[self.measured_at(result)]}
        for i, name in enumerate(result.model.state_names):
            cols[name] = result.x[:n, i]
            cols[name + ESTIMATE_SUFFIX] = self.states[:n, i]
        for b, bus in enumerate(result.grid.bus_names):
            cols[f"P_load_{bus}"] = result.bus_loads[:n, b]
            cols[f"P_load_{bus}{ESTIMATE_SUFFIX}"] = self.loads[:n, b]
        cols["nis"] = self.nis[:n]
        return cols


def carried(old: AugmentedModel, new: AugmentedModel, z: FloatArray, p: FloatArray,
            z0: FloatArray, p0: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The estimate ``z`` and covariance ``p`` on ``old`` carried to ``new`` by name.

    A state of both keeps its estimate and its covariance with every other such state; one
    only ``new`` has takes its prior (``z0``, the variances ``p0``, uncorrelated); one only
    ``old`` has is dropped. The states ``new`` holds at zero
    (:attr:`~.model.AugmentedModel.known`) are then 0, without variance.
    """
    index = {name: i for i, name in enumerate(old.names)}
    dst = np.array([j for j, name in enumerate(new.names) if name in index], int)
    src = np.array([index[new.names[j]] for j in dst], int)
    z_new, p_new = np.array(z0, float), np.diag(np.asarray(p0, float))
    z_new[dst] = z[src]
    p_new[np.ix_(dst, dst)] = p[np.ix_(src, src)]
    known = list(new.known)
    z_new[known] = 0.0
    p_new[known, :] = p_new[:, known] = 0.0
    return z_new, p_new


class Estimator(ABC):
    """An estimator on the augmented model ``aug``: its delay, its topology, its records.

    Parameters
    ----------
    aug
        The augmented model (the controller's own model at t = 0, the measured rows).
    settings
        The ``[estimation]`` table.
    x0, d0
        The initial state and the loads at t = 0: the prior (:meth:`prior`).
    compiled
        Whether its functions are to be compiled to C (:meth:`_compiled`).
    delay
        ``measurement.delay``: the samples between a measurement and its arrival.
    events
        The run's events: the topologies they produce are :attr:`topologies`, built before
        the run.

    Attributes
    ----------
    topologies
        The augmented model at t = 0 and after each plant event of ``events``.
    times
        The wall time of every estimate (s).
    nis
        The normalised innovation squared of every sample (NaN: no measurement arrived).
    lags
        The samples back to the measurement of every estimate.
    states, filtered, disturbances
        x̂_{k|k−lag}, x̂_{k−lag|k−lag} and p̂_{k−lag} of every sample.
    loads
        The forecast's load of every interval (the model's d_k before p̂_k is added).
    lost
        A loss of detectability after an event: ``t`` (s, the sample told), ``event`` (the
        latest event told: its time and fields) and ``undetectable`` (the state named).
    failures
        Samples whose estimate fell back on a simpler one (the MHE's on its EKF's).
    compiled_reason
        Why the estimator's functions run on CasADi's virtual machine (None: compiled).
    """

    name = ""
    """Its name in results."""

    def __init__(self, aug: AugmentedModel, settings: EstimationSettings, x0: FloatArray,
                 d0: FloatArray, *, compiled: bool = False, delay: int = 0,
                 events: Sequence[Event] = ()) -> None:
        self.aug, self.settings = aug, settings
        self.delay = int(number(delay, "measurement.delay", minimum=0, integer=True))
        self.topologies = tuple(dict.fromkeys(
            [aug, *(replace(aug, model=m) for m in planned_models(aug.model, events))]))
        self._x0, self._d0 = np.asarray(x0, float), np.asarray(d0, float)
        self._compile = compiled
        self.compiled_reason: str | None = None if compiled else "not asked for"
        self.failures = 0
        self.times: list[float] = []
        self.nis: list[float] = []
        self.lags: list[int] = []
        self.states: list[FloatArray] = []
        self.filtered: list[FloatArray] = []
        self.disturbances: list[FloatArray] = []
        self.loads: list[FloatArray] = []
        self.lost: list[dict[str, Any]] = []
        self._pending: deque[Interval] = deque()  # the intervals since the measurement's
        self._since = 0  # samples since the start or the reset
        self._load = self._d0  # the forecast's load of the present interval
        self._latest = np.zeros(aug.nz)  # z_{j|j} of the latest measurement

    def _compiled(self, functions: tuple[ca.Function, ...], label: str
                  ) -> tuple[ca.Function, ...]:
        """``functions`` compiled to C where asked for; the first reason not, kept.

        ``label`` is what a compilation announces.
        """
        if not self._compile:
            return functions
        out, why = compiled_functions(functions, label=label)
        self.compiled_reason = self.compiled_reason or why
        return out

    def prior(self, aug: AugmentedModel) -> tuple[FloatArray, FloatArray]:
        """(z_0, diag P_0) on ``aug``: [x0; 0; 0], its known states 0.

        P_0 is :func:`~.model.prior_variances` at the loads d0.
        """
        z = np.concatenate([self._x0, np.zeros(aug.nz - aug.nx)])
        z[list(aug.known)] = 0.0
        return z, prior_variances(aug, self.settings, self._d0)

    def reset(self, x0: FloatArray) -> None:
        """Start afresh from the prior at the state ``x0``; what was recorded stays.

        The topology stays; the next measurement is taken as of the next sample (module
        docstring).
        """
        self._x0 = np.asarray(x0, float)
        self._since = 0
        self._pending.clear()
        self._start()

    @abstractmethod
    def _start(self) -> None:
        """Start the estimator's own step afresh from :meth:`prior` on :attr:`aug`."""

    @abstractmethod
    def _update(self, y: FloatArray, interval: Interval | None) -> tuple[FloatArray, float]:
        """Its own step at the measurement's time: (z_{j|j}, ε_j) from y_j.

        ``interval`` (u_{j−1}, d_{j−1}) carries the last estimate to t_j; None for the
        first measurement after the start, which corrects the prior.
        """

    @abstractmethod
    def _predict(self, z: FloatArray, u: FloatArray, d: FloatArray) -> FloatArray:
        """z⁺ = f(z, u, d), the augmented model's interval map on :attr:`aug`."""

    @property
    def posterior(self) -> tuple[FloatArray, FloatArray]:
        """(z, P) of the estimator's own step, which :meth:`follow` carries across."""
        raise NotImplementedError(f"the estimator {self.name} does not follow plant events")

    def _adopt(self, z: FloatArray, p: FloatArray) -> None:
        """Go on from (z, P) on :attr:`aug`, just re-formed (:meth:`follow`)."""
        raise NotImplementedError(f"the estimator {self.name} does not follow plant events")

    def estimate(self, y: FloatArray, forecast: FloatArray) -> tuple[FloatArray, FloatArray]:
        """x̂_k and the forecast (:meth:`~shipgrid.loop.measurement.Observer.estimate`).

        ``y`` is the measurement that arrived at t_k; the estimator's own step runs where it
        is one not yet used, then the estimate is predicted to t_k (module docstring).
        """
        tic = time.perf_counter()
        since, self._since = self._since, self._since + 1
        eps = math.nan
        if since == 0 or since > self.delay:
            self._latest, eps = self._update(np.asarray(y, float),
                                             self._pending.popleft() if since else None)
        z = self._latest
        for u, d in self._pending:
            z = self._predict(z, u, d)
        self._load = np.asarray(forecast[0], float)
        return self.publish(z, forecast, eps, tic)

    def applied(self, u: FloatArray) -> None:
        """The input held over [t_k, t_k+1) (``Observer.applied``), kept with its load."""
        self._pending.append((np.asarray(u, float), self._load))

    def follow(self, events: Sequence[Event], t: float) -> None:
        """Re-form on the topology after ``events``, the plant events told by ``t`` (s).

        A no-op where the topology is the present one; else the estimate and covariance
        carried across (:func:`carried`) and, after an event, the detectability tested at
        the estimate, the last input applied and the present load (module docstring; the
        topology of t = 0, which the service may return to, was tested before the run).
        """
        base = self.topologies[0]
        models = planned_models(base.model, events)
        aug = replace(base, model=models[-1]) if models else base
        if aug == self.aug:
            return
        z, p = carried(self.aug, aug, *self.posterior, *self.prior(aug))
        self.aug = aug
        self._adopt(z, p)
        self._latest = z
        if not events:
            return
        u = self._pending[-1][0] if self._pending else np.zeros(aug.model.nu)
        p_hat = z[aug.nx:aug.nx + aug.model.n_buses]
        lost = aug.undetectable(z[:aug.nx], u, self._load + aug.disturbance_map @ p_hat)
        if lost is not None:
            e = events[-1]
            self.lost.append({"t": float(t), "event": {**e.to_dict(), "time": e.time},
                              "undetectable": lost})

    def publish(self, z: FloatArray, forecast: FloatArray, eps: float, tic: float
                ) -> tuple[FloatArray, FloatArray]:
        """Record the estimate ``z`` of the sample begun at ``tic`` and hand it out.

        ``z`` is z_{k|k−lag}, the pending intervals' prediction of :attr:`_latest`. Returns
        x̂_k = z[:nx] and, with ``estimation.forecast = "estimated"``, the forecast plus
        E p̂ on every row (the estimated deviation held over the horizon).
        """
        nx = self.aug.nx
        x_hat, p_hat = z[:nx].copy(), z[nx:nx + self.aug.model.n_buses].copy()
        self.loads.append(np.asarray(forecast[0], float))
        if self.settings.forecast == "estimated":
            forecast = forecast + self.aug.disturbance_map @ p_hat
        self.times.append(time.perf_counter() - tic)
        self.nis.append(float(eps))
        self.lags.append(len(self._pending))
        self.states.append(x_hat)
        self.filtered.append(self._latest[:nx].copy())
        self.disturbances.append(p_hat)
        return x_hat.copy(), forecast

    def record(self) -> EstimatorRecord:
        """A copy of the records so far, every bus's estimated load made up.

        The load of bus b is the model's P_b of the forecast's loads plus E p̂_k
        (:meth:`~shipgrid.plant.model.GridModel.bus_power`): the forecast's P_CPL,b + P_PPL,b
        plus p̂_b.
        """
        m, e = self.aug.model, self.aug.disturbance_map
        loads = [np.atleast_1d(m.bus_power(d + e @ p))
                 for d, p in zip(self.loads, self.disturbances, strict=True)]
        nx = self.aug.nx
        return EstimatorRecord(
            estimator=self.name, delay=self.delay, times=np.asarray(self.times, float),
            nis=np.asarray(self.nis, float), lags=np.asarray(self.lags, np.int64),
            states=np.asarray(self.states, float).reshape(-1, nx),
            filtered=np.asarray(self.filtered, float).reshape(-1, nx),
            loads=np.asarray(loads, float).reshape(-1, m.n_buses), lost=tuple(self.lost))

    def innovation_test(self) -> dict[str, Any]:
        """The windowed sum of ε over the measurements against its χ² bound (module docstring).

        ``bound`` the (1 − alpha) quantile of χ²(window · n_y); ``worst`` the largest sum
        over a full window and ``worst_at_s`` the time of its last measurement; ``windows``
        the full windows, ``exceeded`` how many exceed the bound, ``first_at_s`` the time of
        the last measurement of the first (None if none); ``diverged`` whether more than
        :data:`DIVERGED_FRACTION` of the windows exceed it.
        """
        from scipy.stats import chi2  # here: importing scipy.stats is slow, only this needs it

        w = self.settings.window
        bound = float(chi2.ppf(1.0 - self.settings.alpha, w * self.aug.ny))
        eps = np.asarray(self.nis, float)
        new = np.isfinite(eps)
        at = ((np.arange(eps.size) - np.asarray(self.lags, int)) * self.aug.t_s)[new]
        eps = eps[new]
        sums = np.convolve(eps, np.ones(w), mode="valid") if len(eps) >= w else np.zeros(0)
        over = np.flatnonzero(sums > bound)
        return {"window": w, "bound": bound,
                "worst": float(sums.max()) if sums.size else None,
                "worst_at_s": float(at[int(np.argmax(sums)) + w - 1]) if sums.size else None,
                "windows": int(sums.size), "exceeded": int(over.size),
                "first_at_s": float(at[int(over[0]) + w - 1]) if over.size else None,
                "diverged": bool(over.size > DIVERGED_FRACTION * sums.size)}
