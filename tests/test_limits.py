"""Power ratings, generator ramp rates and storage state of charge, in the grid,
the plant, the NMPC and the metrics.

References that do not come from the code under test: the analytic ramp of a rate-limited
current, energy conservation (the SOC state against the plant's independent energy
quadrature), the capacitor law ½C_phys V² for the supercapacitor's physical voltage
(integrated here with SciPy from the recorded powers), and IPOPT's plan checked row by row
against the limits written out by hand.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

import shipgrid as sg
from shipgrid.controllers.allocation import Mode
from shipgrid.controllers.ocp import OCP
from shipgrid.errors import ConfigError
from shipgrid.metrics import limit_metrics
from shipgrid.plant.grid import SOC_TAPER, Grid, Unit
from shipgrid.plant.model import GridModel
from shipgrid.plant.paper import paper_grid, paper_limits_grid

T_S = 0.05
V_REF = 6000.0


def _with(grid: Grid, **limits: dict[str, float]) -> Grid:
    return replace(grid, units=tuple(replace(u, **limits.get(u.name, {})) for u in grid.units))


def _step_profile(base: float, step: float, at: float = 0.2) -> sg.LoadProfile:
    return sg.LoadProfile(cpl=(sg.Constant(value_W=base), sg.Step(time=at, value_W=step)))


# ---- the grid description ------------------------------------------------------------------
@pytest.mark.parametrize("fields,message", [
    ({"kind": "battery", "ramp_max": 1e6}, "ramp_max of unit X is a prime-mover limit"),
    ({"kind": "generator", "E_max": 1e6}, "E_max of unit X is a storage capacity"),
    ({"kind": "battery", "soc_min": 0.2}, "soc_min of unit X needs E_max"),
    ({"kind": "battery", "E_max": 1e6, "soc0": 0.95, "soc_max": 0.9}, "soc0 of unit X must"),
    ({"kind": "battery", "E_max": 1e6, "soc_min": 0.5, "soc_max": 0.51}, "must leave more"),
    ({"kind": "battery", "E_max": 1e6, "V_rated": 800.0}, "V_rated of unit X is the physical"),
    ({"kind": "battery", "P_max": -1.0}, "P_max of unit X must be a number > 0 W"),
    ({"kind": "battery", "E_max": 1e6, "soc0": 1.5}, "soc0 of unit X must be ≤ 1"),
])
def test_bad_limits_name_the_field(fields: dict, message: str) -> None:
    """Every inconsistent limit is a ConfigError that names the unit, the field and what it
    expected."""
    with pytest.raises(ConfigError, match=message):
        Unit(name="X", R=0.1, L=1e-3, **fields)


def test_limits_round_trip_and_add_soc_states() -> None:
    """The limited paper grid survives to_dict/from_dict, and its model carries one SOC
    state per storage unit (named SOC_<unit>) after the nine of docs/model.md §4, initialised at
    soc0 by the equilibrium."""
    g = paper_limits_grid()
    assert Grid.from_dict(g.to_dict()) == g
    m = GridModel(g)
    assert m.n_electrical == 9
    assert m.nx == 13
    assert m.state_names[9:] == ("SOC_Ba", "SOC_Bb", "SOC_SCa", "SOC_SCb")
    x = m.equilibrium(18e6)
    np.testing.assert_array_equal(x[9:], [0.6, 0.6, 0.8, 0.8])
    np.testing.assert_array_equal(x[:9], GridModel(paper_grid()).equilibrium(18e6))


def test_plant_equals_model_where_no_limit_acts() -> None:
    """Inside every limit the plant's right-hand side is the model's, to round-off; beyond a
    rating the clipped branch equation is what the documented converter law gives."""
    m = GridModel(paper_limits_grid())
    x = m.equilibrium(18e6)
    x[1] += 2.0  # off equilibrium: the branches move, slower than any ramp limit
    u, d = np.full(4, 0.05), np.array([18e6, 0.0])
    plant = np.asarray(m.plant_rhs(x, u, d)).ravel()
    np.testing.assert_allclose(plant, m.evaluate(x, u, d), rtol=1e-12, atol=1e-9)
    # a δV that asks Ba for ≈ 2600 A, beyond its 9 MW rating (≈ 1520 A): the converter
    # clips the current reference, L dI/dt = R (P_max/Vo − I)
    u[2] = 500.0
    ba = paper_limits_grid().unit("Ba")
    want = ba.R * (ba.P_max / x[0] - x[3]) / ba.L
    assert float(m.plant_rhs(x, u, d)[3]) == pytest.approx(want, rel=1e-12)
    assert float(m.evaluate(x, u, d)[3]) > want + 1e5


# ---- the plant -----------------------------------------------------------------------------
def test_ramp_limited_generator_follows_the_analytic_ramp() -> None:
    """An 8 MW load step at t0 = 0.2 s under droop with SGa limited to 0.5 MW/s: once the
    bus voltage has dropped (within the first interval) SGa's current rises at exactly
    r/V_ref, I(t) = I(t1) + r/V_ref·(t − t1) from t1 = t0 + t_s on, to 1e-6 A; its sampled
    ramp never exceeds r, and the other units carry the rest (the bus holds)."""
    r = 0.5e6
    grid = _with(paper_grid(), SGa={"ramp_max": r})
    res = sg.simulate(grid, sg.PrimaryControl(4), _step_profile(18e6, 8e6), t_final=1.0,
                      t_s=T_S)
    assert res.complete
    i = res.currents[:, 0]
    k1 = int(round(0.2 / T_S)) + 1
    ramp = np.diff(i) * V_REF / T_S
    assert np.all(np.abs(ramp) <= r * (1 + 1e-6))
    expected = i[k1] + r / V_REF * (res.t[k1:] - res.t[k1])
    np.testing.assert_allclose(i[k1:], expected, atol=1e-6)  # still binding at 1 s
    free = sg.simulate(paper_grid(), sg.PrimaryControl(4), _step_profile(18e6, 8e6),
                       t_final=1.0, t_s=T_S)
    assert res.currents[-1, 2] > free.currents[-1, 2] + 50.0  # Ba takes SGa's share
    assert res.Vo.min() > 5700.0
    m = limit_metrics(res)
    assert m["ramp"]["SGa"]["exceeded_s"] == 0.0
    assert m["ramp"]["SGa"]["max_MW_per_s"] == pytest.approx(0.5, rel=1e-6)


def test_power_ratings_hold_in_the_plant() -> None:
    """Ba rated 3 MW under a 30 MW load (it would carry ≈ 3.6 MW): its power sits at the
    rating (within 1 kW, the branch following P_max/Vo with its time constant), and the
    generators' currents stay ≥ 0 after a load drop to 1 MW with a 20 MW rating."""
    grid = _with(paper_grid(), Ba={"P_max": 3e6}, SGa={"P_max": 20e6}, SGb={"P_max": 10e6})
    res = sg.simulate(grid, sg.PrimaryControl(4), _step_profile(30e6, -29e6, at=0.5),
                      t_final=1.0, t_s=T_S)
    assert res.complete
    p_ba = res.powers[:, 2]
    before = res.t < 0.5
    assert np.all(p_ba[2:] <= 3e6 + 1e3)  # from 0.1 s: x0 is the unrated droop equilibrium
    assert p_ba[before][-1] == pytest.approx(3e6, abs=1e3)
    assert np.all(res.currents[:, :2] >= -1e-6)


def test_soc_state_conserves_energy_and_sc_voltage_obeys_the_capacitor_law() -> None:
    """The SOC states against two independent computations: (i) the plant's energy
    quadrature ∫Vo·I dt, SOC = soc0 − E/E_max, to 1e-9; (ii) for a supercapacitor, the bank
    voltage from ½ C_phys V² = ½ C_phys V0² − ∫P dt with C_phys = 2E/(¾V_rated²), integrated
    here by the trapezoidal rule on a 1 ms dense output, against the reported Vsc: 0.05 V
    (the rule's error on a 1 ms grid)."""
    grid = paper_limits_grid()
    prof = _step_profile(18e6, 8e6)
    res = sg.simulate(grid, sg.PrimaryControl(4), prof, t_final=2.0, t_s=T_S, dense_dt=1e-3)
    m = res.model
    energy = np.vstack([np.zeros(len(grid.units)), np.cumsum(res.energy, axis=0)])
    for i, unit in enumerate(m.soc_units):
        k = m.soc_columns[i]
        np.testing.assert_allclose(res.x[:, m.soc_slice][:, i],
                                   unit.soc0 - energy[:, k] / unit.E_max, atol=1e-9)
    sca = grid.unit("SCa")
    c_phys = 2 * sca.E_max / (0.75 * sca.V_rated**2)
    v0 = sca.V_rated * math.sqrt(0.25 + 0.75 * sca.soc0)
    dense = res.dense
    p = dense.x[:, 0] * dense.x[:, 1 + [u.name for u in grid.ordered_units].index("SCa")]
    e_out = cumulative_trapezoid(p, dense.t, initial=0.0)
    v = np.sqrt(v0**2 - 2 * e_out / c_phys)
    reported = res.signal("Vsc_SCa")
    np.testing.assert_allclose(np.interp(res.t, dense.t, v), reported, atol=0.05)
    assert reported.min() < v0 - 1.0  # the SC did deliver energy


def test_empty_battery_stops_discharging() -> None:
    """A battery with 2 MJ and its SOC 1.5 % above its bound, under a 26 MW load: it empties
    to its bound and no further (by the taper's lag, < 1e-3 of capacity), its current
    falls to zero, and the others carry the load."""
    grid = _with(paper_grid(), Ba={"E_max": 2e6, "soc0": 0.215, "soc_min": 0.2})
    res = sg.simulate(grid, sg.PrimaryControl(4), _step_profile(18e6, 8e6), t_final=3.0,
                      t_s=T_S)
    assert res.complete
    soc = res.signal("SOC_Ba")
    assert soc.min() >= 0.2 - 1e-3
    assert soc[-1] == pytest.approx(0.2, abs=2e-3)
    assert abs(res.currents[-1, 2]) < 5.0
    assert limit_metrics(res)["soc"]["Ba"]["outside_s"] == 0.0


# ---- the NMPC ------------------------------------------------------------------------------
def test_nmpc_plan_respects_every_limit() -> None:
    """CS-II (IPOPT) at the 18 MW equilibrium of the limited paper grid with a 6 MW step
    ahead: every solve succeeds with zero slack, and the plan, checked row by row against
    the limits written out here, keeps the sampled ramps (|ΔI| ≤ r t_s/V_ref), the power
    ratings (|Vo·I| ≤ P_max) and the SOC window [soc_min + τ, soc_max − τ]; tolerances are
    IPOPT's 1e-8 on rows in amperes (1e-6 A, 1e-2 W, 1e-9 SOC)."""
    grid = paper_limits_grid()
    m = GridModel(grid)
    s = sg.NMPCSettings(solver="ipopt")
    c = sg.NMPC(m, s, T_S, Mode.LOCAL)
    x = m.equilibrium(18e6)
    forecast = np.array([[18e6, 0.0]] * 3 + [[24e6, 0.0]] * 7)
    act = c.step(0.0, x, forecast, c.start(grid, x, 0.0))
    assert act.stats.status is sg.StepStatus.OK
    assert act.stats.slack < 1e-6
    ocp = OCP(m, s, T_S, Mode.LOCAL)
    xs = ocp.states(act.memory.w)
    for k, unit in enumerate(grid.ordered_units):
        power = xs[:-1, 0] * xs[:-1, 1 + k]
        assert np.all(power <= unit.P_max + 1e-2)
        if math.isfinite(unit.ramp_max):
            steps = np.abs(np.diff(xs[:-1, 1 + k]))
            assert np.all(steps <= unit.ramp_max * T_S / V_REF + 1e-6), unit.name
    for i, unit in enumerate(m.soc_units):
        soc = xs[1:, m.n_electrical + i]
        assert np.all(soc >= unit.soc_min + SOC_TAPER - 1e-9)
        assert np.all(soc <= unit.soc_max - SOC_TAPER + 1e-9)
    # the ramp binds: the plan moves SGb by its full allowance at some stage
    steps = np.abs(np.diff(xs[:-1, 2]))
    assert steps.max() == pytest.approx(1e6 * T_S / V_REF, rel=1e-4)


@pytest.mark.slow
def test_nmpc_closed_loop_on_limited_grid_keeps_the_limits() -> None:
    """CS-II closed loop on ``paper-limits`` over the first 5 s (the 4–6 s pulse): no
    fallback, the plant's sampled ramps within their limits and the SOCs within bounds,
    and the bus within ±4 % (the paper's band) throughout."""
    sc = sg.load_scenario("paper-limits")
    sc = replace(sc.with_controller("nmpc-local"),
                 simulation=replace(sc.simulation, t_final=5.0))
    run = sg.run_scenario(sc)
    assert run.result.complete
    m = run.metrics
    assert m["solver_failures"] == 0
    assert all(r["exceeded_s"] == 0.0 for r in m["ramp"].values())
    assert all(s["outside_s"] == 0.0 for s in m["soc"].values())
    assert abs(m["Vo_min"] - V_REF) < 0.04 * V_REF
    cols = run.result.to_pandas().columns
    assert {"SOC_Ba", "SOC_Bb", "SOC_SCa", "SOC_SCb", "Vsc_SCa", "Vsc_SCb"} <= set(cols)
    assert set(m["energy_delivered_MJ"]) == {u.name for u in sc.grid.units}


@pytest.mark.slow
def test_unlimited_run_measured_against_limits() -> None:
    """The paper's CS-I over the 4 s pulse onset, measured against the limited grid: it asks
    SGa for tens of MW/s against a 2 MW/s limit (the paper ignores ramp rates)."""
    sc = replace(sg.paper_scenario().with_controller("nmpc-central"),
                 simulation=replace(sg.paper_scenario().simulation, t_final=4.5))
    res = sg.run_scenario(sc).result
    m = limit_metrics(res, paper_limits_grid())
    assert m["ramp"]["SGa"]["max_MW_per_s"] > 10.0
    assert m["ramp"]["SGa"]["exceeded_s"] > 0.0
    assert "SCa" in m["soc"]
    assert "SOC_SCa" not in res.model.state_names


@pytest.mark.slow
def test_central_nmpc_leaves_ramps_to_the_plant_and_beats_droop() -> None:
    """CS-I cannot hold a generator back with one common δV, so its OCP carries no ramp rows
    (:attr:`OCP.ramped_columns`); on ``paper-limits`` over 0–5 s it still restores the bus
    better than droop (lower voltage MAPE), with the plant's limiter keeping the ramps."""
    sc = sg.load_scenario("paper-limits")
    sc = replace(sc, simulation=replace(sc.simulation, t_final=5.0))
    assert OCP(GridModel(sc.grid), sc.nmpc, T_S, Mode.CENTRAL).ramped_columns == ()
    assert OCP(GridModel(sc.grid), sc.nmpc, T_S, Mode.LOCAL).ramped_columns == (1, 2)
    cs1 = sg.run_scenario(sc.with_controller("nmpc-central")).metrics
    droop = sg.run_scenario(sc.with_controller("primary")).metrics
    assert cs1["solver_failures"] == 0
    assert cs1["voltage_mape_pct"] < 0.8 * droop["voltage_mape_pct"]
    assert all(r["exceeded_s"] == 0.0 for r in cs1["ramp"].values())


def test_soc_prediction_matches_the_plant() -> None:
    """The OCP's SOC update (Radau quadrature at the collocation points) against the plant
    (CVODES, rtol 1e-10) fed the planned inputs over the 10-interval horizon of a CS-II plan
    with an 8 MW pulse at the third interval, on the limited grid without ramp limits (whose
    instantaneous clip the prediction does not model).

    Batteries: within 2 % of their SOC change over the horizon (measured ≤ 0.1 %).
    Supercapacitors: the Radau model damps the SC current spike of the step interval (the
    known ≈ 150 Hz ringing error: V_C off by ≈ 0.2 V), which costs ≈ 1e-3 of SOC in that
    interval; allowed 2e-3 (10 kJ on SCa), and no drift after it: the error at the end of the
    horizon is within 20 % of the one just after the step.
    """
    from shipgrid.integration import PlantIntegrator
    from shipgrid.settings import SimulationSettings

    grid = _with(paper_limits_grid(), SGa={"ramp_max": math.inf}, SGb={"ramp_max": math.inf})
    m = GridModel(grid)
    s = sg.NMPCSettings(solver="ipopt")
    c = sg.NMPC(m, s, T_S, Mode.LOCAL)
    x = m.equilibrium(18e6)
    forecast = np.array([[18e6, 0.0]] * 2 + [[18e6, 8e6]] * 8)
    act = c.step(0.0, x, forecast, c.start(grid, x, 0.0))
    ocp = OCP(m, s, T_S, Mode.LOCAL)
    w = act.memory.w
    plan, predicted = ocp.inputs(w), ocp.states(w)
    plant = PlantIntegrator(m, SimulationSettings())
    xp = [x]
    for j in range(ocp.horizon):
        xp.append(plant.segment(xp[-1], plan[j], forecast[j], np.zeros(2), T_S)[0][-1])
    soc_p = np.asarray(xp)[:, m.soc_slice]
    err = np.abs(predicted[:, m.soc_slice] - soc_p)
    for i, unit in enumerate(m.soc_units):
        change = abs(soc_p[-1, i] - soc_p[0, i])
        assert change > 0
        if unit.kind is sg.UnitKind.BATTERY:
            assert err[:, i].max() <= 0.02 * change, unit.name
        else:
            assert err[:, i].max() <= 2e-3, unit.name
            assert err[-1, i] <= 1.2 * err[3, i], unit.name


def test_load_above_the_ratings_is_refused_before_the_run(tmp_path, capsys) -> None:
    """A 100 MW load on ``paper-limits`` (ratings sum to 85.5 MW, the transferable power is
    far higher) is refused before the run with the ratings named, by the CLI too (exit 2,
    one line, no traceback; before it, only the warning that the droop operating point of
    so large a load is unstable)."""
    from shipgrid.cli import main

    sc = sg.load_scenario("paper-limits")
    sc = replace(sc, profile=sg.LoadProfile(cpl=(sg.Constant(value_W=100e6),)))
    with pytest.raises(sg.VoltageCollapseError, match="what the units' ratings let them deliver"):
        sg.run_scenario(sc)
    path = tmp_path / "big.toml"
    path.write_text(sc.to_toml())
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "85.500 MW" in err
    assert "Traceback" not in err
    *before, refusal = err.strip().splitlines()
    assert "85.500 MW" in refusal
    assert len(before) == 1
    assert "operating point at t = 0 is unstable" in before[0]


def test_linear_mpc_carries_the_ocps_limit_rows() -> None:
    """The linear MPC shares the OCP's rows: in local mode on the limited paper grid, with the
    6 MW step ahead of the NMPC test above, its QP plan keeps the sampled ramps
    |ΔI| ≤ r t_s/V_ref and the SOC window on its own linear prediction (rows affine in the
    plan: exact to qpOASES' tolerance, 1e-6 A and 1e-9), and the ramp of SGb binds as in the
    NMPC's plan; the power ratings, bilinear, are linearised (checked to 1 % of P_max)."""
    from shipgrid.controllers.linear_mpc import LinearMPC

    grid = paper_limits_grid()
    m = GridModel(grid)
    c = LinearMPC(m, sg.NMPCSettings(), T_S, Mode.LOCAL)
    assert c.qp.n_slack == 5  # s^V, s^I, s^P, s^R, s^E: the OCP's layout for this grid
    x = m.equilibrium(18e6)
    forecast = np.array([[18e6, 0.0]] * 3 + [[24e6, 0.0]] * 7)
    memory = c.start(grid, x, 0.0)
    lin = c.linear_model(x, c.qp.unit_inputs(memory.u_prev), forecast[0])
    p = c.qp.parameters(lin, x, memory.u_prev, forecast)
    w, _, _ = c.qp.solve(p)
    assert w is not None
    xs = c.qp.states(w, p)
    for k, unit in enumerate(grid.ordered_units):
        power = xs[:-1, 0] * xs[:-1, 1 + k]
        assert np.all(power <= unit.P_max * 1.01)
        if math.isfinite(unit.ramp_max):
            steps = np.abs(np.diff(xs[:-1, 1 + k]))
            assert np.all(steps <= unit.ramp_max * T_S / V_REF + 1e-6), unit.name
    for i, unit in enumerate(m.soc_units):
        soc = xs[1:, m.n_electrical + i]
        assert np.all(soc >= unit.soc_min + SOC_TAPER - 1e-9)
        assert np.all(soc <= unit.soc_max - SOC_TAPER + 1e-9)
    steps = np.abs(np.diff(xs[:-1, 2]))
    assert steps.max() == pytest.approx(1e6 * T_S / V_REF, rel=1e-3)


def test_a_current_rating_alone_bounds_the_load_before_the_run() -> None:
    """Units rated by their current only (I_max, no P_max): a load above Σ I_max·V_ref
    (δV = 0 under droop) is refused before the run, naming the current rating; one just
    below it is not refused."""
    sc = sg.load_scenario("paper")
    units = tuple(replace(u, I_max=2000.0) for u in sc.grid.units)
    grid = replace(sc.grid, units=units)
    cap = sum(u.I_max for u in units) * grid.V_ref  # 36 MW at 6 kV
    for load, refused in ((1.02 * cap, True), (0.9 * cap, False)):
        s = replace(sc, grid=grid, profile=sg.LoadProfile(cpl=(sg.Constant(value_W=load),)),
                    simulation=replace(sc.simulation, t_final=0.5))
        if refused:
            with pytest.raises(sg.VoltageCollapseError, match="I_max at V_ref"):
                sg.studies.run.check_feasible(s)
        else:
            sg.studies.run.check_feasible(s)
