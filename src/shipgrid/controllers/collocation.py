"""Radau IIA collocation: the prediction model's discretisation of the stiff plant over t_s.

On one sampling interval the state is approximated by ``elements`` polynomials of degree
``degree`` through the Radau points τ_1 < … < τ_d = 1 of each element (Radau IIA, order
2d − 1, L-stable). With X_0 the state at the element start and X_r at its collocation points,
the collocation equations are::

    Σ_{j=0..d} C[j, r] X_j = h f(X_r, u, d)   for r = 1..d,

where h = t_s / elements and C[j, r] = ℓ_j'(τ_r) for the Lagrange basis ℓ_j on
{0, τ_1, …, τ_d}. The element's end state is X_d (τ_d = 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ..model import GridModel


@dataclass(frozen=True)
class RadauCollocation:
    """Collocation equations of one sampling interval.

    Parameters
    ----------
    model
        The grid model whose right-hand side is collocated.
    t_s
        Interval length (s).
    elements
        Finite elements per interval.
    degree
        Collocation points per element.
    """

    model: GridModel
    t_s: float
    elements: int = 2
    degree: int = 3

    @cached_property
    def coefficients(self) -> np.ndarray:
        """The matrix C[j, r] = ℓ_j'(τ_r), shape (d+1, d+1)."""
        d = self.degree
        tau = np.array([0.0, *ca.collocation_points(d, "radau")])
        c = np.zeros((d + 1, d + 1))
        for j in range(d + 1):
            basis = np.poly1d([1.0])
            for r in range(d + 1):
                if r != j:
                    basis *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
            deriv = np.polyder(basis)
            c[j] = [deriv(tr) for tr in tau]
        return c

    @property
    def n_points(self) -> int:
        """Collocation states per interval: elements × degree."""
        return self.elements * self.degree

    def equations(self, x0: ca.SX, u: ca.SX, d: ca.SX, z: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Collocation residuals and end state of the interval.

        Parameters
        ----------
        x0
            State at the start of the interval.
        u, d
            δV per resistive unit and loads, held over the interval.
        z
            Collocation states, shape (nx, elements·degree), element by element.

        Returns
        -------
        residuals, x_end
            Residuals scaled by 1/h (so they read as state derivatives), and the end state.
        """
        h = self.t_s / self.elements
        c = self.coefficients
        res = []
        start = x0
        for e in range(self.elements):
            pts = [start] + [z[:, e * self.degree + r] for r in range(self.degree)]
            for r in range(1, self.degree + 1):
                lhs = sum(c[j, r] * pts[j] for j in range(self.degree + 1))
                res.append(lhs / h - self.model.rhs(pts[r], u, d))
            start = pts[-1]
        return ca.vertcat(*res), start

    def step_function(self) -> ca.Function:
        """The implicit one-interval map F(x, u, d) -> x⁺, by Newton's method on the
        collocation equations (for checking the prediction against the plant)."""
        m = self.model
        x = ca.SX.sym("x", m.nx)
        u = ca.SX.sym("u", m.nu)
        d = ca.SX.sym("d", m.nd)
        z = ca.SX.sym("z", m.nx, self.n_points)
        res, x_end = self.equations(x, u, d, z)
        zv = ca.vec(z)
        g = ca.Function("g", [zv, ca.vertcat(x, u, d)], [res])
        solve = ca.rootfinder("solve", "newton", g, {"abstol": 1e-9})
        p = ca.vertcat(x, u, d)
        z0 = ca.repmat(x, self.n_points, 1)
        zs = solve(z0, p)
        end = ca.Function("end", [zv, x, u, d], [x_end])
        return ca.Function("F", [x, u, d], [end(zs, x, u, d)], ["x", "u", "d"], ["x_next"])
