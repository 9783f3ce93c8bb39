"""The feedback phase of the real-time iteration and the SQP: the QP at the measured state.

Once the measured state x̂ is known, the QP prepared by the condensing
(:func:`~shipgrid.controllers.rti.condensing_function`, whose equations are in
:mod:`shipgrid.controllers.rti`) has its vectors moved by their derivatives in x̂ times
Δx̂ = x̂ − x̂_p, is solved, and its answer ξ expanded into the new iterate w = w0 + Δw.

The QP is solved first by its bounds alone: every slack at zero and the rows left out, a
box-constrained QP in the inputs that DAQP solves, its answer taken only where it satisfies
the full QP's KKT conditions (:func:`bounds_only_qp`). That path is one CasADi function
(:func:`bounds_feedback_function`) which code generation compiles whole; where its answer is
not certified, or the last answer had a binding row, qpOASES solves the full QP
(:func:`full_feedback_function`). :class:`~shipgrid.controllers.sqp.CondensedSQP` chooses
between them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from ..arrays import IntArray
from .evaluation import quiet_stdout
from .ocp import OCP
from .rti import PREPARED, free_variables, lifted_variables, stage_variables

CERTIFICATE_TOL = 1e-8
"""Tolerance of the bounds-only QP's certificate (:func:`bounds_only_qp`), in the scaled QP.

The QP is equilibrated (rows of unit ∞-norm, columns scaled by the Hessian's and the rows'
norms), so this is relative to its entries; qpOASES' own answers on the recorded QPs of the
benchmark scenarios differ from the certified ones by up to 3e-9 (benchmarks/RESULTS.md)."""


def slack_positions(ocp: OCP) -> IntArray:
    """The positions in the condensed QP's variables (the free variables) of the slacks."""
    slacks = np.concatenate([np.arange(ocp.n_w)[ocp.s_index(j)] for j in range(ocp.horizon)])
    return np.flatnonzero(np.isin(free_variables(ocp), slacks))


def bounds_only_qp(h: ca.MX, g: ca.MX, a: ca.MX, lba: ca.MX, uba: ca.MX, lbx: ca.MX,
                   ubx: ca.MX, slacks: IntArray) -> tuple[ca.MX, ca.MX]:
    """The QP ``min ½ ξᵀ h ξ + gᵀ ξ, lba ≤ a ξ ≤ uba, lbx ≤ ξ ≤ ubx`` by its bounds alone.

    The slacks (positions ``slacks``) are fixed at their lower bounds, the rows left out, and
    DAQP solves the box-constrained QP in the other variables (``h`` restricted to them must
    be positive definite for DAQP's answer to be right). The answer ξ is certified when it
    satisfies the full QP's KKT conditions with no row binding::

        ‖ξ − P_[lbx, ubx](ξ − (h ξ + g))‖∞ ≤ tol     (the natural residual: stationarity,
                                                      each bound's multiplier of its sign)
        lba − tol ≤ a ξ ≤ uba + tol                   (every row feasible)

    tol = :data:`CERTIFICATE_TOL`. For a convex QP (``h`` positive semidefinite, as the
    Gauss–Newton Hessian is) a certified ξ is its optimum. An entry that is not a number
    anywhere in the QP fails the certificate.

    Returns
    -------
    tuple of casadi.MX
        ξ, and 1 if it is certified (else 0: a row binds, a slack is needed, or DAQP's answer
        is wrong).
    """
    n = g.numel()
    keep = np.setdiff1d(np.arange(n), slacks).tolist()
    xi = ca.MX(n, 1)
    xi[slacks.tolist()] = lbx[slacks.tolist()]
    with quiet_stdout():
        box = ca.conic("rti_bounds_qp", "daqp", {"h": ca.Sparsity.dense(len(keep), len(keep)),
                                                 "a": ca.Sparsity(0, len(keep))},
                       {"error_on_fail": False})
    # DAQP takes the Hessian dense; the products keep h's structural zeros
    xi[keep] = box(h=ca.densify(h[keep, keep]), g=(g + ca.mtimes(h, xi))[keep], lbx=lbx[keep],
                   ubx=ubx[keep])["x"]
    checks = [ca.fabs(xi - ca.fmin(ca.fmax(xi - (ca.mtimes(h, xi) + g), lbx), ubx))]
    if a.size1():
        level = ca.mtimes(a, xi)
        checks += [lba - level, level - uba]
    # each comparison is 0 or 1, also for NaN (a maximum of the residuals would skip a NaN)
    return xi, ca.mmin(ca.vertcat(*checks) <= CERTIFICATE_TOL)


def _moved_and_expanded(ocp: OCP, sparsities: dict[str, ca.Sparsity]
                        ) -> tuple[list[ca.MX], dict[str, ca.MX], Callable[[ca.MX], ca.MX]]:
    """The feedback's inputs, the QP's vectors moved by Δx̂, and the expansion of a QP answer.

    Returns
    -------
    inputs
        ``[w0, p, dx, <the outputs of the preparation>]``, symbols of ``sparsities``.
    qp
        The QP at the measured state: ``h, a, lbx, ubx`` as prepared and
        ``g + gx Δx̂, lba − ax Δx̂, uba − ax Δx̂``.
    expand
        ξ ↦ w = w0 + Δw: Δs = z0s + z0x Δx̂ + zs ξ, Δl = al + alx Δx̂ + ls Δs + lq ξ,
        Δq = d ⊙ ξ, each scattered to its place in w.
    """
    n = ocp.n_w
    w0, p = ca.MX.sym("w0", n), ca.MX.sym("p", ocp.n_p)
    dx = ca.MX.sym("dx", sparsities["gx"].size2())  # none when not split
    c = {name: ca.MX.sym(name, sparsities[name]) for name in PREPARED}
    shift = ca.mtimes(c["ax"], dx)
    qp = {"h": c["h"], "g": c["g"] + ca.mtimes(c["gx"], dx), "a": c["a"],
          "lba": c["lba"] - shift, "uba": c["uba"] - shift, "lbx": c["lbx"], "ubx": c["ubx"]}

    def expand(xi: ca.MX) -> ca.MX:
        ds = c["z0s"] + ca.mtimes(c["z0x"], dx) + ca.mtimes(c["zs"], xi)
        dl = (c["al"] + ca.mtimes(c["alx"], dx) + ca.mtimes(c["ls"], ds)
              + ca.mtimes(c["lq"], xi))
        return (w0 + ca.mtimes(_scatter(n, stage_variables(ocp)), ds)
                + ca.mtimes(_scatter(n, lifted_variables(ocp)), dl)
                + ca.mtimes(_scatter(n, free_variables(ocp)), c["d"] * xi))

    return [w0, p, dx, *c.values()], qp, expand


def _step(w: ca.MX, w0: ca.MX) -> ca.MX:
    """‖w − w0‖∞, NaN where an entry of w is NaN or infinite (a maximum alone skips a NaN)."""
    finite = ca.mmin(ca.fabs(w) < np.inf)
    return ca.if_else(finite, ca.mmax(ca.fabs(w - w0)), np.nan)


INPUTS = ("w0", "p", "dx", *PREPARED)
"""The inputs of both feedback functions: the iterate, the parameters, Δx̂ = x̂ − x̂_p (the
measured state less the one the preparation was evaluated at; none when not split) and the
preparation's outputs, read in place."""


def bounds_feedback_function(ocp: OCP, sparsities: dict[str, ca.Sparsity],
                             objective: ca.Function) -> ca.Function:
    """The feedback phase by the bounds-only QP alone, and whether its answer is certified.

    ``sparsities`` are those of the preparation's outputs (:data:`PREPARED`), symbolic or
    structured. With every slack at zero and the rows left out the QP is a box-constrained QP
    in the inputs, with the cost's curvature: DAQP solves it in a fraction of qpOASES' set-up
    time, and its answer is the full QP's own where it is certified (:func:`bounds_only_qp`).
    The function holds no call back into Python and no qpOASES, so code generation compiles
    it whole (DAQP's generated code with CasADi's DAQP library,
    :func:`~shipgrid.controllers.codegen.compiled_library`).

    Returns
    -------
    casadi.Function
        ``rti_bounds_feedback(w0, p, dx, <the outputs of the preparation>) -> (w, step, f,
        certified)``: the QP's vectors moved by ``dx``, solved by its bounds, expanded into
        w = w0 + Δw; ``step`` = ‖Δw‖∞ (NaN if w has an entry that is not finite); f the NLP's
        cost there; ``certified`` 1 if the answer is the full QP's (else use
        :func:`full_feedback_function`).
    """
    inputs, qp, expand = _moved_and_expanded(ocp, sparsities)
    xi, certified = bounds_only_qp(qp["h"], qp["g"], qp["a"], qp["lba"], qp["uba"], qp["lbx"],
                                   qp["ubx"], slack_positions(ocp))
    w = expand(xi)
    return ca.Function("rti_bounds_feedback", inputs,
                       [w, _step(w, inputs[0]), objective(w, inputs[1]), certified],
                       list(INPUTS), ["w", "step", "f", "certified"])


def full_feedback_function(ocp: OCP, sparsities: dict[str, ca.Sparsity],
                           objective: ca.Function, qp_options: dict[str, Any]) -> ca.Function:
    """The feedback phase by qpOASES on the full QP.

    The QP dense, its Hessian semidefinite (the L1 slacks have no curvature), hot-started
    from the previous QP's active set; used where the bounds-only QP is not tried or not
    certified (:func:`bounds_feedback_function`).

    Returns
    -------
    casadi.Function
        ``rti_feedback(w0, p, dx, <the outputs of the preparation>) -> (w, step, f, free)``:
        as :func:`bounds_feedback_function`'s first three; ``free`` 1 if no row binds at the
        answer (then try the bounds-only QP next time).
    """
    inputs, qp, expand = _moved_and_expanded(ocp, sparsities)
    with quiet_stdout():  # qpOASES prints a banner for every instance it creates
        solver = ca.conic("rti_qp", "qpoases", {"h": qp["h"].sparsity(),
                                                "a": qp["a"].sparsity()}, qp_options)
    full = solver(**qp)
    free = ca.mmin(full["lam_a"] == 0) if qp["a"].size1() else ca.DM(1)  # (0 for a NaN)
    w = expand(full["x"])
    return ca.Function("rti_feedback", inputs,
                       [w, _step(w, inputs[0]), objective(w, inputs[1]), free],
                       list(INPUTS), ["w", "step", "f", "free"])


def _scatter(n: int, idx: IntArray) -> ca.DM:
    """The n × len(idx) matrix that places a vector at the indices ``idx`` of a length-n one."""
    return ca.DM(ca.Sparsity.triplet(n, len(idx), [int(i) for i in idx], list(range(len(idx)))),
                 1.0)


def feedback_flops(sparsities: dict[str, ca.Sparsity]) -> int:
    """An estimate of the feedback phase's flops: its products and a dense QP's floor.

    The products are those of the feedback functions (2 per nonzero of gx, ax, z0x, alx,
    zs, ls, lq); the QP's floor is one Cholesky factorisation of its n × n Hessian (n³/3) and
    one pass over its m × n rows (2 m n): a lower bound on an active-set solve.
    """
    nnz = sum(sparsities[name].nnz() for name in ("gx", "ax", "z0x", "alx", "zs", "ls", "lq"))
    n, m = sparsities["a"].size2(), sparsities["a"].size1()
    return 2 * nnz + n ** 3 // 3 + 2 * m * n
