"""The optimisation paths an NMPC can be solved with, by name."""

from __future__ import annotations

SOLVERS: dict[str, str] = {
    "ipopt": "CasADi + IPOPT (interior point, exact Hessian), the reference",
}
