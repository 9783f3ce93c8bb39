"""The ship's dispatch in steady state, and the line flows it implies.

What the zones of :class:`~shipgrid.controllers.zones.ZonalNMPC` are told to expect on the
lines between them. In steady state at V_ref the economic term Σ ψ_k I_k² of CS-II is least,
for a given load, at the dispatch (per island, the connected generators and batteries k)::

    min Σ_k I_k² / w_k   s.t.   Σ_k I_k = Σ_b P_b / V_ref,   lo_k ≤ I_k ≤ hi_k

with w_k = 1 / ψ_k, whose solution is I_k = clip(μ w_k, lo_k, hi_k), μ the one multiplier
that meets the load (water-filling, found by bisection on the monotone sum). Without the
economic term (CS-I), or where a unit has ψ = 0, w_k = 1 / R_k: the split of droop, which
CS-I's one δV for every unit keeps. Supercapacitors carry no steady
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

    def currents(self, loads: FloatArray) -> FloatArray:
        """I_k of the dispatch for every row of ``loads`` (d = [P_CPL,b, P_PPL,b, …], W).

        Returns shape ``(rows, n_r)``, zero for a unit that is not dispatched. A load beyond
        the island's ratings puts every unit at its upper bound.
        """
        m = self.model
        loads = np.atleast_2d(loads)
        cols, weight, lo, hi, island = self._units
        demand = m.bus_power(loads.T).T / m.grid.V_ref * m.bus_live  # (rows, buses), A
        out = np.zeros((loads.shape[0], m.n_resistive))
        for k in np.unique(island):
            here = island == k
            need = demand[:, [b for b in range(m.n_buses) if m.bus_island[b] == k]].sum(1)
            out[:, cols[here]] = _water_fill(need, weight[here], lo[here], hi[here])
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
        loads = np.atleast_2d(loads)
        inject = -m.bus_power(loads.T).T / m.grid.V_ref * m.bus_live
        np.add.at(inject.T, list(m.unit_bus[: m.n_resistive]), self.currents(loads).T)
        lu, free, g, src, dst = self._network
        theta = np.zeros_like(inject)
        if lu is not None:
            theta[:, free] = lu.solve(np.ascontiguousarray(inject[:, free].T)).T
        out = np.zeros((loads.shape[0], m.n_lines))
        out[:, np.flatnonzero(m.line_closed)] = (theta[:, src] - theta[:, dst]) * g
        return out


def _water_fill(need: FloatArray, weight: FloatArray, lo: FloatArray, hi: FloatArray
                ) -> FloatArray:
    """I = clip(μ·weight, lo, hi) with Σ I = need, μ by bisection, for every entry of ``need``.

    Returns shape ``(len(need), len(weight))``; a need beyond Σ hi (or below Σ lo) gives
    every unit its bound.
    """
    rows = need.shape[0]
    scale = float(np.max(np.abs(np.r_[lo, hi][np.isfinite(np.r_[lo, hi])]), initial=1.0))
    a = np.full(rows, -1.0)
    b = np.full(rows, 1.0)
    span = (np.max(np.abs(need), initial=0.0) + scale) / np.min(weight)
    a *= span
    b *= span
    for _ in range(60):  # the sum is monotone in μ: 60 halvings reach double precision
        mu = 0.5 * (a + b)
        total = np.clip(mu[:, None] * weight, lo, hi).sum(1)
        low = total < need
        a = np.where(low, mu, a)
        b = np.where(low, b, mu)
    return np.clip(0.5 * (a + b)[:, None] * weight, lo, hi)
