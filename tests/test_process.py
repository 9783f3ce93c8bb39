"""``shipgrid run`` as a process: what it imports, and the shortcuts its outputs take.

The command line imports the plotting, network and SciPy libraries only where a command
uses them (a check of the import graph in a fresh interpreter, not of any timing); the run
folder's CSV files are written without pandas and the report's zoomable figures are built
as plain dicts without plotly's graph objects — each the same as the slow route gives; a
controller prepared for the plant models ahead builds its own problem once; a pulse train's
loads need no Pulse per pulse; a command's exit spares the cycle collector; and the bench's
``process`` part states its goal from what it measured.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

import shipgrid
import shipgrid as sg
from shipgrid.controllers.base import StepStats, StepStatus, prepared
from shipgrid.output import write_columns, write_frame
from shipgrid.plant.signals import Pulse, PulseTrain

HEAVY = ("asyncua", "matplotlib", "plotly", "scipy", "pandas")
"""Libraries that ``import shipgrid`` and the command line's parser must not load."""


def _python(code: str) -> str:
    """What ``code`` prints, run in a fresh Python on this package."""
    src = str(Path(shipgrid.__file__).resolve().parents[1])
    path = [src, *filter(None, [os.environ.get("PYTHONPATH")])]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(path)}, check=True)
    return out.stdout


def _loaded_after(*stages: str) -> list[set[str]]:
    """The packages of :data:`HEAVY` loaded after each of ``stages`` (code run one after the
    other in one fresh Python)."""
    show = f"print(' '.join(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r})))"
    probe = "\n".join(["import sys", *(f"{code}\n{show}" for code in stages)])
    return [set(line.split()) for line in _python(probe).splitlines()]


def test_import_and_parser_load_no_plotting_network_or_scipy_library():
    """``import shipgrid, shipgrid.cli`` and building the parser (every command's options)
    load none of asyncua (only serve and plant need it), matplotlib, plotly (the figures),
    SciPy (the linear MPC's discretisation) or pandas (``to_pandas``); the lazy public
    ``plot_run`` loads matplotlib when it is used."""
    parser, plot = _loaded_after("import shipgrid, shipgrid.cli\nshipgrid.cli.build_parser()",
                                 "shipgrid.plot_run")
    assert parser == set()
    assert plot == {"matplotlib"}


def test_a_command_leaves_its_objects_to_the_exit_not_to_the_collector():
    """After a command, the exit handlers freeze the collector's view (gc.freeze) instead
    of letting the shutdown scan every object for cycles."""
    out = _python("import atexit, gc, shipgrid.cli as cli\ncli.main(['scenario', 'list'])\n"
                  "atexit._run_exitfuncs()\nprint(gc.get_freeze_count() > 0)")
    assert out.split()[-1] == "True"


def test_the_public_api_is_whole():
    """Every name of ``__all__`` resolves (the lazy ones too) and ``dir`` lists them."""
    from shipgrid.controllers.linear_mpc import LinearMPC
    from shipgrid.plots.run import plot_run
    from shipgrid.report.pages import write_run_report

    assert all(hasattr(sg, name) for name in sg.__all__)
    assert sg.plot_run is plot_run
    assert sg.LinearMPC is LinearMPC
    assert {"plot_run", "LinearMPC"} <= set(dir(sg))
    assert shipgrid.report.write_run_report is write_run_report
    with pytest.raises(AttributeError, match="no_such_name"):
        _ = sg.no_such_name


# ---- the CSV files, without pandas ------------------------------------------------------
def _frame_bytes(tmp_path: Path, columns: dict[str, Any]) -> tuple[bytes, bytes]:
    write_columns(tmp_path / "fast.csv", columns)
    write_frame(tmp_path / "pandas.csv", pd.DataFrame(columns))
    return (tmp_path / "fast.csv").read_bytes(), (tmp_path / "pandas.csv").read_bytes()


def test_columns_are_written_as_pandas_writes_them(tmp_path):
    """The same bytes as pandas' ``to_csv`` (``%.10g``, NaN empty), awkward values and
    header names included."""
    rng = np.random.default_rng(1)
    columns = {
        "t": np.arange(6) * 0.05,
        "Vo": 6000 + rng.normal(size=6),
        'odd, "name"': np.array([np.nan, np.inf, -np.inf, -0.0, 1e-300, 1.23456789012345e20]),
        "dV_SGa": np.array([1.0, 2.5, np.nan, 3.0, np.nan, np.nan]),
        "P": rng.normal(size=6) * 1e7,
    }
    fast, slow = _frame_bytes(tmp_path, columns)
    assert fast == slow
    empty = {name: np.zeros(0) for name in columns}
    write_columns(tmp_path / "empty.csv", empty)
    write_frame(tmp_path / "empty_pandas.csv", pd.DataFrame(columns=list(columns)))
    assert (tmp_path / "empty.csv").read_bytes() == (tmp_path / "empty_pandas.csv").read_bytes()


@pytest.fixture(scope="module")
def short_run() -> sg.Run:
    """One second of the paper's ship under droop, with a dense output."""
    sc = sg.paper_scenario()
    sc = replace(sc, simulation=replace(sc.simulation, t_final=1.0, dense_dt=0.01))
    return sg.run_scenario(sc.with_controller("primary"))


def test_run_folder_csvs_are_those_of_the_dataframes(short_run, tmp_path):
    r = short_run.result
    assert _frame_bytes(tmp_path, r.columns())[0] == _frame_bytes(tmp_path, dict(
        r.to_pandas()))[1]
    short_run.write(tmp_path / "run")
    write_frame(tmp_path / "ts.csv", r.to_pandas())
    write_frame(tmp_path / "dense.csv", r.dense_frame())
    assert (tmp_path / "run" / "timeseries.csv").read_bytes() == (tmp_path / "ts.csv").read_bytes()
    assert (tmp_path / "run" / "dense.csv").read_bytes() == (tmp_path / "dense.csv").read_bytes()


# ---- the zoomable figures, without plotly's graph objects --------------------------------
def _with_solver_stats(result: sg.SimulationResult) -> sg.SimulationResult:
    """``result`` with made-up solver statistics, one step a fallback."""
    stats = [StepStats(iterations=1 + k % 3, solve_time=1e-4 * (1 + k % 5))
             for k in range(result.n_steps)]
    stats[3] = replace(stats[3], status=StepStatus.FALLBACK_SHIFT)
    return replace(result, stats=tuple(stats))


def test_figure_dicts_are_what_plotlys_graph_objects_hold(short_run):
    """Validating each figure dict through ``plotly.graph_objects.Figure`` refuses nothing
    and changes nothing: the page embeds what the graph objects would have written."""
    from plotly.graph_objects import Figure
    from plotly.io.json import to_json_plotly

    from shipgrid.plots.interactive import (
        load_figure,
        powers_figure,
        ratings_figure,
        solver_figure,
        voltage_figure,
    )

    solved = _with_solver_stats(short_run.result)
    two = {"primary": short_run.result, "nmpc-central": solved}
    limited = sg.run_scenario(replace(sg.load_scenario("paper-limits"), simulation=replace(
        sg.load_scenario("paper-limits").simulation, t_final=0.2)))
    specs = [voltage_figure({"primary": short_run.result}, [0.5]), voltage_figure(two),
             powers_figure(two, [0.5]), solver_figure(two),
             load_figure(sg.paper_profile(), 20.0), ratings_figure(limited.result)]
    assert solver_figure({"primary": short_run.result}) is None
    for spec in specs:
        assert spec is not None
        assert json.loads(to_json_plotly(Figure(spec).to_dict())) == json.loads(
            to_json_plotly(spec))


@pytest.mark.parametrize("rows,spacing,heights,titles", [
    (2, 0.06, [0.62, 0.38], ()),              # the voltage figure
    (2, 0.08, None, ()),                      # the solver figure
    (1, 0.08, None, ("droop",)),              # the powers figure of one run
    (3, 0.08 / 3, None, ("droop", "CS-I", "CS-II"))])  # ... and of three
def test_the_stacked_layout_is_plotlys_make_subplots(rows, spacing, heights, titles):
    """The panels' axes, domains and titles are what plotly's own ``make_subplots`` lays out
    for the same arguments (the reference: the library whose layout the dicts stand in for)."""
    from plotly.subplots import make_subplots

    from shipgrid.plots.interactive import _stacked_layout

    ref = make_subplots(rows=rows, cols=1, shared_xaxes=True, vertical_spacing=spacing,
                        row_heights=heights, subplot_titles=list(titles) or None)
    expected = {k: v for k, v in ref.to_plotly_json()["layout"].items() if k != "template"}
    assert json.loads(json.dumps(_stacked_layout(rows, spacing, heights, titles))) == \
        json.loads(json.dumps(expected))


# ---- a controller prepared for the models ahead ---------------------------------------------
@dataclass(frozen=True)
class _Settings:
    prebuild: bool = True
    follow_plant: bool = True


@dataclass(frozen=True)
class _Controller:
    model: str
    settings: _Settings = _Settings()
    prepared: dict[str, Any] = field(default_factory=dict, compare=False)
    builds: list[str] = field(default_factory=list, compare=False)

    @cached_property
    def solver(self) -> object:
        self.builds.append(self.model)
        return object()


def test_a_prepared_controller_builds_its_own_problem_once():
    """The controller itself comes back, with the copies for the models ahead in its table:
    what it builds for its own model (asked of it by the run, then by its solver record) is
    built once."""
    c = _Controller("a")
    assert prepared(c, [], lambda x: x.solver) is c
    assert prepared(c, ["a"], lambda x: x.solver) is c
    out = prepared(c, ["b", "a"], lambda x: x.solver)
    assert out is c
    assert out.solver is c.solver
    assert set(out.prepared) == {"a", "b"}
    assert out.prepared["a"] is c
    assert out.prepared["b"].prepared is out.prepared
    assert sorted(c.builds) == ["a", "b"]


# ---- a pulse train, without a Pulse per pulse --------------------------------------------
def test_pulse_train_is_the_sum_of_its_pulses():
    train = PulseTrain(start=12.0, on=0.25, off=0.25, count=4, value_W=8e6)
    period = train.on + train.off
    pulses = [Pulse(start=train.start + n * period, duration=train.on, value_W=train.value_W)
              for n in range(train.count)]
    t = np.linspace(11.0, 15.0, 4001)
    assert np.array_equal(train.value(t), sum((p.value(t) for p in pulses), np.zeros_like(t)))
    assert train.breakpoints() == tuple(b for p in pulses for b in p.breakpoints())


# ---- the bench part that times the process -------------------------------------------------
def test_process_part_reports_its_goal_from_the_measurement():
    """The ``process`` part's table and goal line come from its measurement (a made-up one
    here: no timing is taken), judged on the median."""
    from shipgrid.bench.process import process_goal, process_markdown
    from shipgrid.bench.suite import PARTS, closer_goals

    clocks = {"build": 0.3, "plant": 0.4, "controller": 0.2, "loop": 0.7, "output": 0.1}
    res = {"command": "shipgrid run paper --controller nmpc-central --out DIR", "repeats": 3,
           "import": {"best_s": 0.3, "median_s": 0.35}, "run": {"best_s": 1.4, "median_s": 1.6},
           "breakdown_s": clocks}
    goal, measured, met = process_goal(res)
    assert "as a process ≤ 1.5 s" in goal
    assert "1.60 s median of 3" in measured
    assert not met
    assert process_goal({**res, "run": {"best_s": 1.2, "median_s": 1.3}})[2]
    assert (goal, measured, met) in closer_goals([], "sqp", None, None, res)
    text = "\n".join(process_markdown(res))
    assert "| the whole process | 1.40 | 1.60 |" in text
    assert "build 0.30 s" in text
    assert "process" in PARTS
