"""shipgrid's NMPC against an established toolbox, do-mpc, on the same OCP (same cost,
bounds, soft constraints and Radau discretisation; do-mpc's own transcription and IPOPT)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import shipgrid as sg
from shipgrid.controllers.base import StepStatus
from shipgrid.scenario import zonal_scenario

# each test is 6 s of closed loop under shipgrid's NMPC and under do-mpc (6-7 s of wall time
# on a 2-core machine): there is no quick one to keep in the fast lane
pytestmark = pytest.mark.slow

GRID = sg.paper_grid()
MODEL = sg.GridModel(GRID)
PROFILE = sg.paper_profile()


@pytest.mark.parametrize("mode", [sg.Mode.CENTRAL, sg.Mode.LOCAL])
def test_closed_loop_agrees_with_dompc(mode: sg.Mode) -> None:
    """Over the first 6 s of the paper profile (the 8 MW pulse at 4–6 s included) the
    applied inputs agree with do-mpc's to 0.05 V and our closed-loop cost is not higher than
    do-mpc's by more than 1e-6 relative.

    0.05 V: both stop IPOPT-like interior points at tol 1e-8 with differently scaled rows, and
    the CS-I cost is flat near Vo = V_ref, which leaves the inputs loose by ~1e-2 V.
    """
    pytest.importorskip("do_mpc")  # here, not at collection: importing do-mpc takes seconds
    from shipgrid.bench.dompc import DoMPCController

    ours = sg.simulate(GRID, sg.NMPC(MODEL, sg.NMPCSettings(), 0.05, mode), PROFILE,
                       t_final=6.0, t_s=0.05)
    ref = sg.simulate(GRID, DoMPCController(MODEL, sg.NMPCSettings(), 0.05, mode), PROFILE,
                      t_final=6.0, t_s=0.05)
    assert all(s.status is StepStatus.OK for s in ref.stats)
    assert np.max(np.abs(ours.u - ref.u)) < 0.05
    ev = PROFILE.breakpoints(0, 6.0)
    m_ours, m_ref = sg.compute_metrics(ours, ev), sg.compute_metrics(ref, ev)
    assert m_ours["operating_cost"] <= m_ref["operating_cost"] * (1 + 1e-6)
    assert m_ours["voltage_mape_pct"] <= m_ref["voltage_mape_pct"] * (1 + 1e-3)


def test_the_peer_of_the_scale_part_finds_our_optimum_on_a_zonal_ship() -> None:
    """The 4-bus zonal ship at its cruise operating point, CS-I, three steps from the same
    state: do-mpc's IPOPT with the scale part's options (the Hessian by L-BFGS) succeeds on
    every step, and its last input is shipgrid's SQP's (and IPOPT's on shipgrid's
    transcription) within 1e-3 V; measured 3e-4 V. The tolerance: L-BFGS stops at tol 1e-8
    on the flat cost of CS-I, which leaves the common δV loose by 1e-4–1e-3 V."""
    pytest.importorskip("do_mpc")
    from shipgrid.bench.dompc import DoMPCController
    from shipgrid.bench.scale import DOMPC_OPTIONS

    sc = zonal_scenario(2)
    m = sg.GridModel(sc.grid)
    d = sc.profile.means(np.array([0.0, 0.05]), sc.grid)[0]
    x = m.operating_point(d)
    forecast = np.tile(d, (sc.nmpc.horizon, 1))
    answers = []
    for ctrl in (DoMPCController(m, sc.nmpc, 0.05, sg.Mode.CENTRAL, DOMPC_OPTIONS),
                 sg.NMPC(m, sc.nmpc, 0.05, sg.Mode.CENTRAL),
                 sg.NMPC(m, replace(sc.nmpc, solver="ipopt"), 0.05, sg.Mode.CENTRAL)):
        memory = ctrl.start(sc.grid, x, 0.0)
        for k in range(3):
            action = ctrl.step(0.05 * k, x, forecast, memory)
            assert action.stats is not None and action.stats.status is StepStatus.OK
            memory = action.memory
        answers.append(action.u)
    np.testing.assert_allclose(answers[0], answers[1], rtol=0, atol=1e-3)
    np.testing.assert_allclose(answers[2], answers[1], rtol=0, atol=1e-3)
