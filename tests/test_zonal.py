"""The notional zonal ship of any size (docs/model.md §11.5), its command, and honest timing.

The references: the hand-written network of ``test_network.NetworkPlant`` (Kirchhoff's and
Ohm's laws from the grid description, solved and integrated by SciPy), the construction
rules of docs/model.md §11.5 counted by hand, and exact power laws for the fitted exponents.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from unittest.mock import patch

import numpy as np
import pytest
from matplotlib.axes import Axes
from scipy.optimize import root
from test_network import NetworkPlant, _bus_loads, reintegration_errors

import shipgrid as sg
from shipgrid.bench.scale import (
    exponents,
    fitted_exponent,
    scale_figure,
    scale_goals,
    scale_markdown,
)
from shipgrid.cli import main
from shipgrid.controllers import codegen
from shipgrid.controllers.allocation import Mode
from shipgrid.controllers.ocp import OCP
from shipgrid.controllers.solvers import AUTO_STRUCTURED_SQP, Auto
from shipgrid.errors import ConfigError
from shipgrid.plant.model import GridModel
from shipgrid.plant.zonal import P_ATG, P_MTG, zonal_grid, zonal_profile
from shipgrid.scenario import Scenario, four_zone_scenario, load_scenario, zonal_scenario
from shipgrid.studies.analysis import analyze


# ---- construction ---------------------------------------------------------------------------
@pytest.mark.parametrize("zones", [1, 2, 3, 4, 7])
@pytest.mark.parametrize("per_zone", [1, 2])
def test_the_zonal_ship_is_built_as_documented(zones, per_zone):
    g = zonal_grid(zones, per_zone)
    assert len(g.buses) == per_zone * zones
    # a ring: a cross-tie per zone and two runs between zones; a chain: one run between zones
    lines = zones + 2 * (zones - 1) if per_zone == 2 else zones - 1
    assert len(g.lines) == lines
    # two main and two auxiliary generators, a battery and a supercapacitor per zone
    kinds = [u.kind.value for u in g.units]
    assert kinds.count("generator") == 4
    assert kinds.count("battery") == zones
    assert kinds.count("supercapacitor") == zones
    ratings = sorted(u.I_max * g.V_ref for u in g.units if u.kind.value == "generator")
    assert ratings == pytest.approx([P_ATG, P_ATG, P_MTG, P_MTG])
    buses = {b.name for b in g.buses}
    assert all(u.bus in buses for u in g.units)
    # the same ship at every size: the loads at every instant sum to the same total
    t = np.array([0.0, 3.2, 7.0, 13.0, 16.1])
    total = zonal_profile(zones, per_zone).loads(t, g).sum(axis=1)
    ref_grid = zonal_grid(4)
    np.testing.assert_allclose(total, zonal_profile(4).loads(t, ref_grid).sum(axis=1))


def test_four_zone_is_the_four_zone_construction_and_splits_into_two_islands():
    sc = load_scenario("four-zone")
    assert sc.grid == zonal_grid(4)
    assert sc.profile == zonal_profile(4)
    split = load_scenario("four-zone-split")
    assert sorted(e.line for e in split.events) == ["XT1", "XT2", "XT3", "XT4"]
    opened = replace(sc.grid, lines=tuple(replace(ln, closed=not ln.name.startswith("XT"))
                                          for ln in sc.grid.lines))
    islands = analyze(replace(sc, grid=opened))["islands"]
    assert len(islands) == 2
    for island in islands:  # each side keeps a main and an auxiliary generator
        names = set(island["units"])
        assert len(names & {"MTG1", "MTG2"}) == 1
        assert len(names & {"ATG1", "ATG2"}) == 1


@pytest.mark.parametrize("zones, per_zone", [(0, 2), (65, 2), (2, 3), (True, 2)])
def test_a_ship_that_cannot_be_built_is_refused(zones, per_zone):
    with pytest.raises(ConfigError, match="zones|buses per zone"):
        zonal_grid(zones, per_zone)


# ---- physics: Kirchhoff against the hand-written network ------------------------------------
def test_four_zone_power_flow_against_scipy():
    sc = four_zone_scenario()
    plant = NetworkPlant(sc.grid)
    analysis = analyze(sc)["islands"][0]
    for t in (0.0, 7.0):  # cruise, and the full-power run
        loads = _bus_loads(sc.profile, sc.grid, t)
        n = plant.nb + plant.nl + plant.nu + plant.nu - plant.nr
        scale = np.concatenate([[b.C for b in sc.grid.buses], [ln.L for ln in sc.grid.lines],
                                [u.L for u in plant.units],
                                [u.C for u in plant.units if not u.kind.resistive]])
        start = np.zeros(n)
        start[:plant.nb] = sc.grid.V_ref
        ref = root(lambda x, d=loads, s=scale: plant.rhs(x, np.zeros(plant.nr), d) * s, start,
                   tol=1e-12)
        assert ref.success
        if t == 0.0:  # shipgrid's own power flow at the t = 0 loads: within 1e-6 V and A
            np.testing.assert_allclose(list(analysis["power_flow"].values()), ref.x,
                                       atol=1e-6)
        # the loads that this equilibrium serves, read back from its state (KCL at each bus)
        x_full = np.concatenate([ref.x, np.full(len(GridModel(sc.grid).soc_units), 0.5)])
        served = GridModel(sc.grid).served_loads(x_full)
        np.testing.assert_allclose(served[0::2], loads, rtol=1e-9)
        assert not served[1::2].any()
        il = ref.x[plant.nb:plant.nb + plant.nl]
        losses = sum(ln.R * i**2 for ln, i in zip(sc.grid.lines, il, strict=True))
        v_unit = [ref.x[plant.buses.index(u.bus)] for u in plant.units]
        delivered = np.dot(v_unit, ref.x[plant.nb + plant.nl:plant.nb + plant.nl + plant.nu])
        assert delivered == pytest.approx(loads.sum() + losses, rel=1e-9)
        # the full-power run stays inside the generators' ratings under droop
        for k, u in enumerate(plant.units):
            assert abs(ref.x[plant.nb + plant.nl + k]) <= u.I_max, u.name


@pytest.mark.slow
def test_four_zone_under_cs2_re_integrated_independently():
    # CS-II on four-zone to 4 s (the 10 MW pulse on 3–3.5 s): the run restores the bus,
    # and every step over 2.95–3.55 s (the pulse's start and end, the steps where the
    # plant's integration is hardest) from the recorded state with the recorded δV and
    # loads, integrated by SciPy's Radau (rtol 1e-10, atol 1e-6) on the hand-written
    # network, lands within
    # 0.05 V and 0.5 A of the next recorded sample (the plant's tolerance, docs/tolerances.md)
    sc = four_zone_scenario()
    sc = replace(sc.with_controller("nmpc-local"),
                 simulation=replace(sc.simulation, t_final=4.0))
    run = sg.run_scenario(sc)
    res = run.result
    assert res.complete
    assert run.metrics["solver_failures"] == 0
    droop = sg.run_scenario(replace(sc, controller=sg.ControllerKind.PRIMARY))
    assert run.metrics["voltage_mape_pct"] < 0.2 * droop.metrics["voltage_mape_pct"]
    worst_v, worst_i = reintegration_errors(res, sc, 2.95, 3.55)
    assert worst_v < 0.05
    assert worst_i < 0.5


# ---- the command ----------------------------------------------------------------------------
def test_scenario_zonal_prints_an_editable_ship_that_loads_back(tmp_path, capsys):
    assert main(["scenario", "zonal", "--zones", "8"]) == 0
    path = tmp_path / "s8.toml"
    path.write_text(capsys.readouterr().out, encoding="utf-8")
    assert Scenario.from_toml(path) == zonal_scenario(8)
    assert main(["scenario", "zonal", "--zones", "3", "--buses-per-zone", "1",
                 "--units", "eng"]) == 0
    path.write_text(capsys.readouterr().out, encoding="utf-8")
    back = Scenario.from_toml(path)
    assert back.grid == zonal_grid(3, 1)
    assert back.profile == zonal_profile(3, 1)


@pytest.mark.parametrize("argv, words", [
    (["scenario", "zonal"], "needs --zones"),
    (["scenario", "zonal", "--zones", "0"], "zones must be an integer in [1, 64]"),
    (["scenario", "zonal", "--zones", "2", "--buses-per-zone", "3"], "buses per zone"),
    (["scenario", "show", "paper", "--zones", "2"], "belong to 'scenario zonal'"),
    (["scenario", "zonal", "paper", "--zones", "2"], "takes no NAME"),
])
def test_bad_zonal_requests_get_one_line_and_exit_2(argv, words, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert words in err


# ---- the solver auto picks on a network, and why ---------------------------------------------
def test_auto_picks_the_structured_sqp_on_any_network_and_says_why():
    sc = zonal_scenario(4)
    ocp = OCP(GridModel(sc.grid), sc.nmpc, sc.simulation.t_s, Mode.LOCAL)
    # CS-II on 8 buses: beyond the dense SQP's size rule, yet a network
    assert ocp.horizon * (ocp.nu + ocp.layout.ns) > Auto().sqp_size
    assert Auto().resolve(ocp) == AUTO_STRUCTURED_SQP  # compiled on a first run too
    assert "network" in Auto().reason(ocp)
    single = OCP(GridModel(sg.paper_grid()), replace(sc.nmpc, horizon=80), 0.05, Mode.CENTRAL)
    assert "fatrop" in Auto().reason(single)


# ---- compilations booked as compile time ----------------------------------------------------
def test_the_compile_clock_books_nested_compilations_once_in_each():
    with codegen.compile_clock() as outer:
        codegen._book(1.0)
        with codegen.compile_clock() as inner:
            codegen._book(2.0)
        codegen._book(0.5)
    assert inner == [2.0]
    assert outer == [3.5]
    codegen._book(7.0)  # outside every clock: booked nowhere, and no error


@pytest.mark.slow
def test_a_first_run_books_the_plant_compilation_as_compile_time(tmp_path, monkeypatch, caplog):
    if codegen.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path))
    sc = replace(sg.paper_scenario(), simulation=replace(sg.paper_scenario().simulation,
                                                         t_final=0.5))
    with caplog.at_level(logging.INFO, logger="shipgrid.compile"):
        first = sg.run_scenario(sc).result.wall_time.as_dict()
    assert any("compiling the plant for this grid" in r.message for r in caplog.records)
    second = sg.run_scenario(sc).result.wall_time.as_dict()
    assert first["compile"] > 0.1
    assert second["compile"] == 0.0
    # the compile is not in the plant's time: booked there, the first run's plant time
    # would exceed its compile time. (The first run's plant time is also its integrator's
    # build, the steps' functions formed and serialised for the cache: ≈ 0.09 s against
    # 0.005 s for the second run, which loads them, and ≈ 2 s of compile.)
    assert first["plant"] < 0.5 * first["compile"]


# ---- the scale part's arithmetic -------------------------------------------------------------
def test_the_fitted_exponent_of_an_exact_power_law():
    buses = [2, 4, 8, 16, 32]
    assert fitted_exponent(buses, [3.0 * b**1.25 for b in buses]) == pytest.approx(1.25)
    # sizes below FIT_FROM_BUSES are left out of the fit
    assert fitted_exponent([2, 4, 8], [100.0, 4.0, 8.0]) == pytest.approx(1.0)
    assert math.isnan(fitted_exponent([2, 4], [1.0, 2.0]))


def _row(buses, series, ms, **kw):
    return {"zones": buses // 2, "buses": buses, "series": series, "solver": "sqp",
            "steps": 400, "median_ms": ms, "p99_ms": 2 * ms, "max_ms": 3 * ms,
            "prepare_ms": math.nan, "feedback_ms": math.nan, "plant_ms": 1.0,
            "build_s": 1.0, "compile_s": 0.0, "peak_mb": 100.0, "overruns": 0, "fallbacks": 0,
            "voltage_mape_pct": 0.01, "operating_cost": 1.0, "status": "complete", **kw}


def test_the_scale_goals_judge_what_was_measured():
    rows = [_row(b, "cs2", 0.25 * b) for b in (4, 8, 16, 32)]
    rows += [_row(b, "plant", 0.0, plant_ms=0.1 * b) for b in (4, 8, 16, 32)]
    rows += [{"zones": 8, "buses": 16, "series": "rti", "error": "RuntimeError: boom"}]
    rows += [_row(16, "rti-zones", 2.5, prepare_ms=2.1, feedback_ms=0.4)]
    res = {"t_final": 20.0, "rows": rows, "exponents": exponents(rows)}
    assert res["exponents"]["cs2"] == pytest.approx(1.0)
    goals = {g: ok for g, _, ok in scale_goals(res)}
    assert goals["16 buses cs2 median ≤ 5 ms"] is True  # 4 ms
    assert goals["16 buses cs2 worst step ≤ 25 ms"] is True  # 12 ms
    assert goals["32 buses cs2 median ≤ 15 ms"] is True  # 8 ms
    assert goals["32 buses cs2 worst step ≤ 50 ms"] is True  # 24 ms
    assert goals["fitted exponent of cs2 against buses ≤ 1.3"] is True
    assert goals["plant ≤ 5 ms per sample at 32 buses"] is True  # 3.2 ms
    # the RTI judged on its whole step (2.5 ms), its feedback (0.4 ms) reported beside it
    assert goals["16 buses rti-zones median ≤ 1 ms"] is False
    assert goals["16 buses rti-zones feedback (the latency from measurement to input; the "
                 "goal is on the whole step) ≤ 1 ms"] is True
    text = "\n".join(scale_markdown(res))
    assert "failed: RuntimeError: boom" in text
    assert "cs2 1.00" in text
    slow = [_row(b, "cs2", 0.01 * b**2) for b in (4, 8, 16, 32)]
    res = {"t_final": 20.0, "rows": slow, "exponents": exponents(slow)}
    goals = {g: ok for g, _, ok in scale_goals(res)}
    assert goals["fitted exponent of cs2 against buses ≤ 1.3"] is False


def test_the_peer_goal_takes_a_step_stopped_at_the_iteration_limit_as_a_lower_bound():
    """do-mpc's steps that stopped at IPOPT's iteration limit would have taken longer to
    converge: the ratio against them is a lower bound, judged and said so; a step that
    failed otherwise leaves the goal not comparable (None), and one that answered is a
    plain ratio."""
    ours = [_row(16, "cs2-zones", 5.0), _row(16, "cs1-zones", 5.0)]

    def judged(peer):
        return {g: (text, ok) for g, text, ok in scale_goals(
            {"t_final": 20.0, "rows": [*ours, peer], "exponents": {}})}

    goal = "16 buses cs2-zones ≥ 40× faster than do-mpc's CS-I"
    text, ok = judged(_row(16, "do-mpc", 80000.0, fallbacks=10, iteration_limits=10))[goal]
    assert ok is True and text.startswith("≥ 16000×") and "lower bound" in text
    cs1 = judged(_row(16, "do-mpc", 400.0, fallbacks=10, iteration_limits=10))
    assert cs1["16 buses cs1-zones ≥ 100× faster than do-mpc's CS-I"][1] is False  # 80×
    text, ok = judged(_row(16, "do-mpc", 80000.0, fallbacks=10, iteration_limits=9))[goal]
    assert ok is None and "1 of them before its iteration limit" in text
    text, ok = judged(_row(16, "do-mpc", 300.0))[goal]
    assert ok is True and text == "60×"


def test_a_series_with_failed_solves_is_neither_fitted_nor_drawn_as_answered(tmp_path):
    """The peer's rows whose IPOPT ran out of iterations (fallbacks) time unanswered solves:
    no exponent is fitted on them (only the answered sizes count), and the figure draws them
    hollow, with a legend entry saying so."""
    rows = [_row(b, "cs2", 0.25 * b) for b in (4, 8, 16)]
    rows += [_row(4, "do-mpc", 40.0), _row(8, "do-mpc", 4000.0, fallbacks=10),
             _row(16, "do-mpc", 60000.0, fallbacks=10)]
    k = exponents(rows)
    assert k["cs2"] == pytest.approx(1.0)
    assert math.isnan(k["do-mpc"])  # one answered size: nothing to fit
    rows.append(_row(32, "do-mpc", 320.0))
    assert exponents(rows)["do-mpc"] == pytest.approx(1.0)  # 4 and 32 buses: 40 → 320 ms
    res = {"t_final": 20.0, "rows": rows, "exponents": exponents(rows)}
    drawn = {}
    original = Axes.plot

    def plot(self, *args, **kw):
        drawn.setdefault(kw.get("label"), []).append(kw.get("markerfacecolor"))
        return original(self, *args, **kw)

    with patch.object(Axes, "plot", plot):
        scale_figure(res, tmp_path / "scale.png")
    assert (tmp_path / "scale.png").stat().st_size > 0
    assert "hollow: failed solves (fallbacks), not fitted" in drawn
    faces = drawn[None]  # the markers, one per row: two hollow (the failed do-mpc rows)
    assert faces.count("white") == 2



@pytest.mark.parametrize(("scenario", "mode", "slack"), [("two-zone", Mode.CENTRAL, 0),
                                                         ("two-zone", Mode.LOCAL, 0),
                                                         pytest.param("four-zone", Mode.LOCAL, 1,
                                                                      marks=pytest.mark.slow)])
def test_the_first_sample_starts_warm(scenario, mode, slack):
    """start() runs the controller at x0 before t = 0 and hands its answer on, so the first
    solve needs no more SQP iterations than the median later one over 1 s (the loads are
    constant there). Slack: on four-zone CS-II the first sample takes one more than the
    median, from the horizon's first shift. A cold first sample (the answer discarded, as
    before) takes one more on two-zone and two more on four-zone: this test fails on it."""
    sc = load_scenario(scenario)
    c = sg.NMPC(GridModel(sc.grid), replace(sc.nmpc, solver="sqp"), sc.simulation.t_s, mode)
    res = sg.simulate(sc.grid, c, sc.profile, t_final=1.0, t_s=sc.simulation.t_s)
    iterations = [st.iterations for st in res.stats]
    assert iterations[0] <= np.median(iterations[1:]) + slack, iterations


@pytest.mark.parametrize("name", ["two-zone", "four-zone"])
def test_scenario_show_in_engineering_units_writes_buses_and_lines_too(name, capsys):
    """Bus C and line R, L with their units, no float noise (0.004200000000000001), and the
    file loads back to the same scenario."""
    import tomllib

    assert main(["scenario", "show", name, "--units", "eng"]) == 0
    text = capsys.readouterr().out
    data = tomllib.loads(text)
    assert all(isinstance(b["C"], str) and b["C"].endswith("F") for b in data["grid"]["buses"])
    for line in data["grid"]["lines"]:
        assert line["R"].endswith("Ω"), line
        assert line["L"].endswith("H"), line
    assert "00000000" not in text
    assert "99999999" not in text
    assert Scenario.from_dict(data) == load_scenario(name)
