"""The continuous-time voltage figures against references that do not come from shipgrid:
closed forms for a sinusoid, and the hand-written plant of conftest integrated by SciPy on a
0.05 ms grid for the paper runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PAPER_BREAKPOINTS, PAPER_PLANT, paper_load

import shipgrid as sg
from shipgrid.envelope import BANDS, batch_envelope

V_REF = 6000.0


def test_sinusoid_against_closed_forms():
    # Vo = V_ref + A sin(ωt) over whole periods, cut into two sampling intervals of 5 periods
    # each and an integration segment boundary inside the first. Closed forms: extremes
    # V_ref ± A; time with |sin| > β is T (1 − 2 asin(β)/π); mean |Vo − V_ref| = 2A/π.
    a, w = 150.0, 2 * math.pi * 150.0
    period = 2 * math.pi / w
    h = period / 8  # the grid of 8 points per period that the plant integration uses
    segs = []
    for k, (lo, hi) in enumerate([(0.0, 2.3 * period), (2.3 * period, 5 * period),
                                  (5 * period, 10 * period)]):
        t = np.linspace(lo, hi, math.ceil((hi - lo) / h) + 1)
        segs.append((0 if k < 2 else 1, t, V_REF + a * np.sin(w * t), a * w * np.cos(w * t)))
    env, _ = batch_envelope(segs, V_REF, h)
    assert env.n == 2
    # Hermite error bound (ωh)⁴/384·A = 0.0037·150 V ≈ 0.59 V: the extremes within 0.6 V,
    # and the error estimate must cover the true error.
    for k in range(2):
        assert env.v_max[k] == pytest.approx(V_REF + a, abs=0.6)
        assert env.v_min[k] == pytest.approx(V_REF - a, abs=0.6)
        assert abs(env.v_max[k] - V_REF - a) <= env.error_V[k]
        for j, band in enumerate(BANDS):
            beta = band * V_REF / a
            expected = 5 * period * (1 - 2 * math.asin(beta) / math.pi) if beta < 1 else 0.0
            # a crossing time is off by (value error)/(slope) ≲ 0.6 V / (A ω cos) ≈ 1 µs at
            # the ±1 % crossings (20 of them): 50 µs covers it
            assert env.outside[k, j] == pytest.approx(expected, abs=5e-5)
        # ∫|Vo − V_ref| over 5 periods = 5 T · 2A/π; the Hermite error is ≲ 0.4 % of it
        assert env.abs_dev[k] == pytest.approx(5 * period * 2 * a / math.pi, rel=4e-3)
    assert env.t_max[0] == pytest.approx(period / 4, abs=period / 50)


def _time_beyond(c: np.ndarray, level: float, above: bool) -> float:
    """Measure of {s ∈ [0, 1]: p(s) > level} (or < level) from NumPy's roots of p − level."""
    roots = np.roots([c[3], c[2], c[1], c[0] - level])
    cuts = np.sort([r.real for r in roots if abs(r.imag) < 1e-12 and 0 < r.real < 1])
    edges = np.r_[0.0, cuts, 1.0]
    mid = 0.5 * (edges[:-1] + edges[1:])
    value = c[0] + mid * (c[1] + mid * (c[2] + mid * c[3]))
    return float(np.sum(np.diff(edges)[(value > level) if above else (value < level)]))


def test_band_crossings_of_random_cubics_against_numpys_roots():
    """The time outside each band on 400 random Hermite intervals (one interval each, up to
    two extremes inside, values within ±6 % of V_ref): against the roots of p − level that
    NumPy's companion-matrix eigenvalues give. Tolerance 1e-9 of an interval: the roots of a
    cubic by eigenvalues are good to about that near a double root, where a crossing grazes
    a band; the envelope's own crossings stop at 1e-12."""
    rng = np.random.default_rng(7)
    h = 1e-4
    segs, cs = [], []
    for k in range(400):
        v = V_REF * (1 + rng.uniform(-0.06, 0.06, 2))
        dv = V_REF * rng.uniform(-0.3, 0.3, 2) / h
        segs.append((k, np.array([0.0, h]), v, dv))
        dvv, m0, m1 = v[1] - v[0], h * dv[0], h * dv[1]
        cs.append([v[0], m0, 3 * dvv - 2 * m0 - m1, -2 * dvv + m0 + m1])
    env, _ = batch_envelope(segs, V_REF, h)
    for k, c in enumerate(np.array(cs)):
        for j, band in enumerate(BANDS):
            expected = h * (_time_beyond(c, V_REF * (1 + band), True)
                            + _time_beyond(c, V_REF * (1 - band), False))
            assert env.outside[k, j] == pytest.approx(expected, abs=1e-9 * h)


def _fine_figures(pieces, step: float) -> dict[str, float]:
    """Extremes, band times (by linear interpolation of the crossings) and the continuous
    MAPE of the reference on a grid of at most ``step`` inside every piece."""
    t_all, v_all = [], []
    for a, b, sol in pieces:
        t = np.linspace(a, b, max(2, math.ceil((b - a) / step)) + 1)
        t_all.append(t)
        v_all.append(sol(t)[0])
    out = {"Vo_min": min(v.min() for v in v_all), "Vo_max": max(v.max() for v in v_all)}
    for band in BANDS:
        total = 0.0
        for t, v in zip(t_all, v_all, strict=True):
            dev = np.abs(v - V_REF) - band * V_REF
            # fraction of each grid interval outside: linear between the end values
            d0, d1 = dev[:-1], dev[1:]
            frac = np.where((d0 > 0) & (d1 > 0), 1.0, 0.0)
            cross = (d0 > 0) != (d1 > 0)
            f = np.where(cross, np.where(d0 > 0, d0, d1) / np.abs(d0 - d1 + 1e-300), 0.0)
            total += float(np.sum(np.diff(t) * (frac + f)))
        out[f"time_outside_{band * 100:.0f}pct_s"] = total
    total_abs = sum(np.trapezoid(np.abs(v - V_REF), t) for t, v in zip(t_all, v_all,
                                                                          strict=True))
    out["voltage_mape_continuous_pct"] = total_abs / (V_REF * 20.0) * 100
    return out


def _compare(metrics: dict, ref: dict) -> None:
    # Issue tolerances: extremes within 1 V, band times within 5 ms; the continuous MAPE
    # within 0.1 % of itself (the reference's trapezoid at 50 µs resolves the ringing to
    # (ωh)²/12 ≈ 2e-4).
    assert metrics["Vo_min"] == pytest.approx(ref["Vo_min"], abs=1.0)
    assert metrics["Vo_max"] == pytest.approx(ref["Vo_max"], abs=1.0)
    for band in BANDS:
        key = f"time_outside_{band * 100:.0f}pct_s"
        assert metrics[key] == pytest.approx(ref[key], abs=5e-3)
    assert metrics["voltage_mape_continuous_pct"] == pytest.approx(
        ref["voltage_mape_continuous_pct"], rel=1e-3)


@pytest.mark.slow  # paper_reference: a 15 s SciPy integration (its other users are slow too)
def test_primary_paper_run_against_fine_reference(paper_primary_run, paper_reference):
    """Droop: the Radau reference of conftest, read every 0.05 ms."""
    _, _, pieces = paper_reference
    m = sg.compute_metrics(paper_primary_run, PAPER_BREAKPOINTS)
    ref = _fine_figures(pieces, 5e-5)
    _compare(m, ref)
    # the figures are not the sampled ones: the ringing between samples is seen
    assert m["Vo_min"] < m["Vo_min_sampled"] - 50.0


@pytest.mark.slow  # paper_reference, as above
def test_the_zoomable_voltage_figure_draws_the_continuous_extremes(paper_primary_run,
                                                                    paper_reference):
    """The page's zoomable Vo figure: the sampled trace says it is sampled, and the dotted
    extremes between the samples reach the reference's continuous extremes (1 V, as above;
    the page's float32 adds < 1e-3 V at 6 kV), which the samples miss by tens of volts."""
    import base64

    from shipgrid.plots.interactive import voltage_figure

    def values(series):
        return np.frombuffer(base64.b64decode(series["bdata"]), np.float32)

    _, _, pieces = paper_reference
    ref = _fine_figures(pieces, 5e-5)
    top = {tr["name"].split(",")[0]: values(tr["y"])
           for tr in voltage_figure({"primary": paper_primary_run})["data"] if tr["yaxis"] == "y"}
    assert set(top) == {"Vo (samples)", "continuous max of Vo between the samples",
                        "continuous min of Vo between the samples"}
    assert top["continuous max of Vo between the samples"].max() == pytest.approx(
        ref["Vo_max"], abs=1.0)
    assert top["continuous min of Vo between the samples"].min() == pytest.approx(
        ref["Vo_min"], abs=1.0)
    assert top["Vo (samples)"].min() > ref["Vo_min"] + 50.0


@pytest.mark.slow
def test_cs1_paper_run_against_replay():
    """CS-I on ``paper``: its recorded inputs replayed through the hand-written plant by
    SciPy DOP853 (rtol 1e-10), interval by interval, read every 0.05 ms."""
    run = sg.run_scenario(sg.paper_scenario().with_controller("nmpc-central"))
    r = run.result
    pieces = []
    x = r.x[0]
    samples = [x]
    for k in range(r.n_steps):
        a, b = r.t[k], r.t[k + 1]
        edges = [a, *(e for e in PAPER_BREAKPOINTS if a < e < b), b]
        out, ps = PAPER_PLANT.integrate(x, paper_load, edges, [b], u=r.u[k], method="DOP853")
        pieces += ps
        x = out[0]
        samples.append(x)
    ref = _fine_figures(pieces, 5e-5)
    _compare(run.metrics, ref)
    # the closed loop's plant at every sample: within 0.05 V and 0.5 A
    err = np.abs(np.asarray(samples) - r.x).max(axis=0)
    assert err[0] < 0.05, err
    assert err[1:7].max() < 0.5, err
    assert run.status is sg.RunStatus.COMPLETE, run.status_reasons
    # the figures of the issue that found the sampled ones wanting: the ringing reaches
    # ≈ ±130 V and leaves ±1 % for ≈ 0.09 s, where the samples say 5993–6009 V and 0 s
    assert ref["Vo_min"] < 5900
    assert ref["Vo_max"] > 6100
    assert run.metrics["time_outside_1pct_s_sampled"] == 0.0
    assert run.metrics["time_outside_1pct_s"] > 0.05


def test_a_plant_too_fast_for_any_grid_is_refused_naming_the_grid() -> None:
    """C_eq of 1e-148 F makes a mode of ≈ 5e147 rad/s: its envelope grid would not fit in
    memory. The run is refused with a ConfigError naming the grid, not a NumPy error."""
    from dataclasses import replace

    from shipgrid.envelope import MAX_POINTS_PER_SAMPLE, envelope_step
    from shipgrid.errors import ConfigError

    assert envelope_step(np.array([-1e3 + 2e4j]), 0.05) > 0  # a plausible mode is fine
    lam = 2 * np.pi * MAX_POINTS_PER_SAMPLE / (8 * 0.05) * 1.01  # just past the limit
    with pytest.raises(ConfigError, match="envelope points per sample"):
        envelope_step(np.array([-lam]), 0.05)
    sc = sg.paper_scenario()
    bad = replace(sc, grid=replace(sc.grid, C_eq=1e-148),
                  simulation=replace(sc.simulation, t_final=0.1))
    with pytest.raises(ConfigError, match="^grid: the plant's fastest mode"):
        sg.run_scenario(bad)
