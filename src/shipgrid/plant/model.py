"""The reduced-order MVDC model of docs/model.md §3 (paper eq. 1), written once.

State, for resistive units i (generators, batteries) and supercapacitors j::

    x = [Vo, I_i..., I_j..., V_Cj..., SOC_s...]
    u = [δV_i...]                       (one restoration signal per resistive unit)
    d = [P_CPL, P_PPL]

Dynamics::

    C_eq dVo/dt  = Σ_i I_i + Σ_j I_j − (P_CPL + P_PPL) / Vo
    L_i  dI_i/dt = V_ref − R_i I_i − Vo + δV_i
    L_j  dI_j/dt = V_ref − R_j I_j − V_Cj − Vo
    C_j dV_Cj/dt = I_j
    dSOC_s/dt    = −Vo I_s / E_max,s      (storage units s with an energy capacity only)

The first four lines, docs/model.md §3, are the "electrical" states; the state of charge, only
for units with ``E_max``, does not act back on them (lossless converters, **assumption**).
This right-hand side serves the linearisation and the NMPC prediction model; the plant
integrates :meth:`GridModel.plant_rhs`, which adds the physical limits of the units (power
ratings, ramp rates, state-of-charge derating) and equals it wherever no limit acts.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ConfigError, VoltageCollapseError
from .grid import SOC_TAPER, Grid, Unit, UnitKind

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class GridModel:
    """Symbolic and numeric model of one :class:`~shipgrid.plant.grid.Grid`.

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
    def n_electrical(self) -> int:
        """Number of electrical states 1 + n_r + 2 n_sc (docs/model.md §4)."""
        return 1 + self.n_resistive + 2 * self.n_supercaps

    @cached_property
    def soc_units(self) -> tuple[Unit, ...]:
        """The storage units with an energy capacity, in state order."""
        return tuple(u for u in self.grid.ordered_units if u.has_soc)

    @property
    def nx(self) -> int:
        """State dimension: the electrical states and one SOC per unit with ``E_max``."""
        return self.n_electrical + len(self.soc_units)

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
                + tuple(f"Vc_{u.name}" for u in g.supercaps)
                + tuple(f"SOC_{u.name}" for u in self.soc_units))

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
        return slice(1 + self.n_resistive + self.n_supercaps, self.n_electrical)

    @property
    def soc_slice(self) -> slice:
        """Slice of x that holds the states of charge, in :attr:`soc_units` order."""
        return slice(self.n_electrical, self.nx)

    @cached_property
    def soc_columns(self) -> tuple[int, ...]:
        """Index into ``grid.ordered_units`` (and the current slice) of each SOC unit."""
        names = [u.name for u in self.grid.ordered_units]
        return tuple(names.index(u.name) for u in self.soc_units)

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
        """The same model with unit ``name`` tripped (see ``connected``)."""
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
        """Right-hand side f(x, u, d) of docs/model.md §3 for CasADi (SX/MX/DM) arguments.

        Parameters
        ----------
        x, u, d
            State (nx), inputs δV (nu) and loads [P_CPL, P_PPL] (W).

        Returns
        -------
        The column vector dx/dt, same CasADi type as the arguments.
        """
        parts = [self.rhs_load_current(x, u, (d[0] + d[1]) / x[0])]
        if self.soc_units:
            parts.append(self.soc_rate(x))
        return ca.vertcat(*parts)

    def soc_rate(self, x: Any) -> Any:
        """dSOC_s/dt = −Vo·I_s / E_max,s for every unit with an energy capacity.

        The power Vo·I_s the unit delivers to the bus is drawn from its store through a
        lossless converter (**assumption**: converter and storage losses of a few per cent
        are neglected, which keeps charge and discharge symmetric).
        """
        e_max = np.array([u.E_max for u in self.soc_units])
        cur = ca.vertcat(*[x[1 + c] for c in self.soc_columns])
        return -x[0] * cur / e_max

    def rhs_load_current(self, x: Any, u: Any, i_load: Any) -> Any:
        """The electrical right-hand side with the load drawn as a current i_load (A).

        The first :attr:`n_electrical` rows of :meth:`rhs`, with a load current instead of a
        constant power: C_eq dVo/dt = Σ I − i_load, the unit equations unchanged.

        ``x`` needs only its electrical entries. With i_load = (P_CPL + P_PPL)/Vo this is
        the electrical part of :meth:`rhs`; for a given i_load it is affine in
        (x, u, i_load), which the condensed collocation of the NMPC exploits.
        """
        g = self.grid
        p = self._params
        nr, ns = self.n_resistive, self.n_supercaps
        vo = x[0]
        i_all = x[1:1 + nr + ns]
        i_r = x[1:1 + nr]
        i_s = x[1 + nr:1 + nr + ns]
        vc = x[1 + nr + ns:self.n_electrical]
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

    def plant_rhs(self, x: Any, u: Any, d: Any) -> Any:
        """The plant: :meth:`rhs` with the physical limits of the units enforced.

        Each branch equation (docs/model.md §5.1) is a current loop L dI/dt = R (I_ref − I) that
        tracks the droop's current reference, I_ref = (V_ref + δV − Vo)/R for a resistive
        unit and (V_ref − V_C − Vo)/R for a supercapacitor. A unit's limits act on that loop
        as its converter would:

        1. State-of-charge derating (units with ``E_max``): the discharging part of I_ref is
           scaled by a_dis = clip((SOC − SOC_min)/τ, 0, 1) and the charging part by
           a_chg = clip((SOC_max − SOC)/τ, 0, 1), τ = :data:`~shipgrid.plant.grid.SOC_TAPER`, so
           the current tapers to zero at a bound and SOC stays within its bounds.
        2. Power rating: I_ref is clipped to [I_lo, I_hi], I_hi = P_max/Vo, and
           I_lo = −P_max/Vo for storage, 0 for a generator (its rectifier cannot absorb).
        3. Ramp rate (generators): dI/dt is clipped to ±r/V_ref. A turbine's ramp limit is
           on its mechanical power; at a bus held near V_ref this is the current's rate
           scaled by V_ref (the fast swings of Vo·I with the bus voltage are buffered by
           the generator's rotor, which the reduced model does not carry).

        Where no limit acts this is exactly :meth:`rhs`; the clips make it continuous but
        not smooth, which the BDF integrator of the plant handles.
        """
        base = self.rhs(x, u, d)
        if not self.grid.limited:
            return base
        rows = [base[i] for i in range(self.nx)]
        socs = {u.name: x[self.n_electrical + i] for i, u in enumerate(self.soc_units)}
        for k, unit in enumerate(self.grid.ordered_units):
            if not unit.limited:
                continue
            cur = x[1 + k]
            i_ref = cur + unit.L * rows[1 + k] / unit.R
            if unit.has_soc:
                soc = socs[unit.name]
                a_dis = ca.fmin(ca.fmax((soc - unit.soc_min) / SOC_TAPER, 0.0), 1.0)
                a_chg = ca.fmin(ca.fmax((unit.soc_max - soc) / SOC_TAPER, 0.0), 1.0)
                i_ref = a_dis * ca.fmax(i_ref, 0.0) + a_chg * ca.fmin(i_ref, 0.0)
            if np.isfinite(unit.P_max):
                hi = unit.P_max / x[0]
                lo = 0.0 if unit.kind is UnitKind.GENERATOR else -hi
                i_ref = ca.fmin(ca.fmax(i_ref, lo), hi)
            di = unit.R * (i_ref - cur) / unit.L
            if np.isfinite(unit.ramp_max):
                r = unit.ramp_max / self.grid.V_ref
                di = ca.fmin(ca.fmax(di, -r), r)
            rows[1 + k] = di * self._mask[k]
        return ca.vertcat(*rows)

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
        I_SC = 0, V_Cj = V_ref − Vo, and each state of charge at its unit's ``soc0``.
        Power ratings are not applied (the droop equilibrium of docs/model.md §7).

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
        x[self.soc_slice] = [u.soc0 for u in self.soc_units]
        return x

    def linearize(self, x: ArrayLike, u: ArrayLike, d: ArrayLike
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Jacobians (A, B, E) of f at (x, u, d): dx̃/dt ≈ A x̃ + B ũ + E d̃."""
        a, b, e = self.jacobians(np.asarray(x, float), np.asarray(u, float),
                                 np.asarray(d, float))
        return np.asarray(a), np.asarray(b), np.asarray(e)

    def eigenvalues(self, x: ArrayLike, u: ArrayLike, d: ArrayLike) -> NDArray[np.inexact[Any]]:
        """Eigenvalues of A = ∂f/∂x at (x, u, d), sorted by real part (slowest first).

        Complex, or real where every eigenvalue is (as :func:`numpy.linalg.eigvals`).
        """
        lam = np.linalg.eigvals(self.linearize(x, u, d)[0])
        return lam[np.argsort(-lam.real)]
