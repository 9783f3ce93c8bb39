"""The ship's dispatch in steady state, and the line flows it implies.

What the zones of :class:`~shipgrid.controllers.zones.ZonalNMPC` are told to expect on the
lines between them. In steady state at V_ref the economic term Σ ψ_k I_k² of CS-II is least,
for a given load, at the dispatch (per island, the connected generators and batteries k)::

    min Σ_k I_k² / w_k   s.t.   Σ_k I_k = Σ_b P_b / V_ref,   lo_k ≤ I_k ≤ hi_k

with w_k = 1 / ψ_k, and the bounds the units' ratings and what their set-points reach: a
unit's current in steady state at V_ref is δV_k / R_k, so |δV_k| ≤ δV_max bounds it to
|I_k| ≤ δV_max / R_k (a slow-droop generator's set-point saturates before its rating). The
solution is I_k = clip(μ w_k, lo_k, hi_k), μ the one multiplier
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
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..arrays import FloatArray
from ..plant.model import GridModel

if TYPE_CHECKING:
    import scipy.sparse.linalg as spla

R_FLOOR = 1e-9
"""The resistance (Ω) a line of R = 0 (a bus tie) is given in the Laplacian."""


class _Units(NamedTuple):
    """The dispatched units (the connected generators and batteries on live buses)."""

    cols: np.ndarray
    """Their columns among the resistive units."""
    weight: FloatArray
    """1/ψ (the economic optimum) or 1/R (droop's split)."""
    lo: FloatArray
    """Their lower bounds: the rating's and −δV_max/R's larger."""
    hi: FloatArray
    """Their upper bounds: the rating's and δV_max/R's smaller."""
    g: FloatArray
    """1/R."""
    rated_lo: FloatArray
    """The ratings' lower bounds."""
    rated_hi: FloatArray
    """The ratings' upper bounds."""
    island: np.ndarray
    """Their island."""


@dataclass(frozen=True)
class Dispatch:
    """The steady-state dispatch of ``model`` and its line flows (see the module).

    Parameters
    ----------
    model
        The ship.
    economic
        Weights 1/ψ (the economic term's optimum); False: 1/R (droop's split).
    dv_max
        The bound |δV| ≤ δV_max of the units' set-points (V): in steady state at V_ref a
        unit's current is δV/R, so it bounds the dispatch's currents to |I_k| ≤ δV_max/R_k
        besides the units' ratings (a slow-droop generator's set-point saturates before
        its rating).
    """

    model: GridModel
    economic: bool = True
    dv_max: float = float("inf")

    @cached_property
    def _units(self) -> _Units:
        """The dispatchable units: columns, weights, bounds, conductances and island."""
        m = self.model
        n_r = m.n_resistive
        cols = np.flatnonzero(m.unit_live[:n_r] > 0)
        psi = np.asarray(m.psi[:n_r], float)[cols]
        g = 1.0 / np.array([u.R for u in m.grid.resistive])[cols]
        lo, hi = (np.asarray(b[:n_r], float)[cols] for b in m.current_limits)
        reach = self.dv_max * g  # |I| = |δV|/R in steady state at V_ref
        island = np.array([m.bus_island[m.unit_bus[c]] for c in cols], dtype=np.int64)
        return _Units(cols=cols, weight=1.0 / psi if self.economic and np.all(psi > 0) else g,
                      lo=np.maximum(lo, -reach), hi=np.minimum(hi, reach), g=g, rated_lo=lo,
                      rated_hi=hi, island=island)

    @cached_property
    def _islands(self) -> tuple[tuple[list[int], np.ndarray], ...]:
        """Each island's buses and the mask of its dispatched units (in :attr:`_units`)."""
        m, island = self.model, self._units.island
        return tuple(([b for b in range(m.n_buses) if m.bus_island[b] == k], island == k)
                     for k in np.unique(island))

    def _demand(self, loads: FloatArray) -> FloatArray:
        """P_b / V_ref of every bus (A; 0 on a dead bus), for every row of ``loads``."""
        m = self.model
        return m.bus_power(loads.T).T / m.grid.V_ref * m.bus_live

    def currents(self, loads: FloatArray) -> FloatArray:
        """I_k of the dispatch for every row of ``loads`` (d = [P_CPL,b, P_PPL,b, …], W).

        Returns shape ``(rows, n_r)``, zero for a unit that is not dispatched. A load beyond
        what the set-points reach at V_ref sags the island, and every unit gives the rest in
        proportion to 1/R (droop's split of the sag) up to its rating; beyond the ratings
        every unit is at its rating.
        """
        return self._currents(self._demand(np.atleast_2d(loads)))

    def _currents(self, demand: FloatArray) -> FloatArray:
        u = self._units
        out = np.zeros((demand.shape[0], self.model.n_resistive))
        for buses, here in self._islands:
            need = demand[:, buses].sum(1)
            lo, hi, g = u.lo[here], u.hi[here], u.g[here]
            fill = _water_fill(need, u.weight[here], lo, hi)
            beyond = (need > hi.sum()) | (need < lo.sum())  # the set-points saturated
            if beyond.any():
                rest = need[beyond] - fill[beyond].sum(1)
                fill[beyond] += _water_fill(rest, g, u.rated_lo[here] - lo,
                                            u.rated_hi[here] - hi)
            out[:, u.cols[here]] = fill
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

    def factorise(self) -> None:
        """Factorise the grounded Laplacian now (SciPy imported), not at the first call."""
        self._network  # noqa: B018

    @cached_property
    def _last(self) -> list[tuple[FloatArray, FloatArray]]:
        """The loads of the last :meth:`flows` call and its answer (one entry, or none)."""
        return []

    def flows(self, loads: FloatArray) -> FloatArray:
        """The current I_ℓ of every line (A, from its ``from`` bus) at the dispatch.

        For every row of ``loads``; shape ``(rows, n_lines)``, zero on an open line. Loads
        equal to the last call's (a forecast of piecewise-constant loads, from one sample to
        the next) are answered from it.
        """
        loads = np.atleast_2d(np.asarray(loads, float))
        last = self._last
        if last and np.array_equal(last[0][0], loads):
            return last[0][1].copy()
        out = self._flows(loads)
        last[:] = [(loads.copy(), out.copy())]
        return out

    def _flows(self, loads: FloatArray) -> FloatArray:
        m = self.model
        demand = self._demand(loads)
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
