"""The run's own stability check (docs/model.md §10.14): the final operating point's least
stable mode and the growth of an oscillation on the continuous trajectory.

The reference: ``shipgrid analyze``'s constant-power stability margin (bisection on the
eigenvalues of the power flow's Jacobian), and, for the growth rate, the eigenvalue and the
fit of the simulated trajectory checked against each other: they come from different places
(a linearisation at the equilibrium, the plant's integration of the nonlinear ship).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import shipgrid as sg
from shipgrid.plant.profiles import LoadProfile
from shipgrid.plant.signals import Table
from shipgrid.studies.analysis import analyze


def _ring_ship(past_margin: float, controller: str = "primary", t_final: float = 4.0):
    """`two-zone` with a third of its bus capacitance (a margin of ≈ 1.13× its load, with its
    buses inside ±4 % there), loaded ``past_margin`` × that margin from 0.5 s (90 % of it
    before: the step excites the ≈ 855 Hz mode the margin belongs to)."""
    sc = sg.load_scenario("two-zone")
    grid = replace(sc.grid, buses=tuple(replace(b, C=0.35 * b.C) for b in sc.grid.buses))
    sc = replace(sc, grid=grid)
    d0 = sc.profile.loads(np.array([0.0]), grid)[0]
    scale = analyze(sc)["islands"][0]["scale"] * past_margin
    per_bus = d0[0::2] + d0[1::2]
    profile = LoadProfile(cpl=tuple(
        Table(times=(0.0, 0.5), values=(0.9 * scale * p, scale * p), bus=b)
        for b, p in zip(grid.bus_names, per_bus, strict=True) if p > 0))
    sc = replace(sc.with_controller(controller), profile=profile, events=(),
                 simulation=replace(sc.simulation, t_final=t_final))
    return sg.run_scenario(sc)


def test_past_the_margin_the_run_is_degraded_with_its_growing_mode_named():
    run = _ring_ship(1.02)
    m = run.metrics
    mode, osc = m["final_mode"], m["growing_oscillation"]
    assert mode["exists"]
    assert not mode["stable"]
    assert 800 < mode["frequency_Hz"] < 900  # the mode analyze lists first, 855 Hz
    # the trajectory's own growth agrees with the linearisation's: within 10 % (the fit
    # spans 1.75 s of a nonlinear ship whose other modes still decay there)
    assert osc["growth_per_s"] == pytest.approx(mode["growth_per_s"], rel=0.1)
    assert osc["peak_to_peak_end_V"] > 2 * osc["peak_to_peak_start_V"]
    assert run.status.value == "degraded"
    reasons = " ".join(run.status_reasons)
    assert "is unstable: a mode of 855." in reasons
    assert "an oscillation grows" in reasons


def test_inside_the_margin_a_decaying_mode_leaves_the_run_complete():
    run = _ring_ship(0.99)
    m = run.metrics
    assert m["final_mode"]["stable"]
    assert m["final_mode"]["growth_per_s"] < 0
    assert m["growing_oscillation"]["growth_per_s"] is None
    assert run.status.value == "complete", run.status_reasons



@pytest.mark.parametrize(("scenario", "controller", "t_final"), [
    pytest.param("four-zone", "nmpc-local", 6.5, marks=pytest.mark.slow),  # a drift ahead of 6 s
    pytest.param("paper-limits", "nmpc-local", 4.5, marks=pytest.mark.slow),  # its input
    # steps ahead of the 4 s step: a ripple
])
def test_a_controller_moving_ahead_of_a_load_step_is_no_growing_oscillation(scenario, controller,
                                                                             t_final):
    """Two stretches that an undiscerning fit of the peak-to-peak per interval took for growth
    (from 0.0002 to 0.4 V, from 0.08 to 2 V): the drift and the input ripple are not
    oscillations, and both runs end at a stable point."""
    sc = sg.load_scenario(scenario).with_controller(controller)
    run = sg.run_scenario(replace(sc, simulation=replace(sc.simulation, t_final=t_final)))
    assert run.metrics["growing_oscillation"]["growth_per_s"] is None
    assert run.metrics["final_mode"]["stable"]


@pytest.mark.parametrize(("controller", "settings", "idle"), [
    ("nmpc-central", {"Q": 0.0}, True),  # no voltage term: the optimum is δV ≡ 0
    pytest.param("linear-mpc", {"Q": 0.0}, True, marks=pytest.mark.slow),
    ("nmpc-central", {}, False),
])
def test_a_controller_that_never_acts_is_said_to(controller, settings, idle):
    """δV ≡ 0 at every step while the bus sags 1.7 % on average under ``paper``'s loads: the
    run says the controller never acted; the same controller with its weights acts."""
    sc = sg.load_scenario("paper").with_controller(controller)
    sc = replace(sc, nmpc=replace(sc.nmpc, **settings),
                 simulation=replace(sc.simulation, t_final=6.0))
    run = sg.run_scenario(sc)
    said = [r for r in run.status_reasons if "it never acted" in r]
    assert bool(said) is idle, run.status_reasons
