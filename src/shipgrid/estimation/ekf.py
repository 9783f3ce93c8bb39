"""The extended Kalman filter in the measurement step.

On the augmented model of :mod:`.model` (z = [x; p], the controller's own Radau map, every
bus's load disturbance p a random walk), at every sample t_k, with u_{k−1} the input held
over the last interval and d_{k−1} the load the forecast gave for it:

    predict   z⁻ = f(z_{k−1}, u_{k−1}, d_{k−1}),   P⁻ = A P_{k−1} Aᵀ + Q,   A = ∂f/∂z,
    correct   ν = y_k − H z⁻,   S = H P⁻ Hᵀ + R,   K = P⁻ Hᵀ S⁻¹,
              z_k = z⁻ + K ν,   P_k = (I − K H) P⁻,

computed one measured signal j at a time (R is diagonal, each row h_j of H has ones at a
state and at its bias): s_j = h_j P h_jᵀ + r_j, k_j = P h_jᵀ / s_j, z += k_j ν_j,
P −= k_j (P h_jᵀ)ᵀ, ν_j = y_j − h_j z with the z updated so far. This is the batch update
exactly (the sequential factorisation of S), without a matrix inverse, and
ε = Σ_j ν_j² / s_j = νᵀ S⁻¹ ν;

the first sample correcting the prior z_0 = [x_0; 0; 0], P_0 = diag(Q_x, (s_d/10)²) only
(s_d the disturbances' scales, :data:`~.model.PRIOR_FRACTION`; Q and R
:func:`~.model.covariances`). Both steps are one CasADi function of packed arguments, its
Jacobian A exact, compiled to C where the machine has a compiler
(:mod:`shipgrid.controllers.codegen`; CasADi's virtual machine otherwise), as is the
prediction z⁺ = f(z, u, d) alone, which carries a delayed estimate forward. The controller
receives x̂_k = z_k[:nx] and, with ``estimation.forecast = "estimated"``, the forecast plus
E p̂_k on every row (the estimated deviation held over the horizon).

With a measurement delay the filter runs at the measurement's time and its estimate is
predicted forward; after a plant event it goes on on the new topology, its z and P carried
across (:class:`~.base.Estimator`). Its functions for every topology the run's events
produce are built before the run. The innovation test is :class:`~.base.Estimator`'s, on ε_k
of this filter.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..controllers.evaluation import BufferedFunction
from ..plant.events import Event
from .base import Estimator, Interval
from .model import AugmentedModel, covariances
from .settings import EstimationSettings

Gain = tuple[list[int], ca.SX, ca.SX]
"""One signal's correction: the columns of h_j, k_j and ν_j / s_j."""


def sequential_correction(aug: AugmentedModel, r: FloatArray, z: ca.SX, p: ca.SX, y: ca.SX
                          ) -> tuple[ca.SX, ca.SX, ca.SX, list[Gain]]:
    """The correction of the module by ``y``, one signal at a time: (z_k, P_k, ε_k, gains).

    ``r`` the diagonal of R; P_k symmetrised, ½ (P + Pᵀ); ``gains`` every signal's
    (columns of h_j, k_j, ν_j / s_j), in order.
    """
    eps, gains = ca.SX(0), []
    for j in range(aug.ny):  # one signal at a time: R is diagonal
        cols = [int(c) for c in np.flatnonzero(aug.output_map[j])]
        ph = ca.sum2(p[:, cols])  # P h_jᵀ, h_j having ones at cols
        s = ca.sum1(ph[cols]) + r[j]
        nu = y[j] - ca.sum1(z[cols])
        k = ph / s
        z = z + k * nu
        p = p - k @ ph.T
        eps = eps + nu * nu / s
        gains.append((cols, k, nu / s))
    return z, 0.5 * (p + p.T), eps, gains


def filter_functions(aug: AugmentedModel, settings: EstimationSettings
                     ) -> tuple[ca.Function, ca.Function, ca.Function]:
    """The ``correct``, ``step`` (predict, then correct) and ``predict`` functions.

    ``correct(z, P, y) → (z_new, P_new, eps)``, ``step(z, P, u, d, y) → (z_new, P_new, eps)``
    (P column-major, ε the normalised innovation squared), ``predict(z, u, d) → z_next``.
    """
    nz, ny, m = aug.nz, aug.ny, aug.model
    q, r = covariances(aug, settings)

    def corrected(z: ca.SX, p: ca.SX, y: ca.SX) -> list[ca.SX]:
        z_new, p_new, eps, _ = sequential_correction(aug, r, z, p, y)
        return [z_new, ca.vec(p_new), eps]

    z, p_vec, y = ca.SX.sym("z", nz), ca.SX.sym("P", nz * nz), ca.SX.sym("y", ny)
    u, d = ca.SX.sym("u", m.nu), ca.SX.sym("d", m.nd)
    p = ca.reshape(p_vec, nz, nz)
    outs = ["z_new", "P_new", "eps"]
    correct = ca.Function("ekf_correct", [z, p_vec, y], corrected(z, p, y), ["z", "P", "y"],
                          outs)
    z_pred, a = aug.transition(z, u, d)
    p_pred = a @ p @ a.T + ca.diag(q)
    step = ca.Function("ekf_step", [z, p_vec, u, d, y], corrected(z_pred, p_pred, y),
                       ["z", "P", "u", "d", "y"], outs)
    predict = ca.Function("ekf_predict", [z, u, d], [z_pred], ["z", "u", "d"], ["z_next"])
    return correct, step, predict


class ExtendedKalmanFilter(Estimator):
    """The EKF of the module, by the :class:`~shipgrid.loop.measurement.Observer` protocol.

    Parameters
    ----------
    aug
        The augmented model (the controller's own model, the measured rows).
    settings
        The ``[estimation]`` table: covariances, forecast, innovation test.
    x0
        The initial state (the plant's operating point at t = 0, which the run starts in).
    d0
        The loads at t = 0 (the prior of the disturbances, :data:`~.model.PRIOR_FRACTION`).
    compiled
        Compile the filter's functions to C (False: CasADi's virtual machine).
    delay, events
        The measurement delay (samples) and the run's events (:class:`~.base.Estimator`).

    Notes
    -----
    Its records are :class:`~.base.Estimator`'s.
    """

    name = "ekf"

    def __init__(self, aug: AugmentedModel, settings: EstimationSettings, x0: FloatArray,
                 d0: FloatArray, compiled: bool = True, *, delay: int = 0,
                 events: Sequence[Event] = ()) -> None:
        super().__init__(aug, settings, x0, d0, compiled=compiled, delay=delay, events=events)
        self._kernels: dict[AugmentedModel, tuple[BufferedFunction, ...]] = {}
        for topology in self.topologies:
            self._kernel(topology)
        self._z, self._p = np.zeros(aug.nz), np.zeros(aug.nz * aug.nz)
        self.reset(x0)

    def _kernel(self, aug: AugmentedModel) -> tuple[BufferedFunction, ...]:
        """The ``correct``, ``step`` and ``predict`` functions on ``aug``, built once."""
        if aug not in self._kernels:
            functions = self._compiled(filter_functions(aug, self.settings), "the EKF")
            self._kernels[aug] = tuple(BufferedFunction(f) for f in functions)
        return self._kernels[aug]

    def _start(self) -> None:
        """The prior z_0 = [x0; 0; 0], P_0 of the module; the next correction corrects it."""
        z, p = self.prior(self.aug)
        self._z, self._p = z, np.diag(p).ravel(order="F")

    @property
    def posterior(self) -> tuple[FloatArray, FloatArray]:
        """(z_k, P_k) of the last correction (copies; P as an nz × nz matrix)."""
        nz = self.aug.nz
        return self._z.copy(), self._p.reshape(nz, nz, order="F").copy()

    def _adopt(self, z: FloatArray, p: FloatArray) -> None:
        """Go on from (z, P) on :attr:`aug` (P an nz × nz matrix)."""
        self._z, self._p = z.copy(), p.ravel(order="F").copy()

    def advance(self, y: FloatArray, interval: Interval | None) -> float:
        """Predict over ``interval`` (u, d) and correct by ``y``; only correct without one.

        Returns ε, the normalised innovation squared.
        """
        correct, step, _ = self._kernel(self.aug)
        if interval is None:
            f = correct
            f(z=self._z, P=self._p, y=y)
        else:
            f = step
            f(z=self._z, P=self._p, u=interval[0], d=interval[1], y=y)
        out = f.outputs
        self._z, self._p = out["z_new"].copy(), out["P_new"].copy()
        return float(out["eps"][0])

    def _update(self, y: FloatArray, interval: Interval | None) -> tuple[FloatArray, float]:
        """z_{j|j} and ε_j by :meth:`advance`."""
        eps = self.advance(y, interval)
        return self._z.copy(), eps

    def _predict(self, z: FloatArray, u: FloatArray, d: FloatArray) -> FloatArray:
        """z⁺ = f(z, u, d) on :attr:`aug`."""
        predict = self._kernel(self.aug)[2]
        predict(z=z, u=u, d=d)
        return predict.outputs["z_next"].copy()
