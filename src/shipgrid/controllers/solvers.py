"""The optimisation paths an NMPC can be solved with, by name, all behind ``nlpsol``."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import casadi as ca

if TYPE_CHECKING:
    from .ocp import OCP


def _ipopt(ocp: OCP) -> tuple[str, dict[str, Any]]:
    return "ipopt", {"ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
                     "ipopt.max_iter": 200}


def _fatrop(ocp: OCP) -> tuple[str, dict[str, Any]]:
    return "fatrop", {"structure_detection": "auto", "equality": [bool(v) for v in ocp.gap_mask],
                      "expand": True, "fatrop.print_level": 0, "fatrop.tol": 1e-8,
                      "fatrop.max_iter": 200}


SOLVERS: dict[str, str] = {
    "ipopt": "CasADi + IPOPT (interior point, sparse LDLᵀ by MUMPS, exact Hessian): the reference",
    "fatrop": "CasADi + fatrop (interior point exploiting the stage structure by a Riccati "
              "recursion, exact Hessian)",
}
_BUILDERS: dict[str, Callable[[OCP], tuple[str, dict[str, Any]]]] = {
    "ipopt": _ipopt, "fatrop": _fatrop,
}


def build_nlpsol(name: str, ocp: OCP, options: dict[str, Any] | None = None) -> ca.Function:
    """The NLP solver ``name`` for ``ocp``, with ``options`` overriding the defaults."""
    plugin, opts = _BUILDERS[name](ocp)
    opts = {"print_time": False, **opts, **(options or {})}
    return ca.nlpsol(f"nmpc_{ocp.mode.value}_{name}", plugin, ocp.nlp, opts)
