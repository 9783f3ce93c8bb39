"""Real-time iteration (RTI): one Gauss–Newton SQP step on the condensed QP per sample.

The NLP of :class:`~shipgrid.controllers.ocp.OCP`, ``min f(w; p) s.t. g(w; p) ∈ [lbg, ubg],
w ∈ [lbw, ubw]``, is linearised at the warm start w̄ (the shifted previous solution) into the
QP of one SQP step::

    min_Δw  ½ Δwᵀ H Δw + ∇f(w̄)ᵀ Δw
    s.t.    g_E(w̄) + J_E Δw = 0                          (equality rows of g)
            lbg_I ≤ g_I(w̄) + J_I Δw ≤ ubg_I              (inequality rows of g)
            lbw ≤ w̄ + Δw ≤ ubw

with J = ∂g/∂w at w̄ and the Gauss–Newton Hessian H = ∇²_w f (the cost is quadratic in w,
so H is its exact Hessian; the curvature of the constraints, i.e. of the load equations
w_r · Vo_r = P, is left out). The new iterate is w⁺ = w̄ + Δw*: one step per sample, no line
search (Diehl's real-time iteration). A fixed point Δw* = 0 is a KKT point of the NLP, so
iterating the step at fixed data converges to the NLP's optimum.

**Condensing.** The variables split into the dependent ones y — the states x_j, the carried
inputs v_j and the lifted variables a_j, which the equality rows determine — and the free ones
q (inputs u_j and slacks s_j). ``J_E = [J_y, J_q]`` has J_y square and, after the row and
column permutation of its block triangular form, block lower triangular (the stages follow
each other; the diagonal blocks are 1 × 1 for the gap rows and n_z × n_z for the load
equations of an interval), so one block forward substitution gives::

    Δy = a + M Δq,   a = −J_y⁻¹ g_E,   M = −J_y⁻¹ J_q,   i.e.   Δw = z₀ + Z Δq.

The condensed QP in Δq is dense and small (N n_u + N n_s variables)::

    min  ½ Δqᵀ (Zᵀ H Z) Δq + (Zᵀ (∇f + H z₀))ᵀ Δq
    s.t. lbg_I − g_I − J_I z₀ ≤ J_I Z Δq ≤ ubg_I − g_I − J_I z₀
         lbw_y − w̄_y − z₀,y ≤ Z_y Δq ≤ ubw_y − w̄_y − z₀,y   (dependent variables with a
                                                              finite bound only)
         lbw_q − w̄_q ≤ Δq ≤ ubw_q − w̄_q

**Scaling.** The variables span volts to amperes and the rows likewise, so the QP is
solved in ξ = D⁻¹ Δq with D_k = 1/√(max(‖H_c[:, k]‖∞, ‖A_c[:, k]‖∞)) (one Ruiz
equilibration pass) and every row of A_c D divided by its ∞-norm; a column or row that is
zero keeps the scale 1.

Linearisation, condensing and scaling are one CasADi function of (w̄, p), compiled to C with
:func:`~shipgrid.controllers.codegen.compiled_library` where a compiler exists; the QP goes to
qpOASES (dense, semidefinite Hessian: the L1 slacks have no curvature), which hot-starts from
the previous sample's active set. Everything consumes the OCP through its NLP, bounds, row
masks and index helpers, so rows, slacks or states added to the OCP need no change here.
"""

from __future__ import annotations

import logging
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from .base import FloatArray
from .codegen import CodegenError, compiled_library
from .evaluation import BufferedFunction, Solution, quiet_stdout
from .ocp import OCP

log = logging.getLogger(__name__)

IntArray = NDArray[np.int64]


def dependent_variables(ocp: OCP) -> IntArray:
    """Indices of w that the equality rows determine: x_j, v_j (j = 0..N) and the lifted
    variables a_j (j = 0..N−1), in increasing order."""
    n = ocp.horizon
    idx = np.arange(ocp.n_w)
    blocks = [idx[ocp.x_index(j)] for j in range(n + 1)]
    blocks += [idx[ocp.v_index(j)] for j in range(n + 1)]
    blocks += [idx[ocp.z_index(j)] for j in range(n)]
    return np.sort(np.concatenate(blocks))


def forward_substitution(a: ca.SX, b: ca.SX) -> ca.SX:
    """The solution Y of A Y = B for a structurally nonsingular A, by block forward
    substitution on A's block triangular form P A Q (CasADi's Dulmage–Mendelsohn
    permutation, block lower triangular)::

        Y_k = A_kk⁻¹ (B_k − Σ_{l<k} A_kl Y_l),   Y = Q [Y_1; …; Y_nb]

    so that only the small diagonal blocks are factorised.

    Raises
    ------
    ValueError
        If A is not square and structurally nonsingular, or its block form is not lower
        triangular.
    """
    sp = a.sparsity()
    nb, rp, cp, rb, cb, _, _ = sp.btf()
    if a.size1() != a.size2() or list(rb) != list(cb) or rb[-1] != a.size1():
        raise ValueError("the equality rows do not determine the dependent variables "
                         "(structurally singular Jacobian)")
    ap, bp = a[list(rp), list(cp)], b[list(rp), :]
    block = np.searchsorted(np.asarray(rb), np.arange(a.size1()), side="right") - 1
    rows, cols = ap.sparsity().get_triplet()
    if np.any(block[np.asarray(rows, int)] < block[np.asarray(cols, int)]):
        raise ValueError("the block triangular form is not lower triangular")
    parts: list[ca.SX] = []
    for k in range(nb):
        r = list(range(rb[k], rb[k + 1]))
        rhs = bp[r, :]
        if k > 0:
            rhs = rhs - ca.mtimes(ap[r, list(range(cb[k]))], ca.vertcat(*parts))
        diag = ap[r, list(range(cb[k], cb[k + 1]))]
        parts.append(rhs / diag if len(r) == 1 else ca.solve(diag, rhs))
    y = ca.SX(a.size2(), b.size2())
    y[list(cp), :] = ca.vertcat(*parts)
    return y


def _unit_scale(norms: list[ca.SX], exponent: float) -> ca.SX:
    """norm^(−exponent) where the norm is positive, else 1."""
    n = ca.vertcat(*norms)
    return ca.if_else(n > 0, n ** (-exponent), 1)


def _column_norms(m: ca.SX) -> list[ca.SX]:
    return [ca.mmax(ca.fabs(m[:, k])) if m[:, k].nnz() else ca.SX(0)
            for k in range(m.size2())]


def condensing_function(ocp: OCP) -> ca.Function:
    """The scaled condensed QP of one SQP step, as one function of (w̄, p).

    Returns
    -------
    casadi.Function
        ``rti_condense(w, p) -> (h, g, a, lba, uba, lbx, ubx, zd, z0)``: the QP
        ``min ½ ξᵀ h ξ + gᵀ ξ, lba ≤ a ξ ≤ uba, lbx ≤ ξ ≤ ubx`` in the scaled free variables,
        and the expansion Δw = z0 + zd ξ (zd = Z D).
    """
    nlp = ocp.nlp
    w, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
    lbw, ubw, lbg, ubg = ocp.bounds
    y = dependent_variables(ocp)
    q = np.setdiff1d(np.arange(ocp.n_w), y)
    eq = np.flatnonzero(~ocp.inequality_mask).tolist()
    ineq = np.flatnonzero(ocp.inequality_mask).tolist()
    if len(eq) != len(y):
        raise ValueError(f"{len(eq)} equality rows for {len(y)} dependent variables: "
                         "the RTI cannot condense this OCP")
    jac = ca.jacobian(g, w)
    hess, grad = ca.hessian(f, w)
    yl, ql = y.tolist(), q.tolist()
    sens = -forward_substitution(jac[eq, yl], ca.horzcat(g[eq], jac[eq, ql]))
    z0 = ca.SX(ocp.n_w, 1)
    z0[yl] = sens[:, 0]
    z = ca.SX(ocp.n_w, len(ql))
    z[yl, :] = sens[:, 1:]
    z[ql, :] = ca.SX.eye(len(ql))
    bounded = [int(i) for i in y if np.isfinite(lbw[i]) or np.isfinite(ubw[i])]
    rows = ca.vertcat(jac[ineq, :], ca.SX.eye(ocp.n_w)[bounded, :])
    level = ca.vertcat(g[ineq], w[bounded]) + ca.mtimes(rows, z0)
    lo = np.concatenate([lbg[ineq], lbw[bounded]])
    hi = np.concatenate([ubg[ineq], ubw[bounded]])
    h_c = ca.mtimes([z.T, hess, z])
    g_c = ca.mtimes(z.T, grad + ca.mtimes(hess, z0))
    a_c = ca.mtimes(rows, z)
    d = _unit_scale([ca.fmax(hn, an) for hn, an in zip(_column_norms(h_c), _column_norms(a_c),
                                                        strict=True)], 0.5)
    a_d = ca.mtimes(a_c, ca.diag(d))
    r = _unit_scale(_column_norms(a_d.T), 1.0)
    outs = [ca.mtimes([ca.diag(d), h_c, ca.diag(d)]), d * g_c, ca.mtimes(ca.diag(r), a_d),
            r * (lo - level), r * (hi - level), (lbw[ql] - w[ql]) / d, (ubw[ql] - w[ql]) / d,
            ca.mtimes(z, ca.diag(d)), z0]
    return ca.Function("rti_condense", [w, p], outs, ["w", "p"],
                       ["h", "g", "a", "lba", "uba", "lbx", "ubx", "zd", "z0"])


def objective_function(ocp: OCP) -> ca.Function:
    """``rti_objective(w, p) -> f``: the NLP's cost."""
    nlp = ocp.nlp
    return ca.Function("rti_objective", [nlp["x"], nlp["p"]], [nlp["f"]], ["w", "p"], ["f"])


class RTISolver:
    """One real-time iteration per call: condense at the guess, solve the QP, expand.

    Parameters
    ----------
    ocp
        The problem.
    qp_options
        Options of the qpOASES ``conic``; ``error_on_fail`` must stay False: a failed QP then
        gives a non-zero return code, which fails the step.
    codegen
        Compile the condensing and objective functions to C (falls back to CasADi's virtual
        machine without a compiler; :attr:`compiled` says which).
    """

    def __init__(self, ocp: OCP, qp_options: dict[str, Any], codegen: bool) -> None:
        condense, objective = condensing_function(ocp), objective_function(ocp)
        self.compiled = False
        if codegen:
            try:
                lib = str(compiled_library(condense, objective))
                condense = ca.external(condense.name(), lib)
                objective = ca.external(objective.name(), lib)
                self.compiled = True
            except CodegenError as err:
                log.warning("rti: %s; condensing in CasADi's virtual machine", err)
        w0 = ca.MX.sym("w0", ocp.n_w)
        p = ca.MX.sym("p", ocp.n_p)
        c = condense(w=w0, p=p)
        with quiet_stdout():  # qpOASES prints a banner for every instance it creates
            qp = ca.conic("rti_qp", "qpoases", {"h": condense.sparsity_out("h"),
                                                "a": condense.sparsity_out("a")}, qp_options)
        xi = qp(h=c["h"], g=c["g"], a=c["a"], lba=c["lba"], uba=c["uba"], lbx=c["lbx"],
                ubx=c["ubx"])["x"]
        w = w0 + c["z0"] + ca.mtimes(c["zd"], xi)
        step = ca.Function("rti_step", [w0, p], [w, objective(w, p)], ["w0", "p"], ["w", "f"])
        self._step = BufferedFunction(step)
        self._evaluated = False

    def solve(self, w0: FloatArray, p: FloatArray) -> Solution:
        """One SQP step from ``w0``: w⁺ = w0 + Δw* (see the module's equations)."""
        if self._evaluated:
            ok = self._step(w0=w0, p=p)
        else:  # the first evaluation creates another qpOASES instance
            with quiet_stdout():
                ok = self._step(w0=w0, p=p)
            self._evaluated = True
        w = self._step.outputs["w"].copy()
        ok = ok and bool(np.all(np.isfinite(w)))
        return Solution(w=w, objective=float(self._step.outputs["f"][0]), success=ok,
                        status="qp_solved" if ok else "qp_failed", iterations=1)
