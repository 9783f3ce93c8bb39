"""Reference estimators: the estimation problem of docs/nmpc.md §12 stated to do-mpc.

:class:`DoMPCEstimator` puts do-mpc's moving-horizon estimator (``do_mpc.estimator.MHE``)
or its extended Kalman filter (``do_mpc.estimator.EKF``) on the augmented model of
:mod:`shipgrid.estimation.model`, through do-mpc's public API, with the model construction
of :mod:`.dompc` (:func:`~.dompc.declare`). It implements the
:class:`~shipgrid.loop.measurement.Observer` protocol and keeps the records of
:class:`~shipgrid.estimation.base.Estimator`, so that the bench
(:mod:`.estimation`) replays the same measurements into it and into shipgrid's estimators.

How do-mpc states the problem, compared with :mod:`shipgrid.estimation.mhe`:

- **Model.** Continuous time, z = [x; p; b], ẋ = f(x, u, d + E p), ṗ = ḃ = 0, the
  measurement y = H_z z + v. do-mpc discretises it itself: its MHE by Radau collocation
  (``nmpc.degree`` points × ``nmpc.elements`` elements per t_s, the map shipgrid's filter
  uses), its EKF by CasADi's IDAS integrator over t_s, which also integrates the Riccati
  equation Ṗ = A P + P Aᵀ + Q_c (A = ∂f/∂z at the interval's start).
- **Noise.** do-mpc's process noise is continuous: a w_c held over each interval, added to
  ż, moves z by ≈ w_c t_s. So Q_c = Q / t_s for its EKF, and its MHE weighs w_c by
  P_w = diag(t_s² / q), both the discrete Q of :func:`~shipgrid.estimation.model.covariances`;
  R is the same.
- **Arrival cost.** do-mpc's MHE weighs the window's first state against its own previous
  estimate of it by a fixed P_x, here P_0⁻¹ (the prior of
  :func:`~shipgrid.estimation.model.prior_variances`); shipgrid's takes the EKF's updated
  (ẑ_{k−N}, P_{k−N}). Its inputs are decision variables, fixed by measuring them exactly
  (the measured u_{k−1} beside y_k, do-mpc's convention). The bus voltages' lower bound is
  shipgrid's (:func:`~shipgrid.estimation.mhe.state_bounds`). IPOPT solves every window
  to convergence from the last solution.
- **The first sample.** do-mpc's EKF always predicts before it corrects: the first sample's
  estimate is the prior (shipgrid's corrects it by y_0); do-mpc's MHE pads the window with
  the first measurements until it is full.
"""

from __future__ import annotations

import warnings
from collections import deque
from typing import Any

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..estimation.base import Estimator, Interval
from ..estimation.mhe import state_bounds
from ..estimation.model import AugmentedModel, covariances
from ..estimation.settings import EstimationSettings
from .dompc import DEFAULT_NLPSOL_OPTS, declare, do_mpc, load_names

KINDS = ("mhe", "ekf")
"""do-mpc's estimators: ``do_mpc.estimator.MHE`` and ``do_mpc.estimator.EKF``."""


def augmented_model(aug: AugmentedModel, kind: str) -> Any:
    """The augmented model of ``aug`` as a continuous do-mpc model (module docstring).

    The states are named as shipgrid's, the disturbances ``z<i>``; with ``kind = "mhe"``
    every state has process noise and the inputs are measured (exactly) beside y.
    """
    m = aug.model
    dm = do_mpc.model.Model("continuous", "SX")
    x, u, d = declare(dm, m, m.input_names, load_names(m))
    extra = [dm.set_variable("_x", f"z{i}") for i in range(aug.nx, aug.nz)]
    z = ca.vertcat(x, *extra)
    p = z[aug.nx:aug.nx + m.n_buses]
    rhs = ca.vertcat(m.rhs(x, u, d + ca.DM(aug.disturbance_map) @ p), ca.SX(len(extra), 1))
    for i, name in enumerate((*m.state_names, *(f"z{i}" for i in range(aug.nx, aug.nz)))):
        dm.set_rhs(name, rhs[i], process_noise=kind == "mhe")
    dm.set_meas("y", ca.DM(aug.output_map) @ z, meas_noise=True)
    if kind == "mhe":
        dm.set_meas("u_meas", u, meas_noise=False)
    dm.setup()
    return dm


class DoMPCEstimator(Estimator):
    """do-mpc's MHE or EKF on the augmented model, by the ``Observer`` protocol.

    Parameters
    ----------
    aug
        The augmented model (the controller's own model, the measured rows).
    settings
        The ``[estimation]`` table: Q, R (:func:`~shipgrid.estimation.model.covariances`) and
        the MHE's ``horizon``.
    x0, d0
        The initial state and the loads at t = 0: the prior z_0 = [x0; 0], P_0.
    kind
        ``"mhe"`` or ``"ekf"`` (:data:`KINDS`).
    degree, elements
        The MHE's collocation (the NMPC's, which shipgrid's filter shares).

    Notes
    -----
    The innovation test does not apply: every ε_k is recorded as NaN. do-mpc keeps its
    state inside its objects; :meth:`reset` builds them afresh. It does not follow plant
    events.
    """

    def __init__(self, aug: AugmentedModel, settings: EstimationSettings, x0: FloatArray,
                 d0: FloatArray, kind: str, *, degree: int = 3, elements: int = 2) -> None:
        super().__init__(aug, settings, x0, d0)
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        self.name = f"do-mpc-{kind}"
        self.kind, self.compiled_reason = kind, "do-mpc: CasADi's virtual machine"
        self._collocation = (degree, elements)
        q, r = covariances(aug, settings)
        self._q_c, self._r = np.diag(q / aug.t_s), np.diag(r)
        self._intervals: deque[FloatArray] = deque(maxlen=settings.horizon)
        self.reset(x0)

    def _start(self) -> None:
        """Build do-mpc's estimator afresh from the prior at x0 (what was recorded stays)."""
        aug = self.aug
        z0, prior = self.prior(aug)
        with warnings.catch_warnings():
            # do-mpc 5.1 calls NumPy functions on CasADi values while it sets up
            warnings.filterwarnings("ignore", message=r"\s*casadi: a numpy function",
                                    category=FutureWarning)
            model = augmented_model(aug, self.kind)
            est = (self._mhe(model, prior) if self.kind == "mhe"
                   else do_mpc.estimator.EKF(model))
            if self.kind == "ekf":
                est.settings.t_step = aug.t_s
                est.P0 = np.diag(prior)
            self._tvp = est.get_tvp_template()
            est.set_tvp_fun(lambda t_now: self._tvp)
            est.setup()
            est.x0 = z0
            est.set_initial_guess()
        self._est, self._z = est, z0
        self._intervals.clear()

    def _mhe(self, model: Any, prior: FloatArray) -> Any:
        """do-mpc's MHE on ``model``: settings, objective, bounds, scaling (not set up)."""
        aug, s = self.aug, self.settings
        q, r = covariances(aug, s)
        mhe = do_mpc.estimator.MHE(model)
        cfg = mhe.settings
        cfg.n_horizon, cfg.t_step, cfg.meas_from_data = s.horizon, aug.t_s, True
        cfg.state_discretization, cfg.collocation_type = "collocation", "radau"
        cfg.collocation_deg, cfg.collocation_ni = self._collocation
        cfg.store_full_solution = cfg.store_lagr_multiplier = False
        cfg.nlpsol_opts = dict(DEFAULT_NLPSOL_OPTS)
        mhe.set_default_objective(P_x=np.diag(1.0 / prior), P_v=np.diag(1.0 / r),
                                  P_w=np.diag(aug.t_s ** 2 / q))
        names = (*aug.model.state_names, *(f"z{i}" for i in range(aug.nx, aug.nz)))
        lo = state_bounds(aug)[0]
        for name, bound, scale in zip(names, lo, aug.scales(self._d0), strict=True):
            if np.isfinite(bound):
                mhe.bounds["lower", "_x", name] = bound
            mhe.scaling["_x", name] = scale
        return mhe

    def _update(self, y: FloatArray, interval: Interval | None) -> tuple[FloatArray, float]:
        """do-mpc's estimate from y_j, ``interval`` the input measured beside it and its load.

        ε is NaN (the innovation test does not apply).
        """
        if self.kind == "mhe":
            u = np.zeros(self.aug.model.nu) if interval is None else interval[0]
            if interval is not None:
                self._intervals.append(interval[1])
            for j, d in enumerate(self._window_loads()):
                self._tvp["_tvp", j] = d
            self._z = np.asarray(self._est.make_step(np.r_[y, u])).ravel()
        elif interval is not None:
            self._tvp.master = ca.DM(interval[1])
            self._z = np.asarray(self._est.make_step(np.asarray(y, float).reshape(-1, 1),
                                                     interval[0].reshape(-1, 1), self._q_c,
                                                     self._r)).ravel()
        return self._z.copy(), float("nan")

    def _window_loads(self) -> list[FloatArray]:
        """The loads of the MHE's N intervals, the first padding a window not yet full."""
        loads = list(self._intervals) or [self._load]
        return [loads[0]] * (self.settings.horizon - len(loads)) + loads

    def _predict(self, z: FloatArray, u: FloatArray, d: FloatArray) -> FloatArray:
        """The augmented model's interval map (shipgrid's, on CasADi's virtual machine)."""
        return np.asarray(self.aug.transition(z, u, d)[0], float).ravel()
