"""The reduced-order MVDC model of docs/model.md §3 (paper eq. 1) and §11, written once.

State, for buses b, lines l, resistive units i (generators, batteries) and supercapacitors j::

    x = [V_b..., I_l..., I_i..., I_j..., V_Cj..., SOC_s...]
    u = [δV_i...]                       (one restoration signal per resistive unit)
    d = [P_CPL,b, P_PPL,b for each bus b]

Dynamics, with b(k) the bus of unit k and P_b = P_CPL,b + P_PPL,b::

    C_b  dV_b/dt = Σ_{k at b} I_k + Σ_{l into b} I_l − Σ_{l out of b} I_l − P_b / V_b
    L_l  dI_l/dt = V_from(l) − V_to(l) − R_l I_l
    L_i  dI_i/dt = V_ref − R_i I_i − V_b(i) + δV_i
    L_j  dI_j/dt = V_ref − R_j I_j − V_Cj − V_b(j)
    C_j dV_Cj/dt = I_j
    dSOC_s/dt    = −V_b(s) I_s / E_max,s    (storage units s with an energy capacity only)

A grid without buses is the single bus of docs/model.md §3: one V_b = Vo with C_b = C_eq,
no lines, d = [P_CPL, P_PPL], and these are exactly its equations. The state of charge, only
for units with ``E_max``, does not act back on the electrical states (lossless converters,
**assumption**). An open line (a breaker) carries no current; a bus in an island without a
connected generator or battery is *dead*: its voltage is held at 0, its loads are shed and
the units on it are disconnected (their converters trip on undervoltage, **assumption**).
This right-hand side serves the linearisation and the NMPC prediction model; the plant
integrates :meth:`GridModel.plant_rhs`, which adds the physical limits of the units (power
ratings, ramp rates, state-of-charge derating) and equals it wherever no limit acts.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..arrays import FloatArray
from ..errors import ConfigError, VoltageCollapseError
from .grid import SOC_TAPER, Unit, UnitKind
from .topology import Topology


@dataclass(frozen=True)
class GridModel(Topology):
    """Symbolic and numeric model of one :class:`~shipgrid.plant.grid.Grid`.

    Its parameters, the grid and the state of its units' connections and breakers, are
    those of :class:`~shipgrid.plant.topology.Topology`, which gives its islands and what
    is live; the equations here hold on them.
    """

    # ---- dimensions and names ----------------------------------------------------------
    @property
    def n_electrical(self) -> int:
        """Number of electrical states n_b + n_l + n_r + 2 n_sc (docs/model.md §4, §11)."""
        return self.n_buses + self.n_lines + self.n_resistive + 2 * self.n_supercaps

    @property
    def mass_matrix(self) -> FloatArray | None:
        """E of E dx/dt = f: None, every state is differential (E = I).

        The prediction model reduced by time-scale separation
        (:class:`~shipgrid.plant.reduced.ReducedModel`) has a singular one.
        """
        return None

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

    @property
    def nd(self) -> int:
        """Disturbance dimension: [P_CPL, P_PPL] of every bus."""
        return 2 * self.n_buses

    @cached_property
    def bus_state_names(self) -> tuple[str, ...]:
        """``('Vo',)`` for the single bus, else ``('Vo_<bus>', ...)``."""
        if not self.grid.is_network:
            return ("Vo",)
        return tuple(f"Vo_{b}" for b in self.grid.bus_names)

    @cached_property
    def state_names(self) -> tuple[str, ...]:
        """Names of the state entries, e.g. ``('Vo', 'I_SGa', ..., 'Vc_SCa', ...)``."""
        g = self.grid
        return (self.bus_state_names + tuple(f"I_{ln.name}" for ln in g.lines)
                + tuple(f"I_{u.name}" for u in g.ordered_units)
                + tuple(f"Vc_{u.name}" for u in g.supercaps)
                + tuple(f"SOC_{u.name}" for u in self.soc_units))

    @cached_property
    def input_names(self) -> tuple[str, ...]:
        """Names of the inputs, ``('dV_SGa', ...)``."""
        return tuple(f"dV_{u.name}" for u in self.grid.resistive)

    @property
    def bus_slice(self) -> slice:
        """Slice of x that holds the bus voltages."""
        return slice(0, self.n_buses)

    @property
    def line_slice(self) -> slice:
        """Slice of x that holds the line currents."""
        return slice(self.n_buses, self.n_buses + self.n_lines)

    @property
    def current_slice(self) -> slice:
        """Slice of x that holds the unit currents, in ``grid.ordered_units`` order."""
        o = self.n_buses + self.n_lines
        return slice(o, o + self.n_resistive + self.n_supercaps)

    @property
    def vc_slice(self) -> slice:
        """Slice of x that holds the supercapacitor voltages V_Cj."""
        return slice(self.current_slice.stop, self.n_electrical)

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

    def dead_state(self, x: FloatArray) -> FloatArray:
        """``x`` with what a breaker or a trip sets to zero at its instant, set to zero.

        The voltages of dead buses, the currents of open lines and of units not connected.
        """
        x = np.array(x, dtype=float)
        x[self.bus_slice] *= self.bus_live
        x[self.line_slice] *= self._line_mask
        x[self.current_slice] *= self.unit_live
        return x

    @property
    def psi(self) -> FloatArray:
        """Economic weights ψ_k of the units, in state order."""
        return self._params["psi"]

    @property
    def current_limits(self) -> tuple[FloatArray, FloatArray]:
        """Lower and upper current bounds: generators [0, I_max], storage [−I_max, I_max]."""
        hi = self._params["I_max"]
        lo = np.array([0.0 if u.kind is UnitKind.GENERATOR else -u.I_max
                       for u in self.grid.ordered_units])
        return lo, hi

    # ---- the right-hand side -----------------------------------------------------------
    def bus_voltages(self, x: Any) -> Any:
        """The bus voltages V_b, the first :attr:`n_buses` entries of ``x``."""
        return x[: self.n_buses]

    def unit_voltages(self, x: Any, columns: Any = None) -> Any:
        """The voltage V_b(k) of the bus of each unit (all, or those at ``columns``)."""
        cols = range(len(self.unit_bus)) if columns is None else columns
        if isinstance(x, np.ndarray):
            return x[[self.unit_bus[c] for c in cols]]
        if self.n_buses == 1:
            return ca.repmat(x[0], len(cols), 1) if len(cols) != 1 else x[0]
        return ca.vertcat(*[x[self.unit_bus[c]] for c in cols])

    def bus_power(self, d: Any) -> Any:
        """P_b = P_CPL,b + P_PPL,b of every bus, from d = [P_CPL,b, P_PPL,b, ...]."""
        if self.n_buses == 1:
            return d[0] + d[1]
        if isinstance(d, np.ndarray):
            return d[0::2] + d[1::2]
        return ca.vertcat(*[d[2 * b] + d[2 * b + 1] for b in range(self.n_buses)])

    def load_current(self, x: Any, d: Any) -> Any:
        """P_b / V_b of every bus; 0 on a dead bus (its loads are shed)."""
        if self.bus_live.all():
            return self.bus_power(d) / self.bus_voltages(x)
        live = ca.DM(self.bus_live)
        return live * self.bus_power(d) / (self.bus_voltages(x) + (1 - live))

    def rhs(self, x: Any, u: Any, d: Any) -> Any:
        """Right-hand side f(x, u, d) of docs/model.md §3, §11 for CasADi (SX/MX/DM) arguments.

        Parameters
        ----------
        x, u, d
            State (nx), inputs δV (nu) and loads [P_CPL,b, P_PPL,b, ...] (W).

        Returns
        -------
        The column vector dx/dt, same CasADi type as the arguments.
        """
        parts = [self.rhs_load_current(x, u, self.load_current(x, d))]
        if self.soc_units:
            parts.append(self.soc_rate(x))
        return ca.vertcat(*parts)

    def soc_rate(self, x: Any) -> Any:
        """dSOC_s/dt = −V_b(s)·I_s / E_max,s for every unit with an energy capacity.

        The power V_b·I_s the unit delivers to its bus is drawn from its store through a
        lossless converter (**assumption**: converter and storage losses of a few per cent
        are neglected, which keeps charge and discharge symmetric). ``x`` needs its bus
        voltages and unit currents (the rows of :attr:`current_slice`).
        """
        e_max = np.array([u.E_max for u in self.soc_units])
        o = self.current_slice.start
        cur = ca.vertcat(*[x[o + c] for c in self.soc_columns])
        return -self.unit_voltages(x, self.soc_columns) * cur / e_max

    @cached_property
    def _incidence(self) -> tuple[FloatArray, FloatArray]:
        """(K_u, K_l): bus-by-unit and bus-by-line incidence (+1 into the bus)."""
        k_u = np.zeros((self.n_buses, len(self.unit_bus)))
        for k, b in enumerate(self.unit_bus):
            k_u[b, k] = 1.0
        names = self.grid.bus_names
        k_l = np.zeros((self.n_buses, self.n_lines))
        for i, ln in enumerate(self.grid.lines):
            k_l[names.index(ln.src), i] = -1.0
            k_l[names.index(ln.dst), i] = 1.0
        return k_u, k_l

    def served_loads(self, x: ArrayLike) -> FloatArray:
        """The loads d = [P_CPL,b, 0, …] that a steady state x serves, bus by bus.

        P_b = V_b · (Σ_{k at b} I_k + Σ_l K_l[b, l] I_l), the current that flows into bus b
        (Kirchhoff's current law with dV_b/dt = 0) times its voltage, as constant power; a
        dead bus serves none. On one bus it is Vo · Σ_k I_k, the power the units deliver.
        """
        x = np.asarray(x, float)
        k_u, k_l = self._incidence
        inflow = k_u @ x[self.current_slice] + k_l @ self.line_currents(x)
        d = np.zeros(self.nd)
        d[0::2] = np.asarray(self.bus_voltages(x), float) * inflow * self.bus_live
        return d

    def rhs_load_current(self, x: Any, u: Any, i_load: Any) -> Any:
        """The electrical right-hand side with the loads drawn as currents i_load (A per bus).

        The first :attr:`n_electrical` rows of :meth:`rhs`, with a load current instead of a
        constant power at each bus: C_b dV_b/dt = Σ I − i_load,b, the line and unit equations
        unchanged.

        ``x`` needs only its electrical entries. With i_load = P_b/V_b this is the electrical
        part of :meth:`rhs`; for a given i_load it is affine in (x, u, i_load), which the
        condensed collocation of the NMPC exploits.
        """
        g = self.grid
        nb = self.n_buses
        i_all = x[self.current_slice]
        if nb == 1:
            dv = (ca.sum1(i_all) - i_load) / g.bus_capacitances[0]  # C_eq, or the bus's C
            v_r = v_s = x[0]
        else:
            k_u, k_l = self._incidence
            inflow = ca.mtimes(ca.DM(k_u), i_all) + ca.mtimes(ca.DM(k_l), self.line_currents(x))
            dv = (inflow - i_load) / np.array(g.bus_capacitances) * self.bus_live
            v_r = self.unit_voltages(x, range(self.n_resistive))
            v_s = self.unit_voltages(x, range(self.n_resistive, len(self.unit_bus)))
        return ca.vertcat(dv, *self._line_rates(x), *self._unit_rates(x, u, v_r, v_s))

    def line_currents(self, x: Any) -> Any:
        """The line currents I_l: the entries of :attr:`line_slice` (states of this model)."""
        return x[self.line_slice]

    def _line_rates(self, x: Any) -> list[Any]:
        """dI_l/dt = (V_from − V_to − R_l I_l)/L_l of every closed live line (none: [])."""
        g = self.grid
        if not self.n_lines:
            return []
        v = x[:self.n_buses]
        names = g.bus_names
        r_l = np.array([ln.R for ln in g.lines])
        l_l = np.array([ln.L for ln in g.lines])
        v_from = ca.vertcat(*[v[names.index(ln.src)] for ln in g.lines])
        v_to = ca.vertcat(*[v[names.index(ln.dst)] for ln in g.lines])
        return [(v_from - v_to - r_l * x[self.line_slice]) / l_l * self._line_mask]

    def _unit_rates(self, x: Any, u: Any, v_r: Any, v_s: Any) -> list[Any]:
        """The rows of the unit currents and the supercapacitor voltages (module docstring).

        ``v_r`` and ``v_s`` are the bus voltages at the resistive units and the
        supercapacitors; the currents and V_C are read from :attr:`current_slice` and
        :attr:`vc_slice`.
        """
        g = self.grid
        p = self._params
        nr, ns = self.n_resistive, self.n_supercaps
        o = self.current_slice.start
        i_r = x[o:o + nr]
        i_s = x[o + nr:o + nr + ns]
        vc = x[o + nr + ns:self.n_electrical]
        mask = self.unit_live
        di_r = (g.V_ref - p["R"][:nr] * i_r - v_r + u) / p["L"][:nr]
        if not mask[:nr].all():
            di_r = di_r * mask[:nr]
        parts = [di_r]
        if ns:
            di_s = (g.V_ref - p["R"][nr:] * i_s - vc - v_s) / p["L"][nr:]
            dvc = i_s / p["C"]
            if not mask[nr:].all():
                di_s, dvc = di_s * mask[nr:], dvc * mask[nr:]
            parts += [di_s, dvc]
        return parts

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
        not smooth, which the plant's adaptive integrators handle (a step across a clip's
        kink fails its error test and is retaken smaller).
        """
        base = self.rhs(x, u, d)
        if not self.grid.limited:
            return base
        rows = [base[i] for i in range(self.nx)]
        socs = {u.name: x[self.n_electrical + i] for i, u in enumerate(self.soc_units)}
        o = self.current_slice.start
        for k, unit in enumerate(self.grid.ordered_units):
            if not unit.limited:
                continue
            cur = x[o + k]
            i_ref = cur + unit.L * rows[o + k] / unit.R
            if unit.has_soc:
                soc = socs[unit.name]
                a_dis = ca.fmin(ca.fmax((soc - unit.soc_min) / SOC_TAPER, 0.0), 1.0)
                a_chg = ca.fmin(ca.fmax((unit.soc_max - soc) / SOC_TAPER, 0.0), 1.0)
                i_ref = a_dis * ca.fmax(i_ref, 0.0) + a_chg * ca.fmin(i_ref, 0.0)
            if unit.power_rated:
                v_bus = x[self.unit_bus[k]]
                if not self.bus_live[self.unit_bus[k]]:
                    v_bus = v_bus + self.grid.V_ref  # a dead bus: the unit is off anyway
                hi = unit.P_max / v_bus
                lo = 0.0 if unit.kind is UnitKind.GENERATOR else -hi
                i_ref = ca.fmin(ca.fmax(i_ref, lo), hi)
            di = unit.R * (i_ref - cur) / unit.L
            if unit.ramp_limited:
                r = unit.ramp_max / self.grid.V_ref
                di = ca.fmin(ca.fmax(di, -r), r)
            rows[o + k] = di * self.unit_live[k]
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
        """Unit powers P_k = V_b(k)·I_k (W), in ``grid.ordered_units`` order."""
        return self.unit_voltages(x) * x[self.current_slice]

    def line_losses(self, x: Any) -> Any:
        """Σ_l R_l I_l² (W), the power the lines dissipate."""
        if not self.n_lines:
            return ca.DM(0.0) if isinstance(x, ca.DM) else 0.0
        r_l = np.array([ln.R for ln in self.grid.lines])
        return ca.dot(ca.DM(r_l), x[self.line_slice] ** 2)

    def energy_change(self, x0: FloatArray, x1: FloatArray) -> float:
        """Δ(½ Σ_b C_b V_b² + ½ Σ_l L_l I_l²) (J) from state ``x0`` to ``x1``.

        The energy stored in the buses' capacitance and the lines' inductance.
        """
        if not self.grid.is_network:
            return 0.5 * self.grid.C_eq * (x1[0] ** 2 - x0[0] ** 2)
        return self.stored_energy(x1) - self.stored_energy(x0)

    def stored_energy(self, x: FloatArray) -> float:
        """½ Σ_b C_b V_b² + ½ Σ_l L_l I_l² (J): the energy in the buses and the lines."""
        c = np.array(self.grid.bus_capacitances)
        e = 0.5 * float(np.sum(c * np.asarray(x)[self.bus_slice] ** 2))
        if self.n_lines:
            l_l = np.array([ln.L for ln in self.grid.lines])
            e += 0.5 * float(np.sum(l_l * np.asarray(x)[self.line_slice] ** 2))
        return e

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

    def max_transferable_power(self, dv: ArrayLike | float = 0.0,
                               island: int | None = None) -> float:
        """Largest total load (W) for which a bus equilibrium exists.

        On a network the lines are neglected (an upper bound: the buses merged into one,
        the limit of the whole ship, or with ``island`` of that island's units only, if its
        lines were lossless). With conductances g_i = 1/R_i (0 for a disconnected unit), the
        equilibrium solves Vo² Σg_i − Vo Σ g_i (V_ref + δV_i) + P = 0, which has a real root
        while P ≤ P_max = (Σ g_i (V_ref + δV_i))² / (4 Σ g_i); for a common δV this is
        (V_ref + δV)² / (4 R_th).
        """
        g = self.unit_live[: self.nu] / self._params["R"][: self.nu]
        if island is not None:
            g = g * np.isin(self.unit_bus[: self.nu], self.islands[island])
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
        if self.grid.is_network:
            raise ConfigError("equilibrium(load) is the single bus's; a network's operating "
                              "point needs the load of every bus: operating_point(d)")
        if not np.isfinite(load):
            raise ConfigError(f"load must be finite, got {load!r}")
        u = self._input(dv)
        r = self._params["R"][: self.nu]
        g = self.unit_live[: self.nu] / r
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

    @cached_property
    def active_states(self) -> NDArray[np.intp]:
        """Indices of the electrical states that move.

        Live buses, closed live lines, the branches of connected live units (the others are
        held at zero).
        """
        keep = np.concatenate([self.bus_live, self._line_mask, self.unit_live,
                               self.unit_live[self.n_resistive:]])
        return np.flatnonzero(keep > 0)

    @cached_property
    def _flow_solver(self) -> ca.Function:
        """Newton's method on f(x, u, d) = 0 over the :attr:`_active` electrical states."""
        act = self.active_states.tolist()
        z = ca.SX.sym("z", len(act))
        u = ca.SX.sym("u", self.nu)
        d = ca.SX.sym("d", self.nd)
        x = ca.SX.zeros(self.n_electrical)
        for i, k in enumerate(act):
            x[k] = z[i]
        full = ca.vertcat(x, ca.DM([s.soc0 for s in self.soc_units]))
        g = self.grid
        # each row times its capacitance or inductance, so that it reads in A or V
        scale = np.concatenate([g.bus_capacitances, [ln.L for ln in g.lines],
                                self._params["L"], self._params["C"]])[act]
        res = self.rhs(full, u, d)[act] * scale
        return ca.rootfinder("flow", "newton", ca.Function("g", [z, ca.vertcat(u, d)], [res]),
                             {"abstol": 1e-7, "max_iter": 100, "error_on_fail": False})

    def operating_point(self, d: ArrayLike, dv: ArrayLike | float = 0.0) -> FloatArray:
        """Steady state f(x, u, d) = 0 for the bus loads ``d`` (W) and inputs ``dv`` (V).

        On a single bus the closed form of :meth:`equilibrium`; on a network the DC power
        flow with constant-power loads, by Newton's method from a flat start (live buses at
        V_ref, no current), dead buses and open lines held at zero.

        Raises
        ------
        VoltageCollapseError
            If Newton's method finds no operating point with every live bus voltage positive
            (the loads beyond what the network can transfer).
        """
        d = np.asarray(d, dtype=float).reshape(-1)
        if d.shape != (self.nd,) or not np.all(np.isfinite(d)):
            raise ConfigError(f"bus loads must be {self.nd} finite numbers, got {d}")
        u = self._input(dv)
        if not self.grid.is_network:
            return self.equilibrium(float(d.sum()), u)
        x = np.zeros(self.n_electrical)
        x[self.bus_slice] = self.grid.V_ref * self.bus_live
        x[self.vc_slice] = 0.0
        act = self.active_states
        out = np.asarray(self._flow_solver(x[act], np.concatenate([u, d]))).reshape(-1)
        x[act] = out
        v = x[self.bus_slice][self.bus_live > 0]
        if (not self._flow_solver.stats()["success"] or not np.all(np.isfinite(out))
                or np.any(v <= 0.1 * self.grid.V_ref)):
            raise VoltageCollapseError(
                f"power flow: no operating point at bus loads "
                f"{[round(float(p) / 1e6, 3) for p in np.asarray(self.bus_power(d)).ravel()]}"
                f" MW: voltage collapse")
        return np.concatenate([x, [s.soc0 for s in self.soc_units]])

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
