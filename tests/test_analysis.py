"""``shipgrid analyze`` against references that do not come from shipgrid: SciPy's root
solver on the hand-written plant of conftest, a finite-difference Jacobian of that plant,
and the closed-form stability condition of a bus fed by one droop source."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import PAPER_PLANT
from scipy.optimize import brentq, root

import shipgrid as sg
from shipgrid.cli import main
from shipgrid.plant.grid import Bus, Line
from shipgrid.studies.analysis import analyze


@pytest.fixture(scope="module")
def paper() -> dict:
    return analyze(sg.paper_scenario())["islands"][0]


def test_power_flow_against_scipy(paper: dict) -> None:
    # the steady state of the hand-written plant of docs/model.md §3 (conftest's SpecPlant) at
    # 18 MW, δV = 0, by SciPy's hybrid root solver
    # (tolerance 1e-12 relative): the same state to 1e-6 V and 1e-6 A
    ref = root(lambda x: PAPER_PLANT.rhs(x, 0.0, 18e6), PAPER_PLANT.equilibrium(18e6) * 1.01,
               tol=1e-12)
    assert ref.success
    ours = np.array(list(paper["power_flow"].values()))
    np.testing.assert_allclose(ours, ref.x, atol=1e-6)


def test_eigenvalues_against_a_finite_difference_jacobian(paper: dict) -> None:
    # central differences of the hand-written plant's right-hand side (step 1e-4 in each state):
    # the truncation error is O(h²·f''') ≈ 1e-6 of the entries; eigenvalues agree to 1e-4
    x0 = PAPER_PLANT.equilibrium(18e6)
    h = 1e-4
    jac = np.column_stack([
        (PAPER_PLANT.rhs(x0 + h * e, 0.0, 18e6) - PAPER_PLANT.rhs(x0 - h * e, 0.0, 18e6))
        / (2 * h) for e in np.eye(len(x0))])
    ref = np.linalg.eigvals(jac)
    ours = [complex(*m["eigenvalue"]) for m in paper["modes"]]
    ours += [z.conjugate() for z in ours if abs(z.imag) > 1e-9]
    assert len(ours) == len(ref)
    for z in ref:
        assert min(abs(z - w) for w in ours) < 1e-4 * max(1.0, abs(z))
    # the least-damped mode is the ≈150 Hz LC mode of the bus, the bus voltage taking part
    first = paper["modes"][0]
    assert 140 < first["frequency_Hz"] < 160
    assert first["damping_ratio"] < 0.1
    assert "Vo" in first["states"]


def _one_source(r: float, ind: float, c: float, load: float) -> sg.Scenario:
    grid = sg.Grid(units=(sg.Unit(name="G", kind=sg.UnitKind.GENERATOR, R=r, L=ind),),
                   C_eq=c, V_ref=6000.0)
    profile = sg.LoadProfile(cpl=(sg.Constant(value_W=load),))
    return replace(sg.paper_scenario(), grid=grid, profile=profile)


@pytest.mark.parametrize("r, ind, c", [(0.05, 1e-3, 0.01), (0.1, 2e-3, 0.005)])
def test_stability_margin_of_one_source_against_the_closed_form(r: float, ind: float,
                                                                c: float) -> None:
    # bus C dV/dt = I − P/V, source L dI/dt = V_ref − R I − V: the 2×2 Jacobian has trace
    # P/(C V²) − R/L and determinant (1 − P R/V²)/(L C) > 0 on the upper branch, so
    # stability is lost where P/V² = R·C/L, V the equilibrium V² − V_ref V + P R = 0.
    # Solved by Brent's method to 1e-9 relative; the bisection of shipgrid stops at 1e-6.
    def v_of(p: float) -> float:
        return (6000.0 + math.sqrt(6000.0**2 - 4 * p * r)) / 2

    p_max = 6000.0**2 / (4 * r)
    p_star = brentq(lambda p: p / v_of(p) ** 2 - r * c / ind, 1.0, p_max * (1 - 1e-12),
                    rtol=1e-12)
    res = analyze(_one_source(r, ind, c, 0.1 * p_star))
    isl = res["islands"][0]
    assert isl["limited_by"] == "stability"
    assert isl["stable"]
    assert res["cpl_stability_margin_W"] == pytest.approx(p_star, rel=5e-6)
    assert isl["max_transferable_power_W"] == pytest.approx(p_max, rel=1e-12)


def test_a_load_beyond_the_transferable_power_is_reported_as_collapse(tmp_path, capsys):
    sc = _one_source(0.05, 1e-3, 0.01, 200e6)  # P_max = 6000²/(4·0.05) = 180 MW
    path = tmp_path / "heavy.toml"
    path.write_text(sc.to_toml())
    assert main(["analyze", str(path), "--out", str(tmp_path / "an")]) == 1
    res = json.loads((tmp_path / "an" / "analysis.json").read_text())
    assert res["islands"][0]["collapsed"]
    assert res["cpl_stability_margin_W"] is None
    assert "180.000 MW" in res["islands"][0]["message"]
    assert "Collapsed" in capsys.readouterr().out


def test_an_unstable_operating_point_exits_3(tmp_path, capsys):
    """A load between the stability margin and the transferable power: an operating point
    exists, but an eigenvalue is in the right half-plane; ``analyze`` says UNSTABLE and
    exits 3 (as a degraded run does), 0 below the margin."""
    margin = analyze(_one_source(0.05, 1e-3, 0.01, 1e6))["cpl_stability_margin_W"]
    for load, code in ((0.8 * margin, 0), (1.2 * margin, 3)):
        path = tmp_path / f"{code}.toml"
        path.write_text(_one_source(0.05, 1e-3, 0.01, load).to_toml())
        assert main(["analyze", str(path)]) == code
        assert ("UNSTABLE" in capsys.readouterr().out) == (code == 3)


def test_cli_analyze_writes_its_files(tmp_path, capsys):
    assert main(["analyze", "paper", "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "stability margin" in out
    assert (tmp_path / "a" / "analysis.md").exists()
    res = json.loads((tmp_path / "a" / "analysis.json").read_text())
    # the margin of the paper ship (docs/model.md §7: ≈ 58.6 MW), well inside the
    # transferable 330 MW
    assert 55e6 < res["cpl_stability_margin_W"] < 62e6
    # the table says how many of the modes it lists and the margin's headroom above the load
    isl = res["islands"][0]
    shown = min(4, len(isl["modes"]))
    assert f"The {shown} least-damped of its {len(isl['modes'])} modes" in out
    headroom = (isl["cpl_stability_margin_W"] - isl["load_W"]) / 1e6
    assert f"{headroom:.3f} MW above the t = 0 load" in out
    # what was analysed is recorded, a --set included
    assert main(["analyze", "paper", "--out", str(tmp_path / "b"),
                 "--set", "grid.C_eq=0.02"]) == 0
    assert json.loads((tmp_path / "b" / "analysis.json").read_text())["config"]["grid"][
        "C_eq"] == 0.02


# ---- islands, empty loads, states of charge and ratings -------------------------------------
def test_states_of_charge_leave_the_bus_stable():
    """``paper-limits`` is the paper's electrical ship with states of charge, integrators of
    the units' power that nothing reads back: the same operating point, modes and margin as
    ``paper`` (not an eigenvalue 0 taken for instability)."""
    paper = analyze(sg.paper_scenario())
    limits = analyze(sg.load_scenario("paper-limits"))
    a, b = paper["islands"][0], limits["islands"][0]
    assert b["stable"]
    assert b["limited_by"] == "stability"
    assert limits["cpl_stability_margin_W"] == pytest.approx(paper["cpl_stability_margin_W"],
                                                             rel=1e-9)
    np.testing.assert_allclose([m["eigenvalue"] for m in b["modes"]],
                               [m["eigenvalue"] for m in a["modes"]], rtol=1e-9)
    assert not any(k.startswith("SOC") for m in b["modes"] for k in m["states"])


@pytest.mark.parametrize("load", [0.0, 1e4])
def test_the_margin_of_an_unloaded_or_lightly_loaded_bus_is_the_closed_form(load: float):
    """No load, or 10 kW, at t = 0: the margin is still where P/V² = R·C/L (as above), not a
    cap of the load scale; with no load there is no scale to report."""
    r, ind, c = 0.1, 1e-3, 0.01

    def v_of(p: float) -> float:
        return (6000.0 + math.sqrt(6000.0**2 - 4 * p * r)) / 2

    p_star = brentq(lambda p: p / v_of(p) ** 2 - r * c / ind, 1.0, 6000.0**2 / (4 * r) * 0.999,
                    rtol=1e-12)
    res = analyze(_one_source(r, ind, c, load))
    isl = res["islands"][0]
    assert isl["limited_by"] == "stability"
    assert isl["cpl_stability_margin_W"] == pytest.approx(p_star, rel=5e-6)
    assert isl["max_transferable_power_W"] == pytest.approx(6000.0**2 / (4 * r), rel=1e-12)
    if load:
        assert isl["scale"] == pytest.approx(p_star / load, rel=5e-6)
        assert res["cpl_stability_margin_W"] == pytest.approx(p_star, rel=5e-6)
    else:
        assert isl["scale"] is None
        assert res["cpl_stability_margin_W"] is None


def _islands(load_s: float) -> sg.Scenario:
    """P–Q (joined) and S (its line to Q open): a generator on P, one on S, loads on Q, S."""
    units = (sg.Unit(name="G1", kind=sg.UnitKind.GENERATOR, R=0.1, L=1e-3, bus="P"),
             sg.Unit(name="G2", kind=sg.UnitKind.GENERATOR, R=0.15, L=1.2e-3, bus="S"))
    grid = sg.Grid(units=units, V_ref=6000.0,
                   buses=(Bus(name="P", C=5e-3), Bus(name="Q", C=3e-3),
                          Bus(name="S", C=4e-3)),
                   lines=(Line(name="LPQ", src="P", dst="Q", R=0.02, L=1e-4),
                          Line(name="LQS", src="Q", dst="S", R=0.02, L=1e-4, closed=False)))
    profile = sg.LoadProfile(cpl=(sg.Constant(value_W=8e6, bus="Q"),
                                  sg.Constant(value_W=load_s, bus="S")))
    return replace(sg.paper_scenario(), grid=grid, profile=profile)


def test_an_island_that_collapses_leaves_the_other_islands_figures():
    """S alone can carry 6000²/(4·0.15) = 60 MW: at 70 MW it collapses, while P–Q keeps
    the power flow, modes and margin it has with S at 5 MW (islands do not couple)."""
    heavy, light = analyze(_islands(70e6)), analyze(_islands(5e6))
    assert [isl["buses"] for isl in heavy["islands"]] == [["P", "Q"], ["S"]]
    assert heavy["islands"][1]["collapsed"]
    assert "70.0] MW" in heavy["islands"][1]["message"]
    assert not heavy["islands"][0]["collapsed"]
    assert heavy["cpl_stability_margin_W"] is None
    for key in ("power_flow", "cpl_stability_margin_W", "max_transferable_power_W"):
        assert heavy["islands"][0][key] == light["islands"][0][key], key
    # the ship's margin: all loads scaled by the smaller island scale, over the live load
    scales = [isl["scale"] for isl in light["islands"]]
    assert light["cpl_stability_margin_W"] == pytest.approx(min(scales) * 13e6, rel=1e-12)


def test_a_rating_the_operating_point_exceeds_is_noted():
    """G1 (R = 0.05 Ω) would carry 2/3 of 20 MW in droop, above its 5 MW rating: the power
    flow is that of the equations without limits, and the island says so."""
    units = (sg.Unit(name="G1", kind=sg.UnitKind.GENERATOR, R=0.05, L=1e-3, P_max=5e6),
             sg.Unit(name="G2", kind=sg.UnitKind.GENERATOR, R=0.1, L=1e-3))
    sc = replace(sg.paper_scenario(), grid=sg.Grid(units=units, C_eq=0.01, V_ref=6000.0),
                 profile=sg.LoadProfile(cpl=(sg.Constant(value_W=20e6),)))
    isl = analyze(sc)["islands"][0]
    assert len(isl["notes"]) == 1
    assert isl["notes"][0].startswith("G1 carries")
    assert "above its rating 5.000 MW" in isl["notes"][0]
