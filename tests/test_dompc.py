"""shipgrid's NMPC against an established toolbox, do-mpc, on the same OCP (same cost,
bounds, soft constraints and Radau discretisation; do-mpc's own transcription and IPOPT)."""

from __future__ import annotations

import numpy as np
import pytest

import shipgrid as sg
from shipgrid.controllers.base import StepStatus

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
