"""The block-structured condensing (``nmpc.condensing = "structured"``) against two references
that do not share its code: the symbolic condensing of the same OCP (one CasADi expression of
the whole horizon, eliminated by CasADi's own block triangular solve) and, on the two-zone
network, IPOPT on the uncondensed NLP in closed loop."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import shipgrid as sg
from shipgrid.controllers.allocation import Mode
from shipgrid.controllers.base import StepStatus
from shipgrid.controllers.ocp import OCP
from shipgrid.controllers.rti import PREPARED, SymbolicCondensing
from shipgrid.controllers.settings import Condensing
from shipgrid.controllers.solvers import chosen_strategy, preparation
from shipgrid.controllers.structured import StructuredCondensing
from shipgrid.scenario import two_zone_scenario

T_S = 0.05


def _ocp(grid: sg.Grid, mode: Mode, **settings: object) -> OCP:
    return OCP(sg.GridModel(grid), sg.NMPCSettings(**settings), T_S, mode)  # type: ignore[arg-type]


def _off_iterate(ocp: OCP) -> tuple[np.ndarray, np.ndarray]:
    """A cold start at 18 MW (an 8 MW pulse from the fourth interval) moved off by a random
    perturbation of every variable, and a measured state 1 V/A off its x_0: every block of
    the QP is exercised (no residual is zero)."""
    m = ocp.model
    loads = np.tile(np.r_[18e6, 8e6] / m.n_buses, (ocp.horizon, m.n_buses))
    loads[:3, 1::2] = 0.0
    x = m.operating_point(loads[0])
    rng = np.random.default_rng(7)
    w = ocp.initial_guess(x, np.zeros(ocp.nu), loads) + rng.standard_normal(ocp.n_w)
    p = ocp.parameters(w[ocp.x_index(0)] + rng.standard_normal(m.nx), np.zeros(ocp.nu), loads)
    return w, p


def _dense(prep: object, name: str) -> np.ndarray:
    return np.asarray(ca.densify(ca.DM(prep.sparsities[name], prep.outputs[name])))  # type: ignore[attr-defined]


CASES = [pytest.param(sg.paper_grid(), Mode.CENTRAL, id="paper-cs1"),
         pytest.param(sg.paper_grid(), Mode.LOCAL, id="paper-cs2"),
         pytest.param(two_zone_scenario().grid, Mode.LOCAL, id="two-zone-cs2",
                      marks=pytest.mark.slow)]  # its symbolic condensing takes seconds to build


@pytest.mark.parametrize("split", [True, False], ids=["rti", "sqp"])
@pytest.mark.parametrize("grid,mode", CASES)
def test_structured_condensing_is_the_symbolic_one(grid: sg.Grid, mode: Mode,
                                                   split: bool) -> None:
    """Every output of the preparation (the scaled condensed QP, the expansion, and for the
    real-time iteration the derivatives in x̂) at an iterate off the measured state, from
    both condensings: within 1e-9 of each output's largest entry (measured: 2e-13, rounding
    in a different order of the same products); the infinite row bounds alike."""
    ocp = _ocp(grid, mode)
    w, p = _off_iterate(ocp)
    sym, struct = SymbolicCondensing(ocp, split), StructuredCondensing(ocp, split)
    sym(w, p)
    struct(w, p)
    for name in PREPARED:
        a, b = _dense(sym, name), _dense(struct, name)
        assert a.shape == b.shape, name
        finite = np.isfinite(a)
        np.testing.assert_array_equal(finite, np.isfinite(b), err_msg=name)
        np.testing.assert_array_equal(a[~finite], b[~finite], err_msg=name)
        scale = max(1.0, float(np.abs(a[finite]).max(initial=0.0)))
        np.testing.assert_allclose(b[finite], a[finite], rtol=0, atol=1e-9 * scale,
                                   err_msg=name)
    assert np.abs(_dense(struct, "h")).max() > 0
    assert np.abs(_dense(struct, "zs")).max() > 0


def test_auto_condenses_a_network_by_stage_blocks() -> None:
    """``auto`` picks the structured condensing where an interval lifts more than one load
    current per collocation point (two-zone: 4 buses; the ``collocation`` transcription:
    every state), the symbolic one on the paper's single bus; ``nmpc.condensing`` forces it."""
    paper, zonal = sg.paper_grid(), two_zone_scenario().grid
    pick = {(g, t): type(preparation(_ocp(grid, Mode.CENTRAL, transcription=t),
                                     Condensing.AUTO, split=True))
            for g, grid in (("paper", paper), ("zonal", zonal))
            for t in ("condensed", "collocation") if not (g == "zonal" and t == "collocation")}
    assert pick["paper", "condensed"] is SymbolicCondensing
    assert pick["paper", "collocation"] is StructuredCondensing
    assert pick["zonal", "condensed"] is StructuredCondensing
    forced = chosen_strategy(sg.NMPCSettings(solver="sqp", condensing="structured"))
    assert forced.condensing is Condensing.STRUCTURED  # type: ignore[attr-defined]
    auto = chosen_strategy(sg.NMPCSettings(condensing="symbolic")).resolve(
        _ocp(zonal, Mode.CENTRAL))
    assert auto.condensing is Condensing.SYMBOLIC  # type: ignore[attr-defined]


def test_a_bad_condensing_is_refused_naming_the_field() -> None:
    with pytest.raises(sg.ConfigError, match="nmpc.condensing"):
        sg.NMPCSettings(condensing="sparse")


@pytest.fixture(scope="module")
def two_zone_loops() -> dict[tuple[Mode, str], sg.SimulationResult]:
    """The two-zone scenario's first 2 s (its first load step included) under IPOPT, the
    converged SQP and the real-time iteration, both condensed by stage blocks."""
    sc = two_zone_scenario()
    out = {}
    for mode in Mode:
        for solver in ("ipopt", "sqp", "rti"):
            settings = replace(sc.nmpc, solver=solver, condensing="structured")
            c = sg.NMPC(sg.GridModel(sc.grid), settings, sc.simulation.t_s, mode)
            out[mode, solver] = sg.simulate(sc.grid, c, sc.profile, t_final=2.0,
                                            t_s=sc.simulation.t_s)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("mode", [Mode.CENTRAL, Mode.LOCAL])
def test_structured_sqp_on_the_network_is_ipopts_closed_loop(two_zone_loops,
                                                              mode: Mode) -> None:
    """The structured SQP converges at every sample and applies IPOPT's inputs within 1e-4 V
    (measured 3e-5 V: IPOPT's own stopping error at tol 1e-8); the real-time iteration,
    one step per sample, within 0.05 V (measured 5e-3 V), as on the paper's ship."""
    ref = two_zone_loops[mode, "ipopt"]
    sqp, rti = two_zone_loops[mode, "sqp"], two_zone_loops[mode, "rti"]
    for run in (sqp, rti):
        assert run.complete
        assert all(s.status is StepStatus.OK for s in run.stats)
    assert all(s.solver_status == "converged" for s in sqp.stats)
    assert np.abs(sqp.u - ref.u).max() <= 1e-4
    assert np.abs(rti.u - ref.u).max() <= 0.05


def test_the_record_says_how_the_sqp_condenses() -> None:
    """summary.json's ``solver`` and ``solver used`` name the condensing of the SQP paths
    (none for an NLP path)."""
    from shipgrid.controllers.solvers import describe_solver

    sc = two_zone_scenario()
    c = sg.NMPC(sg.GridModel(sc.grid), sc.nmpc, sc.simulation.t_s, Mode.CENTRAL)
    assert c.solver_record.condensing == "structured"
    assert "structured condensing" in describe_solver(c.solver_record.as_dict())
    ipopt = sg.NMPC(sg.GridModel(sg.paper_grid()), sg.NMPCSettings(solver="ipopt"), T_S,
                    Mode.CENTRAL)
    assert ipopt.solver_record.condensing is None
    assert "condensing" not in describe_solver(ipopt.solver_record)


class _ChangedStage(OCP):
    """An OCP whose stage function is the OCP's own with :meth:`change` applied to its
    outputs (gap, local, ineq, cost), given the stage's z and s_next."""

    def change(self, z: ca.SX, s_next: ca.SX, outs: list[ca.SX]) -> list[ca.SX]:
        raise NotImplementedError

    @property
    def stage_function(self) -> ca.Function:
        base = super().stage_function
        lay = self.layout
        z, s_next = ca.SX.sym("z", lay.stage), ca.SX.sym("s", lay.nx + lay.nv)
        d, wts = ca.SX.sym("d", self.model.nd), ca.SX.sym("w", 3)
        outs = self.change(z, s_next, list(base(z, s_next, d, wts)))
        return ca.Function("stage", [z, s_next, d, wts], outs)


class _LiftedCost(_ChangedStage):
    """The stage cost also weighs a lifted load current."""

    def change(self, z: ca.SX, s_next: ca.SX, outs: list[ca.SX]) -> list[ca.SX]:
        lay = self.layout
        gap, local, ineq, cost = outs
        return [gap, local, ineq, cost + z[lay.nx + lay.nv + lay.nu] ** 2]


class _NextStageRow(_ChangedStage):
    """A soft row of stage j on the next stage's state."""

    def change(self, z: ca.SX, s_next: ca.SX, outs: list[ca.SX]) -> list[ca.SX]:
        gap, local, ineq, cost = outs
        return [gap, local, ca.vertcat(ineq, s_next[0] - 1e5), cost]


@pytest.mark.parametrize("kind,words", [(_LiftedCost, "cost in the stage and free"),
                                        (_NextStageRow, "involves the next stage")])
def test_a_problem_without_the_stage_structure_is_refused(kind: type[OCP], words: str) -> None:
    """The structured condensing refuses, naming why, a problem it cannot condense stage by
    stage: a cost on the lifted variables, a row of one stage on the next."""
    ocp = kind(sg.GridModel(sg.paper_grid()), sg.NMPCSettings(), T_S, Mode.CENTRAL)
    with pytest.raises(ValueError, match=words):
        StructuredCondensing(ocp, split=True)


class _LiftedRow(_ChangedStage):
    """One more soft row of each stage, on a lifted load current (the voltage slack's)."""

    def change(self, z: ca.SX, s_next: ca.SX, outs: list[ca.SX]) -> list[ca.SX]:
        lay = self.layout
        gap, local, ineq, cost = outs
        current, slack = z[lay.nx + lay.nv + lay.nu], z[lay.stage - lay.ns]
        return [gap, local, ca.vertcat(ineq, 1e-3 * current - slack - 1.0), cost]


@pytest.mark.parametrize("split", [True, False], ids=["rti", "sqp"])
def test_a_soft_row_on_a_lifted_variable_is_condensed_as_symbolically(split: bool) -> None:
    """The soft rows of the OCP read no lifted variable, so the structured condensing keeps
    only the columns they read; a row that does read one goes through the lifted elimination
    instead. Both give the symbolic condensing's QP (1e-9 of each output's largest entry)."""
    ocp = _LiftedRow(sg.GridModel(sg.paper_grid()), sg.NMPCSettings(), T_S, Mode.LOCAL)
    w, p = _off_iterate(ocp)
    sym, struct = SymbolicCondensing(ocp, split), StructuredCondensing(ocp, split)
    assert struct._lifted  # the path under test
    sym(w, p)
    struct(w, p)
    for name in PREPARED:
        a, b = _dense(sym, name), _dense(struct, name)
        finite = np.isfinite(a)
        np.testing.assert_array_equal(finite, np.isfinite(b), err_msg=name)
        scale = max(1.0, float(np.abs(a[finite]).max(initial=0.0)))
        np.testing.assert_allclose(b[finite], a[finite], rtol=0, atol=1e-9 * scale,
                                   err_msg=name)
    # the new row is in the QP: one more row per stage than the OCP's own
    plain = StructuredCondensing(_ocp(sg.paper_grid(), Mode.LOCAL), split)
    assert struct.sparsities["a"].size1() == plain.sparsities["a"].size1() + ocp.horizon
