"""CS-II decomposed by zone (``nmpc.decomposition = "zones"``, shipgrid.controllers.zones)
against references that do not share its code: the dispatch against SciPy's SLSQP on the
same problem and its flows against Kirchhoff's laws solved densely; each zone's model against
the ship's right-hand side; the closed loop against the undecomposed CS-II."""

from __future__ import annotations

import collections
import io
import json
import time
from contextlib import redirect_stdout
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

import shipgrid as sg
from shipgrid.controllers.allocation import Mode
from shipgrid.controllers.dispatch import Dispatch
from shipgrid.controllers.factory import make_controller
from shipgrid.controllers.settings import NMPCSettings
from shipgrid.controllers.zones import ZonalNMPC, decomposed, problems, zone_model, zones
from shipgrid.errors import ConfigError
from shipgrid.plant.grid import Bus, Grid
from shipgrid.plant.model import GridModel
from shipgrid.plant.zonal import zonal_grid, zonal_profile
from shipgrid.scenario import four_zone_scenario, two_zone_scenario, zonal_scenario
from shipgrid.settings import ControllerKind

T_S = 0.05


def _loads(zones_: int, t: float) -> tuple[GridModel, np.ndarray]:
    g = zonal_grid(zones_)
    return GridModel(g), zonal_profile(zones_).loads(t, g)


@pytest.mark.parametrize("t", [1.0, 7.0, 3.2])  # cruise, full power (ATGs at rating), pulse
def test_the_dispatch_is_the_optimum_slsqp_finds(t: float) -> None:
    """min Σ ψ I² s.t. Σ I = load / V_ref, generator and battery bounds: the water-filling
    against SciPy's SLSQP from the droop split. Tolerance 0.05 A: SLSQP's ftol 1e-12 on a
    cost of order 1e4 leaves the currents within a few mA of its optimum; ours is exact between
    the knots of the piecewise-linear sum."""
    m, d = _loads(4, t)
    ours = Dispatch(m).currents(d)[0]
    psi = m.psi[: m.n_resistive]
    lo, hi = (b[: m.n_resistive] for b in m.current_limits)
    need = m.bus_power(d).sum() / m.grid.V_ref
    res = minimize(lambda i: float(psi @ i**2), np.full(len(psi), need / len(psi)),
                   jac=lambda i: 2 * psi * i, method="SLSQP", bounds=list(zip(lo, hi, strict=True)),
                   constraints=[{"type": "eq", "fun": lambda i: i.sum() - need}],
                   options={"ftol": 1e-12, "maxiter": 500})
    assert res.success, res.message
    np.testing.assert_allclose(ours, res.x, atol=0.05)
    assert ours.sum() == pytest.approx(need, rel=1e-12)


def test_the_dispatch_flows_obey_kirchhoff() -> None:
    """KCL at every bus (the units' dispatch in, the loads and lines out) and KVL round every
    loop (Σ R I = 0 on each mesh of the ring: the voltage drops of a DC network), checked on
    the bus potentials solved densely by least squares, not by the sparse LU under test."""
    m, d = _loads(8, 7.0)
    dispatch = Dispatch(m)
    flows, units = dispatch.flows(d)[0], dispatch.currents(d)[0]
    g = m.grid
    names = g.bus_names
    inject = -m.bus_power(d) / g.V_ref
    for k, u in enumerate(g.resistive):
        inject[names.index(u.bus)] += units[k]
    inc = np.zeros((len(names), len(g.lines)))
    for i, ln in enumerate(g.lines):
        inc[names.index(ln.src), i], inc[names.index(ln.dst), i] = 1.0, -1.0
    np.testing.assert_allclose(inc @ flows, inject, atol=1e-8)
    lap = inc @ np.diag([1 / ln.R for ln in g.lines]) @ inc.T
    theta = np.linalg.lstsq(lap, inject, rcond=None)[0]
    np.testing.assert_allclose(flows, (inc.T @ theta) / [ln.R for ln in g.lines], atol=1e-6)


def test_the_dispatch_answers_a_repeated_forecast_as_a_new_one() -> None:
    """The flows of the last loads are kept: asked again (as at the next sample of a
    piecewise-constant forecast) they equal a fresh dispatch's, and other loads in between,
    or after, get their own; changing the returned array changes nothing kept."""
    m, a = _loads(8, 7.0)
    b = zonal_profile(8).loads(3.2, zonal_grid(8))  # the pulse on: other flows
    assert not np.allclose(Dispatch(m).flows(a), Dispatch(m).flows(b))
    dispatch = Dispatch(m)
    for loads in (a, a, b, b, a):
        got = dispatch.flows(np.vstack([loads, loads]))
        np.testing.assert_array_equal(got, Dispatch(m).flows(np.vstack([loads, loads])))
        got[:] = np.nan
    np.testing.assert_array_equal(dispatch.flows(a), Dispatch(m).flows(a))


def test_an_open_line_carries_no_dispatch_flow_and_islands_balance_alone() -> None:
    """Every cross-tie open (port and starboard islands): each island's units meet its own
    load, and an open line's flow is 0."""
    g = zonal_grid(4)
    closed = tuple(not ln.name.startswith("XT") for ln in g.lines)
    m = GridModel(g, closed=closed)
    d = zonal_profile(4).loads(7.0, g)
    dispatch = Dispatch(m)
    flows, units = dispatch.flows(d)[0], dispatch.currents(d)[0]
    assert np.all(flows[[not c for c in closed]] == 0.0)
    for island in m.islands:
        buses = {g.bus_names[b] for b in island}
        supply = sum(i for u, i in zip(g.resistive, units, strict=True) if u.bus in buses)
        load = sum(m.bus_power(d)[b] for b in island) / g.V_ref
        assert supply == pytest.approx(load, rel=1e-10)


def test_a_zone_model_with_its_cut_lines_as_loads_is_the_ship_restricted_to_it() -> None:
    """At any state, the zone's right-hand side with every cut line's measured current as
    the load at its end equals the ship's right-hand side on the zone's states: the zone
    sees its Kirchhoff equations whole."""
    m, d = _loads(4, 7.0)
    x = m.operating_point(d)
    x = x + np.random.default_rng(3).normal(0.0, 5.0, x.size)  # off the equilibrium
    u = np.linspace(-20.0, 20.0, m.nu)
    ship = m.evaluate(x, u, d)
    ctrl = ZonalNMPC(m, NMPCSettings(), T_S, Mode.LOCAL)
    measured = np.tile(x[m.line_slice], (1, 1))
    for z in ctrl.zones:
        assert z.controller is not None
        sub = z.controller.model
        zone_d = z.forecast(x, d[None, :], measured)[0]
        np.testing.assert_allclose(sub.evaluate(x[z.states], u[z.inputs], zone_d),
                                   ship[z.states], rtol=1e-12, atol=1e-9)
    assert [z.name for z in ctrl.zones] == ["Z1", "Z2", "Z3", "Z4"]
    assert sum(len(z.cuts) for z in ctrl.zones) == 2 * 6  # LP1–3 and LS1–3, both ends


def test_zones_group_buses_by_their_zone_and_unlabelled_buses_stand_alone() -> None:
    g = two_zone_scenario().grid
    assert zones(g) == (("Z1P", "Z1S"), ("Z2P", "Z2S"))
    plain = replace(g, buses=tuple(replace(b, zone="") for b in g.buses))
    assert zones(plain) == (("Z1P",), ("Z1S",), ("Z2P",), ("Z2S",))


def test_what_cannot_be_decomposed_is_refused_in_one_line() -> None:
    with pytest.raises(ConfigError, match="needs a network"):
        ZonalNMPC(GridModel(sg.paper_scenario().grid), NMPCSettings(), T_S, Mode.LOCAL)
    with pytest.raises(ConfigError, match="zone of bus Z1P"):
        Bus(name="Z1P", C=1e-3, zone="zone 1")
    with pytest.raises(ConfigError, match="nmpc.decomposition"):
        NMPCSettings(decomposition="by-zone")


def test_a_part_without_a_source_joins_the_problem_it_is_joined_to() -> None:
    """Every bus its own zone and B1 gone: Z1S has no source, and joins Z2S over LS, the
    first closed line out of it. With LS open it joins Z1P over XT1; with XT1 open too it
    is dead in the ship and stands alone, with nothing to decide."""
    g = two_zone_scenario().grid
    g = replace(g, units=tuple(u for u in g.units if u.name != "B1"),
                buses=tuple(replace(b, zone="") for b in g.buses))
    names = [ln.name for ln in g.lines]

    def opened(*lines: str) -> GridModel:
        return GridModel(g, closed=tuple(n not in lines for n in names))

    assert problems(opened()) == (("Z1P", ("Z1P",)), ("Z1S+Z2S", ("Z1S", "Z2S")),
                                  ("Z2P", ("Z2P",)))
    assert problems(opened("LS"))[0] == ("Z1P+Z1S", ("Z1P", "Z1S"))
    dead = opened("LS", "XT1")
    assert ("Z1S", ("Z1S",)) in problems(dead)
    ctrl = ZonalNMPC(dead, NMPCSettings(), T_S, Mode.LOCAL)
    assert [z.controller is None for z in ctrl.zones] == [False, True, False, False]
    assert zone_model(dead, ("Z1S",)) is None


def test_a_breaker_inside_a_zone_splits_its_problem_by_the_parts_it_leaves() -> None:
    """``four-zone`` with zone 2's cross-tie open: zone 2's two buses become two problems
    (each has a source: B2 on Z2P, ATG1 on Z2S), the other zones stay whole."""
    g = four_zone_scenario().grid
    m = GridModel(g, closed=tuple(ln.name != "XT2" for ln in g.lines))
    assert [name for name, _ in problems(m)] == ["Z1", "Z2P", "Z2S", "Z3", "Z4"]


def test_the_zone_label_round_trips_through_a_scenario_file() -> None:
    sc = four_zone_scenario()
    again = sg.Scenario.from_dict(sc.to_dict())
    assert again.grid == sc.grid
    assert {b.zone for b in again.grid.buses} == {"Z1", "Z2", "Z3", "Z4"}
    assert isinstance(Grid.from_dict(sc.to_dict()["grid"]).buses[0], Bus)


def test_the_factory_builds_the_decomposition_and_its_record_says_so() -> None:
    m = GridModel(four_zone_scenario().grid)
    c = make_controller(ControllerKind.NMPC_LOCAL, m, NMPCSettings(decomposition="zones"), T_S)
    assert isinstance(c, ZonalNMPC) and c.name == "nmpc-local"
    record = c.solver_record
    assert "decomposed by zone" in (record.reason or "")
    assert "4 problems" in (record.reason or "")


def test_a_steps_solve_time_is_its_wall_time_the_dispatch_included(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The ship's step time is not the sum of its zones' solves: the dispatch's flows (made
    20 ms slower here) count in it, and the feedback is the rest after the preparations.
    The dispatch is factorised when the controller starts, not at its first step."""
    sc = two_zone_scenario()
    m = GridModel(sc.grid)
    ctrl = ZonalNMPC(m, NMPCSettings(solver="rti"), T_S, Mode.LOCAL)
    d = sc.profile.means(np.array([0.0, T_S]), sc.grid)[0]
    x0 = m.operating_point(d)
    memory = ctrl.start(sc.grid, x0, 0.0)
    assert "_network" in vars(ctrl.dispatch)  # factorised at the start
    flows = Dispatch.flows

    def slow(self: Dispatch, loads: np.ndarray) -> np.ndarray:
        time.sleep(0.02)
        return flows(self, loads)

    monkeypatch.setattr(Dispatch, "flows", slow)
    stats = ctrl.step(0.0, x0, np.tile(d, (ctrl.settings.horizon, 1)), memory).stats
    assert stats is not None and stats.solve_time >= 0.02
    assert stats.feedback_time == pytest.approx(stats.solve_time - stats.prepare_time)
    assert 0.0 < stats.prepare_time < stats.solve_time


def test_the_flows_cs1_expects_are_droops_split_and_cs2s_the_economic_optimum() -> None:
    """CS-I keeps the units sharing in proportion to 1/R: its zones expect the flows of
    that split; CS-II's the flows of the least Σ ψ I². Either within what the units reach:
    their rating, and δV_max/R (a unit's steady current at V_ref is δV/R, and |δV| ≤ δV_max):
    the slow-droop ATGs (R = 3.79 Ω) reach 158 A at δV_max = 600 V, below their 317 A
    rating, and CS-II's dispatch holds them there."""
    m, d = _loads(4, 1.0)
    settings = replace(zonal_scenario(4).nmpc, decomposition="zones")  # δV_max 600 V
    cs1 = make_controller(ControllerKind.NMPC_CENTRAL, m, settings, T_S)
    cs2 = make_controller(ControllerKind.NMPC_LOCAL, m, settings, T_S)
    assert isinstance(cs1, ZonalNMPC) and isinstance(cs2, ZonalNMPC)
    r = np.array([u.R for u in m.grid.resistive])
    hi = np.minimum(m.current_limits[1][: m.n_resistive], settings.dv_max / r)
    atg = [i for i, u in enumerate(m.grid.resistive) if u.name.startswith("ATG")]
    assert np.all(hi[atg] < m.current_limits[1][atg])  # the set-point is what binds
    psi = m.psi[: m.n_resistive]
    for ctrl, weight in ((cs1, 1 / r), (cs2, 1 / psi)):
        currents = ctrl.dispatch.currents(d)[0]
        assert np.all(currents <= hi * (1 + 1e-12))
        free = currents < hi * (1 - 1e-9)  # the others are at what they reach
        assert free.sum() >= 4
        np.testing.assert_allclose(currents[free] / weight[free],
                                   currents[free][0] / weight[free][0], rtol=1e-9)
        np.testing.assert_allclose(currents[~free], hi[~free], rtol=1e-12)
    # the economic optimum would load the cheap ATGs beyond what their set-points reach
    np.testing.assert_allclose(cs2.dispatch.currents(d)[0][atg], settings.dv_max / r[atg],
                               rtol=1e-12)


def test_a_load_beyond_what_the_set_points_reach_is_shared_as_droop_shares_a_sag() -> None:
    """At δV_max = 150 V the four-zone ship's units reach 2160 A at V_ref, and its 38 MW at
    t = 1 s need 3167 A: the island sags, and each unit gives δV_max/R plus the sag's
    share, (δV_max + ΔV)/R with one ΔV for all (droop's split), the total the need; at
    δV_max = 600 V the economic dispatch is inside the reach and no sag is shared."""
    m, d = _loads(4, 1.0)
    r = np.array([u.R for u in m.grid.resistive])
    need = m.bus_power(d).sum() / m.grid.V_ref
    low = Dispatch(m, economic=True, dv_max=150.0).currents(d)[0]
    assert (150.0 / r).sum() < need
    np.testing.assert_allclose(low.sum(), need, rtol=1e-12)
    assert np.all(low <= m.current_limits[1][: m.n_resistive])
    np.testing.assert_allclose(low * r, low[0] * r[0], rtol=1e-9)  # one δV_max + ΔV
    assert low[0] * r[0] > 150.0
    high = Dispatch(m, economic=True, dv_max=600.0).currents(d)[0]
    np.testing.assert_allclose(high.sum(), need, rtol=1e-12)
    assert np.all(high <= 600.0 / r * (1 + 1e-12))


@pytest.mark.slow
def test_closed_loop_on_four_zone_keeps_the_cost_of_the_undecomposed_controller() -> None:
    """13 s of ``four-zone`` under CS-II (the pulse at 3 s, the full-power run on 6–12 s),
    decomposed and not, the same plant. Measured: the decomposed run's operating cost −0.4 %
    of the undecomposed one's, its MAPE 0.056 % against 0.045 % (0.149 % before the
    dispatch bounded the ATGs by what their set-points reach, docs/nmpc.md §11). Asserted
    with margins that a broken coupling (a sign error, flows held at zero) fails by far:
    cost within 5 %, MAPE below 0.1 %, no fallback, no rating exceeded by the plant."""
    base = four_zone_scenario().with_controller("nmpc-local")
    base = replace(base, simulation=replace(base.simulation, t_final=13.0))
    runs = {dec: sg.run_scenario(replace(base, nmpc=replace(base.nmpc, decomposition=dec)))
            for dec in ("none", "zones")}
    central, zonal = runs["none"], runs["zones"]
    assert zonal.result.complete, zonal.result.message
    assert zonal.metrics["operating_cost"] == pytest.approx(
        central.metrics["operating_cost"], rel=0.05)
    assert zonal.metrics["voltage_mape_pct"] < 0.1
    assert sum(zonal.metrics["fallbacks"].values()) == 0
    assert not any("rating" in r and "ran above" in r for r in zonal.status_reasons)


def test_auto_decomposes_a_large_ship_only_and_only_one_whose_zones_have_sources() -> None:
    auto = NMPCSettings()
    assert auto.decomposition.value == "auto"
    assert not decomposed(GridModel(four_zone_scenario().grid), auto)  # 8 buses
    assert not decomposed(GridModel(sg.paper_scenario().grid), auto)
    big = GridModel(zonal_grid(8))  # 16 buses
    assert decomposed(big, auto)
    assert not decomposed(big, NMPCSettings(decomposition="none"))
    assert decomposed(GridModel(four_zone_scenario().grid), NMPCSettings(decomposition="zones"))
    g = zonal_grid(8)
    one = replace(g, buses=tuple(replace(b, zone="ship") for b in g.buses))
    assert not decomposed(GridModel(one), auto)  # one zone: one problem
    c = make_controller(ControllerKind.NMPC_LOCAL, big, auto, T_S)
    assert isinstance(c, ZonalNMPC)
    assert "nmpc.decomposition = auto: 16 buses ≥ 9" in (c.solver_record.reason or "")


@pytest.mark.slow
def test_the_sixteen_bus_ship_from_one_command_runs_decomposed_in_real_time(
        tmp_path: Path) -> None:
    """``shipgrid scenario zonal --zones 8 > s8.toml && shipgrid run s8.toml --controller
    nmpc-local``, 6 s of it (the cruise, the pulse at 3 s, the full-power run from 6 s):
    decomposed by ``auto``, no fallback, no step over t_s."""
    from shipgrid.cli import main

    path = tmp_path / "s8.toml"
    with redirect_stdout(io.StringIO()) as out:
        assert main(["scenario", "zonal", "--zones", "8"]) == 0
    path.write_text(out.getvalue())
    with redirect_stdout(io.StringIO()):
        code = main(["run", str(path), "--controller", "nmpc-local", "--set",
                     "simulation.t_final=6.5", "--out", str(tmp_path / "run"), "--quiet"])
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["complete"], summary["message"]
    assert "decomposed by zone" in summary["solver"]["reason"]
    assert sum(summary["fallbacks"].values()) == 0
    assert summary["overruns"]["count"] == 0
    assert code in (0, 3), summary["status_reasons"]


@pytest.mark.slow
@pytest.mark.parametrize("decomposition", ["none", "zones"])
def test_the_split_four_zone_ship_is_controlled_on_both_islands(decomposition: str) -> None:
    """``four-zone-split`` under CS-II to 12 s (its cross-ties open at 10 s). Every step
    the controller's own answer, before and after the split: the first QP after it once
    failed in qpOASES' initialisation (its ramping divided by zero) and every hot start
    after it failed too, so that the ship ran on droop for the rest of the run."""
    base = sg.load_scenario("four-zone-split").with_controller("nmpc-local")
    run = sg.run_scenario(replace(base, simulation=replace(base.simulation, t_final=12.0),
                                  nmpc=replace(base.nmpc, decomposition=decomposition)))
    assert run.result.complete, run.result.message
    statuses = [s.status.value for s in run.result.stats]
    assert statuses.count("ok") == len(statuses), collections.Counter(statuses)
    assert run.metrics["voltage_mape_pct"] < 0.5


def test_the_water_filling_beyond_its_knots_and_its_bounds() -> None:
    """By hand: a unit without an upper bound takes what the other's rating leaves; below
    every lower bound each unit sits on it; a unit without a lower bound takes the rest."""
    from shipgrid.controllers.dispatch import _water_fill

    w = np.array([1.0, 2.0])
    inf = np.inf
    got = _water_fill(np.array([40.0, -5.0, 9.0]), w, np.zeros(2), np.array([inf, 10.0]))
    np.testing.assert_allclose(got, [[30.0, 10.0], [0.0, 0.0], [3.0, 6.0]], atol=1e-12)
    got = _water_fill(np.array([-20.0]), w, np.array([-inf, -5.0]), np.array([5.0, 5.0]))
    np.testing.assert_allclose(got, [[-15.0, -5.0]], atol=1e-12)


def test_a_bad_zone_in_a_file_is_refused_naming_it_not_the_bus_name() -> None:
    """The "(written …)" note a refused quantity gets is for text written as a number with
    its unit: a refused zone names the zone's own text, not the bus's name."""
    d = four_zone_scenario().to_dict()
    d["grid"]["buses"][0]["zone"] = "Z 1"
    with pytest.raises(ConfigError) as err:
        sg.Scenario.from_dict(d)
    assert "zone of bus Z1P" in str(err.value) and "got 'Z 1'" in str(err.value)
    assert "written" not in str(err.value)
