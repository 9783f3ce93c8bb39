"""NMPC (CS-I, CS-II): optimality against independent formulations and solvers, closed-loop
behaviour, fallbacks, and the paper's acceptance numbers."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from conftest import PAPER_BREAKPOINTS, PAPER_PLANT, paper_load

import shipgrid as sg
from shipgrid.controllers.allocation import Mode
from shipgrid.controllers.base import StepStatus
from shipgrid.controllers.collocation import RadauCollocation
from shipgrid.controllers.ocp import OCP
from shipgrid.controllers.solvers import Fatrop, GaussNewtonSQP, Ipopt, describe_solver
from shipgrid.errors import ConfigError
from shipgrid.integration import PlantIntegrator
from shipgrid.settings import SimulationSettings

T_S = 0.05
GRID = sg.paper_grid()
MODEL = sg.GridModel(GRID)


def replay(result: sg.SimulationResult) -> np.ndarray:
    """Re-integrate the recorded inputs of a paper-profile run with the hand-written reference
    plant of conftest (SciPy DOP853, an explicit RK integrator unrelated to CVODES, at
    rtol 1e-10), interval by interval, restarting at every load breakpoint; returns the
    states at the samples."""
    xs = [result.x[0]]
    for k in range(result.n_steps):
        a, b = result.t[k], result.t[k + 1]
        edges = [a, *(e for e in PAPER_BREAKPOINTS if a < e < b), b]
        out, _ = PAPER_PLANT.integrate(xs[-1], paper_load, edges, [b], u=result.u[k],
                                       method="DOP853")
        xs.append(out[0])
    return np.array(xs)


@pytest.fixture(scope="module")
def paper_runs() -> dict[str, sg.Run]:
    base = sg.paper_scenario()
    return {kind: sg.run_scenario(base.with_controller(kind))
            for kind in ("primary", "nmpc-central", "nmpc-local")}


def fixed_state_problem(mode: Mode, **settings: object):
    """A hard fixed-state OCP: 18 MW steady state under droop, then an 8 MW pulse ahead."""
    x = MODEL.equilibrium(18e6)
    loads = np.tile([18e6, 8e6], (10, 1))
    loads[:3, 1] = 0.0
    nu = 1 if mode is Mode.CENTRAL else 4
    return x, np.zeros(nu), loads, sg.NMPCSettings(**settings)


def solve(settings: sg.NMPCSettings, mode: Mode, x, u_prev, loads) -> tuple[np.ndarray, float]:
    c = sg.NMPC(MODEL, settings, T_S, mode)
    act = c.step(0.0, x, loads, c.start(GRID, x, 0.0))
    assert act.stats is not None
    assert act.stats.status is StepStatus.OK
    return act.memory.w, act.stats.objective


_SLOW = pytest.mark.slow  # the compiled paths: the same NLP, its C built (or loaded) first
_COMBOS = [("ipopt", "condensed"), pytest.param("ipopt-codegen", "condensed", marks=_SLOW),
           ("fatrop", "condensed"), pytest.param("fatrop-codegen", "condensed", marks=_SLOW),
           ("fatrop", "collocation")]


@pytest.mark.parametrize("mode", [Mode.CENTRAL, Mode.LOCAL])
@pytest.mark.parametrize("solver,transcription", _COMBOS)
def test_solvers_and_transcriptions_agree(mode: Mode, solver: str, transcription: str) -> None:
    """Against IPOPT on the full direct collocation (the reference): fatrop on the same NLP,
    and the condensed transcription (the same Radau discretisation, written another way)
    under both solvers: the optimal plans agree.

    Tolerances: the applied input u_0 within 1e-4 V; the plan within 1e-2 V but its last
    input within 0.1 V: u_{N−1} acts only on x_N, which enters only inactive soft bounds, so
    it is pinned by R‖Δu‖² alone (curvature 2R = 0.002 V⁻²) and an interior point stopping at
    tol = 1e-8 leaves it loose by ~1e-2 V near a bound; the objective within 1e-6 relative.
    """
    if (mode, solver, transcription) == (Mode.LOCAL, "fatrop", "collocation"):
        pytest.xfail("known limitation: fatrop does not converge in 200 iterations on the "
                     "full-collocation CS-II NLP from a cold start (the condensed one does)")
    x, u_prev, loads, s = fixed_state_problem(mode)
    ref_s = replace(s, solver="ipopt", transcription="collocation")
    ref_w, ref_f = solve(ref_s, mode, x, u_prev, loads)
    ref_u = OCP(MODEL, ref_s, T_S, mode).inputs(ref_w)
    st = replace(s, solver=solver, transcription=transcription)
    w, f = solve(st, mode, x, u_prev, loads)
    u = OCP(MODEL, st, T_S, mode).inputs(w)
    np.testing.assert_allclose(u[0], ref_u[0], atol=1e-4)
    np.testing.assert_allclose(u[:-1], ref_u[:-1], atol=1e-2)
    np.testing.assert_allclose(u[-1], ref_u[-1], atol=0.1)
    assert f == pytest.approx(ref_f, rel=1e-6)


@pytest.mark.slow
def test_optimum_matches_exact_multiple_shooting() -> None:
    """CS-I at a fixed state against an independent transcription: multiple shooting with the
    exact interval map (CVODES at rtol 1e-10), same cost and constraints, solved by IPOPT.

    The two discretisations differ only by the Radau error on the fast LC modes (a few V in
    the first interval after a load step, see test_prediction_matches_plant). So: the first
    input — the one applied — agrees within 1 V, and our plan, costed on the exact model, is
    within 1 % of the exact optimum (and, being feasible there, not below it).
    """
    x0, u_prev, loads, s = fixed_state_problem(Mode.CENTRAL)
    xs = ca.MX.sym("x", 9)
    p = ca.MX.sym("p", 1 + 2)
    dae = {"x": xs, "p": p, "ode": MODEL.rhs(xs, ca.repmat(p[0], 4, 1), p[1:])}
    step = ca.integrator("F", "cvodes", dae, 0.0, T_S, {"abstol": 1e-8, "reltol": 1e-10})
    n = 10
    X = ca.MX.sym("X", 9, n + 1)
    U = ca.MX.sym("U", 1, n)
    S = ca.MX.sym("S", 2, n + 1)
    lo, hi = MODEL.current_limits
    cost, g, lbg, ubg = 0, [X[:, 0] - x0], [0.0] * 9, [0.0] * 9
    for j in range(n + 1):
        dv = X[0, j] - 6000.0
        cur = X[1:7, j]
        g += [dv - 240 - S[0, j], -dv - 240 - S[0, j], cur - hi - S[1, j], lo - cur - S[1, j]]
        lbg += [-np.inf] * 14
        ubg += [0.0] * 14
        cost += s.slack_weight * ca.sum1(S[:, j])
        if j < n:
            xn = step(x0=X[:, j], p=ca.vertcat(U[0, j], loads[j]))["xf"]
            g.append(X[:, j + 1] - xn)
            lbg += [0.0] * 9
            ubg += [0.0] * 9
            prev = u_prev[0] if j == 0 else U[0, j - 1]
            cost += s.Q * dv**2 + s.R * (U[0, j] - prev) ** 2
    w = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(S))
    nw = w.shape[0]
    lbw = np.full(nw, -np.inf)
    ubw = np.full(nw, np.inf)
    lbw[9 * (n + 1):9 * (n + 1) + n] = -150.0
    ubw[9 * (n + 1):9 * (n + 1) + n] = 150.0
    lbw[9 * (n + 1) + n:] = 0.0
    nlp = ca.nlpsol("ms", "ipopt", {"x": w, "f": cost, "g": ca.vertcat(*g)},
                    {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                     "ipopt.hessian_approximation": "limited-memory", "ipopt.tol": 1e-8})
    w0 = np.concatenate([np.tile(x0, n + 1), np.zeros(n), np.zeros(2 * (n + 1))])
    sol = nlp(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
    assert nlp.stats()["success"]
    u_ms = np.asarray(sol["x"]).ravel()[9 * (n + 1):9 * (n + 1) + n]
    w_ours, _ = solve(s, Mode.CENTRAL, x0, u_prev, loads)
    u_ours = OCP(MODEL, s, T_S, Mode.CENTRAL).inputs(w_ours).ravel()
    assert abs(u_ours[0] - u_ms[0]) < 1.0

    def exact_cost(u_plan: np.ndarray) -> float:
        x, j_cost = x0, 0.0
        for j in range(n):
            prev = u_prev[0] if j == 0 else u_plan[j - 1]
            j_cost += s.Q * (x[0] - 6000.0) ** 2 + s.R * (u_plan[j] - prev) ** 2
            x = np.asarray(step(x0=x, p=np.concatenate([[u_plan[j]], loads[j]]))["xf"]).ravel()
        return j_cost

    f_exact = float(sol["f"])
    # slacks inactive: only the interior point's ~1e-8 slack values × weight 1e5 remain
    assert exact_cost(u_ms) == pytest.approx(f_exact, rel=1e-5)
    assert f_exact * (1 - 1e-5) <= exact_cost(u_ours) <= f_exact * 1.01


def test_prediction_matches_plant() -> None:
    """The prediction model (Radau IIA, 2 elements of degree 3 per t_s) against the plant
    integrator over 10 intervals after a δV step and after a load step.

    Bounds: after an input step the voltage error is < 2 V after the first interval and
    < 0.05 V from the third on; after an 8 MW load step the under-resolved LC ringing
    (−62 ± 956j s⁻¹, period 6.6 ms) leaves < 10 V after the first interval, < 1 V after the
    second, < 0.05 V from the fourth. The condensed maps reproduce the Newton-solved
    collocation to 1e-6 V/A (round-off of a 54×54 solve).
    """
    plant = PlantIntegrator(MODEL, SimulationSettings())
    rc = RadauCollocation(MODEL, T_S, 2, 3)
    newton = rc.step_function()
    maps = rc.condensed
    x0 = MODEL.equilibrium(18e6)
    cases = {"input": (np.full(4, 100.0), np.array([18e6, 0.0]), [2.0, 0.5, 0.05]),
             "load": (np.zeros(4), np.array([18e6, 8e6]), [10.0, 1.0, 0.5, 0.05])}
    for u, d, bounds in cases.values():
        xp = xc = x0
        for k in range(10):
            xp = plant.segment(xp, u, d, np.zeros(2), T_S)[0][-1]
            xn = np.asarray(newton(xc, u, d)).ravel()
            w = np.full(rc.n_points, d.sum() / xc[0])
            for _ in range(30):  # fixed point on w_r = P / Vo_r (contraction: |Vo| ≫ ΔVo)
                w = d.sum() / maps.vo(xc, u, w)
            xcond = maps.end(xc, u, w)
            np.testing.assert_allclose(xcond, xn, atol=1e-6)
            xc = xn
            assert abs(xp[0] - xc[0]) < bounds[min(k, len(bounds) - 1)], k


def test_equilibrium_is_kept() -> None:
    """At a restored equilibrium (Vo = V_ref, common δV = P·R_th/V_ref) with no load change,
    the CS-I optimum keeps the input: 1e-3 V (solver tolerance)."""
    p = 20e6
    dv = p * GRID.thevenin_resistance / GRID.V_ref
    x = MODEL.equilibrium(p, dv)
    assert x[0] == pytest.approx(6000.0, abs=1e-6)
    c = sg.NMPC(MODEL, sg.NMPCSettings(), T_S, Mode.CENTRAL)
    mem = replace(c.start(GRID, x, 0.0), u_prev=np.array([dv]))
    act = c.step(0.0, x, np.tile([p, 0.0], (10, 1)), mem)
    np.testing.assert_allclose(act.u, dv, atol=1e-3)


@pytest.mark.parametrize("strategy", [Ipopt(), Fatrop()])
def test_an_interior_point_objective_is_the_cost_within_the_bounds(strategy) -> None:
    """At that equilibrium the optimal cost J is nearly zero; an interior-point solver ends
    with its slacks a relaxation (≈ 1e-8) below 0, worth −1e-2 at weight 1e5 over ten stages.
    The objective recorded is J of the solution within the bounds: not negative, and that of
    the SQP (which ends on its bounds) to 1e-4: an interior point stops with its slacks about
    μ/weight above their bound, which its tolerance 1e-8 leaves at ≈ 1e-5 of J here (the
    objective at the unclipped point was off by 1e-2)."""
    p = 20e6
    dv = p * GRID.thevenin_resistance / GRID.V_ref
    x = MODEL.equilibrium(p, dv)
    objectives = []
    for path in (strategy, GaussNewtonSQP()):
        c = sg.NMPC(MODEL, sg.NMPCSettings(), T_S, Mode.CENTRAL, strategy=path)
        mem = replace(c.start(GRID, x, 0.0), u_prev=np.array([dv]))
        act = c.step(0.0, x, np.tile([p, 0.0], (10, 1)), mem)
        objectives.append(act.stats.objective)
    assert min(objectives) >= 0.0
    assert objectives[0] == pytest.approx(objectives[1], abs=1e-4)


@pytest.mark.slow
def test_closed_loop_restores_voltage_and_respects_bounds() -> None:
    """A 6 MW step at 0.5 s: CS-I and CS-II (Q = 1000) bring Vo back within 0.1 % of V_ref
    within 0.5 s (the paper reports 0.5 s) and hold it; |δV| ≤ 150 V at every step."""
    profile = sg.LoadProfile(cpl=(sg.Constant(value_W=18e6), sg.Step(time=0.5, value_W=6e6)))
    for mode, s in ((Mode.CENTRAL, sg.NMPCSettings()), (Mode.LOCAL, sg.NMPCSettings(Q=1e3))):
        c = sg.NMPC(MODEL, s, T_S, mode)
        r = sg.simulate(GRID, c, profile, t_final=2.0, t_s=T_S)
        assert r.complete
        assert np.all(np.abs(r.u) <= 150.0)
        after = r.t >= 1.0
        assert np.all(np.abs(r.Vo[after] - 6000.0) < 6.0), mode


def test_bounds_hold_when_saturated() -> None:
    """At 40 MW the bus cannot be restored (a common δV restores ≤ 33 MW, docs/model.md §7):
    every solve still succeeds (soft band), |δV| ≤ 150 V throughout and the bus stays below
    V_ref.

    The current ratings come after the band and the tracking of V_ref (``limit_weight``): the
    NMPC lifts the bus well above droop's 5813 V (the droop equilibrium at 40 MW by the
    quadratic of docs/model.md §7) and lets SGa run above its 4000 A rating while the
    supercapacitors hand the step over; the metrics must report that excess, and SGa must be
    back within its rating (by 1 A) once the step has settled.
    """
    profile = sg.LoadProfile(cpl=(sg.Constant(value_W=30e6), sg.Step(time=0.2, value_W=10e6)))
    c = sg.NMPC(MODEL, sg.NMPCSettings(), T_S, Mode.CENTRAL)
    r = sg.simulate(GRID, c, profile, t_final=1.0, t_s=T_S)
    assert r.complete
    assert all(s.status is StepStatus.OK for s in r.stats)
    assert np.max(np.abs(r.u)) <= 150.0
    assert np.all(r.Vo[5:] < 6000.0 - 10.0)
    g = 1 / 0.05 + 1 / 0.1 + 1 / 0.225 + 1 / 0.45
    droop = (6000 + np.sqrt(6000**2 - 4 * 40e6 / g)) / 2
    assert r.Vo[-1] > droop + 100.0
    excess = r.currents[:, 0] - 4000.0
    m = sg.compute_metrics(r, [0.2])
    assert excess.max() > 1.0  # it does run above the rating...
    assert m["rating"]["SGa"]["exceeded_s"] > 0.0  # ...and says so
    assert m["rating"]["SGa"]["max_current_pct"] == pytest.approx(
        100 * r.currents[:, 0].max() / 4000.0, rel=1e-12)
    assert r.currents[-1, 0] <= 4000.0 + 1.0


def test_forced_failure_takes_fallbacks() -> None:
    """A solver allowed one iteration fails: with a plan in memory the shifted plan is applied
    (fallback_shift), without one δV = 0 (fallback_droop); the run completes and counts it."""
    x, u_prev, loads, s = fixed_state_problem(Mode.CENTRAL)
    s = replace(s, solver="fatrop")
    good = sg.NMPC(MODEL, s, T_S, Mode.CENTRAL)
    bad = sg.NMPC(MODEL, s, T_S, Mode.CENTRAL, {"fatrop.max_iter": 1})
    ok = good.step(0.0, x, loads, good.start(GRID, x, 0.0))
    plan = ok.memory.plan
    act = bad.step(T_S, x, loads, ok.memory)
    assert act.stats.status is StepStatus.FALLBACK_SHIFT
    np.testing.assert_allclose(act.u, plan[0, 0])
    act0 = bad.step(0.0, x, loads, bad.start(GRID, x, 0.0))
    assert act0.stats.status is StepStatus.FALLBACK_DROOP
    np.testing.assert_array_equal(act0.u, 0.0)
    r = sg.simulate(GRID, bad, sg.paper_profile(), t_final=1.0, t_s=T_S)
    assert r.complete
    counts = r.status_counts()
    assert counts["ok"] == 0
    assert counts["fallback_droop"] == 20
    m = sg.compute_metrics(r, ())
    assert m["solver_failures"] == 20


@pytest.mark.slow
def test_paper_acceptance(paper_runs: dict[str, sg.Run]) -> None:
    """Issue acceptance on the paper profile: CS-I MAPE ≤ 0.02 % (paper 0.02 %) with
    |δV| ≤ 150 V, SGa/SGb and Ba/Bb 2.0 ± 0.1; CS-II saves ≥ 12 % against CS-I (paper 15 %)."""
    c1, c2 = paper_runs["nmpc-central"], paper_runs["nmpc-local"]
    assert c1.metrics["voltage_mape_pct"] <= 0.02
    assert np.max(np.abs(c1.result.u)) <= 150.0
    for pair in ("SGa/SGb", "Ba/Bb"):
        assert c1.metrics["sharing_ratio"][pair] == pytest.approx(2.0, abs=0.1)
    saving = sg.metrics.saving_pct(c2.metrics["operating_cost"], c1.metrics["operating_cost"])
    assert saving >= 12.0
    # CS-II moves both ratios towards 1:1 (paper §CS-II)
    r1, r2 = c1.metrics["sharing_ratio"], c2.metrics["sharing_ratio"]
    for pair in ("SGa/SGb", "Ba/Bb"):
        assert abs(r2[pair] - 1) < abs(r1[pair] - 1)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["nmpc-central", "nmpc-local"])
def test_closed_loop_matches_independent_integration(paper_runs: dict[str, sg.Run],
                                                     kind: str) -> None:
    """The recorded NMPC trajectory against the independent reference plant replaying the recorded
    inputs: within 0.05 V and 0.5 A at every sample (the issue's acceptance bound)."""
    run = paper_runs[kind]
    ref = replay(run.result)
    err = np.abs(ref - run.result.x)
    assert err[:, 0].max() < 0.05
    assert err[:, 1:7].max() < 0.5


def test_hold_preview_reacts_after_the_step() -> None:
    """With ``preview = "hold"`` the controller sees only the present load. From a restored
    equilibrium at 18 MW, a 6 MW step at 1.0 s: in [0.95, 1.0) the schedule controller already
    raises δV (its forecast row 1 holds the step), the hold controller keeps its steady input
    (to 10 mV: what remains of the start from δV = 0); both restore the voltage (1 V)."""
    profile = sg.LoadProfile(cpl=(sg.Constant(value_W=18e6), sg.Step(time=1.0, value_W=6e6)))
    dv = 18e6 * GRID.thevenin_resistance / GRID.V_ref
    x0 = MODEL.equilibrium(18e6, dv)
    runs = {}
    for preview in ("schedule", "hold"):
        c = sg.NMPC(MODEL, sg.NMPCSettings(preview=preview), T_S, Mode.CENTRAL)
        runs[preview] = sg.simulate(GRID, c, profile, t_final=2.0, t_s=T_S, x0=x0)
    k = 19  # interval [0.95, 1.0)
    sched, hold = runs["schedule"].u[:, 0], runs["hold"].u[:, 0]
    assert abs(hold[k] - dv) < 1e-2
    assert sched[k] - dv > 0.05
    for r in runs.values():
        assert abs(r.Vo[-1] - 6000.0) < 1.0


CODEGEN_PATHS = [("fatrop-codegen", "fatrop"), ("rti-codegen", "rti")]
"""Each compiled path and the path it falls back to without a compiler."""


@pytest.mark.parametrize("path,plain", CODEGEN_PATHS)
def test_codegen_without_compiler_falls_back(path: str, plain: str, tmp_path,
                                             monkeypatch) -> None:
    """No C compiler: the codegen path falls back to the same solver without compiled
    functions, says so in ``solver_record``, and still solves."""
    monkeypatch.setenv("CC", "no-such-compiler")
    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path))
    c = sg.NMPC(MODEL, sg.NMPCSettings(solver=path), T_S, Mode.CENTRAL)
    assert c.solver_record.used == plain
    x = MODEL.equilibrium(18e6)
    act = c.step(0.0, x, np.tile([18e6, 0.0], (10, 1)), c.start(GRID, x, 0.0))
    assert act.stats.status is StepStatus.OK
    assert not any(tmp_path.rglob("*.so"))


@pytest.mark.slow
@pytest.mark.parametrize("path", [p for p, _ in CODEGEN_PATHS])
def test_codegen_library_is_cached_by_content(path: str, tmp_path, monkeypatch) -> None:
    """The compiled libraries (the NLP's functions; or the RTI's condensing and, in one of its
    own, its bounds-only feedback) land in the cache (outside the working tree) and a second
    controller for the same problem reuses them instead of compiling again."""
    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path))
    s = sg.NMPCSettings(solver=path, horizon=3)
    first = sg.NMPC(MODEL, s, T_S, Mode.CENTRAL)
    assert first.solver_record.used == path
    libs = {lib: lib.stat().st_mtime_ns for lib in tmp_path.rglob("*.so")}
    assert len(libs) == (2 if path == "rti-codegen" else 1)
    second = sg.NMPC(MODEL, replace(s, Q=10.0), T_S, Mode.CENTRAL)  # Q is a parameter
    assert second.solver_record.used == path
    assert {lib: lib.stat().st_mtime_ns for lib in tmp_path.rglob("*.so")} == libs


@pytest.mark.slow
def test_a_recorded_build_is_loaded_without_building_the_condensing(tmp_path, monkeypatch):
    """The SQP's compiled condensing is recorded under its recipe (the OCP's repr, the
    split): a second controller of the same OCP loads the library without building the
    symbolic condensing, and steps bit for bit alike; another OCP misses the record and
    finds the library by the functions' own serialization."""
    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path))
    s = sg.NMPCSettings(solver="rti-codegen", horizon=3)
    first = sg.NMPC(MODEL, s, T_S, Mode.CENTRAL)
    second = sg.NMPC(MODEL, s, T_S, Mode.CENTRAL)
    assert first.solver_record.compiled
    assert second.solver_record.compiled
    assert "function" in vars(first.solver._prepare)  # built, then compiled
    assert "function" not in vars(second.solver._prepare)  # loaded by its recipe
    x = MODEL.equilibrium(17e6)
    loads = np.tile([18e6, 0.0], (3, 1))
    a, b = (c.step(0.0, x, loads, c.start(GRID, x, 0.0)) for c in (first, second))
    assert np.array_equal(a.u, b.u)
    third = sg.NMPC(MODEL, replace(s, Q=10.0), T_S, Mode.CENTRAL)  # another recipe
    assert third.solver_record.compiled
    assert "function" in vars(third.solver._prepare)
    assert all(c.solver.bounds_fallback is None and c.solver_record.fallback is None
               for c in (first, second, third))
    assert len(list(tmp_path.rglob("*.so"))) == 2  # the condensing's, the bounds feedback's


@pytest.mark.slow
def test_without_daqp_only_the_bounds_feedback_falls_back(tmp_path, monkeypatch) -> None:
    """Without DAQP's headers and library (a CasADi built without them) the bounds-only
    feedback, which links DAQP, runs in CasADi's virtual machine and says why; the condensing
    (which does not link DAQP) still compiles, and the controller solves, by the bounds-only
    QP where it is certified."""
    from shipgrid.controllers import codegen

    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path))
    monkeypatch.setattr(codegen, "casadi_libraries", lambda: ((), ()))
    c = sg.NMPC(MODEL, sg.NMPCSettings(solver="rti-codegen", horizon=3), T_S, Mode.CENTRAL)
    assert c.solver_record.compiled
    assert c.solver_record.used == "rti-codegen"
    assert "daqp" in (c.solver.bounds_fallback or "")
    # the record says so (summary.json's solver.fallback, the summary's solver line)
    assert (c.solver_record.fallback or "").startswith("the bounds-only feedback runs in "
                                                       "CasADi's virtual machine")
    assert "daqp" in (c.solver_record.fallback or "")
    assert "compiled to C; partly not compiled: the bounds-only" in describe_solver(
        c.solver_record)
    x = MODEL.equilibrium(17e6)
    loads = np.tile([18e6, 0.0], (3, 1))
    memory = c.start(GRID, x, 0.0)
    for k in range(3):
        act = c.step(k * T_S, x, loads, memory)
        assert act.stats.status is StepStatus.OK
        memory = act.memory
    assert c.solver.qp_counts["bounds"] > 0
    assert len(list(tmp_path.rglob("*.so"))) == 1


def test_units_without_ratings_have_no_current_rows() -> None:
    """A grid whose units have no current rating (I_max = inf, the default) gets no rating
    rows in the OCP but the generators' I ≥ 0, and the NMPC solves every step and restores
    the bus after a step (1 V)."""
    grid = replace(GRID, units=tuple(replace(u, I_max=float("inf")) for u in GRID.units))
    model = sg.GridModel(grid)
    c = sg.NMPC(model, sg.NMPCSettings(), T_S, Mode.CENTRAL)
    # per stage: the two sides of the voltage band and I ≥ 0 of the two generators
    assert c.ocp.inequality_mask.sum() == (2 + 2) * c.horizon
    profile = sg.LoadProfile(cpl=(sg.Constant(value_W=18e6), sg.Step(time=0.5, value_W=6e6)))
    r = sg.simulate(grid, c, profile, t_final=1.5, t_s=T_S)
    assert all(s.status is StepStatus.OK for s in r.stats)
    assert abs(r.Vo[-1] - 6000.0) < 1.0


@pytest.mark.parametrize("copies,mode,horizon,expected", [
    (1, Mode.CENTRAL, 10, "sqp"), (1, Mode.LOCAL, 10, "sqp"),
    (2, Mode.LOCAL, 10, "fatrop-codegen"), (1, Mode.CENTRAL, 40, "fatrop-codegen")])
def test_auto_picks_by_the_size_of_the_condensed_qp(copies: int, mode: Mode, horizon: int,
                                                   expected: str) -> None:
    """``auto`` (the default) is the SQP while the condensed QP has ≤ 80 variables
    (N_p × (inputs + slacks): 30 and 60 on the paper's CS-I and CS-II), fatrop for larger
    ones (100 with every unit doubled in CS-II, 120 at N_p = 40), as measured by
    ``shipgrid bench``; a grid with ramp rows stays on the SQP, on which fatrop stalls."""
    from shipgrid.controllers.solvers import AUTO_SQP, LINEAR_STRATEGY, parse_solver

    def resolve(name: str, ocp: OCP) -> str:
        return parse_solver(name).resolve(ocp).name

    # the SQP as auto runs it: compiled where sqp-codegen's build is cached
    names = {"sqp": AUTO_SQP.name, "fatrop-codegen": LINEAR_STRATEGY.name}
    grid = GRID.replicated(copies)
    ocp = OCP(sg.GridModel(grid), sg.NMPCSettings(horizon=horizon), T_S, mode)
    assert sg.NMPCSettings().solver == "auto"
    assert resolve("auto", ocp) == names[expected]
    assert resolve("ipopt", ocp) == "ipopt"
    ramped = OCP(sg.GridModel(sg.paper_limits_grid()), sg.NMPCSettings(horizon=40), T_S,
                 Mode.LOCAL)
    assert resolve("auto", ramped) == names["sqp"]


@pytest.mark.slow
def test_size_estimate_counts_the_shared_block_solves(tmp_path, monkeypatch) -> None:
    """The size estimate that refuses a source before writing it counts what a call to a
    shared function writes (its arguments and results, and the function once): on the
    two-zone ship's CS-I condensing, whose stages share one block solve of 24 load
    equations, it is within 20 % of the C written (25 bytes per instruction; measured
    24.6–26.5 on the paper and two-zone condensings, 25.4 here). Counting each call as one
    instruction would estimate 25 % too little."""
    from shipgrid.controllers import codegen
    from shipgrid.controllers.rti import condensing_function
    from shipgrid.scenario import two_zone_scenario

    sc = two_zone_scenario()
    fn = condensing_function(OCP(sg.GridModel(sc.grid), sc.nmpc, sc.simulation.t_s,
                                 Mode.CENTRAL), False)
    assert any(fn.instruction_id(k) == ca.OP_CALL for k in range(fn.n_instructions()))
    monkeypatch.setattr(codegen, "MAX_SOURCE_BYTES", 10**9)
    written = len(codegen._write((fn,), tmp_path))
    estimate = codegen.BYTES_PER_INSTRUCTION * codegen._instructions(fn)
    assert 0.8 < estimate / written < 1.2
    assert codegen._instructions(fn) > fn.n_instructions()


def test_a_source_far_beyond_the_size_limit_is_refused_without_writing_it(tmp_path,
                                                                          monkeypatch):
    # 300 instructions ≈ 7.5 kB of C against a limit of 1 kB: refused from the count alone
    # (no file is written); against 6 kB (within 1.5× of the estimate) the library's name
    # needs no source (it comes from the serialization), and compiling writes the source
    # and refuses it by its measured size
    from shipgrid.controllers import codegen

    x = ca.SX.sym("x")
    expr = x
    for k in range(100):
        expr = ca.sin(expr) + k
    fn = ca.Function("big", [x], [expr])
    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(codegen, "MAX_SOURCE_BYTES", 1000)
    monkeypatch.setattr(codegen, "compiler", lambda: "/bin/true")
    with pytest.raises(codegen.CodegenError, match="would be about"):
        codegen._library((fn,), tmp_path)
    assert not any(tmp_path.iterdir())
    monkeypatch.setattr(codegen, "MAX_SOURCE_BYTES", 6000)
    assert codegen.cached_library(fn) is None
    with pytest.raises(codegen.CodegenError, match=r"the generated code is [\d.]+ MB"):
        codegen.compiled_library(fn)
    with pytest.raises(codegen.CodegenError, match="the generated code is"):
        codegen._write((fn,), tmp_path)  # what compiling wrote and refused
    assert (tmp_path / "nlp.c").stat().st_size > 6000


def test_the_shortest_horizon_allowed_controls_the_bus() -> None:
    """nmpc.horizon = 1 is refused (its input reaches no cost term: δV ≡ 0); 2, the least
    allowed, moves the bus: CS-I's δV leaves zero at the first load step of ``paper``."""
    with pytest.raises(ConfigError, match="nmpc.horizon must be an integer >= 2"):
        sg.NMPCSettings(horizon=1)
    sc = sg.load_scenario("paper").with_controller("nmpc-central")
    sc = replace(sc, nmpc=replace(sc.nmpc, horizon=2),
                 simulation=replace(sc.simulation, t_final=4.0))
    assert np.abs(sg.run_scenario(sc).result.u).max() > 10.0  # V


def test_a_steps_solve_time_runs_from_the_measurement_to_the_input(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The parameters the OCP is built from are part of the step: made 20 ms slower, they
    show in its solve time, in the RTI's feedback phase (everything after the preparation),
    not in its preparation."""
    import time

    m = sg.GridModel(sg.paper_grid())
    ctrl = sg.NMPC(m, sg.NMPCSettings(solver="rti"), 0.05, Mode.CENTRAL)
    x = m.equilibrium(18e6)
    forecast = np.array([[18e6, 0.0]] * 10)
    memory = ctrl.start(m.grid, x, 0.0)
    parameters = OCP.parameters

    def slow(self: OCP, *args: object) -> np.ndarray:
        time.sleep(0.02)
        return parameters(self, *args)

    monkeypatch.setattr(OCP, "parameters", slow)
    stats = ctrl.step(0.0, x, forecast, memory).stats
    assert stats is not None and stats.status is StepStatus.OK
    assert stats.solve_time >= 0.02
    assert stats.prepare_time < 0.02 <= stats.feedback_time
    assert stats.feedback_time == pytest.approx(stats.solve_time - stats.prepare_time)
