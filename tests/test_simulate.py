"""The closed-loop simulator against an independent integration of docs/model.md §3.

The reference (tests/conftest.py) is SciPy's Radau at rtol 1e-10, atol 1e-8 applied to a
NumPy right-hand side written from docs/model.md §3, restarted at every load breakpoint, with the
loads typed in from the scenario definitions below. shipgrid integrates with CVODES, so the
two share no code.

ACCEPTANCE (project issue): sampled states within 0.05 V (Vo, V_C) and 0.5 A (currents) of
an independent integration. Both integrators run at rtol 1e-10, so the real gap is ~1e-5;
each comparison also asserts a TIGHT bound of 1e-3 V / 1e-2 A (50–100x the gap measured
when these tests were written, still 50x inside the acceptance bound) to catch a silently
degraded integrator.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from shipgrid.controllers import Action, Controller, Preview, PrimaryControl
from shipgrid.errors import ConfigError, VoltageCollapseError
from shipgrid.metrics import voltage_mape
from shipgrid.plant.grid import Grid, Unit, UnitKind
from shipgrid.plant.paper import paper_grid
from shipgrid.plant.profiles import LoadProfile, paper_profile
from shipgrid.plant.signals import Constant, Pulse, Ramp, Step
from shipgrid.simulate import simulate

ACCEPT_V, ACCEPT_A = 0.05, 0.5  # project acceptance bound (see module docstring)
TIGHT_V, TIGHT_A = 1e-3, 1e-2  # both integrators at rtol 1e-10 (see module docstring)
T_S = 0.05


def assert_matches_reference(x, ref, plant, tight=True):
    """Compare state arrays (rows = times) entry by entry, volts and amps separately."""
    x, ref = np.atleast_2d(x), np.atleast_2d(ref)
    assert x.shape == ref.shape
    assert np.all(np.isfinite(ref))
    err = np.abs(x - ref)
    volts = np.r_[0, 1 + plant.nr + plant.ns + np.arange(plant.ns)]
    amps = 1 + np.arange(plant.nr + plant.ns)
    assert err[:, volts].max() <= ACCEPT_V
    assert err[:, amps].max() <= ACCEPT_A
    if tight:
        assert err[:, volts].max() <= TIGHT_V
        assert err[:, amps].max() <= TIGHT_A


def sample_times(t_final):
    return np.arange(round(t_final / T_S) + 1) * T_S


# ---- (a) the paper profile under primary control ------------------------------------------
def test_paper_run_shape_and_initial_state(paper_primary_run, spec):
    r = paper_primary_run
    assert r.complete
    assert r.message == "completed"
    assert len(r.t) == 401
    assert r.x.shape == (401, 9)
    assert r.u.shape == (400, 4)
    # t_k = k·t_s; 1e-12 s covers the rounding of the product (≤ a few ulp of 20 s).
    np.testing.assert_allclose(r.t, np.arange(401) * 0.05, rtol=0, atol=1e-12)
    # docs/model.md §8: x0 is the droop equilibrium at 18 MW (own np.roots solution; 1e-9 relative
    # is the bound also used in test_model for the equilibrium).
    np.testing.assert_allclose(r.x[0], spec.plant.equilibrium(18e6), rtol=1e-9, atol=1e-6)
    assert np.all(r.u == 0.0)  # primary control: δV = 0


@pytest.mark.slow
def test_paper_run_matches_independent_integration(paper_primary_run, paper_reference, spec):
    _, ref, _ = paper_reference
    assert_matches_reference(paper_primary_run.x, ref, spec.plant)


def test_paper_run_recorded_loads_are_right_limits(paper_primary_run, spec):
    r = paper_primary_run
    expected = np.array([[spec.cpl(t), spec.ppl(t)] for t in np.arange(401) * 0.05])
    # docs/outputs.md §3: the loads that hold on [t_k, t_k+1). Exact constants.
    np.testing.assert_array_equal(r.loads, expected)


def test_paper_run_table_columns(paper_primary_run):
    r = paper_primary_run
    df = r.to_pandas()
    units = ["SGa", "SGb", "Ba", "Bb", "SCa", "SCb"]
    expected = (["t", "Vo"] + [f"I_{u}" for u in units] + [f"P_{u}" for u in units]
                + ["Vc_SCa", "Vc_SCb"] + [f"dV_{u}" for u in units[:4]] + ["P_CPL", "P_PPL"])
    assert list(df.columns) == expected
    assert len(df) == 401
    # P_k = Vo·I_k (docs/model.md §3): one multiplication, so to 1e-15 relative.
    np.testing.assert_allclose(df["P_SGa"], df["Vo"] * df["I_SGa"], rtol=1e-15)
    assert np.isnan(df["dV_SGa"].iloc[-1])
    assert np.all(df["dV_SGa"].iloc[:-1] == 0.0)


# ---- (b) a pulse that starts inside a sampling interval ------------------------------------
def pulse_profile(start):
    return LoadProfile(cpl=(Constant(value_W=18e6),),
                       ppl=(Pulse(start=start, duration=0.1, value_W=8e6),))


def pulse_load(start):
    return lambda t: 18e6 + (8e6 if start <= t < start + 0.1 else 0.0)


@pytest.fixture(scope="module")
def pulse_runs(spec):
    """shipgrid and reference runs of the pulse at 1.013 s and the one shifted to 1.05 s."""
    t = sample_times(2.0)
    out = {}
    for start in (1.013, 1.05):
        r = simulate(paper_grid(), PrimaryControl(4), pulse_profile(start), t_final=2.0,
                     t_s=T_S)
        x0 = spec.plant.equilibrium(18e6)
        ref, pieces = spec.plant.integrate(x0, pulse_load(start),
                                           (0.0, start, start + 0.1, 2.0), t)
        out[start] = (r, ref, pieces)
    return out


@pytest.mark.slow
def test_inner_pulse_matches_reference(pulse_runs, spec):
    for start in (1.013, 1.05):
        r, ref, _ = pulse_runs[start]
        assert r.complete
        assert len(r.t) == 41
        assert_matches_reference(r.x, ref, spec.plant)


@pytest.mark.slow
def test_inner_pulse_breakpoint_matters(pulse_runs, spec):
    (r1, ref1, _), (r2, ref2, _) = pulse_runs[1.013], pulse_runs[1.05]
    k = 21  # t = 1.05: 37 ms into the first pulse, the instant the shifted one starts
    ref_gap = ref1[k] - ref2[k]
    # The scenario discriminates: by the reference, the bus has already sagged by volts.
    assert ref_gap[0] < -1.0
    sim_gap = r1.x[k] - r2.x[k]
    # Each run is within the tight bound of its reference, so the gaps agree to 2x that.
    assert abs(sim_gap[0] - ref_gap[0]) <= 2 * TIGHT_V
    np.testing.assert_allclose(sim_gap[1:7], ref_gap[1:7], rtol=0, atol=2 * TIGHT_A)
    # Before the first pulse starts both runs are identical (same integrator, same inputs).
    np.testing.assert_array_equal(r1.x[:21], r2.x[:21])
    # The recorded loads: right limits at the sample instants.
    assert r1.loads[20, 1] == 0.0
    assert r1.loads[21, 1] == 8e6
    assert r1.loads[23, 1] == 0.0


# ---- (c) a ramp with breakpoints inside intervals ------------------------------------------
def test_ramp_matches_reference(spec):
    prof = LoadProfile(cpl=(Constant(value_W=15e6), Ramp(start=0.512, end=1.537, value_W=9e6)))
    r = simulate(paper_grid(), PrimaryControl(4), prof, t_final=2.5, t_s=T_S)

    def load(t):
        return 15e6 + 9e6 * min(max((t - 0.512) / (1.537 - 0.512), 0.0), 1.0)

    t = sample_times(2.5)
    ref, _ = spec.plant.integrate(spec.plant.equilibrium(15e6), load,
                                  (0.0, 0.512, 1.537, 2.5), t)
    assert r.complete
    assert_matches_reference(r.x, ref, spec.plant)
    # The ramp moved the operating point: the end state is the droop equilibrium at 24 MW
    # only approximately (SC mode τ ≈ 0.85 s still decaying), so check against the reference
    # above and only the direction here.
    assert r.Vo[-1] < r.Vo[0] - 20.0


# ---- (d) dense output ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def dense_pulse_run():
    return simulate(paper_grid(), PrimaryControl(4), pulse_profile(1.013), t_final=2.0,
                    t_s=T_S, dense_dt=1e-3)


def test_dense_output_grid(dense_pulse_run):
    d = dense_pulse_run.dense
    assert d is not None
    # Time tolerances here (1e-12 s) cover the rounding of k·dt and k·t_s only.
    assert d.t[0] == 0.0
    assert d.t[-1] == pytest.approx(2.0, abs=1e-12)
    dt = np.diff(d.t)
    assert np.all(dt > 0)
    assert dt.max() <= 1e-3 + 1e-12  # dense_dt, plus float slack
    assert d.x.shape == (len(d.t), 9)
    assert d.u.shape == (len(d.t), 4)
    # Every sample instant and both inner breakpoints appear (to float rounding, 1e-12 s).
    for tk in [*sample_times(2.0), 1.013, 1.113]:
        assert np.min(np.abs(d.t - tk)) <= 1e-12
    # Loads are right limits (own load function).
    np.testing.assert_array_equal(d.loads.sum(1), [pulse_load(1.013)(t) for t in d.t])


@pytest.mark.slow
def test_dense_agrees_with_sampled_run(dense_pulse_run, pulse_runs):
    sampled = pulse_runs[1.013][0]
    d = dense_pulse_run.dense
    idx = [int(np.argmin(np.abs(d.t - tk))) for tk in sampled.t]
    # Two CVODES runs at rtol 1e-10 with different output grids (so different internal
    # steps): they agree to a few tolerance units (~2e-7 measured); 1e-4 V on Vo and 1e-3
    # on every state are still 500x inside the acceptance bound.
    np.testing.assert_allclose(d.x[idx], sampled.x, rtol=0, atol=1e-3)
    np.testing.assert_allclose(d.x[idx][:, 0], sampled.x[:, 0], rtol=0, atol=1e-4)
    np.testing.assert_allclose(dense_pulse_run.x, sampled.x, rtol=0, atol=1e-3)


@pytest.mark.slow
def test_dense_agrees_with_reference_inside_intervals(dense_pulse_run, pulse_runs, spec):
    d = dense_pulse_run.dense
    probes = [0.5, 1.013, 1.02, 1.037, 1.064, 1.1, 1.113, 1.127, 1.5, 1.999]
    idx = [int(np.argmin(np.abs(d.t - tp))) for tp in probes]
    # The reference's own dense (collocation) output of the same scenario.
    ref = spec.evaluate_pieces(pulse_runs[1.013][2], d.t[idx])
    assert_matches_reference(d.x[idx], ref, spec.plant)


class StaircaseDV:
    """δV = 10 V·k on every unit at sample k: a known, changing input."""

    name = "staircase"
    horizon = 1
    preview = Preview.HOLD

    def start(self, grid, x0, t0):
        return 0

    def step(self, t, x, forecast, memory):
        return Action(u=np.full(4, 10.0 * memory), memory=memory + 1)


def test_dense_input_is_the_one_held_on_the_interval():
    r = simulate(paper_grid(), StaircaseDV(), pulse_profile(0.113), t_final=0.3, t_s=T_S,
                 dense_dt=0.01)
    np.testing.assert_array_equal(r.u[:, 0], 10.0 * np.arange(6))
    d = r.dense
    # Input on [t_k, t_k+1) is 10 k; the last point (t = T_f) repeats the last input.
    k = np.minimum(np.floor(d.t / T_S + 1e-9).astype(int), 5)
    np.testing.assert_array_equal(d.u[:, 2], 10.0 * k)


# ---- (e) power balance ---------------------------------------------------------------------
def test_balance_residual_is_small(paper_primary_run):
    r = paper_primary_run
    assert r.balance.shape == (400,)
    # The residual is pure integrator error: energy ½C_eq Vo² ≈ 1.7e5 J and power flows
    # ≈ 3e7 W at rtol 1e-10 give ~1e-3 W. 1 W bound: 1000x margin, and still 3e-8 of the
    # load, while any wrong term in the equations would show up as kW to MW.
    assert np.max(np.abs(r.balance)) < 1.0


@pytest.fixture(scope="module")
def fine_reference(paper_reference, spec):
    """The dense reference on a grid of ≤ 50 µs per piece (piece edges included)."""
    _, _, pieces = paper_reference
    out = []
    for a, b, sol in pieces:
        n = max(2, math.ceil((b - a) / 5e-5))
        t = np.linspace(a, b, n + 1)
        out.append((t, sol(t), spec.load(0.5 * (a + b))))
    return out


@pytest.mark.slow
def test_energy_balance_over_run_against_reference(paper_primary_run, fine_reference, spec):
    r = paper_primary_run
    d_energy = 0.5 * spec.C_eq * (r.Vo[-1] ** 2 - r.Vo[0] ** 2)
    net = 0.0
    for t, x, load in fine_reference:
        p_units = x[0] * x[1:7].sum(0)
        net += np.trapezoid(p_units - load, t)
    # |ΔE| ≈ 560 J, while ∫ΣP dt ≈ 4.5e8 J. The trapezoid error on the 956 rad/s
    # transients is ≈ (ωh)²/12 of the transient energy (~1e3..1e4 J per event): with
    # h = 50 µs about 2e-4 of it, i.e. ≲ 1 J over 12 events (0.2 J measured, falling as h²).
    # Bound 2 J: 0.4 % of ΔE and 4e-9 of the energy flow, so a missing or wrong power term
    # (kW..MW over seconds, i.e. kJ..MJ) fails it.
    assert abs(net - d_energy) < 2.0
    assert d_energy < -100.0  # it is not a trivially zero comparison: the bus lost energy


@pytest.mark.slow
def test_operating_cost_against_reference(paper_primary_run, fine_reference, spec):
    cost = 0.0
    for t, x, _ in fine_reference:
        cost += np.trapezoid(spec.plant.psi @ x[1:7] ** 2, t)
    # docs/model.md §10.9: ∫Σψ_k I_k² dt ≈ 2.4e5. Σψ I² is dominated by slowly varying currents; the
    # trapezoid at 50 µs resolves it to ≲ 1e-9 relative and both trajectories agree to
    # ~1e-5 A on ~2000 A (1e-8 relative in I²): 1e-7 leaves margin (measured ~1e-10).
    assert np.sum(paper_primary_run.cost) == pytest.approx(cost, rel=1e-7)


# ---- (f) voltage MAPE ----------------------------------------------------------------------
@pytest.mark.slow
def test_primary_mape_on_paper_profile(paper_primary_run, paper_reference):
    vo = paper_primary_run.Vo
    # docs/model.md §10.1 / paper eq. 8: mean over k = 1..N of |Vo(k) − V_ref| / V_ref × 100.
    mape = float(np.mean(np.abs(vo[1:] - 6000.0)) / 6000.0 * 100.0)
    # Issue acceptance: 1.5 % ≤ MAPE ≤ 1.9 % (paper: 1.67 %).
    assert 1.5 <= mape <= 1.9
    # Same formula, same samples: only summation order differs (1e-12 relative).
    assert voltage_mape(paper_primary_run) == pytest.approx(mape, rel=1e-12)
    _, ref, _ = paper_reference
    ref_mape = float(np.mean(np.abs(ref[1:, 0] - 6000.0)) / 6000.0 * 100.0)
    # 0.05 V on every sample bounds the MAPE difference by 0.05/6000·100 %.
    assert abs(mape - ref_mape) <= ACCEPT_V / 6000.0 * 100.0


# ---- (g) collapse --------------------------------------------------------------------------
def collapse_profile():
    # 350 MW from t = 1 s: above V_ref²/(4 R_th) = 330 MW (docs/model.md §7).
    return LoadProfile(cpl=(Constant(value_W=18e6), Step(time=1.0, value_W=332e6)))


@pytest.fixture(scope="module")
def collapse_run(spec):
    return simulate(paper_grid(), PrimaryControl(4), collapse_profile(), t_final=3.0, t_s=T_S)


@pytest.mark.slow
def test_collapse_mid_run_returns_partial_result(collapse_run, spec):
    r = collapse_run
    assert not r.complete
    # Samples 0..20 (t ≤ 1.0 s, before the step) are kept; nothing after t = 1 s.
    assert len(r.t) == 21
    assert r.x.shape == (21, 9)
    assert r.u.shape == (20, 4)
    assert r.cost.shape == (20,)
    assert r.balance.shape == (20,)
    assert r.t[-1] == pytest.approx(1.0, abs=1e-12)  # 20·t_s, rounding only
    # Before the step the plant rests at the 18 MW droop equilibrium (own solution);
    # 1e-6 V / 1e-5 A: integrator drift from an exact equilibrium at rtol 1e-10.
    eq = spec.plant.equilibrium(18e6)
    np.testing.assert_allclose(r.x[:, 0], eq[0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(r.x[:, 1:7], np.broadcast_to(eq[1:7], (21, 6)), rtol=0,
                               atol=1e-5)


def test_collapse_mid_run_message_mentions_collapse(collapse_run):
    assert "collapse" in collapse_run.message.lower()


def test_initial_load_beyond_limit_raises():
    prof = LoadProfile(cpl=(Constant(value_W=331e6),))  # > 330 MW (docs/model.md §7)
    with pytest.raises(VoltageCollapseError):
        simulate(paper_grid(), PrimaryControl(4), prof, t_final=1.0, t_s=T_S)


# ---- (h) configuration errors --------------------------------------------------------------
@pytest.mark.parametrize("t_final, t_s", [(1.0, 0.3), (1.01, 0.05), (0.02, 0.05)])
def test_t_final_not_a_multiple_of_t_s(t_final, t_s):
    with pytest.raises(ConfigError, match="multiple"):
        simulate(paper_grid(), PrimaryControl(4), paper_profile(), t_final=t_final, t_s=t_s)


@pytest.mark.parametrize("t_final, t_s", [(1.0, 0.0), (1.0, -0.05), (0.0, 0.05),
                                          (math.nan, 0.05)])
def test_non_positive_times(t_final, t_s):
    with pytest.raises(ConfigError):
        simulate(paper_grid(), PrimaryControl(4), paper_profile(), t_final=t_final, t_s=t_s)


def test_bad_x0_rejected():
    with pytest.raises(ConfigError, match="x0"):
        simulate(paper_grid(), PrimaryControl(4), paper_profile(), t_final=1.0, t_s=T_S,
                 x0=np.zeros(9))


# ---- (i) a controller that returns NaN -----------------------------------------------------
class NanAfter:
    name = "nan-after"
    horizon = 1
    preview = Preview.HOLD

    def start(self, grid, x0, t0):
        return None

    def step(self, t, x, forecast, memory):
        return Action(u=np.full(4, np.nan if t >= 0.5 - 1e-9 else 0.0))


def test_nan_controller_ends_run_without_crash():
    r = simulate(paper_grid(), NanAfter(), paper_profile(), t_final=2.0, t_s=T_S)
    assert not r.complete
    assert len(r.t) == 11
    assert np.all(np.isfinite(r.x))  # samples 0..10 (t ≤ 0.5 s)
    assert r.t[-1] == pytest.approx(0.5, abs=1e-12)  # 10·t_s, rounding only
    assert "0.500" in r.message


# ---- (j) an ad hoc controller through the Controller protocol ------------------------------
class ConstantDV:
    """δV = 50 V on every resistive unit; records what the simulator hands it."""

    name = "constant-dv"
    horizon = 1
    preview = Preview.HOLD

    def __init__(self):
        self.calls = []
        self.started = []

    def start(self, grid, x0, t0):
        self.started.append((grid, np.array(x0), t0))
        return "mem0"

    def step(self, t, x, forecast, memory):
        self.calls.append((t, np.array(x), np.array(forecast), memory))
        return Action(u=np.full(4, 50.0), memory=f"mem{len(self.calls)}")


@pytest.fixture(scope="module")
def constant_dv_run():
    ctrl = ConstantDV()
    prof = LoadProfile(cpl=(Constant(value_W=18e6),))
    r = simulate(paper_grid(), ctrl, prof, t_final=15.0, t_s=T_S)
    return ctrl, r


def test_ad_hoc_controller_is_used(constant_dv_run):
    ctrl, r = constant_dv_run
    assert isinstance(ctrl, Controller)
    assert r.complete
    assert r.controller == "constant-dv"
    df = r.to_pandas()
    for name in ("SGa", "SGb", "Ba", "Bb"):
        assert np.all(df[f"dV_{name}"].iloc[:-1] == 50.0)
    # The protocol: start once at t0 = 0 with x0, step at every t_k with the measured state,
    # the memory it returned last time, and a (horizon, 2) forecast of the held load.
    assert len(ctrl.started) == 1
    assert ctrl.started[0][2] == 0.0
    np.testing.assert_array_equal(ctrl.started[0][1], r.x[0])
    assert len(ctrl.calls) == 300
    for k, (t, x, forecast, memory) in enumerate(ctrl.calls):
        assert t == pytest.approx(k * T_S, abs=1e-12)  # k·t_s, rounding only
        np.testing.assert_array_equal(x, r.x[k])
        assert memory == f"mem{k}"
        np.testing.assert_array_equal(forecast, [[18e6, 0.0]])


def test_ad_hoc_controller_steady_state_analytic(constant_dv_run, spec):
    _, r = constant_dv_run
    dv, load, v_ref = 50.0, 18e6, 6000.0
    r_i = np.array([0.05, 0.10, 0.225, 0.45])
    r_th = 1.0 / np.sum(1.0 / r_i)
    # Own closed form: Vo² − (V_ref+δV)·Vo + R_th·P = 0, upper root.
    vo = 0.5 * ((v_ref + dv) + math.sqrt((v_ref + dv) ** 2 - 4.0 * r_th * load))
    expected = np.r_[vo, (v_ref + dv - vo) / r_i, 0.0, 0.0, v_ref - vo, v_ref - vo]
    # After 15 s the slowest mode (−1.18 s⁻¹) has decayed by e^-17.7 ≈ 2e-8 of a ~50 V
    # initial offset (≈ 1e-6 V); 1e-3 V / 1e-2 A leave margin.
    np.testing.assert_allclose(r.x[-1, [0, 7, 8]], expected[[0, 7, 8]], rtol=0, atol=1e-3)
    np.testing.assert_allclose(r.x[-1, 1:7], expected[1:7], rtol=0, atol=1e-2)
    assert vo - spec.plant.equilibrium(load)[0] > 40.0  # δV did raise the bus (by ≈ 50 V)


def test_ad_hoc_controller_trajectory_matches_reference(constant_dv_run, spec):
    _, r = constant_dv_run
    t = sample_times(15.0)
    ref, _ = spec.plant.integrate(spec.plant.equilibrium(18e6), lambda _t: 18e6,
                                  (0.0, 15.0), t, u=50.0)
    assert_matches_reference(r.x, ref, spec.plant)


class ScheduleRecorder:
    name = "recorder"
    horizon = 3
    preview = Preview.SCHEDULE

    def __init__(self):
        self.forecasts = {}

    def start(self, grid, x0, t0):
        return 0

    def step(self, t, x, forecast, memory):
        self.forecasts[memory] = np.array(forecast)
        return Action(u=np.zeros(4), memory=memory + 1)


def test_schedule_forecast_is_interval_means():
    ctrl = ScheduleRecorder()
    simulate(paper_grid(), ctrl, pulse_profile(1.013), t_final=1.5, t_s=T_S)
    # Pulse 8 MW on [1.013, 1.113): by hand, its mean over [1.00, 1.05) is 8·0.037/0.05 MW,
    # over [1.05, 1.10) 8 MW, over [1.10, 1.15) 8·0.013/0.05 MW. 1e-9 relative: rounding of
    # the interval arithmetic.
    np.testing.assert_allclose(ctrl.forecasts[20], [[18e6, 8e6 * 0.037 / 0.05],
                                                    [18e6, 8e6], [18e6, 8e6 * 0.013 / 0.05]],
                               rtol=1e-9)
    np.testing.assert_allclose(ctrl.forecasts[0], [[18e6, 0.0]] * 3, rtol=0)


# ---- other grid sizes ----------------------------------------------------------------------
@pytest.mark.slow
def test_mixed_grid_simulation_matches_reference(spec):
    table = {"SC1": ("supercapacitor", 0.05, 0.0004, 5.0, 0.0),
             "G1": ("generator", 0.05, 0.001, None, 0.0),
             "B1": ("battery", 0.3, 0.0008, None, 0.0),
             "G2": ("generator", 0.1, 0.0012, None, 0.0),
             "SC2": ("supercapacitor", 0.07, 0.0005, 8.0, 0.0),
             "G3": ("generator", 0.2, 0.001, None, 0.0),
             "B2": ("battery", 0.6, 0.0009, None, 0.0),
             "SC3": ("supercapacitor", 0.04, 0.0003, 10.0, 0.0)}
    kinds = {k.value: k for k in UnitKind}
    grid = Grid(units=tuple(Unit(name=n, kind=kinds[k], R=r, L=lh, C=c)
                            for n, (k, r, lh, c, _) in table.items()), C_eq=0.02, V_ref=5000.0)
    plant = spec.make_plant(table, 0.02, 5000.0)
    prof = LoadProfile(cpl=(Constant(value_W=8e6), Step(time=0.3, value_W=4e6)))
    r = simulate(grid, PrimaryControl(5), prof, t_final=0.6, t_s=T_S)
    t = sample_times(0.6)
    ref, _ = plant.integrate(plant.equilibrium(8e6), lambda s: 8e6 + (4e6 if s >= 0.3 else 0),
                             (0.0, 0.3, 0.6), t)
    assert r.complete
    assert r.x.shape == (13, 12)
    np.testing.assert_allclose(r.x[0], plant.equilibrium(8e6), rtol=1e-9, atol=1e-6)
    assert_matches_reference(r.x, ref, plant)


@pytest.mark.parametrize("answer, words", [
    (lambda m: Action(u=np.zeros(2), memory=m), "returned δV = array([0., 0.])"),
    (lambda m: Action(u=None, memory=m), "returned δV = None"),
    (lambda m: Action(u="abc", memory=m), "returned δV = 'abc'"),
    (lambda m: Action(u=np.full(4, np.nan), memory=m), "array([nan, nan, nan, nan])"),
    (lambda m: np.zeros(4), "step() must return a shipgrid.Action, got ndarray"),
    (lambda m: Action(u=np.zeros(4), memory=m, stats="x"), "stats of type str"),
])
def test_a_controller_that_breaks_its_contract_is_named_not_a_collapse(answer, words):
    """A controller's step() that returns the wrong thing ends the run (what it computed is
    kept) with a message naming the controller and the inputs expected, and the run is
    incomplete, not a voltage collapse (as it was reported)."""
    import shipgrid as sg

    class Broken(PrimaryControl):
        def step(self, t, x, forecast, memory):
            return answer(memory) if t >= 0.1 - 1e-9 else super().step(t, x, forecast, memory)

    r = simulate(paper_grid(), Broken(4), paper_profile(), t_final=0.3, t_s=0.05)
    assert not r.complete
    assert r.n_steps == 2  # the steps before the broken one are kept
    assert r.message.startswith("stopped at t = 0.100 s: controller primary: ")
    assert words in r.message
    assert "collapse" not in r.message
    if "δV =" in words:
        assert "4 finite numbers (V), one per resistive unit: dV_SGa, dV_SGb" in r.message
    status, _ = sg.status.assess(r, sg.compute_metrics(r, ()))
    assert status is sg.RunStatus.INCOMPLETE


@pytest.mark.parametrize("kwargs, words", [
    ({"t_final": 1e9}, "must be ≤ 100000 steps, got 2e+10"),   # not a 149 GiB allocation
    ({"checkpoint_every": 0}, "checkpoint_every must be an integer >= 1"),
])
def test_simulate_refuses_what_the_scenario_refuses(kwargs, words):
    """simulate() checks its own arguments as a scenario's settings are checked."""
    args = {"t_final": 0.2, "t_s": T_S, **kwargs}
    with pytest.raises(ConfigError, match=re.escape(words)):
        simulate(paper_grid(), PrimaryControl(4), paper_profile(), **args)
