"""The reduced-order MVDC model of SPEC §1 (paper eq. 1), written once.

State, for resistive units i (generators, batteries) and supercapacitors j::

    x = [Vo, I_i..., I_j..., V_Cj...]
    u = [δV_i...]                       (one restoration signal per resistive unit)
    d = [P_CPL, P_PPL]

Dynamics::

    C_eq dVo/dt  = Σ_i I_i + Σ_j I_j − (P_CPL + P_PPL) / Vo
    L_i  dI_i/dt = V_ref − R_i I_i − Vo + δV_i
    L_j  dI_j/dt = V_ref − R_j I_j − V_Cj − Vo
    C_j dV_Cj/dt = I_j

The same symbolic right-hand side serves the plant integrator, the linearisation and the
NMPC prediction model.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigError, VoltageCollapseError
from .grid import Grid

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class GridModel:
    """Symbolic and numeric model of one :class:`~shipgrid.grid.Grid`.

    Parameters
    ----------
    grid
        The grid whose equations this model holds.
    connected
        Per unit (``grid.ordered_units`` order), whether it is connected; empty means all.
        A disconnected unit's branch is open: its current stays at zero (dI/dt = 0, and for a
        supercapacitor dV_C/dt = 0), whatever its δV.
    """

    grid: Grid
    connected: tuple[bool, ...] = ()

    # ---- dimensions and names ----------------------------------------------------------
    @property
    def n_resistive(self) -> int:
        """Number of resistive-droop units (= number of δV inputs)."""
        return len(self.grid.resistive)

    @property
    def n_supercaps(self) -> int:
        """Number of supercapacitors."""
        return len(self.grid.supercaps)

    @property
    def nx(self) -> int:
        """State dimension 1 + n_r + 2 n_sc."""
        return 1 + self.n_resistive + 2 * self.n_supercaps

    @property
    def nu(self) -> int:
        """Input dimension n_r (one δV per resistive unit)."""
        return self.n_resistive

    nd: ClassVar[int] = 2
    """Disturbance dimension: [P_CPL, P_PPL]."""

    @cached_property
    def state_names(self) -> tuple[str, ...]:
        """Names of the state entries, e.g. ``('Vo', 'I_SGa', ..., 'Vc_SCa', ...)``."""
        g = self.grid
        return (("Vo",) + tuple(f"I_{u.name}" for u in g.ordered_units)
                + tuple(f"Vc_{u.name}" for u in g.supercaps))

    @cached_property
    def input_names(self) -> tuple[str, ...]:
        """Names of the inputs, ``('dV_SGa', ...)``."""
        return tuple(f"dV_{u.name}" for u in self.grid.resistive)

    @property
    def current_slice(self) -> slice:
        """Slice of x that holds the unit currents, in ``grid.ordered_units`` order."""
        return slice(1, 1 + self.n_resistive + self.n_supercaps)

    @property
    def vc_slice(self) -> slice:
        """Slice of x that holds the supercapacitor voltages V_Cj."""
        return slice(1 + self.n_resistive + self.n_supercaps, self.nx)

    @cached_property
    def _params(self) -> dict[str, FloatArray]:
        g = self.grid
        return {
            "R": np.array([u.R for u in g.ordered_units]),
            "L": np.array([u.L for u in g.ordered_units]),
            "C": np.array([u.C for u in g.supercaps], dtype=float),
            "psi": np.array([u.psi for u in g.ordered_units]),
            "I_max": np.array([u.I_max for u in g.ordered_units]),
        }

    @cached_property
    def _mask(self) -> FloatArray:
        n = len(self.grid.units)
        if not self.connected:
            return np.ones(n)
        if len(self.connected) != n:
            raise ConfigError(f"connected must have one entry per unit ({n}), "
                              f"got {len(self.connected)}")
        return np.array(self.connected, dtype=float)

    def disconnected(self, name: str) -> GridModel:
        """This model with unit ``name`` tripped (see ``connected``)."""
        names = [u.name for u in self.grid.ordered_units]
        if name not in names:
            raise ConfigError(f"no unit named {name!r}; the grid has {names}")
        mask = [bool(v) for v in self._mask]
        mask[names.index(name)] = False
        return GridModel(self.grid, tuple(mask))

    def with_grid(self, grid: Grid) -> GridModel:
        """The same connection state on a re-tuned grid (same units, new parameters)."""
        return GridModel(grid, self.connected)

    @property
    def psi(self) -> FloatArray:
        """Economic weights ψ_k of the units, in state order."""
        return self._params["psi"]

    @property
    def current_limits(self) -> tuple[FloatArray, FloatArray]:
        """Lower and upper current bounds: generators [0, I_max], storage [−I_max, I_max]."""
        from .grid import UnitKind

        hi = self._params["I_max"]
        lo = np.array([0.0 if u.kind is UnitKind.GENERATOR else -u.I_max
                       for u in self.grid.ordered_units])
        return lo, hi

    # ---- the right-hand side -----------------------------------------------------------
    def rhs(self, x: Any, u: Any, d: Any) -> Any:
        """Right-hand side f(x, u, d) of SPEC §1 for CasADi (SX/MX/DM) arguments.

        Parameters
        ----------
        x, u, d
            State (nx), inputs δV (nu) and loads [P_CPL, P_PPL] (W).

        Returns
        -------
        The column vector dx/dt, same CasADi type as the arguments.
        """
        return self.rhs_load_current(x, u, (d[0] + d[1]) / x[0])

    def rhs_load_current(self, x: Any, u: Any, i_load: Any) -> Any:
        """The right-hand side with the load drawn as a current i_load (A) instead of a
        constant power: C_eq dVo/dt = Σ I − i_load, the unit equations unchanged.

        With i_load = (P_CPL + P_PPL)/Vo this is :meth:`rhs`; for a given i_load it is affine
        in (x, u, i_load), which the condensed collocation of the NMPC exploits.
        """
        g = self.grid
        p = self._params
        nr, ns = self.n_resistive, self.n_supercaps
        vo = x[0]
        i_all = x[1:1 + nr + ns]
        i_r = x[1:1 + nr]
        i_s = x[1 + nr:1 + nr + ns]
        vc = x[1 + nr + ns:]
        mask = self._mask
        dvo = (ca.sum1(i_all) - i_load) / g.C_eq
        di_r = (g.V_ref - p["R"][:nr] * i_r - vo + u) / p["L"][:nr]
        if not mask[:nr].all():
            di_r = di_r * mask[:nr]
        parts = [dvo, di_r]
        if ns:
            di_s = (g.V_ref - p["R"][nr:] * i_s - vc - vo) / p["L"][nr:]
            dvc = i_s / p["C"]
            if not mask[nr:].all():
                di_s, dvc = di_s * mask[nr:], dvc * mask[nr:]
            parts += [di_s, dvc]
        return ca.vertcat(*parts)

    @cached_property
    def f(self) -> ca.Function:
        """CasADi function ``f(x, u, d) -> xdot``."""
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u", self.nu)
        d = ca.SX.sym("d", self.nd)
        return ca.Function("f", [x, u, d], [self.rhs(x, u, d)], ["x", "u", "d"], ["xdot"])

    @cached_property
    def jacobians(self) -> ca.Function:
        """CasADi function ``(x, u, d) -> (A, B, E)`` = (∂f/∂x, ∂f/∂u, ∂f/∂d)."""
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u", self.nu)
        d = ca.SX.sym("d", self.nd)
        f = self.rhs(x, u, d)
        return ca.Function("jacobians", [x, u, d],
                           [ca.jacobian(f, x), ca.jacobian(f, u), ca.jacobian(f, d)],
                           ["x", "u", "d"], ["A", "B", "E"])

    def unit_powers(self, x: Any) -> Any:
        """Unit powers P_k = Vo·I_k (W), in ``grid.ordered_units`` order."""
        return x[0] * x[self.current_slice]

    # ---- numeric helpers ---------------------------------------------------------------
    def evaluate(self, x: ArrayLike, u: ArrayLike, d: ArrayLike) -> FloatArray:
        """Numeric f(x, u, d) as a flat NumPy array."""
        return np.asarray(self.f(np.asarray(x, float), np.asarray(u, float),
                                 np.asarray(d, float))).ravel()

    def _input(self, dv: ArrayLike | float) -> FloatArray:
        u = np.broadcast_to(np.asarray(dv, dtype=float), (self.nu,)).copy()
        if not np.all(np.isfinite(u)):
            raise ConfigError(f"δV must be finite, got {u}")
        return u

    def max_transferable_power(self, dv: ArrayLike | float = 0.0) -> float:
        """Largest total load (W) for which a bus equilibrium exists.

        With conductances g_i = 1/R_i (0 for a disconnected unit), the equilibrium solves
        Vo² Σg_i − Vo Σ g_i (V_ref + δV_i) + P = 0, which has a real root while
        P ≤ P_max = (Σ g_i (V_ref + δV_i))² / (4 Σ g_i); for a common δV this is
        (V_ref + δV)² / (4 R_th).
        """
        g = self._mask[: self.nu] / self._params["R"][: self.nu]
        a = float(np.sum(g * (self.grid.V_ref + self._input(dv))))
        return a * a / (4.0 * float(np.sum(g)))

    def equilibrium(self, load: float, dv: ArrayLike | float = 0.0) -> FloatArray:
        """Steady state for a total load ``load`` (W) and restoration inputs ``dv`` (V).

        Solves the bus equation of :meth:`max_transferable_power` for its upper (stable)
        root Vo = (A + √(A² − 4 G P)) / (2 G); then I_i = (V_ref + δV_i − Vo)/R_i,
        I_SC = 0 and V_Cj = V_ref − Vo.

        Raises
        ------
        VoltageCollapseError
            If ``load`` exceeds the maximum transferable power (no real root).
        """
        if not np.isfinite(load):
            raise ConfigError(f"load must be finite, got {load!r}")
        u = self._input(dv)
        r = self._params["R"][: self.nu]
        g = self._mask[: self.nu] / r
        big_g = float(np.sum(g))
        a = float(np.sum(g * (self.grid.V_ref + u)))
        disc = a * a - 4.0 * big_g * load
        if disc < 0.0:
            raise VoltageCollapseError(
                f"voltage collapse: a load of {load / 1e6:.3f} MW exceeds the maximum "
                f"transferable power {a * a / (4 * big_g) / 1e6:.3f} MW of this grid "
                f"(R_th = {1 / big_g:.4g} Ω); no bus equilibrium exists"
            )
        vo = (a + np.sqrt(disc)) / (2.0 * big_g)
        x = np.zeros(self.nx)
        x[0] = vo
        x[1:1 + self.nu] = (self.grid.V_ref + u - vo) * g
        x[self.vc_slice] = self.grid.V_ref - vo
        return x

    def linearize(self, x: ArrayLike, u: ArrayLike, d: ArrayLike
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Jacobians (A, B, E) of f at (x, u, d): dx̃/dt ≈ A x̃ + B ũ + E d̃."""
        a, b, e = self.jacobians(np.asarray(x, float), np.asarray(u, float),
                                 np.asarray(d, float))
        return np.asarray(a), np.asarray(b), np.asarray(e)

    def eigenvalues(self, x: ArrayLike, u: ArrayLike, d: ArrayLike) -> NDArray[np.complex128]:
        """Eigenvalues of A = ∂f/∂x at (x, u, d), sorted by real part (slowest first)."""
        lam = np.linalg.eigvals(self.linearize(x, u, d)[0])
        return lam[np.argsort(-lam.real)]
