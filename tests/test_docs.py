"""The pages in docs/: current, complete, and true to the code.

- docs/scenarios.md is generated (``python -m shipgrid.docs_reference --write``); it must be
  what the generator gives now, and every bound it states as data must be what the validation
  enforces (probed at and just beyond each end).
- docs/outputs.md documents every summary.json key and every CSV column a run writes.
- No page, module, test, benchmark or the README points at material outside the repository;
  every repository path and every section of a page they name exists.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import fields, replace
from pathlib import Path

import pytest

from shipgrid import docs_reference as ref
from shipgrid.controllers.settings import NMPCSettings
from shipgrid.errors import ConfigError
from shipgrid.estimation.settings import EstimationSettings
from shipgrid.loop.measurement import MeasurementSettings
from shipgrid.plant.events import Event
from shipgrid.plant.grid import Bus, Grid, Line, Unit
from shipgrid.plant.model import GridModel
from shipgrid.plant.paper import paper_grid
from shipgrid.plant.profiles import Column, LoadProfile, paper_profile
from shipgrid.plant.signals import SIGNAL_KINDS
from shipgrid.plant.uncertainty import UncertaintySettings
from shipgrid.plant.zonal import two_zone_grid
from shipgrid.scenario import Scenario, paper_scenario, two_zone_scenario
from shipgrid.schema import Choice, FieldSchema, Interval
from shipgrid.settings import PlantSettings, SimulationSettings

ROOT = Path(__file__).parents[1]
DOCS = ROOT / "docs"


# ---- docs/scenarios.md ---------------------------------------------------------------------
def test_scenarios_page_is_current():
    page = (DOCS / "scenarios.md").read_text(encoding="utf-8")
    assert page == ref.generate(), (
        "docs/scenarios.md is stale: run `python -m shipgrid.docs_reference --write` from the "
        "repository root")


def test_example_scenario_of_the_page_loads():
    scenario = Scenario.from_dict(tomllib.loads(ref.EXAMPLE_TOML))
    assert scenario.name == "my-ship"
    assert len(scenario.grid.units) == 4
    assert scenario.events[0].unit == "SG2"


def test_every_toml_key_is_on_the_page():
    """Each table lists exactly the keys its ``from_dict`` accepts (the generator refuses a
    key without a docstring entry; this checks no accepted key is missing)."""
    t = ref.tables()
    keys = {name: {r.key for r in rows} for name, (_, rows) in t.items()}
    assert keys["scenario"] == set(paper_scenario().to_dict())
    for name, cls in (("simulation", SimulationSettings), ("nmpc", NMPCSettings),
                      ("uncertainty", UncertaintySettings)):
        assert keys[name] == {f.name for f in fields(cls)}
    assert keys["grid"] == set(paper_grid().to_dict()) | set(two_zone_grid().to_dict())
    assert keys["grid.buses"] == {"name", "C", "weight", "zone"}
    assert keys["grid.lines"] == set(two_zone_grid().lines[0].to_dict())
    unit_keys = set()
    for u in (*paper_grid().units, Unit(name="S", kind="supercapacitor", R=1, L=1, C=1,
                                        E_max=1e6, V_rated=1e3)):
        unit_keys |= set(u.to_dict())
    assert unit_keys <= keys["grid.units"]
    for kind, cls in SIGNAL_KINDS.items():
        assert keys[f"signal {kind}"] == {"value" if f.name == "value_W" else f.name
                                          for f in fields(cls)}


# Builders: one valid object per table, with one field set to a probed value. Where the field
# needs other fields to mean anything (C of a supercapacitor, soc of a unit with E_max), the
# base provides them.
_UNIT_BASES = {
    "C": {"kind": "supercapacitor", "C": 5.0},
    "V_rated": {"kind": "supercapacitor", "C": 5.0, "E_max": 1e6},
    "E_max": {"kind": "battery"},
    "soc0": {"kind": "battery", "E_max": 1e9},
    "soc_min": {"kind": "battery", "E_max": 1e9},
    "soc_max": {"kind": "battery", "E_max": 1e9},
}
_SIGNAL_BASE = {"start": 0.0, "duration": 1.0, "on": 1.0, "off": 1.0, "count": 1,
                "value_W": 1.0, "time": 0.0, "end": 1.0, "times": (0.0,), "values": (1.0,)}
_EVENT_BASES = {
    "R": {"kind": "droop", "unit": "SGa"}, "C": {"kind": "droop", "unit": "SCa"},
    "channel": {"kind": "shed", "value": 1.0}, "value": {"kind": "shed"},
}


def _builder(table: str, attr: str, tmp_path: Path):
    """A function of the probed value that builds (and so validates) the table's object."""
    if table == "scenario":
        base = paper_scenario()
        return lambda v: replace(base, **{attr: v})
    if table == "simulation":
        extra = {"t_final": 60.0} if attr == "t_s" else {}
        return lambda v: SimulationSettings(**{**extra, attr: v})
    if table == "nmpc":
        return lambda v: NMPCSettings(**{attr: v})
    if table == "uncertainty":
        return lambda v: UncertaintySettings(**{attr: v})
    if table == "measurement":
        return lambda v: MeasurementSettings(**{attr: v})
    if table == "estimation":
        return lambda v: EstimationSettings(**{attr: v})
    if table == "plant":
        return lambda v: PlantSettings(**{"fmu": "ship.fmu", attr: v})
    if table == "grid":
        return lambda v: Grid(units=paper_grid().units, **{attr: v})
    if table == "grid.units":
        base = {"name": "U", "kind": "generator", "R": 0.1, "L": 0.001,
                **_UNIT_BASES.get(attr, {})}
        if attr == "kind":  # a supercapacitor needs its C
            return lambda v: Unit(**{**base, "kind": v,
                                     "C": 5.0 if v == "supercapacitor" else None})
        return lambda v: Unit(**{**base, attr: v})
    if table == "grid.buses":
        return lambda v: Bus(**{"name": "B", "C": 1e-3, attr: v})
    if table == "grid.lines":
        return lambda v: Line(**{"name": "L", "src": "A", "dst": "B", "R": 1e-3, "L": 1e-5,
                                 attr: v})
    if table == "profile":
        csv = tmp_path / "loads.csv"
        csv.write_text("t,P_CPL,P_PPL\n0,1e6,0\n1,2e6,0\n")
        return lambda v: LoadProfile.from_dict({"csv": str(csv), attr: v})
    if table == "profile.columns":
        return lambda v: Column(**{"kind": "cpl", attr: v})
    if table.startswith("signal "):
        cls = SIGNAL_KINDS[table.removeprefix("signal ")]
        base = {k: v for k, v in _SIGNAL_BASE.items() if k in cls.__dataclass_fields__}
        return lambda v: cls(**{**base, attr: v})
    if table == "events":
        base = {"kind": "trip", "time": 1.0, "unit": "SGa", **_EVENT_BASES.get(attr, {})}
        if attr == "kind":  # each kind with the fields it needs
            needs = {"droop": {"R": 0.1}, "shed": {"value": 1.0}, "breaker": {"line": "XT1"}}
            return lambda v: Event(**{**base, "kind": v, **needs.get(v, {})})
        return lambda v: Event(**{**base, attr: v})
    raise AssertionError(f"no builder for table {table!r}")


_BASE_OBJECTS = {"simulation": SimulationSettings(), "nmpc": NMPCSettings()}

# Ends that no valid object can take because of another field's rule (stated in the bounds'
# prose): soc_max − soc_min must exceed 2·SOC_TAPER, so soc_min = 1 and soc_max = 0 never fit.
_NO_INSIDE_PROBE = {("grid.units", "soc_min", "hi"), ("grid.units", "soc_max", "lo")}


def _probes():
    for name, (_, rows) in ref.tables().items():
        for r in rows:
            if r.parsed is not None:
                yield pytest.param(name, r, id=f"{name}.{r.key}")


def _rejects(build, value, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        build(value)
    assert re.search(rf"\b{re.escape(key)}\b", str(err.value)), (
        f"{value!r} was refused, but the message does not name {key!r}: {err.value}")


@pytest.mark.parametrize("table,row", list(_probes()))
def test_documented_bounds_are_enforced(table, row, tmp_path):
    build = _builder(table, row.attr, tmp_path)
    b = row.parsed
    if isinstance(b, Choice):
        for v in b.values:
            build(v)
        _rejects(build, "not-one-of-them", row.attr)
        return
    base = _BASE_OBJECTS.get(table)
    for side, end, closed in (("lo", b.lo, b.lo_closed), ("hi", b.hi, b.hi_closed)):
        if isinstance(end, str):
            end = getattr(base, end)
        if math.isinf(end):
            continue
        sign = -1 if side == "lo" else 1
        delta = 1 if b.integer else max(abs(end) * 1e-6, 1e-12)
        if b.integer:
            end = int(end)
        _rejects(build, end + sign * delta, row.attr)
        if not closed:
            _rejects(build, end, row.attr)
        elif (table, row.attr, side) not in _NO_INSIDE_PROBE:
            build(end)
    if b.integer:
        _rejects(build, 1.5 if b.lo <= 1.5 <= b.hi else b.lo + 0.5, row.attr)
    if "or inf" in row.bounds:
        build(math.inf)


def test_bounds_are_written_in_every_form():
    assert Interval(0.0, 60.0, False, True).text() == "(0, 60]"
    assert Interval(2, 1000, integer=True).text() == "integer in [2, 1000]"
    assert Interval(0.0, "t_s").text() == "[0, t_s]"
    assert Interval(-100.0, math.inf, False, False).text() == "(-100, ∞)"
    assert Interval(1e-14, 1e-8).text() == "[1e-14, 1e-8]"
    assert Interval(0.0, 1e3, False).text() == "(0, 1e3]"
    assert Interval().text() == "any finite number"
    assert Choice(("a", "b")).text() == 'one of "a", "b"'
    assert Choice((True, False)).text() == "true or false"
    rating = FieldSchema(bounds=Interval(0.0, 1e6, False), infinite="no rating", note="prose")
    assert rating.bounds_text() == "(0, 1e6]; or inf, no rating; prose"


def test_docstring_entries_are_parsed():
    doc = """Summary.

    Parameters
    ----------
    a, b : str
        First line,
        second line.
    c
        Plain.

    Returns
    -------
    d
        Not a field.
    """
    e = ref.parse_entries(doc)
    assert set(e) == {"a", "b", "c"}
    assert e["a"].type == "str"
    assert e["a"].description == "First line, second line."


def test_no_docstring_states_a_unit_bounds_or_default_as_a_tag():
    """Units, bounds and defaults are the fields' schemas (shipgrid.schema), which hold under
    ``python -OO``; a docstring says them in words only."""
    tag = re.compile(r"^\s+(Unit|Bounds|Default): ")
    found = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}"
             for p in sorted((ROOT / "src").rglob("*.py"))
             for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
             if tag.match(line)]
    assert not found, "\n".join(found)


def test_paper_profile_on_the_model_page_is_the_code():
    """docs/model.md states the reconstructed load profile; it must be the built-in one."""
    page = (DOCS / "model.md").read_text(encoding="utf-8")
    prof = paper_profile()
    for t, cpl in ((0.0, 18), (8.0, 24), (16.0, 20)):
        assert prof.loads(t)[0] == cpl * 1e6
        assert f"{cpl} MW" in page
    assert prof.breakpoints(0, 20) == (4.0, 6.0, 8.0, 12.0, 12.25, 12.5, 12.75, 13.0, 13.25,
                                       13.5, 13.75, 16.0)
    assert "12.0–12.25, 12.5–12.75, 13.0–13.25, 13.5–13.75 s" in page


# ---- docs/outputs.md -----------------------------------------------------------------------
def _documented(section: int) -> dict[str, str]:
    """Key (first cell, in backticks) → the rest of its row, for the tables of section
    ``section`` of docs/outputs.md."""
    page = (DOCS / "outputs.md").read_text(encoding="utf-8")
    parts = re.split(r"^## (\d+)\. .*$", page, flags=re.M)
    body = dict(zip(parts[1::2], parts[2::2], strict=True))[str(section)]
    return {m.group(1): m.group(2) for m in re.finditer(r"^\| `([^`]+)` \|(.*)$", body, re.M)}


@pytest.fixture(scope="module")
def run_folders(tmp_path_factory):
    """Short runs that between them write every kind of key and column: the paper scenario
    to just past its first load event under droop, the generator trip under CS-I,
    ``paper-limits`` (ratings, ramps, state of charge) with measurement noise (the
    degradation table), and the paper's first second under CS-I with an EKF (the estimation
    table, ``estimation.csv``)."""
    from shipgrid.scenario import paper_limits_scenario, paper_sg_trip_scenario
    from shipgrid.studies.run import run_scenario

    out = tmp_path_factory.mktemp("runs")
    paper = replace(paper_scenario(), simulation=SimulationSettings(t_final=5.0))
    trip = replace(paper_sg_trip_scenario(), simulation=SimulationSettings(t_final=10.5))
    limits = replace(paper_limits_scenario(), simulation=SimulationSettings(t_final=1.0),
                     uncertainty=UncertaintySettings(noise_V=1.0, noise_A=1.0))
    split = replace(two_zone_scenario(), simulation=SimulationSettings(t_final=3.0), events=(
        Event(kind="trip", time=1.0, unit="B1"),
        *(Event(kind="breaker", time=2.0, line=ln) for ln in ("XT1", "LS"))))
    estimated = replace(paper_scenario().with_controller("nmpc-central"),
                        simulation=SimulationSettings(t_final=1.0),
                        estimation=EstimationSettings(estimator="ekf"))
    folders = {}
    for name, scenario in (("primary", paper), ("cs1", trip.with_controller("nmpc-central")),
                           ("limits", limits), ("network", split), ("estimated", estimated)):
        run = run_scenario(scenario)
        assert run.result.complete, run.result.message
        folders[name] = (run.write(out / name), scenario)
    return folders


def _sub_keys(value) -> set[str]:
    """The keys of a nested metric: of a dict, of the dicts it holds, of the dicts a list
    holds."""
    keys: set[str] = set()
    items = value if isinstance(value, list) else [value]
    for item in items:
        if isinstance(item, dict):
            keys |= set(item)
            for v in item.values():
                if isinstance(v, dict):
                    keys |= set(v)
    return keys


def test_every_summary_key_is_documented(run_folders):
    import json

    documented = _documented(2)
    for folder, scenario in run_folders.values():
        summary = json.loads((folder / "summary.json").read_text())
        units = {u.name for u in scenario.grid.units} | set(scenario.grid.bus_names)
        for key, value in summary.items():
            assert key in documented, f"summary.json key {key!r} is not in docs/outputs.md §2"
            if key == "config":  # the scenario itself, documented in docs/scenarios.md
                continue
            for sub in _sub_keys(value):
                if sub in units or set(sub.split("/")) <= units:  # per unit, per pair
                    continue
                assert f"`{sub}`" in documented[key], (
                    f"summary.json {key}.{sub} is not named in its row of docs/outputs.md §2")


def _pattern(column: str, grid: Grid) -> str:
    prefix, _, name = column.rpartition("_")
    for kind, names in (("unit", [u.name for u in grid.units]), ("bus", grid.bus_names),
                        ("line", [ln.name for ln in grid.lines])):
        if name in names and grid.is_network | (kind == "unit"):
            return f"{prefix}_<{kind}>"
    return column


def test_every_csv_column_is_documented(run_folders):
    import csv

    series, steps, estimates = _documented(3), _documented(4), _documented(7)
    seen_solver = seen_estimates = False
    for folder, scenario in run_folders.values():
        with (folder / "timeseries.csv").open() as fh:
            for col in next(csv.reader(fh)):
                assert _pattern(col, scenario.grid) in series, (
                    f"timeseries.csv column {col!r} is not in docs/outputs.md §3")
        if (folder / "solver.csv").exists():
            seen_solver = True
            with (folder / "solver.csv").open() as fh:
                for col in next(csv.reader(fh)):
                    assert col in steps, f"solver.csv column {col!r} is not in docs/outputs.md §4"
        if (folder / "estimation.csv").exists():
            seen_estimates = True
            states = GridModel(scenario.grid).state_names
            with (folder / "estimation.csv").open() as fh:
                for col in next(csv.reader(fh)):
                    base, est, _ = col.partition("_est")
                    key = ("<state>" if base in states else
                           "P_load_<bus>" if base.startswith("P_load_") else base) + est
                    assert key in estimates, (
                        f"estimation.csv column {col!r} is not in docs/outputs.md §7")
    assert seen_solver and seen_estimates


# ---- the project stands on its own ---------------------------------------------------------
_OUTSIDE = re.compile(r"\bSPEC\b|\bSTYLE §|\b(?i:issue) #?\d+|/work/shared|shared/paper")
"""References to material outside the repository: the background specification, the house
style notes, issue numbers, the shared folder."""


def _text_files():
    """The repository's text: the package, the pages, the examples, the tests, the benchmarks
    (their recorded results too) and the README."""
    for folder in ("src", "docs", "examples", "tests", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*")):
            if (path.is_file() and path.suffix in (".py", ".md", ".toml", ".txt", ".html")
                    and not any(p.endswith(".egg-info") or p == "__pycache__"
                                for p in path.parts)):
                yield path
    yield ROOT / "README.md"


def test_no_references_outside_the_repository():
    found = []
    for path in _text_files():
        if path == Path(__file__):  # this file names the patterns themselves
            continue
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if _OUTSIDE.search(line):
                found.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not found, ("refer to docs/model.md, docs/nmpc.md, docs/scenarios.md or "
                       "docs/outputs.md instead:\n" + "\n".join(found))


_SECTION_REF = re.compile(r"(?:docs/|\[)(\w+)\.md(?:\]\(\1\.md\))?"
                          r"((?:,? (?:and )?§\d+(?:\.\d+)?(?:–§\d+(?:\.\d+)?)?)+)")
"""A reference to sections of a page: "docs/model.md §3, §5.1" or "[model.md](model.md) §3"."""


def _has_section(page: str, ref: str) -> bool:
    """Whether ``page`` has section ``ref`` ("3", "5.1"): a heading ``## 3.`` / ``### 5.1``,
    or item ``4.`` of the numbered list of section 10 for "10.4"."""
    if re.search(rf"^#+ {re.escape(ref)}[. ]", page, re.M):
        return True
    major, _, minor = ref.partition(".")
    parts = re.split(r"^## (\d+)\. .*$", page, flags=re.M)
    body = dict(zip(parts[1::2], parts[2::2], strict=True)).get(major, "")
    return bool(minor) and re.search(rf"^{minor}\. ", body, re.M) is not None


def test_section_references_exist():
    """Every "docs/model.md §3" (or "[model.md](model.md) §3") in the code, the tests, the
    benchmarks, the README and the pages names a page and a section of it that exist."""
    pages = {p.stem: p.read_text(encoding="utf-8") for p in DOCS.glob("*.md")}
    bad = []
    for path in _text_files():
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for m in _SECTION_REF.finditer(line):
                for section in re.findall(r"§(\d+(?:\.\d+)?)", m.group(2)):
                    if not _has_section(pages.get(m.group(1), ""), section):
                        bad.append(f"{path.relative_to(ROOT)}:{n}: {m.group(0)} (§{section})")
    assert not bad, "references to sections that do not exist:\n" + "\n".join(bad)


_PATH = re.compile(r"(?<![\w./-])((?:docs|benchmarks|examples|tests|src)/[\w./-]*[\w/])")
"""A path in the repository, from one of its folders: ``docs/model.md``, ``tests/data/``."""

_WRITTEN = {"tests/artifacts/"}
"""Paths the tests write as they run (the browser tests' screenshots), not in the tree."""


def test_named_paths_exist():
    """Every path in the repository that the code, the tests, the benchmarks, the README or
    the pages name (``docs/outputs.md``, ``benchmarks/RESULTS.md``) exists."""
    missing = []
    for path in _text_files():
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            missing += [f"{path.relative_to(ROOT)}:{n}: {m}" for m in _PATH.findall(line)
                        if m not in _WRITTEN and not (ROOT / m).exists()]
    assert not missing, "paths that do not exist:\n" + "\n".join(missing)
