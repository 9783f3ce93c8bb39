"""Loads that do not follow their schedule (shipgrid.plant.deviation): the Ornstein–Uhlenbeck
draw against its exact moments, the plant's profile against the schedule, and the run's
plan, forecast and record."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from shipgrid.controllers.primary import PrimaryControl
from shipgrid.errors import ConfigError
from shipgrid.loop.plan import RunPlan
from shipgrid.plant.deviation import POINTS_PER_SAMPLE, LoadDeviation, ou_path
from shipgrid.plant.paper import paper_grid
from shipgrid.plant.profiles import LoadProfile
from shipgrid.plant.signals import Constant, Pulse, Step
from shipgrid.plant.uncertainty import UncertaintySettings
from shipgrid.scenario import paper_scenario
from shipgrid.settings import SimulationSettings
from shipgrid.simulate import close_loop

T_S = 0.05


def _profile() -> LoadProfile:
    return LoadProfile(cpl=(Constant(value_W=18e6), Step(time=0.2, value_W=6e6)),
                       ppl=(Pulse(start=0.1, duration=0.1, value_W=8e6),))


def test_ou_path_has_the_exact_moments() -> None:
    """Over M = 4000 paths from ξ_0 = 0, Var ξ_n = σ²(1 − a^{2n}) and the lag-one
    correlation of the stationary part is a, a = e^{−Δt/τ}: exact for the exact
    discretisation. Tolerance 4 standard errors of the estimates (√(2/M) ≈ 2.2 % of the
    variance, 1/√M ≈ 1.6 % for the correlation) — a failure by chance is ~1e-4 likely."""
    m, n, dt, tau, sigma = 4000, 40, 0.005, 0.05, 0.3
    rng = np.random.default_rng(7)
    paths = np.stack([ou_path(n, dt, tau, sigma, rng) for _ in range(m)])
    a = math.exp(-dt / tau)
    assert np.all(paths[:, 0] == 0.0)
    var = sigma**2 * (1 - a ** (2 * n))
    assert paths[:, n].var() == pytest.approx(var, rel=4 * math.sqrt(2 / m))
    corr = np.corrcoef(paths[:, n - 1], paths[:, n])[0, 1]
    exact = a * math.sqrt((1 - a ** (2 * (n - 1))) / (1 - a ** (2 * n)))
    assert corr == pytest.approx(exact, abs=4 / math.sqrt(m))


def test_the_plant_draws_the_schedule_times_one_plus_xi() -> None:
    """At every grid point t_i = i t_s/10 the plant's P_CPL is the schedule's times 1 + ξ_i
    (to 1e-6 W, round-off of 2e7 W sums); the pulsed load is the schedule's; the same seed
    draws the same loads, another seed others."""
    grid, profile = paper_grid(), _profile()
    dev = LoadDeviation(sigma_pct=5.0, tau=2.0, seed=3)
    drawn = dev.applied(profile, grid, 0.5, T_S)
    dt = T_S / POINTS_PER_SAMPLE
    t = np.arange(round(0.5 / dt) + 1) * dt
    xi = dev.paths(len(t) - 1, dt, 1)[:, 0]
    want = profile.loads(t, grid)[:, 0] * (1 + xi)
    np.testing.assert_allclose(drawn.loads(t, grid)[:, 0], want, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(drawn.loads(t, grid)[:, 1], profile.loads(t, grid)[:, 1])
    assert np.std(xi) > 0.0
    again = dev.applied(profile, grid, 0.5, T_S).loads(t, grid)
    np.testing.assert_array_equal(again, drawn.loads(t, grid))
    other = replace(dev, seed=4).applied(profile, grid, 0.5, T_S).loads(t, grid)
    assert not np.array_equal(other, drawn.loads(t, grid))


def test_the_plan_forecasts_the_schedule_and_records_the_plant() -> None:
    """With a deviation the forecast rows are the schedule's (exactly those of the plan
    without one), the integration restarts every t_s/10 and the recorded loads are what the
    plant drew; without one the plant's profile is the schedule itself."""
    grid, profile = paper_grid(), _profile()
    settings = SimulationSettings(t_final=0.3, t_s=T_S)
    plain = RunPlan.build(grid, profile, settings)
    assert plain.profile is plain.forecast_profile and plain.on_schedule() is plain
    plan = RunPlan.build(grid, profile, settings, deviation=LoadDeviation(5.0, 2.0, 1))
    np.testing.assert_array_equal(plan.schedule(3), plain.schedule(3))
    assert plan.event_times == plain.event_times
    assert len(plan.inner_breakpoints[2]) == POINTS_PER_SAMPLE - 1
    result = close_loop(plan, PrimaryControl(4))
    np.testing.assert_array_equal(result.loads, plan.profile.loads(plan.t, grid))
    assert np.max(np.abs(result.loads[:, 0] - plain.loads()[:, 0])) > 1e3
    assert plan.on_schedule().profile is plan.forecast_profile


def test_a_scenario_with_a_deviation() -> None:
    """The scenario's plan draws the deviation; the settings refuse a σ beyond 50 % and a
    non-positive τ, naming the field."""
    sc = replace(paper_scenario(), uncertainty=UncertaintySettings(load_sigma_pct=5.0))
    assert sc.uncertainty.active
    plan = sc.plan()
    assert plan.profile is not plan.forecast_profile
    with pytest.raises(ConfigError, match="uncertainty.load_sigma_pct"):
        UncertaintySettings(load_sigma_pct=60.0)
    with pytest.raises(ConfigError, match="uncertainty.load_tau"):
        UncertaintySettings(load_sigma_pct=5.0, load_tau=0.0)


def test_each_pulse_moves_by_its_own_seeded_shift_and_keeps_its_energy() -> None:
    """A train of 400 pulses and a single pulse, jitter σ_t = 20 ms: the shifts are
    N(0, σ_t²) — their sample standard deviation within 15 % of σ_t (the estimate's
    relative standard error is 1/√(2·401) ≈ 3.5 %: over 4 of them), their mean within
    4 σ_t/√401 of 0 — each pulse keeps its height and length (the energy drawn is the
    schedule's, whatever the shifts), the same seed draws the same shifts and another
    seed others, and the constant-power loads are untouched without a σ."""
    from shipgrid.plant.signals import PulseTrain

    train = PulseTrain(start=1.0, on=0.05, off=0.2, count=400, value_W=2e6)
    single = Pulse(start=0.01, duration=0.1, value_W=8e6)
    jitter = LoadDeviation(0.0, 2.0, seed=3, jitter=0.02)
    moved = jitter.jittered((single, train))
    assert len(moved) == 401 and all(isinstance(p, Pulse) for p in moved)
    scheduled = np.r_[single.start, 1.0 + np.arange(400) * 0.25]
    starts = np.array([p.start for p in moved])  # type: ignore[attr-defined]
    shifts = (starts - scheduled)[1:]
    assert abs(shifts.std() - 0.02) < 0.15 * 0.02
    assert abs(shifts.mean()) < 4 * 0.02 / math.sqrt(400)
    assert starts[0] >= 0.0  # the single pulse at 10 ms may not start before 0
    assert all(p.duration == 0.05 and p.value_W == 2e6 for p in moved[1:])  # type: ignore[attr-defined]
    again = LoadDeviation(0.0, 2.0, seed=3, jitter=0.02).jittered((single, train))
    assert again == moved
    other = LoadDeviation(0.0, 2.0, seed=4, jitter=0.02).jittered((single, train))
    assert other != moved
    grid = paper_grid()
    profile = LoadProfile(cpl=(Constant(value_W=18e6),), ppl=(single, train))
    drawn = jitter.applied(profile, grid, 110.0, T_S)
    assert drawn.cpl == profile.cpl and drawn.ppl == moved
    t = np.arange(0.0, 110.0, 1e-3)
    assert np.max(drawn.loads(t, grid)[:, 1]) == 8e6  # the pulses stay pulses


def test_a_scenario_with_jittered_pulses_forecasts_the_schedule() -> None:
    sc = replace(paper_scenario(), uncertainty=UncertaintySettings(pulse_jitter=0.05, seed=2))
    assert sc.uncertainty.active
    plan = sc.plan()
    t = np.arange(0.0, sc.simulation.t_final, 1e-3)
    plant, schedule = (p.loads(t, sc.grid)[:, 1] for p in (plan.profile, plan.forecast_profile))
    assert np.any(plant != schedule)
    assert plan.profile.cpl == plan.forecast_profile.cpl
    with pytest.raises(ConfigError, match="uncertainty.pulse_jitter"):
        UncertaintySettings(pulse_jitter=-0.1)
