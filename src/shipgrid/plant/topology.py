"""Which units are connected and which lines closed: the islands of a grid and what is live.

A :class:`Topology` is a grid with the state of its breakers and of its units' connections.
The buses joined by closed lines form an island; an island without a connected generator or
battery is *dead* (docs/model.md §11): its buses' voltages are held at 0, its loads are
shed and the units on it are disconnected. :class:`~shipgrid.plant.model.GridModel` holds
the equations on such a topology.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import Self

import numpy as np

from ..arrays import FloatArray
from ..errors import ConfigError
from .grid import Grid


@dataclass(frozen=True)
class Topology:
    """A :class:`~shipgrid.plant.grid.Grid` with its breakers and its units' connections.

    Parameters
    ----------
    grid
        The grid: its units, buses and lines.
    connected
        Per unit (``grid.ordered_units`` order), whether it is connected; empty means all.
        A disconnected unit's branch is open: its current stays at zero (dI/dt = 0, and for a
        supercapacitor dV_C/dt = 0), whatever its δV.
    closed
        Per line (``grid.lines`` order), whether its breaker is closed; empty means as the
        grid's lines say. An open line's current stays at zero.
    """

    grid: Grid
    connected: tuple[bool, ...] = ()
    closed: tuple[bool, ...] = ()

    # ---- the grid's counts -------------------------------------------------------------
    @property
    def n_buses(self) -> int:
        """Number of buses (1 for a grid without buses)."""
        return len(self.grid.bus_names)

    @property
    def n_lines(self) -> int:
        """Number of lines."""
        return len(self.grid.lines)

    @property
    def n_resistive(self) -> int:
        """Number of resistive-droop units (= number of δV inputs)."""
        return len(self.grid.resistive)

    @property
    def n_supercaps(self) -> int:
        """Number of supercapacitors."""
        return len(self.grid.supercaps)

    @cached_property
    def unit_bus(self) -> tuple[int, ...]:
        """The bus index of every unit, in ``grid.ordered_units`` order."""
        return tuple(self.grid.bus_index(u.bus, f"bus of unit {u.name}")
                     for u in self.grid.ordered_units)

    # ---- islands and what is live -------------------------------------------------------
    @cached_property
    def line_closed(self) -> tuple[bool, ...]:
        """Whether each line is closed."""
        if not self.closed:
            return tuple(ln.closed for ln in self.grid.lines)
        if len(self.closed) != self.n_lines:
            raise ConfigError(f"closed must have one entry per line ({self.n_lines}), "
                              f"got {len(self.closed)}")
        return tuple(bool(c) for c in self.closed)

    @cached_property
    def islands(self) -> tuple[tuple[int, ...], ...]:
        """The buses joined by closed lines, each island's bus indices in order.

        Islands are ordered by their first bus.
        """
        parent = list(range(self.n_buses))

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        names = self.grid.bus_names
        for ln, on in zip(self.grid.lines, self.line_closed, strict=True):
            if on:
                a, b = root(names.index(ln.src)), root(names.index(ln.dst))
                parent[max(a, b)] = min(a, b)
        groups: dict[int, list[int]] = {}
        for i in range(self.n_buses):
            groups.setdefault(root(i), []).append(i)
        return tuple(tuple(v) for v in groups.values())

    @cached_property
    def bus_island(self) -> tuple[int, ...]:
        """The island index of every bus."""
        out = [0] * self.n_buses
        for k, isl in enumerate(self.islands):
            for b in isl:
                out[b] = k
        return tuple(out)

    @cached_property
    def unit_connected(self) -> FloatArray:
        """1 for each connected unit (``grid.ordered_units`` order), 0 for a tripped one."""
        n = len(self.grid.units)
        if not self.connected:
            return np.ones(n)
        if len(self.connected) != n:
            raise ConfigError(f"connected must have one entry per unit ({n}), "
                              f"got {len(self.connected)}")
        return np.array(self.connected, dtype=float)

    @cached_property
    def live_islands(self) -> tuple[bool, ...]:
        """Whether each island has a connected generator or battery (a source)."""
        conn = self.unit_connected
        live = [False] * len(self.islands)
        for k in range(self.n_resistive):
            if conn[k]:
                live[self.bus_island[self.unit_bus[k]]] = True
        return tuple(live)

    @cached_property
    def bus_live(self) -> FloatArray:
        """1 for a bus in an island with a source, 0 for a dead bus."""
        return np.array([float(self.live_islands[i]) for i in self.bus_island])

    @cached_property
    def unit_live(self) -> FloatArray:
        """1 for a unit connected and on a live bus, else 0 (``grid.ordered_units`` order)."""
        return self.unit_connected * self.bus_live[list(self.unit_bus)]

    @cached_property
    def _line_mask(self) -> FloatArray:
        live = self.bus_live
        names = self.grid.bus_names
        return np.array([float(on) * live[names.index(ln.src)]
                         for ln, on in zip(self.grid.lines, self.line_closed, strict=True)])

    @cached_property
    def activity(self) -> FloatArray:
        """What moves, as 1 or 0: [each bus live, each line, each unit (``ordered_units``)].

        A bus is live on an island with a source; a line moves when it is closed on a live
        island, a unit when it is connected on a live bus. The rows of the other states are
        zero (:class:`~shipgrid.plant.model.GridModel`), their values held (at zero, after
        ``dead_state``).
        """
        return np.concatenate([self.bus_live, self._line_mask, self.unit_live])

    def disconnected(self, name: str) -> Self:
        """The same model with unit ``name`` tripped (see ``connected``)."""
        names = [u.name for u in self.grid.ordered_units]
        if name not in names:
            raise ConfigError(f"no unit named {name!r}; the grid has {names}")
        mask = [bool(v) for v in self.unit_connected]
        mask[names.index(name)] = False
        return replace(self, connected=tuple(mask))

    def switched(self, line: str, closed: bool) -> Self:
        """The same model with the breaker of ``line`` opened or closed."""
        names = [ln.name for ln in self.grid.lines]
        if line not in names:
            raise ConfigError(f"no line named {line!r}; the grid has {names}")
        state = list(self.line_closed)
        state[names.index(line)] = bool(closed)
        return replace(self, closed=tuple(state))

    def with_grid(self, grid: Grid) -> Self:
        """The same connection state on a re-tuned grid (same units, new parameters)."""
        return replace(self, grid=grid)
