"""The prediction model reduced by time-scale separation: the network's fast modes quasi-static.

On a zonal network the buses' capacitances and the lines' inductances ring at 100 Hz–1 kHz
(|λ| up to ≈ 6000 s⁻¹), far faster than a sample of t_s = 50 ms; what the controller moves
is slower: the unit currents (branch L/R of 1.8–20 ms), the common voltage of each island,
the supercapacitors' V_C and the states of charge. The reduced model keeps those and makes
the network algebraic (a singular perturbation: the line inductances and the voltage
differences between the buses of an island equilibrate within a sample):

- every closed line carries its Ohm's-law current, I_l = (V_from(l) − V_to(l)) / R_l, and is
  no longer a state;
- the buses of a live island S share one derivative, that of its capacitance-weighted mean
  voltage V̄_S = Σ_{b∈S} C_b V_b / C_S (C_S = Σ_{b∈S} C_b): the capacitive current of bus b is
  C_b dV̄_S/dt, so Kirchhoff's current law at each bus reads

      C_b dV̄_S/dt = Σ_{k at b} I_k + Σ_{l into b} I_l − Σ_{l out of b} I_l − P_b / V_b.

  Summed over S the line currents cancel, C_S dV̄_S/dt = Σ_k I_k − Σ_b P_b/V_b (the island's
  charge balance, as in the full model), and the other |S| − 1 equations are the DC power
  flow of the island, which with V̄_S fixes every V_b (an index-1 DAE);
- the units' branch equations, V_C and SOC are those of :class:`~shipgrid.plant.model.GridModel`.

State x = [V_b..., I_k..., V_Cj..., SOC_s...]: the full state without the line currents. The
bus voltages stay in it because the controller's cost and rows read them at the samples, but
only their capacitance-weighted mean per island is a differential state: written as
E dx/dt = f(x, u, d) with the mass matrix E (:attr:`ReducedModel.mass_matrix`), the bus rows
of E are C_b'/C_S on the buses b' of the island (rank one per island), the other rows are
the identity (a dead bus is held: dV_b/dt = 0). Radau IIA collocation on this DAE (stiffly
accurate) ends every interval on the algebraic equations, and a measured full state enters
only through V̄_S, the unit currents, V_C and SOC.

At the samples the reduced model misses the ringing of the network after a load step (a few
volts for a few milliseconds on the full plant); its steady state is the full model's (the
power flow of :meth:`GridModel.operating_point`), and its finite eigenvalues are the slow
ones of the full model (tests/test_reduced.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..arrays import FloatArray
from .model import GridModel


@dataclass(frozen=True)
class ReducedModel(GridModel):
    """The time-scale-separated model of one grid (module docstring), for prediction.

    The same parameters as :class:`~shipgrid.plant.model.GridModel`, whose dimensions, slices
    and right-hand side it keeps with the line currents taken out of the state. It is a
    prediction model: the plant (:meth:`plant_rhs`, the energy bookkeeping) is the full
    model's, :attr:`full`.
    """

    @classmethod
    def of(cls, model: GridModel) -> ReducedModel:
        """The reduced model of ``model``'s grid, connections and breakers."""
        return cls(model.grid, model.connected, model.closed)

    @cached_property
    def full(self) -> GridModel:
        """The full model of the same grid, connections and breakers."""
        return GridModel(self.grid, self.connected, self.closed)

    # ---- the state without the line currents --------------------------------------------
    @property
    def n_electrical(self) -> int:
        """Number of electrical states n_b + n_r + 2 n_sc: no line currents."""
        return self.n_buses + self.n_resistive + 2 * self.n_supercaps

    @property
    def line_slice(self) -> slice:
        """The (empty) slice of x of the line currents: they are algebraic here."""
        return slice(self.n_buses, self.n_buses)

    @property
    def current_slice(self) -> slice:
        """Slice of x that holds the unit currents, right after the bus voltages."""
        return slice(self.n_buses, self.n_buses + self.n_resistive + self.n_supercaps)

    @cached_property
    def state_names(self) -> tuple[str, ...]:
        """The full model's state names without the line currents."""
        lines = {f"I_{ln.name}" for ln in self.grid.lines}
        return tuple(n for n in self.full.state_names if n not in lines)

    @cached_property
    def _kept(self) -> NDArray[np.intp]:
        """Indices into the full state of the reduced state's entries."""
        full = self.full
        return np.r_[np.arange(full.n_buses), np.arange(full.current_slice.start, full.nx)]

    def reduce(self, x: ArrayLike) -> FloatArray:
        """The reduced state of a full state ``x`` (its line currents dropped)."""
        return np.asarray(x, float)[self._kept]

    def expand(self, x: ArrayLike) -> FloatArray:
        """The full state of a reduced state ``x``, its line currents by Ohm's law."""
        x = np.asarray(x, float)
        out = np.zeros(self.full.nx)
        out[self._kept] = x
        out[self.full.line_slice] = self.line_currents(x)
        return out

    # ---- the algebraic network -------------------------------------------------------------
    def line_currents(self, x: Any) -> Any:
        """I_l = (V_from(l) − V_to(l)) / R_l on every closed live line, 0 on an open one."""
        names = self.grid.bus_names
        src = [names.index(ln.src) for ln in self.grid.lines]
        dst = [names.index(ln.dst) for ln in self.grid.lines]
        g_l = self._line_mask / np.array([ln.R for ln in self.grid.lines])
        if isinstance(x, np.ndarray):
            return (x[src] - x[dst]) * g_l
        if not self.n_lines:
            return ca.DM.zeros(0, 1)
        v_from = ca.vertcat(*[x[i] for i in src])
        v_to = ca.vertcat(*[x[i] for i in dst])
        return (v_from - v_to) * g_l

    def _line_rates(self, x: Any) -> list[Any]:
        """No line rows: the line currents are algebraic."""
        return []

    @cached_property
    def mass_matrix(self) -> FloatArray:
        """E of E dx/dt = f(x, u, d): on the buses of a live island S, E[b, b'] = C_b'/C_S.

        Every other row is the identity's (the unit currents, V_C, SOC, and a dead bus,
        held at zero by f = 0).
        """
        e = np.eye(self.nx)
        c = np.array(self.grid.bus_capacitances, float)
        for island, live in zip(self.islands, self.live_islands, strict=True):
            if live:
                idx = list(island)
                e[np.ix_(idx, idx)] = np.tile(c[idx] / c[idx].sum(), (len(idx), 1))
        return e

    # ---- steady state and modes -------------------------------------------------------------
    def operating_point(self, d: ArrayLike, dv: ArrayLike | float = 0.0) -> FloatArray:
        """The full model's power flow (:meth:`GridModel.operating_point`), reduced.

        Its steady state f(x, u, d) = 0 is the same: Kirchhoff's current law at every bus
        with Ohm's-law lines, and the units' branch equations at rest.
        """
        return self.reduce(self.full.operating_point(d, dv))

    def dead_state(self, x: FloatArray) -> FloatArray:
        """``x`` with the dead buses' voltages and the disconnected units' currents zeroed."""
        return self.reduce(self.full.dead_state(self.expand(x)))

    def eigenvalues(self, x: ArrayLike, u: ArrayLike, d: ArrayLike) -> NDArray[np.inexact[Any]]:
        """The finite generalised eigenvalues λ of A v = λ E v at (x, u, d), slowest first.

        A = ∂f/∂x, E :attr:`mass_matrix`; the algebraic directions (infinite eigenvalues)
        are left out, as are the held states of dead buses and disconnected units.
        """
        import scipy.linalg  # here: importing the package loads no SciPy

        a = self.linearize(x, u, d)[0]
        lam = scipy.linalg.eig(a, self.mass_matrix, right=False)
        lam = lam[np.isfinite(lam) & (np.abs(lam) > 0)]
        return lam[np.argsort(-lam.real)]
