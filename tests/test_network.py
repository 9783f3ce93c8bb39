"""Networks (docs/model.md §11) against references that do not come from shipgrid's model.

The reference plant here is written from the grid description alone, loop by loop over
buses, lines and units (Kirchhoff's current law at each bus, Ohm's and Faraday's laws on each
branch), in NumPy; SciPy solves and integrates it. The single-bus results of the code before
networks existed are stored in ``tests/data/paper_before_networks.npz`` (written by the
pre-network tree's ``run_scenario``: paper under droop, CS-I and CS-II, 20 s).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import root

import shipgrid as sg
from shipgrid.cli import main
from shipgrid.controllers.solvers import AUTO_SQP, Auto
from shipgrid.errors import ConfigError
from shipgrid.plant.events import Event
from shipgrid.plant.grid import Bus, Grid, Line
from shipgrid.plant.paper import paper_grid
from shipgrid.plant.profiles import LoadProfile, paper_profile
from shipgrid.plant.signals import Constant
from shipgrid.scenario import Scenario, load_scenario, paper_scenario, two_zone_scenario
from shipgrid.settings import SimulationSettings
from shipgrid.studies.analysis import analyze

DATA = Path(__file__).parent / "data"


class NetworkPlant:
    """The network equations of docs/model.md §11.1, from the grid description, by hand.

    State: bus voltages, line currents, unit currents (resistive first, then
    supercapacitors), supercapacitor voltages. No limits, no state of charge.
    """

    def __init__(self, grid: Grid, open_lines: tuple[str, ...] = ()) -> None:
        self.grid = grid
        self.buses = [b.name for b in grid.buses]
        self.units = [u for u in grid.units if u.kind.resistive] + [
            u for u in grid.units if not u.kind.resistive]
        self.closed = [ln.name not in open_lines for ln in grid.lines]
        self.nb, self.nl, self.nu = len(self.buses), len(grid.lines), len(self.units)
        self.nr = sum(u.kind.resistive for u in self.units)

    def rhs(self, x: np.ndarray, dv: np.ndarray, bus_load: np.ndarray) -> np.ndarray:
        g, nb, nl, nu = self.grid, self.nb, self.nl, self.nu
        v, il, iu, vc = x[:nb], x[nb:nb + nl], x[nb + nl:nb + nl + nu], x[nb + nl + nu:]
        out = np.zeros_like(x)
        for b, bus in enumerate(g.buses):
            inflow = sum(iu[k] for k, u in enumerate(self.units) if u.bus == bus.name)
            for i, ln in enumerate(g.lines):
                inflow += il[i] * ((ln.dst == bus.name) - (ln.src == bus.name))
            out[b] = (inflow - bus_load[b] / v[b]) / bus.C
        for i, ln in enumerate(g.lines):
            va, vb = v[self.buses.index(ln.src)], v[self.buses.index(ln.dst)]
            out[nb + i] = (va - vb - ln.R * il[i]) / ln.L if self.closed[i] else 0.0
        for k, u in enumerate(self.units):
            vk = v[self.buses.index(u.bus)]
            if u.kind.resistive:
                out[nb + nl + k] = (g.V_ref + dv[k] - u.R * iu[k] - vk) / u.L
            else:
                j = k - self.nr
                out[nb + nl + k] = (g.V_ref - u.R * iu[k] - vc[j] - vk) / u.L
                out[nb + nl + nu + j] = iu[k] / u.C
        return out


def _bus_loads(profile: LoadProfile, grid: Grid, t: float) -> np.ndarray:
    """P_b at t, summed here from the signals of each bus (not from LoadProfile.loads)."""
    return np.array([sum(float(s.value(t)) for s in (*profile.cpl, *profile.ppl)
                         if s.bus == b.name) for b in grid.buses])


# ---- the single bus is what it was -------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("controller", ["primary", "nmpc-central", "nmpc-local"])
def test_paper_is_unchanged_by_networks(controller):
    # relative 1e-9 of each signal's range: the single-bus code path evaluates the same
    # expressions as before networks existed (droop bit for bit). The arrays were made with
    # CVODES by BDF (pinned here: Adams–Moulton is the default now) as the plant integrator
    # and qpOASES on every QP of the SQP that auto picks; the strict runs here take that path.
    # The SQP stops now once its iterate is within 1e-6 V, A of the solution by the
    # contraction estimate, a step earlier than the SQP that made the arrays (whose extra step
    # put it ≈ 1e-10 away): the NMPC's strict loops differ by that stopping error, measured
    # 6e-9 of the ranges and 1.3e-8 relative on the metrics, and are held to 1e-7 and 1e-6.
    ref = np.load(DATA / "paper_before_networks.npz")
    sc = paper_scenario().with_controller(controller)
    strict = replace(sc, simulation=replace(sc.simulation, integrator="cvodes", multistep="bdf"))
    nmpc = None
    if controller != "primary":
        nmpc = sg.NMPC(sg.GridModel(sc.grid), sc.nmpc, sc.simulation.t_s, controller[5:],
                       strategy=replace(AUTO_SQP, bounds_first=False))
        assert Auto().resolve(nmpc.ocp) == AUTO_SQP
    # The default path (the compiled DOP853 plant steps, the certified bounds-only QP first)
    # is held to the integrators' own accuracy. States and inputs: 5e-7 of the range, where
    # CVODES at the default tolerances is off the tight reference by 1.3e-5 V and 3.3e-5 A on
    # this closed loop (≈ 1e-7 of a supercapacitor current's range; the SQP's 1e-6 stop adds
    # ≈ 1e-8 of the inputs'). Metrics: relative 1e-4, as the sampled MAPE of CS-I averages
    # deviations of only ≈ 0.26 V, which an error of 1.3e-5 V moves by 5e-5 of itself.
    runs = {(1e-9, 1e-9) if nmpc is None else (1e-7, 1e-6):
            sg.run_scenario(strict, controller=nmpc), (5e-7, 1e-4): sg.run_scenario(sc)}
    for (tol, metric_tol), run in runs.items():
        for part, ours in (("x", run.result.x), ("u", run.result.u)):
            theirs = ref[f"paper-{controller}-{part}"]
            scale = np.maximum(np.abs(theirs).max(axis=0), 1.0)
            assert np.max(np.abs(ours - theirs) / scale) < tol
        m = run.metrics
        np.testing.assert_allclose(
            [m["voltage_mape_pct"], m["operating_cost"], m["Vo_min"], m["Vo_max"],
             m["voltage_mape_continuous_pct"]], ref[f"paper-{controller}-m"], rtol=metric_tol)


# ---- steady state and modes ----------------------------------------------------------------
@pytest.fixture(scope="module")
def two_zone_analysis() -> dict:
    return analyze(two_zone_scenario())["islands"][0]


def test_power_flow_against_scipy(two_zone_analysis):
    # SciPy's hybrid root solver on the hand-written network at the t = 0 loads (tolerance
    # 1e-12): the same state within 1e-6 V and A
    sc = two_zone_scenario()
    plant = NetworkPlant(sc.grid)
    loads = _bus_loads(sc.profile, sc.grid, 0.0)
    n = plant.nb + plant.nl + plant.nu + plant.nu - plant.nr
    scale = np.concatenate([[b.C for b in sc.grid.buses], [ln.L for ln in sc.grid.lines],
                            [u.L for u in plant.units],
                            [u.C for u in plant.units if not u.kind.resistive]])
    start = np.zeros(n)
    start[:plant.nb] = sc.grid.V_ref
    ref = root(lambda x: plant.rhs(x, np.zeros(plant.nr), loads) * scale, start, tol=1e-12)
    assert ref.success
    ours = np.array(list(two_zone_analysis["power_flow"].values()))
    np.testing.assert_allclose(ours, ref.x, atol=1e-6)
    # Kirchhoff: the sources deliver the load and the lines' losses
    il = ref.x[plant.nb:plant.nb + plant.nl]
    losses = sum(ln.R * i**2 for ln, i in zip(sc.grid.lines, il, strict=True))
    v_unit = [ref.x[plant.buses.index(u.bus)] for u in plant.units]
    delivered = np.dot(v_unit, ref.x[plant.nb + plant.nl:plant.nb + plant.nl + plant.nu])
    assert delivered == pytest.approx(loads.sum() + losses, rel=1e-9)


def test_eigenvalues_against_a_finite_difference_jacobian(two_zone_analysis):
    # central differences of the hand-written network (step 1e-4 V or A): truncation
    # O(h²·f''') ≈ 1e-8 of the entries; the eigenvalues agree to 1e-4 relative
    sc = two_zone_scenario()
    plant = NetworkPlant(sc.grid)
    loads = _bus_loads(sc.profile, sc.grid, 0.0)
    x0 = np.array(list(two_zone_analysis["power_flow"].values()))
    h = 1e-4
    zero = np.zeros(plant.nr)
    jac = np.column_stack([(plant.rhs(x0 + h * e, zero, loads) - plant.rhs(x0 - h * e, zero,
                                                                          loads)) / (2 * h)
                           for e in np.eye(len(x0))])
    ref = np.linalg.eigvals(jac)
    ours = [complex(*m["eigenvalue"]) for m in two_zone_analysis["modes"]]
    ours += [z.conjugate() for z in ours if abs(z.imag) > 1e-9]
    assert len(ours) == len(ref)
    for z in ref:
        assert min(abs(z - w) for w in ours) < 1e-4 * max(1.0, abs(z))
    # the least-damped modes are the cables' (≈ 500–830 Hz), a line current taking part
    first = two_zone_analysis["modes"][0]
    assert 400 < first["frequency_Hz"] < 900
    assert first["damping_ratio"] < 0.02
    assert any(k.startswith("I_XT") or k.startswith("I_L") for k in first["states"])


def test_a_split_ship_is_analysed_per_island():
    sc = two_zone_scenario()
    lines = tuple(replace(ln, closed=ln.name not in ("XT1", "XT2")) for ln in sc.grid.lines)
    res = analyze(replace(sc, grid=replace(sc.grid, lines=lines)))
    assert [isl["buses"] for isl in res["islands"]] == [["Z1P", "Z2P"], ["Z1S", "Z2S"]]
    for isl in res["islands"]:
        assert isl["stable"]
        assert isl["limited_by"] in ("stability", "transferable power")
    assert [k for k in res["islands"][0]["power_flow"] if k.startswith("Vo")] == [
        "Vo_Z1P", "Vo_Z2P"]
    assert "I_XT1" not in res["islands"][0]["power_flow"]  # an open line has no state
    # the ship loses stability when its first island does, all loads scaled together
    scales = [isl["scale"] for isl in res["islands"]]
    assert res["cpl_stability_margin_W"] == pytest.approx(min(scales) * 20e6, rel=1e-9)


# ---- the merged bus --------------------------------------------------------------------
def _two_bus_paper(r: float, ind: float) -> Scenario:
    """The paper ship on two buses A, B (half of C_eq each) joined by one line.

    The generators and SCa on A, the batteries and SCb on B, the CPL on A, the PPL on B.
    """
    on_a = {"SGa", "SGb", "SCa"}
    units = tuple(replace(u, bus="A" if u.name in on_a else "B") for u in paper_grid().units)
    # each bus weighs half in the NMPC's tracking cost, so that the two together weigh as
    # the one bus (the band rows, one per bus, are the same rows twice)
    grid = Grid(units=units, V_ref=6000.0, buses=(Bus(name="A", C=0.005, weight=0.5),
                                                  Bus(name="B", C=0.005, weight=0.5)),
                lines=(Line(name="AB", src="A", dst="B", R=r, L=ind),))
    prof = paper_profile()
    prof = LoadProfile(cpl=tuple(replace(s, bus="A") for s in prof.cpl),
                       ppl=tuple(replace(s, bus="B") for s in prof.ppl))
    sc = replace(paper_scenario(), grid=grid, profile=prof)
    return replace(sc, simulation=replace(sc.simulation, t_final=4.5))


@pytest.mark.slow
def test_two_buses_joined_by_a_negligible_line_are_the_merged_bus():
    # R = 20 µΩ (≤ 0.06 V at the ≈ 3 kA the line carries), L = 0.1 µH: the line's mode
    # (≈ 10 kHz, decay R/2L = 100/s) rings for a few ms after each edge; at the samples and
    # in the sharing the two buses are the paper's one bus of C_eq = C_A + C_B within 0.1 V
    # and 0.5 A, under droop and under CS-I (4.5 s: the start of the 8 MW pulse at 4 s)
    for controller in ("primary", "nmpc-central"):
        merged = sg.run_scenario(replace(paper_scenario(), simulation=replace(
            paper_scenario().simulation, t_final=4.5)).with_controller(controller)).result
        net = sg.run_scenario(_two_bus_paper(2e-5, 1e-7).with_controller(controller)).result
        assert net.complete
        for b in ("A", "B"):
            assert np.max(np.abs(net.signal(f"Vo_{b}") - merged.Vo)) < 0.1
        for u in merged.unit_names:
            assert np.max(np.abs(net.signal(f"I_{u}") - merged.signal(f"I_{u}"))) < 0.5


# ---- the two-zone ship -----------------------------------------------------------------
@pytest.fixture(scope="module")
def two_zone_runs() -> dict[str, sg.Run]:
    """The three controllers on ``two-zone`` (CS-II on its first 7 s: the pulse, the
    propulsion step), the NMPCs on ``two-zone-split`` (to 2 s after the split)."""
    out = {}
    for name in ("two-zone", "two-zone-split"):
        controllers = ("primary", "nmpc-central", "nmpc-local") if name == "two-zone" else (
            "nmpc-central", "nmpc-local")
        sc = load_scenario(name)
        if name == "two-zone-split":  # 2 s after the split at 10 s
            sc = replace(sc, simulation=replace(sc.simulation, t_final=12.0))
        for c in controllers:
            run_sc = sc
            if c == "nmpc-local" and name == "two-zone":  # the slowest: its first 7 s
                run_sc = replace(sc, simulation=replace(sc.simulation, t_final=7.0))
            out[f"{name}:{c}"] = sg.run_scenario(run_sc.with_controller(c))
    return out


@pytest.mark.slow
def test_two_zone_holds_every_bus_within_the_band(two_zone_runs):
    for key, run in two_zone_runs.items():
        assert run.result.complete, (key, run.result.message)
        buses = run.metrics["buses"]
        assert set(buses) == {"Z1P", "Z1S", "Z2P", "Z2S"}
        for name, fig in buses.items():
            # continuous-time: no bus leaves ±4 % at any time, events included
            assert fig["time_outside_4pct_s"] == 0.0, (key, name)
            assert 0.96 * 12e3 < fig["Vo_min"], (key, name)
            assert fig["Vo_max"] < 1.04 * 12e3, (key, name)
            assert fig["dead_s"] == 0.0
        if key.endswith("primary"):
            continue
        # the NMPCs restore the voltage: the mean deviation is a fraction of droop's (1.03 %)
        droop = two_zone_runs["two-zone:primary"].metrics["voltage_mape_pct"]
        assert run.metrics["voltage_mape_pct"] < 0.2 * droop, key


@pytest.mark.slow
def test_two_zone_shares_as_its_droop_says(two_zone_runs):
    # droop and CS-I keep the 2:1 sharing of the two PGMs (R = 0.2 and 0.1 Ω): the ratio of
    # their powers is R_2/R_1 = 0.5 up to the bus-voltage differences (< 0.02 %) and the
    # settling within the 1 s windows (1 %)
    for c in ("primary", "nmpc-central"):
        ratio = two_zone_runs[f"two-zone:{c}"].metrics["sharing_ratio"]["PGM1/PGM2"]
        assert ratio == pytest.approx(0.5, rel=0.02)
    assert len(two_zone_runs["two-zone:nmpc-central"].metrics["islands"]) == 1


@pytest.mark.slow
def test_two_zone_split_islands_survive_and_share_per_island(two_zone_runs):
    for c in ("nmpc-central", "nmpc-local"):
        run = two_zone_runs[f"two-zone-split:{c}"]
        islands = run.metrics["islands"]
        assert [isl["buses"] for isl in islands] == [["Z1P", "Z2P"], ["Z1S", "Z2S"]]
        assert all(isl["live"] for isl in islands)
        assert all(f["detected_at"] == pytest.approx(10.05) for f in run.metrics["faults"])
        ratios = {k: v for isl in islands for k, v in isl["sharing_ratio"].items()}
        assert set(ratios) == {"PGM1/B2", "PGM2/B1"}
        if c == "nmpc-central":
            # one δV per island keeps each island's droop sharing: P_PGM1/P_B2 = R_B2/R_PGM1
            # = 1.8/0.2 = 9 and P_PGM2/P_B1 = 0.9/0.1 = 9, to the 1 s windows' settling (2 %)
            assert ratios["PGM1/B2"] == pytest.approx(9.0, rel=0.02)
            assert ratios["PGM2/B1"] == pytest.approx(9.0, rel=0.02)
            t = run.result.t[:-1]
            du = run.result.u
            names = list(run.result.model.input_names)
            after = t >= 10.05 - 1e-9
            before = t < 10.05 - 1e-9
            col = {n: du[:, names.index(f"dV_{n}")] for n in ("PGM1", "PGM2", "B1", "B2")}
            assert np.array_equal(col["PGM1"][before], col["PGM2"][before])
            assert np.array_equal(col["PGM1"][after], col["B2"][after])
            assert np.array_equal(col["PGM2"][after], col["B1"][after])
            assert not np.array_equal(col["PGM1"][after], col["PGM2"][after])


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["pi-central", "pi-local", "linear-mpc"])
def test_the_baselines_run_on_a_network_and_follow_the_split(controller):
    # 10–12 s of two-zone-split: each island keeps its band; after the detection delay the
    # central PI and the central linear MPC act with one δV per island
    sc = load_scenario("two-zone-split")
    sc = replace(sc, simulation=replace(sc.simulation, t_final=12.0)).with_controller(controller)
    run = sg.run_scenario(sc)
    assert run.result.complete, run.result.message
    for name, fig in run.metrics["buses"].items():
        assert fig["time_outside_4pct_s"] == 0.0, name
    assert run.metrics["voltage_mape_pct"] < 0.5  # restored (droop alone: 1.03 %)
    names = list(run.result.model.input_names)
    du = run.result.u[run.result.t[:-1] >= 10.05 - 1e-9]
    col = {n: du[:, names.index(f"dV_{n}")] for n in ("PGM1", "PGM2", "B1", "B2")}
    if controller != "pi-local":
        assert np.array_equal(col["PGM1"], col["B2"])
        assert np.array_equal(col["PGM2"], col["B1"])
        assert not np.array_equal(col["PGM1"], col["PGM2"])


def test_an_island_without_a_source_is_blacked_out_and_the_ship_runs_on(tmp_path):
    # B1 trips at 1 s; at 2 s XT1 and LS open: Z1S is alone without a generator or battery
    sc = replace(two_zone_scenario(), simulation=SimulationSettings(t_final=3.0), events=(
        Event(kind="trip", time=1.0, unit="B1"),
        Event(kind="breaker", time=2.0, line="XT1"), Event(kind="breaker", time=2.0, line="LS")))
    run = sg.run_scenario(sc)
    assert run.result.complete, run.result.message
    out = run.write(tmp_path / "r")
    summary = json.loads((out / "summary.json").read_text())
    blackout = [f["blackout"] for f in summary["faults"] if "blackout" in f]
    assert blackout == [{"buses": ["Z1S"], "shed_W": 2e6}]
    assert summary["buses"]["Z1S"]["dead_s"] == pytest.approx(1.0)
    assert [isl["live"] for isl in summary["islands"]] == [True, False]
    # a blackout is a caveat of the run, named in its status (not only in faults[])
    assert summary["status"] == "degraded"
    dark = [r for r in summary["status_reasons"] if "blacked out" in r]
    assert len(dark) == 1, dark
    assert "Z1S (dead 1.00 s)" in dark[0], dark
    assert "2 MW" in dark[0], dark
    assert "breaker of XT1 opened" in dark[0] or "breaker of LS opened" in dark[0]
    ts = run.result.to_pandas()
    dead = ts["t"] > 2.0
    assert (ts.loc[dead, "Vo_Z1S"] == 0).all()
    assert (ts.loc[dead, "P_load_Z1S"] == 0).all()
    # open lines: zero to the integrator's round-off (their rate is identically 0)
    assert (ts.loc[dead, ["I_XT1", "I_LS"]].abs() < 1e-12).all().all()
    for b in ("Z1P", "Z2P", "Z2S"):  # the rest holds its band
        assert summary["buses"][b]["time_outside_4pct_s"] == 0.0


@pytest.mark.slow
def test_a_network_run_re_integrated_independently(two_zone_runs):
    # every step of the two-zone CS-I run on 2.9–3.6 s (the 6 MW pulse from 3 s), from the recorded
    # state with the recorded δV and loads, integrated by SciPy's Radau (rtol 1e-10,
    # atol 1e-6) on the hand-written network: within 0.05 V and 0.5 A at the next sample
    run = two_zone_runs["two-zone:nmpc-central"]
    res = run.result
    worst_v, worst_i = reintegration_errors(res, two_zone_scenario(), 2.9, 3.6)
    assert worst_v < 0.05
    assert worst_i < 0.5


def reintegration_errors(res, sc, t0: float, t1: float) -> tuple[float, float]:
    """The worst state errors (V, A) at the next sample of every step of ``res`` on
    [t0, t1): each integrated by SciPy's Radau (rtol 1e-10, atol 1e-6) on the hand-written
    network, from the recorded state with the recorded δV and the loads of ``sc``."""
    plant = NetworkPlant(res.grid)
    n_e = plant.nb + plant.nl + plant.nu + plant.nu - plant.nr
    worst_v = worst_i = 0.0
    for k in range(int(round(t0 / res.t_s)), int(round(t1 / res.t_s))):
        loads = _bus_loads(sc.profile, sc.grid, float(res.t[k]) + 1e-9)
        sol = solve_ivp(lambda _t, x, k=k, d=loads: plant.rhs(x, res.u[k], d),
                        (0.0, res.t_s), res.x[k, :n_e], method="Radau", rtol=1e-10, atol=1e-6)
        err = np.abs(sol.y[:, -1] - res.x[k + 1, :n_e])
        worst_v = max(worst_v, err[:plant.nb].max(), err[plant.nb + plant.nl + plant.nu:].max())
        worst_i = max(worst_i, err[plant.nb:plant.nb + plant.nl + plant.nu].max())
    return worst_v, worst_i


# ---- descriptions ------------------------------------------------------------------------
def test_the_two_zone_scenario_round_trips_through_toml(tmp_path, capsys):
    assert main(["scenario", "show", "two-zone-split"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "tz.toml"
    path.write_text(text)
    again = Scenario.from_toml(path)
    assert again.grid == two_zone_scenario().grid
    assert again.profile == load_scenario("two-zone-split").profile
    assert again.events == load_scenario("two-zone-split").events


@pytest.mark.parametrize("change, words", [
    (lambda g: {**g, "lines": [{**g["lines"][0], "to": "Z9"}]},
     r"grid.lines\[0\].to \(line LP\): no bus named"),
    (lambda g: {**g, "units": [{**g["units"][0], "bus": ""}, *g["units"][1:]]},
     r"grid.units\[0\].bus \(unit PGM1\)"),
    (lambda g: {**g, "C_eq": 0.01}, "grid.C_eq"),
    (lambda g: {**g, "lines": [{**g["lines"][0], "L": 0.0}]}, "L of line LP"),
    (lambda g: {**g, "buses": [{**g["buses"][0], "Cx": 1.0}]}, r"grid.buses\[0\]: unknown key"),
])
def test_bad_networks_are_refused_naming_the_field(change, words):
    data = two_zone_scenario().to_dict()
    data["grid"] = change(data["grid"])
    with pytest.raises(ConfigError, match=words):
        Scenario.from_dict(data)


def test_a_load_on_an_unknown_bus_is_refused():
    data = two_zone_scenario().to_dict()
    data["profile"]["cpl"][0]["bus"] = "Z9"
    with pytest.raises(ConfigError, match=r"profile.cpl\[0\].bus"):
        Scenario.from_dict(data)
    single = paper_scenario().to_dict()
    single["profile"]["cpl"][0]["bus"] = "Z1P"
    with pytest.raises(ConfigError, match="one bus"):
        Scenario.from_dict(single)
    with pytest.raises(ConfigError, match=r"events\[0\].line: no line named 'XX'"):
        replace(two_zone_scenario(), events=(Event(kind="breaker", time=1.0, line="XX"),))
    assert Constant(value_W=1.0, bus="Z1P").to_dict()["bus"] == "Z1P"


def test_events_that_change_nothing_are_warned_of():
    # the two-zone lines start closed: opening XT1 twice (the second time in a file listed
    # first), closing LS while closed, and a unit tripped twice are each warned of once;
    # reopening XT1 after closing it again is not
    from shipgrid.studies.run import scenario_warnings

    events = (Event(kind="breaker", time=3.0, line="XT1"),
              Event(kind="breaker", time=1.0, line="XT1"),
              Event(kind="breaker", time=2.0, line="LS", closed=True),
              Event(kind="trip", time=1.0, unit="B1"), Event(kind="trip", time=1.5, unit="B1"),
              Event(kind="breaker", time=4.0, line="XT1", closed=True),
              Event(kind="breaker", time=5.0, line="XT1"))
    warned = [w for w in scenario_warnings(replace(two_zone_scenario(), events=events))
              if "changes nothing" in w]
    assert warned == [
        "events[4] at t = 1.5 s trips B1, which has already tripped: it changes nothing",
        "events[2] at t = 2 s sets the breaker of LS closed, as it already is: it changes "
        "nothing",
        "events[0] at t = 3 s sets the breaker of XT1 open, as it already is: it changes "
        "nothing"]


@pytest.mark.slow
def test_cli_runs_and_analyses_a_network_with_its_report(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", "two-zone", "--quiet", "--set", "simulation.t_final=1",
                 "--out", str(out)])
    assert code in (0, 3)
    html = (out / "report.html").read_text()
    assert 'id="buses"' in html
    assert 'id="islands"' in html
    for bus in ("Z1P", "Z1S", "Z2P", "Z2S"):
        assert f"<td>{bus}</td>" in html
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert "Vo" not in header
    assert {"Vo_Z1P", "I_LP", "P_load_Z2P"} <= set(header)
    assert main(["analyze", "two-zone", "--out", str(tmp_path / "an")]) == 0
    page = (tmp_path / "an" / "report.html").read_text()
    res = json.loads((tmp_path / "an" / "analysis.json").read_text())
    assert f"{res['cpl_stability_margin_W'] / 1e6:.3f} MW" in page
    assert "Island 1: Z1P, Z1S, Z2P, Z2S" in page
    assert "<table" in page


def test_prediction_errors_of_a_network_run():
    # the comparison's open-loop prediction check on a network: the loads of every bus,
    # the NMPC's Radau map within a few volts of the recorded plant a sample ahead (the
    # cables' ≈ 500–830 Hz ringing, which the 50 ms prediction does not resolve, is the rest)
    from shipgrid.studies.compare import prediction_errors

    sc = replace(two_zone_scenario(), simulation=SimulationSettings(t_final=1.0))
    rows = {r["model"]: r for r in prediction_errors(sg.run_scenario(sc))}
    radau = rows["nonlinear, Radau 2x3"]
    assert radau["samples"] == 11
    assert radau["err_1_mean_V"] < 1.0
    assert radau["err_max_V"] < 20.0
    assert all(np.isfinite(r["err_max_V"]) for r in rows.values())


@pytest.mark.slow
def test_the_problems_of_the_planned_topologies_are_built_before_the_run():
    # two-zone-split under the linear MPC: with nmpc.prebuild (the default) the controller
    # the detection hands over is the one prepared before the run, its QP already built;
    # without, a new one that builds its QP when first used (inside that step). Checked by
    # what is built, not by timing; the closed loops are the same either way
    from shipgrid.controllers.factory import make_controller
    from shipgrid.plant.events import planned_models
    from shipgrid.plant.model import GridModel

    sc = load_scenario("two-zone-split").with_controller("linear-mpc")
    model = GridModel(sc.grid)
    split = planned_models(model, sc.events)[-1]
    for flag in (True, False):
        nmpc = replace(sc.nmpc, prebuild=flag)
        ctrl = make_controller(sc.controller, model, nmpc, sc.simulation.t_s, None)
        later = ctrl.prepare(planned_models(model, sc.events)).adapted(split)
        assert later.model == split
        assert ("solver" in later.qp.__dict__) is flag  # built in advance, or not yet
    sc = replace(sc, simulation=replace(sc.simulation, t_final=10.5))
    runs = {flag: sg.run_scenario(replace(sc, nmpc=replace(sc.nmpc, prebuild=flag)))
            for flag in (True, False)}
    np.testing.assert_array_equal(runs[True].result.u, runs[False].result.u)


def test_a_bus_without_a_source_at_the_start_is_refused_naming_it(tmp_path, capsys):
    """A bus no closed line joins to a generator or battery has no voltage to start from:
    ``run`` refuses it in one line naming the bus (``analyze`` reports its island dead)."""
    sc = two_zone_scenario()
    grid = replace(sc.grid, buses=(*sc.grid.buses, Bus(name="ISO", C=2e-3)))
    path = tmp_path / "iso.toml"
    path.write_text(replace(sc, grid=grid).to_toml())
    assert main(["run", "--quiet", "--out", str(tmp_path / "r"), str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == ("shipgrid: error: grid: 'ISO' has no generator or battery on its island "
                       "at t = 0 (no closed line to one): give it a source or close a line to one")
    assert not (tmp_path / "r" / "summary.json").exists()


def test_a_network_run_shows_in_a_notebook_and_plots_its_buses():
    """The notebook view and the default plot of a network run draw every bus voltage
    ``Vo_<bus>`` (there is no single ``Vo`` signal on a network)."""
    sc = replace(two_zone_scenario(), simulation=SimulationSettings(t_final=0.2))
    run = sg.run_scenario(sc)
    assert "<img" in run._repr_html_()
    assert "<img" in run.result._repr_html_()
    fig = run.result.plot()
    labels = [line.get_label() for ax in fig.axes for line in ax.get_lines()]
    assert {"Vo_Z1P", "Vo_Z1S", "Vo_Z2P", "Vo_Z2S"} <= set(labels)


def test_a_network_of_one_bus_is_its_own_capacitance_and_reads_back():
    # one bus of C = 2 mF (grid.C_eq left at its default 10 mF) with one source: the
    # stability margin is the closed form P = V² R C / L with the bus's C, not C_eq; and the
    # grid written as TOML (no lines) reads back as the same grid
    from shipgrid.plant.grid import Unit, UnitKind

    unit = Unit(name="G", kind=UnitKind.GENERATOR, R=0.2, L=2e-3, psi=0.002, bus="A")
    grid = Grid(units=(unit,), V_ref=12000.0, buses=(Bus(name="A", C=0.002),), lines=())
    sc = replace(two_zone_scenario(), grid=grid, events=(),
                 profile=LoadProfile(cpl=(Constant(value_W=5e6, bus="A"),), ppl=()))
    # at the limit P/V² = R C/L on the source's line V = V_ref − R P/V: V = V_ref/(1 + R²C/L)
    # (as tests/test_analysis.py derives it); analyze's bisection stops at 1e-6 relative
    v_star = 12000.0 / (1 + 0.2**2 * 0.002 / 2e-3)
    p_star = 0.2 * 0.002 / 2e-3 * v_star**2  # 26.6 MW; with C_eq's 10 mF it would be 5×
    margin = analyze(sc)["islands"][0]["cpl_stability_margin_W"]
    assert margin == pytest.approx(p_star, rel=5e-6)
    assert Scenario.from_dict(sc.to_dict()).grid == grid


@pytest.mark.slow
def test_sharing_is_reported_for_every_topology_island_by_island():
    """`two-zone-split` under droop: one island of four buses until the cross-ties open at
    10 s, then port (PGM1, B2) and starboard (PGM2, B1) apart. Each topology's ratios are
    those of droop's steady state, P_k = V_b(k)·(V_ref − V_b(k))/R_k at the sampled bus
    voltages of its steady windows (the last 1 s before 14 s, 16 s and the end: 1e-3, the
    currents' remaining transient)."""
    run = sg.run_scenario(sg.load_scenario("two-zone-split"))
    r, g = run.result, run.scenario.grid
    tops = run.metrics["sharing_by_topology"]
    assert [(t["from_s"], t["to_s"]) for t in tops] == [(0.0, 10.0), (10.0, 20.0)]
    assert [i["buses"] for i in tops[1]["islands"]] == [["Z1P", "Z2P"], ["Z1S", "Z2S"]]
    units = {u.name: u for u in g.units}

    def droop_power(name, idx):
        u = units[name]
        v = r.x[idx, g.bus_names.index(u.bus)]
        return float(np.mean(v * (g.V_ref - v) / u.R))

    windows = [np.flatnonzero((r.t >= e - 1.0 - 1e-9) & (r.t < e - 1e-9))
               for e in (14.0, 16.0, 20.05)]
    for pair, island in (("PGM1/B2", 0), ("PGM2/B1", 1)):
        a, b = pair.split("/")
        expected = np.mean([droop_power(a, w) / droop_power(b, w) for w in windows])
        assert tops[1]["islands"][island]["sharing_ratio"][pair] == pytest.approx(expected,
                                                                                rel=1e-3)
    assert "PGM1/PGM2" in tops[0]["islands"][0]["sharing_ratio"]
