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

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, cast

import numpy as np

from ..arrays import FloatArray, IntArray
from ..errors import ConfigError
from ..plant.grid import Grid
from ..plant.model import GridModel
from .allocation import Mode
from .base import Action, SettingsForecast, StepStats, StepStatus, adapted_to, prepared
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


def problems(model: GridModel) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """The zones' problems on ``model``'s topology: each one's name and buses.

    Every zone of :func:`zones` is split into the parts its closed lines join (a breaker
    inside a zone may have opened); a part without a connected generator or battery joins
    a part it is joined to by a closed line (the first such line in ``grid.lines``, again
    until none is left), so that every problem has a source. A part with no source and no
    closed line to one is dead in the ship too: it stands alone, with nothing to decide.
    Ordered by first bus; a whole zone is named by its zone, any other part by its buses.
    """
    grid, names = model.grid, model.grid.bus_names
    labels = zones(grid)
    parts = _split(model, labels)
    sourced = {grid.ordered_units[k].bus for k in range(model.n_resistive)
               if model.unit_connected[k]}
    while (i := _sourceless_joined(model, parts, sourced)) is not None:
        ln = next(ln for ln, on in zip(grid.lines, model.line_closed, strict=True)
                  if on and (ln.src in parts[i]) != (ln.dst in parts[i]))
        other = ln.dst if ln.src in parts[i] else ln.src
        j = next(j for j, m in enumerate(parts) if other in m)
        parts[j] |= parts[i]
        parts[i] = set()
    out = []
    for members in sorted((m for m in parts if m), key=lambda m: min(map(names.index, m))):
        buses = tuple(b for b in names if b in members)
        whole = any(set(g) == members for g in labels)
        label = grid.buses[names.index(buses[0])].zone
        out.append((label or buses[0] if whole else "+".join(buses), buses))
    return tuple(out)


def _sourceless_joined(model: GridModel, parts: Sequence[set[str]], sourced: set[str]
                       ) -> int | None:
    """The first part without a source that a closed line joins to another part, or None."""
    for i, members in enumerate(parts):
        if members and not members & sourced and any(
                on and (ln.src in members) != (ln.dst in members)
                for ln, on in zip(model.grid.lines, model.line_closed, strict=True)):
            return i
    return None


def _split(model: GridModel, labels: Sequence[Sequence[str]]) -> list[set[str]]:
    """Each zone of ``labels`` split into the parts its own closed lines join."""
    out: list[set[str]] = []
    for group in labels:
        parts = [{b} for b in group]
        for ln, on in zip(model.grid.lines, model.line_closed, strict=True):
            a = next((p for p in parts if ln.src in p), None)
            b = next((p for p in parts if ln.dst in p), None)
            if on and a is not None and b is not None and a is not b:
                a |= b
                parts.remove(b)
        out.extend(parts)
    return out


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
        The zone (:func:`problems`).
    buses
        Its buses.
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
    buses: tuple[str, ...]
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

    ``zones``: on any network; ``none``: never; ``auto``: on a network of at least
    :data:`AUTO_MIN_BUSES` buses that has two zone problems or more (:func:`problems`).
    """
    if settings.decomposition is not Decomposition.AUTO:
        return settings.decomposition is Decomposition.ZONES
    return len(model.grid.buses) >= AUTO_MIN_BUSES and len(problems(model)) > 1


def zone_model(model: GridModel, buses: Sequence[str]) -> GridModel | None:
    """The part of ``model`` on ``buses`` alone: its units, the lines inside, their states.

    None if it has no generator or battery (a grid needs one; with none it has nothing
    to decide).
    """
    grid, inside = model.grid, set(buses)
    units = tuple(u for u in grid.units if u.bus in inside)
    if not any(u.kind.resistive for u in units):
        return None
    lines = [i for i, ln in enumerate(grid.lines) if ln.src in inside and ln.dst in inside]
    sub = replace(grid, units=units, buses=tuple(b for b in grid.buses if b.name in inside),
                  lines=tuple(grid.lines[i] for i in lines))
    connected = dict(zip((u.name for u in grid.ordered_units), model.unit_connected,
                         strict=True))
    return GridModel(sub, connected=tuple(bool(connected[u.name]) for u in sub.ordered_units),
                     closed=tuple(model.line_closed[i] for i in lines))


def _zone(model: GridModel, name: str, buses: Sequence[str],
          controller: Callable[[GridModel], NMPC]) -> Zone:
    sub = zone_model(model, buses)
    empty = np.zeros(0, dtype=np.int64)
    if sub is None or not any(sub.live_islands):  # dead in the ship: nothing to decide
        return Zone(name=name, buses=tuple(buses), controller=None, states=empty,
                    inputs=empty, loads=empty, cuts=())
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
    return Zone(
        name=name, buses=tuple(buses), controller=controller(sub),
        states=np.array([where[n] for n in sub.state_names], dtype=np.int64),
        inputs=np.array([ship_inputs.index(u.name) for u in sub.grid.resistive],
                        dtype=np.int64),
        loads=np.array(loads, dtype=np.int64), cuts=tuple(cuts))


@dataclass(frozen=True)
class ZonalMemory:
    """What :class:`ZonalNMPC` carries from one step to the next.

    Attributes
    ----------
    zones
        Each zone problem's memory, by its buses (a problem re-formed after a breaker
        event starts afresh).
    u
        The inputs applied (ship's order), from which a new problem takes its previous
        input.
    """

    zones: dict[tuple[str, ...], NMPCMemory]
    u: FloatArray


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
    prepared
        The controllers built for other plant models (:func:`~.base.prepared`), shared by
        the copies.
    built
        Every zone's controller by the zone's model, shared by the copies: a zone whose
        own model a fault leaves unchanged keeps its built problem.
    """

    model: GridModel
    settings: NMPCSettings
    t_s: float
    mode: Mode
    solver_options: dict[str, Any] = field(default_factory=dict)
    prepared: dict[GridModel, ZonalNMPC] = field(default_factory=dict, compare=False,
                                                 repr=False)
    built: dict[GridModel, NMPC] = field(default_factory=dict, compare=False, repr=False)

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
        """Every zone's problem on the model's topology (:func:`problems`)."""
        return tuple(_zone(self.model, name, buses, self._controller)
                     for name, buses in problems(self.model))

    def _controller(self, zone: GridModel) -> NMPC:
        """The zone's NMPC on its model ``zone``: the one built before, else a new one."""
        if zone not in self.built:
            self.built[zone] = NMPC(zone, self.settings, self.t_s, self.mode,
                                    self.solver_options)
        return self.built[zone]

    @cached_property
    def dispatch(self) -> Dispatch:
        """The steady-state dispatch whose line flows the zones expect.

        The economic term's optimum where the zones' cost has it, else droop's split.
        """
        return Dispatch(self.model, economic=self.settings.economic.used(
            self.mode is Mode.LOCAL), dv_max=self.settings.dv_max)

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
        """The controller after the plant changed (:func:`~.base.adapted_to`).

        Every zone on the new model; a zone whose own model is unchanged keeps its built
        problem (:attr:`built`).
        """
        return cast(ZonalNMPC, adapted_to(self, plant))

    def prepare(self, models: Sequence[GridModel]) -> ZonalNMPC:
        """The controller with its zones' problems for the plant ``models`` built ahead.

        :func:`~.base.prepared`; its own model's are built at :meth:`start`.
        """
        return cast(ZonalNMPC, prepared(self, models, _build))

    def start(self, grid: Grid, x0: FloatArray, t0: float) -> ZonalMemory:
        """Every zone's controller started at its part of ``x0`` (warmed, as the NMPC is).

        The dispatch's network is factorised here too, so that the first step does not pay
        for it (nor for importing SciPy).
        """
        self.dispatch.factorise()
        return ZonalMemory(
            {z.buses: z.controller.start(z.controller.model.grid, x0[z.states], t0)
             for z in self.zones if z.controller}, np.zeros(self.model.nu))

    def step(self, t: float, x: FloatArray, forecast: FloatArray,
             memory: ZonalMemory) -> Action:
        """Every zone's step at its part of ``x``, one after the other.

        The step's statistics are the ship's: its status the worst zone's, its solve time
        the wall time of the whole step (the dispatch, every zone's forecast and solve), its
        preparation the sum of the zones', its iterations the most, its objective the sum
        of the zones' and its slacks the largest.
        """
        tic = time.perf_counter()
        x = np.asarray(x, float)
        flows = self.dispatch.flows(forecast)
        u = np.zeros(self.model.nu)
        out: dict[tuple[str, ...], NMPCMemory] = {}
        stats: list[StepStats] = []
        for z in self.zones:
            if z.controller is None:
                continue
            ocp = z.controller.ocp
            mem = memory.zones.get(z.buses)
            if mem is None:  # a problem formed anew: its previous input is the applied one
                mem = NMPCMemory(u_prev=ocp.decision_inputs(memory.u[z.inputs]))
            action = z.controller.step(t, x[z.states], z.forecast(x, forecast, flows), mem)
            u[z.inputs] = action.u
            out[z.buses] = action.memory
            if action.stats is not None:
                stats.append(action.stats)
        return Action(u=u, memory=ZonalMemory(out, u),
                      stats=_combined(stats, time.perf_counter() - tic))


def _build(controller: ZonalNMPC) -> None:
    """Build (and compile) every zone's problem of ``controller``."""
    for z in controller.zones:
        if z.controller is not None:
            z.controller.solver  # noqa: B018  (built now, not at the first step)


def _combined(stats: Sequence[StepStats], wall: float) -> StepStats:
    """One step's statistics from its zones' and its wall time ``wall`` (s).

    See :meth:`ZonalNMPC.step`; the feedback is the rest of the wall time.
    """
    status = max((s.status for s in stats), key=_WORST.index)
    solver = sorted({s.solver_status for s in stats})
    prepare = sum(s.prepare_time for s in stats)
    return StepStats(
        status=status, solver_status=solver[0] if len(solver) == 1 else "; ".join(solver),
        iterations=max(s.iterations for s in stats), solve_time=wall,
        objective=sum(s.objective for s in stats),
        slack=max(s.slack for s in stats), limit_slack=max(s.limit_slack for s in stats),
        prepare_time=prepare, feedback_time=wall - prepare)
