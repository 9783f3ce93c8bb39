"""The optimisation paths an NMPC can be solved with, by name, all behind ``nlpsol``.

A path is an NLP solver plugin, its options, and whether the NLP's functions are evaluated
by CasADi's virtual machine or compiled to C (:mod:`shipgrid.controllers.codegen`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import casadi as ca

from .codegen import CodegenError, compiled_library

if TYPE_CHECKING:
    from .ocp import OCP

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SolverPath:
    """One way of solving the NMPC's NLP."""

    plugin: str
    codegen: bool
    description: str

    def options(self, ocp: OCP) -> dict[str, Any]:
        """The plugin's options for ``ocp``."""
        if self.plugin == "ipopt":
            return {"ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
                    "ipopt.max_iter": 200}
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
}
SOLVERS: dict[str, str] = {name: p.description for name, p in SOLVER_PATHS.items()}


def build_nlpsol(name: str, ocp: OCP, options: dict[str, Any] | None = None
                 ) -> tuple[ca.Function, str]:
    """The NLP solver ``name`` for ``ocp`` and the path actually used.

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
