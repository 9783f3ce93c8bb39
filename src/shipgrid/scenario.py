"""Scenarios: grid + load profile + controller + simulation settings, as TOML files.

A scenario is a pure description (it runs nothing);
:func:`shipgrid.studies.run.run_scenario` runs it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import tomli_w

from .config_check import check_keys, read_toml, require_table
from .controllers.settings import NMPCSettings, SolverName
from .errors import ConfigError
from .estimation.settings import EstimationSettings
from .loop.measurement import MeasurementSettings
from .loop.plan import RunPlan
from .markup import HtmlView
from .plant.events import Event, EventKind, check_events, event_keys
from .plant.grid import (
    BUS_FIELDS,
    GRID_FIELDS,
    LINE_FIELDS,
    UNIT_FIELDS,
    Bus,
    Grid,
    Line,
    Unit,
)
from .plant.paper import paper_grid, paper_limits_grid
from .plant.profiles import LoadProfile, paper_profile
from .plant.signals import SIGNAL_KINDS, Pulse, PulseTrain, Table
from .plant.uncertainty import UncertaintySettings
from .plant.zonal import two_zone_grid, two_zone_profile, zonal_grid, zonal_profile
from .schema import described
from .settings import ControllerKind, PlantSettings, SimulationSettings, from_table, to_table
from .units import in_engineering

UNIT_STYLES = {"si": "SI (V, A, W, Ω, H, F, s)",
               "eng": "engineering, each value with its unit (\"30 MW\", \"0.4 mH\"); a bare "
                      "number is SI"}
"""How :meth:`Scenario.to_toml` writes quantities: ``scenario show --units``."""

SCENARIO_FIELDS = ("name", "description", "controller", "simulation", "nmpc", "uncertainty",
                   "measurement", "estimation", "grid", "profile", "events", "plant")


@dataclass(frozen=True, kw_only=True)
class Scenario(HtmlView):
    """Everything a run needs.

    Parameters
    ----------
    name
        Short name, used in results.
    description
        One line saying what the scenario is.
    grid
        The ship's grid.
    profile
        The loads.
    controller
        Which controller runs it.
    nmpc
        NMPC settings (used by the NMPC controllers).
    simulation
        Duration, sampling and integrator settings.
    uncertainty
        Measurement noise, plant–model mismatch and loads off their schedule.
    measurement
        What is measured, and how late.
    estimation
        The estimator between the measurement and the controller.
    events
        Faults and load sheds (:mod:`shipgrid.plant.events`).
    plant
        The plant the loop closes around: shipgrid's own, or an FMU (``[plant]``).
    """

    name: str = described(note="a non-empty line without a slash or a backslash, not "
                               "starting with '.'")
    description: str = ""
    grid: Grid
    profile: LoadProfile
    controller: ControllerKind = ControllerKind.PRIMARY
    nmpc: NMPCSettings = field(default_factory=NMPCSettings)
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    uncertainty: UncertaintySettings = field(default_factory=UncertaintySettings)
    measurement: MeasurementSettings = field(default_factory=MeasurementSettings)
    estimation: EstimationSettings = field(default_factory=EstimationSettings)
    events: tuple[Event, ...] = ()
    plant: PlantSettings = field(default_factory=PlantSettings)

    def __post_init__(self) -> None:
        if (not isinstance(self.name, str) or not self.name.strip() or self.name[0] == "."
                or any(c in self.name for c in "/\\") or not self.name.isprintable()):
            raise ConfigError(f"name must be a non-empty line without '/' or '\\', not "
                              f"starting with '.' (it names the default output folder "
                              f"runs/<name>-<controller>), got {self.name!r}")
        if not isinstance(self.description, str):
            raise ConfigError(f"description must be a string, got {self.description!r}")
        object.__setattr__(self, "controller", ControllerKind.parse(self.controller))
        object.__setattr__(self, "events", tuple(self.events))
        check_events(self.events, self.grid)
        self.profile.check_buses(self.grid)
        span, t_final = self.profile.span, self.simulation.t_final
        if span is not None and (span[0] > 0.0 or span[1] < t_final):
            raise ConfigError(f"profile.csv {self.profile.source}: the table covers t = "
                              f"{span[0]:g}–{span[1]:g} s, the run 0–{t_final:g} s; add rows, "
                              f"or set profile.extend = \"hold\" to hold its first and last "
                              f"values")
        if self.plant.step is not None and self.plant.step > self.simulation.t_s:
            raise ConfigError(f"plant.step must be at most simulation.t_s = "
                              f"{self.simulation.t_s:g} s, got {self.plant.step:g} s")

    def with_controller(self, controller: ControllerKind | str) -> Scenario:
        """The same scenario under another controller."""
        return replace(self, controller=ControllerKind.parse(controller))

    def plan(self) -> RunPlan:
        """The scenario compiled for the closed loop (:class:`~shipgrid.loop.plan.RunPlan`).

        The profile with the sheds folded in, the sample and breakpoint times, the t = 0
        operating point, the topologies the events produce: what the run, its pre-run checks
        and the OPC UA service read.
        """
        return RunPlan.build(self.grid, self.profile, self.simulation, self.events,
                             deviation=self.uncertainty.load_deviation)

    def to_dict(self, units: str = "si") -> dict[str, Any]:
        """The complete TOML form (every setting written out, defaults included).

        ``units="eng"`` writes every quantity with an engineering prefix and its unit
        (``"30 MW"``, ``"0.4 mH"``, ``"50 ms"``; :func:`shipgrid.units.engineering`), which
        :meth:`from_dict` reads back to the same scenario; ``"si"`` plain SI numbers.
        """
        if units not in UNIT_STYLES:
            raise ConfigError(f"units must be one of {list(UNIT_STYLES)}, got {units!r}")
        d = {
            "name": self.name,
            "description": self.description,
            "controller": self.controller.value,
            "simulation": to_table(self.simulation),
            "nmpc": to_table(self.nmpc),
            "uncertainty": to_table(self.uncertainty),
            "measurement": {**to_table(self.measurement),
                            "signals": list(self.measurement.signals)},
            "estimation": to_table(self.estimation),
            "grid": self.grid.to_dict(),
            "profile": self.profile.to_dict(),
            "events": [e.to_dict() for e in self.events],
            "plant": to_table(self.plant),
        }
        return _engineering(d) if units == "eng" else d

    def to_toml(self, units: str = "si") -> str:
        """The scenario as a TOML document a user can save, edit and run.

        ``units`` as in :meth:`to_dict`.
        """
        head = (f"# shipgrid scenario {self.name!r}. Units: {UNIT_STYLES[units]}.\n"
                f"# Run it with: shipgrid run THIS_FILE.toml --out DIR\n")
        return head + tomli_w.dumps(self.to_dict(units))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: Path | None = None) -> Scenario:
        """Build from the TOML form; unknown keys are rejected with a hint."""
        require_table(data, "scenario")
        check_keys(data, SCENARIO_FIELDS, "scenario")
        for req in ("name", "grid", "profile"):
            if req not in data:
                raise ConfigError(f"scenario: missing required field {req!r}")
        return cls(
            name=data["name"],
            description=data.get("description", ""),
            controller=ControllerKind.parse(data.get("controller", "primary")),
            simulation=from_table(SimulationSettings, data.get("simulation", {}), "simulation"),
            nmpc=from_table(NMPCSettings, data.get("nmpc", {}), "nmpc"),
            uncertainty=from_table(UncertaintySettings, data.get("uncertainty", {}),
                                   "uncertainty"),
            measurement=from_table(MeasurementSettings, data.get("measurement", {}),
                                   "measurement"),
            estimation=from_table(EstimationSettings, data.get("estimation", {}), "estimation"),
            grid=Grid.from_dict(data["grid"]),
            profile=LoadProfile.from_dict(data["profile"], base_dir=base_dir),
            events=_events(data.get("events", [])),
            plant=_plant(data.get("plant", {}), base_dir),
        )

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        """Read a scenario TOML file; syntax errors are reported with file and line."""
        p = Path(path)
        return cls.from_dict(read_toml(p, "scenario"), base_dir=p.parent)


def _engineering(d: dict[str, Any]) -> dict[str, Any]:
    """The SI form of :meth:`Scenario.to_dict` with its quantities in engineering units."""
    out = {**d, "simulation": in_engineering(SimulationSettings, d["simulation"]),
           "nmpc": in_engineering(NMPCSettings, d["nmpc"]),
           "uncertainty": in_engineering(UncertaintySettings, d["uncertainty"]),
           "estimation": in_engineering(EstimationSettings, d["estimation"])}
    grid = d["grid"]
    out["grid"] = {**in_engineering(Grid, grid),
                   "units": [in_engineering(Unit, u) for u in grid["units"]]}
    for key, cls in (("buses", Bus), ("lines", Line)):
        if key in grid:
            out["grid"][key] = [in_engineering(cls, item) for item in grid[key]]
    out["profile"] = {ch: [in_engineering(SIGNAL_KINDS[s["kind"]], s, {"value": "value_W"})
                           for s in sigs] for ch, sigs in d["profile"].items()}
    out["events"] = [in_engineering(Event, e) for e in d["events"]]
    out["plant"] = in_engineering(PlantSettings, d["plant"])
    return out


def _plant(raw: object, base_dir: Path | None) -> PlantSettings:
    """The ``[plant]`` table, its FMU's path taken from ``base_dir`` where relative."""
    plant = from_table(PlantSettings, raw, "plant")
    if plant.fmu and base_dir is not None and not Path(plant.fmu).is_absolute():
        plant = replace(plant, fmu=str(base_dir / plant.fmu))
    return plant


def _events(raw: object) -> tuple[Event, ...]:
    if not isinstance(raw, list):
        raise ConfigError(f"events must be a list of event tables ([[events]]), got {raw!r}")
    return tuple(Event.from_dict(e, f"events[{i}]") for i, e in enumerate(raw))


def paper_scenario() -> Scenario:
    """The paper's case: docs/model.md §6 grid, §9.1 profile, T_f = 20 s, t_s = 0.05 s."""
    return Scenario(
        name="paper",
        description="The paper's MVDC ship (Table I) under the reconstructed load profile "
                    "(docs/model.md §9.1)",
        grid=paper_grid(),
        profile=paper_profile(),
    )


def paper_sg_trip_scenario() -> Scenario:
    """The ``paper`` scenario with generator SGa tripping at 10 s."""
    return replace(paper_scenario(), name="paper-sg-trip",
                   description="The paper scenario with generator SGa tripping at 10 s",
                   events=(Event(kind=EventKind.TRIP, time=10.0, unit="SGa"),))


def stress_scenario() -> Scenario:
    """Constant-power load near the limits of the paper grid, with deep pulses.

    The paper grid (docs/model.md §6); T_f = 10 s. P_CPL: 2 MW on 0–1 s (the initial state, and
    the nominal point of a linear MPC, is the droop equilibrium there), 32 MW on 1–5.5 s
    (just inside the ≈ 33 MW a ±150 V δV can restore), 42 MW on 5.5–8 s (beyond it: δV
    saturates and the bus sags), 10 MW on 8–10 s. P_PPL: four 22 MW pulses of 0.2 s every
    0.5 s from 3 s (54 MW in all), and one 14 MW pulse on 6.5–6.8 s (56 MW), close to the
    ≈ 58.6 MW at which the droop equilibrium loses stability. The generators' 4000 A rating
    binds during the pulses.
    """
    return Scenario(
        name="stress",
        description="Paper grid, CPL 2 → 32 → 42 → 10 MW with deep pulses to 54 and 56 MW "
                    "(restoration limit ≈ 33 MW, droop stability limit ≈ 58.6 MW), T_f = 10 s",
        grid=paper_grid(),
        profile=LoadProfile(
            cpl=(Table(times=(0.0, 1.0, 5.5, 8.0), values=(2e6, 32e6, 42e6, 10e6)),),
            ppl=(PulseTrain(start=3.0, on=0.2, off=0.3, count=4, value_W=22e6),
                 Pulse(start=6.5, duration=0.3, value_W=14e6)),
            source="stress",
        ),
        simulation=SimulationSettings(t_final=10.0),
    )


def with_limits(scenario: Scenario) -> Scenario:
    """``scenario`` on the paper grid with ratings, ramp rates and state of charge.

    The grid is :func:`~shipgrid.plant.paper.paper_limits_grid` (docs/model.md §6.3); the
    scenario is renamed ``paper-limits``.

    Its NMPCs use the converged SQP whatever the horizon: fatrop stalls short of its
    tolerance (dual infeasibility ≈ 1e-4) on the NLP with active ramp-rate rows, where the
    SQP (and IPOPT) converge to the same optimum.
    """
    return replace(scenario, name="paper-limits",
                   description="The paper scenario with power ratings, generator ramp rates "
                               "and battery / supercapacitor state of charge",
                   grid=paper_limits_grid(), nmpc=replace(scenario.nmpc, solver=SolverName.SQP))


def paper_limits_scenario() -> Scenario:
    """The ``paper`` scenario with the limits of :func:`with_limits`."""
    return with_limits(paper_scenario())


def two_zone_scenario() -> Scenario:
    """The two-zone 12 kV ship of docs/model.md §11.3 on its loads, 20 s at t_s = 0.05 s."""
    return Scenario(
        name="two-zone",
        description="two-zone 12 kV MVDC ship: four buses in a ring, two 36 MW PGMs in 2:1 "
                    "droop, a battery and a supercapacitor per zone",
        grid=two_zone_grid(),
        profile=two_zone_profile(),
    )


SPLIT_TIME = 10.0
"""When ``two-zone-split`` opens its cross-ties (s)."""


def two_zone_split_scenario() -> Scenario:
    """``two-zone`` with both cross-ties opened at 10 s (docs/model.md §11.3).

    The ring splits into a port island (PGM1, B2, the zone-1 propulsion and the pulsed load)
    and a starboard island (PGM2, B1, both supercapacitors' zones' other buses), each with
    one generator and one battery.
    """
    base = two_zone_scenario()
    return replace(base, name="two-zone-split",
                   description="the two-zone ship split into port and starboard islands at "
                               "10 s (both cross-ties open)",
                   events=tuple(Event(kind=EventKind.BREAKER, time=SPLIT_TIME, line=ln,
                                      closed=False) for ln in ("XT1", "XT2")))


ZONAL_DV_MAX = 600.0
"""The zonal ships' restoration range (V): 5 % of 12 kV, the drop of a main generator's
0.05 per-unit droop at its rating (the paper's 150 V is 2.5 % of its 6 kV)."""


def zonal_scenario(zones: int, buses_per_zone: int = 2) -> Scenario:
    """The notional zonal ship of ``zones`` zones (docs/model.md §11.5) on its loads, 20 s.

    Notional and assembled (every value with its source or reasoning in docs/model.md), not a
    published benchmark; ``shipgrid scenario zonal --zones N`` prints it.
    """
    layout = "port and starboard buses" if buses_per_zone == 2 else "one bus"
    return Scenario(
        name=f"zonal-{zones}" if buses_per_zone == 2 else f"zonal-{zones}x1",
        description=f"notional {zones}-zone 12 kV MVDC ship ({layout} a zone, "
                    f"{zones * buses_per_zone} buses): two 36 MW main and two 3.8 MW "
                    "auxiliary generators, two 34.6 MW propulsion motors, a battery and a "
                    "supercapacitor per zone",
        grid=zonal_grid(zones, buses_per_zone),
        profile=zonal_profile(zones, buses_per_zone),
        nmpc=NMPCSettings(dv_max=ZONAL_DV_MAX),
    )


def four_zone_scenario() -> Scenario:
    """The notional four-zone ship (docs/model.md §11.5): :func:`zonal_scenario` of 4 zones."""
    return replace(zonal_scenario(4), name="four-zone")


def four_zone_split_scenario() -> Scenario:
    """``four-zone`` with every cross-tie opened at 10 s: port and starboard islands.

    The port island keeps MTG1, ATG2 and the storage on the port buses, the starboard one
    MTG2, ATG1 and the storage on the starboard buses; each has a propulsion motor.
    """
    base = four_zone_scenario()
    ties = [ln.name for ln in base.grid.lines if ln.name.startswith("XT")]
    return replace(base, name="four-zone-split",
                   description="the four-zone ship split into port and starboard islands at "
                               "10 s (every cross-tie open)",
                   events=tuple(Event(kind=EventKind.BREAKER, time=SPLIT_TIME, line=ln,
                                      closed=False) for ln in ties))


BUILTIN_SCENARIOS = {"paper": paper_scenario, "paper-sg-trip": paper_sg_trip_scenario,
                     "stress": stress_scenario, "paper-limits": paper_limits_scenario,
                     "two-zone": two_zone_scenario, "two-zone-split": two_zone_split_scenario,
                     "four-zone": four_zone_scenario,
                     "four-zone-split": four_zone_split_scenario}


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or a scenario TOML file by path."""
    if name_or_path in BUILTIN_SCENARIOS:
        return BUILTIN_SCENARIOS[name_or_path]()
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return Scenario.from_toml(p)
    raise ConfigError(f"scenario {name_or_path!r} is neither a built-in "
                      f"({', '.join(BUILTIN_SCENARIOS)}) nor a TOML file")


def event_times(scenario: Scenario) -> tuple[float, ...]:
    """The load and fault event times inside the run (where the metrics measure recovery)."""
    return scenario.plan().event_times


def table_keys(table: Sequence[str | int], node: Mapping[str, Any]) -> tuple[str, ...]:
    """The keys the table at the path ``table`` of a scenario's TOML form takes.

    ``node`` is that table. What :meth:`Scenario.to_dict` leaves out of a table (a setting
    left unset such as ``simulation.detection_delay``, a unit's infinite rating ``I_max``)
    can still be set there (``--set``, a sweep's axis). () for a table whose keys this does
    not list (the profile's): it takes the keys it has.
    """
    shape = tuple("[]" if isinstance(p, int) else p for p in table)
    if shape == ("events", "[]"):
        return event_keys(node.get("kind"))
    settings = {("simulation",): SimulationSettings, ("nmpc",): NMPCSettings,
                ("uncertainty",): UncertaintySettings, ("measurement",): MeasurementSettings,
                ("estimation",): EstimationSettings, ("plant",): PlantSettings}
    if shape in settings:
        return tuple(f.name for f in fields(settings[shape]))
    return {(): SCENARIO_FIELDS, ("grid",): GRID_FIELDS, ("grid", "units", "[]"): UNIT_FIELDS,
            ("grid", "buses", "[]"): BUS_FIELDS, ("grid", "lines", "[]"): LINE_FIELDS
            }.get(shape, ())
