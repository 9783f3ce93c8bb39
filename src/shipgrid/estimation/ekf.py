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
(s_d the disturbances' scales, :data:`PRIOR_FRACTION`).
Both steps are one CasADi function of packed arguments, its Jacobian A exact, compiled to
C where the machine has a compiler (:mod:`shipgrid.controllers.codegen`; CasADi's virtual
machine otherwise). The controller receives x̂_k = z_k[:nx] and, with
``estimation.forecast = "estimated"``, the forecast plus E p̂_k on every row (the estimated
deviation held over the horizon).

The innovation test is :class:`~.base.Estimator`'s, on ε_k of this filter.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..controllers.codegen import compiled_functions
from ..controllers.evaluation import BufferedFunction
from .base import Estimator
from .model import AugmentedModel
from .settings import EstimationSettings

SOC_PROCESS_STD = 1e-6
"""Process noise per sample on a state of charge (fraction): its model is exact but for the
converters' losses."""
PRIOR_FRACTION = 0.1
"""The prior standard deviation of every disturbance: this fraction of its scale (the load
at t = 0, the current it draws at V_ref, V_ref; :meth:`~.model.AugmentedModel.scales`): a
model error of 10 % shows as about that much."""


def covariances(aug: AugmentedModel, settings: EstimationSettings
                ) -> tuple[FloatArray, FloatArray]:
    """(diag Q, diag R): the process noise of z and the measurement noise of y."""
    m = aug.model
    q = np.full(aug.nz, settings.q_A ** 2)
    q[m.bus_slice] = q[m.vc_slice] = settings.q_V ** 2
    q[m.soc_slice] = SOC_PROCESS_STD ** 2
    q[aug.nx:aug.nx + m.n_buses] = settings.q_load ** 2
    q_bias = np.full(aug.nx, settings.q_bias_A ** 2)
    q_bias[m.bus_slice] = q_bias[m.vc_slice] = settings.q_bias_V ** 2
    q_bias[m.soc_slice] = SOC_PROCESS_STD ** 2
    q[aug.nx + m.n_buses:] = q_bias[[aug.rows[j] for j in aug.biased]]
    r_all = np.full(aug.nx, settings.std_A ** 2)
    r_all[m.bus_slice] = r_all[m.vc_slice] = settings.std_V ** 2
    r_all[m.soc_slice] = settings.std_soc ** 2
    return q, r_all[list(aug.rows)]


def prior_variances(aug: AugmentedModel, settings: EstimationSettings, d0: FloatArray
                    ) -> FloatArray:
    """The prior variances diag P_0 of the filter, the disturbances' from the loads ``d0``.

    The states': their process noise per sample; the disturbances': (:data:`PRIOR_FRACTION`
    × their scale)² (:meth:`~.model.AugmentedModel.scales` at ``d0``).
    """
    prior, _ = covariances(aug, settings)
    prior[aug.nx:] = (PRIOR_FRACTION * aug.scales(d0)[aug.nx:]) ** 2
    return prior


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
                     ) -> tuple[ca.Function, ca.Function]:
    """The ``correct`` and ``step`` (predict, then correct) functions.

    ``correct(z, P, y) → (z_new, P_new, eps)``, ``step(z, P, u, d, y) → (z_new, P_new, eps)``
    (P column-major, ε the normalised innovation squared).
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
    return correct, step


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
        The loads at t = 0 (the prior of the disturbances, :data:`PRIOR_FRACTION`).
    compiled
        Compile the filter's functions to C (False: CasADi's virtual machine).

    Notes
    -----
    Its records are :class:`~.base.Estimator`'s.
    """

    name = "ekf"

    def __init__(self, aug: AugmentedModel, settings: EstimationSettings, x0: FloatArray,
                 d0: FloatArray, compiled: bool = True) -> None:
        super().__init__(aug, settings)
        functions: tuple[ca.Function, ...] = filter_functions(aug, settings)
        if compiled:
            functions, self.compiled_reason = compiled_functions(functions, label="the EKF")
        self._correct, self._step = (BufferedFunction(f) for f in functions)
        self._d0 = np.asarray(d0, float)
        self._z, self._p = np.zeros(aug.nz), np.zeros(aug.nz * aug.nz)
        self._u: FloatArray | None = None
        self._d: FloatArray | None = None
        self.reset(x0)

    def reset(self, x0: FloatArray) -> None:
        """Start afresh from the prior z_0 = [x0; 0; 0], P_0 of the module (the loads d0).

        The next :meth:`estimate` corrects that prior only (no prediction); what was
        recorded so far stays.
        """
        aug = self.aug
        self._z = np.concatenate([np.asarray(x0, float), np.zeros(aug.nz - aug.nx)])
        self._p = np.diag(prior_variances(aug, self.settings, self._d0)).ravel(order="F")
        self._u = self._d = None

    @property
    def posterior(self) -> tuple[FloatArray, FloatArray]:
        """(z_k, P_k) of the last correction (copies; P as an nz × nz matrix)."""
        nz = self.aug.nz
        return self._z.copy(), self._p.reshape(nz, nz, order="F").copy()

    def advance(self, y: FloatArray, d: FloatArray) -> float:
        """Predict (but at the first sample) and correct by ``y``; d the next interval's load.

        Returns ε_k, the normalised innovation squared.
        """
        if self._u is not None and self._d is not None:
            f = self._step
            f(z=self._z, P=self._p, u=self._u, d=self._d, y=y)
        else:
            f = self._correct
            f(z=self._z, P=self._p, y=y)
        out = f.outputs
        self._z, self._p = out["z_new"].copy(), out["P_new"].copy()
        self._d = np.asarray(d, float)
        return float(out["eps"][0])

    def estimate(self, y: FloatArray, forecast: FloatArray) -> tuple[FloatArray, FloatArray]:
        """x̂_k and the forecast, from the measured signals ``y`` at t_k (module docstring)."""
        tic = time.perf_counter()
        eps = self.advance(y, forecast[0])
        return self.publish(self._z, forecast, eps, tic)

    def applied(self, u: FloatArray) -> None:
        """The input held over [t_k, t_k+1): the next prediction's."""
        self._u = np.asarray(u, float)
