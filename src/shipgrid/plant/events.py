"""Faults and operator actions as scenario events, applied exactly at their time.

- ``trip``: a unit disconnects; its current is zero from then on (its breaker opens).
- ``droop``: a unit's droop gain changes (R for generators and batteries, R and/or C for
  supercapacitors).
- ``shed``: a load is shed: ``value`` W less on the ``cpl`` or ``ppl`` channel from then on.

Like loads, events are right-continuous: an event at t acts on the plant from t on, so the
state recorded at a sample instant equal to t is already the one after it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any

from ..config_check import check_keys, require_table
from ..errors import ConfigError
from ..schema import check_fields, checked, choice, described, quantity
from ..units import as_written, with_quantities
from .grid import Grid, UnitKind
from .model import GridModel
from .profiles import CHANNELS, LoadProfile
from .signals import Step


class EventKind(StrEnum):
    """What happens at an event."""

    TRIP = "trip"
    DROOP = "droop"
    SHED = "shed"
    BREAKER = "breaker"


_FIELDS = {
    EventKind.TRIP: ("kind", "time", "unit", "detection_delay"),
    EventKind.DROOP: ("kind", "time", "unit", "R", "C", "detection_delay"),
    EventKind.SHED: ("kind", "time", "channel", "value", "bus"),
    EventKind.BREAKER: ("kind", "time", "line", "closed", "detection_delay"),
}


def event_keys(kind: Any) -> tuple[str, ...]:
    """The keys an ``[[events]]`` table of ``kind`` takes (() for an unknown kind)."""
    try:
        return _FIELDS[EventKind(kind)]
    except ValueError:
        return ()


@dataclass(frozen=True, kw_only=True)
class Event:
    """One event.

    Parameters
    ----------
    kind
        ``trip``, ``droop``, ``shed`` or ``breaker`` (a line's breaker opens or closes: a
        cable fault cleared, a bus tie opened; the ship may split into islands).
    time
        When it happens (s).
    unit
        The unit tripped or re-tuned (trip, droop).
    R
        The new droop resistance (Ω) (droop; R, C or both).
    C
        The new droop capacitance (F) (droop, supercapacitors only; R, C or both).
    channel
        The load channel the power is shed from (shed).
    value
        The power shed (W) (shed): that much less load from ``time`` on; a shed event must
        give it.
    bus
        The bus whose load is shed (shed, in a grid with buses).
    line
        The line whose breaker acts (breaker).
    closed
        Whether the breaker closes (true) or opens (false) (breaker).
    detection_delay
        For a fault (trip, droop, breaker): the time (s) before a model-based controller is
        told of it; default the scenario's ``simulation.detection_delay`` (one sample unless set).
    """

    kind: EventKind
    time: float = quantity(unit="s", minimum=0.0,
                           note="one after simulation.t_final does not happen (a warning says "
                                "so)")
    unit: str = described("", note="the name of a unit of the grid; at least one generator "
                                   "or battery stays")
    R: float | None = quantity(None, unit="Ω", minimum=0.0, strict=True)
    C: float | None = quantity(None, unit="F", minimum=0.0, strict=True)
    channel: str = choice("cpl", values=CHANNELS)
    value: float = quantity(0.0, unit="W", minimum=0.0, strict=True, note="required for a shed")
    detection_delay: float | None = quantity(None, unit="s", minimum=0.0,
                                             shown="simulation.detection_delay")
    bus: str = described("", note="a bus name of the grid", shown='"" (the single bus)')
    line: str = described("", note="the name of a line of the grid")
    closed: bool = False

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "kind", EventKind(self.kind))
        except ValueError:
            raise ConfigError(f"event kind must be one of {[k.value for k in EventKind]}, "
                              f"got {self.kind!r}") from None
        w = f"{self.kind.value} event"
        def field(name: str) -> str:
            return f"{w}.{name}"

        check_fields(self, field, ("time", "detection_delay"))
        if self.kind is EventKind.SHED:
            checked(self, "channel", f"{w}.channel")
            check_fields(self, field, ("value",))
            return
        if self.kind is EventKind.BREAKER:
            if not isinstance(self.line, str) or not self.line:
                raise ConfigError(f"{w}.line must name a line, got {self.line!r}")
            if not isinstance(self.closed, bool):
                raise ConfigError(f"{w}.closed must be true or false, got {self.closed!r}")
            return
        if not isinstance(self.unit, str) or not self.unit:
            raise ConfigError(f"{w}.unit must name a unit, got {self.unit!r}")
        if self.kind is EventKind.DROOP:
            if self.R is None and self.C is None:
                raise ConfigError(f"{w} on {self.unit} needs a new R and/or C")
            check_fields(self, field, ("R", "C"))

    def to_dict(self) -> dict[str, Any]:
        """TOML form (``[[events]]`` table)."""
        d = {k: getattr(self, k) for k in _FIELDS[self.kind]}
        d["kind"] = self.kind.value
        return {k: v for k, v in d.items() if v is not None and not (k == "bus" and v == "")}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str) -> Event:
        """Build from a TOML table, rejecting keys the kind does not take."""
        require_table(data, where)
        try:
            kind = EventKind(data.get("kind", ""))
        except ValueError:
            raise ConfigError(f"{where}.kind must be one of {[k.value for k in EventKind]}, "
                              f"got {data.get('kind')!r}") from None
        check_keys(data, _FIELDS[kind], where)
        if "time" not in data:
            raise ConfigError(f"{where}: missing required field 'time'")
        written, data = data, with_quantities(cls, data, where)
        try:
            with as_written(written):
                return cls(**data)
        except ConfigError as err:
            raise ConfigError(f"{where}: {err}") from None


def check_events(events: Sequence[Event], grid: Grid) -> None:
    """Check that every event names a unit of ``grid`` and fits its kind.

    At least one resistive unit must stay connected. An event after the end of a run is
    allowed (a short look at a scenario needs no event edited): it does not happen, and the
    run's warnings say so (:func:`beyond_the_run`).
    """
    tripped: set[str] = set()
    for i, e in enumerate(events):
        where = f"events[{i}]"
        if e.kind is EventKind.SHED:
            grid.bus_index(e.bus, f"{where}.bus")
            continue
        if e.kind is EventKind.BREAKER:
            lines = [ln.name for ln in grid.lines]
            if e.line not in lines:
                raise ConfigError(f"{where}.line: no line named {e.line!r}; the grid has "
                                  f"{lines}")
            continue
        names = [u.name for u in grid.units]
        if e.unit not in names:
            raise ConfigError(f"{where}.unit: no unit named {e.unit!r}; the grid has {names}")
        unit = grid.unit(e.unit)
        is_sc = unit.kind is UnitKind.SUPERCAPACITOR
        if e.kind is EventKind.DROOP and e.C is not None and not is_sc:
            raise ConfigError(f"{where}: C applies to supercapacitors only; {e.unit} is a "
                              f"{unit.kind.value}")
        if e.kind is EventKind.TRIP:
            tripped.add(e.unit)
    if tripped and all(u.name in tripped for u in grid.resistive):
        raise ConfigError("events trip every generator and battery: nothing would hold the bus")


def with_sheds(profile: LoadProfile, events: Sequence[Event]) -> LoadProfile:
    """``profile`` with every shed event added as a negative step on its channel."""
    sheds = [e for e in events if e.kind is EventKind.SHED]
    if not sheds:
        return profile
    cpl = profile.cpl + tuple(Step(time=e.time, value_W=-e.value, bus=e.bus) for e in sheds
                              if e.channel == "cpl")
    ppl = profile.ppl + tuple(Step(time=e.time, value_W=-e.value, bus=e.bus) for e in sheds
                              if e.channel == "ppl")
    return LoadProfile(cpl=cpl, ppl=ppl, source=profile.source)


def retuned(grid: Grid, event: Event) -> Grid:
    """``grid`` after a droop event."""
    u = grid.unit(event.unit)
    new = replace(u, R=event.R if event.R is not None else u.R,
                  C=event.C if event.C is not None else u.C)
    return replace(grid, units=tuple(new if v.name == u.name else v for v in grid.units))


def after(model: GridModel, event: Event) -> GridModel:
    """The plant's model after ``event`` (a trip, a droop change or a breaker)."""
    if event.kind is EventKind.TRIP:
        return model.disconnected(event.unit)
    if event.kind is EventKind.BREAKER:
        return model.switched(event.line, event.closed)
    return model.with_grid(retuned(model.grid, event))


def planned_models(model: GridModel, events: Sequence[Event]) -> list[GridModel]:
    """The plant models ``events`` produce, one after each plant event, in time order."""
    out = []
    for e in plant_events(events):
        model = after(model, e)
        out.append(model)
    return out


def detected_at(event: Event, delay: float) -> float:
    """When a model-based controller is told of ``event``.

    Its time plus its own ``detection_delay``, or ``delay`` (the scenario's) if it has none.
    """
    return event.time + (delay if event.detection_delay is None else event.detection_delay)


def idle_events(events: Sequence[Event], grid: Grid) -> list[str]:
    """One sentence per event that changes nothing when it comes, in time order.

    A breaker set to the state its line already has (open at t = 0, or by an earlier event),
    or a trip of a unit already tripped.
    """
    closed = {ln.name: ln.closed for ln in grid.lines}
    tripped: set[str] = set()
    out = []
    for i, e in sorted(enumerate(events), key=lambda ie: ie[1].time):
        if e.kind is EventKind.BREAKER:
            if closed[e.line] == e.closed:
                out.append(f"events[{i}] at t = {e.time:g} s sets the breaker of {e.line} "
                           f"{'closed' if e.closed else 'open'}, as it already is: it "
                           f"changes nothing")
            closed[e.line] = bool(e.closed)
        elif e.kind is EventKind.TRIP:
            if e.unit in tripped:
                out.append(f"events[{i}] at t = {e.time:g} s trips {e.unit}, which has "
                           f"already tripped: it changes nothing")
            tripped.add(str(e.unit))
    return out


def plant_events(events: Sequence[Event]) -> list[Event]:
    """The events that change the plant (trip, droop, breaker), in time order."""
    return sorted((e for e in events if e.kind is not EventKind.SHED), key=lambda e: e.time)


__all__ = ["Event", "EventKind", "after", "check_events", "detected_at", "idle_events",
           "planned_models", "plant_events", "retuned", "with_sheds"]


def beyond_the_run(events: Sequence[Event], t_final: float) -> tuple[str, ...]:
    """A warning for every event after ``t_final``: the run ends before it happens."""
    return tuple(f"events[{i}] ({e.kind.value} at {e.time:g} s) comes after simulation.t_final "
                 f"= {t_final:g} s: it does not happen in this run"
                 for i, e in enumerate(events) if e.time > t_final)
