"""The plant's two integrators (:mod:`shipgrid.integration`): the compiled DOP853 steps against
CVODES at tight tolerance, the error test that hands a segment to CVODES, and the record."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import DOP853

import shipgrid as sg
from shipgrid.envelope import envelope_step
from shipgrid.integration import (
    CHUNK,
    SUBSTEPS,
    PlantIntegrator,
    _dop853_interval,
    dop853,
)
from shipgrid.plant.model import GridModel
from shipgrid.settings import Multistep, PlantMethod, SimulationSettings

MODEL = GridModel(sg.paper_grid())
LOADS = sg.paper_profile().loads(0.0, sg.paper_grid())
X0 = MODEL.operating_point(LOADS)
T_S = 0.05
N_GRID = round(T_S / envelope_step(MODEL.eigenvalues(X0, np.zeros(MODEL.nu), LOADS), T_S))
TAUS = tuple(np.round(np.arange(1, N_GRID + 1) / N_GRID, 12))
U = np.full(MODEL.nu, 60.0)  # a restoration step: the 152 Hz mode rings through the sample
SLOPE = np.array([2e6, 0.0])  # W/s: a load ramp inside the segment


def _segment(plant: PlantIntegrator, x0=X0, u=U):
    return plant.segment(x0, u, LOADS, SLOPE, T_S, TAUS)


@pytest.fixture(scope="module")
def reference():
    """CVODES at rtol 1e-12, atol 1e-10: two decades below the default's rtol."""
    return _segment(PlantIntegrator(MODEL, SimulationSettings(rtol=1e-12, atol=1e-10,
                                                              integrator=PlantMethod.CVODES)))


def test_the_tableau_is_scipys():
    """data/dop853.json holds SciPy's DOP853 coefficients, to the last bit."""
    rk = dop853()
    for mine, theirs in ((rk.a, DOP853.A), (rk.b, DOP853.B), (rk.c, DOP853.C),
                         (rk.e3, DOP853.E3), (rk.e5, DOP853.E5)):
        assert np.array_equal(mine, np.asarray(theirs, dtype=float))
    assert rk.stages == DOP853.n_stages


def test_the_compiled_steps_match_cvodes_at_tight_tolerance(reference):
    """At the default tolerances the compiled steps answer the whole segment, and every
    state on the output grid is within 1e-6 V / 1e-6 A of the tight CVODES run: a decade
    below the error of CVODES itself at the default tolerances on this segment (checked
    here too), which `reproduce`'s table already tolerates. The quadratures (cost, net power,
    unit energies) agree to 1e-9 of the largest unit energy (≈ 6e5 J): CVODES leaves them
    out of its error test, and the net power is a difference of terms that large."""
    plant = PlantIntegrator(MODEL, SimulationSettings())
    assert plant.method == "dop853-codegen", plant.counts.reason
    xs, q = _segment(plant)
    assert plant.counts.explicit == 1
    assert plant.counts.cvodes == 0
    ref_x, ref_q = reference
    err = np.abs(xs - ref_x)
    assert err[:, 0].max() < 1e-6
    assert err[:, 1:].max() < 1e-6
    assert np.abs(q - ref_q).max() < 1e-9 * np.abs(ref_q).max()
    assert np.abs(ref_x[-1, 0] - X0[0]) > 1.0  # the segment moves: the check means something
    cv_x, _ = _segment(PlantIntegrator(MODEL, SimulationSettings(integrator=PlantMethod.CVODES)))
    assert np.abs(cv_x - ref_x)[:, 0].max() > err[:, 0].max()


def test_cvodes_by_adams_and_by_bdf_agree():
    """CVODES' two methods on the ringing segment. At rtol 1e-12, atol 1e-10 Adams–Moulton
    and BDF agree within 2e-6 V, A (measured 4.6e-7: each tight run is that close to the
    truth). At the default tolerances Adams, the default method, is within 1e-5 of BDF's
    tight run (measured 2.2e-6) and closer to it than BDF at the default tolerances (2.1e-5):
    why it is the default. Quadratures within 1e-9 of the largest unit energy (measured
    7e-11)."""
    def run(**kw):
        return _segment(PlantIntegrator(MODEL, SimulationSettings(integrator=PlantMethod.CVODES,
                                                                  **kw)))

    tight_bdf = run(rtol=1e-12, atol=1e-10, multistep=Multistep.BDF)
    tight_adams = run(rtol=1e-12, atol=1e-10, multistep=Multistep.ADAMS)
    adams, bdf = run(), run(multistep=Multistep.BDF)
    scale = np.abs(tight_bdf[1]).max()
    assert np.abs(tight_adams[0] - tight_bdf[0]).max() < 2e-6
    assert np.abs(tight_adams[1] - tight_bdf[1]).max() < 1e-9 * scale
    err_adams = np.abs(adams[0] - tight_bdf[0]).max()
    assert err_adams < 1e-5
    assert err_adams < np.abs(bdf[0] - tight_bdf[0]).max()
    assert np.abs(adams[1] - tight_bdf[1]).max() < 1e-9 * scale
    assert np.abs(tight_bdf[0][-1, 0] - X0[0]) > 1.0  # the segment moves


class _FailingAt:
    """The compiled steps, with the error estimate of one interval's first step, in call
    ``call`` of a segment, set to ``value`` (as if it had failed its test)."""

    def __init__(self, steps, interval: int, value: float, call: int = 0) -> None:
        self._steps, self._at, self._value, self._call = steps, interval, value, call
        self.inputs, self.outputs, self.function = steps.inputs, steps.outputs, steps.function
        self._calls = 0

    def __call__(self):
        out = self._steps()
        if self._calls == self._call:
            self.outputs["err"][self._at * SUBSTEPS] = self._value
        self._calls += 1
        return out


LONG = tuple(np.round(np.arange(1, 151) / 150, 12))  # three calls of the compiled steps


@pytest.mark.parametrize("taus,at,value", [(TAUS, 20, 2.0), (TAUS, 20, float("nan")),
                                           (LONG, 0, 2.0), (LONG, 70, 2.0)])
def test_cvodes_finishes_a_segment_from_the_first_failed_step(taus, at, value):
    """An interval whose step fails the test (or gives NaN) and every one after it are
    integrated by CVODES from the last certified state (in the first call of the compiled
    steps, or in a later one: ``at`` = 70 of 150); the intervals before keep the compiled
    steps' states, and the whole agrees with the tight reference."""
    ref_x, ref_q = PlantIntegrator(MODEL, SimulationSettings(
        rtol=1e-12, atol=1e-10, integrator=PlantMethod.CVODES)).segment(X0, U, LOADS, SLOPE, T_S,
                                                                    taus)
    plant = PlantIntegrator(MODEL, SimulationSettings())
    clean, _ = plant.segment(X0, U, LOADS, SLOPE, T_S, taus)
    assert plant._steps is not None
    call, row = divmod(at, CHUNK)
    plant._steps = _FailingAt(plant._steps, row, value, call)  # type: ignore[assignment]
    xs, q = plant.segment(X0, U, LOADS, SLOPE, T_S, taus)
    assert plant.counts.explicit == 1
    assert plant.counts.cvodes == 1
    assert np.array_equal(xs[:at], clean[:at])
    assert not np.array_equal(xs[at:], clean[at:])  # CVODES's own answer from there on
    assert np.abs(xs - ref_x)[:, 0].max() < 1e-4  # CVODES at the default tolerances
    assert np.abs(q - ref_q).max() < 1e-9 * np.abs(ref_q).max()


def test_cvodes_alone_when_asked_or_without_a_compiler(monkeypatch):
    """``cvodes`` never builds the compiled steps; ``auto`` without a C compiler runs CVODES
    and says why. Both give CVODES's answer exactly."""
    asked = PlantIntegrator(MODEL, SimulationSettings(integrator="cvodes"))
    assert asked.method == "cvodes"
    assert asked.counts.reason is None
    monkeypatch.setenv("CC", "no-such-compiler-here")
    bare = PlantIntegrator(MODEL, SimulationSettings())
    assert bare.method == "cvodes"
    assert "no C compiler" in (bare.counts.reason or "")
    for a, b in zip(_segment(asked), _segment(bare), strict=True):
        assert np.array_equal(a, b)


def test_the_run_records_its_integrator():
    """summary.json's plant_integrator counts the segments of every plant model of the run,
    a trip's new model included."""
    sc = sg.paper_scenario()
    sc = replace(sc, simulation=replace(sc.simulation, t_final=1.0), events=(
        sg.Event(kind="trip", time=0.5, unit="SGb"),))
    auto = sg.run_scenario(sc.with_controller("primary")).summary()["plant_integrator"]
    assert auto == {"method": "auto", "explicit_segments": 20, "cvodes_segments": 0,
                    "reason": None}
    sc = replace(sc, simulation=replace(sc.simulation, integrator="cvodes"))
    assert sg.run_scenario(sc).summary()["plant_integrator"]["cvodes_segments"] == 20


def test_a_bad_integrator_name_is_refused():
    with pytest.raises(sg.ConfigError, match=r"simulation\.integrator must be one of"):
        sg.Scenario.from_dict({**sg.paper_scenario().to_dict(),
                               "simulation": {"integrator": "euler"}})


def test_the_plant_bench_replays_the_recorded_segments():
    """``--parts plant`` records every segment of a run and replays it: the same integrator
    from the same start states gives the run's own states, bit for bit; the class is left as
    it was. Its goal line is judged on the measurement (made-up rows: no timing here)."""
    from shipgrid.bench.plant import plant_goal, recorded_segments, replay

    sc = sg.paper_scenario()
    sc = replace(sc, simulation=replace(sc.simulation, t_final=0.2))
    with recorded_segments() as calls:
        run = sg.run_scenario(sc.with_controller("nmpc-central"))
    assert PlantIntegrator.segment.__name__ == "segment"
    assert len(calls) == 4
    _, states, plant = replay(calls, SimulationSettings())
    assert plant.method == "dop853-codegen"
    assert np.array_equal(np.array([s[-1] for s in states]), run.result.x[1:])
    row = {"scenario": "paper", "method": "auto", "used": "dop853-codegen",
           "ms_per_segment": 0.25, "error_V": 3e-7, "error_A": 7e-7}
    goal, measured, met = plant_goal([row])[0]
    assert "≤ 0.3 ms" in goal
    assert "0.250 ms" in measured
    assert met
    assert not plant_goal([{**row, "ms_per_segment": 0.31}])[0][2]
    assert not plant_goal([{**row, "error_V": 0.06}])[0][2]


@pytest.mark.slow
def test_the_compiled_steps_are_found_again_by_their_recipe(monkeypatch, tmp_path):
    """A fresh cache: the first integrator builds and compiles the steps and records them
    under their recipe (the model's repr, the tolerances); the second loads that library
    without building them, and integrates bit for bit alike. Another tolerance, or another
    package source, misses the record."""
    from shipgrid.controllers import codegen

    monkeypatch.setenv("SHIPGRID_CACHE", str(tmp_path))
    first = PlantIntegrator(MODEL, SimulationSettings())
    built = []
    monkeypatch.setattr("shipgrid.integration._dop853_interval",
                        lambda *a: built.append(a) or pytest.fail("built again"))
    second = PlantIntegrator(MODEL, SimulationSettings())
    assert second.method == "dop853-codegen"
    assert not built
    for a, b in zip(_segment(first), _segment(second), strict=True):
        assert np.array_equal(a, b)
    recipe = f"plant_steps | {MODEL!r} | rtol=1e-10 atol=1e-08"
    assert codegen.recorded_functions(recipe, ("plant_steps",)) is not None
    assert codegen.recorded_functions(recipe.replace("atol=1e-08", "atol=1e-09"),
                                      ("plant_steps",)) is None
    monkeypatch.setattr(codegen, "_package_source", lambda: b"another source")
    assert codegen.recorded_functions(recipe, ("plant_steps",)) is None


def test_the_error_estimate_is_scipys():
    """The compiled interval's steps and their error estimates, against the same steps
    taken here with SciPy's DOP853 coefficients and scored by SciPy's own acceptance test
    (``DOP853._estimate_error_norm``): the states to 1e-12 relative, the estimates to 1e-9.
    The interval is the first after a restoration step, where the estimates are largest."""
    plant = PlantIntegrator(MODEL, SimulationSettings(integrator=PlantMethod.CVODES))
    dae, nx = plant._dae, MODEL.nx
    nz = nx + dae["quad"].numel()
    z = ca.SX.sym("z", nz)
    rhs = ca.substitute(ca.vertcat(dae["ode"], dae["quad"]), dae["x"], z[:nx])
    f = ca.Function("f", [z, dae["p"], dae["t"]], [rhs])
    settings = SimulationSettings()
    interval = _dop853_interval(f, nx, nz, settings.rtol, settings.atol)
    p = np.concatenate([U, LOADS, SLOPE, [T_S]])
    z0 = np.concatenate([X0, np.zeros(nz - nx)])
    dtau = TAUS[0]
    z_end, errs = (np.asarray(v).ravel() for v in interval(z0, p, 0.0, dtau))

    def rhs_of(tau, y):
        return np.asarray(f(y, p, tau)).ravel()

    h, y, tau = dtau / SUBSTEPS, z0.copy(), 0.0
    for s in range(SUBSTEPS):
        k = np.zeros((DOP853.n_stages + 1, nz))
        k[0] = rhs_of(tau, y)
        for i in range(1, DOP853.n_stages):
            k[i] = rhs_of(tau + DOP853.C[i] * h, y + h * DOP853.A[i, :i] @ k[:i])
        y_new = y + h * DOP853.B @ k[:-1]
        k[-1] = rhs_of(tau + h, y_new)
        scale = settings.atol + settings.rtol * np.maximum(np.abs(y[:nx]), np.abs(y_new[:nx]))
        theirs = DOP853._estimate_error_norm(DOP853, k[:, :nx], h, scale)
        # Σ E5_j k_j cancels to 6e-8–1e-5 of Σ |E5_j k_j| here, so the stages' rounding, in
        # another order on each side, moves the estimate: measured 1e-7–2e-6 relative. 1e-5
        # still tells SciPy's norm-level form from a per-component one (0.2–1.6 % apart)
        assert errs[s] == pytest.approx(theirs, rel=1e-5)
        y, tau = y_new, tau + h
    assert np.allclose(z_end, y, rtol=1e-12, atol=0)
    assert errs.max() > 1e-3  # a value that the test ε ≤ 1 weighs, not a zero


def test_a_limit_switching_inside_a_sample_goes_to_cvodes():
    """`paper-limits` under droop: at the 4 s load step a generator's ramp limit switches
    inside the sample, the compiled steps' own error test fails there, and CVODES finishes
    that segment; every sampled state agrees with CVODES at rtol 1e-12, atol 1e-10 within
    1e-4 V and 1e-3 A (CVODES at the default tolerances is off it by ≈ 1e-5)."""
    sc = sg.load_scenario("paper-limits").with_controller("primary")
    sc = replace(sc, simulation=replace(sc.simulation, t_final=4.5))
    run = sg.run_scenario(sc)
    record = run.metrics["plant_integrator"]
    assert record["cvodes_segments"] >= 1
    assert record["explicit_segments"] >= 80
    tight = sg.run_scenario(replace(sc, simulation=replace(
        sc.simulation, rtol=1e-12, atol=1e-10, integrator="cvodes")))
    err = np.abs(run.result.x - tight.result.x)
    assert err[:, 0].max() < 1e-4
    assert err[:, 1:].max() < 1e-3


@pytest.mark.parametrize(("zones", "explicit"), [
    pytest.param(5, True, marks=pytest.mark.slow),  # compiles the 42-state plant once
    (6, False)])
def test_auto_takes_cvodes_beyond_the_states_the_explicit_steps_are_faster_for(zones, explicit):
    """The zonal ship of 5 zones (42 states) is integrated by the compiled explicit steps,
    that of 6 (50 states) by CVODES throughout, and its record says why: the crossover
    measured side by side (EXPLICIT_MAX_STATES)."""
    from shipgrid.integration import EXPLICIT_MAX_STATES
    from shipgrid.scenario import zonal_scenario

    sc = zonal_scenario(zones).with_controller("primary")
    sc = replace(sc, simulation=replace(sc.simulation, t_final=0.2))
    record = sg.run_scenario(sc).summary()["plant_integrator"]
    assert (record["explicit_segments"] == 4) is explicit
    assert (record["cvodes_segments"] == 4) is not explicit
    if not explicit:
        assert f"50 states, beyond the {EXPLICIT_MAX_STATES}" in record["reason"]
