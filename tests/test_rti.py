"""The real-time iteration (solver paths ``rti``, ``rti-codegen``) and the converged SQP
(``sqp``, ``sqp-codegen``) against IPOPT on the same NLP: one step is the SQP step of the full
QP, the iterated step reaches the NLP's optimum, one step per sample tracks the converged
closed loop and the SQP is that closed loop; failures take the NMPC's fallbacks."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from conftest import PAPER_PLANT

import shipgrid as sg
from shipgrid.controllers.allocation import Mode
from shipgrid.controllers.base import StepStatus
from shipgrid.controllers.sqp import SAFETY, converged

T_S = 0.05
GRID = sg.paper_grid()
MODEL = sg.GridModel(GRID)
UNRATED = replace(GRID, units=tuple(replace(u, I_max=float("inf")) for u in GRID.units))
# IPOPT driven to the exact optimum: by default it relaxes every bound by 1e-8 (the 2N slacks
# at weight 1e5 then lower the cost by ≈ 0.02) and stops at tol = 1e-8, which leaves the last
# input, pinned only by R‖Δu‖², loose by ~0.05 V
EXACT_IPOPT = {"ipopt.tol": 1e-12, "ipopt.bound_relax_factor": 0.0, "ipopt.mu_target": 0.0}


def fixed_state_problem(mode: Mode) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """18 MW steady state under droop (the hand-written reference equilibrium of conftest), an
    8 MW pulse from the fourth interval on."""
    loads = np.tile([18e6, 8e6], (10, 1))
    loads[:3, 1] = 0.0
    return PAPER_PLANT.equilibrium(18e6), np.zeros(1 if mode is Mode.CENTRAL else 4), loads


def ipopt_optimum(model: sg.GridModel, settings: sg.NMPCSettings, mode: Mode, x, u_prev,
                  loads) -> tuple[np.ndarray, float]:
    c = sg.NMPC(model, settings, T_S, mode, EXACT_IPOPT)
    act = c.step(0.0, x, loads, c.start(GRID, x, 0.0))
    assert act.stats.status is StepStatus.OK
    return act.memory.w, act.stats.objective


@pytest.mark.parametrize("condensing", ["symbolic", "structured"])
@pytest.mark.parametrize("mode", [Mode.CENTRAL, Mode.LOCAL])
def test_one_step_is_the_sqp_step_of_the_full_qp(mode: Mode, condensing: str) -> None:
    """From the cold start, the RTI's step (condensed, scaled, qpOASES, expanded) equals the
    step of the uncondensed SQP QP ``min ½ΔwᵀHΔw + ∇fᵀΔw, lbg ≤ g + JΔw ≤ ubg,
    lbw ≤ w̄ + Δw ≤ ubw`` built here from the NLP by CasADi's derivatives and solved by
    IPOPT (exact settings): within 1e-6 V/A in every variable up to u_{N−1}, against steps of
    ~1000 V/A; the last interval (u_{N−1}, its load currents, x_N, v_N) within 1e-2: u_{N−1}
    sits on its bound with a near-zero multiplier (it is pinned only by R‖Δu‖²), where an
    interior point converges slowly (IPOPT stops 7e-4 V inside the bound in CS-II).

    The iterate's initial state is off the measured one (by 30 V and 40 A, as a shifted
    plan's is): the step is prepared at the iterate's x_0 and fed back with the measured x̂,
    and must still be the step of the QP built at the measured x̂. Both condensings (one
    symbolic expression of the horizon, or stage blocks in NumPy)."""
    x, u_prev, loads = fixed_state_problem(mode)
    c = sg.NMPC(MODEL, sg.NMPCSettings(solver="rti", condensing=condensing), T_S, mode)
    ocp = c.ocp
    off = np.concatenate([[30.0], np.full(MODEL.nx - 1, 40.0)])
    p, w_bar = ocp.parameters(x, u_prev, loads), ocp.initial_guess(x + off, u_prev, loads)
    nlp = ocp.nlp
    data = ca.Function("d", [nlp["x"], nlp["p"]],
                       [*ca.hessian(nlp["f"], nlp["x"]), nlp["g"], ca.jacobian(nlp["g"], nlp["x"])])
    hess, grad, g, jac = (np.asarray(ca.densify(v)) for v in data(w_bar, p))
    dw = ca.SX.sym("dw", ocp.n_w)
    qp = {"x": dw, "f": 0.5 * ca.bilin(ca.DM(hess), dw, dw) + ca.dot(ca.DM(grad), dw),
          "g": ca.DM(g) + ca.mtimes(ca.DM(jac), dw)}
    lbw, ubw, lbg, ubg = ocp.bounds
    ref = ca.nlpsol("qp", "ipopt", qp, {"print_time": False, "ipopt.print_level": 0,
                                        "ipopt.sb": "yes", **EXACT_IPOPT})
    sol = ref(x0=0, lbx=lbw - w_bar, ubx=ubw - w_bar, lbg=lbg.ravel(), ubg=ubg.ravel())
    assert ref.stats()["success"]
    step = c.solver.solve(w_bar, p)
    assert step.success
    assert step.iterations == 1
    expected = np.asarray(sol["x"]).ravel()
    assert np.abs(expected).max() > 100.0  # a real step, not a fixed point
    last = ocp.u_index(ocp.horizon - 1).start
    np.testing.assert_allclose((step.w - w_bar)[:last], expected[:last], atol=1e-6)
    np.testing.assert_allclose((step.w - w_bar)[last:], expected[last:], atol=1e-2)


@pytest.mark.parametrize("mode,grid,transcription",
                         [(Mode.CENTRAL, GRID, "condensed"), (Mode.LOCAL, GRID, "condensed"),
                          (Mode.CENTRAL, UNRATED, "condensed"),
                          pytest.param(Mode.CENTRAL, GRID, "collocation",
                                       marks=pytest.mark.slow)],
                         ids=["cs1", "cs2", "unrated", "collocation"])
def test_iterated_rti_reaches_the_ipopt_optimum(mode: Mode, grid: sg.Grid,
                                                transcription: str) -> None:
    """At fixed data, the RTI step repeated from the cold start converges (full Gauss–Newton
    steps: ≥ 100 V first, < 1e-8 after eight) to IPOPT's optimum of the same NLP: inputs
    within 1e-6 V but the last within 1e-3 V (u_{N−1} is pinned only by R‖Δu‖², curvature
    2R = 0.002 V⁻², so IPOPT's own stopping error shows there first), the states x_0..x_{N−1}
    within 1e-4 V/A, the cost within 1e-9 relative. ``unrated``: a grid without current
    ratings, whose OCP has other row counts; ``collocation``: every collocation state lifted
    (54 lifted variables and rows per interval instead of 6, condensed by stage blocks, which
    ``auto`` picks there) — the condensing reads both from the OCP."""
    model = sg.GridModel(grid)
    x, u_prev, loads = fixed_state_problem(mode)
    settings = sg.NMPCSettings(transcription=transcription)
    w_ref, f_ref = ipopt_optimum(model, replace(settings, solver="ipopt"), mode, x, u_prev,
                                 loads)
    c = sg.NMPC(model, replace(settings, solver="rti"), T_S, mode)
    ocp = c.ocp
    p, w = ocp.parameters(x, u_prev, loads), ocp.initial_guess(x, u_prev, loads)
    steps = []
    for _ in range(8):
        sol = c.solver.solve(w, p)
        assert sol.success
        steps.append(np.abs(sol.w - w).max())
        w = sol.w
    assert steps[0] > 100.0
    assert steps[-1] < 1e-8
    u, u_ref = ocp.inputs(w), ocp.inputs(w_ref)
    np.testing.assert_allclose(u[:-1], u_ref[:-1], atol=1e-6)
    np.testing.assert_allclose(u[-1], u_ref[-1], atol=1e-3)
    np.testing.assert_allclose(ocp.states(w)[:-1], ocp.states(w_ref)[:-1], atol=1e-4)
    assert sol.objective == pytest.approx(f_ref, rel=1e-9)
    # the sqp path runs the same iteration to its own test: its iterate within 1e-6 (V, A)
    # of the fixed point, which the eight steps above reach to 1e-8
    sqp = sg.NMPC(model, replace(settings, solver="sqp"), T_S, mode).solver
    conv = sqp.solve(ocp.initial_guess(x, u_prev, loads), p)
    assert conv.success
    assert conv.status == "converged"
    assert conv.iterations <= 8
    np.testing.assert_allclose(conv.w, w, rtol=0, atol=1e-6 + 1e-8)


@pytest.mark.parametrize("rate", [1e-4, 0.1, 0.5, 0.9])
def test_convergence_test_bounds_the_distance_to_the_fixed_point(rate: float) -> None:
    """On a linear contraction e_k = rate · e_{k−1} (the model of the estimate, where it is
    exact) the test stops at the first iterate within κ · tol of the fixed point once the
    rate is known (from the second step on), and before it only where the step itself is
    ≤ tol — which for a rate above 1/2 is an iterate up to rate/(1 − rate) · tol away."""
    tol, err, previous = 1e-6, 3.0, np.inf
    for k in range(1, 400):
        step = (1 - rate) * err  # |w_k − w_{k−1}| for e_{k−1} = err
        err *= rate  # |w_k − w*|
        stop = converged(step, previous, tol)
        if stop:
            assert err <= tol * (1 + 1e-12) or step <= tol, (k, err)
            assert err <= max(1.0, rate / (1 - rate)) * tol * (1 + 1e-12), (k, err)
            break
        assert k == 1 or err > SAFETY * tol * (1 - 1e-12), (k, err)  # none later than needed
        previous = step
    assert stop
    assert k < 399


@pytest.mark.slow
@pytest.mark.parametrize("scenario,mode", [("paper", Mode.CENTRAL), ("paper", Mode.LOCAL),
                                           ("paper-limits", Mode.LOCAL)])
def test_converged_iterates_are_within_tol_of_the_solution(scenario: str, mode: Mode) -> None:
    """Every sample of 1.5 s of closed loop, solved again from the same warm start by the
    same SQP run for 60 steps toward a step of 1e-13 (it reaches its rounding floor first):
    the iterate the convergence test returned is within tol = 1e-6 (V, A) of that solution.
    (With κ = 1 instead of 0.1, CS-II on ``paper`` returned iterates up to 1.6e-6 away: the
    rate estimated after the first step is too small.)"""
    sc = sg.load_scenario(scenario)
    c = sg.NMPC(sg.GridModel(sc.grid), replace(sc.nmpc, solver="sqp"), sc.simulation.t_s,
                mode)
    sqp, solved = c.solver, []
    solve = sqp.solve

    def recorded(w0, p):
        sol = solve(w0, p)
        solved.append((w0.copy(), p.copy(), sol))
        return sol

    sqp.solve = recorded
    sg.simulate(sc.grid, c, sc.profile, t_final=1.5, t_s=sc.simulation.t_s)
    sqp.solve = solve
    sqp.tol, sqp.max_iter = 1e-13, 60
    assert len(solved) == 32  # start's two warm-up solves and the 30 samples
    for w0, p, sol in solved:
        ref = solve(w0, p)
        assert sol.success
        assert ref.status in ("converged", "max_iter")
        assert np.abs(sol.w - ref.w).max() <= 1e-6


def test_convergence_test_needs_a_contraction() -> None:
    """The first step (no rate yet) and a step that grows stop only by their own size; a
    shrinking one by the estimate rate/(1 − rate) · step against κ · tol."""
    assert not converged(2e-6, np.inf, 1e-6)
    assert converged(1e-6, np.inf, 1e-6)
    assert not converged(2e-6, 1e-6, 1e-6)  # growing: no estimate
    assert converged(2e-6, 1e-2, 1e-6)  # rate 2e-4: distance 4e-10
    assert not converged(2e-6, 3e-6, 1e-6)  # rate 2/3: distance 4e-6
    assert not converged(2e-6, 2e-5, 1e-6)  # rate 0.1: distance 2.2e-7, more than κ · tol
    assert not converged(np.nan, 1e-2, 1e-6)


# the CS-II condensing takes ~30 s to compile once: the tests run it in the virtual machine
PATHS = {(Mode.CENTRAL, "rti"): "rti-codegen", (Mode.LOCAL, "rti"): "rti",
         (Mode.CENTRAL, "sqp"): "sqp-codegen", (Mode.LOCAL, "sqp"): "sqp"}


@pytest.fixture(scope="module")
def paper_loops() -> dict[tuple[Mode, str], sg.SimulationResult]:
    """The paper scenario (20 s, 400 samples) under IPOPT, the RTI and the converged SQP,
    CS-I and CS-II."""
    profile = sg.paper_profile()
    out = {}
    for mode in Mode:
        for kind, path in (("ipopt", "ipopt"), ("rti", PATHS[mode, "rti"]),
                           ("sqp", PATHS[mode, "sqp"])):
            c = sg.NMPC(MODEL, sg.NMPCSettings(solver=path), T_S, mode)
            out[mode, kind] = sg.simulate(GRID, c, profile, t_final=20.0, t_s=T_S)
    return out


def _tracks(paper_loops, mode: Mode, kind: str, du: float, rel: float) -> None:
    ref, run = paper_loops[mode, "ipopt"], paper_loops[mode, kind]
    assert run.complete
    assert all(s.status is StepStatus.OK for s in run.stats)
    assert np.abs(run.u - ref.u).max() <= du
    bps = sg.paper_profile().breakpoints(0.0, 20.0)
    m_ref, m_run = sg.compute_metrics(ref, bps), sg.compute_metrics(run, bps)
    for key in ("voltage_mape_pct", "operating_cost"):
        assert m_run[key] == pytest.approx(m_ref[key], rel=rel), key


@pytest.mark.slow
@pytest.mark.parametrize("mode", [Mode.CENTRAL, Mode.LOCAL])
def test_rti_closed_loop_tracks_the_converged_one(paper_loops, mode: Mode) -> None:
    """One SQP step per sample from the shifted previous solution against IPOPT converged at
    every sample, on the paper scenario: every step is a solved QP (one iteration); the
    applied inputs agree within 0.05 V at every sample (measured: 6e-4 V CS-I, 5e-3 V CS-II;
    the load steps of the profile move the optimum by up to 150 V, which a first-order step
    follows up to second-order terms of the load equations), and the voltage MAPE and the
    operating cost within 0.1 % (the bench's acceptance for a fast path is 1 %)."""
    _tracks(paper_loops, mode, "rti", du=0.05, rel=1e-3)
    assert all(s.iterations == 1 for s in paper_loops[mode, "rti"].stats)


@pytest.mark.slow
@pytest.mark.parametrize("mode", [Mode.CENTRAL, Mode.LOCAL])
def test_sqp_closed_loop_is_the_converged_one(paper_loops, mode: Mode) -> None:
    """The SQP iterated to ‖Δw‖∞ ≤ 1e-6 at every sample against IPOPT: every sample converges
    (in at most 10 steps), the applied inputs agree within 5e-3 V — IPOPT's own stopping error
    at tol = 1e-8 (it is 6e-4 V from the RTI's exact QP steps in CS-I) — and MAPE and cost
    within 1e-4 relative (IPOPT's MAPE is 1.1e-5 above fatrop's and the SQP's in CS-I, the
    −0.0011 % of the bench)."""
    _tracks(paper_loops, mode, "sqp", du=5e-3, rel=1e-4)
    run = paper_loops[mode, "sqp"]
    assert all(s.solver_status == "converged" and s.iterations <= 10 for s in run.stats)


def test_failed_qp_takes_the_fallbacks() -> None:
    """A QP allowed one working-set change fails: with a plan in memory the shifted plan is
    applied (fallback_shift), without one δV = 0 (fallback_droop); a run with it completes
    and counts every failed step (near equilibrium some QPs need no more than one change)."""
    x, u_prev, loads = fixed_state_problem(Mode.CENTRAL)
    s = sg.NMPCSettings(solver="rti")
    good = sg.NMPC(MODEL, s, T_S, Mode.CENTRAL)
    bad = sg.NMPC(MODEL, s, T_S, Mode.CENTRAL, {"nWSR": 1})
    ok = good.step(0.0, x, loads, good.start(GRID, x, 0.0))
    assert ok.stats.status is StepStatus.OK
    act = bad.step(T_S, x, loads, ok.memory)
    assert act.stats.status is StepStatus.FALLBACK_SHIFT
    assert act.stats.solver_status == "qp_failed"
    np.testing.assert_allclose(act.u, ok.memory.plan[0, 0])
    act0 = bad.step(0.0, x, loads, bad.start(GRID, x, 0.0))
    assert act0.stats.status is StepStatus.FALLBACK_DROOP
    np.testing.assert_array_equal(act0.u, 0.0)
    r = sg.simulate(GRID, bad, sg.paper_profile(), t_final=1.0, t_s=T_S)
    assert r.complete
    counts = r.status_counts()
    assert counts["fallback_droop"] + counts["fallback_shift"] > 0
    assert sg.compute_metrics(r, ())["solver_failures"] == 20 - counts["ok"]
    # the failed step's solve again: its iterate is a copy too, never the caller's array
    again = sg.NMPC(MODEL, s, T_S, Mode.CENTRAL, {"nWSR": 1})
    w0 = again.ocp.shift(ok.memory.w)
    failed = again.solver.solve(w0, again.ocp.parameters(x, ok.memory.u_prev, loads))
    assert failed.status == "qp_failed"
    assert not np.shares_memory(failed.w, w0)
    np.testing.assert_array_equal(failed.w, w0)



def _qp_cases(rng: np.random.Generator):
    """Small QPs ``min ½ξᵀhξ + gᵀξ, lba ≤ aξ ≤ uba, lbx ≤ ξ ≤ ubx`` shaped as the condensed
    ones: inputs with curvature (positive definite, or one direction without), two slack
    columns without curvature, linear cost and soft rows −s ≤ row − level ≤ s."""
    for k in range(60):
        n_in = 4
        m = rng.standard_normal((n_in, n_in))
        h_in = m @ m.T + 0.1 * np.eye(n_in)
        if k % 4 == 3:  # one input direction without curvature: DAQP's answer may be wrong
            e, q = np.linalg.eigh(h_in)
            e[0] = 0.0
            h_in = (q * e) @ q.T
        h = np.zeros((n_in + 2, n_in + 2))
        h[:n_in, :n_in] = h_in
        g = np.concatenate([rng.standard_normal(n_in), [10.0, 10.0]])
        lbx = np.concatenate([-rng.uniform(0.2, 2.0, n_in), [0.0, -0.5 if k % 5 == 4 else 0.0]])
        ubx = np.concatenate([rng.uniform(0.2, 2.0, n_in), [np.inf, np.inf]])
        rows = rng.standard_normal((3, n_in))
        level = rng.uniform(0.5, 3.0, 3) if k % 3 else rng.uniform(0.0, 0.3, 3)  # tight: bind
        a = np.zeros((6, n_in + 2))
        a[:3, :n_in], a[3:, :n_in] = rows, rows
        a[:3, n_in], a[3:, n_in] = -1.0, 1.0  # row − s ≤ level, row + s ≥ −level
        a[:, n_in + 1] = np.tile([-1.0, -1.0, 0.0], 2) * np.repeat([1.0, -1.0], 3)
        lba = np.concatenate([np.full(3, -np.inf), -level])
        uba = np.concatenate([level, np.full(3, np.inf)])
        yield h, g, a, lba, uba, lbx, ubx


def test_bounds_only_qp_is_taken_only_where_it_is_the_qp_optimum() -> None:
    """The certified bounds-only QP (DAQP, slacks at their lower bounds, rows left out)
    against qpOASES on the full QP, a second solver: on 60 random QPs shaped as the condensed
    ones (rows that bind or not, a slack whose iterate is positive, inputs with a direction
    of no curvature where DAQP's answer can be wrong) every certified answer is qpOASES' to
    1e-7 (qpOASES' own accuracy on these sizes is ≈ 1e-9), every uncertified one is not the
    optimum or has a binding row, and both kinds occur."""
    from shipgrid.controllers.evaluation import quiet_stdout
    from shipgrid.controllers.feedback import bounds_only_qp

    n, m = 6, 6
    sym = {name: ca.MX.sym(name, *shape) for name, shape in
           (("h", (n, n)), ("g", (n, 1)), ("a", (m, n)), ("lba", (m, 1)), ("uba", (m, 1)),
            ("lbx", (n, 1)), ("ubx", (n, 1)))}
    xi, certified = bounds_only_qp(*sym.values(), np.array([4, 5]))
    bounds_qp = ca.Function("b", list(sym.values()), [xi, certified])
    with quiet_stdout():
        full = ca.conic("full", "qpoases", {"h": ca.Sparsity.dense(n, n),
                                            "a": ca.Sparsity.dense(m, n)},
                        {"printLevel": "none", "hessian_type": "semidef",
                         "terminationTolerance": 1e-12})
    taken = refused = caught = 0
    for h, g, a, lba, uba, lbx, ubx in _qp_cases(np.random.default_rng(7)):
        x, ok = (np.asarray(v).ravel() for v in bounds_qp(h, g, a, lba, uba, lbx, ubx))
        ref = full(h=h, g=g, a=a, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        x_ref, lam_a = np.asarray(ref["x"]).ravel(), np.asarray(ref["lam_a"]).ravel()
        cost = 0.5 * x @ h @ x + g @ x
        cost_ref = float(ref["cost"])
        if ok[0]:
            taken += 1
            assert abs(cost - cost_ref) <= 1e-7 * max(1.0, abs(cost_ref))
            if np.linalg.eigvalsh(h[:4, :4])[0] > 1e-6:  # else the optimum need not be unique
                np.testing.assert_allclose(x, x_ref, atol=1e-7)
        else:
            refused += 1
            feasible = np.all(a @ x >= lba - 1e-9) and np.all(a @ x <= uba + 1e-9)
            wrong = not feasible or cost > cost_ref + 1e-9 * max(1.0, abs(cost_ref))
            assert wrong or np.any(np.abs(lam_a) > 0)
            caught += wrong and not np.any(np.abs(lam_a) > 0)
    # answers of each kind, and at least one wrong answer of DAQP's with no row binding
    assert taken >= 10
    assert refused >= 10
    assert caught >= 1


@pytest.mark.parametrize("case,certified", [
    ("interior", True), ("row violated by 100 tol", False), ("row violated by tol/2", True),
    ("row violated by 1e-6", False),
    ("slack wanted", False), ("positive slack iterate", True), ("NaN in a row", False),
    ("NaN in a row bound", False)])
def test_bounds_only_qp_certificate_at_its_edges(case: str, certified: bool) -> None:
    """The certificate on QPs whose answer is known by hand: min ½‖ξ_u‖² − ξ_u,1 over
    ξ_u ∈ [−2, 2]², the slack ξ_s ∈ [lbx_s, ∞) with a cost g_s and no curvature, and one soft
    row ξ_u,1 − ξ_s ≤ ub. The bounds-only answer is ξ_u = (1, 0), ξ_s = lbx_s: taken where the
    row holds to the tolerance (a violation of half of it is taken, of 100 times not, nor one
    of 1e-6: the scaled QP's answers are accurate to ≈ 3e-9) and the slack's cost is not
    negative; an iterate whose slack is positive (lbx_s = −0.5, ξ_s held
    at s = 0) is still the optimum; a NaN in the row or its bound is never taken."""
    from shipgrid.controllers.feedback import CERTIFICATE_TOL, bounds_only_qp

    ub = {"row violated by 100 tol": 1.0 - 100 * CERTIFICATE_TOL,
          "row violated by tol/2": 1.0 - CERTIFICATE_TOL / 2,
          "row violated by 1e-6": 1.0 - 1e-6}.get(case, 3.0)
    a = np.array([[1.0, 0.0, -0.5 if case == "positive slack iterate" else -1.0]])
    if case == "NaN in a row":
        a[0, 1] = np.nan
    uba = np.array([np.nan if case == "NaN in a row bound" else ub])
    lbx = np.array([-2.0, -2.0, -0.5 if case == "positive slack iterate" else 0.0])
    g = np.array([-1.0, 0.0, -1.0 if case == "slack wanted" else 10.0])
    h = np.diag([1.0, 1.0, 0.0])
    sym = [ca.MX.sym(k, *shape) for k, shape in (("h", (3, 3)), ("g", (3, 1)), ("a", (1, 3)),
                                                 ("lba", (1, 1)), ("uba", (1, 1)),
                                                 ("lbx", (3, 1)), ("ubx", (3, 1)))]
    xi, ok = ca.Function("b", sym, [*bounds_only_qp(*sym, np.array([2]))])(
        h, g, a, -np.inf, uba, lbx, [2.0, 2.0, np.inf])
    assert bool(ok) is certified
    if certified:
        np.testing.assert_allclose(np.asarray(xi).ravel(), [1.0, 0.0, lbx[2]], atol=1e-12)


@pytest.mark.parametrize("scenario,bounds", [
    ("paper", True), pytest.param("paper-limits", False, marks=pytest.mark.slow)])
def test_bounds_first_takes_the_bounds_only_qp_where_no_row_binds(scenario: str,
                                                                  bounds: bool) -> None:
    """The real-time iteration with the bounds-only QP first and with qpOASES on every QP
    (``bounds_first=False``) on the same closed loop, 2 s of CS-I: the same inputs within
    1e-6 V (each QP's answer is qpOASES' to its tolerance); on ``paper`` (no row binds) the
    bounds-only QP answers all but the first QP, on ``paper-limits`` (its current and ramp
    rows bind) qpOASES answers most."""
    from shipgrid.controllers.solvers import RTI

    sc = sg.load_scenario(scenario)
    runs, counts = [], []
    for first in (True, False):
        c = sg.NMPC(sg.GridModel(sc.grid), sc.nmpc, sc.simulation.t_s, Mode.CENTRAL,
                    strategy=replace(RTI, bounds_first=first))
        runs.append(sg.simulate(sc.grid, c, sc.profile, t_final=2.0, t_s=sc.simulation.t_s))
        counts.append(c.solver.qp_counts)
    qps = sum(counts[1].values())  # a step each, and the start's
    np.testing.assert_allclose(runs[0].u, runs[1].u, atol=1e-6)
    assert counts[1] == {"bounds": 0, "full": qps}
    assert sum(counts[0].values()) == qps
    if bounds:
        assert counts[0] == {"bounds": qps - 1, "full": 1}
    else:
        assert counts[0]["full"] > qps / 2


@pytest.mark.parametrize("path", ["rti", "rti-codegen"])
def test_feedback_step_is_the_step_norm_and_nan_for_a_non_finite_iterate(path: str) -> None:
    """Both feedbacks' ``step`` output, which the SQP's convergence test and its failure test
    read: ‖w − w0‖∞ (checked against NumPy on the returned w), NaN when an entry of w is NaN
    or infinite (CasADi's max alone would skip a NaN); in CasADi's virtual machine and
    compiled (the bounds-only one then runs DAQP's generated code). Both answer the same QP
    here (no row binds): the same w within 1e-9 V, A."""
    x, u_prev, loads = fixed_state_problem(Mode.CENTRAL)
    c = sg.NMPC(MODEL, sg.NMPCSettings(solver=path), T_S, Mode.CENTRAL)
    act = c.step(0.0, x, loads, c.start(GRID, x, 0.0))
    assert act.stats.status is StepStatus.OK
    assert c.solver.compiled is (path == "rti-codegen")
    answers, last = [], {k: c.solver._full.inputs[k].copy() for k in ("w0", "p", "dx")}
    for fb in (c.solver._bounds, c.solver._full):
        w0 = last["w0"]
        assert fb(**last)
        np.testing.assert_allclose(fb.outputs["step"][0],
                                   np.max(np.abs(fb.outputs["w"] - w0)), rtol=1e-15)
        answers.append(fb.outputs["w"].copy())
        for bad in (np.nan, np.inf):
            poisoned = w0.copy()
            poisoned[3] = bad
            fb(w0=poisoned)
            assert np.isnan(fb.outputs["step"][0])
    assert c.solver._bounds.outputs["certified"][0] == 1
    np.testing.assert_allclose(answers[0], answers[1], rtol=0, atol=1e-9)


def test_operation_count_counts_the_operations_of_called_functions() -> None:
    """A function called (never inlined) twice counts its operations twice: the flop estimate
    of a preparation whose stages share one block solve is that of the inlined one."""
    from shipgrid.controllers.rti import operation_count

    x = ca.SX.sym("x", 2)
    inner = ca.Function("inner", [x], [ca.sin(x[0]) * x[1] + x[1]], {"never_inline": True})
    y = ca.SX.sym("y", 4)
    outer = ca.Function("outer", [y], [inner(y[:2]) * inner(y[2:])])
    inlined = ca.Function("inlined", [y], [(ca.sin(y[0]) * y[1] + y[1])
                                            * (ca.sin(y[2]) * y[3] + y[3])])
    assert any(outer.instruction_id(k) == ca.OP_CALL for k in range(outer.n_instructions()))
    assert operation_count(outer) == operation_count(inlined) == 7
