"""The real-time iteration's (RTI) and the SQP's QP: linearised, condensed, scaled.

The NLP of :class:`~shipgrid.controllers.ocp.OCP`, ``min f(w; p) s.t. g(w; p) ∈ [lbg, ubg],
w ∈ [lbw, ubw]``, is linearised at the iterate w̄ into the QP of one SQP step::

    min_Δw  ½ Δwᵀ H Δw + ∇f(w̄)ᵀ Δw
    s.t.    g_E(w̄) + J_E Δw = 0                          (equality rows of g)
            lbg_I ≤ g_I(w̄) + J_I Δw ≤ ubg_I              (inequality rows of g)
            lbw ≤ w̄ + Δw ≤ ubw

with J = ∂g/∂w at w̄ and the Gauss–Newton Hessian H = ∇²_w f (the cost is quadratic in w,
so H is its exact Hessian; the curvature of the constraints, i.e. of the load equations
w_r · Vo_r = P, is left out). The new iterate is w⁺ = w̄ + Δw* (full step, no line search).
The real-time iteration (Diehl) takes one step per sample from the shifted previous solution;
the SQP repeats it until the iterate is within tol of the fixed point, by the contraction
estimate of :func:`converged` (or ‖Δw‖∞ ≤ tol). A fixed point Δw* = 0 is a KKT point of the
NLP, so the SQP converges to the NLP's optimum.

**Condensing.** The variables split into the stage variables s (states x_j, carried inputs
v_j), the lifted variables l (a_j) and the free variables q (inputs u_j, slacks s_j). The
equality rows that involve l and are not gap-closing rows (the load equations of each
interval) determine l; the others (gap-closing and initial-value rows) determine s. The
lifted variables are eliminated first, interval by interval (J_ll is block diagonal)::

    Δl = a_l + L_s Δs + L_q Δq,   [a_l, L_s, L_q] = −J_ll⁻¹ [g_l, J_ls, J_lq],

which leaves the stage recursion (block lower bidiagonal with identity diagonal blocks: the
linearised x_{j+1} = A_j x_j + B_j u_j)::

    Ĵ_ss Δs = −ĝ_s − Ĵ_sq Δq,   Ĵ_ss = J_ss + J_sl L_s,  ĝ_s = g_s + J_sl a_l,
                                Ĵ_sq = J_sq + J_sl L_q,

solved by block forward substitution on its block triangular form: Δs = a_s + M_s Δq. With
Δw = z₀ + Z Δq (rows of Z: M_s for s, L_s M_s + L_q for l, I for q) the condensed QP in Δq is
dense and small (N n_u + N n_s variables)::

    min  ½ Δqᵀ (Zᵀ H Z) Δq + (Zᵀ (∇f + H z₀))ᵀ Δq
    s.t. lbg_I − g_I − J_I z₀ ≤ J_I Z Δq ≤ ubg_I − g_I − J_I z₀
         lbw_k − w̄_k − z₀,k ≤ Z_k Δq ≤ ubw_k − w̄_k − z₀,k   (dependent variables k with
                                                              a finite bound only)
         lbw_q − w̄_q ≤ Δq ≤ ubw_q − w̄_q

Only the upper triangle of Zᵀ H Z is computed; the rows of Z for l only where the cost or the
rows need them (here nowhere): after the QP, Δs and then Δl are expanded from Δq.

**Scaling.** The variables span volts to amperes and the rows likewise, so the QP is
solved in ξ = D⁻¹ Δq with D_k = 1/√(max(‖H_c[:, k]‖∞, ‖A_c[:, k]‖∞)) (one Ruiz
equilibration pass) and every row of A_c D divided by its ∞-norm; a column or row that is
zero keeps the scale 1.

**Preparation and feedback** (as acados splits the real-time iteration). The measured state
x̂ enters only the initial-value rows x_0 − x̂ = 0, so every vector of the condensed QP is
affine in x̂ and its matrices do not depend on it. The *preparation* linearises, condenses
and scales at the shifted iterate with x̂ set to that iterate's own x_0 — it needs no
measurement — and also returns the vectors' derivatives in x̂ (the extra right-hand-side
columns ∂g/∂x̂ through the same eliminations). The *feedback*, once x̂ is measured, moves the
QP's gradient and row bounds and the expansion's offsets by those derivatives times
Δx̂ = x̂ − x_0 (a few small matrix–vector products), solves the QP and expands the step:
exactly the step of the QP condensed at the measured x̂.

The preparation is one CasADi function of (w̄, p) (here, or by stage blocks in
:mod:`~shipgrid.controllers.structured`), compiled to C with
:func:`~shipgrid.controllers.codegen.compiled_library` where a compiler exists. The feedback
(:mod:`~shipgrid.controllers.feedback`) solves the QP first with every slack at zero and
only the variables' bounds (DAQP, a box-constrained QP with the cost's curvature), in one
function compiled with it, its answer taken only where it satisfies the full QP's KKT
conditions; else by qpOASES (dense, semidefinite Hessian, since the L1 slacks have no
curvature; hot-started from the previous QP's active set). It reads the preparation's
outputs in place (shared buffers). The iteration itself, its convergence test and its
phases' times are :class:`~shipgrid.controllers.sqp.CondensedSQP`'s.
Everything consumes the OCP through its NLP, bounds, row masks and index helpers, so rows,
slacks or states added to the OCP need no change here.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from functools import cached_property
from typing import Protocol

import casadi as ca
import numpy as np

from ..arrays import FloatArray, IntArray
from .evaluation import BufferedFunction, called_functions
from .ocp import OCP

log = logging.getLogger(__name__)



def _indices(ocp: OCP, index: Callable[[int], slice], stages: int) -> IntArray:
    """The indices of w that ``index(j)`` selects, j = 0..stages−1."""
    idx = np.arange(ocp.n_w)
    return np.concatenate([idx[index(j)] for j in range(stages)])


def stage_variables(ocp: OCP) -> IntArray:
    """Indices of w of the stage variables x_j, v_j (j = 0..N), in increasing order."""
    n = ocp.horizon
    return np.sort(np.concatenate([_indices(ocp, ocp.x_index, n + 1),
                                   _indices(ocp, ocp.v_index, n + 1)]))


def lifted_variables(ocp: OCP) -> IntArray:
    """Indices of w of the lifted variables a_j (j = 0..N−1), in increasing order."""
    return np.sort(_indices(ocp, ocp.z_index, ocp.horizon))


def free_variables(ocp: OCP) -> IntArray:
    """Indices of w of the free variables (inputs u_j, slacks s_j, any other block).

    Neither stage nor lifted variables, in increasing order.
    """
    return np.setdiff1d(np.arange(ocp.n_w),
                        np.concatenate([stage_variables(ocp), lifted_variables(ocp)]))


def forward_substitution(a: ca.SX, b: ca.SX) -> ca.SX:
    """The solution Y of A Y = B for a structurally nonsingular A.

    It is found by block forward substitution on A's block triangular form P A Q (CasADi's
    Dulmage–Mendelsohn permutation, block lower triangular)::

        Y_k = A_kk⁻¹ (B_k − Σ_{l<k} A_kl Y_l),   Y = Q [Y_1; …; Y_nb]

    so that only the small diagonal blocks are factorised. Blocks of one structure (the
    stages' load equations) share one solve function (:func:`_block_solve`), whose code is
    generated once rather than once per block: the same operations in less machine code,
    which is what the closed loop's cold caches pay for.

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
    solvers: dict[tuple[str, str], ca.Function] = {}
    for k in range(nb):
        r = list(range(rb[k], rb[k + 1]))
        rhs = bp[r, :]
        if k > 0:
            rhs = rhs - ca.mtimes(ap[r, list(range(cb[k]))], ca.vertcat(*parts))
        diag = ap[r, list(range(cb[k], cb[k + 1]))]
        parts.append(rhs / diag if len(r) == 1 else _block_solve(diag, rhs, solvers))
    y = ca.SX(a.size2(), b.size2())
    y[list(cp), :] = ca.vertcat(*parts)
    return y


def _block_solve(diag: ca.SX, rhs: ca.SX, solvers: dict[tuple[str, str], ca.Function]) -> ca.SX:
    """diag⁻¹ rhs, by one shared function for every block of the same structure.

    The columns of ``rhs`` without a structural nonzero are left out, so that the blocks of
    the stages share their structure; each structure's solve is one CasADi function, called
    (never inlined) by every block that has it: its code is generated once.
    """
    cols = np.unique(np.asarray(rhs.sparsity().get_triplet()[1], int)).tolist()
    packed = rhs[:, cols]
    key = (diag.sparsity().serialize(), packed.sparsity().serialize())
    if key not in solvers:
        d, b = ca.SX.sym("diag", diag.sparsity()), ca.SX.sym("rhs", packed.sparsity())
        solvers[key] = ca.Function(f"rti_block_solve{len(solvers)}", [d, b], [ca.solve(d, b)],
                                   {"never_inline": True})
    y = ca.SX(rhs.size1(), rhs.size2())
    y[:, cols] = solvers[key](diag, packed)
    return y


def _unit_scale(norms: list[ca.SX], exponent: float) -> ca.SX:
    """norm^(−exponent) where the norm is positive, else 1."""
    n = ca.vertcat(*norms)
    return ca.if_else(n > 0, n ** (-exponent), 1)


def _column_norms(m: ca.SX) -> list[ca.SX]:
    """‖m[:, k]‖∞ of every column (a structurally empty column: 0)."""
    return [ca.mmax(ca.fabs(m[:, k])) if m[:, k].nnz() else ca.SX(0)
            for k in range(m.size2())]


def _rows_touching(jac: ca.SX, rows: list[int], cols: IntArray) -> np.ndarray:
    """Mask over ``rows``: the row has a structural nonzero in one of ``cols``."""
    r, c = (np.asarray(v, int) for v in jac.sparsity().get_triplet())
    hit = np.zeros(jac.size1(), bool)
    hit[r[np.isin(c, cols)]] = True
    return hit[rows]


def condensing_function(ocp: OCP, split: bool = True) -> ca.Function:
    """The preparation phase: the scaled condensed QP of one SQP step, as a function of (w̄, p).

    The measured state x̂ (the first entries of p) enters the NLP only through the
    initial-value rows x_0 − x̂ = 0, affinely with constant coefficients, so the condensed
    QP's vectors are affine in x̂: with ``split`` the function returns them at the given p
    and their derivatives in x̂, and the feedback phase adds ``(x̂ − x̂_p)`` times those;
    without, the derivatives have no columns (the converged SQP, which condenses at the
    measured x̂ and so needs none).

    Returns
    -------
    casadi.Function
        ``rti_prepare(w, p) -> (h, g, a, lba, uba, lbx, ubx, d, zs, z0s, al, ls, lq, gx, ax,
        z0x, alx)``: the QP ``min ½ ξᵀ h ξ + gᵀ ξ, lba ≤ a ξ ≤ uba, lbx ≤ ξ ≤ ubx`` in the
        scaled free variables, the expansion Δq = d ⊙ ξ, Δs = z0s + zs ξ,
        Δl = al + ls Δs + lq ξ; and for a change Δx̂ of the measured state: g + gx Δx̂,
        lba − ax Δx̂, uba − ax Δx̂, z0s + z0x Δx̂, al + alx Δx̂.

    Raises
    ------
    ValueError
        If the equality rows do not determine the stage and lifted variables, or x̂ enters
        the NLP otherwise than affinely with constant coefficients.
    """
    nlp = ocp.nlp
    w, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
    x_hat = p[:ocp.model.nx]
    lbw, ubw, lbg, ubg = ocp.bounds
    st, li, q = stage_variables(ocp), lifted_variables(ocp), free_variables(ocp)
    jac = ca.jacobian(g, w)
    jx = ca.jacobian(g, x_hat) if split else ca.SX(g.numel(), 0)
    if split and (ca.depends_on(jx, ca.vertcat(w, p)) or ca.depends_on(f, x_hat)):
        raise ValueError("the measured state enters the NLP otherwise than through affine "
                         "initial-value rows: the RTI cannot split this OCP")
    eq = np.flatnonzero(~ocp.inequality_mask).tolist()
    ineq = np.flatnonzero(ocp.inequality_mask).tolist()
    local = _rows_touching(jac, eq, li) & ~ocp.gap_mask[eq]
    rl = [r for r, k in zip(eq, local, strict=True) if k]
    rs = [r for r, k in zip(eq, local, strict=True) if not k]
    if len(rl) != len(li) or len(rs) != len(st):
        raise ValueError(f"{len(rl)} and {len(rs)} equality rows for {len(li)} lifted and "
                         f"{len(st)} stage variables: the RTI cannot condense this OCP")
    sl, ll, ql = st.tolist(), li.tolist(), q.tolist()
    nq, ns = len(ql), len(sl)
    # the lifted variables, interval by interval: Δl = a_l + L_s Δs + L_q Δq + L_x Δx̂
    loc = -forward_substitution(jac[rl, ll], ca.horzcat(g[rl], jac[rl, sl], jac[rl, ql],
                                                        jx[rl, :]))
    a_l, l_s = loc[:, 0], loc[:, 1:1 + ns]
    l_q, l_x = loc[:, 1 + ns:1 + ns + nq], loc[:, 1 + ns + nq:]
    # the stage recursion: Δs = a_s + M_s Δq + M_x Δx̂
    j_sl = jac[rs, ll]
    rec = -forward_substitution(jac[rs, sl] + ca.mtimes(j_sl, l_s),
                                ca.horzcat(g[rs] + ca.mtimes(j_sl, a_l),
                                           jac[rs, ql] + ca.mtimes(j_sl, l_q),
                                           jx[rs, :] + ca.mtimes(j_sl, l_x)))
    a_s, m_s, m_x = rec[:, 0], rec[:, 1:1 + nq], rec[:, 1 + nq:]
    z0 = ca.SX(ocp.n_w, 1)
    z0[sl] = a_s
    z0[ll] = a_l + ca.mtimes(l_s, a_s)
    z = ca.SX(ocp.n_w, nq)
    z[sl, :] = m_s
    z[ll, :] = ca.mtimes(l_s, m_s) + l_q
    z[ql, :] = ca.SX.eye(nq)
    z_x = ca.SX(ocp.n_w, jx.size2())
    z_x[sl, :] = m_x
    z_x[ll, :] = ca.mtimes(l_s, m_x) + l_x
    dep = np.concatenate([st, li])
    bounded = [int(i) for i in np.sort(dep) if np.isfinite(lbw[i]) or np.isfinite(ubw[i])]
    rows = ca.vertcat(jac[ineq, :], ca.SX.eye(ocp.n_w)[bounded, :])
    level = ca.vertcat(g[ineq], w[bounded]) + ca.mtimes(rows, z0)
    lo = np.concatenate([lbg[ineq], lbw[bounded]])
    hi = np.concatenate([ubg[ineq], ubw[bounded]])
    hess, grad = ca.hessian(f, w)
    h_full = ca.mtimes(z.T, ca.mtimes(hess, z))
    h_c = ca.triu(h_full) + ca.triu(h_full, False).T  # the lower triangle is never formed
    g_c = ca.mtimes(z.T, grad + ca.mtimes(hess, z0))
    a_c = ca.mtimes(rows, z)
    d = _unit_scale([ca.fmax(hn, an) for hn, an in zip(_column_norms(h_c), _column_norms(a_c),
                                                        strict=True)], 0.5)
    a_d = ca.mtimes(a_c, ca.diag(d))
    r = _unit_scale(_column_norms(a_d.T), 1.0)
    # a change Δx̂ moves the level by (∂g_I/∂x̂ + rows Z_x) Δx̂, the gradient by Zᵀ H Z_x Δx̂
    level_x = ca.vertcat(jx[ineq, :], ca.SX(len(bounded), jx.size2())) + ca.mtimes(rows, z_x)
    outs = [ca.mtimes([ca.diag(d), h_c, ca.diag(d)]), d * g_c, ca.mtimes(ca.diag(r), a_d),
            r * (lo - level), r * (hi - level), (lbw[ql] - w[ql]) / d, (ubw[ql] - w[ql]) / d,
            d, ca.mtimes(m_s, ca.diag(d)), a_s, a_l, l_s, ca.mtimes(l_q, ca.diag(d)),
            ca.mtimes(ca.diag(d), ca.mtimes(z.T, ca.mtimes(hess, z_x))),
            ca.mtimes(ca.diag(r), level_x), m_x, l_x]
    return ca.Function("rti_prepare", [w, p], outs, ["w", "p"], list(PREPARED))


PREPARED = ("h", "g", "a", "lba", "uba", "lbx", "ubx", "d", "zs", "z0s", "al", "ls", "lq", "gx",
            "ax", "z0x", "alx")
"""The outputs of the preparation phase (:func:`condensing_function`), in order."""


def symbolic_recipe(ocp: OCP, split: bool) -> str:
    """What :class:`SymbolicCondensing` and :func:`objective_function` are built from, exactly.

    The repr of the frozen OCP (its grid model, settings, t_s and mode, every number in
    full) and the split: the recipe under which their compiled build is recorded
    (:func:`~shipgrid.controllers.codegen.recorded_functions`).
    """
    return f"rti_prepare, rti_objective | {ocp!r} | split={split}"


def objective_function(ocp: OCP) -> ca.Function:
    """``rti_objective(w, p) -> f``: the NLP's cost."""
    nlp = ocp.nlp
    return ca.Function("rti_objective", [nlp["x"], nlp["p"]], [nlp["f"]], ["w", "p"], ["f"])


# instructions that are no operation of their own (a call counts its function's operations)
_NOT_COUNTED = frozenset({ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_PARAMETER,
                          ca.OP_ASSIGN, ca.OP_CALL})


def operation_count(function: ca.Function) -> int:
    """The arithmetic operations of one evaluation of an SX ``function`` (its flops).

    A call to another SX function counts that function's operations.
    """
    own = sum(function.instruction_id(k) not in _NOT_COUNTED
              for k in range(function.n_instructions()))
    return own + sum(operation_count(fn) for fn in called_functions(function))


class SymbolicCondensing:
    """The preparation phase as one symbolic CasADi function (:func:`condensing_function`).

    Compact and fast where the horizon and the stage blocks are small (the paper's ship); its
    size grows with the square of the horizon and the product of the state, lifted and input
    sizes, which :class:`~shipgrid.controllers.structured.StructuredCondensing` avoids.

    Parameters
    ----------
    ocp, split
        What :func:`condensing_function` builds it from.
    compiled
        Its compiled build, loaded by its recipe (:func:`symbolic_recipe`): then the symbolic
        function is built only if asked for (:attr:`function`, :attr:`flops`).

    Attributes
    ----------
    sparsities
        The sparsity of every output of :data:`PREPARED`.
    outputs
        Their nonzeros after a call, in buffers allocated once.
    inputs
        The arrays it reads, ``"w"`` and ``"p"``, allocated once: :meth:`evaluate` prepares
        at what they hold.
    """

    def __init__(self, ocp: OCP, split: bool, compiled: ca.Function | None = None) -> None:
        self._ocp = ocp
        self.split = split
        evaluated = self.function if compiled is None else compiled
        self.sparsities = {name: evaluated.sparsity_out(name) for name in PREPARED}
        self.bind(evaluated)

    @cached_property
    def function(self) -> ca.Function:
        """The function code generation may compile (``rti_prepare``)."""
        return condensing_function(self._ocp, self.split)

    @cached_property
    def flops(self) -> int:
        """Arithmetic operations of one call (:func:`operation_count`), counted when asked."""
        return operation_count(self.function)

    def bind(self, function: ca.Function) -> None:
        """Evaluate ``function`` (``rti_prepare``, compiled or not) at every call.

        The buffers of :attr:`inputs` and :attr:`outputs` stay the same arrays.
        """
        self._call = BufferedFunction(function, shared=getattr(self, "inputs", None),
                                      results=getattr(self, "outputs", None))
        self.inputs, self.outputs = self._call.inputs, self._call.outputs

    def __call__(self, w: FloatArray, p: FloatArray) -> None:
        """Prepare the QP at (w̄ = ``w``, ``p``): fill :attr:`outputs`."""
        self._call(w=w, p=p)

    def evaluate(self) -> None:
        """Prepare the QP at what :attr:`inputs` hold: fill :attr:`outputs`."""
        self._call()


class Preparation(Protocol):
    """What the SQP needs of a preparation phase (symbolic or structured condensing)."""

    @property
    def function(self) -> ca.Function:
        """The CasADi function it evaluates, which code generation may compile."""

    sparsities: dict[str, ca.Sparsity]
    """The sparsity of every output of :data:`PREPARED`."""
    outputs: dict[str, FloatArray]
    """Their nonzeros after a call."""
    inputs: dict[str, FloatArray]
    """The arrays it reads, ``"w"`` and ``"p"`` (:meth:`evaluate`)."""
    @property
    def flops(self) -> int:
        """Arithmetic operations of one call."""

    split: bool
    """Whether the outputs carry the derivatives in the measured state."""

    def bind(self, function: ca.Function) -> None:
        """Evaluate ``function`` (:attr:`function`, compiled) from now on."""

    def __call__(self, w: FloatArray, p: FloatArray) -> None:
        """Prepare the QP at (w̄ = ``w``, ``p``): fill :attr:`outputs`."""

    def evaluate(self) -> None:
        """Prepare the QP at what :attr:`inputs` hold: fill :attr:`outputs`."""
