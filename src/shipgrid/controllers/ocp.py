"""Transcription of the optimal control problem of docs/nmpc.md §2–§3 (paper eq. 4) into an NLP.

At sample k, with horizon N = N_p, measured state x̂, previously applied input u₋ and load
forecast d_0..d_{N−1}::

    min  Σ_{j=0}^{N−1} [ Q (Vo_j − V_ref)² + R ‖u_j − u_{j−1}‖² + e Σ_k ψ_k I_{k,j}² ]
         + W Σ_{j=0}^{N−1} (s^V_j + s^I_j)
    s.t. x_0 = x̂,  u_{−1} = u₋
         x_{j+1} = F(x_j, u_j, d_j)                   (Radau IIA collocation over t_s)
         |u_j| ≤ δV_max
         |Vo_j − V_ref| ≤ β V_ref + s^V_j             (soft ±β band, exact L1 penalty)
         I_lo − s^I_j ≤ I_j ≤ I_hi + s^I_j            (soft current ratings)
         s^V_j, s^I_j ≥ 0                            (j = 0..N−1; x_0 is fixed, so in effect
                                                      j = 1..N−1 as in paper eq. 4d)

With unit limits (docs/model.md §5) each stage also carries the soft rows of :func:`limit_rows`
(power ratings, generator ramp rates, state-of-charge windows) with their own slacks.

e = 1 with the economic term (CS-II), else 0. Centralised control (CS-I) has one input
applied to every resistive unit; localised control (CS-II) one per unit.

The previous input is carried as a state v_j (v_0 = u₋, v_{j+1} = u_j), so that the Δu term
is local to a stage; so is the previous current of every ramp-limited generator (local mode).
The decision vector is ordered stage by stage, w = [x_0, v_0, u_0, a_0, s_0, x_1, …, x_N, v_N],
and the constraints likewise (gap-closing rows of a stage first), so that structure-exploiting
solvers can read the stage structure.
The lifted variables a_j of interval j depend on the transcription of F:

- ``condensed`` (default): the load currents at the collocation points, with the equations
  w_r · Vo_r = P_CPL + P_PPL; the collocation states are affine in (x, u, w) and eliminated
  (see :mod:`shipgrid.controllers.collocation`).
- ``collocation``: every collocation state, with the full collocation equations (classic
  direct collocation). Both give the same Radau IIA solution.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import overload

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..plant.model import GridModel
from ..plant.reduced import ReducedModel
from .allocation import Mode, allocation, decision_inputs, input_voltages
from .collocation import RadauCollocation
from .penalties import (
    limit_rows,
    limit_slacks,
    plan_slacks,
    ramped_columns,
    slack_weights,
    soft_rows,
    tracking_cost,
)
from .settings import NMPCSettings, Prediction, Transcription


@dataclass(frozen=True)
class StageLayout:
    """Sizes of one stage's blocks in the decision vector [x, v, u, a, s].

    v holds the previous input and the previous current of every ramp-limited generator.
    """

    nx: int
    nv: int
    nu: int
    nz: int
    ns: int

    @property
    def stage(self) -> int:
        """Length of a full stage [x, v, u, a, s]."""
        return self.nx + self.nv + self.nu + self.nz + self.ns


class StageSizes:
    """The horizon and the decision inputs of a problem over the stages.

    A mixin of the problems with a ``model``, NMPC ``settings`` and a ``mode``: the OCP and
    the linear MPC's QP.
    """

    model: GridModel
    settings: NMPCSettings
    mode: Mode

    @property
    def horizon(self) -> int:
        """N_p."""
        return self.settings.horizon

    @property
    def nu(self) -> int:
        """Decision inputs per stage: one per live island (central) or n_resistive (local)."""
        return self.allocation.shape[1]

    @cached_property
    def allocation(self) -> FloatArray:
        """The map M with δV_units = M u (:func:`allocation`)."""
        return allocation(self.model, self.mode)


@dataclass(frozen=True)
class OCP(StageSizes):
    """The NLP of one configuration, built once; the changing data are parameters.

    Parameters
    ----------
    model
        Grid model (prediction model = plant model unless configured otherwise); with
        ``settings.prediction = "reduced"`` it is replaced by its
        :class:`~shipgrid.plant.reduced.ReducedModel`, whose state has no line currents
        (:meth:`measured` maps a measured full state to it).
    settings
        Weights, bounds, horizon and discretisation.
    t_s
        Sampling interval (s).
    mode
        Central (CS-I) or local (CS-II) allocation.
    """

    model: GridModel
    settings: NMPCSettings
    t_s: float
    mode: Mode

    def __post_init__(self) -> None:
        if self.settings.prediction is Prediction.REDUCED and not isinstance(self.model,
                                                                            ReducedModel):
            object.__setattr__(self, "model", ReducedModel.of(self.model))

    def measured(self, x: FloatArray) -> FloatArray:
        """The prediction model's state of a measured (full) plant state ``x``.

        ``x`` itself for the full model; without its line currents for the reduced one.
        """
        return self.model.reduce(x) if isinstance(self.model, ReducedModel) else x

    # ---- sizes -------------------------------------------------------------------------
    def input_voltages(self, x: FloatArray) -> FloatArray:
        """The bus voltage each decision input acts on (:func:`input_voltages`)."""
        return input_voltages(self.model, self.mode, x)

    def decision_inputs(self, u_prev: FloatArray) -> FloatArray:
        """A previous decision input carried to this topology (:func:`decision_inputs`)."""
        return decision_inputs(u_prev, self.nu)

    @cached_property
    def collocation(self) -> RadauCollocation:
        """The interval discretisation."""
        return RadauCollocation(self.model, self.t_s, self.settings.elements,
                                self.settings.degree)

    @property
    def transcription(self) -> Transcription:
        """Condensed or full collocation."""
        return self.settings.transcription

    @cached_property
    def layout(self) -> StageLayout:
        """Block sizes of a stage."""
        n = self.collocation.n_points
        nz = (n * self.model.n_buses if self.transcription is Transcription.CONDENSED
              else self.model.nx * n)
        return StageLayout(self.model.nx, self.nu + len(self.ramped_columns), self.nu, nz,
                           limit_slacks(self.model, bool(self.ramped_columns)))

    @cached_property
    def ramped_columns(self) -> tuple[int, ...]:
        """Indices into x of the currents whose ramp limits the OCP carries.

        See :func:`ramped_columns`.
        """
        return ramped_columns(self.model, self.mode)

    def _interval(self, x: ca.SX, u: ca.SX, d: ca.SX, a: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Equations of the lifted variables ``a`` and the end state of one interval.

        A state of charge, which does not act back on the electrical states, follows its full
        collocation in the ``collocation`` transcription. In the condensed one the charge
        ∫ I dt is the Radau quadrature of the collocated current and the bus voltage is taken
        at the interval's start::

            SOC⁺ = SOC − Vo · h Σ_e Σ_r b_r I_{e,r} / E_max,

        which differs from the quadrature of Vo·I by the relative change of Vo within an
        interval (≈ 1e-3) and keeps the NLP's Hessian, and its generated code, small.
        """
        m = self.model
        colloc = self.collocation
        if self.transcription is Transcription.COLLOCATION:
            z = ca.reshape(a, m.nx, colloc.n_points)
            return colloc.equations(x, u, d, z)
        c = colloc.condensed
        x_e = x[:m.n_electrical]
        end = c.end(x_e, u, a)
        if m.soc_units:
            points = c.points(x_e, u, a)
            b = np.tile(colloc.weights, colloc.elements) * (self.t_s / colloc.elements)
            charge = ca.mtimes(points, ca.DM(b))  # ∫ x dt over the interval, per state
            o = m.current_slice.start
            rate = m.soc_rate(ca.vertcat(x[:o], charge[o:]))  # −V_b ∫ I dt / E_max
            end = ca.vertcat(end, x[m.soc_slice] + rate)
        # w_r · V_b,r = P_b, scaled by 1/V_ref so that the residual reads in amperes
        if m.bus_live.all():
            power = ca.repmat(m.bus_power(d), colloc.n_points, 1)
            return (a * c.vo(x_e, u, a) - power) / m.grid.V_ref, end
        live = ca.DM(np.tile(m.bus_live, colloc.n_points))
        power = ca.repmat(m.bus_power(d), colloc.n_points, 1)
        return (live * (a * c.vo(x_e, u, a) - power) / m.grid.V_ref
                + (1 - live) * a), end  # a dead bus draws nothing: w = 0

    @property
    def n_w(self) -> int:
        """Length of the decision vector."""
        lay = self.layout
        return self.horizon * lay.stage + lay.nx + lay.nv

    @property
    def n_p(self) -> int:
        """Length of the parameter vector [x̂, u₋, d_0..d_{N−1}, Q, R, e·ψ_scale]."""
        return self.model.nx + self.nu + self.model.nd * self.horizon + 3

    @property
    def economic(self) -> bool:
        """Whether the economic term Σψ I² is in the cost."""
        return self.settings.economic.used(self.mode is Mode.LOCAL)

    @overload
    def unit_inputs(self, u: ca.SX) -> ca.SX: ...

    @overload
    def unit_inputs(self, u: FloatArray) -> FloatArray: ...

    def unit_inputs(self, u: ca.SX | FloatArray) -> ca.SX | FloatArray:
        """δV per resistive unit from the decision input, M u (:attr:`allocation`)."""
        if self.mode is Mode.LOCAL:
            return u
        if self.nu == 1 and self.allocation.all():  # one island: a broadcast
            if isinstance(u, np.ndarray):
                return np.repeat(u.reshape(-1)[:1], self.model.nu)
            return ca.repmat(u, self.model.nu, 1)
        if isinstance(u, np.ndarray):
            return self.allocation @ u.reshape(-1)
        return ca.mtimes(ca.DM(self.allocation), u)

    # ---- index helpers -----------------------------------------------------------------
    def _offset(self, j: int) -> int:
        return j * self.layout.stage

    def x_index(self, j: int) -> slice:
        """Slice of w holding x_j, j = 0..N."""
        o = self._offset(j)
        return slice(o, o + self.layout.nx)

    def v_index(self, j: int) -> slice:
        """Slice of w holding v_j, j = 0..N.

        v_j = [u_{j−1}, I_{j−1} of the ramp-limited generators], the previous input and
        currents.
        """
        o = self._offset(j) + self.layout.nx
        return slice(o, o + self.layout.nv)

    def u_index(self, j: int) -> slice:
        """Slice of w holding u_j, j = 0..N−1."""
        o = self._offset(j) + self.layout.nx + self.layout.nv
        return slice(o, o + self.layout.nu)

    def z_index(self, j: int) -> slice:
        """Slice of w holding the lifted variables of interval j."""
        lay = self.layout
        o = self._offset(j) + lay.nx + lay.nv + lay.nu
        return slice(o, o + lay.nz)

    def s_index(self, j: int) -> slice:
        """Slice of w holding the slacks [s^V_j, s^I_j], j = 0..N−1."""
        lay = self.layout
        o = self._offset(j) + lay.nx + lay.nv + lay.nu + lay.nz
        return slice(o, o + lay.ns)

    # ---- the NLP -----------------------------------------------------------------------
    @cached_property
    def stage_function(self) -> ca.Function:
        """The rows and the cost of one stage j, every stage's the same function.

        ``stage(z, s_next, d, weights) -> (gap, local, ineq, cost)`` with z = w's block of
        stage j, [x_j, v_j, u_j, a_j, s_j]; s_next = [x_{j+1}, v_{j+1}]; d = d_j; weights
        = [Q, R, e·ψ_scale]. ``gap`` are the gap-closing rows s_next − (F(x_j, u_j, a_j),
        u_j, ramped currents of x_j); ``local`` the equations of the lifted variables a_j;
        ``ineq`` the soft rows g ≤ 0 (:func:`soft_rows`, :func:`limit_rows`); ``cost`` the
        stage's term of the objective. The NLP is these stages and the initial-value rows
        of stage 0; the structured condensing evaluates this function stage by stage.
        """
        m, s, lay = self.model, self.settings, self.layout
        z = ca.SX.sym("z", lay.stage)
        s_next = ca.SX.sym("s_next", lay.nx + lay.nv)
        d = ca.SX.sym("d", m.nd)
        weights = ca.SX.sym("weights", 3)
        ends = np.cumsum([lay.nx, lay.nv, lay.nu, lay.nz, lay.ns])
        xj, vj, uj, aj, slj = (z[int(lo):int(hi)] for lo, hi in zip([0, *ends[:-1]], ends,
                                                                     strict=True))
        res, x_end = self._interval(xj, self.unit_inputs(uj), d, aj)
        ramped = ca.vertcat(*[xj[c] for c in self.ramped_columns])
        gap = s_next - ca.vertcat(x_end, uj, ramped)
        ineq = ca.vertcat(*soft_rows(m, s.v_band, xj, slj),
                          *limit_rows(m, self.t_s, xj, self.ramped_columns, vj[self.nu:],
                                      x_end, slj))
        q_w, r_w, e_w = weights[0], weights[1], weights[2]
        cost = (q_w * tracking_cost(m, xj) + r_w * ca.sumsqr(uj - vj[:self.nu])
                + e_w * ca.dot(ca.DM(m.psi), xj[m.current_slice] ** 2)
                + ca.dot(self.slack_weights, slj))
        return ca.Function("stage", [z, s_next, d, weights], [gap, res, ineq, cost],
                           ["z", "s_next", "d", "weights"], ["gap", "local", "ineq", "cost"])

    @cached_property
    def _transcribed(self) -> tuple[dict[str, ca.SX], np.ndarray]:
        """The NLP and the kind of every row of g.

        The kinds: 0 gap-closing (x_{j+1} − F = 0), 1 other equality, 2 inequality (g ≤ 0),
        3 initial value (x_0 − x̂ = 0, v_0 − … = 0).
        """
        m, n, lay = self.model, self.horizon, self.layout
        w = ca.SX.sym("w", self.n_w)
        p = ca.SX.sym("p", self.n_p)
        x_hat = p[: m.nx]
        u_prev = p[m.nx:m.nx + self.nu]
        loads = ca.reshape(p[m.nx + self.nu:m.nx + self.nu + m.nd * n], m.nd, n)
        # the weights are parameters, so one built (or compiled) NLP serves every weighting
        weights = p[-3:]
        cost = ca.SX(0)
        g: list[ca.SX] = []
        kinds: list[np.ndarray] = []

        def rows(kind: int, block: ca.SX) -> None:
            g.append(block)
            kinds.append(np.full(block.shape[0], kind))

        for j in range(n):
            o = self._offset(j)
            z = w[o:o + lay.stage]
            s_next = ca.vertcat(w[self.x_index(j + 1)], w[self.v_index(j + 1)])
            gap, local, ineq, stage_cost = self.stage_function(z, s_next, loads[:, j], weights)
            # gap-closing rows first (stage order): x_{j+1} = F(x_j, u_j),
            # v_{j+1} = [u_j, ramped currents of x_j]
            rows(0, gap)
            if j == 0:  # the previous currents of stage 0 are the measured ones: the ramp
                # row of stage 0 is void, the first is that of stage 1 (I_1 − I_0)
                rows(3, ca.vertcat(w[self.x_index(0)] - x_hat, w[self.v_index(0)]
                                   - ca.vertcat(u_prev, x_hat[list(self.ramped_columns)])))
            rows(1, local)
            rows(2, ineq)
            cost += stage_cost
        return {"x": w, "p": p, "f": cost, "g": ca.vertcat(*g)}, np.concatenate(kinds)

    @cached_property
    def slack_weights(self) -> ca.DM:
        """Weights of the slacks of one stage (:func:`slack_weights`)."""
        n = limit_slacks(self.model, bool(self.ramped_columns))
        return ca.DM(slack_weights(self.settings, n))

    @property
    def nlp(self) -> dict[str, ca.SX]:
        """The NLP ``{x: w, p: p, f: J, g: g}`` in CasADi SX."""
        return self._transcribed[0]

    @cached_property
    def bounds(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(lbw, ubw, lbg, ubg)."""
        lbw = np.full(self.n_w, -np.inf)
        ubw = np.full(self.n_w, np.inf)
        for j in range(self.horizon):
            lbw[self.u_index(j)] = -self.settings.dv_max
            ubw[self.u_index(j)] = self.settings.dv_max
        for j in range(self.horizon):
            lbw[self.s_index(j)] = 0.0
        ng = self.nlp["g"].shape[0]
        lbg, ubg = np.zeros(ng), np.zeros(ng)
        # inequality rows are the soft-bound rows: mark them g ≤ 0
        is_ineq = self.inequality_mask
        lbg[is_ineq] = -np.inf
        return lbw, ubw, lbg, ubg

    @property
    def inequality_mask(self) -> np.ndarray:
        """True for the rows of g that are inequalities (g ≤ 0), False for equalities."""
        return self._transcribed[1] == 2

    @property
    def initial_mask(self) -> np.ndarray:
        """True for the initial-value rows x_0 − x̂ = 0, v_0 − [u₋, x̂_ramped] = 0."""
        return self._transcribed[1] == 3

    @property
    def gap_mask(self) -> np.ndarray:
        """True for the gap-closing rows, the stage structure a Riccati solver exploits."""
        return self._transcribed[1] == 0

    # ---- data in and out ---------------------------------------------------------------
    def parameters(self, x_hat: FloatArray, u_prev: FloatArray, loads: FloatArray) -> FloatArray:
        """Pack [x̂, u₋, d_0..d_{N−1}, Q, R, e·ψ_scale] (loads shape (N, nd))."""
        st = self.settings
        weights = [st.Q, st.R, st.psi_scale if self.economic else 0.0]
        return np.concatenate([x_hat, u_prev, np.asarray(loads, float).reshape(-1), weights])

    def initial_guess(self, x_hat: FloatArray, u_prev: FloatArray,
                      loads: FloatArray) -> FloatArray:
        """A cold start.

        The measured state everywhere, the previous input held, the load currents at the
        measured voltage.
        """
        w = np.zeros(self.n_w)
        n_pts = self.collocation.n_points
        for j in range(self.horizon + 1):
            w[self.x_index(j)] = x_hat
            w[self.v_index(j)] = np.concatenate([u_prev, x_hat[list(self.ramped_columns)]])
        for j in range(self.horizon):
            w[self.u_index(j)] = u_prev
            if self.transcription is Transcription.CONDENSED:
                m = self.model
                v = np.where(m.bus_live > 0, x_hat[m.bus_slice], 1.0)
                power = np.asarray(loads[j], float).reshape(-1, 2).sum(1) * m.bus_live
                w[self.z_index(j)] = np.tile(power / v, n_pts)
            else:
                w[self.z_index(j)] = np.tile(x_hat, n_pts)
        return w

    def shift(self, w: FloatArray) -> FloatArray:
        """The solution shifted by one stage (last stage repeated): the warm start."""
        lay, n = self.layout, self.horizon
        out = w.copy()
        body = w[lay.stage:n * lay.stage]
        out[: (n - 1) * lay.stage] = body
        last = slice((n - 1) * lay.stage, n * lay.stage)
        out[last] = w[last]
        out[self.x_index(n - 1)] = w[self.x_index(n)]
        out[self.v_index(n - 1)] = w[self.v_index(n)]
        return out

    def _stages(self, w: FloatArray, block: slice) -> FloatArray:
        """The entries ``block`` (a ``*_index(0)`` slice) of every stage j = 0..N−1 of w.

        One row a stage, a view: the stages are laid out alike.
        """
        n, size = self.horizon, self.layout.stage
        return w[: n * size].reshape(n, size)[:, block]

    def inputs(self, w: FloatArray) -> FloatArray:
        """Planned decision inputs, shape (N, nu)."""
        return self._stages(w, self.u_index(0)).copy()

    def states(self, w: FloatArray) -> FloatArray:
        """Predicted states at the samples, shape (N+1, nx)."""
        return np.vstack([self._stages(w, self.x_index(0)), w[self.x_index(self.horizon)]])

    def slacks(self, w: FloatArray) -> tuple[float, float]:
        """The plan's largest slacks: of the band (V), of the limits (A) (:func:`plan_slacks`)."""
        return plan_slacks(self._stages(w, self.s_index(0)))
