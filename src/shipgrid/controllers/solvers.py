"""The optimisation paths an NMPC can be solved with, by name.

A path is either an NLP solver plugin behind ``nlpsol`` (solved to convergence at every
sample) or the Gauss–Newton SQP of :mod:`shipgrid.controllers.rti` on a condensed QP (one step
per sample, the real-time iteration, or to convergence), with its options, and whether the
problem's functions are evaluated by CasADi's virtual machine or compiled to C
(:mod:`shipgrid.controllers.codegen`).
Every path is called through :class:`~shipgrid.controllers.evaluation.BufferedFunction`, with
the OCP's constant bounds written once.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from .base import FloatArray
from .codegen import CodegenError, compiled_library
from .evaluation import BufferedFunction, OCPSolver, Solution
from .rti import CondensedSQP

if TYPE_CHECKING:
    from .ocp import OCP

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SolverPath:
    """One way of solving the NMPC's NLP.

    ``plugin`` is the ``nlpsol`` plugin, or ``"rti"`` (the real-time iteration) or ``"sqp"``
    (the same step repeated to convergence) of :mod:`shipgrid.controllers.rti`, whose QP
    solver is qpOASES.
    """

    plugin: str
    codegen: bool
    description: str

    @property
    def condensed(self) -> bool:
        """Whether the path is a Gauss–Newton SQP on the condensed QP."""
        return self.plugin in ("rti", "sqp")

    def options(self, ocp: OCP) -> dict[str, Any]:
        """The plugin's options for ``ocp`` (for ``rti`` and ``sqp``: those of the QP)."""
        if self.plugin == "ipopt":
            return {"ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
                    "ipopt.max_iter": 200}
        if self.condensed:
            # dense: the condensed QP has no sparsity worth exploiting; semidefinite: the L1
            # slacks carry no curvature; a failed QP returns a non-zero code, not an error
            return {"printLevel": "none", "sparse": False, "hessian_type": "semidef",
                    "error_on_fail": False}
        # fatrop reads the stage structure from the gap-closing rows; mu_init = 1e-4 suits
        # the warm-started closed loop (the barrier need not start far from the optimum).
        return {"structure_detection": "auto", "equality": [bool(v) for v in ocp.gap_mask],
                "fatrop.print_level": 0, "fatrop.tol": 1e-8, "fatrop.max_iter": 200,
                "fatrop.mu_init": 1e-4}


SOLVER_PATHS: dict[str, SolverPath] = {
    "ipopt": SolverPath("ipopt", False, "IPOPT (interior point, sparse LDLᵀ by MUMPS, exact "
                        "Hessian), functions in CasADi's virtual machine: the reference"),
    "ipopt-codegen": SolverPath("ipopt", True, "IPOPT with the NLP's functions compiled to C"),
    "fatrop": SolverPath("fatrop", False, "fatrop (interior point exploiting the stage "
                         "structure by a Riccati recursion, exact Hessian)"),
    "fatrop-codegen": SolverPath("fatrop", True, "fatrop with the NLP's functions compiled "
                                 "to C"),
    "rti": SolverPath("rti", False, "real-time iteration: one Gauss–Newton SQP step per "
                      "sample on the condensed, scaled QP (qpOASES), condensing in CasADi's "
                      "virtual machine; not converged at every sample"),
    "rti-codegen": SolverPath("rti", True, "real-time iteration with the condensing "
                              "compiled to C"),
    "sqp": SolverPath("sqp", False, "the real-time iteration's Gauss–Newton SQP step "
                      "repeated until ‖Δw‖∞ ≤ 1e-6: converged at every sample"),
    "sqp-codegen": SolverPath("sqp", True, "converged Gauss–Newton SQP with the condensing "
                              "compiled to C"),
}
SQP_MAX_ITER = 20
"""SQP steps allowed per sample on the ``sqp`` paths before the solve counts as failed."""
AUTO = "auto"
"""The default: the fastest path that returns the converged optimum (:func:`resolve`)."""
AUTO_SQP_SIZE = 80
"""Largest condensed QP (N_p × (decision inputs + slacks) variables) for which ``auto`` picks
``sqp``. Measured side by side (``shipgrid bench``, one 2-core machine), ``sqp`` against
``fatrop-codegen``, ms per step: CS-I N_p = 10 (30 variables) 0.46 / 1.08, N_p = 20 (60)
1.18 / 2.12, N_p = 40 (120) 4.2 / 4.8 (fatrop uncompiled there), N_p = 80 (240) 24.6 / 9.6;
CS-II (60) 1.8 / 2.6; CS-II with every unit doubled (100) 6.8 / 5.7. The dense QP grows
with the cube of its size, fatrop's Riccati recursion linearly in the horizon."""
SOLVERS: dict[str, str] = {
    AUTO: f"sqp for condensed QPs of up to {AUTO_SQP_SIZE} variables or with ramp limits, "
          "else fatrop-codegen (the default): the fastest converged path without a compile "
          "step",
    **{name: p.description for name, p in SOLVER_PATHS.items()}}


LINEAR_PATH = "fatrop-codegen"
"""The path whose cost grows linearly in the horizon (a Riccati recursion over the stages),
which ``auto`` picks for the larger problems."""


def resolve(name: str, ocp: OCP) -> str:
    """The path ``name`` stands for on ``ocp``.

    ``auto`` becomes ``sqp`` when the condensed QP has at most :data:`AUTO_SQP_SIZE`
    variables (no compilation: its compiled variant saves ≈ 0.1 ms per step for 5–35 s of
    compiling per configuration) and whenever the OCP carries ramp-rate rows (fatrop stalls
    short of its tolerance on those), else :data:`LINEAR_PATH`; any other name is itself.
    Both return the converged optimum (``shipgrid bench`` checks them against IPOPT).
    """
    if name != AUTO:
        return name
    size = ocp.horizon * (ocp.nu + ocp.layout.ns)
    if size <= AUTO_SQP_SIZE or ocp.ramped_columns:
        return "sqp"
    return LINEAR_PATH



class NLPSolver:
    """An ``nlpsol`` solved to convergence, with the OCP's bounds written once.

    Parameters
    ----------
    function
        The ``nlpsol``.
    ocp
        The problem whose bounds it is called with.
    """

    def __init__(self, function: ca.Function, ocp: OCP) -> None:
        lbw, ubw, lbg, ubg = ocp.bounds
        self._call = BufferedFunction(function, {"lbx": lbw, "ubx": ubw, "lbg": lbg,
                                                 "ubg": ubg})

    def solve(self, w0: FloatArray, p: FloatArray) -> Solution:
        """Solve from ``w0`` to the solver's tolerance."""
        self._call(x0=w0, p=p)
        st = self._call.stats()
        out = self._call.outputs
        w = out["x"].copy()
        return Solution(w=w, objective=float(out["f"][0]),
                        success=bool(st.get("success", False)) and bool(np.all(np.isfinite(w))),
                        status=str(st.get("return_status", "")),
                        iterations=int(st.get("iter_count", 0)), lam_g=out["lam_g"].copy(),
                        lam_x=out["lam_x"].copy())


def build_nlpsol(name: str, ocp: OCP, options: dict[str, Any] | None = None
                 ) -> tuple[ca.Function, str]:
    """The NLP solver of the ``nlpsol`` path ``name`` for ``ocp`` and the path actually used.

    ``options`` override the path's defaults. A codegen path whose compilation fails (no
    compiler) falls back to the same solver without compiled functions, logs why, and
    reports the path without the ``-codegen`` suffix.
    """
    path = SOLVER_PATHS[name]
    opts = {"print_time": False, **path.options(ocp), **(options or {})}
    fname = f"nmpc_{ocp.mode.value}_{path.plugin}"
    plain = ca.nlpsol(fname, path.plugin, ocp.nlp, {**opts, "expand": True})
    if not path.codegen:
        return plain, name
    try:
        lib = compiled_library(plain)
    except CodegenError as err:
        log.warning("%s: %s; using %s without compiled functions", name, err, path.plugin)
        return plain, path.plugin
    return ca.nlpsol(fname, path.plugin, str(lib), opts), name


def build_solver(name: str, ocp: OCP, options: dict[str, Any] | None = None
                 ) -> tuple[OCPSolver, str]:
    """The solver of path ``name`` for ``ocp`` and the path actually used.

    A codegen path without a compiler reports the path without ``-codegen``; ``options``
    override the path's defaults (for ``rti`` and ``sqp``: qpOASES options). ``auto`` is
    first resolved (:func:`resolve`).
    """
    name = resolve(name, ocp)
    path = SOLVER_PATHS[name]
    if path.condensed:
        sqp = CondensedSQP(ocp, {**path.options(ocp), **(options or {})}, path.codegen,
                           max_iter=1 if path.plugin == "rti" else SQP_MAX_ITER)
        return sqp, name if sqp.compiled or not path.codegen else name.removesuffix("-codegen")
    nlp, used = build_nlpsol(name, ocp, options)
    return NLPSolver(nlp, ocp), used
