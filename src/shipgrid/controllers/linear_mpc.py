"""Linear MPC: the optimal control problem of the NMPC on a linearised model.

The model is discretised exactly; one convex QP per step goes through CasADi's ``conic``
interface.

**Linear model.** At a linearisation point (x̄, ū, d̄) the plant of docs/model.md §3 is replaced by::

    dx/dt = A x + B u + E d + c,     A = ∂f/∂x,  B = ∂f/∂u,  E = ∂f/∂d  at (x̄, ū, d̄),
                                     c = f(x̄, ū, d̄) − A x̄ − B ū − E d̄,

which equals f at the linearisation point. With u and d held over the sample (ZOH) this
affine ODE is integrated exactly over t_s with one matrix exponential of the augmented
matrix (:func:`scipy.linalg.expm`)::

    expm( [[A, B, E, c],      [[A_d, B_d, E_d, c_d],
           [0, 0, 0, 0]] t_s) = [  0,   I,   0,   0 ], ...]

so that x_{k+1} = A_d x_k + B_d u_k + E_d d_k + c_d (no explicit integration step, which the
stiff model would not allow at t_s = 0.05 s).

**Linearisation point** (:class:`Linearization`):

- ``current`` (default): the measured state x̂, the previously applied input and the load of
  the first forecast interval, anew at every sample (one linearisation, no iteration: the
  "real-time" linear MPC);
- ``nominal``: the initial state of the run, δV = 0 and the load it carries, fixed for the
  whole run (the textbook linear MPC designed once at the nominal operating point).

**QP.** The cost and constraints are those of :class:`~shipgrid.controllers.ocp.OCP`
(docs/nmpc.md §2–§3), with the states eliminated (condensed) through the linear model::

    min  Σ_{j=0}^{N−1} [ Q (Vo_j − V_ref)² + R ‖u_j − u_{j−1}‖² + e Σ_k ψ_k I_{k,j}² ]
         + W Σ_{j=0}^{N−1} (s^V_j + s^I_j)
    s.t. x_0 = x̂,  u_{−1} = u₋,  x_{j+1} = A_d x_j + B_d u_j + E_d d_j + c_d
         |u_j| ≤ δV_max
         |Vo_j − V_ref| ≤ β V_ref + s^V_j,  I_lo − s^I_j ≤ I_j ≤ I_hi + s^I_j,  s ≥ 0

The decision vector is w = [u_0, …, u_{N−1}, s_0, …, s_{N−1}] (N·n_u + 2N entries). The QP
data H, g, A, b are one CasADi function of the parameters
p = [vec A_d, vec B_d, vec E_d, c_d, x̂, u₋, d_0..d_{N−1}, Q, R, e·ψ_scale], built once;
each step evaluates it and calls one ``conic`` solver (default qpOASES, a dense active-set
method, which solves the ~30-variable condensed QP exactly and handles the zero Hessian
of the L1 slacks; HiGHS and OSQP are accepted alternatives).

A failed QP never stops the run: as in the NMPC, the shifted previous plan is applied, or
δV = 0 if no plan is left.

**What the linear model misses, and what it does not.** The only nonlinearity of the model
is the load current P/Vo. Linearised at the measured state it is exact to second order in
the voltage change over the horizon (a few volts under restoration). Its incremental
conductance P/Vo², though, sets the damping of the ≈ 150 Hz bus mode, which is lightly
damped near the droop stability limit (≈ 58.6 MW); a load pulse inside the horizon changes
it, which the linearisation at the present load does not see. The exact ZOH resolves that
mode at the samples; the NMPC's Radau collocation (2 × 3 points per 50 ms) damps it
numerically and mispredicts Vo at the next sample by volts after a load step.
``shipgrid compare --prediction-errors`` measures the three prediction models along a run.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..config_check import enum_value
from ..errors import ConfigError
from ..plant.grid import Grid
from ..plant.model import GridModel
from .allocation import Mode, decision_inputs, input_voltages
from .base import Action, SettingsForecast, StepStats, StepStatus, adapted_to, prepared, restoring
from .evaluation import quiet_stdout
from .ocp import StageSizes
from .penalties import (
    limit_rows,
    limit_slacks,
    plan_slacks,
    ramped_columns,
    slack_weights,
    soft_rows,
    tracking_cost,
)
from .settings import Linearization, NMPCSettings
from .solvers import SolverRecord

QP_SOLVERS: dict[str, dict[str, Any]] = {
    "qpoases": {"printLevel": "none", "error_on_fail": False},
    "highs": {"highs.output_flag": False, "error_on_fail": False},
    "osqp": {"osqp.verbose": False, "osqp.eps_abs": 1e-9, "osqp.eps_rel": 1e-9,
             "osqp.max_iter": 100000, "osqp.polishing": True, "error_on_fail": False},
}
"""The conic plugins accepted for the linear MPC's QP, with their options."""


@dataclass(frozen=True)
class AffineModel:
    """An affine model x' = A x + B u + E d + c (continuous: x' = dx/dt; discrete: x⁺).

    ``B`` has one column per resistive unit (δV_i), ``E`` one per load [P_CPL, P_PPL].
    """

    A: FloatArray
    B: FloatArray
    E: FloatArray
    c: FloatArray

    def __call__(self, x: FloatArray, u: FloatArray, d: FloatArray) -> FloatArray:
        """A x + B u + E d + c."""
        return self.A @ x + self.B @ u + self.E @ d + self.c


def linearize_affine(model: GridModel, x: FloatArray, u: FloatArray, d: FloatArray
                     ) -> AffineModel:
    """The continuous affine model of ``model`` at (x̄, ū, d̄) = (x, u, d).

    A, B, E are the Jacobians of f there and c = f(x̄, ū, d̄) − A x̄ − B ū − E d̄, so the
    affine right-hand side equals f at the linearisation point.
    """
    x, u, d = (np.asarray(v, float).reshape(-1) for v in (x, u, d))
    a, b, e = model.linearize(x, u, d)
    c = model.evaluate(x, u, d) - a @ x - b @ u - e @ d
    return AffineModel(a, b, e, c)


def discretize(lin: AffineModel, t_s: float) -> AffineModel:
    """Exact ZOH discretisation of a continuous affine model over ``t_s``.

    The top block row of expm(M t_s), M = [[A, G], [0, 0]] with G = [B, E, c], is
    [A_d, B_d, E_d, c_d]: the exact solution of the affine ODE over one sample with u and d
    held. The columns of G are first scaled to the norm of A (the similarity
    diag(I, D⁻¹) M diag(I, D) = [[A, G D], [0, 0]] is exact and undone afterwards), so that
    the large entries of c (≈ 10⁷ V/s) do not inflate the number of squarings.
    """
    from scipy.linalg import expm  # here: importing scipy.linalg is slow, and only this needs it

    nx, nu, nd = lin.A.shape[0], lin.B.shape[1], lin.E.shape[1]
    g = np.hstack([lin.B, lin.E, lin.c[:, None]])
    col = np.abs(g).max(axis=0)
    scale = np.where(col > 0, max(float(np.abs(lin.A).max()), 1.0) / np.where(col > 0, col, 1.0),
                     1.0)
    n = nx + g.shape[1]
    m = np.zeros((n, n))
    m[:nx, :nx] = lin.A
    m[:nx, nx:] = g * scale
    phi = expm(m * t_s)[:nx]
    gam = phi[:, nx:] / scale
    return AffineModel(phi[:, :nx].copy(), gam[:, :nu].copy(), gam[:, nu:nu + nd].copy(),
                       gam[:, -1].copy())


def discrete_linear_model(model: GridModel, x: FloatArray, u: FloatArray, d: FloatArray,
                          t_s: float) -> AffineModel:
    """:func:`linearize_affine` at (x, u, d), then :func:`discretize` over ``t_s``."""
    return discretize(linearize_affine(model, x, u, d), t_s)


@dataclass(frozen=True)
class LinearQP(StageSizes):
    """The condensed QP of the linear MPC, built once; the changing data are parameters.

    Parameters
    ----------
    model
        Grid model (gives sizes, V_ref, ψ and current ratings).
    settings
        Weights, bounds and horizon (the NMPC's, docs/nmpc.md §2–§3).
    t_s
        Sampling interval (s).
    mode
        Central (one δV) or local (one δV per resistive unit).
    qp_solver
        Conic plugin: ``"qpoases"`` (default), ``"highs"`` or ``"osqp"``.
    """

    model: GridModel
    settings: NMPCSettings
    t_s: float
    mode: Mode = Mode.CENTRAL
    qp_solver: str = "qpoases"

    def __post_init__(self) -> None:
        if self.qp_solver not in QP_SOLVERS:
            raise ConfigError(f"linear MPC qp_solver must be one of {sorted(QP_SOLVERS)}, "
                              f"got {self.qp_solver!r}")

    # ---- sizes -------------------------------------------------------------------------
    @cached_property
    def ramped(self) -> tuple[int, ...]:
        """Indices into x of the currents with ramp rows, as in the OCP.

        See :func:`~shipgrid.controllers.penalties.ramped_columns`.
        """
        return ramped_columns(self.model, self.mode)

    @property
    def n_slack(self) -> int:
        """Slacks per stage, in the OCP's layout (:func:`~.penalties.limit_slacks`)."""
        return limit_slacks(self.model, bool(self.ramped))

    @property
    def n_w(self) -> int:
        """Length of the decision vector [u_0..u_{N−1}, s_0..s_{N−1}]."""
        return self.horizon * (self.nu + self.n_slack)

    @property
    def economic(self) -> bool:
        """Whether Σψ I² is in the cost (``auto``: on in local mode, as in the OCP)."""
        return self.settings.economic.used(self.mode is Mode.LOCAL)

    def unit_inputs(self, u: FloatArray) -> FloatArray:
        """δV per resistive unit from the decision input."""
        return self.allocation @ np.asarray(u, float).reshape(-1)

    def u_index(self, j: int) -> slice:
        """Slice of w holding u_j."""
        return slice(j * self.nu, (j + 1) * self.nu)

    def s_index(self, j: int) -> slice:
        """Slice of w holding the slacks of stage j, [s^V_j, s^I_j, …] as in the OCP."""
        o = self.horizon * self.nu + self.n_slack * j
        return slice(o, o + self.n_slack)

    # ---- the parametric QP -------------------------------------------------------------
    @cached_property
    def _symbolic(self) -> dict[str, Any]:
        m, s, n = self.model, self.settings, self.horizon
        nx, nu = m.nx, self.nu
        a_d = ca.SX.sym("A_d", nx, nx)
        b_d = ca.SX.sym("B_d", nx, nu)
        e_d = ca.SX.sym("E_d", nx, m.nd)
        c_d = ca.SX.sym("c_d", nx)
        x_hat = ca.SX.sym("x_hat", nx)
        u_prev = ca.SX.sym("u_prev", nu)
        loads = ca.SX.sym("d", m.nd, n)
        wts = ca.SX.sym("weights", 3)
        p = ca.vertcat(ca.vec(a_d), ca.vec(b_d), ca.vec(e_d), c_d, x_hat, u_prev,
                       ca.vec(loads), wts)
        w = ca.SX.sym("w", self.n_w)
        psi = ca.DM(m.psi)
        cost = ca.SX(0)
        rows, ub = [], []
        x, v = x_hat, u_prev
        states = [x]
        weights = ca.DM(slack_weights(s, self.n_slack))
        previous = ca.vertcat(*[x[c] for c in self.ramped])  # stage 0: its own, a void row
        for j in range(n):
            u, sl = w[self.u_index(j)], w[self.s_index(j)]
            cur = x[m.current_slice]
            x_next = ca.mtimes(a_d, x) + ca.mtimes(b_d, u) + ca.mtimes(e_d, loads[:, j]) + c_d
            # the OCP's soft rows; those not affine in w (the power ratings Vo·I) enter the
            # QP linearised at w = 0, as the rest of the QP
            stage_rows = [*soft_rows(m, s.v_band, x, sl),
                          *limit_rows(m, self.t_s, x, self.ramped, previous, x_next, sl)]
            rows += stage_rows
            ub += [0.0] * len(stage_rows)
            cost += wts[0] * tracking_cost(m, x) + wts[1] * ca.sumsqr(u - v)
            cost += wts[2] * ca.dot(psi, cur ** 2) + ca.dot(weights, sl)
            previous = ca.vertcat(*[x[c] for c in self.ramped])
            x = x_next
            v = u
            states.append(x)
        g = ca.vertcat(*rows)
        zero = ca.DM.zeros(self.n_w)
        hess = ca.substitute(ca.hessian(cost, w)[0], w, zero)
        grad = ca.substitute(ca.gradient(cost, w), w, zero)
        jac = ca.substitute(ca.jacobian(g, w), w, zero)
        g0 = ca.substitute(g, w, zero)
        c0 = ca.substitute(cost, w, zero)
        return {
            "p": p, "w": w, "ub": np.array(ub),
            "data": ca.Function("lmpc_qp_data", [p], [hess, grad, jac, g0, c0],
                                ["p"], ["H", "g", "A", "g0", "c0"]),
            "states": ca.Function("lmpc_states", [w, p], [ca.horzcat(*states).T]),
            "h_sp": hess.sparsity(), "a_sp": jac.sparsity(),
        }

    @property
    def n_p(self) -> int:
        """Length of the parameter vector."""
        return int(self._symbolic["p"].shape[0])

    @cached_property
    def solver(self) -> ca.Function:
        """The conic solver, built once for the QP's sparsity."""
        sym = self._symbolic
        opts = {"print_time": False, **QP_SOLVERS[self.qp_solver]}
        with quiet_stdout():
            return ca.conic(f"lmpc_{self.mode.value}_{self.qp_solver}", self.qp_solver,
                            {"h": sym["h_sp"], "a": sym["a_sp"]}, opts)

    @cached_property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """(lbw, ubw): |u_j| ≤ δV_max, s_j ≥ 0."""
        lbw = np.zeros(self.n_w)
        ubw = np.full(self.n_w, np.inf)
        for j in range(self.horizon):
            lbw[self.u_index(j)] = -self.settings.dv_max
            ubw[self.u_index(j)] = self.settings.dv_max
        return lbw, ubw

    def parameters(self, lin: AffineModel, x_hat: FloatArray, u_prev: FloatArray,
                   loads: FloatArray) -> FloatArray:
        """Pack the QP data; ``lin`` is the discrete model with one B column per unit."""
        st = self.settings
        b = lin.B @ self.allocation
        weights = [st.Q, st.R, st.psi_scale if self.economic else 0.0]
        return np.concatenate([lin.A.ravel(order="F"), b.ravel(order="F"),
                               lin.E.ravel(order="F"), lin.c, np.asarray(x_hat, float),
                               np.asarray(u_prev, float).reshape(-1),
                               np.asarray(loads, float).reshape(-1), weights])

    def solve(self, p: FloatArray) -> tuple[FloatArray | None, float, dict[str, Any]]:
        """Solve the QP at parameters ``p``.

        Returns
        -------
        w, objective, stats
            The solution (None if the solver failed), the OCP cost at it (constant terms
            included, comparable to the NMPC's objective) and the solver's statistics.
        """
        sym = self._symbolic
        h, g, a, g0, c0 = sym["data"](p)
        lbw, ubw = self.bounds
        sol = self.solver(h=h, g=g, a=a, lba=-np.inf, uba=sym["ub"] - np.asarray(g0).ravel(),
                          lbx=lbw, ubx=ubw)
        st = self.solver.stats()
        w = np.asarray(sol["x"]).ravel()
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(w)))
        return (w if ok else None), float(sol["cost"]) + float(c0), st

    def inputs(self, w: FloatArray) -> FloatArray:
        """Planned decision inputs, shape (N, nu)."""
        return w[: self.horizon * self.nu].reshape(self.horizon, self.nu).copy()

    def states(self, w: FloatArray, p: FloatArray) -> FloatArray:
        """Predicted states x_0..x_N of the linear model, shape (N+1, nx)."""
        return np.asarray(self._symbolic["states"](w, p))

    def slacks(self, w: FloatArray) -> tuple[float, float]:
        """The plan's largest slacks: of the band (V), of the limits (A) (:func:`plan_slacks`)."""
        n = self.horizon
        return plan_slacks(w[n * self.nu:].reshape(n, self.n_slack))


@dataclass(frozen=True)
class LinearMPCMemory:
    """What the linear MPC carries from one step to the next.

    Attributes
    ----------
    u_prev
        The decision input applied at the previous sample (for Δu).
    plan
        Remaining planned inputs for the fallback, shape (k, nu).
    nominal
        The fixed discrete model (``nominal`` linearisation), else None.
    nominal_point
        Its linearisation point (x̄, d̄) (δV = 0), kept to re-linearise the same point if
        the plant changes (:meth:`LinearMPC.adapted`).
    nominal_model
        The model ``nominal`` was computed from.
    """

    u_prev: FloatArray
    plan: FloatArray
    nominal: AffineModel | None = None
    nominal_point: tuple[FloatArray, FloatArray] | None = None
    nominal_model: GridModel | None = None


@dataclass(frozen=True)
class LinearMPC(SettingsForecast):
    """Linear MPC for the MVDC bus: the NMPC's OCP on a linear model, one QP per sample.

    Parameters
    ----------
    model
        The plant's grid model (linearised here).
    settings
        The OCP's weights, bounds, horizon and preview (shared with the NMPC), and
        ``settings.linearization`` (``current`` or ``nominal``).
    t_s
        Sampling interval (s).
    mode
        ``Mode.CENTRAL`` (default: one δV for every resistive unit) or ``Mode.LOCAL``.
    qp_solver
        Conic plugin (see :data:`QP_SOLVERS`).
    linearization
        Overrides ``settings.linearization`` if given.
    prepared
        Controllers already built for other plant models (:meth:`prepare`), by model; one
        table shared by the controller and its copies, filled by :meth:`prepare`.
    """

    model: GridModel
    settings: NMPCSettings
    t_s: float
    mode: Mode = Mode.CENTRAL
    qp_solver: str = "qpoases"
    linearization: Linearization | str | None = field(default=None)
    prepared: dict[GridModel, LinearMPC] = field(default_factory=dict, compare=False,
                                                    repr=False)

    def __post_init__(self) -> None:
        lin = self.settings.linearization if self.linearization is None else self.linearization
        object.__setattr__(self, "linearization", enum_value(Linearization, lin,
                                                             "nmpc.linearization"))

    @property
    def name(self) -> str:
        """``linear-mpc`` (current linearisation) or ``linear-mpc-nominal``.

        ``-local`` is appended in local mode.
        """
        base = "linear-mpc" + ("-nominal" if self.linearization is Linearization.NOMINAL
                               else "")
        return base + ("-local" if self.mode is Mode.LOCAL else "")

    @property
    def solver_record(self) -> SolverRecord:
        """The QP solver asked for and used (the same: nothing is compiled here)."""
        return SolverRecord(self.qp_solver, self.qp_solver, False)

    @cached_property
    def qp(self) -> LinearQP:
        """The parametric QP."""
        return LinearQP(self.model, self.settings, self.t_s, self.mode, self.qp_solver)

    def linear_model(self, x: FloatArray, u_units: FloatArray, d: FloatArray) -> AffineModel:
        """The discrete affine model at (x, u_units, d)."""
        return discrete_linear_model(self.model, x, u_units, d, self.t_s)

    def adapted(self, plant: GridModel) -> LinearMPC:
        """The controller after the plant changed (a trip, a re-tuned droop).

        With ``settings.follow_plant`` it linearises the plant's new model (a ``nominal`` model
        is recomputed at the same operating point); otherwise it keeps its model.
        """
        return adapted_to(self, plant)

    def prepare(self, models: Sequence[GridModel]) -> LinearMPC:
        """The controller with its QPs for the plant ``models`` built now (:func:`prepared`)."""
        return prepared(self, models, lambda c: c.qp.solver)

    def start(self, grid: Grid, x0: FloatArray, t0: float) -> LinearMPCMemory:
        """Start with δV = 0 applied before t0 and build the solver and the linearisation.

        For ``nominal``, linearise at (x0, δV = 0, load carried at x0); for ``current`` the
        same linearisation is made once to build it, so that the first step's time is a
        step's.
        """
        x0 = np.asarray(x0, float)
        _ = self.qp.solver
        u0 = np.zeros(self.qp.nu)
        point = (x0.copy(), self.model.served_loads(x0))
        if self.linearization is not Linearization.NOMINAL:
            # the linearisation and discretisation built now, not in the first timed step
            self.linear_model(point[0], np.zeros(self.model.nu), point[1])
            return LinearMPCMemory(u_prev=u0, plan=np.zeros((0, self.qp.nu)))
        return LinearMPCMemory(u_prev=u0, plan=np.zeros((0, self.qp.nu)),
                               nominal=self.linear_model(point[0], np.zeros(self.model.nu),
                                                         point[1]),
                               nominal_point=point, nominal_model=self.model)

    def step(self, t: float, x: FloatArray, forecast: FloatArray,
             memory: LinearMPCMemory) -> Action:
        """Linearise (``current``), solve the QP at (t, x), return the first planned input.

        The recorded solve time covers the linearisation, the discretisation and the QP.
        """
        qp = self.qp
        if memory.u_prev.shape != (qp.nu,):  # the islands changed: carry δV over
            memory = replace(memory, u_prev=decision_inputs(memory.u_prev, qp.nu),
                             plan=np.zeros((0, qp.nu)))
        tic = time.perf_counter()
        x = np.asarray(x, float)
        forecast = np.asarray(forecast, float)
        if memory.nominal_point is not None:
            if memory.nominal_model is not self.model:      # the plant changed: re-linearise
                xn, dn = memory.nominal_point
                memory = replace(memory, nominal=self.linear_model(xn, np.zeros(self.model.nu),
                                                                   dn),
                                 nominal_model=self.model)
            assert memory.nominal is not None
            lin = memory.nominal
        else:
            lin = self.linear_model(x, qp.unit_inputs(memory.u_prev), forecast[0])
        p = qp.parameters(lin, x, memory.u_prev, forecast)
        w, objective, st = qp.solve(p)
        elapsed = time.perf_counter() - tic
        solver_status = str(st.get("return_status", ""))
        iterations = int(st.get("iter_count", 0) or 0)
        if w is not None:
            plan = np.clip(qp.inputs(w), -self.settings.dv_max, self.settings.dv_max)
            u = plan[0]
            band, limits = qp.slacks(w)
            stats = StepStats(status=StepStatus.OK, solver_status=solver_status,
                              iterations=iterations, solve_time=elapsed, objective=objective,
                              slack=band, limit_slack=limits)
            rest = plan[1:]
        else:
            if memory.plan.shape[0] > 0:
                u = restoring(memory.plan[0], input_voltages(self.model, self.mode, x),
                              self.model.grid.V_ref)
                rest, status = memory.plan[1:], StepStatus.FALLBACK_SHIFT
            else:
                u, rest, status = np.zeros(qp.nu), memory.plan, StepStatus.FALLBACK_DROOP
            stats = StepStats(status=status, solver_status=solver_status,
                              iterations=iterations, solve_time=elapsed)
        new = replace(memory, u_prev=np.asarray(u, float), plan=rest)
        return Action(u=qp.unit_inputs(u), memory=new, stats=stats)
