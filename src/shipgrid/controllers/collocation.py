"""Radau IIA collocation: the prediction model's discretisation of the stiff plant over t_s.

On one sampling interval the state is approximated by ``elements`` polynomials of degree
``degree`` through the Radau points τ_1 < … < τ_d = 1 of each element (Radau IIA, order
2d − 1, L-stable). With X_0 the state at the element start and X_r at its collocation points,
the collocation equations are::

    Σ_{j=0..d} C[j, r] E X_j = h f(X_r, u, d)   for r = 1..d,

where h = t_s / elements and C[j, r] = ℓ_j'(τ_r) for the Lagrange basis ℓ_j on
{0, τ_1, …, τ_d}, and E the model's mass matrix (the identity but for the reduced
prediction model of :mod:`shipgrid.plant.reduced`, whose network is algebraic). The
element's end state is X_d (τ_d = 1).

**Condensed form.** The model is affine in (x, u) except for the load currents
P_b/V_b of the buses. Writing w_r for the load currents at collocation point r (one per
bus), the collocation equations are affine in (z, x, u, w), so the collocation states
solve a *constant* linear system::

    z = S_x x + S_u u + S_w w + s_0,

and the same Radau solution is given by the n_points · n_b equations
w_r,b · V_b,r(x, u, w) = P_b with x⁺ = E_x x + E_u u + E_w w + e_0. The NMPC carries only w
(n_points · n_b values per interval) instead of every collocation state. Only the
electrical states are condensed (a state of charge, whose rate −Vo·I/E is not affine,
does not act back on them).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from ..plant.model import GridModel


@dataclass(frozen=True)
class CondensedMaps:
    """Affine maps of one interval in the load currents w at the collocation points.

    The electrical states at the collocation points are ``Z = Z_x x + Z_u u + Z_w w + z_0``
    (point by point, ``n_e`` rows each, the last point being the interval's end), with x
    the electrical state at the interval start and u the δV of every resistive unit.
    """

    Z_x: np.ndarray
    Z_u: np.ndarray
    Z_w: np.ndarray
    z_0: np.ndarray
    n_e: int
    n_b: int = 1

    def _rows(self, rows: slice | list[int], x: Any, u: Any, w: Any) -> Any:
        """Rows ``rows`` of Z (NumPy or CasADi arguments)."""
        return self.Z_x[rows] @ x + self.Z_u[rows] @ u + self.Z_w[rows] @ w + self.z_0[rows]

    def points(self, x: Any, u: Any, w: Any) -> Any:
        """Electrical states at the collocation points, one column per point."""
        return ca.reshape(self._rows(slice(None), x, u, w), self.n_e, -1)

    def vo(self, x: Any, u: Any, w: Any) -> Any:
        """Bus voltages at the collocation points, point by point (n_points · n_b,)."""
        if self.n_b == 1:
            return self._rows(slice(0, None, self.n_e), x, u, w)
        rows = [r + b for r in range(0, len(self.z_0), self.n_e) for b in range(self.n_b)]
        return self._rows(rows, x, u, w)

    def end(self, x: Any, u: Any, w: Any) -> Any:
        """Electrical state at the end of the interval (the last collocation point)."""
        return self._rows(slice(len(self.z_0) - self.n_e, None), x, u, w)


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

    @cached_property
    def weights(self) -> np.ndarray:
        """Quadrature weights b_r of one element.

        The collocation equations Σ_{j≥1} C[j, r] (X_j − X_0) = h f_r give
        X_d − X_0 = h Σ_r b_r f_r.
        """
        m = self.coefficients[1:, 1:]
        return np.linalg.solve(m.T, np.eye(self.degree))[-1].copy()

    @property
    def n_points(self) -> int:
        """Collocation points per interval: elements × degree."""
        return self.elements * self.degree

    def _residuals(self, x0: ca.SX, z: ca.SX, rhs: object) -> tuple[ca.SX, ca.SX]:
        """Residuals E Σ C X / h − rhs(r, X_r) of every point, and the end state.

        E is the model's mass matrix (:attr:`~shipgrid.plant.model.GridModel.mass_matrix`,
        on the rows of ``x0``), the identity if it has none: Radau IIA on E dx/dt = f, which
        for a singular E (an index-1 DAE) ends on its algebraic equations (stiffly accurate).
        """
        h = self.t_s / self.elements
        c = self.coefficients
        mass = self.model.mass_matrix
        n = x0.shape[0]
        e_mat = None if mass is None else ca.DM(mass[:n, :n])
        res = []
        start = x0
        for e in range(self.elements):
            pts = [start] + [z[:, e * self.degree + r] for r in range(self.degree)]
            for r in range(1, self.degree + 1):
                lhs = sum(c[j, r] * pts[j] for j in range(self.degree + 1))
                if e_mat is not None:
                    lhs = ca.mtimes(e_mat, lhs)
                res.append(lhs / h - rhs(e * self.degree + r - 1, pts[r]))  # type: ignore[operator]
            start = pts[-1]
        return ca.vertcat(*res), start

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
        return self._residuals(x0, z, lambda _r, xr: self.model.rhs(xr, u, d))

    @cached_property
    def condensed(self) -> CondensedMaps:
        """The affine maps of the condensed form (computed once, numerically)."""
        m = self.model
        n_e, n_b = m.n_electrical, m.n_buses
        x = ca.SX.sym("x", n_e)
        u = ca.SX.sym("u", m.nu)
        w = ca.SX.sym("w", self.n_points * n_b)
        z = ca.SX.sym("z", n_e, self.n_points)
        res, _ = self._residuals(
            x, z, lambda r, xr: m.rhs_load_current(xr, u, w[r * n_b:(r + 1) * n_b]))
        zv = ca.vec(z)
        args = ca.vertcat(x, u, w)
        jac = ca.Function("lin", [zv, args], [ca.jacobian(res, zv), ca.jacobian(res, args),
                                              res])
        j_z, j_a, r0 = (np.asarray(v) for v in jac(0, 0))
        sol = -np.linalg.solve(j_z, np.hstack([j_a, r0]))  # z = S [x; u; w] + s0
        s_mat, s0 = sol[:, :-1], sol[:, -1]
        return CondensedMaps(s_mat[:, :n_e], s_mat[:, n_e:n_e + m.nu], s_mat[:, n_e + m.nu:],
                             s0, n_e, n_b)

    def step_function(self) -> ca.Function:
        """The implicit one-interval map F(x, u, d) -> x⁺.

        It solves the collocation equations by Newton's method (for checking the prediction
        against the plant).
        """
        m = self.model
        x = ca.SX.sym("x", m.nx)
        u = ca.SX.sym("u", m.nu)
        d = ca.SX.sym("d", m.nd)
        z = ca.SX.sym("z", m.nx, self.n_points)
        res, x_end = self.equations(x, u, d, z)
        zv = ca.vec(z)
        p = ca.vertcat(x, u, d)
        g = ca.Function("g", [zv, p], [res])
        end = ca.Function("end", [zv, p], [x_end])
        solve = ca.rootfinder("solve", "newton", g, {"abstol": 1e-6, "max_iter": 50})
        xm, um, dm = ca.MX.sym("x", m.nx), ca.MX.sym("u", m.nu), ca.MX.sym("d", m.nd)
        pm = ca.vertcat(xm, um, dm)
        zs = solve(ca.repmat(xm, self.n_points, 1), pm)
        return ca.Function("F", [xm, um, dm], [end(zs, pm)], ["x", "u", "d"], ["x_next"])
