"""The NMPC decomposed by zone: one problem per zone, coupled through the cross-zone lines.

On a network the condensed problem of the NMPC is dense in the whole ship: one interval's
transition couples every state to every other, and a step costs O(B²)–O(B³) in the buses B
(docs/nmpc.md §11). :class:`ZonalNMPC` cuts the ship at the lines between zones
(``Bus.zone``; a bus without one is a zone of its own) and gives every zone its own problem
on the zone alone: its buses, the lines inside it, its units and its loads. A step solves
the zones one after the other, so its cost is the sum of problems of a zone's size: linear
in the number of zones.

The coupling. A line ℓ cut between bus a (in zone A) and bus b (in zone B) is seen by each
zone as a constant-power load at its end, carrying the flow I*_ℓ,j of the ship's
steady-state dispatch under stage j's forecast loads (:class:`~.dispatch.Dispatch`)::

    zone A:  P_a,j += V_a · I*_ℓ,j        zone B:  P_b,j −= V_b · I*_ℓ,j

at the measured voltages V. The dispatch is the ship's optimum in steady state (for CS-II
the least Σ ψ_k I_k², for CS-I droop's split), so each zone is told what it should import
or export, and plans its own units for the rest; when every zone does, the flows are the
dispatch's. What a zone cannot see is a neighbour's transient: it is corrected by the
measurement at every sample. This is a different controller from the undecomposed one, not
its solution: the closed loops side by side are in benchmarks/RESULTS.md.

CS-I decomposed has one δV per island of each zone, not one for the whole island of the
ship: the units of different zones share in proportion to 1/R only as far as the zones'
δVs agree, which the dispatch's droop split (the flows each zone expects) leads them to.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from ..arrays import FloatArray, IntArray
from ..errors import ConfigError
from ..plant.grid import Grid
from ..plant.model import GridModel
from .allocation import Mode
from .base import Action, SettingsForecast, StepStats, StepStatus, followed_model
from .dispatch import Dispatch
from .nmpc import NMPC, NMPCMemory
from .settings import Decomposition, NMPCSettings
from .solvers import SolverRecord

AUTO_MIN_BUSES = 9
"""``decomposition = "auto"`` decomposes a ship of at least this many buses: up to 8 the
undecomposed CS-II takes a few ms a step, and from 16 its cost (∝ B^1.7) approaches t_s
(benchmarks/RESULTS.md, the ship's size)."""

_WORST = (StepStatus.OK, StepStatus.FALLBACK_SHIFT, StepStatus.FALLBACK_DROOP)
"""The step statuses from best to worst: a ship's step is its worst zone's."""


def zones(grid: Grid) -> tuple[tuple[str, ...], ...]:
    """The buses of every zone, zones in the order of their first bus.

    A bus's zone is its ``zone``, or the bus itself when it has none.
    """
    groups: dict[str, list[str]] = {}
    for bus in grid.buses:
        groups.setdefault(bus.zone or bus.name, []).append(bus.name)
    return tuple(tuple(g) for g in groups.values())


@dataclass(frozen=True)
class Cut:
    """One end of a line between two zones, as the zone at that end sees it.

    Attributes
    ----------
    line
        The line's index in ``grid.lines``.
    bus
        Index in the ship's state of the voltage of the bus at this end.
    column
        Column of the zone's load forecast (the constant-power load of that bus).
    sign
        +1 at the ``from`` end (the current leaves the zone), −1 at the ``to`` end.
    """

    line: int
    bus: int
    column: int
    sign: float


@dataclass(frozen=True)
class Zone:
    """One zone's problem and where its entries sit in the ship's.

    Attributes
    ----------
    name
        The zone (its buses' ``zone``, or its one bus).
    controller
        CS-II on the zone alone; None for a zone with no connected generator or battery
        (nothing to decide: its inputs stay 0).
    states
        Index in the ship's state of each of the zone model's states.
    inputs
        Index in the ship's inputs (``grid.resistive`` order) of each zone input.
    loads
        Column of the ship's load forecast of each of the zone's load columns.
    cuts
        The ends of cross-zone lines on the zone's buses.
    """

    name: str
    controller: NMPC | None
    states: IntArray
    inputs: IntArray
    loads: IntArray
    cuts: tuple[Cut, ...]

    def forecast(self, x: FloatArray, forecast: FloatArray, flows: FloatArray) -> FloatArray:
        """The zone's loads over the horizon, each cut line's ``flows`` (A) as a load.

        A flow I_ℓ,j enters as the power x[bus] · I_ℓ,j at the measured voltage of the
        zone's end of the line, drawn (``sign`` +1) or injected (−1).
        """
        d = forecast[:, self.loads]
        for c in self.cuts:
            d[:, c.column] += c.sign * x[c.bus] * flows[:, c.line]
        return d


def decomposed(model: GridModel, settings: NMPCSettings) -> bool:
    """Whether the NMPC of ``settings`` on ``model`` is decomposed by zone.

    ``zones``: always; ``none``: never; ``auto``: on a network of at least
    :data:`AUTO_MIN_BUSES` buses in two zones or more, each with a generator or battery.
    """
    if settings.decomposition is not Decomposition.AUTO:
        return settings.decomposition is Decomposition.ZONES
    groups = zones(model.grid)
    sources = {u.bus for u in model.grid.resistive}
    return (len(model.grid.buses) >= AUTO_MIN_BUSES and len(groups) > 1
            and all(sources.intersection(g) for g in groups))


def zone_model(model: GridModel, buses: Sequence[str]) -> GridModel:
    """The zone of ``model`` on ``buses`` alone: its units, the lines inside, their states.

    Raises
    ------
    ConfigError
        If the zone has no generator or battery (a grid needs one; such a zone cannot be
        controlled on its own).
    """
    grid, inside = model.grid, set(buses)
    units = tuple(u for u in grid.units if u.bus in inside)
    if not any(u.kind.resistive for u in units):
        raise ConfigError(f"nmpc.decomposition = \"zones\": zone of buses {', '.join(buses)} "
                          f"has no generator or battery to decide for; give its buses the "
                          f"zone of a neighbour (grid.buses[*].zone)")
    lines = [i for i, ln in enumerate(grid.lines) if ln.src in inside and ln.dst in inside]
    sub = replace(grid, units=units, buses=tuple(b for b in grid.buses if b.name in inside),
                  lines=tuple(grid.lines[i] for i in lines))
    connected = dict(zip((u.name for u in grid.ordered_units), model.unit_connected,
                         strict=True))
    return GridModel(sub, connected=tuple(bool(connected[u.name]) for u in sub.ordered_units),
                     closed=tuple(model.line_closed[i] for i in lines))


def _zone(model: GridModel, name: str, buses: Sequence[str], settings: NMPCSettings,
          t_s: float, mode: Mode, options: dict[str, Any]) -> Zone:
    sub = zone_model(model, buses)
    where = {n: i for i, n in enumerate(model.state_names)}
    ship_inputs = [u.name for u in model.grid.resistive]
    bus_names = model.grid.bus_names
    local = {b: i for i, b in enumerate(sub.grid.bus_names)}
    loads = [2 * bus_names.index(b) + k for b in sub.grid.bus_names for k in (0, 1)]
    cuts = []
    for i, ln in enumerate(model.grid.lines):
        for end, sign in ((ln.src, 1.0), (ln.dst, -1.0)):
            other = ln.dst if sign > 0 else ln.src
            if end in local and other not in local and model.line_closed[i]:
                cuts.append(Cut(line=i, bus=bus_names.index(end), column=2 * local[end],
                                sign=sign))
    live = any(sub.live_islands)
    return Zone(
        name=name,
        controller=NMPC(sub, settings, t_s, mode, options) if live else None,
        states=np.array([where[n] for n in sub.state_names], dtype=np.int64),
        inputs=np.array([ship_inputs.index(u.name) for u in sub.grid.resistive],
                        dtype=np.int64),
        loads=np.array(loads, dtype=np.int64), cuts=tuple(cuts))


@dataclass(frozen=True)
class ZonalMemory:
    """What :class:`ZonalNMPC` carries from one step to the next: each zone's memory."""

    zones: tuple[NMPCMemory | None, ...]


@dataclass(frozen=True)
class ZonalNMPC(SettingsForecast):
    """The NMPC decomposed by zone (see the module).

    Parameters
    ----------
    model
        The ship's prediction model (a network, its buses' ``zone`` set).
    settings
        The OCP of every zone (its ``decomposition`` is the caller's: each zone's problem
        is solved whole).
    t_s
        Sampling interval (s).
    mode
        CS-I (one δV per island of a zone) or CS-II (one per unit).
    solver_options
        Raw options of every zone's solver (:class:`~shipgrid.controllers.nmpc.NMPC`).
    """

    model: GridModel
    settings: NMPCSettings
    t_s: float
    mode: Mode
    solver_options: dict[str, Any] = field(default_factory=dict)
    prepared: dict[GridModel, ZonalNMPC] = field(default_factory=dict, compare=False,
                                                 repr=False)

    def __post_init__(self) -> None:
        if not self.model.grid.is_network:
            raise ConfigError("nmpc.decomposition = \"zones\" needs a network "
                              "(grid.buses); a grid of one bus has no zones")

    @property
    def name(self) -> str:
        """``nmpc-central`` or ``nmpc-local``: the controller it decomposes."""
        return f"nmpc-{self.mode.value}"

    @cached_property
    def zones(self) -> tuple[Zone, ...]:
        """Every zone's problem, in the order of :func:`zones`."""
        return tuple(_zone(self.model, name, buses, self.settings, self.t_s, self.mode,
                           self.solver_options)
                     for name, buses in zip(self._zone_names, zones(self.model.grid),
                                            strict=True))

    @cached_property
    def dispatch(self) -> Dispatch:
        """The steady-state dispatch whose line flows the zones expect.

        The economic term's optimum where the zones' cost has it, else droop's split.
        """
        return Dispatch(self.model, economic=self.settings.economic.used(
            self.mode is Mode.LOCAL))

    @property
    def _zone_names(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(b.zone or b.name for b in self.model.grid.buses))

    @property
    def solver_record(self) -> SolverRecord:
        """The zones' solver path, and the decomposition as the reason.

        Every zone's problem is built (and compiled) here, once.
        """
        records = [z.controller.solver_record for z in self.zones if z.controller]
        first = records[0]
        used = sorted({r.used for r in records})
        fallback = sorted({r.fallback for r in records if r.fallback})
        sizes = [z.controller.ocp.model.nx for z in self.zones if z.controller]
        n_cut = sum(len(z.cuts) for z in self.zones) // 2
        return SolverRecord(
            requested=first.requested, used="+".join(used),
            compiled=all(r.compiled for r in records),
            fallback="; ".join(fallback) or None, condensing=first.condensing,
            reason=(f"decomposed by zone (nmpc.decomposition = "
                    f"{self.settings.decomposition.value}"
                    + (f": {len(self.model.grid.buses)} buses ≥ {AUTO_MIN_BUSES}"
                       if self.settings.decomposition is Decomposition.AUTO else "")
                    + f"): {len(records)} "
                    f"problems of {min(sizes)}–{max(sizes)} states, coupled through "
                    f"{n_cut} cross-zone lines at the flows of the ship's dispatch"
                    + (f"; each zone's path: {first.reason}" if first.reason else "")))

    def adapted(self, plant: GridModel) -> ZonalNMPC:
        """The controller after the plant changed: every zone on the new model.

        With ``settings.follow_plant`` (else itself); a zone whose own model is unchanged
        keeps its built problem.
        """
        model = followed_model(self.model, plant, self.settings.follow_plant)
        if model is self.model:
            return self
        if model in self.prepared:
            return self.prepared[model]
        return self._rebuilt(model)

    def _rebuilt(self, model: GridModel) -> ZonalNMPC:
        new = replace(self, model=model)
        built = {z.controller.model: z.controller for z in self.zones if z.controller}
        object.__setattr__(new, "zones", tuple(
            replace(z, controller=built.get(z.controller.model, z.controller))
            if z.controller else z for z in new.zones))
        return new

    def prepare(self, models: Sequence[GridModel]) -> ZonalNMPC:
        """The controller with every zone's problem built, for its model and ``models``."""
        for z in self.zones:
            if z.controller:
                z.controller.solver  # noqa: B018  (built now, not at the first step)
        if self.settings.prebuild and self.settings.follow_plant:
            for m in models:
                if m != self.model and m not in self.prepared:
                    other = self._rebuilt(m)
                    other.prepare(())
                    self.prepared[m] = other
        return self

    def start(self, grid: Grid, x0: FloatArray, t0: float) -> ZonalMemory:
        """Every zone's controller started at its part of ``x0`` (warmed, as the NMPC is)."""
        return ZonalMemory(tuple(
            z.controller.start(z.controller.model.grid, x0[z.states], t0)
            if z.controller else None for z in self.zones))

    def step(self, t: float, x: FloatArray, forecast: FloatArray,
             memory: ZonalMemory) -> Action:
        """Every zone's CS-II step at its part of ``x``, one after the other.

        The step's statistics are the ship's: its status the worst zone's, its solve time
        (and phases) the sum, its iterations the most, its objective the sum of the zones'
        and its slacks the largest.
        """
        x = np.asarray(x, float)
        flows = self.dispatch.flows(forecast)
        u = np.zeros(self.model.nu)
        kept = memory.zones if len(memory.zones) == len(self.zones) else ()
        out: list[NMPCMemory | None] = []
        stats: list[StepStats] = []
        for i, z in enumerate(self.zones):
            if z.controller is None:
                out.append(None)
                continue
            mem = kept[i] if kept and kept[i] is not None else None
            if mem is None or mem.u_prev.shape != (z.controller.ocp.nu,):
                mem = NMPCMemory(u_prev=np.zeros(z.controller.ocp.nu))
            action = z.controller.step(t, x[z.states], z.forecast(x, forecast, flows), mem)
            u[z.inputs] = action.u
            out.append(action.memory)
            if action.stats is not None:
                stats.append(action.stats)
        return Action(u=u, memory=ZonalMemory(tuple(out)), stats=_combined(stats))


def _combined(stats: Sequence[StepStats]) -> StepStats:
    """One step's statistics from its zones' (see :meth:`ZonalNMPC.step`)."""
    status = max((s.status for s in stats), key=_WORST.index)
    solver = sorted({s.solver_status for s in stats})
    return StepStats(
        status=status, solver_status=solver[0] if len(solver) == 1 else "; ".join(solver),
        iterations=max(s.iterations for s in stats),
        solve_time=sum(s.solve_time for s in stats),
        objective=sum(s.objective for s in stats),
        slack=max(s.slack for s in stats), limit_slack=max(s.limit_slack for s in stats),
        prepare_time=sum(s.prepare_time for s in stats),
        feedback_time=sum(s.feedback_time for s in stats))
