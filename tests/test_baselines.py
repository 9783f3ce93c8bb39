"""The baselines: linear MPC (exact ZOH discretisation of the linearised model, one
QP per step), secondary PI restoration (central and per unit), and ``shipgrid compare``."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import PAPER_PLANT
from scipy.integrate import solve_ivp

import shipgrid as sg
from shipgrid.cli import main
from shipgrid.controllers.allocation import Mode
from shipgrid.controllers.base import StepStatus
from shipgrid.controllers.linear_mpc import (
    LinearMPC,
    LinearQP,
    discrete_linear_model,
    linearize_affine,
)
from shipgrid.controllers.pi import PIControl, tune_pi
from shipgrid.integration import PlantIntegrator
from shipgrid.metrics import flatten_metrics
from shipgrid.plant.profiles import LoadProfile, Table
from shipgrid.scenario import load_scenario
from shipgrid.settings import SimulationSettings
from shipgrid.studies.compare import compare, comparison_rows, parse_controllers

T_S = 0.05
GRID = sg.paper_grid()
MODEL = sg.GridModel(GRID)
V_REF = 6000.0


def restored_equilibrium(load: float) -> tuple[np.ndarray, float]:
    """Steady state at Vo = V_ref under a common δV: δV = R_th · P / V_ref (docs/model.md §7)."""
    r_th = 1.0 / sum(1.0 / u.R for u in GRID.resistive)
    dv = r_th * load / V_REF
    return MODEL.equilibrium(load, dv), dv


def step_scenario(times, values, t_final: float, controller: str = "primary") -> sg.Scenario:
    """The paper grid under a piecewise-constant CPL."""
    prof = LoadProfile(cpl=(Table(times=tuple(times), values=tuple(values)),), ppl=())
    return sg.Scenario(name="step", grid=GRID, profile=prof, controller=controller,
                       simulation=sg.SimulationSettings(t_final=t_final))


# ---- the linear model ----------------------------------------------------------------------
def test_discretisation_equals_integration_of_the_linearised_ode() -> None:
    """x⁺ = A_d x + B_d u + E_d d + c_d equals the affine ODE A x + B u + E d + c,
    integrated over t_s by SciPy (DOP853, rtol 1e-12) from a point away from the
    linearisation point, with other inputs and loads (all held)."""
    x_bar = MODEL.equilibrium(20e6, 40.0)
    u_bar, d_bar = np.full(4, 40.0), np.array([18e6, 2e6])
    lin = linearize_affine(MODEL, x_bar, u_bar, d_bar)
    disc = discrete_linear_model(MODEL, x_bar, u_bar, d_bar, T_S)
    x0 = x_bar + np.array([-30.0, 200.0, -100.0, 50.0, 20.0, -300.0, 150.0, 10.0, -5.0])
    u = np.array([90.0, 60.0, -20.0, 150.0])
    d = np.array([24e6, 8e6])
    sol = solve_ivp(lambda t, x: lin(x, u, d), (0.0, T_S), x0, method="DOP853", rtol=1e-12,
                    atol=1e-10)
    assert sol.success
    np.testing.assert_allclose(disc(x0, u, d), sol.y[:, -1], rtol=1e-9, atol=1e-6)
    # the affine term makes the model exact at the linearisation point: f_lin(x̄) = f(x̄)
    np.testing.assert_allclose(lin(x_bar, u_bar, d_bar), MODEL.evaluate(x_bar, u_bar, d_bar),
                               atol=1e-6)


def test_linear_model_matches_plant_near_the_operating_point() -> None:
    """One sample of the plant (CVODES) against the linear model from a perturbed state: the
    error is second order in the perturbation (halving it quarters the error) and below
    0.05 V on Vo for a 2 V / 1 MW perturbation."""
    x_bar = MODEL.equilibrium(20e6, 50.0)
    u_bar, d_bar = np.full(4, 50.0), np.array([20e6, 0.0])
    disc = discrete_linear_model(MODEL, x_bar, u_bar, d_bar, T_S)
    plant = PlantIntegrator(MODEL, SimulationSettings())
    dx = np.array([2.0, 30.0, -10.0, 5.0, 2.0, -20.0, 10.0, 1.0, -1.0])
    du, dd = np.array([5.0, 5.0, 5.0, 5.0]), np.array([1e6, 0.0])
    errs = []
    for h in (1.0, 0.5):
        x0, u, d = x_bar + h * dx, u_bar + h * du, d_bar + h * dd
        xp, _ = plant.segment(x0, u, d, np.zeros(2), T_S)
        errs.append(np.abs(disc(x0, u, d) - xp[0]))
    assert errs[0][0] < 0.05
    assert errs[0].max() < 0.2
    assert errs[1].max() == pytest.approx(errs[0].max() / 4, rel=0.1)


# ---- linear MPC ----------------------------------------------------------------------------
def test_qp_cost_is_the_ocp_cost() -> None:
    """The QP's objective at its optimum equals the docs/nmpc.md §2 cost evaluated by hand on the
    linear model's predicted states (Q(Vo−V_ref)² + R‖Δu‖² over j = 0..N−1 and the L1
    slack penalty), so the condensing and its constant term are right; qpOASES and HiGHS
    agree on the optimum."""
    settings = sg.NMPCSettings()
    x = MODEL.equilibrium(18e6)
    loads = np.tile([18e6, 0.0], (10, 1))
    loads[3:, 1] = 8e6
    lin = discrete_linear_model(MODEL, x, np.zeros(4), loads[0], T_S)
    sols = {}
    for solver in ("qpoases", "highs"):
        qp = LinearQP(MODEL, settings, T_S, Mode.CENTRAL, solver)
        p = qp.parameters(lin, x, np.zeros(1), loads)
        w, obj, _ = qp.solve(p)
        assert w is not None
        sols[solver] = (w, obj)
    w, obj = sols["qpoases"]
    qp = LinearQP(MODEL, settings, T_S)
    xs = qp.states(w, qp.parameters(lin, x, np.zeros(1), loads))
    u = qp.inputs(w)[:, 0]
    du = np.diff(np.concatenate([[0.0], u]))
    slack = sum(w[qp.s_index(j)].sum() for j in range(10))
    by_hand = (np.sum((xs[:10, 0] - V_REF) ** 2) + settings.R * np.sum(du ** 2)
               + settings.slack_weight * slack)
    assert obj == pytest.approx(by_hand, rel=1e-9)
    assert sols["highs"][1] == pytest.approx(obj, rel=1e-7)
    np.testing.assert_allclose(qp.inputs(sols["highs"][0])[:-1], qp.inputs(w)[:-1], atol=1e-3)
    # the predicted states are the linear model rolled forward
    np.testing.assert_allclose(xs[1], lin(x, np.full(4, u[0]), loads[0]), rtol=1e-12)


@pytest.mark.parametrize("linearization", ["current", "nominal"])
def test_linear_mpc_keeps_its_input_at_an_equilibrium(linearization: str) -> None:
    """At the restored equilibrium (Vo = V_ref) with its δV applied and a constant load, the
    optimum is to keep the input: cost zero, u = u₋."""
    x, dv = restored_equilibrium(18e6)
    c = LinearMPC(MODEL, sg.NMPCSettings(linearization=linearization), T_S)
    memory = replace(c.start(GRID, x, 0.0), u_prev=np.array([dv]))
    if linearization == "nominal":   # the nominal point is x with its δV
        lin = discrete_linear_model(MODEL, x, np.full(4, dv), [18e6, 0.0], T_S)
        memory = replace(memory, nominal=lin, nominal_model=c.model)
    act = c.step(0.0, x, np.tile([18e6, 0.0], (10, 1)), memory)
    assert act.stats is not None
    assert act.stats.status is StepStatus.OK
    np.testing.assert_allclose(act.u, dv, atol=1e-6)
    assert act.stats.objective == pytest.approx(0.0, abs=1e-6)


def test_linear_mpc_restores_the_voltage_after_a_step() -> None:
    """18 → 24 MW at 0.5 s on the paper grid: the bus is back within 0.1 % of V_ref two
    samples after the step and ends within 0.05 V of it; |δV| ≤ 150 V; every QP solved."""
    run = sg.run_scenario(step_scenario((0.0, 0.5), (18e6, 24e6), 2.0, "linear-mpc"))
    r = run.result
    assert r.complete
    assert r.controller == "linear-mpc"
    assert np.abs(r.u).max() <= 150.0
    k = int(round(0.6 / T_S))
    assert np.all(np.abs(r.Vo[k:] - V_REF) < 6.0)
    assert abs(r.Vo[-1] - V_REF) < 0.05
    assert run.metrics["solver_failures"] == 0
    assert run.metrics["solve_time_ms"]["median"] > 0.0


def test_nominal_linearisation_is_fixed_and_named() -> None:
    """The nominal linear MPC linearises once, at the initial state, and is named for it."""
    c = LinearMPC(MODEL, sg.NMPCSettings(linearization="nominal"), T_S)
    assert c.name == "linear-mpc-nominal"
    x0 = MODEL.equilibrium(18e6)
    mem = c.start(GRID, x0, 0.0)
    ref = discrete_linear_model(MODEL, x0, np.zeros(4), [18e6, 0.0], T_S)
    np.testing.assert_allclose(mem.nominal.A, ref.A)
    act = c.step(0.0, MODEL.equilibrium(24e6), np.tile([24e6, 0.0], (10, 1)), mem)
    assert act.memory.nominal is mem.nominal


def test_linearization_setting_is_validated_and_round_trips() -> None:
    with pytest.raises(sg.ConfigError, match="nmpc.linearization"):
        sg.NMPCSettings(linearization="tangent")
    sc = replace(sg.paper_scenario(), nmpc=sg.NMPCSettings(linearization="nominal"),
                 controller="linear-mpc")
    import tomllib

    back = sg.Scenario.from_dict(tomllib.loads(sc.to_toml()))
    assert back.nmpc.linearization == "nominal"
    assert back.controller is sg.ControllerKind.LINEAR_MPC


# ---- PI ------------------------------------------------------------------------------------
def test_pi_tuning_rule_numbers_and_closed_loop_stability() -> None:
    """The documented gains at 18 MW (Kp = 0.096, Ki = 21.1), the roots of the sampled fast
    loop at z = 0.5 and −0.1, and the full 9-state sampled loop (exact ZOH model with the PI)
    stable; the local loops' aggregate equals the central loop."""
    x0 = MODEL.equilibrium(18e6)
    g = tune_pi(MODEL, x0, T_S)
    assert g.a == pytest.approx(0.521, abs=1e-3)
    assert g.K == pytest.approx(1.014, abs=1e-3)
    assert g.kp == pytest.approx(0.096, abs=1e-3)
    assert g.ki == pytest.approx(21.1, abs=0.05)
    roots = np.sort(np.roots([1.0, -(1 - g.a * (g.kp + g.ki * T_S)), -g.a * g.kp]))
    np.testing.assert_allclose(roots, [-0.1, 0.5], atol=1e-12)
    lin = discrete_linear_model(MODEL, x0, np.zeros(4), [18e6, 0.0], T_S)
    b = lin.B.sum(1)
    c = np.zeros(9)
    c[0] = -1.0     # e = −(Vo − Vo_op) in deviation variables
    k_fb = np.concatenate([(g.kp + g.ki * T_S) * c, [1.0]])   # u = (Kp + Ki t_s) e + S
    a_cl = np.zeros((10, 10))
    a_cl[:9, :9] = lin.A
    a_cl[:9, :] += np.outer(b, k_fb)
    a_cl[9, :9] = g.ki * T_S * c
    a_cl[9, 9] = 1.0
    assert np.abs(np.linalg.eigvals(a_cl)).max() < 0.95
    loc = tune_pi(MODEL, x0, T_S, Mode.LOCAL)
    a_i = lin.B[0]
    assert np.dot(a_i, loc.beta) == pytest.approx(g.a, rel=0.02)
    assert loc.participation.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("controller", ["pi-central", "pi-local"])
def test_pi_restores_the_voltage_after_a_load_step(controller: str) -> None:
    """Integral action: after 18 → 24 MW at 0.5 s, Vo returns to V_ref (within 0.1 % in
    0.5 s, within 0.05 V at the end) although the droop alone would leave it 28 V low."""
    run = sg.run_scenario(step_scenario((0.0, 0.5), (18e6, 24e6), 3.0, controller))
    r = run.result
    assert r.complete
    assert r.controller == controller
    k = int(round(1.0 / T_S))
    assert np.all(np.abs(r.Vo[k:] - V_REF) < 6.0)
    assert abs(r.Vo[-1] - V_REF) < 0.05
    assert run.metrics["recovery_time_mean_s"] < 0.5


@pytest.mark.parametrize("controller", ["pi-central", "pi-local"])
def test_pi_anti_windup(controller: str) -> None:
    """40 MW on 0.5–1.5 s is beyond the ≈ 33 MW a ±150 V δV can restore: δV saturates (and
    never exceeds 150 V); back at 20 MW the input (pi-local: the last unit to saturate)
    leaves saturation at the next sample and
    the bus is within 0.1 % of V_ref 0.5 s later, without overshooting by more than 1 %."""
    run = sg.run_scenario(step_scenario((0.0, 0.5, 1.5), (20e6, 40e6, 20e6), 3.0, controller))
    r = run.result
    assert r.complete
    assert np.abs(r.u).max() <= 150.0 + 1e-9
    sat = (r.t[:-1] > 0.9) & (r.t[:-1] < 1.5 - 1e-9)
    assert np.all(np.abs(r.u[sat]).max(axis=1) == pytest.approx(150.0))
    k = int(round(1.5 / T_S))
    assert np.abs(r.u[k + 1]).min() < 150.0
    assert np.all(np.abs(r.Vo[k + 10:] - V_REF) < 6.0)
    assert r.Vo.max() < 1.01 * V_REF


@pytest.mark.parametrize("mode", [Mode.CENTRAL, Mode.LOCAL])
def test_pi_back_calculation_unwinds_in_one_sample(mode: Mode) -> None:
    """The control law alone: 1 s at a 40 V error saturates the output (a free integral
    would reach Ki·40·1 ≈ 840 V); the back-calculated integral stays at the bound, so one
    sample of a 1 V negative error brings δV back below 150 V (pi-local: the δV_i of the
    unit that saturated last; the others follow as the common U falls past their bounds)."""
    x0 = MODEL.equilibrium(20e6)
    c = PIControl(MODEL, T_S, mode=mode)
    mem = c.start(GRID, x0, 0.0)
    assert mem.gains.ki * 40.0 * 1.0 > 800.0
    low = np.concatenate([[V_REF - 40.0], x0[1:]])
    for _ in range(20):
        act = c.step(0.0, low, np.zeros((1, 2)), mem)
        mem = act.memory
        assert np.abs(act.u).max() <= 150.0
        assert mem.integral <= c.u_max(mem.gains) + 1e-9
    assert act.u.max() == pytest.approx(150.0)
    act = c.step(0.0, np.concatenate([[V_REF + 1.0], x0[1:]]), np.zeros((1, 2)), mem)
    assert act.u.min() < 150.0


def test_pi_local_shares_economically_and_droop_participation_is_central() -> None:
    """pi-local (economic participation α ∝ 1/ψ) at 6 MW, where no unit saturates: in
    steady state I_i ∝ 1/ψ_i (SG : B = 2.5, SGa : SGb = 1); with droop participation the
    per-unit loops reproduce the central PI exactly."""
    sc = step_scenario((0.0,), (6e6,), 3.0, "pi-local")
    r = sg.run_scenario(sc).result
    i = r.currents[-1]
    assert i[0] / i[1] == pytest.approx(1.0, abs=0.01)
    assert i[0] / i[2] == pytest.approx(2.5, abs=0.02)
    assert i[2] / i[3] == pytest.approx(1.0, abs=0.01)
    assert abs(r.Vo[-1] - V_REF) < 0.05
    central = sg.simulate(GRID, PIControl(MODEL, T_S), sc.profile, t_final=1.0, t_s=T_S)
    droop = sg.simulate(GRID, PIControl(MODEL, T_S, mode=Mode.LOCAL, participation="droop"),
                        sc.profile, t_final=1.0, t_s=T_S)
    np.testing.assert_allclose(droop.u, central.u, atol=1e-9)
    with pytest.raises(sg.ConfigError, match="participation"):
        PIControl(MODEL, T_S, mode=Mode.LOCAL, participation="greedy")


# ---- compare -------------------------------------------------------------------------------
@pytest.mark.slow
def test_compare_writes_folders_and_table(tmp_path) -> None:
    """``compare`` on a 1.5 s scenario: one run folder per controller, comparison.csv with one
    row per controller and every scalar metric (flattened), the Markdown table, figures."""
    sc = step_scenario((0.0, 0.5), (18e6, 24e6), 1.5)
    names = ["primary", "pi-central", "linear-mpc", "linear-mpc-nominal"]
    comp = compare(sc, names, tmp_path, fmt="png")
    for n in names:
        summary = json.loads((tmp_path / n / "summary.json").read_text())
        assert (tmp_path / n / "timeseries.csv").exists()
        assert summary["scenario"] == "step"
    with open(tmp_path / "comparison.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["controller"] for r in rows] == names
    flat = flatten_metrics(comp.runs["linear-mpc"].metrics)
    for key in ("voltage_mape_pct", "Vo_min", "Vo_max", "operating_cost",
                "solve_time_ms.median", "solve_time_ms.p95", "solve_time_ms.max",
                "sharing_ratio.SGa/SGb", "power_balance_max_W", "recovery_time_mean_s"):
        assert key in rows[0]
        assert key in flat
    assert "events" not in rows[0]
    assert "rating_excess_max_A" in rows[0]
    assert "saving_vs_primary_pct" in rows[0]
    by = {r["controller"]: r for r in rows}
    assert float(by["linear-mpc"]["voltage_mape_pct"]) < 0.1 < float(
        by["primary"]["voltage_mape_pct"])
    assert comp.runs["linear-mpc-nominal"].result.controller == "linear-mpc-nominal"
    for stem in ("compare_voltage", "compare_dv", "compare_powers"):
        assert (tmp_path / f"{stem}.png").stat().st_size > 0
    assert "| linear-mpc |" in (tmp_path / "comparison.md").read_text()


@pytest.mark.slow
def test_a_run_that_stops_early_has_no_saving() -> None:
    """C_eq = 0.3 mF: the bus is unstable under droop (its linearisation at t = 0 has an
    eigenvalue of real part ≈ +761 1/s), and CS-II's first move sets the divergence off, so
    it collapses within its first interval (its cost: of the no time it ran). Against a
    complete droop run on the paper's ship, the comparison gives it no saving (not 100 %),
    and no sampled extremes it never had."""
    short = replace(sg.paper_scenario(), simulation=replace(sg.paper_scenario().simulation,
                                                            t_final=2.0))
    unstable = replace(short, grid=replace(short.grid, C_eq=3e-4))
    model = sg.GridModel(unstable.grid)
    d = unstable.profile.loads(0.0, unstable.grid)
    x0 = model.operating_point(d)
    assert max(model.eigenvalues(x0, np.zeros(model.nu), d).real) > 700.0
    runs = {"primary": sg.run_scenario(short.with_controller("primary")),
            "nmpc-local": sg.run_scenario(unstable.with_controller("nmpc-local"))}
    by = {r["controller"]: r for r in comparison_rows(runs)}
    assert by["nmpc-local"]["status"] == "collapsed"
    assert not by["nmpc-local"]["complete"]
    assert np.isnan(by["nmpc-local"]["saving_vs_primary_pct"])
    assert by["primary"]["complete"]
    assert by["primary"]["saving_vs_primary_pct"] == 0.0
    run = runs["nmpc-local"]
    assert run.result.n_steps == 0  # it fails within its first interval
    assert np.isnan(run.metrics["Vo_min_sampled"])
    assert np.isnan(run.metrics["Vo_max_sampled"])


@pytest.mark.slow
def test_the_time_over_rating_is_one_rule_in_the_comparison_and_the_run(tmp_path) -> None:
    """SGa rated 1700 A and Ba 350 A under droop: the comparison's time over rating and each
    unit's ``exceeded_s`` count the samples k ≥ 1 above a rating by more than 1 % (counted here
    from the currents and powers themselves), and the largest current is of those samples."""
    sc = sg.paper_scenario()
    units = tuple(replace(u, I_max={"SGa": 1700.0, "Ba": 350.0}.get(u.name, u.I_max))
                  for u in sc.grid.units)
    sc = replace(sc, grid=replace(sc.grid, units=units),
                 simulation=replace(sc.simulation, t_final=6.0))
    comp = compare(sc, ["primary"], tmp_path, fmt="png")
    run, row = comp.runs["primary"], comp.rows[0]
    r = run.result
    i_max = np.array([u.I_max for u in r.grid.ordered_units])
    over = np.abs(r.currents[1:]) > 1.01 * i_max
    assert over.any()
    assert row["time_over_rating_s"] == pytest.approx(over.any(axis=1).sum() * r.t_s, abs=1e-12)
    for k, u in enumerate(r.grid.ordered_units):
        if np.isfinite(u.I_max):
            m = run.metrics["rating"][u.name]
            assert m["exceeded_s"] == pytest.approx(over[:, k].sum() * r.t_s, abs=1e-12)
            assert m["max_current_pct"] == pytest.approx(
                100 * np.max(np.abs(r.currents[1:, k])) / u.I_max, rel=1e-12)


def test_unknown_controller_is_a_config_error(tmp_path, capsys) -> None:
    with pytest.raises(sg.ConfigError, match="accepted.*pi-central"):
        parse_controllers("primary,pid")
    with pytest.raises(sg.ConfigError, match="more than once"):
        parse_controllers(["primary", "primary"])
    with pytest.raises(sg.ConfigError):
        compare(step_scenario((0.0,), (18e6,), 0.5), ["lqr"])
    with pytest.raises(sg.ConfigError, match="controller must be one of"):
        sg.paper_scenario().with_controller("pid")
    rc = main(["compare", "paper", "--controllers", "primary,bogus", "--out",
               str(tmp_path / "x"), "--quiet"])
    assert rc == 2
    assert "bogus" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_new_controllers_in_the_factory_and_the_stress_scenario() -> None:
    """Every new kind is built by the factory (so ``run``, ``reproduce`` and ``sweep`` accept
    it), and the built-in ``stress`` scenario loads and round-trips."""
    from shipgrid.controllers.factory import make_controller

    for kind, name in (("linear-mpc", "linear-mpc"), ("pi-central", "pi-central"),
                       ("pi-local", "pi-local")):
        c = make_controller(sg.ControllerKind(kind), MODEL, sg.NMPCSettings(), T_S)
        assert c.name == name
    sc = load_scenario("stress")
    assert sc.simulation.t_final == 10.0
    peak = max(float(sc.profile.total(t)) for t in np.arange(0, 10, 0.05))
    assert 54e6 <= peak < 58.6e6
    import tomllib

    assert sg.Scenario.from_dict(tomllib.loads(sc.to_toml())) == sc
    # the initial state exists (2 MW) and the spec plant agrees on it
    np.testing.assert_allclose(sg.GridModel(sc.grid).equilibrium(2e6),
                               PAPER_PLANT.equilibrium(2e6), rtol=1e-12)


def test_prediction_errors_separate_the_models() -> None:
    """Along a closed loop with an 18 → 24 MW step, the linear model at the current point
    predicts the next sample within 0.1 V (exact ZOH of the linearisation, the CPL term
    linearised at the measured state); the NMPC's Radau 2 × 3 collocation misses the decaying
    150 Hz bus mode after the step by volts; the nominal linear model is biased by the
    operating point moving away from 18 MW."""
    from shipgrid.studies.compare import prediction_errors

    run = sg.run_scenario(step_scenario((0.0, 0.5), (18e6, 24e6), 1.5, "linear-mpc"))
    rows = {r["model"]: r for r in prediction_errors(run)}
    cur, nom, rad = (rows["linear, current point"], rows["linear, nominal point"],
                     rows["nonlinear, Radau 2x3"])
    assert cur["samples"] == 21
    assert cur["horizon"] == 10
    assert cur["trajectory"] == "linear-mpc"
    assert cur["err_1_max_V"] < 0.1
    assert rad["err_1_max_V"] > 1.0 > cur["err_1_max_V"]
    assert nom["err_N_mean_V"] > cur["err_N_mean_V"]


def test_an_unstable_droop_operating_point_is_warned_of() -> None:
    """C_eq = 2.2 mF: the droop equilibrium at t = 0 is unstable (an eigenvalue with real
    part ≈ +22 1/s, from the linearisation, independent of any integrator), and the run's
    warnings say so, however the run itself ends; the paper's ship (C_eq = 10 mF) is not
    warned of."""
    from shipgrid.studies.run import scenario_warnings

    sc = sg.paper_scenario()
    thin = replace(sc, grid=replace(sc.grid, C_eq=2.2e-3),
                   simulation=replace(sc.simulation, t_final=0.5))
    model = sg.GridModel(thin.grid)
    d = thin.profile.loads(0.0, thin.grid)
    lam = model.eigenvalues(model.operating_point(d), np.zeros(model.nu), d)
    assert 20.0 < max(lam.real) < 25.0
    assert not any("unstable" in w for w in scenario_warnings(sc))
    run = sg.run_scenario(thin.with_controller("primary"))
    assert any("operating point at t = 0 is unstable" in w and "22.4 1/s" in w
               for w in run.warnings)
