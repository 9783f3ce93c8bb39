"""The ship's dispatch in steady state, and the line flows it implies.

What the zones of :class:`~shipgrid.controllers.zones.ZonalNMPC` are told to expect on the
lines between them. In steady state at V_ref the economic term Σ ψ_k I_k² of CS-II is least,
for a given load, at the dispatch (per island, the connected generators and batteries k)::

    min Σ_k I_k² / w_k   s.t.   Σ_k I_k = Σ_b P_b / V_ref,   lo_k ≤ I_k ≤ hi_k

with w_k = 1 / ψ_k, whose solution is I_k = clip(μ w_k, lo_k, hi_k), μ the one multiplier
that meets the load (water-filling: the sum is piecewise linear in μ, solved exactly
between its knots). Without the economic term (CS-I), or where a unit has ψ = 0,
w_k = 1 / R_k: the split of droop, which CS-I's one δV for every unit keeps.
Supercapacitors carry no steady
current. The dispatch injects J_b = Σ_{k at b} I_k − P_b / V_ref at every bus, and the line
flows that carry it are those of the DC network of the lines' resistances (the cables' L
plays no part in steady state)::

    G θ = J,   I_ℓ = (θ_from(ℓ) − θ_to(ℓ)) / R_ℓ

G the conductance Laplacian of the closed lines, one bus of each island grounded: a sparse
solve whose cost grows linearly with a ship of chained zones. Line losses (≈ 0.1 % of the
load on the built-in ships) are left out: the zones measure the state at every sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from ..arrays import FloatArray
from ..plant.model import GridModel

if TYPE_CHECKING:
    import scipy.sparse.linalg as spla

R_FLOOR = 1e-9
"""The resistance (Ω) a line of R = 0 (a bus tie) is given in the Laplacian."""


@dataclass(frozen=True)
class Dispatch:
    """The steady-state dispatch of ``model`` and its line flows (see the module).

    Parameters
    ----------
    model
        The ship.
    economic
        Weights 1/ψ (the economic term's optimum); False: 1/R (droop's split).
    """

    model: GridModel
    economic: bool = True

    @cached_property
    def _units(self) -> tuple[np.ndarray, FloatArray, FloatArray, FloatArray, np.ndarray]:
        """The dispatchable units: columns, weights 1/ψ, bounds, and their island."""
        m = self.model
        n_r = m.n_resistive
        mask = m.unit_connected[:n_r] * m.bus_live[list(m.unit_bus[:n_r])]
        cols = np.flatnonzero(mask > 0)
        psi = np.asarray(m.psi[:n_r], float)[cols]
        r = np.array([u.R for u in m.grid.resistive])[cols]
        weight = 1.0 / psi if self.economic and np.all(psi > 0) else 1.0 / r
        lo, hi = (np.asarray(b[:n_r], float)[cols] for b in m.current_limits)
        island = np.array([m.bus_island[m.unit_bus[c]] for c in cols], dtype=np.int64)
        return cols, weight, lo, hi, island

    @cached_property
    def _islands(self) -> tuple[tuple[list[int], np.ndarray], ...]:
        """Each island's buses and the mask of its dispatched units (in :attr:`_units`)."""
        m, island = self.model, self._units[4]
        return tuple(([b for b in range(m.n_buses) if m.bus_island[b] == k], island == k)
                     for k in np.unique(island))

    def _demand(self, loads: FloatArray) -> FloatArray:
        """P_b / V_ref of every bus (A; 0 on a dead bus), for every row of ``loads``."""
        m = self.model
        return m.bus_power(loads.T).T / m.grid.V_ref * m.bus_live

    def currents(self, loads: FloatArray) -> FloatArray:
        """I_k of the dispatch for every row of ``loads`` (d = [P_CPL,b, P_PPL,b, …], W).

        Returns shape ``(rows, n_r)``, zero for a unit that is not dispatched. A load beyond
        the island's ratings puts every unit at its upper bound.
        """
        return self._currents(self._demand(np.atleast_2d(loads)))

    def _currents(self, demand: FloatArray) -> FloatArray:
        cols, weight, lo, hi, _ = self._units
        out = np.zeros((demand.shape[0], self.model.n_resistive))
        for buses, here in self._islands:
            out[:, cols[here]] = _water_fill(demand[:, buses].sum(1), weight[here], lo[here],
                                             hi[here])
        return out

    @cached_property
    def _network(self) -> tuple[spla.SuperLU | None, np.ndarray, FloatArray, np.ndarray,
                                np.ndarray]:
        """The grounded Laplacian factorised, the free buses, and each closed line's ends."""
        import scipy.sparse as sp  # here: importing shipgrid loads no SciPy
        import scipy.sparse.linalg as spla

        m = self.model
        names = m.grid.bus_names
        closed = np.flatnonzero(m.line_closed)
        src = np.array([names.index(m.grid.lines[i].src) for i in closed], dtype=np.int64)
        dst = np.array([names.index(m.grid.lines[i].dst) for i in closed], dtype=np.int64)
        g = 1.0 / np.maximum([m.grid.lines[i].R for i in closed], R_FLOOR)
        n = m.n_buses
        ends = np.arange(len(closed))
        inc = sp.csr_matrix((np.r_[np.ones(len(closed)), -np.ones(len(closed))],
                             (np.r_[src, dst], np.r_[ends, ends])), shape=(n, len(closed)))
        lap = (inc @ sp.diags(g) @ inc.T).tocsc()
        grounded = {isl[0] for isl in m.islands}
        free = np.array([b for b in range(n) if b not in grounded], dtype=np.int64)
        lu = spla.splu(lap[free][:, free].tocsc()) if free.size else None
        return lu, free, g, src, dst

    def flows(self, loads: FloatArray) -> FloatArray:
        """The current I_ℓ of every line (A, from its ``from`` bus) at the dispatch.

        For every row of ``loads``; shape ``(rows, n_lines)``, zero on an open line.
        """
        m = self.model
        demand = self._demand(np.atleast_2d(loads))
        inject = -demand
        np.add.at(inject.T, list(m.unit_bus[: m.n_resistive]), self._currents(demand).T)
        lu, free, g, src, dst = self._network
        theta = np.zeros_like(inject)
        if lu is not None:
            theta[:, free] = lu.solve(np.ascontiguousarray(inject[:, free].T)).T
        out = np.zeros((demand.shape[0], m.n_lines))
        out[:, np.flatnonzero(m.line_closed)] = (theta[:, src] - theta[:, dst]) * g
        return out


def _water_fill(need: FloatArray, weight: FloatArray, lo: FloatArray, hi: FloatArray
                ) -> FloatArray:
    """I = clip(μ·weight, lo, hi) with Σ I = need, for every entry of ``need``.

    Σ I(μ) is piecewise linear and nondecreasing in μ, its knots where a unit reaches a
    bound (μ = lo/w, hi/w): evaluated at the knots once, μ is interpolated exactly for
    every row. Beyond the last knot the units without that bound carry the rest; a need
    beyond what the bounds allow gives every unit its bound. Returns shape
    ``(len(need), len(weight))``.
    """
    ends = np.r_[lo / weight, hi / weight]
    knots = np.unique(ends[np.isfinite(ends)])
    if knots.size == 0:
        knots = np.zeros(1)
    total = np.clip(knots[:, None] * weight, lo, hi).sum(1)
    below = weight[np.isinf(lo)].sum()  # the slope of Σ I beyond the first and last knots
    above = weight[np.isinf(hi)].sum()
    mu = np.interp(need, total, knots)
    if below > 0:
        mu = np.where(need < total[0], knots[0] + (need - total[0]) / max(below, 1e-300), mu)
    if above > 0:
        mu = np.where(need > total[-1], knots[-1] + (need - total[-1]) / max(above, 1e-300),
                      mu)
    return np.clip(mu[:, None] * weight, lo, hi)
