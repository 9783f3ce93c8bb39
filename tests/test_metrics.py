"""Metrics of docs/model.md §10 on hand-made results (expected values known by construction) and on
the primary-control paper run (issue acceptance for the sharing ratios)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shipgrid.controllers import StepStats, StepStatus
from shipgrid.metrics import (
    compute_metrics,
    saving_pct,
    sharing_ratios,
    solver_metrics,
    voltage_mape,
)
from shipgrid.plant.paper import paper_grid
from shipgrid.results import SimulationResult

V_REF = 6000.0
T_S = 0.1


def synthetic(vo, currents, vc=None, cost=None, balance=None, stats=()):
    """A SimulationResult of the paper grid built from hand-made arrays.

    ``currents`` columns: SGa, SGb, Ba, Bb, SCa, SCb (state order).
    """
    vo = np.asarray(vo, dtype=float)
    n1 = len(vo)
    currents = np.asarray(currents, dtype=float)
    vc = np.zeros((n1, 2)) if vc is None else np.asarray(vc, dtype=float)
    x = np.column_stack([vo, currents, vc])
    n = n1 - 1
    return SimulationResult(
        grid=paper_grid(), controller="synthetic", t_s=T_S, t=np.arange(n1) * T_S, x=x,
        u=np.zeros((n, 4)), loads=np.zeros((n1, 2)),
        cost=np.zeros(n) if cost is None else np.asarray(cost, dtype=float),
        balance=np.zeros(n) if balance is None else np.asarray(balance, dtype=float),
        stats=tuple(stats),
    )


# ---- one event at t = 1.0 s, samples every 0.1 s up to 3.0 s --------------------------------
@pytest.fixture(scope="module")
def one_event():
    n1 = 31  # t = 0.0 .. 3.0
    t = np.arange(n1) * T_S
    k = {round(tt, 1): i for i, tt in enumerate(t)}  # sample index by time
    vo = np.full(n1, V_REF)
    # Bus: sags at the event, one sample back inside ±0.1 % (6 V) at 1.4 s, out again at
    # 1.5 s, inside from 1.6 s on -> recovery time 1.6 − 1.0 = 0.6 s.
    vo[k[1.0]:k[1.4]] = 5900.0
    vo[k[1.4]] = 5995.0
    vo[k[1.5]] = 5990.0
    vo[k[1.6]:] = 6003.0
    cur = np.zeros((n1, 6))
    # SGa: 1000 A before; then 1500, 1800, 1650, 1600, 1590 A, 1600 A from 1.5 s. Powers use
    # the actual Vo, so "final" = 6003 V · 1600 A and the 2 % band is ±32 A-equivalent; the
    # last sample outside it is 1.2 s (1650 A, and 1.1 s 1800 A) -> settled at 1.3 s.
    cur[:, 0] = 1000.0
    cur[k[1.0]:, 0] = [1500, 1800, 1650, 1600, 1590] + [1600] * (n1 - k[1.5])
    # SGb: 400 A before, 800 A from 1.0 s except 700 A at 1.4 s -> settled at 1.5 s.
    cur[:, 1] = 400.0
    cur[k[1.0]:, 1] = 800.0
    cur[k[1.4], 1] = 700.0
    # Ba 300 A throughout; Bb 100 A before, 150 A from 1.0 s (settled at once).
    cur[:, 2] = 300.0
    cur[:, 3] = 100.0
    cur[k[1.0]:, 3] = 150.0
    # SCa: 0, then 500, 300, 100, 20, 5 A, 9 A at 1.5 s (9 A·6000 V = 54 kW > 50 kW), then
    # 3 A -> the SCs are back below 0.05 MW for good from 1.6 s. SCb stays 0.
    cur[k[1.0]:k[1.6], 4] = [500, 300, 100, 20, 5, 9]
    cur[k[1.6]:, 4] = 3.0
    return synthetic(vo, cur)


def test_recovery_settling_and_sc_return(one_event):
    m = compute_metrics(one_event, [1.0])
    (ev,) = m["events"]
    # window_end is t[-1] = 30·0.1 s: 1e-12 covers that product's rounding.
    assert ev["time"] == 1.0
    assert ev["window_end"] == pytest.approx(3.0, abs=1e-12)
    # Times are differences of sample instants, rounded to 1 ns by design: 1e-9 tolerance.
    assert ev["recovery_time"] == pytest.approx(0.6, abs=1e-9)
    # Slowest unit (SGb, 1.5 s) sets the DGU settling time: 0.5 s.
    assert ev["power_settling_time"] == pytest.approx(0.5, abs=1e-9)
    assert ev["sc_return_time"] == pytest.approx(0.6, abs=1e-9)
    assert m["recovery_time_mean_s"] == pytest.approx(0.6, abs=1e-9)
    assert m["power_settling_time_mean_s"] == pytest.approx(0.5, abs=1e-9)
    assert m["sc_return_time_mean_s"] == pytest.approx(0.6, abs=1e-9)
    assert m["events_not_recovered"] == 0


def test_sharing_ratios_by_construction(one_event):
    s = sharing_ratios(one_event, [1.0])
    # Window 1: the last 1 s before the event (t = 0.0 .. 0.9): SGa/SGb = 1000/400 = 2.5,
    # Ba/Bb = 300/100 = 3 (Vo is 6000 V for both units, so it cancels).
    # Window 2: the last 1 s of the run (t = 2.1 .. 3.0): 1600/800 = 2, 300/150 = 2.
    # 1e-12: ratios of means of equal constants, rounding only.
    w1, w2 = s["sharing_ratio_windows"]
    assert w1["before"] == 1.0
    assert w2["before"] == pytest.approx(3.0, abs=1e-12)  # 30·0.1 s
    assert w1["SGa/SGb"] == pytest.approx(2.5, rel=1e-12)
    assert w1["Ba/Bb"] == pytest.approx(3.0, rel=1e-12)
    assert w2["SGa/SGb"] == pytest.approx(2.0, rel=1e-12)
    assert w2["Ba/Bb"] == pytest.approx(2.0, rel=1e-12)
    assert s["sharing_ratio"]["SGa/SGb"] == pytest.approx(2.25, rel=1e-12)
    assert s["sharing_ratio"]["Ba/Bb"] == pytest.approx(2.5, rel=1e-12)


def test_a_unit_carrying_no_power_has_no_sharing_ratio(one_event):
    # Bb carries 1e-7 A (0.6 mW, an unloaded island's rounding) in the last window: no Ba/Bb
    # ratio there (NaN, not 3e9), and the mean is the first window's 3.0
    x = one_event.x.copy()
    x[21:, 1 + 3] = 1e-7  # t ≥ 2.1 s; the columns: Vo, then the currents SGa, SGb, Ba, Bb, …
    s = sharing_ratios(synthetic(x[:, 0], x[:, 1:7], x[:, 7:]), [1.0])
    w1, w2 = s["sharing_ratio_windows"]
    assert math.isnan(w2["Ba/Bb"])
    assert w1["Ba/Bb"] == pytest.approx(3.0, rel=1e-12)
    assert s["sharing_ratio"]["Ba/Bb"] == pytest.approx(3.0, rel=1e-12)


def test_short_window_is_not_a_steady_window(one_event):
    # Events at 1.0 and 1.5: the window (1.0, 1.5) is shorter than 1 s and is skipped.
    s = sharing_ratios(one_event, [1.0, 1.5])
    # 1e-12 s: t[-1] = 30·0.1 s rounding.
    assert [w["before"] for w in s["sharing_ratio_windows"]] == pytest.approx([1.0, 3.0],
                                                                              abs=1e-12)


def test_not_recovered_event():
    vo = np.full(21, V_REF)
    vo[5:] = 5950.0  # sags at 0.5 s and never returns within 6 V
    m = compute_metrics(synthetic(vo, np.full((21, 6), 100.0)), [0.5])
    assert m["events"][0]["recovery_time"] is None
    assert m["events_not_recovered"] == 1
    assert m["recovery_time_mean_s"] is None


def test_two_events_each_measured_in_its_own_window():
    vo = np.full(41, V_REF)  # t = 0 .. 4.0
    # The state is continuous, so a sag shows from the sample after each event on.
    vo[11:13] = 5900.0  # event 1 at 1.0 s: back (6000 V) from 1.3 s -> 0.3 s
    vo[21:27] = 5900.0  # event 2 at 2.0 s: back from 2.7 s -> 0.7 s
    m = compute_metrics(synthetic(vo, np.full((41, 6), 100.0)), [1.0, 2.0])
    rec = [e["recovery_time"] for e in m["events"]]
    assert rec == pytest.approx([0.3, 0.7], abs=1e-9)  # 1 ns rounding, see above
    assert m["recovery_time_mean_s"] == pytest.approx(0.5, abs=1e-9)


def test_events_outside_the_run_are_ignored():
    m = compute_metrics(synthetic(np.full(11, V_REF), np.full((11, 6), 1.0)), [0.0, 0.5, 5.0])
    assert [e["time"] for e in m["events"]] == [0.5]


# Regression: compute_metrics once raised ValueError with no events (metrics.py
# event_windows zipped [] against [t[-1]] with strict=True); fixed in commit d17f0b9.
def test_metrics_of_a_run_without_events():
    m = compute_metrics(synthetic(np.full(11, V_REF), np.full((11, 6), 1.0)), [])
    assert m["events"] == []
    assert m["recovery_time_mean_s"] is None


def test_metrics_when_all_events_lie_outside_the_run():
    m = compute_metrics(synthetic(np.full(11, V_REF), np.full((11, 6), 1.0)), [0.0, 5.0])
    assert m["events"] == []


# ---- voltage metrics, cost, balance --------------------------------------------------------
@pytest.fixture(scope="module")
def voltages():
    # Vo(0) = 3000 V must be ignored (paper eq. 8 sums k = 1..N). Deviations of the others:
    # 70 V (1.167 %), 70 V (1.167 %), 0, 300 V (5 %).
    vo = [3000.0, 5930.0, 6070.0, 6000.0, 5700.0]
    return synthetic(vo, np.full((5, 6), 10.0), cost=[1.5, 2.5, 3.0, 4.0],
                     balance=[0.1, -0.7, 0.2, 0.0])


def test_voltage_mape_by_construction(voltages):
    # (70 + 70 + 0 + 300) / 4 / 6000 × 100 = 1.8333 %; 1e-12 relative (rounding).
    assert voltage_mape(voltages) == pytest.approx(440 / 4 / 6000 * 100, rel=1e-12)


def test_band_times_cost_and_balance(voltages):
    m = compute_metrics(voltages, [])
    assert m["voltage_mape_pct"] == pytest.approx(440 / 4 / 6000 * 100, rel=1e-12)
    # Outside ±1 %: samples 1, 2, 4 -> 3 × 0.1 s; outside ±4 %: sample 4 only (sample 0,
    # at 50 %, is the initial state and is not counted, as in the MAPE). 1e-12: k·t_s.
    assert m["time_outside_1pct_s_sampled"] == pytest.approx(0.3, abs=1e-12)
    assert m["time_outside_4pct_s_sampled"] == pytest.approx(0.1, abs=1e-12)
    assert m["Vo_max_sampled"] == 6070.0
    # a hand-made result has no continuous trajectory: its continuous figures are unknown
    assert math.isnan(m["Vo_max"])
    assert m["voltage_envelope"] is None
    # Σ cost = 1.5 + 2.5 + 3 + 4 = 11 (dyadic: exact up to an ulp); max |balance| = 0.7 W.
    assert m["operating_cost"] == pytest.approx(11.0, rel=1e-15)
    assert m["power_balance_max_W"] == 0.7


def test_saving_pct():
    # docs/model.md §10.9: saving of a run against a reference, the paper's 15 % (1e-12: rounding).
    assert saving_pct(85.0, 100.0) == pytest.approx(15.0, rel=1e-12)
    assert saving_pct(120.0, 100.0) == pytest.approx(-20.0, rel=1e-12)
    assert np.isnan(saving_pct(1.0, 0.0))


def test_solver_metrics():
    stats = [StepStats(solve_time=0.001, iterations=5),
             StepStats(solve_time=0.002, iterations=7, status=StepStatus.FALLBACK_SHIFT),
             StepStats(solve_time=0.010, iterations=30, status=StepStatus.FALLBACK_DROOP,
                       slack=2.5)]
    m = solver_metrics(synthetic(np.full(4, V_REF), np.ones((4, 6)), stats=stats))
    # Median 2 ms, max 10 ms; p95 by linear interpolation at rank 0.95·2 = 1.9:
    # 2 + 0.9·(10 − 2) = 9.2 ms. 1e-12 relative: float arithmetic on ms.
    assert m["solve_time_ms"]["median"] == pytest.approx(2.0, rel=1e-12)
    assert m["solve_time_ms"]["p95"] == pytest.approx(9.2, rel=1e-12)
    assert m["solve_time_ms"]["max"] == pytest.approx(10.0, rel=1e-12)
    assert m["iterations"] == {"mean": pytest.approx(14.0, rel=1e-12), "max": 30}  # (5+7+30)/3
    assert m["solver_failures"] == 2
    assert m["fallbacks"] == {"fallback_shift": 1, "fallback_droop": 1}
    assert m["max_slack_V"] == 2.5
    empty = solver_metrics(synthetic(np.full(4, V_REF), np.ones((4, 6))))
    assert empty["solver_failures"] == 0
    assert empty["solve_time_ms"]["max"] == 0.0


# ---- the primary-control paper run ---------------------------------------------------------
def test_primary_paper_sharing_ratios(paper_primary_run, spec):
    s = sharing_ratios(paper_primary_run, list(spec.breakpoints))
    # Issue acceptance: steady-state sharing 2.00 ± 0.03 (droop gains R_SGb/R_SGa = 2,
    # R_Bb/R_Ba = 2).
    assert s["sharing_ratio"]["SGa/SGb"] == pytest.approx(2.0, abs=0.03)
    assert s["sharing_ratio"]["Ba/Bb"] == pytest.approx(2.0, abs=0.03)
    # The last window, recomputed from the result's own states by hand: the last 1 s of
    # samples (20 samples at 0.05 s, t = 19.05 .. 20.0).
    r = paper_primary_run
    p = r.Vo[-20:, None] * r.x[-20:, 1:5]
    mine = {"SGa/SGb": p[:, 0].mean() / p[:, 1].mean(),
            "Ba/Bb": p[:, 2].mean() / p[:, 3].mean()}
    last = s["sharing_ratio_windows"][-1]
    for key, val in mine.items():
        assert val == pytest.approx(2.0, abs=0.03)
        assert last[key] == pytest.approx(val, rel=1e-12)  # same formula, rounding only


def test_primary_paper_metrics_keys(paper_primary_run, spec):
    m = compute_metrics(paper_primary_run, list(spec.breakpoints))
    # docs/outputs.md key names.
    assert {"voltage_mape_pct", "operating_cost", "solve_time_ms"} <= set(m)
    assert set(m["solve_time_ms"]) == {"median", "p95", "max"}
    assert len(m["events"]) == len(spec.breakpoints)
    # Under droop alone the bus never returns to within 0.1 % of V_ref (it sits ≥ 1.4 %
    # low at ≥ 18 MW, docs/model.md §7), so no event recovers.
    assert m["events_not_recovered"] == len(spec.breakpoints)
    # Droop keeps the samples inside ±4 % (5760 V; at 32 MW the steady state of the
    # docs/model.md §7 quadratic is ≈ 5853 V), and outside ±1 % throughout (sag ≥ 82 V at 18 MW).
    assert m["time_outside_4pct_s_sampled"] == 0.0
    assert m["time_outside_1pct_s_sampled"] == pytest.approx(20.0, abs=1e-9)
    # Between the samples the ≈150 Hz ringing after the pulse edges undershoots the steady
    # 5853 V by ~100 V, briefly below 5760 V: a few ms in all, less than one sample.
    assert 0.0 < m["time_outside_4pct_s"] < 0.05
    assert m["Vo_min"] < 5760.0 < m["Vo_min_sampled"]
    # ... and its overshoot after the falling edges briefly lifts Vo inside ±1 %
    assert 19.5 < m["time_outside_1pct_s"] < 20.0
