"""Solver strategies: the names of ``nmpc.solver`` parse into them and back, their typed options
are those the paths always had, and what actually ran is on record (``auto`` resolved, a compiled
path that fell back without a compiler) in the controller and in summary.json."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import shipgrid as sg
from shipgrid.controllers import codegen
from shipgrid.controllers.allocation import Mode
from shipgrid.controllers.base import StepStatus
from shipgrid.controllers.linear_mpc import LinearMPC
from shipgrid.controllers.settings import SolverName
from shipgrid.controllers.solvers import (
    SOLVERS,
    STRATEGIES,
    Auto,
    Fatrop,
    GaussNewtonSQP,
    Ipopt,
    SolverRecord,
    chosen_strategy,
    parse_solver,
)
from shipgrid.errors import ConfigError
from shipgrid.metrics.lines import summary_lines
from shipgrid.settings import SimulationSettings, from_table, to_table

T_S = 0.05
GRID = sg.paper_grid()
MODEL = sg.GridModel(GRID)


def short(controller: str, solver: str = "auto") -> sg.Scenario:
    """The paper scenario for 0.5 s under ``controller`` and ``solver``."""
    sc = sg.paper_scenario().with_controller(controller)
    return replace(sc, simulation=SimulationSettings(t_final=0.5),
                   nmpc=replace(sc.nmpc, solver=solver))


@pytest.mark.parametrize("name", list(SOLVERS))
def test_every_name_round_trips(name: str) -> None:
    """Each name of ``nmpc.solver`` parses into a strategy whose name it is, and settings holding
    it write the same string to their TOML table and read it back."""
    strategy = parse_solver(name)
    assert strategy.name == name
    assert STRATEGIES[name] is strategy
    settings = sg.NMPCSettings(solver=name)
    assert chosen_strategy(settings) == strategy
    table = to_table(settings)
    assert table["solver"] == name
    assert from_table(sg.NMPCSettings, table, "nmpc") == settings


def test_the_accepted_names_are_the_named_strategies() -> None:
    """``nmpc.solver`` accepts the names of :class:`SolverName`: those of the strategies, in
    their order (docs/scenarios.md lists them in it)."""
    assert [n.value for n in SolverName] == list(STRATEGIES) == list(SOLVERS)


def test_the_names_are_the_typed_strategies() -> None:
    """The names stand for the strategies with the options the paths always had."""
    assert parse_solver("ipopt") == Ipopt(tol=1e-8, max_iter=200, compiled=False)
    assert parse_solver("fatrop-codegen") == Fatrop(tol=1e-8, max_iter=200, mu_init=1e-4,
                                                    compiled=True)
    assert parse_solver("sqp") == GaussNewtonSQP(max_iter=20, tol=1e-6)
    assert parse_solver("rti") == GaussNewtonSQP(max_iter=1)
    assert parse_solver("rti-codegen") == GaussNewtonSQP(max_iter=1, compiled=True)
    assert parse_solver("auto") == Auto()
    assert not parse_solver("rti").converged
    assert parse_solver("sqp").converged
    assert GaussNewtonSQP(max_iter=1, options={"nWSR": 1}).name == "rti"


@pytest.mark.parametrize("bad", ["fatropp", "IPOPT", "", 3, None])
def test_an_unknown_name_is_one_config_error(bad: object) -> None:
    """An unknown name is a ConfigError naming ``nmpc.solver``, every accepted name and the
    value given; from a scenario table as from the settings."""
    with pytest.raises(ConfigError) as err:
        sg.NMPCSettings(solver=bad)  # type: ignore[arg-type]
    text = str(err.value)
    assert text.startswith("nmpc.solver must be one of")
    assert repr(bad) in text
    assert all(repr(name) in text for name in SOLVERS)
    data = sg.paper_scenario().to_dict()
    data["nmpc"]["solver"] = bad
    with pytest.raises(ConfigError, match="nmpc.solver must be one of"):
        sg.Scenario.from_dict(data)
    with pytest.raises(ConfigError, match="^--solvers must be one of"):
        parse_solver(bad, "--solvers")


def test_auto_on_the_paper_cs1_records_the_sqp(tmp_path, monkeypatch) -> None:
    """``auto`` (the default) on the paper's CS-I with nothing cached: the record says it asked
    for auto and runs the converged SQP, uncompiled, because no compiled build is cached; it
    compiles nothing."""
    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path))
    c = sg.NMPC(MODEL, sg.NMPCSettings(), T_S, Mode.CENTRAL)
    rec = c.solver_record
    assert (rec.requested, rec.used, rec.compiled) == ("auto", "sqp", False)
    assert rec.fallback is not None
    assert "no compiled build cached" in rec.fallback
    assert isinstance(c.solver_strategy.resolve(c.ocp), GaussNewtonSQP)
    assert not any(tmp_path.rglob("*.so"))


@pytest.mark.slow  # compiles the condensing once
def test_auto_uses_the_cached_compiled_sqp(tmp_path, monkeypatch) -> None:
    """Once ``sqp-codegen`` has built its library, ``auto`` loads it (and compiles nothing
    more), and its step is the uncompiled SQP's to rounding."""
    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path))
    settings = sg.NMPCSettings(horizon=3)
    x, loads = MODEL.equilibrium(18e6), np.tile([18e6, 8e6], (3, 1))
    plain = sg.NMPC(MODEL, replace(settings, solver="sqp"), T_S, Mode.CENTRAL)
    built = sg.NMPC(MODEL, replace(settings, solver="sqp-codegen"), T_S, Mode.CENTRAL)
    assert built.solver_record.compiled
    libraries = sorted(tmp_path.rglob("*.so"))
    auto = sg.NMPC(MODEL, settings, T_S, Mode.CENTRAL)
    assert auto.solver_record == SolverRecord("auto", "sqp-codegen", True, None, "symbolic",
                                              "its condensed QP has 9 ≤ 80 variables")
    assert sorted(tmp_path.rglob("*.so")) == libraries
    w = [c.step(0.0, x, loads, c.start(GRID, x, 0.0)).memory.w for c in (plain, auto)]
    np.testing.assert_allclose(w[1], w[0], rtol=0, atol=1e-9)


def test_raw_options_are_added_to_the_strategy() -> None:
    """``solver_options`` go into the strategy's raw options; the typed field does the same: one
    fatrop iteration fails the cold-start solve (δV = 0 applied)."""
    s = sg.NMPCSettings(solver="fatrop")
    raw = sg.NMPC(MODEL, s, T_S, Mode.CENTRAL, {"fatrop.max_iter": 1})
    assert raw.solver_strategy == Fatrop(options={"fatrop.max_iter": 1})
    typed = sg.NMPC(MODEL, s, T_S, Mode.CENTRAL, strategy=Fatrop(max_iter=1))
    x = MODEL.equilibrium(18e6)
    loads = np.tile([18e6, 8e6], (10, 1))
    for c in (raw, typed):
        act = c.step(0.0, x, loads, c.start(GRID, x, 0.0))
        assert act.stats.status is StepStatus.FALLBACK_DROOP
        assert c.solver_record == SolverRecord("fatrop", "fatrop", False, None)


@pytest.mark.parametrize("path,plain", [("fatrop-codegen", "fatrop"), ("ipopt-codegen", "ipopt"),
                                        ("rti-codegen", "rti"), ("sqp-codegen", "sqp")])
def test_no_compiler_is_a_recorded_fallback(path: str, plain: str, tmp_path,
                                           monkeypatch) -> None:
    """Without a C compiler a compiled path runs uncompiled, and its record says which path runs
    and why."""
    monkeypatch.setattr(codegen, "compiler", lambda: None)
    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path))
    c = sg.NMPC(MODEL, sg.NMPCSettings(solver=path, horizon=3), T_S, Mode.CENTRAL)
    rec = c.solver_record
    assert (rec.requested, rec.used, rec.compiled) == (path, plain, False)
    assert rec.fallback is not None
    assert "no C compiler" in rec.fallback
    assert not any(tmp_path.rglob("*.so"))


def test_summary_json_carries_the_fallback(tmp_path, monkeypatch) -> None:
    """A run whose compiled path fell back completes, and its summary.json and the CLI's summary
    say which path ran and why."""
    monkeypatch.setattr(codegen, "compiler", lambda: None)
    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path / "cache"))
    run = sg.run_scenario(short("nmpc-central", "rti-codegen"))
    assert run.result.complete
    summary = json.loads((run.write(tmp_path / "run") / "summary.json").read_text())
    assert summary["solver"] == {"requested": "rti-codegen", "used": "rti", "compiled": False,
                                 "fallback": "no C compiler found (set CC, or install gcc)",
                                 "condensing": "symbolic", "reason": None}
    line = next(x for x in summary_lines(run.metrics, "nmpc-central") if "solver used" in x)
    assert "rti (for rti-codegen)" in line
    assert "no C compiler" in line


@pytest.mark.slow
def test_summary_solver_of_each_controller(tmp_path, monkeypatch) -> None:
    """The summary names the solver of the NMPC (auto resolved, with nothing cached) and of the
    linear MPC (its QP solver); null for a controller without one."""
    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path))
    assert sg.run_scenario(short("nmpc-central")).summary()["solver"] == {
        "requested": "auto", "used": "sqp", "compiled": False,
        "fallback": "no compiled build cached yet (the -codegen path compiles it once)",
        "condensing": "symbolic", "reason": "its condensed QP has 30 ≤ 80 variables"}
    assert sg.run_scenario(short("primary")).summary()["solver"] is None
    assert LinearMPC(MODEL, sg.NMPCSettings(), T_S).solver_record == SolverRecord(
        "qpoases", "qpoases", False)


def test_a_buffered_function_reads_and_writes_numpy_arrays_in_place() -> None:
    """Shared inputs are read and results written in place; a result of the wrong size or
    layout is refused, naming it (the structured condensing relies on both)."""
    import casadi as ca

    from shipgrid.controllers.evaluation import BufferedFunction

    x = ca.SX.sym("x", 3)
    f = ca.Function("f", [x], [ca.vertcat(2 * x, x[0] + x[2])], ["x"], ["y"])
    arg, out = np.array([1.0, 2.0, 3.0]), np.zeros((2, 2))
    call = BufferedFunction(f, shared={"x": arg}, results={"y": out})
    assert call()
    np.testing.assert_array_equal(out, [[2.0, 4.0], [6.0, 4.0]])
    arg[1] = -5.0  # read in place: no copy was taken
    assert call()
    np.testing.assert_array_equal(out.ravel(), [2.0, -10.0, 6.0, 4.0])
    with pytest.raises(ValueError, match="result 'y' has 3 entries"):
        BufferedFunction(f, results={"y": np.zeros(3)})
    with pytest.raises(ValueError, match="not contiguous"):
        BufferedFunction(f, results={"y": np.zeros((4, 2))[:, 0]})


def test_the_c_of_an_nlp_is_written_into_its_folder_as_casadi_writes_it(tmp_path,
                                                                        monkeypatch) -> None:
    """The source of an NLP solver's functions is CasADi's ``generate_dependencies`` output,
    byte for byte (so its library keeps its name in the cache), written into the folder named,
    with the working directory left as it was (other threads may rely on it)."""
    import casadi as ca

    from shipgrid.controllers.ocp import OCP

    ocp = OCP(MODEL, sg.NMPCSettings(horizon=3), T_S, Mode.CENTRAL)
    nlp = ca.nlpsol("nmpc", "ipopt", ocp.nlp, {"expand": True, "print_time": False})
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    monkeypatch.chdir(here)
    nlp.generate_dependencies("nlp.c")
    assert codegen._write((nlp,), there) == (here / "nlp.c").read_bytes()
    assert [p.name for p in there.iterdir()] == ["nlp.c"]
    assert [p.name for p in here.iterdir()] == ["nlp.c"]


def test_a_default_path_does_not_compile_beyond_its_first_run_budget(tmp_path,
                                                                     monkeypatch) -> None:
    """``auto`` on a network compiles the structured condensing on a first run only while
    its source is within the budget: four-zone as one problem (≈ 1.1 MB, 6–11 s of
    compile) runs in CasADi's virtual machine from an empty cache and the record says why;
    its estimated source lies between the budget and the limit the -codegen paths keep.
    (That ``auto`` loads a build a -codegen run cached is
    ``test_auto_uses_the_cached_compiled_sqp``'s.)"""
    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path))
    from shipgrid.scenario import four_zone_scenario

    sc = four_zone_scenario()
    model = sg.GridModel(sc.grid)
    auto = sg.NMPC(model, replace(sc.nmpc, horizon=2), T_S, Mode.CENTRAL)
    rec = auto.solver_record
    assert (rec.used, rec.compiled) == ("sqp", False)
    assert rec.fallback is not None and "more than the 0.8 MB a first run compiles" in rec.fallback
    estimate = codegen._estimated_bytes((auto.solver._prepare.function,))
    assert codegen.FIRST_RUN_BYTES < estimate < codegen.MAX_SOURCE_BYTES


def test_the_size_estimate_sees_inside_a_mapped_function() -> None:
    """A map's code is its function's, once: the estimate of the mapped stage function is
    the function's own (plus the map's few nodes), not the map's handful of nodes alone."""
    import casadi as ca

    x = ca.SX.sym("x", 4)
    inner = ca.Function("f", [x], [ca.sin(x) * ca.cos(x) + x ** 3])
    mapped = inner.map("m", "serial", 20, [], [])
    own, seen = codegen._estimated_bytes((inner,)), codegen._estimated_bytes((mapped,))
    assert own <= seen <= own + codegen.BYTES_PER_INSTRUCTION * 10
