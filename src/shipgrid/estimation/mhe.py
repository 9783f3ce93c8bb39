"""The moving-horizon estimator in the measurement step, its arrival cost from the EKF.

**Problem.** On the augmented model of :mod:`.model`, its process noise made explicit,
z_{i+1} = f(z_i, u_i, d_i) + w_i, y_i = H_z z_i + v_i (w ~ N(0, Q), v ~ N(0, R), the
EKF's covariances, :func:`~.ekf.covariances`), at every sample t_k the estimator solves,
over the window of the last N = ``estimation.horizon`` intervals,

    min   ‖z_{k−N} − ẑ_{k−N}‖²_{P_{k−N}⁻¹} + Σ_{i=k−N+1}^{k} ‖y_i − H_z z_i‖²_{R⁻¹}
                                           + Σ_{i=k−N}^{k−1} ‖w_i‖²_{Q⁻¹}
    s.t.  z_{i+1} = f(z_i, u_i, d_i) + w_i,   z_lo ≤ z_i ≤ z_hi   (i = k−N … k),

and hands the controller x̂_k = z_k[:nx] (and the forecast completed as the EKF's). The
bounds: every bus voltage positive (≥ 1 % of V_ref, where the constant-power loads' currents
P/V are finite) and every state of charge in [0, 1]; the other states are free.

**Arrival cost.** The first term stands for the cost of the measurements before the
window: the EKF run alongside on the same model (:class:`~.ekf.ExtendedKalmanFilter`)
supplies its filtered estimate and covariance (ẑ_{k−N}, P_{k−N}) = (z_{k−N|k−N},
P_{k−N|k−N}), the arrival cost Z_{k−N}(z) ≈ ‖z − ẑ_{k−N}‖²_{P_{k−N}⁻¹} of Rao, Rawlings &
Mayne (2003), *Constrained state estimation for nonlinear discrete-time systems: stability
and moving horizon approximations*, IEEE Trans. Autom. Control 48(2), 246–258, §IV (the
EKF's Riccati recursion approximating the arrival cost; Rawlings, Mayne & Diehl, *Model
Predictive Control*, 2nd ed., §4.3). For a linear model without active bounds the problem
is the least-squares problem that the Kalman filter solves recursively, so the estimator
then returns the filter's z_{k|k} exactly (Rao, Rawlings & Lee 2001, Automatica 37, 1619).
Until the window is full (the first N samples after a reset) the estimate is the EKF's.

**Solver.** A Gauss–Newton SQP: at the iterate z̄ the dynamics are linearised,
z_{i+1} = f(z̄_i) + A_i (z_i − z̄_i) + w_i (A_i = ∂f/∂z, exact), and the cost, already
quadratic, is kept: a convex QP. One step per sample, from the last solution shifted by one
sample (its new last state the EKF's z_k), clipped into the bounds: the real-time iteration
of the MHE (Kühl, Diehl, Kraus, Schlöder & Bock 2011, *A real-time algorithm for moving
horizon state and parameter estimation*, Comput. Chem. Eng. 35, 71–83), which on a linear
model is the exact solution. The QP is solved in two stages:

1. Without its bounds it is the least-squares problem of the linearised window, whose
   minimiser the Kalman filter forward and the modified Bryson–Frazier smoother backward
   give (:func:`window_smoother`: O(n_z³) a stage, no matrix inverse, one compiled
   CasADi function, evaluated in place). Where that window satisfies every bound it is the
   QP's solution (the QP is convex), and the estimate.
2. Otherwise (a bound active, or not a number) the QP with its bounds, in the
   stage-ordered steps [Δζ_0, ω_0, Δζ_1, …, Δζ_N] (ζ = z ⊘ σ, every state in units of its
   process noise per sample σ = √diag Q, and ω = w ⊘ σ, whose weight is then the
   identity; :func:`window_qp`, compiled), is solved by HPIPM, and where HPIPM stops
   unsolved by CasADi's active-set ``qrqp`` (:func:`bounded_solvers`).

A QP that is not a number or that neither solves leaves the EKF's estimate for that
sample (counted in :attr:`MovingHorizonEstimator.failures`).

With a measurement delay the window ends at the measurement's time and its estimate is
predicted forward (:class:`~.base.Estimator`). After a plant event the EKF alongside goes on
on the new topology, its estimate and covariance carried across, and the window starts
again there: until it is full the estimate is the EKF's. The smoother and the QP of every
topology the run's events produce are built before the run. The innovation test
(:class:`~.base.Estimator`) is on the EKF's innovations: the model and the covariances are
the estimator's.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..controllers.evaluation import BufferedFunction, quiet_stdout
from ..errors import ConfigError
from ..plant.events import Event
from .base import Estimator, Interval
from .ekf import ExtendedKalmanFilter, sequential_correction
from .model import AugmentedModel, covariances
from .settings import EstimationSettings

V_MIN_FRACTION = 0.01
"""A bus voltage is at least this fraction of V_ref: positive, where the constant-power
load's current P/V, which the interval map evaluates, is finite."""
HPIPM_OPTIONS: dict[str, Any] = {"mode": "speed", "iter_max": 50, "res_g_max": 1e-8,
                                 "res_b_max": 1e-8, "res_d_max": 1e-8, "res_m_max": 1e-6}
"""HPIPM's options: its fastest mode; the residuals to 1e-8 in the scaled QP, the complementarity
to 1e-6 (every free variable has bounds at ±1e8, CasADi's infinity for HPIPM, whose
complementarity converges slowly: 1e-8 is not reached in 50 iterations)."""
QRQP_OPTIONS: dict[str, Any] = {"max_iter": 1000, "print_iter": False, "print_header": False,
                                "print_info": False, "error_on_fail": False}
"""qrqp's options: silent; at most 1000 active-set changes (one per iteration)."""


def state_bounds(aug: AugmentedModel) -> tuple[FloatArray, FloatArray]:
    """(z_lo, z_hi): every live bus voltage ≥ :data:`V_MIN_FRACTION` V_ref, every SOC in [0, 1].

    The other states are free (a dead bus's voltage too: the topology holds it at zero).
    """
    m = aug.model
    lo, hi = np.full(aug.nz, -np.inf), np.full(aug.nz, np.inf)
    lo[m.bus_slice] = np.where(m.bus_live > 0, V_MIN_FRACTION * m.grid.V_ref, -np.inf)
    lo[m.soc_slice], hi[m.soc_slice] = 0.0, 1.0
    return lo, hi


def window_qp(aug: AugmentedModel, settings: EstimationSettings,
              bounds: tuple[FloatArray, FloatArray]) -> ca.Function:
    """The Gauss–Newton QP of the window at the iterate (module docstring), in Δζ and ω.

    ``mhe_qp(Zbar, prior, Pinv, Y, U, D) → (h, g, a, b, lbx, ubx)``: ``Zbar`` the iterate
    ζ̄_0…ζ̄_N (nz × (N+1)), ``prior`` ẑ_{k−N} ⊘ σ, ``Pinv`` the scaled P_{k−N}⁻¹
    (Σ P⁻¹ Σ), ``Y`` the measurements y_{k−N+1}…y_k (ny × N), ``U``, ``D`` the inputs and
    forecast loads of the intervals (nu × N, nd × N). The QP is min ½ vᵀ h v + gᵀ v,
    a v = b, lbx ≤ v ≤ ubx over the stage-ordered v = [Δζ_0, ω_0, …, Δζ_N], with the gaps
    ``A_i Δζ_i + ω_i − Δζ_{i+1} = ζ̄_{i+1} − f(z̄_i) ⊘ σ`` (equalities, a = b)
    (A_i = Σ⁻¹ ∂f/∂z Σ) and the bounds ``z_lo ⊘ σ − ζ̄_i ≤ Δζ_i ≤ z_hi ⊘ σ − ζ̄_i``.
    """
    n, nz, ny, m = settings.horizon, aug.nz, aug.ny, aug.model
    q, r = covariances(aug, settings)
    sigma = ca.DM(np.sqrt(q))
    zbar, prior = ca.SX.sym("Zbar", nz, n + 1), ca.SX.sym("prior", nz)
    p_inv = ca.SX.sym("Pinv", nz, nz)
    y, u, d = ca.SX.sym("Y", ny, n), ca.SX.sym("U", m.nu, n), ca.SX.sym("D", m.nd, n)
    z_next, jac = aug.transition.map(n)(ca.repmat(sigma, 1, n) * zbar[:, :n], u, d)
    h_s = ca.sparsify(ca.DM(aug.output_map * np.sqrt(q)[None, :]))
    weighted = h_s.T @ ca.diag(ca.DM(1.0 / r))  # H_σᵀ R⁻¹
    eye = ca.SX(ca.DM.eye(nz))
    blocks, grads, rows, gaps = [p_inv], [p_inv @ (zbar[:, 0] - prior)], [], []
    width = (2 * n + 1) * nz
    for i in range(n):
        a_i = ca.diag(1.0 / sigma) @ jac[:, i * nz:(i + 1) * nz] @ ca.diag(sigma)
        rows.append(ca.horzcat(ca.SX(nz, 2 * i * nz), a_i, eye, -eye,
                               ca.SX(nz, width - (2 * i + 3) * nz)))
        gaps.append(zbar[:, i + 1] - z_next[:, i] / sigma)
        blocks += [eye, ca.SX(weighted @ h_s)]
        grads += [ca.SX.zeros(nz), -weighted @ (y[:, i] - h_s @ zbar[:, i + 1])]
    free = ca.DM.inf(nz)
    lbx = ca.vertcat(*(part for i in range(n + 1)
                       for part in (ca.DM(bounds[0]) / sigma - zbar[:, i], -free)))
    ubx = ca.vertcat(*(part for i in range(n + 1)
                       for part in (ca.DM(bounds[1]) / sigma - zbar[:, i], free)))
    return ca.Function("mhe_qp", [zbar, prior, p_inv, y, u, d],
                       [ca.diagcat(*blocks), ca.densify(ca.vertcat(*grads)), ca.vertcat(*rows),
                        ca.vertcat(*gaps), lbx[:width], ubx[:width]],
                       ["Zbar", "prior", "Pinv", "Y", "U", "D"],
                       ["h", "g", "a", "b", "lbx", "ubx"])


def window_smoother(aug: AugmentedModel, settings: EstimationSettings) -> ca.Function:
    """The unconstrained minimiser of the window's QP by its Riccati recursion.

    ``mhe_smoother(Zbar, prior, P, Y, U, D) → Z``, unscaled: ``Zbar`` the iterate
    z̄_0…z̄_N (nz × (N+1)), ``prior`` ẑ_{k−N}, ``P`` P_{k−N}, ``Y``, ``U``, ``D`` as
    :func:`window_qp`'s. In the steps Δz = z − z̄ the QP without its bounds is the
    least-squares problem of the linearised window, Δz_{i+1} = A_i Δz_i + c_i + w_i
    (c_i = f(z̄_i, u_i, d_i) − z̄_{i+1}), y_i − H_z z̄_i = H_z Δz_i + v_i, Δz_0 ~
    N(ẑ_{k−N} − z̄_0, P_{k−N}), whose minimiser is the fixed-interval smoother's: the Kalman
    filter forward, from m_0 = ẑ_{k−N} − z̄_0, P_0 = P_{k−N},

        m⁻_{i+1} = A_i m_i + c_i,   P⁻_{i+1} = A_i P_i A_iᵀ + Q,
        (m_{i+1}, P_{i+1}) = (m⁻_{i+1}, P⁻_{i+1}) corrected by y_{i+1} − H_z z̄_{i+1}

    one signal at a time (:func:`~.ekf.sequential_correction`: gains k_j, innovations ν_j,
    variances s_j), then the modified Bryson–Frazier recursion backward (Bierman 1973,
    *Fixed interval smoothing with discrete measurements*, Int. J. Control 18(1), 65–75),
    without a matrix inverse: from λ_N = 0, at every stage the signals in reverse order,

        λ ← (I − k_j h_j)ᵀ λ − h_jᵀ ν_j / s_j,   then   λ_{i−1} = A_{i−1}ᵀ λ,
        Δz_i = m_i − P_i λ_i,

    and Z = z̄ + Δz.
    """
    n, nz, ny, m = settings.horizon, aug.nz, aug.ny, aug.model
    q, r = covariances(aug, settings)
    h = ca.DM(aug.output_map)
    mean, p = ca.SX.sym("m", nz), ca.SX.sym("P", nz, nz)
    z_i, z_next, y = ca.SX.sym("zbar", nz), ca.SX.sym("zbar_next", nz), ca.SX.sym("y", ny)
    u, d = ca.SX.sym("u", m.nu), ca.SX.sym("d", m.nd)
    f, a = aug.transition(z_i, u, d)
    m_new, p_new, _, gains = sequential_correction(aug, r, a @ mean + f - z_next,
                                                   a @ p @ a.T + ca.diag(ca.DM(q)),
                                                   y - h @ z_next)
    # one stage each, called N times: the code holds each once (never inlined)
    forward = ca.Function("mhe_forward", [mean, p, z_i, z_next, y, u, d],
                          [m_new, p_new, a, ca.horzcat(*(k for _, k, _ in gains)),
                           ca.vertcat(*(c for _, _, c in gains))], {"never_inline": True})
    lam, gain, scaled = ca.SX.sym("lam", nz), ca.SX.sym("K", nz, ny), ca.SX.sym("c", ny)
    a_sym, back = ca.SX.sym("A", a.sparsity()), ca.SX(lam)
    for j in reversed(range(ny)):
        back[gains[j][0]] -= ca.dot(gain[:, j], back) + scaled[j]
    backward = ca.Function("mhe_backward", [lam, a_sym, gain, scaled], [a_sym.T @ back],
                           {"never_inline": True})
    zbar, prior = ca.SX.sym("Zbar", nz, n + 1), ca.SX.sym("prior", nz)
    ys, us, ds = ca.SX.sym("Y", ny, n), ca.SX.sym("U", m.nu, n), ca.SX.sym("D", m.nd, n)
    means, covs, stages = [prior - zbar[:, 0]], [p], []
    for i in range(n):
        out = forward(means[-1], covs[-1], zbar[:, i], zbar[:, i + 1], ys[:, i], us[:, i],
                      ds[:, i])
        means.append(out[0])
        covs.append(out[1])
        stages.append(out[2:])
    lam, steps = ca.SX.zeros(nz), [means[n]]
    for i in reversed(range(n)):
        lam = backward(lam, *stages[i])
        steps.insert(0, means[i] - covs[i] @ lam)
    return ca.Function("mhe_smoother", [zbar, prior, p, ys, us, ds],
                       [zbar + ca.horzcat(*steps)], ["Zbar", "prior", "P", "Y", "U", "D"],
                       ["Z"])


def bounded_solvers(qp: ca.Function) -> tuple[ca.Function, ca.Function]:
    """HPIPM's and CasADi's ``qrqp`` ``conic`` for the QPs of ``qp`` (:func:`window_qp`).

    HPIPM (a Riccati-based interior point method on the QP's stage structure) first; where
    it stops unsolved (status 2, its step too small: measurements thousands of volts outside
    a bound) ``qrqp``, a primal–dual active-set method on the sparse KKT system, which
    solves those QPs, its active bounds met exactly, in several times HPIPM's time. Both
    are called on their own with ``qp``'s outputs as CasADi matrices: CasADi 3.8's HPIPM
    interface crashes inside an MX function and, through ``Function.buffer()``, answers
    every call with the QP of its first.
    """
    sparsity = {"h": qp.sparsity_out("h"), "a": qp.sparsity_out("a")}
    with quiet_stdout():
        hpipm = ca.conic("mhe_hpipm", "hpipm", sparsity,
                         {"hpipm": HPIPM_OPTIONS, "error_on_fail": False})
    return hpipm, ca.conic("mhe_qrqp", "qrqp", sparsity, QRQP_OPTIONS)


class Window(NamedTuple):
    """The MHE's functions on one augmented model (:meth:`MovingHorizonEstimator.window`)."""

    smoother: BufferedFunction
    """:func:`window_smoother`, evaluated in place."""
    qp: ca.Function
    """:func:`window_qp`."""
    solvers: tuple[ca.Function, ca.Function]
    """:func:`bounded_solvers`."""
    lo: FloatArray
    """z_lo of :func:`state_bounds`."""
    hi: FloatArray
    """z_hi of :func:`state_bounds`."""
    sigma: FloatArray
    """σ = √diag Q, the states' scales."""


class MovingHorizonEstimator(Estimator):
    """The MHE of the module, by the :class:`~shipgrid.loop.measurement.Observer` protocol.

    Parameters
    ----------
    aug
        The augmented model (the controller's own model, the measured rows).
    settings
        The ``[estimation]`` table: covariances, ``horizon``, forecast, innovation test.
    x0
        The initial state (the prior of the EKF alongside).
    d0
        The loads at t = 0 (the EKF's prior of the disturbances, and the states' scales).
    compiled
        Compile the EKF's and the QP's functions to C (False: CasADi's virtual machine).
    delay, events
        The measurement delay (samples) and the run's events (:class:`~.base.Estimator`).

    Attributes
    ----------
    ekf
        The EKF alongside: the arrival cost, the estimate until the window is full.
    failures
        Samples whose QP neither HPIPM nor qrqp solved, or was not a number (their
        estimate the EKF's); :class:`~.base.Estimator`'s.

    Notes
    -----
    Its records are :class:`~.base.Estimator`'s.
    """

    name = "mhe"

    def __init__(self, aug: AugmentedModel, settings: EstimationSettings, x0: FloatArray,
                 d0: FloatArray, compiled: bool = True, *, delay: int = 0,
                 events: Sequence[Event] = ()) -> None:
        q, _ = covariances(aug, settings)
        if not np.all(q > 0.0):
            raise ConfigError("estimation.q_V and estimation.q_A must be positive for "
                              "estimation.estimator = \"mhe\": its states are scaled by "
                              "their process noise")
        super().__init__(aug, settings, x0, d0, compiled=compiled, delay=delay, events=events)
        self.ekf = ExtendedKalmanFilter(aug, settings, x0, d0, compiled, events=events)
        self.compiled_reason = self.ekf.compiled_reason
        self._windows: dict[AugmentedModel, Window] = {}
        for topology in self.topologies:
            self.window(topology)
        n = settings.horizon
        self._posteriors: deque[tuple[FloatArray, FloatArray]] = deque(maxlen=n + 1)
        self._y: deque[FloatArray] = deque(maxlen=n)
        self._intervals: deque[Interval] = deque(maxlen=n)
        self._solution: FloatArray | None = None

    def window(self, aug: AugmentedModel) -> Window:
        """The smoother, the QP and its solvers on ``aug``, built once."""
        if aug not in self._windows:
            bounds = state_bounds(aug)
            # one library each: together they exceed the size compiled
            (smoother,) = self._compiled((window_smoother(aug, self.settings),),
                                         "the MHE's smoother")
            (qp,) = self._compiled((window_qp(aug, self.settings, bounds),), "the MHE's QP")
            self._windows[aug] = Window(BufferedFunction(smoother), qp, bounded_solvers(qp),
                                        *bounds, np.sqrt(covariances(aug, self.settings)[0]))
        return self._windows[aug]

    def _start(self) -> None:
        """Start afresh from the EKF's prior at x0: the window empties (recorded stays)."""
        self.ekf.reset(self._x0)
        self._restart()

    def _restart(self) -> None:
        """Empty the window: the estimate is the EKF's until it is full again."""
        for window in (self._posteriors, self._y, self._intervals):
            window.clear()
        self._solution = None

    @property
    def posterior(self) -> tuple[FloatArray, FloatArray]:
        """The EKF's (z, P): what :meth:`follow` carries across."""
        return self.ekf.posterior

    def _adopt(self, z: FloatArray, p: FloatArray) -> None:
        """The EKF goes on from (z, P) on the new model; the window starts again."""
        self.ekf.aug = self.aug
        self.ekf._adopt(z, p)
        self._restart()

    def _predict(self, z: FloatArray, u: FloatArray, d: FloatArray) -> FloatArray:
        """The EKF's interval map."""
        return self.ekf._predict(z, u, d)

    def _update(self, y: FloatArray, interval: Interval | None) -> tuple[FloatArray, float]:
        """z_{j|j} of the window ending at the measurement y_j (the EKF's until it is full)."""
        eps = self.ekf.advance(y, interval)
        self._posteriors.append(self.ekf.posterior)
        self._y.append(y)
        if interval is not None:
            self._intervals.append(interval)
        z = self._posteriors[-1][0]
        if len(self._posteriors) == self._posteriors.maxlen:
            z = self._solve(z)
        return z.copy(), eps

    def _solve(self, z_k: FloatArray) -> FloatArray:
        """The window's estimate z_k by the SQP (module docstring); the EKF's if it fails."""
        win = self.window(self.aug)
        z_prior, p_prior = self._posteriors[0]
        guess = (np.array([z for z, _ in self._posteriors]) if self._solution is None
                 else np.vstack([self._solution[1:], z_k]))
        window = np.clip(guess, win.lo, win.hi)
        u, d = (np.ravel(column) for column in zip(*self._intervals, strict=True))
        win.smoother(Zbar=window.ravel(), prior=z_prior, P=p_prior.ravel(),
                     Y=np.ravel(self._y), U=u, D=d)
        z: FloatArray | None = win.smoother.outputs["Z"].reshape(window.shape)
        if z is not None and not ((z >= win.lo).all() and (z <= win.hi).all()):
            z = self._bounded(win, window, z_prior, p_prior)  # a bound active, or not a number
        if z is None or not np.isfinite(z).all():
            return self._failed(z_k)
        self._solution = z.copy()
        return self._solution[-1]

    def _bounded(self, win: Window, window: FloatArray, z_prior: FloatArray,
                 p_prior: FloatArray) -> FloatArray | None:
        """The window's QP with its bounds by HPIPM, else qrqp; None if neither solves it."""
        sigma, inputs = win.sigma, win.smoother.inputs
        p_inv = np.linalg.inv(p_prior / np.outer(sigma, sigma))
        out = win.qp.call({"Zbar": ca.DM((window / sigma).T), "prior": ca.DM(z_prior / sigma),
                           "Pinv": ca.DM(p_inv), **{name: ca.DM(inputs[name].reshape(
                               win.qp.size_in(name), order="F")) for name in "YUD"}})
        if not (np.isfinite(out["h"].nonzeros()).all()
                and np.isfinite(out["b"].full()).all()):
            return None
        qp = {"h": out["h"], "g": out["g"], "a": out["a"], "lba": out["b"], "uba": out["b"],
              "lbx": out["lbx"], "ubx": out["ubx"]}
        for solver in win.solvers:
            v = solver.call(qp)["x"]
            if solver.stats()["success"]:
                return (window / sigma + v.full().reshape(-1, self.aug.nz)[0::2]) * sigma
        return None

    def _failed(self, z_k: FloatArray) -> FloatArray:
        """The EKF's z_k, where the window's QP is not a number or is left unsolved."""
        self.failures += 1
        self._solution = None
        return z_k
