"""Grid description: the units, the buses and the cables between them (docs/model.md §2, §11).

A :class:`Grid` is a frozen, validated description. It holds no dynamics; the equations
live in :mod:`shipgrid.plant.model`. Without ``buses`` a grid is the paper's single bus of
capacitance ``C_eq``; with them it is a network of :class:`Bus` es joined by :class:`Line` s
(cables, bus ties, breakers), every unit and load on a named bus.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any

from ..config_check import check_keys, require_table
from ..errors import ConfigError
from ..schema import UNIT_MISTAKE, check_fields, checked, described, quantity
from ..units import as_written, with_quantities


class UnitKind(StrEnum):
    """Kind of a source on the bus and the droop law that governs it."""

    GENERATOR = "generator"
    """Gas-turbine generator with resistive (virtual-resistance) droop."""
    BATTERY = "battery"
    """Battery energy storage with resistive droop."""
    SUPERCAPACITOR = "supercapacitor"
    """Supercapacitor with capacitive droop (series virtual capacitor C)."""

    @property
    def resistive(self) -> bool:
        """True for the kinds whose droop is resistive and that take a δV input."""
        return self is not UnitKind.SUPERCAPACITOR

    @classmethod
    def parse(cls, value: Any, where: str) -> UnitKind:
        """Return the kind named by ``value`` or raise a :class:`ConfigError`."""
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            accepted = ", ".join(k.value for k in cls)
            raise ConfigError(f"{where}: kind must be one of {accepted}, got {value!r}") from None


def _given(limit: Any) -> bool:
    """Whether a rating or limit is set: a finite number (infinite: none), or a symbol.

    The FMU export builds the plant's equations on a grid whose limits are CasADi symbols,
    its tunable parameters (:mod:`shipgrid.fmi.equations`): those count as set.
    """
    return not isinstance(limit, float) or math.isfinite(limit)


_SOC_RULE = "soc_min ≤ soc0 ≤ soc_max and soc_max − soc_min > 2·SOC_TAPER"
"""What the state-of-charge fields must satisfy together (:meth:`Unit._check_storage`)."""


@dataclass(frozen=True, kw_only=True)
class Unit:
    """One source on the bus.

    Parameters
    ----------
    name
        Unique name, used in result columns (``I_<name>``, ``P_<name>``).
    kind
        Generator, battery (both resistive droop) or supercapacitor (capacitive droop).
    R
        Droop resistance R (Ω). In steady state a resistive unit delivers
        I = (V_ref + δV − Vo)/R.
    L
        Branch inductance L (H).
    C
        Droop capacitance C (F), supercapacitors only.
    psi
        Economic weight ψ of the cost term ψ·I² (1/(A²·s) in the operating cost).
    I_max
        Current rating (A): the NMPC keeps |I| ≤ I_max (generators 0 ≤ I ≤ I_max).
    P_max
        Power rating (W). The plant's converter limits the unit to |Vo·I| ≤ P_max
        (generators 0 ≤ Vo·I ≤ P_max, a rectifier cannot absorb power); the NMPC keeps its
        plan within it. Default: no rating.
    ramp_max
        Ramp-rate limit r (W/s) of a generator's prime mover: the plant keeps
        |dI/dt| ≤ r / V_ref. Generators only. Default: none.
    E_max
        Storage only. Battery: energy capacity (J). Supercapacitor: usable energy (J),
        the energy between its minimum V_rated/2 and its rated physical voltage. Setting it
        adds the state of charge SOC = stored usable energy / E_max to the model.
    soc0, soc_min, soc_max
        Initial state of charge and its bounds (fractions of E_max), with ``E_max`` only.
    V_rated
        Supercapacitors with ``E_max`` only: rated physical voltage (V) of the bank, from
        which its physical voltage V_sc = V_rated·√(1/4 + 3/4·SOC) is reported.
    bus
        The bus the unit feeds, in a grid with ``buses``; empty (the one bus) otherwise.
    """

    name: str = described(note="an identifier (letters, digits, _), unique in the grid")
    kind: UnitKind
    R: float = quantity(unit="Ω", minimum=0.0, strict=True, maximum=1e3, why=UNIT_MISTAKE)
    L: float = quantity(unit="H", minimum=0.0, strict=True, maximum=10.0, why=UNIT_MISTAKE)
    C: float | None = quantity(None, unit="F", minimum=0.0, strict=True, maximum=1e4,
                               why=UNIT_MISTAKE,
                               note="required for a supercapacitor, refused otherwise")
    psi: float = quantity(0.0, unit="1/(A²·s)", minimum=0.0)
    I_max: float = quantity(math.inf, unit="A", minimum=0.0, strict=True, maximum=1e6,
                            why=UNIT_MISTAKE, infinite="no rating")
    P_max: float = quantity(math.inf, unit="W", minimum=0.0, strict=True, maximum=1e10,
                            why=UNIT_MISTAKE, infinite="no rating")
    ramp_max: float = quantity(math.inf, unit="W/s", minimum=0.0, strict=True, maximum=1e12,
                               why=UNIT_MISTAKE, infinite="no limit", note="generators only")
    E_max: float = quantity(math.inf, unit="J", minimum=0.0, strict=True, maximum=1e14,
                            why=UNIT_MISTAKE, infinite="no state of charge",
                            note="batteries and supercapacitors only")
    soc0: float = quantity(0.5, unit="fraction of E_max", minimum=0.0, maximum=1.0,
                           note=_SOC_RULE)
    soc_min: float = quantity(0.0, unit="fraction of E_max", minimum=0.0, maximum=1.0,
                              note=_SOC_RULE)
    soc_max: float = quantity(1.0, unit="fraction of E_max", minimum=0.0, maximum=1.0,
                              note=_SOC_RULE)
    V_rated: float | None = quantity(None, unit="V", minimum=0.0, strict=True, maximum=1e5,
                                     why=UNIT_MISTAKE)
    bus: str = described("", note="a bus name of the grid")

    def __post_init__(self) -> None:
        if not isinstance(self.bus, str):
            raise ConfigError(f"bus of unit {self.name}: must be a bus name, got {self.bus!r}")
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ConfigError(
                f"unit name must be a non-empty identifier (letters, digits, _), got {self.name!r}"
            )
        where = f"unit {self.name}"
        object.__setattr__(self, "kind", UnitKind.parse(self.kind, where))
        check_fields(self, lambda name: f"{name} of {where}", ("R", "L"))
        if self.kind is UnitKind.SUPERCAPACITOR:
            if self.C is None:
                raise ConfigError(f"C of {where} (a supercapacitor) is required, in F")
            object.__setattr__(self, "C", checked(self, "C", f"C of {where}"))
        elif self.C is not None:
            raise ConfigError(
                f"C of {where} is only defined for supercapacitors; "
                f"a {self.kind.value} has resistive droop, got C={self.C!r}"
            )
        check_fields(self, lambda name: f"{name} of {where}",
                     ("psi", "I_max", "P_max", "ramp_max", "E_max"))
        if math.isfinite(self.ramp_max) and self.kind is not UnitKind.GENERATOR:
            raise ConfigError(f"ramp_max of {where} is a prime-mover limit, for generators "
                              f"only; a {self.kind.value} has none, got {self.ramp_max!r}")
        self._check_storage(where)

    def _check_storage(self, where: str) -> None:
        """Validate E_max, the state-of-charge fields and V_rated."""
        if math.isfinite(self.E_max) and self.kind is UnitKind.GENERATOR:
            raise ConfigError(f"E_max of {where} is a storage capacity; a generator has none, "
                              f"got {self.E_max!r}")
        socs = {"soc0": 0.5, "soc_min": 0.0, "soc_max": 1.0}
        for field, default in socs.items():
            value = checked(self, field, f"{field} of {where}")
            object.__setattr__(self, field, value)
            if not self.has_soc and value != default:
                raise ConfigError(f"{field} of {where} needs E_max (the energy capacity, J) "
                                  f"to mean anything, got {field}={value!r} without it")
        if self.soc_max - self.soc_min <= 2 * SOC_TAPER:
            raise ConfigError(f"soc_min < soc_max of {where} must leave more than "
                              f"{2 * SOC_TAPER:g} between them, got {self.soc_min!r} and "
                              f"{self.soc_max!r}")
        if not self.soc_min <= self.soc0 <= self.soc_max:
            raise ConfigError(f"soc0 of {where} must lie within [soc_min, soc_max] = "
                              f"[{self.soc_min:g}, {self.soc_max:g}], got {self.soc0!r}")
        if self.V_rated is not None:
            if self.kind is not UnitKind.SUPERCAPACITOR or not self.has_soc:
                raise ConfigError(f"V_rated of {where} is the physical voltage of a "
                                  f"supercapacitor bank with E_max; got V_rated="
                                  f"{self.V_rated!r} on a {self.kind.value}"
                                  f"{'' if self.has_soc else ' without E_max'}")
            object.__setattr__(self, "V_rated", checked(self, "V_rated", f"V_rated of {where}"))

    @property
    def has_soc(self) -> bool:
        """Whether the unit has an energy capacity, and so a state of charge."""
        return _given(self.E_max)

    @property
    def power_rated(self) -> bool:
        """Whether the unit has a power rating ``P_max``."""
        return _given(self.P_max)

    @property
    def ramp_limited(self) -> bool:
        """Whether the unit has a ramp-rate limit ``ramp_max``."""
        return _given(self.ramp_max)

    @property
    def limited(self) -> bool:
        """Whether the plant enforces a rating, a ramp limit or state-of-charge bounds."""
        return self.power_rated or self.ramp_limited or self.has_soc

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form, as written in a scenario TOML ``[[grid.units]]`` table."""
        d: dict[str, Any] = {"name": self.name, "kind": self.kind.value, "R": self.R, "L": self.L}
        if self.C is not None:
            d["C"] = self.C
        d["psi"] = self.psi
        for field in ("I_max", "P_max", "ramp_max", "E_max"):
            if math.isfinite(getattr(self, field)):
                d[field] = getattr(self, field)
        if self.has_soc:
            d.update(soc0=self.soc0, soc_min=self.soc_min, soc_max=self.soc_max)
        if self.V_rated is not None:
            d["V_rated"] = self.V_rated
        if self.bus:
            d["bus"] = self.bus
        return d


SOC_TAPER = 0.01
"""Width (fraction of E_max) of the band inside each SOC bound over which the plant's battery
or supercapacitor management derates the current linearly to zero (**assumption**: a
typical BMS taper; it keeps the plant's state of charge within its bounds)."""

UNIT_FIELDS = ("name", "kind", "R", "L", "C", "psi", "I_max", "P_max", "ramp_max", "E_max",
               "soc0", "soc_min", "soc_max", "V_rated", "bus")
GRID_FIELDS = ("V_ref", "C_eq", "units", "buses", "lines")
BUS_FIELDS = ("name", "C", "weight", "zone")
LINE_FIELDS = ("name", "from", "to", "R", "L", "closed")


def _identifier(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value.isidentifier():
        raise ConfigError(f"{where}: a name must be a non-empty identifier (letters, digits, "
                          f"_), got {value!r}")
    return value


@dataclass(frozen=True, kw_only=True)
class Bus:
    """One bus of a network: a node with its own capacitance (docs/model.md §11).

    Parameters
    ----------
    name
        Unique name, used in result columns (``Vo_<name>``, ``P_load_<name>``).
    C
        The bus's capacitance C_b (F): its filter capacitor and the DC links of the drives on it.
    weight
        Weight of this bus's voltage error in the NMPC's tracking cost, Q·weight·(V_b − V_ref)².
    zone
        The zone the bus belongs to, for the NMPC decomposed by zone
        (``nmpc.decomposition = "zones"``, docs/nmpc.md §11); empty: the bus is a zone of
        its own.
    """

    name: str = described(note="an identifier (letters, digits, _), unique among the buses")
    C: float = quantity(unit="F", minimum=0.0, strict=True, maximum=1e3, why=UNIT_MISTAKE)
    weight: float = quantity(1.0, minimum=0.0, maximum=1e3, why=UNIT_MISTAKE,
                             shown="1.0 (every bus counts alike)")
    zone: str = described("", shown="none (the bus is a zone of its own)",
                          note="an identifier; the buses that share it form one zone")

    def __post_init__(self) -> None:
        _identifier(self.name, "bus name")
        if self.zone:
            _identifier(self.zone, f"zone of bus {self.name}")
        check_fields(self, lambda name: f"{name} of bus {self.name}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form, as written in a scenario TOML ``[[grid.buses]]`` table."""
        d: dict[str, Any] = {"name": self.name, "C": self.C}
        if self.weight != 1.0:
            d["weight"] = self.weight
        if self.zone:
            d["zone"] = self.zone
        return d


@dataclass(frozen=True, kw_only=True)
class Line:
    """A cable segment or bus tie between two buses: series R and L, and a breaker.

    Parameters
    ----------
    name
        Unique name, used in result columns (``I_<name>``, positive from its ``from`` bus to
        its ``to`` bus).
    src
        The bus it leaves (``from`` in a scenario TOML).
    dst
        The bus it enters (``to`` in a scenario TOML).
    R
        Series resistance (Ω).
    L
        Series inductance (H).
    closed
        Whether its breaker is closed at t = 0; ``kind = "breaker"`` events open and close it.
    """

    name: str = described(note="an identifier, unique among the lines and the units")
    src: str = described(note="a bus name of the grid")
    dst: str = described(note="a bus name of the grid, not ``from``")
    R: float = quantity(unit="Ω", minimum=0.0, maximum=1e3, why=UNIT_MISTAKE)
    L: float = quantity(unit="H", minimum=0.0, strict=True, maximum=10.0, why=UNIT_MISTAKE)
    closed: bool = True

    def __post_init__(self) -> None:
        _identifier(self.name, "line name")
        where = f"line {self.name}"
        _identifier(self.src, f"from of {where}")
        _identifier(self.dst, f"to of {where}")
        if self.src == self.dst:
            raise ConfigError(f"{where}: from and to must be different buses, got "
                              f"{self.src!r} twice")
        check_fields(self, lambda name: f"{name} of {where}")
        if not isinstance(self.closed, bool):
            raise ConfigError(f"closed of {where} must be true or false, got {self.closed!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form, as written in a scenario TOML ``[[grid.lines]]`` table."""
        return {"name": self.name, "from": self.src, "to": self.dst, "R": self.R, "L": self.L,
                "closed": self.closed}


@dataclass(frozen=True, kw_only=True)
class Grid:
    """The MVDC bus and its units.

    Parameters
    ----------
    units
        The sources, in the order they appear in the state vector. Resistive units (generators,
        batteries) come first in the state, then supercapacitor currents, then SC voltages,
        whatever order they are given in.
    C_eq
        Equivalent bus capacitance C_eq (F).
    V_ref
        Reference (set-point) bus voltage V_ref = V_SP (V).
    buses
        The buses of a network (``[[grid.buses]]``); empty for the single bus of capacitance
        ``C_eq``. With buses, ``C_eq`` is not used and every unit and load names its bus.
    lines
        The cables, bus ties and breakers between the buses (``[[grid.lines]]``).
    """

    units: tuple[Unit, ...] = described(
        note="at least one unit, at least one of them a generator or a battery")
    C_eq: float = quantity(0.01, unit="F", minimum=0.0, strict=True, maximum=1e3,
                           why=UNIT_MISTAKE)
    V_ref: float = quantity(6000.0, unit="V", minimum=0.0, strict=True, maximum=1e6,
                            why=UNIT_MISTAKE)
    buses: tuple[Bus, ...] = described((), shown="none (one bus)")
    lines: tuple[Line, ...] = described((), shown="none")

    def __post_init__(self) -> None:
        units = tuple(self.units)
        if not units:
            raise ConfigError("grid.units must list at least one unit, got none")
        for u in units:
            if not isinstance(u, Unit):
                raise ConfigError(f"grid.units entries must be Unit objects, got {u!r}")
        names = [u.name for u in units]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"grid.units: unit names must be unique, got duplicates {dup}")
        if not any(u.kind.resistive for u in units):
            raise ConfigError(
                "grid.units must contain at least one generator or battery (resistive droop); "
                "supercapacitors alone cannot hold a DC bus voltage in steady state"
            )
        object.__setattr__(self, "units", units)
        check_fields(self, lambda name: f"grid.{name}")
        self._check_network()

    def _check_network(self) -> None:
        """Validate the buses and lines and every unit's bus."""
        buses, lines = tuple(self.buses), tuple(self.lines)
        object.__setattr__(self, "buses", buses)
        object.__setattr__(self, "lines", lines)
        for b in buses:
            if not isinstance(b, Bus):
                raise ConfigError(f"grid.buses entries must be Bus objects, got {b!r}")
        for ln in lines:
            if not isinstance(ln, Line):
                raise ConfigError(f"grid.lines entries must be Line objects, got {ln!r}")
        if lines and not buses:
            raise ConfigError("grid.lines need grid.buses to join; a grid without buses is "
                              "one bus")
        bus_names = [b.name for b in buses]
        dup = sorted({n for n in bus_names if bus_names.count(n) > 1})
        if dup:
            raise ConfigError(f"grid.buses: bus names must be unique, got duplicates {dup}")
        branch = [u.name for u in self.units] + [ln.name for ln in lines]
        dup = sorted({n for n in branch if branch.count(n) > 1})
        if dup:
            raise ConfigError(f"grid.lines: line names must differ from each other and from "
                              f"the unit names (both give I_<name>), got duplicates {dup}")
        for i, ln in enumerate(lines):
            for end, name in (("from", ln.src), ("to", ln.dst)):
                if name not in bus_names:
                    raise ConfigError(f"grid.lines[{i}].{end} (line {ln.name}): no bus named "
                                      f"{name!r}; the grid has {bus_names}")
        for i, u in enumerate(self.units):
            if buses and u.bus not in bus_names:
                raise ConfigError(f"grid.units[{i}].bus (unit {u.name}): must name one of the "
                                  f"grid's buses {bus_names}, got {u.bus!r}")
            if not buses and u.bus:
                raise ConfigError(f"grid.units[{i}].bus (unit {u.name}): the grid has one bus "
                                  f"(no grid.buses), got bus = {u.bus!r}")

    # ---- views -------------------------------------------------------------------------
    @property
    def resistive(self) -> tuple[Unit, ...]:
        """Generators and batteries, in state order (these take the δV inputs)."""
        return tuple(u for u in self.units if u.kind.resistive)

    @property
    def supercaps(self) -> tuple[Unit, ...]:
        """Supercapacitors, in state order."""
        return tuple(u for u in self.units if not u.kind.resistive)

    @property
    def ordered_units(self) -> tuple[Unit, ...]:
        """All units in state order: resistive first, then supercapacitors."""
        return self.resistive + self.supercaps

    def unit(self, name: str) -> Unit:
        """Return the unit called ``name`` or raise a ConfigError listing the names."""
        for u in self.units:
            if u.name == name:
                return u
        raise ConfigError(f"no unit named {name!r}; the grid has {[u.name for u in self.units]}")

    @property
    def limited(self) -> bool:
        """Whether any unit has a rating, ramp limit or state of charge the plant enforces."""
        return any(u.limited for u in self.units)

    @property
    def thevenin_resistance(self) -> float:
        """R_th = 1 / Σ_i 1/R_i over the resistive units (Ω)."""
        return 1.0 / sum(1.0 / u.R for u in self.resistive)

    @property
    def is_network(self) -> bool:
        """Whether the grid has buses (and so a state per bus and line)."""
        return bool(self.buses)

    @property
    def bus_names(self) -> tuple[str, ...]:
        """The bus names; ``("bus",)`` for the single bus of a grid without buses."""
        return tuple(b.name for b in self.buses) if self.buses else ("bus",)

    @property
    def bus_capacitances(self) -> tuple[float, ...]:
        """C_b of every bus (F); ``(C_eq,)`` for the single bus."""
        return tuple(b.C for b in self.buses) if self.buses else (self.C_eq,)

    def bus_index(self, name: str, where: str) -> int:
        """Index of bus ``name``; "" is the single bus of a grid without buses."""
        if not self.buses:
            if name:
                raise ConfigError(f"{where}: the grid has one bus (no grid.buses), got bus = "
                                  f"{name!r}")
            return 0
        names = self.bus_names
        if name not in names:
            raise ConfigError(f"{where}: must name one of the grid's buses {list(names)}, "
                              f"got {name!r}")
        return names.index(name)

    def line(self, name: str) -> Line:
        """Return the line called ``name`` or raise a ConfigError listing the names."""
        for ln in self.lines:
            if ln.name == name:
                return ln
        raise ConfigError(f"no line named {name!r}; the grid has {[ln.name for ln in self.lines]}")

    def without(self, name: str) -> Grid:
        """The grid with unit ``name`` removed (a unit trip)."""
        self.unit(name)
        return replace(self, units=tuple(u for u in self.units if u.name != name))

    def replicated(self, copies: int) -> Grid:
        """A ship ``copies`` times larger.

        Every unit is repeated (``SGa``, ``SGa_2``, …) and the bus capacitance scaled, so that
        ``copies`` × the loads give the same bus voltage.
        """
        if self.buses:
            raise ConfigError("a network grid cannot be replicated; describe the larger "
                              "ship's buses and lines")
        units = tuple(u if i == 0 else replace(u, name=f"{u.name}_{i + 1}")
                      for u in self.units for i in range(copies))
        return Grid(units=units, C_eq=self.C_eq * copies, V_ref=self.V_ref)

    # ---- (de)serialisation -------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form, as written in a scenario TOML ``[grid]`` table."""
        if not self.buses:
            return {"V_ref": self.V_ref, "C_eq": self.C_eq,
                    "units": [u.to_dict() for u in self.units]}
        lines = {"lines": [ln.to_dict() for ln in self.lines]} if self.lines else {}
        return {"V_ref": self.V_ref, "buses": [b.to_dict() for b in self.buses], **lines,
                "units": [u.to_dict() for u in self.units]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "grid") -> Grid:
        """Build a grid from its dict form, rejecting unknown keys with a hint."""
        require_table(data, where)
        check_keys(data, GRID_FIELDS, where)
        raw_units = data.get("units")
        if not isinstance(raw_units, list) or not raw_units:
            raise ConfigError(f"{where}.units must be a non-empty list of unit tables, "
                              f"got {raw_units!r}")
        units = []
        for i, ud in enumerate(raw_units):
            uw = f"{where}.units[{i}]"
            require_table(ud, uw)
            check_keys(ud, UNIT_FIELDS, uw)
            for req in ("name", "kind", "R", "L"):
                if req not in ud:
                    raise ConfigError(f"{uw}: missing required field {req!r}")
            with as_written(ud):
                units.append(Unit(**with_quantities(Unit, ud, uw)))
        kw = with_quantities(cls, {k: data[k] for k in ("V_ref", "C_eq") if k in data}, where)
        if "buses" in data and "C_eq" in data:
            raise ConfigError(f"{where}.C_eq: a grid with buses has a capacitance per bus "
                              f"(grid.buses[].C); remove C_eq")
        buses = _tables(data, "buses", Bus, BUS_FIELDS, where)
        lines = _tables(data, "lines", Line, LINE_FIELDS, where)
        with as_written(data):
            return cls(units=tuple(units), buses=buses, lines=lines, **kw)


def _tables(data: Mapping[str, Any], key: str, cls: type[Bus] | type[Line],
            fields: tuple[str, ...], where: str) -> Any:
    """The ``[[grid.buses]]`` or ``[[grid.lines]]`` tables as objects."""
    raw = data.get(key, [])
    if not isinstance(raw, list) or (key in data and not raw):
        raise ConfigError(f"{where}.{key} must be a non-empty list of tables, got {raw!r}")
    out = []
    for i, d in enumerate(raw):
        w = f"{where}.{key}[{i}]"
        require_table(d, w)
        check_keys(d, fields, w)
        required = [f for f in fields if f not in ("weight", "closed", "zone")]
        for req in required:
            if req not in d:
                raise ConfigError(f"{w}: missing required field {req!r}")
        kw = {{"from": "src", "to": "dst"}.get(k, k): v
              for k, v in with_quantities(cls, d, w).items()}
        try:
            with as_written(d):
                out.append(cls(**kw))
        except ConfigError as err:
            raise ConfigError(f"{w}: {err}") from None
    return tuple(out)


def names(units: Iterable[Unit]) -> list[str]:
    """The names of ``units``, in order."""
    return [u.name for u in units]
