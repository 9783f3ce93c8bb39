"""The scenario reference, ``docs/scenarios.md``, generated from the dataclasses.

Every field of a scenario TOML is described once: in words, in the numpydoc ``Parameters``
(or ``Other Parameters``) section of the dataclass that holds it, and as data, in its schema
(:mod:`shipgrid.schema`): its unit, what the validation accepts and, where it is not the
field's own, its default. A field typed with an enum needs no bounds: its values are the
enum's. ``tests/test_docs.py`` checks the validation against every bound the page states as
data. Constants named in the words of a bound (``MAX_STEPS``, ``SOC_TAPER``…) are replaced by
their values, so the page states the numbers the code uses.

Run ``python -m shipgrid.docs_reference --write`` from the repository root after changing a
settings dataclass; ``tests/test_docs.py`` fails while ``docs/scenarios.md`` is stale.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import inspect
import re
import sys
import textwrap
import typing
from collections.abc import Iterable, Mapping
from dataclasses import MISSING, dataclass, fields, is_dataclass, replace
from enum import Enum
from pathlib import Path
from types import ModuleType, UnionType
from typing import Any

import tomli_w

from . import scenario as scenario_mod
from . import settings as settings_mod
from .controllers import settings as nmpc_mod
from .controllers import solvers as solvers_mod
from .estimation import settings as estimation_mod
from .fielddoc import parse_entries
from .loop import measurement as measurement_mod
from .plant import events as events_mod
from .plant import grid as grid_mod
from .plant import profiles as profiles_mod
from .plant import signals as signals_mod
from .plant import uncertainty as uncertainty_mod
from .schema import Choice, FieldSchema, Interval, schemas

simulate_mod = importlib.import_module("shipgrid.simulate")  # the package re-exports the
# function ``simulate`` under the module's name

CONSTANT_MODULES: tuple[ModuleType, ...] = (settings_mod, nmpc_mod, grid_mod, profiles_mod,
                                            events_mod, uncertainty_mod, simulate_mod,
                                            scenario_mod, solvers_mod)
"""Where the constants named in the words of a bound are looked up, in this order."""
DEFAULT_PATH = Path("docs") / "scenarios.md"
"""Where ``--write`` puts the page (relative to the repository root)."""

_CONST_RE = re.compile(r"\b[A-Z][A-Z0-9]*_[A-Z0-9_]+\b")


def markdown(text: str) -> str:
    """ReStructuredText roles and literals of a docstring as Markdown, safe in a table."""
    text = re.sub(r":\w+:`~[\w.]*?\.?(\w+)`", r"`\1`", text)
    text = re.sub(r":\w+:`([\w.]+)`", r"`\1`", text)
    text = text.replace("``", "`")
    text = re.sub(r"\bdocs/(\w+\.md)", r"[\1](\1)", text)  # the page sits in docs/
    return text.replace("|", "\\|")


def enum_member_docs(cls: type[Enum]) -> dict[str, str]:
    """The docstrings written under the members of an enum, by value.

    They are read from the source (``X = "x"`` then a string); members without one are left
    out.
    """
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    out = {}
    for stmt, nxt in zip(body, body[1:], strict=False):
        if (isinstance(stmt, ast.Assign) and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
            member = getattr(cls, stmt.targets[0].id)  # type: ignore[attr-defined]
            out[member.value] = " ".join(nxt.value.value.split())
    return out


# ---- bounds ----------------------------------------------------------------------------
def constant(name: str) -> Any:
    """The value of the module constant ``name`` (see :data:`CONSTANT_MODULES`)."""
    for mod in CONSTANT_MODULES:
        if hasattr(mod, name):
            return getattr(mod, name)
    raise KeyError(f"no constant {name!r} in {[m.__name__ for m in CONSTANT_MODULES]}")


def _render_bounds(text: str) -> str:
    """What a field accepts, for the page: constants replaced by their values."""
    def value(m: re.Match[str]) -> str:
        v = constant(m.group(0))
        return f"{v:g}" if isinstance(v, float) else str(v)

    return _CONST_RE.sub(value, text)


# ---- fields --------------------------------------------------------------------------------
@dataclass(frozen=True)
class FieldDoc:
    """One key of a TOML table, as the page states it.

    Attributes
    ----------
    key
        The TOML key.
    attr
        The dataclass field (or docstring entry) it comes from.
    type
        TOML type: number, integer, string, boolean, table, array of tables….
    unit
        Physical unit, or "".
    default
        The default as TOML, "required", or "—" (unset).
    bounds
        What the validation accepts, as text.
    description
        What it means.
    parsed
        The bounds as data, or None.
    """

    key: str
    attr: str
    type: str
    unit: str
    default: str
    bounds: str
    description: str
    parsed: Interval | Choice | None


def toml_value(value: Any) -> str:
    """A default as it is written in TOML (``inf`` for an absent rating)."""
    if isinstance(value, Enum):
        value = value.value
    if value is None:
        return "—"
    if isinstance(value, tuple | list) and not value:
        return "[]"
    return tomli_w.dumps({"v": value}).partition("=")[2].strip()


def _toml_type(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin in (UnionType, typing.Union):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return _toml_type(args[0])
    if origin is tuple:
        item = typing.get_args(hint)[0]
        inner = _toml_type(item)
        return "array of tables" if inner == "table" else f"array of {inner}s"
    if isinstance(hint, type):
        if issubclass(hint, bool):
            return "boolean"
        if issubclass(hint, Enum) or issubclass(hint, str):
            return "string"
        if issubclass(hint, int):
            return "integer"
        if issubclass(hint, float):
            return "number"
        if is_dataclass(hint):
            return "table"
    return "table"


_DOC_TYPES = {"str": "string", "float": "number", "int": "integer", "bool": "boolean",
              "table": "table"}


def field_docs(cls: type, keys: Iterable[str], toml_names: Mapping[str, str] | None = None,
               key_schemas: Mapping[str, FieldSchema] | None = None) -> list[FieldDoc]:
    """The documented keys ``keys`` of the table that ``cls`` is built from.

    Parameters
    ----------
    cls
        The dataclass.
    keys
        The TOML keys, in page order (what its ``from_dict`` accepts).
    toml_names
        Dataclass field name → TOML key where they differ (``value_W`` → ``value``).
    key_schemas
        The schemas of keys that are no field of ``cls`` (``profile.csv``), by key.

    Raises
    ------
    ValueError
        If a key has no docstring entry: every key must be described.
    """
    entries = parse_entries(cls.__doc__)
    specs = {**schemas(cls), **(key_schemas or {})}
    hints = typing.get_type_hints(cls)
    by_key = {v: k for k, v in (toml_names or {}).items()}
    dc_fields = {f.name: f for f in fields(cls)}
    out = []
    for key in keys:
        attr = by_key.get(key, key)
        entry = entries.get(attr)
        if entry is None:
            raise ValueError(f"{cls.__name__}.{attr} (TOML key {key!r}) has no entry in the "
                             f"docstring's Parameters: describe it there")
        hint = hints.get(attr)
        toml_type = _DOC_TYPES.get(entry.type) or (_toml_type(hint) if hint else "string")
        f = dc_fields.get(attr)
        spec = specs.get(attr, FieldSchema())
        literal = True
        if spec.default:
            default = spec.default
            literal = bool(re.fullmatch(r'".*"|[-+\d.e]+|true|false|inf', default))
        elif f is None or (f.default is MISSING and f.default_factory is MISSING):
            default = "required"
        elif f.default is not MISSING:
            default = toml_value(f.default)
        else:
            value = f.default_factory()  # type: ignore[operator]
            default = "see its section" if is_dataclass(value) else toml_value(value)
        if literal and default not in ("required", "—", "none", "see its section"):
            default = f"`{default}`"
        if spec.bounds is None and isinstance(hint, type) and issubclass(hint, Enum):
            spec = replace(spec, bounds=Choice(tuple(m.value for m in hint)))
        out.append(FieldDoc(key=key, attr=attr, type=toml_type, unit=spec.unit,
                            default=default, bounds=_render_bounds(spec.bounds_text()),
                            description=markdown(entry.description), parsed=spec.bounds))
    return out


def table(rows: list[FieldDoc], extra: tuple[str, Mapping[str, str]] | None = None) -> str:
    """The Markdown table of ``rows`` (with an optional extra column: header, key → text)."""
    head = ["key", "type", "unit", "default", "bounds", "meaning"]
    if extra:
        head.insert(1, extra[0])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [f"`{r.key}`", r.type, r.unit or "–", r.default, markdown(r.bounds) or "–",
                 r.description]
        if extra:
            cells.insert(1, extra[1].get(r.key, ""))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ---- the page ------------------------------------------------------------------------------
def tables() -> dict[str, tuple[type, list[FieldDoc]]]:
    """Every TOML table of a scenario: its name on the page → (dataclass, its keys)."""
    sig_names = signals_mod._TOML_NAME
    out: dict[str, tuple[type, list[FieldDoc]]] = {
        "scenario": (scenario_mod.Scenario,
                     field_docs(scenario_mod.Scenario, scenario_mod.SCENARIO_FIELDS)),
        "simulation": _settings_table(settings_mod.SimulationSettings),
        "nmpc": _settings_table(nmpc_mod.NMPCSettings),
        "plant": _settings_table(settings_mod.PlantSettings),
        "uncertainty": _settings_table(uncertainty_mod.UncertaintySettings),
        "measurement": _settings_table(measurement_mod.MeasurementSettings),
        "estimation": _settings_table(estimation_mod.EstimationSettings),
        "grid": (grid_mod.Grid, field_docs(grid_mod.Grid, grid_mod.GRID_FIELDS)),
        "grid.units": (grid_mod.Unit, field_docs(grid_mod.Unit, grid_mod.UNIT_FIELDS)),
        "grid.buses": (grid_mod.Bus, field_docs(grid_mod.Bus, grid_mod.BUS_FIELDS)),
        "grid.lines": (grid_mod.Line, field_docs(grid_mod.Line, grid_mod.LINE_FIELDS,
                                                 {"src": "from", "dst": "to"})),
        "profile": (profiles_mod.LoadProfile,
                    field_docs(profiles_mod.LoadProfile, profiles_mod.PROFILE_FIELDS,
                               key_schemas=profiles_mod.KEY_SCHEMAS)),
        "profile.columns": (profiles_mod.Column,
                            field_docs(profiles_mod.Column, profiles_mod.COLUMN_FIELDS)),
    }
    for kind, cls in signals_mod.SIGNAL_KINDS.items():
        keys = [sig_names.get(f.name, f.name) for f in fields(cls)]
        out[f"signal {kind}"] = (cls, field_docs(cls, keys, sig_names))
    ev_keys = list(dict.fromkeys(k for ks in events_mod._FIELDS.values() for k in ks))
    out["events"] = (events_mod.Event, field_docs(events_mod.Event, ev_keys))
    return out


def _settings_table(cls: type) -> tuple[type, list[Any]]:
    """A settings dataclass and the rows of its table, one per field in field order."""
    return cls, field_docs(cls, [f.name for f in fields(cls)])


def _choices(title: str, enum: type[Enum], texts: Mapping[str, str]) -> str:
    """A Markdown list of an enum's values, each with its text from ``texts``."""
    return f"{title}:\n\n" + "\n".join(f"- `{k.value}`: {markdown(texts.get(k.value, ''))}"
                                       for k in enum)


def _summary(cls: type) -> str:
    """The first paragraph of a class docstring, as Markdown."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    return markdown(" ".join(doc.split("\n\n")[0].split())).replace("\\|", "|")


EXAMPLE_TOML = '''\
name = "my-ship"
description = "Two generators, a battery and a supercapacitor under a ramp and a pulse"
controller = "nmpc-central"

[simulation]
t_final = 10.0
t_s = 0.05

[nmpc]
horizon = 10
Q = 1.0

[grid]
V_ref = 6000.0
C_eq = 0.01

[[grid.units]]
name = "SG1"
kind = "generator"
R = 0.05
L = 0.001
psi = 0.002
I_max = 4000.0

[[grid.units]]
name = "SG2"
kind = "generator"
R = 0.1
L = 0.001
psi = 0.002

[[grid.units]]
name = "B1"
kind = "battery"
R = 0.225
L = 0.0008
psi = 0.005
E_max = 3.6e9
soc0 = 0.6
soc_min = 0.2
soc_max = 0.9

[[grid.units]]
name = "SC1"
kind = "supercapacitor"
R = 0.05
L = 0.0004
C = 5.0
psi = 0.005

[[profile.cpl]]
kind = "ramp"
start = 1.0
end = 3.0
value = 15e6

[[profile.ppl]]
kind = "pulse"
start = 5.0
duration = 0.5
value = 5e6

[[events]]
kind = "trip"
time = 8.0
unit = "SG2"
'''
"""A complete scenario file, shown on the page (``tests/test_docs.py`` loads it)."""


def generate() -> str:
    """The Markdown of ``docs/scenarios.md``."""
    t = tables()
    ctrl = enum_member_docs(settings_mod.ControllerKind)
    kinds = enum_member_docs(grid_mod.UnitKind)
    preview = enum_member_docs(nmpc_mod.Preview)
    ev_kinds = {k: ", ".join(f"`{e.value}`" for e, ks in events_mod._FIELDS.items() if k in ks)
                for k in dict.fromkeys(k for ks in events_mod._FIELDS.values() for k in ks)}
    signal_sections = []
    for kind in signals_mod.SIGNAL_KINDS:
        cls, rows = t[f"signal {kind}"]
        signal_sections.append(f"### `kind = \"{kind}\"`\n\n{_summary(cls)}\n\n{table(rows)}")
    parts = [
        "# Scenario files",
        "<!-- Generated by `python -m shipgrid.docs_reference --write` from the settings "
        "dataclasses, their fields' schemas and their docstrings; do not edit by hand "
        "(tests/test_docs.py checks it is current). -->",
        "A scenario is one TOML file: the grid, the loads, the controller and how to simulate "
        "them. `shipgrid scenario show paper` prints a complete one, every default written out; "
        "`shipgrid run FILE.toml` runs it. A number is in SI units (V, A, W, J, Ω, H, F, s); "
        "a string with a unit is converted to them (`value = \"30 MW\"`, `L = \"0.4 mH\"`, "
        "`V_ref = \"12 kV\"`, `time = \"250 ms\"`), for every key the tables below give a "
        "unit; a unit of the wrong dimension is refused, naming the key. "
        "`shipgrid scenario show NAME --units eng` writes that form; it loads to the same "
        "scenario as the SI one. "
        "On the command line, `--set PATH=VALUE` sets one key by its dotted path "
        "(`nmpc.Q=10`, `'grid.units[0].L=0.4 mH'`, `'profile.ppl[0].value=8 MW'`) before "
        "the scenario is validated, also a key that `scenario show` leaves out while it is "
        "unset (`simulation.detection_delay`, an event's `detection_delay`, a unit's infinite "
        "`I_max`). "
        "A key not listed here is refused with the nearest accepted one; a value outside its "
        "bounds is refused with a message naming the key, before the run starts. Keys marked "
        "*required* must be given; every other key may be left out and takes its default. "
        "The equations these parameters enter are in [model.md](model.md), the controllers' "
        "settings in [nmpc.md](nmpc.md), what a run writes in [outputs.md](outputs.md).",
        "## 1. A complete file",
        "```toml\n" + EXAMPLE_TOML.rstrip() + "\n```",
        "## 2. Top level",
        f"{_summary(scenario_mod.Scenario)}\n\n{table(t['scenario'][1])}",
        _choices("Controllers (`controller`)", settings_mod.ControllerKind, ctrl),
        "Built-in scenarios, which `shipgrid run NAME` accepts in place of a file: "
        + ", ".join(f"`{n}`" for n in scenario_mod.BUILTIN_SCENARIOS) + ".",
        "## 3. `[simulation]`",
        f"{_summary(settings_mod.SimulationSettings)}\n\n{table(t['simulation'][1])}",
        "## 4. `[nmpc]`",
        f"{_summary(nmpc_mod.NMPCSettings)} Read by `nmpc-central`, `nmpc-local` and "
        "`linear-mpc`; the PI controllers read only `dv_max`.\n\n" + table(t["nmpc"][1]),
        _choices("Load preview (`preview`)", nmpc_mod.Preview, preview),
        "### 4.1 Solver paths (`solver`)\n\nWhat each path is and when `auto` picks which: "
        "[nmpc.md](nmpc.md) §6.\n\n| `solver` | what it is |\n|---|---|\n" + "\n".join(
            f"| `{name}` | {markdown(text)} |" for name, text in solvers_mod.SOLVERS.items()),
        "## 5. `[uncertainty]`",
        f"{_summary(uncertainty_mod.UncertaintySettings)} With any of these set, the run is "
        "repeated without them and the change is reported (`degradation` in "
        "[outputs.md](outputs.md) §2).\n\n" + table(t["uncertainty"][1]),
        "### 5.1 `[measurement]`",
        f"{_summary(measurement_mod.MeasurementSettings)} The noise of what is measured is "
        "`[uncertainty]`'s. A controller receives the full state: with fewer signals the run "
        "is refused unless an estimator (§5.2) reconstructs it.\n\n"
        + table(t["measurement"][1]),
        "### 5.2 `[estimation]`",
        f"{_summary(estimation_mod.EstimationSettings)} The models, the detectability test "
        "and the tuning: [nmpc.md](nmpc.md) §12.\n\n" + table(t["estimation"][1]),
        "## 6. `[grid]`",
        f"{_summary(grid_mod.Grid)}\n\n{table(t['grid'][1])}",
        "## 7. `[[grid.units]]`",
        f"{_summary(grid_mod.Unit)} One table per unit; a ship may have any number of each "
        "kind.\n\n" + table(t["grid.units"][1]),
        _choices("Unit kinds (`kind`)", grid_mod.UnitKind, kinds),
        "### 7.1 `[[grid.buses]]`",
        f"{_summary(grid_mod.Bus)} A grid with buses is a network (docs/model.md §11): every "
        "unit and every load names its `bus`, and `grid.C_eq` is replaced by each bus's "
        "`C`. Without buses the grid is the single bus of capacitance `C_eq`.\n\n"
        + table(t["grid.buses"][1]),
        "### 7.2 `[[grid.lines]]`",
        f"{_summary(grid_mod.Line)} Each line is a series R–L branch; its breaker is closed "
        "or open at t = 0 and `kind = \"breaker\"` events (§11) switch it. The buses joined "
        "by closed lines form an island; an island without a connected generator or battery "
        "is dead (its loads shed).\n\n" + table(t["grid.lines"][1]),
        "## 8. `[profile]`",
        f"{_summary(profiles_mod.LoadProfile)} Give either the signal lists `[[profile.cpl]]` "
        "and `[[profile.ppl]]` (§9), each a sum of signals, or `csv` (§10).\n\n"
        + table(t["profile"][1]),
        "## 9. Load signals (`[[profile.cpl]]`, `[[profile.ppl]]`)",
        "Every signal is piecewise affine in time and right-continuous: at a breakpoint it "
        "takes the value that holds just after it; the simulator restarts its integrator at "
        "every breakpoint, inside a sampling interval too. Each table names its `kind`, then "
        "that kind's keys; the load's height is written `value` (W).",
        *signal_sections,
        "## 10. CSV load tables",
        "`csv = \"loads.csv\"` (relative to the scenario file) reads a table exported from a "
        "spreadsheet: the time `t` first, then one column per load, any number of them, one "
        "row per time, times strictly increasing; blank rows are skipped. A header may give "
        "its unit in brackets (`t [s]`, `P_prop [MW]`; default s and W). A byte-order mark "
        "(\"CSV UTF-8\") is accepted, and `;` as the separator, with a decimal comma or a "
        "decimal point, one of them in a file (mixed marks are refused). Numbers are read "
        "one way only: a `;` cell such as `9.500` or `1,250`, which could be a decimal or "
        "digits grouped by thousands, reads as a decimal where the file's other numbers use "
        "that mark (`0,5`, `12.25`) and is refused otherwise, with its line, column and both "
        "readings; thousands separators are never read (`1.234.567` is refused). Each "
        "load column becomes one `table` signal (§9) of its channel, held or "
        "interpolated linearly between rows by its own `interpolation`; the columns of one "
        "channel add up. Without `[profile.columns]` the header must be `t,P_CPL,P_PPL`. A "
        "table must cover the run, from t = 0 to `simulation.t_final`, unless "
        "`extend = \"hold\"` holds its first and last rows. "
        "[examples/loads.toml](../examples/loads.toml) and "
        "[examples/loads.csv](../examples/loads.csv):",
        "```toml\n[profile]\ncsv = \"loads.csv\"\n\n[profile.columns.P_prop]\nkind = "
        "\"cpl\"\ninterpolation = \"linear\"\n\n[profile.columns.P_hotel]\nkind = \"cpl\"\n"
        "\n[profile.columns.P_radar]\nkind = \"ppl\"\n```",
        "```text\nt [s];P_prop [MW];P_hotel [MW];P_radar [MW]\n0;12;2,5;0\n1;12;2,5;4\n"
        "1,2;12;2,5;0\n…\n```",
        "### `[profile.columns.<name>]`",
        f"{_summary(profiles_mod.Column)}\n\n{table(t['profile.columns'][1])}",
        "## 11. `[[events]]`",
        f"{_summary(events_mod.Event)} An event acts on the plant exactly at `time` (the "
        "integration restarts there) and from then on. `trip`: the unit disconnects, its "
        "current is zero from then on. `droop`: the unit's droop R (and, for a "
        "supercapacitor, C) changes. `shed`: `value` W less load on the channel (of `bus`, on "
        "a network). `breaker`: the breaker of `line` opens (`closed = false`) or closes; an "
        "opened line's current is zero from then on, and an island left without a source "
        "is blacked out (reported in `faults`). With "
        "`nmpc.follow_plant = true` the NMPC's prediction model follows a trip, a droop "
        "change or a breaker after the detection delay.\n\n"
        + table(t["events"][1], ("kinds", ev_kinds)),
        "## 12. `[plant]`",
        f"{_summary(settings_mod.PlantSettings)} With `fmu` set, the loop closes around that "
        "FMU instead of shipgrid's own model (`shipgrid run --plant FILE.fmu` sets it), and "
        "`[plant.map]` renames its variables: `Vo = \"bus.v\"`.\n\n"
        + table(t["plant"][1]),
    ]
    return "\n\n".join(parts) + "\n"


def main(argv: list[str] | None = None) -> int:
    """``python -m shipgrid.docs_reference [--write [PATH]]``: print the page, or write it."""
    ap = argparse.ArgumentParser(prog="python -m shipgrid.docs_reference",
                                 description="Generate docs/scenarios.md from the settings "
                                             "dataclasses.")
    ap.add_argument("--write", nargs="?", const=str(DEFAULT_PATH), metavar="PATH",
                    help=f"write the page to PATH (default {DEFAULT_PATH}, run from the "
                         "repository root) instead of printing it")
    args = ap.parse_args(argv)
    text = generate()
    if args.write is None:
        sys.stdout.write(text)
        return 0
    path = Path(args.write)
    if not path.parent.is_dir():
        ap.error(f"{path.parent} is not a folder: run from the repository root or give PATH")
    path.write_text(text, encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
