"""What every estimator of the package records, hands the controller and tests.

:class:`Estimator` keeps the records of the :class:`~shipgrid.loop.measurement.Observer`
steps (estimates, the forecast's loads, innovations, wall times), completes the forecast by
the estimated load deviation, and holds the innovation test.

**Innovation test.** ε_k = νᵀ S⁻¹ ν (the normalised innovation squared) is χ²(n_y) for a
consistent filter; its sum over ``window`` samples, χ²(window · n_y). A sum beyond the
(1 − alpha) quantile says the filter's model does not explain the measurements there; when
more than :data:`DIVERGED_FRACTION` of the run's windows do, the estimate has diverged
(:meth:`Estimator.innovation_test`), and the run is degraded. A transient (the
disturbances converging from their prior, a load step the model's error mis-predicts)
exceeds the bound in a few windows and is not divergence.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..results import SimulationResult
from .model import AugmentedModel
from .settings import EstimationSettings

DIVERGED_FRACTION = 0.5
"""The estimate has diverged when more than this fraction of the windows exceed the bound."""
ESTIMATE_SUFFIX = "_est"
"""What ends the name of an estimate's column in ``estimation.csv``: ``Vo_est`` beside ``Vo``."""


@dataclass(frozen=True, kw_only=True)
class EstimatorRecord:
    """What an estimator recorded, one row per sample it estimated (t_0, t_1, …).

    A copy of the :class:`Estimator`'s records (:meth:`Estimator.record`), which a
    :class:`~shipgrid.record.Run` carries into its folder and its report.

    Attributes
    ----------
    estimator
        Its name (``ekf``, ``mhe``).
    times
        The wall time of every estimate (s), shape ``(n,)``.
    nis
        The normalised innovation squared ε_k of every sample, shape ``(n,)``.
    states
        The estimates x̂_k, shape ``(n, nx)``, in the model's state order.
    loads
        Every bus's load as the estimator has it (W), shape ``(n, n_b)``: the forecast's
        P_CPL,b + P_PPL,b of the interval plus the estimated deviation p̂_b.
    """

    estimator: str
    times: FloatArray
    nis: FloatArray
    states: FloatArray
    loads: FloatArray

    def samples(self, result: SimulationResult) -> int:
        """How many samples of ``result`` have an estimate: at most its steps.

        A run that stops at step k after its estimate has one estimate more than steps.
        """
        return min(len(self.times), result.n_steps)

    def columns(self, result: SimulationResult) -> dict[str, FloatArray]:
        """``estimation.csv`` by column (docs/outputs.md §7): the estimates beside the truth.

        ``t``; every state of :meth:`~shipgrid.plant.model.GridModel.state_names`, the
        plant's at t_k (``result.x``) then the estimate (its name and
        :data:`ESTIMATE_SUFFIX`); every bus's load ``P_load_<bus>``, the plant's just after
        t_k (:attr:`~shipgrid.results.SimulationResult.bus_loads`) then the estimate; ``nis``.
        One row per sample of :meth:`samples`.
        """
        n = self.samples(result)
        cols = {"t": result.t[:n]}
        for i, name in enumerate(result.model.state_names):
            cols[name] = result.x[:n, i]
            cols[name + ESTIMATE_SUFFIX] = self.states[:n, i]
        for b, bus in enumerate(result.grid.bus_names):
            cols[f"P_load_{bus}"] = result.bus_loads[:n, b]
            cols[f"P_load_{bus}{ESTIMATE_SUFFIX}"] = self.loads[:n, b]
        cols["nis"] = self.nis[:n]
        return cols


class Estimator(ABC):
    """The records and the innovation test of an estimator on the augmented model ``aug``.

    Attributes
    ----------
    times
        The wall time of every estimate (s).
    nis
        The normalised innovation squared of every sample.
    states, disturbances
        The estimates x̂_k and p̂_k of every sample.
    loads
        The forecast's load of every interval (the model's d_k before p̂_k is added).
    failures
        Samples whose estimate fell back on a simpler one (the MHE's on its EKF's).
    compiled_reason
        Why the estimator's functions run on CasADi's virtual machine (None: compiled).
    """

    name = ""
    """Its name in results."""

    def __init__(self, aug: AugmentedModel, settings: EstimationSettings) -> None:
        self.aug, self.settings = aug, settings
        self.compiled_reason: str | None = "not asked for"
        self.failures = 0
        self.times: list[float] = []
        self.nis: list[float] = []
        self.states: list[FloatArray] = []
        self.disturbances: list[FloatArray] = []
        self.loads: list[FloatArray] = []

    @abstractmethod
    def reset(self, x0: FloatArray) -> None:
        """Start afresh from the prior at the state ``x0``; what was recorded stays."""

    @abstractmethod
    def estimate(self, y: FloatArray, forecast: FloatArray) -> tuple[FloatArray, FloatArray]:
        """x̂_k and the forecast (:meth:`~shipgrid.loop.measurement.Observer.estimate`)."""

    @abstractmethod
    def applied(self, u: FloatArray) -> None:
        """The input held over [t_k, t_k+1) (``Observer.applied``)."""

    def publish(self, z: FloatArray, forecast: FloatArray, eps: float, tic: float
                ) -> tuple[FloatArray, FloatArray]:
        """Record the estimate ``z`` of the sample begun at ``tic`` and hand it out.

        Returns x̂_k = z[:nx] and, with ``estimation.forecast = "estimated"``, the forecast
        plus E p̂_k on every row (the estimated deviation held over the horizon).
        """
        nx = self.aug.nx
        x_hat, p_hat = z[:nx].copy(), z[nx:nx + self.aug.model.n_buses].copy()
        self.loads.append(np.asarray(forecast[0], float))
        if self.settings.forecast == "estimated":
            forecast = forecast + self.aug.disturbance_map @ p_hat
        self.times.append(time.perf_counter() - tic)
        self.nis.append(float(eps))
        self.states.append(x_hat)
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
        return EstimatorRecord(
            estimator=self.name, times=np.asarray(self.times, float),
            nis=np.asarray(self.nis, float),
            states=np.asarray(self.states, float).reshape(-1, self.aug.nx),
            loads=np.asarray(loads, float).reshape(-1, m.n_buses))

    def innovation_test(self) -> dict[str, Any]:
        """The windowed sum of ε_k against its χ² bound (module docstring).

        ``bound`` the (1 − alpha) quantile of χ²(window · n_y); ``worst`` the largest sum
        over a full window and ``worst_at_s`` the time of its last sample; ``windows`` the
        full windows, ``exceeded`` how many exceed the bound, ``first_at_s`` the time of
        the last sample of the first (None if none); ``diverged`` whether more than
        :data:`DIVERGED_FRACTION` of the windows exceed it.
        """
        from scipy.stats import chi2  # here: importing scipy.stats is slow, only this needs it

        w = self.settings.window
        bound = float(chi2.ppf(1.0 - self.settings.alpha, w * self.aug.ny))
        eps = np.asarray(self.nis)
        sums = np.convolve(eps, np.ones(w), mode="valid") if len(eps) >= w else np.zeros(0)
        over = np.flatnonzero(sums > bound)
        t_s = self.aug.t_s
        return {"window": w, "bound": bound,
                "worst": float(sums.max()) if sums.size else None,
                "worst_at_s": (int(np.argmax(sums)) + w - 1) * t_s if sums.size else None,
                "windows": int(sums.size), "exceeded": int(over.size),
                "first_at_s": (int(over[0]) + w - 1) * t_s if over.size else None,
                "diverged": bool(over.size > DIVERGED_FRACTION * sums.size)}
