"""The fields' schemas (shipgrid.schema): the validation they give, and a scenario written
with units under ``python -OO`` (no docstrings) read and run as without it."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import pytest

import shipgrid
from shipgrid.errors import ConfigError
from shipgrid.plant.paper import paper_grid
from shipgrid.scenario import paper_scenario
from shipgrid.schema import UNIT_MISTAKE, check_fields, described, flag, quantity, schemas
from shipgrid.settings import SimulationSettings
from shipgrid.units import field_units

SRC = Path(shipgrid.__file__).resolve().parents[1]


@dataclass(frozen=True, kw_only=True)
class _Example:
    """A settings dataclass of every kind of schema."""

    t_s: float = quantity(0.1, unit="s", minimum=0.0, strict=True, maximum=1.0)
    dt: float = quantity(0.0, unit="s", minimum=0.0, maximum="t_s", why="or 0 for none")
    P: float = quantity(math.inf, unit="W", minimum=0.0, strict=True, maximum=1e6,
                        why=UNIT_MISTAKE, infinite="no rating")
    n: int = quantity(1, minimum=1, integer=True)
    on: bool = flag(True)
    delay: float | None = quantity(None, unit="s", minimum=0.0)
    name: str = described("", note="an identifier")

    def __post_init__(self) -> None:
        check_fields(self, lambda name: f"example.{name}")


@pytest.mark.parametrize("kw,message", [
    ({"t_s": 0.0}, "example.t_s must be a number > 0 s, got 0.0"),
    ({"t_s": 2.0}, "example.t_s must be ≤ 1 s, got 2.0"),
    ({"dt": 0.2}, "example.dt must be ≤ t_s = 0.1 s (or 0 for none), got 0.2"),
    ({"P": 2e6}, f"example.P must be ≤ 1e6 W ({UNIT_MISTAKE}), got 2000000.0"),
    ({"n": 1.5}, "example.n must be an integer >= 1, got 1.5"),
    ({"on": 1}, "example.on must be true or false, got 1"),
    ({"delay": -1.0}, "example.delay must be a number >= 0 s, got -1.0"),
    ({"t_s": "1"}, "example.t_s must be a number > 0 s, got '1'"),
])
def test_a_value_out_of_its_schema_is_refused_naming_the_field(kw, message) -> None:
    with pytest.raises(ConfigError) as err:
        _Example(**kw)
    assert str(err.value) == message


def test_what_a_schema_accepts_is_kept_as_a_number() -> None:
    e = _Example(t_s=1, P=math.inf, n=3, delay=None)
    assert e.t_s == 1.0
    assert type(e.t_s) is float
    assert e.P == math.inf
    assert e.n == 3
    assert e.delay is None
    assert e.name == ""
    assert set(schemas(_Example)) == {"t_s", "dt", "P", "n", "on", "delay", "name"}
    assert field_units(_Example) == {"t_s": "s", "dt": "s", "P": "W", "delay": "s"}


def test_the_units_are_data() -> None:
    assert field_units(SimulationSettings)["t_s"] == "s"
    assert schemas(type(paper_grid().units[0]))["L"].unit == "H"


def _scenario_file(tmp_path: Path) -> Path:
    """``paper`` under droop, 1 s, written with engineering units (``L = "1 mH"``)."""
    sc = replace(paper_scenario(), simulation=SimulationSettings(t_final=1.0))
    path = tmp_path / "paper-eng.toml"
    path.write_text(sc.to_toml(units="eng"), encoding="utf-8")
    assert 'L = "1 mH"' in path.read_text(encoding="utf-8")
    return path


def _run(flags: list[str], scenario: Path, out: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(SRC), "SHIPGRID_SKIP_BROWSER": "1"}
    return subprocess.run([sys.executable, *flags, "-m", "shipgrid", "run", str(scenario),
                           "--quiet", "--out", str(out)], env=env, capture_output=True,
                          text=True, timeout=300, check=False)


@pytest.mark.slow
def test_a_scenario_with_units_runs_the_same_under_python_OO(tmp_path: Path) -> None:
    """``-OO`` strips the docstrings; units and bounds are the schemas', so the file loads,
    validates and runs to the same trajectory."""
    scenario = _scenario_file(tmp_path)
    runs = {flags: _run(list(flags), scenario, tmp_path / ("OO" if flags else "plain"))
            for flags in ((), ("-OO",))}
    for flags, proc in runs.items():
        assert proc.returncode == 0, (flags, proc.stderr)
    plain = (tmp_path / "plain" / "timeseries.csv").read_bytes()
    assert plain == (tmp_path / "OO" / "timeseries.csv").read_bytes()


@pytest.mark.slow
def test_a_bound_holds_under_python_OO(tmp_path: Path) -> None:
    scenario = _scenario_file(tmp_path)
    text = scenario.read_text(encoding="utf-8").replace('L = "1 mH"', 'L = "-1 mH"', 1)
    scenario.write_text(text, encoding="utf-8")
    proc = _run(["-OO"], scenario, tmp_path / "out")
    assert proc.returncode == 2
    assert 'L of unit SGa must be a number > 0 H, got -0.001 (written "-1 mH")' in proc.stderr
