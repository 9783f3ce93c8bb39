"""The reduced prediction model (``nmpc.prediction = "reduced"``, shipgrid.plant.reduced)
against references that do not share its equations: the full model's power flow and
eigenvalues, the full plant integrated by CVODES, and the full model's own Radau step; and
the NMPC on it, the structured SQP against IPOPT on the same problem and the closed loop
against the full model's."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from shipgrid.controllers.allocation import Mode
from shipgrid.controllers.collocation import RadauCollocation
from shipgrid.controllers.nmpc import NMPC
from shipgrid.controllers.ocp import OCP
from shipgrid.controllers.settings import NMPCSettings, Prediction, SolverName
from shipgrid.controllers.solvers import Ipopt
from shipgrid.errors import ConfigError
from shipgrid.metrics import compute_metrics
from shipgrid.plant.model import GridModel
from shipgrid.plant.reduced import ReducedModel
from shipgrid.scenario import four_zone_scenario, two_zone_scenario
from shipgrid.simulate import simulate

T_S = 0.05


def _at_rest(sc: object) -> tuple[GridModel, ReducedModel, np.ndarray, np.ndarray]:
    m = GridModel(sc.grid)  # type: ignore[attr-defined]
    d = sc.profile.means(np.array([0.0, T_S]), sc.grid)[0]  # type: ignore[attr-defined]
    return m, ReducedModel.of(m), d, m.operating_point(d)


@pytest.mark.parametrize("sc", [two_zone_scenario(), four_zone_scenario()],
                         ids=["two-zone", "four-zone"])
def test_steady_state_is_the_power_flow(sc: object) -> None:
    """Newton's method on the reduced equations f = 0 (every row times its C or L, so that
    it reads in A or V) from a flat start lands on the full model's power flow, reduced:
    within 1e-6 V and A (the power flow's own tolerance is 1e-7)."""
    m, r, d, x = _at_rest(sc)
    z = ca.SX.sym("z", r.nx)
    c = np.array(r.grid.bus_capacitances)
    units = r.grid.ordered_units
    scale = np.r_[c, [u.L for u in units], [u.C for u in r.grid.supercaps],
                  np.ones(len(r.soc_units))]
    g = ca.Function("g", [z], [r.rhs(z, np.zeros(r.nu), d) * scale])
    flat = np.r_[np.full(r.n_buses, r.grid.V_ref), np.zeros(r.nx - r.n_buses)]
    flat[r.soc_slice] = x[m.soc_slice]
    root = ca.rootfinder("root", "newton", g, {"abstol": 1e-9})
    np.testing.assert_allclose(np.asarray(root(flat)).ravel(), r.reduce(x), rtol=0, atol=1e-6)
    np.testing.assert_allclose(r.expand(r.reduce(x)), x, rtol=0, atol=1e-6)


def test_its_modes_are_the_slow_ones() -> None:
    """Every finite eigenvalue of the reduced model (of A v = λ E v) lies within 5 % of one
    of the full model's (measured: 2.6 % on two-zone, 3.8 % on four-zone); what it leaves out
    are the network's LC modes (|Im λ| ≈ 1400–5800 s⁻¹) and the mesh currents of the rings."""
    for sc in (two_zone_scenario(), four_zone_scenario()):
        m, r, d, x = _at_rest(sc)
        full = m.eigenvalues(x, np.zeros(m.nu), d)
        red = r.eigenvalues(r.reduce(x), np.zeros(r.nu), d)
        assert len(red) == r.nx - r.n_buses + len(r.islands)
        assert max(np.min(np.abs(full - lam)) / abs(lam) for lam in red) < 0.05
        assert np.abs(full.imag).max() > 1000 > np.abs(red.imag).max()


def test_prediction_against_the_plant() -> None:
    """From the two-zone ship at rest, a 10 MW step on one bus and δV = 20 V on every unit:
    the reduced model's Radau step against the full plant (CVODES, tolerances 1e-10) and the
    full model's Radau step. One sample on, the full model's own discretisation is 24.7 V
    off the plant (it damps the network's ringing, which the plant still carries); the
    reduced one adds 0.14 V and 0.21 A to it, so within 1 V and 1 A of the full model's
    step; four samples on, when the ringing has decayed, within 3 V and 1 A of the plant."""
    m, r, d, x = _at_rest(two_zone_scenario())
    d2 = d.copy()
    d2[-2] += 10e6
    u = np.full(m.nu, 20.0)
    xs, ps = ca.SX.sym("x", m.nx), ca.SX.sym("p", m.nu + m.nd)
    plant = ca.integrator("plant", "cvodes", {"x": xs, "p": ps, "ode": m.rhs(xs, ps[:m.nu],
                                                                             ps[m.nu:])},
                          0.0, T_S, {"abstol": 1e-10, "reltol": 1e-10})
    step_full = RadauCollocation(m, T_S).step_function()
    step_red = RadauCollocation(r, T_S).step_function()
    xp, xf, xr = x, x, r.reduce(x)
    for k in range(4):
        xp = np.asarray(plant(x0=xp, p=np.r_[u, d2])["xf"]).ravel()
        xf = np.asarray(step_full(xf, u, d2)).ravel()
        xr = np.asarray(step_red(xr, u, d2)).ravel()
        if k == 0:
            assert np.abs(xr[r.bus_slice] - xf[m.bus_slice]).max() < 1.0
            assert np.abs(xr[r.current_slice] - xf[m.current_slice]).max() < 1.0
    assert np.abs(xr[r.bus_slice] - xp[m.bus_slice]).max() < 3.0
    assert np.abs(xr[r.current_slice] - xp[m.current_slice]).max() < 1.0
    np.testing.assert_allclose(np.asarray(step_red(r.reduce(x), np.zeros(m.nu), d)).ravel(),
                               r.reduce(x), rtol=0, atol=1e-6)  # exact in steady state


def test_the_setting() -> None:
    """Default ``full``, the OCP's model untouched; ``reduced`` swaps in the reduced model,
    whose state has no line currents; anything else is refused, naming the field."""
    assert NMPCSettings().prediction is Prediction.FULL
    m, _, _, x = _at_rest(two_zone_scenario())
    ocp = OCP(m, NMPCSettings(), T_S, Mode.LOCAL)
    assert ocp.model is m and ocp.measured(x) is x
    red = OCP(m, NMPCSettings(prediction="reduced"), T_S, Mode.LOCAL)  # type: ignore[arg-type]
    assert isinstance(red.model, ReducedModel) and red.model.nx == m.nx - m.n_lines
    np.testing.assert_array_equal(red.measured(x), np.delete(x, m.line_slice))
    with pytest.raises(ConfigError, match="nmpc.prediction"):
        NMPCSettings(prediction="kron")  # type: ignore[arg-type]


@pytest.mark.slow
def test_nmpc_on_the_reduced_model() -> None:
    """CS-II on two-zone: the structured SQP's first step from the droop state equals
    IPOPT's on the same reduced problem (within 1e-4 V of δV); a 1 s closed loop is within
    1 % of the full model's MAPE and 0.1 % of its operating cost (measured: 0.04 % and
    0.001 %: the reduction moves the predicted bus voltages by well under a volt)."""
    sc = two_zone_scenario()
    sc = replace(sc, simulation=replace(sc.simulation, t_final=1.0))
    m = GridModel(sc.grid)
    settings = replace(sc.nmpc, prediction=Prediction.REDUCED)
    sqp = NMPC(m, settings, T_S, Mode.LOCAL)
    ipopt = NMPC(m, settings, T_S, Mode.LOCAL, strategy=Ipopt())
    d = sc.profile.means(np.array([0.0, T_S]), sc.grid)[0]
    x = m.operating_point(d)
    forecast = np.tile(d, (settings.horizon, 1))
    u = [c.step(0.0, x, forecast, c.start(sc.grid, x, 0.0)).u for c in (sqp, ipopt)]
    np.testing.assert_allclose(u[0], u[1], rtol=0, atol=1e-4)
    assert sqp.solver_record.condensing == "structured"
    out = {}
    for pred in (Prediction.FULL, Prediction.REDUCED):
        ctrl = NMPC(m, replace(settings, prediction=pred, solver=SolverName.SQP), T_S,
                    Mode.LOCAL)
        res = simulate(sc.grid, ctrl, sc.profile, sc.simulation)
        out[pred] = compute_metrics(res, sc.profile.breakpoints(0.0, 1.0))
    full, red = out[Prediction.FULL], out[Prediction.REDUCED]
    assert abs(red["voltage_mape_pct"] / full["voltage_mape_pct"] - 1) < 0.01
    assert abs(red["operating_cost"] / full["operating_cost"] - 1) < 0.001
