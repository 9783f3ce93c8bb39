"""A power engineer's workflow: quantities with units, --set, CSV load tables, sweep show."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from shipgrid.cli import main
from shipgrid.errors import ConfigError
from shipgrid.plant.profiles import LoadProfile
from shipgrid.scenario import BUILTIN_SCENARIOS, Scenario, load_scenario, paper_scenario
from shipgrid.studies.run import run_scenario
from shipgrid.studies.sweep import Sweep, builtin_sweeps, load_sweep
from shipgrid.units import engineering, quantity

ROOT = Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"


def _one_error_line(capsys, code: int, *needles: str) -> str:
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


# ---- quantities ----------------------------------------------------------------------------
@pytest.mark.parametrize("text, unit, si", [
    ("30 MW", "W", 30e6), ("0.4 mH", "H", 0.0004), ("12 kV", "V", 12000.0),
    ("250 ms", "s", 0.25), ("0.8 mH", "H", 0.0008), ("1 MWh", "J", 3.6e9),
    ("2 MW/s", "W/s", 2e6), ("10 mF", "F", 0.01), ("50 mΩ", "Ω", 0.05), ("4 %", "%", 4.0),
    ("1.5 kA", "A", 1500.0), ("3.6e9 J", "J", 3.6e9),
])
def test_quantity_is_the_exact_si_float(text, unit, si):
    assert quantity(text, unit, "x") == si  # equal, not approximately: the same float


def test_inf_and_nan_with_a_unit_reach_the_fields_own_check(tmp_path, capsys):
    """``"inf A"`` is the unlimited rating TOML's ``inf`` is; ``"nan Ω"`` is refused by the
    field's finiteness check, naming it, not as a string that is not a number."""
    assert quantity("inf A", "A", "x") == math.inf
    assert quantity("-Inf W", "W", "x") == -math.inf
    assert math.isnan(quantity("nan V", "V", "x"))
    sc = Scenario.from_dict({**paper_scenario().to_dict(), "grid": {
        **paper_scenario().to_dict()["grid"],
        "units": [{**u, "I_max": "inf A"} for u in paper_scenario().to_dict()["grid"]["units"]]}})
    assert all(u.I_max == math.inf for u in sc.grid.units)
    assert main(["run", "paper", "--quiet", "--out", str(tmp_path / "r"),
                 "--set", "grid.units[1].R=nan Ω"]) == 2
    assert "R of unit SGb must be finite, got nan" in capsys.readouterr().err


@pytest.mark.parametrize("si, unit, text", [
    (30e6, "W", "30 MW"), (0.0004, "H", "0.4 mH"), (6000.0, "V", "6 kV"), (0.05, "s", "50 ms"),
    (20.0, "s", "20 s"), (0.225, "Ω", "0.225 Ω"), (3.6e9, "J", "3.6 GJ"), (1500.0, "A", "1.5 kA"),
])
def test_engineering_form_reads_back_to_the_same_float(si, unit, text):
    assert engineering(si, unit) == text
    assert quantity(text, unit, "x") == si


@pytest.mark.parametrize("name", list(BUILTIN_SCENARIOS))
def test_engineering_toml_loads_to_the_same_scenario(name):
    s = load_scenario(name)
    text = s.to_toml("eng")
    kv = f'"{s.grid.V_ref / 1e3:g} kV"'
    assert kv in text
    assert "mH" in text
    assert Scenario.from_dict(tomllib.loads(text)) == s


def _short(scenario: Scenario, t_final: float = 0.5) -> dict:
    d = scenario.to_dict()
    d["simulation"]["t_final"] = t_final
    return d


def test_scenario_with_units_gives_results_identical_to_its_si_twin(tmp_path):
    si = _short(paper_scenario(), 1.0)
    eng = tomllib.loads(Scenario.from_dict(si).to_toml("eng"))
    eng["grid"]["units"][2]["L"] = "0.8 mH"           # written by hand, as an engineer would
    eng["profile"]["cpl"][0]["values"] = ["18 MW", "24 MW", "20 MW"]
    eng["simulation"]["t_final"] = "1000 ms"
    a, b = (run_scenario(Scenario.from_dict(d)) for d in (si, eng))
    assert Scenario.from_dict(eng) == Scenario.from_dict(si)
    assert a.result.n_steps == 20
    np.testing.assert_array_equal(a.result.x, b.result.x)
    np.testing.assert_array_equal(a.result.loads, b.result.loads)
    assert a.metrics["Vo_min"] == b.metrics["Vo_min"]


def test_wrong_dimension_is_one_line_and_exit_2(tmp_path, capsys):
    d = _short(paper_scenario())
    d["grid"]["units"][0]["L"] = "0.4 MW"
    path = tmp_path / "bad.toml"
    path.write_text(Scenario.from_dict(_short(paper_scenario())).to_toml().replace(
        'L = 0.001', 'L = "0.4 MW"', 1))
    _one_error_line(capsys, main(["run", str(path), "--out", str(tmp_path / "o")]),
                    "grid.units[0].L", "expected an inductance (H)", "'0.4 MW' (a power)")


def test_scenario_show_units_eng(capsys):
    assert main(["scenario", "show", "paper", "--units", "eng"]) == 0
    text = capsys.readouterr().out
    assert 'V_ref = "6 kV"' in text
    assert 't_s = "50 ms"' in text
    assert 'value = "8 MW"' in text
    assert Scenario.from_dict(tomllib.loads(text)) == paper_scenario()


# ---- a reused output folder ------------------------------------------------------------------
def test_a_run_into_a_used_folder_leaves_none_of_the_earlier_runs_files(tmp_path):
    """The NMPC run with dense output and a figure, then droop into the same folder: the
    folder holds the droop run only (no dense.csv, solver.csv or overview.png of the first,
    nor a temporary file a killed write left), and a file of the user's stays."""
    out = tmp_path / "run"
    assert main(["run", "paper", "--quiet", "--out", str(out), "--controller", "nmpc-central",
                 "--set", "simulation.t_final=0.5", "--dense-dt", "0.01", "--figures"]) in (0, 3)
    first = {p.name for p in out.iterdir()}
    assert {"dense.csv", "solver.csv", "overview.png"} <= first
    (out / ".solver.csv.x1y2.tmp").write_text("half a file")
    (out / "notes.txt").write_text("mine")
    assert main(["run", "paper", "--quiet", "--out", str(out),
                 "--set", "simulation.t_final=0.5"]) in (0, 3)
    assert {p.name for p in out.iterdir()} == {"timeseries.csv", "summary.json", "report.html",
                                               "excursions.json", "notes.txt"}
    assert json.loads((out / "summary.json").read_text())["controller"] == "primary"


@pytest.mark.parametrize("name", ["../x/y", "a/b", "a\\b", ".hidden", " ", "two\nlines"])
def test_a_scenario_name_that_would_leave_runs_is_refused(tmp_path, capsys, name):
    """The name makes the default output folder runs/<name>-<controller>: one that would
    climb out of it, or hide, is refused naming the key, and nothing is written."""
    path = tmp_path / "s.toml"
    data = paper_scenario().to_dict()
    data["name"] = name
    path.write_text(tomli_w.dumps(data))
    assert main(["run", "--quiet", str(path)]) == 2
    assert "error: " in capsys.readouterr().err
    with pytest.raises(ConfigError, match="name must be a non-empty line"):
        Scenario.from_dict(data)


# ---- --set ---------------------------------------------------------------------------------
def test_set_overrides_are_applied_and_recorded(tmp_path):
    out = tmp_path / "run"
    code = main(["run", "paper", "--quiet", "--out", str(out), "--set", "simulation.t_final=1",
                 "--set", "nmpc.Q=10", "--set", "profile.ppl[0].value=8.5 MW",
                 "--set", "grid.units[0].L=1.2 mH"])
    assert code in (0, 3)
    summary = json.loads((out / "summary.json").read_text())
    cfg = summary["config"]
    assert cfg["nmpc"]["Q"] == 10
    assert cfg["simulation"]["t_final"] == 1.0
    assert cfg["profile"]["ppl"][0]["value"] == 8.5e6
    assert cfg["grid"]["units"][0]["L"] == 0.0012
    assert len((out / "timeseries.csv").read_text().splitlines()) == 1 + 21


@pytest.mark.slow
def test_set_on_the_issues_command_runs_40_samples_with_q_10(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "paper", "--set", "simulation.t_final=2", "--set", "nmpc.Q=10",
                 "--controller", "nmpc-central", "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["nmpc"]["Q"] == 10
    assert summary["controller"] == "nmpc-central"
    assert len((out / "timeseries.csv").read_text().splitlines()) == 1 + 41  # k = 0 … 40


@pytest.mark.parametrize("command", ["run", "compare", "analyze", "reproduce"])
def test_unknown_set_path_is_one_line_with_a_hint(command, tmp_path, capsys):
    args = [command] + ([] if command == "reproduce" else ["paper"])
    code = main([*args, "--out", str(tmp_path / "o"), "--set", "nmpc.QQ=10"])
    _one_error_line(capsys, code, "--set", "'nmpc.QQ'", "did you mean 'nmpc.Q'?")
    assert not (tmp_path / "o").exists()


def test_set_needs_an_equals_sign(capsys):
    _one_error_line(capsys, main(["analyze", "paper", "--set", "nmpc.Q"]), "PATH=VALUE")


# ---- CSV load tables -----------------------------------------------------------------------
def test_spreadsheet_csv_with_three_channels_runs_and_the_pulse_stays_a_pulse():
    raw = (EXAMPLES / "loads.csv").read_bytes()
    assert raw.startswith(b"\xef\xbb\xbf")
    assert b";" in raw.splitlines()[0]
    scenario = load_scenario(str(EXAMPLES / "loads.toml"))
    assert len(scenario.profile.cpl) == 2
    assert len(scenario.profile.ppl) == 1
    run = run_scenario(scenario)
    assert run.result.complete
    assert run.result.n_steps == 80
    t, loads = run.result.t, run.result.loads
    ppl = loads[:, 1]
    assert set(np.unique(ppl)) == {0.0, 4e6}  # held: never between 0 and 4 MW
    on = (t >= 1.0) & (t < 1.2) | (t >= 2.0) & (t < 2.2) | (t >= 3.0) & (t < 3.2)
    np.testing.assert_array_equal(ppl, np.where(on, 4e6, 0.0))
    # the propulsion column ramps linearly from 12 MW at 1.2 s to 18 MW at 2 s; hotel 2.5 MW
    k = int(np.argmin(abs(t - 1.6)))
    assert loads[k, 0] == pytest.approx(15e6 + 2.5e6, rel=1e-12)


def _profile(tmp_path: Path, text: str, **table) -> LoadProfile:
    (tmp_path / "l.csv").write_text(text, encoding="utf-8")
    return LoadProfile.from_dict({"csv": "l.csv", **table}, base_dir=tmp_path)


def test_csv_units_in_header_and_decimal_comma(tmp_path):
    prof = _profile(tmp_path, "t [ms];P_CPL [MW];P_PPL [kW]\n0;1,5;0\n500;2;250\n")
    assert prof.cpl[0].times == (0.0, 0.5)
    assert prof.cpl[0].values == (1.5e6, 2e6)
    assert prof.ppl[0].values == (0.0, 250e3)


@pytest.mark.parametrize("text, values", [
    # the file's decimal comma (0,5) says how 9,500 reads: 9.5 kW
    ("t;P_CPL [kW];P_PPL\n0;0,5;0\n1;9,500;0\n", (500.0, 9500.0)),
    # a decimal point in a ';' file, said by 0.25: 9.500 kW is 9.5 kW
    ("t;P_CPL [kW];P_PPL\n0;0.25;0\n1;9.500;0\n", (250.0, 9500.0)),
    # no mark that could group thousands: 0.250 (a leading zero) and 12.5
    ("t;P_CPL;P_PPL\n0;0.250;0\n1;12.5;0\n", (0.25, 12.5)),
])
def test_csv_decimal_marks_read_one_way(tmp_path, text, values):
    assert _profile(tmp_path, text).cpl[0].values == pytest.approx(values, rel=1e-12)


@pytest.mark.parametrize("text, pattern", [
    # the spreadsheet of the report: decimal commas, and 9.500 (9 500) in a kW column
    ("t;P_CPL [kW];P_PPL\n0;0,5;0\n1;9.500;0\n",
     r"l.csv:3: column 'P_CPL \[kW\]': '9.500' reads as 9.5 \(a decimal point\) or as 9500 "
     r"\(a thousands separator\)"),
    ("t;P_CPL;P_PPL\n0;1.500;0\n", r"'1.500' reads as 1.5 .* or as 1500"),
    ("t;P_CPL;P_PPL\n0;0,5;0\n1;0.25;0\n",
     r"mixed decimal marks: '0,5' \(line 2, column 'P_CPL'\) has a decimal comma and '0.25' "
     r"\(line 3, column 'P_CPL'\) a decimal point"),
    ("t;P_CPL;P_PPL\n0;1.234.567;0\n", r"'1.234.567' has a thousands separator"),
    ("t;P_CPL;P_PPL\n0;1.234,5;0\n", r"'1.234,5' has a thousands separator"),
])
def test_csv_numbers_that_read_two_ways_are_refused(tmp_path, text, pattern):
    with pytest.raises(ConfigError, match=pattern):
        _profile(tmp_path, text)


@pytest.mark.parametrize("text, table, pattern", [
    ("t,P_CPL [ms],P_PPL\n0,1,0\n", {}, r"column 'P_CPL': expected a power \(W\), got 'ms' "
                                        r"\(a time\)"),
    ("t,P_prop\n0,1\n", {"columns": {"P_prp": {"kind": "cpl"}}},
     r"header column 'P_prop' has no \[profile.columns.P_prop\] table; did you mean 'P_prp'"),
    ("t,A,B\n0,1,0\n", {"columns": {"A": {"kind": "cpl"}}}, r"'B' has no"),
    ("t,A\n0,1\n", {"columns": {"A": {"kind": "cpu"}}},
     r"columns.A.kind must be one of \['cpl', 'ppl'\]"),
    ("t,A\n0,1\n", {"columns": {"A": {"kind": "cpl", "intrpolation": "hold"}}},
     r"did you mean 'interpolation'"),
])
def test_csv_column_errors(tmp_path, text, table, pattern):
    with pytest.raises(ConfigError, match=pattern):
        _profile(tmp_path, text, **table)


def test_a_columns_unknown_bus_is_named_by_its_key_in_the_file(tmp_path):
    """A CSV column on a bus the grid lacks: the message names ``profile.columns.<name>``,
    the key the user wrote, not the channel index it was read into."""
    d = _short(paper_scenario(), 1.0)
    (tmp_path / "l.csv").write_text("t,P_prop [MW],P_radar [MW]\n0,10,1\n1,10,1\n")
    d["profile"] = {"csv": "l.csv", "columns": {"P_prop": {"kind": "cpl"},
                                                "P_radar": {"kind": "ppl", "bus": "Z1"}}}
    with pytest.raises(ConfigError, match=r"^profile\.columns\.P_radar\.bus: the grid has one "
                                          r"bus"):
        Scenario.from_dict(d, base_dir=tmp_path)


def test_a_table_that_does_not_cover_the_run_is_refused_unless_extended(tmp_path):
    d = _short(paper_scenario(), 2.0)
    (tmp_path / "l.csv").write_text("t,P_CPL,P_PPL\n0,1e6,0\n1,2e6,0\n")
    d["profile"] = {"csv": "l.csv"}
    with pytest.raises(ConfigError, match=r"covers t = 0–1 s, the run 0–2 s.*extend"):
        Scenario.from_dict(d, base_dir=tmp_path)
    d["profile"]["extend"] = "hold"
    held = Scenario.from_dict(d, base_dir=tmp_path)
    assert held.profile.loads(1.5)[0] == 2e6


# ---- sweep show ----------------------------------------------------------------------------
@pytest.mark.parametrize("name", builtin_sweeps())
def test_sweep_show_prints_a_toml_that_sweep_accepts(name, capsys, tmp_path):
    assert main(["sweep", "show", name]) == 0
    text = capsys.readouterr().out
    path = tmp_path / f"{name}-mine.toml"
    path.write_text(text)
    mine, builtin = load_sweep(path), load_sweep(name)
    assert mine.fingerprint() == builtin.fingerprint()
    assert [c.key for c in mine.cells()] == [c.key for c in builtin.cells()]
    assert isinstance(Sweep.from_dict(tomllib.loads(text)), Sweep)


def test_sweep_show_needs_a_name(capsys):
    _one_error_line(capsys, main(["sweep", "show"]), "sweep show needs a NAME")

