"""Trips, droop events and dead buses with an FMU plant; the embedded RODAS4's order.

The references are shipgrid's own plant (the native run, or ``GridModel.plant_rhs``
integrated by SciPy's Radau at rtol 1e-11) and, for the order, the matrix exponential.
"""

from __future__ import annotations

import csv
import ctypes
import functools
import json
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from fmpy import extract
from fmpy.fmi2 import FMU2Slave
from fmpy.model_description import read_model_description
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from test_fmi import _rewritten

from shipgrid.cli import main
from shipgrid.controllers.codegen import compiler
from shipgrid.errors import ConfigError
from shipgrid.fmi.description import variables
from shipgrid.fmi.equations import plant_equations
from shipgrid.fmi.export import CSOURCE, _config, _generate, export_fmu
from shipgrid.fmi.plant import FmuPlant
from shipgrid.fmi.variables import load_inputs, signals
from shipgrid.plant.events import Event, EventKind
from shipgrid.plant.model import GridModel
from shipgrid.scenario import Scenario, load_scenario
from shipgrid.studies.run import run_scenario

pytestmark = pytest.mark.skipif(compiler() is None, reason="the export compiles C")

V_TOL, A_TOL, REL_TOL = 0.05, 0.5, 1e-3
"""The round trip's goals: at every sample (V, A); MAPE and cost (relative)."""


def _states(folder: Path, names: tuple[str, ...]) -> np.ndarray:
    with (folder / "timeseries.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return np.array([[float(r[n]) for n in names] for r in rows])


@pytest.mark.slow
def test_a_trip_runs_on_the_fmu_as_on_shipgrids_plant(tmp_path: Path) -> None:
    """``shipgrid run paper-sg-trip --plant`` under CS-I, SGa's trip moved to 0.5 s: every
    sample of the plant's states within 0.05 V and 0.5 A of the native run (measured 0.024 V,
    0.11 A, in the transient the trip starts), SGa's current zero from the trip on, the
    voltage MAPE and the cost within 0.1 % (measured 1.3e-4, 2e-6)."""
    fmu = tmp_path / "ship.fmu"
    assert main(["fmu", "export", "paper-sg-trip", "--out", str(fmu)]) == 0
    common = ["--controller", "nmpc-central", "--set", "simulation.t_final=1",
              "--set", "events[0].time=0.5", "--quiet"]
    main(["run", "paper-sg-trip", *common, "--out", str(tmp_path / "native")])
    main(["run", "paper-sg-trip", *common, "--plant", str(fmu), "--out", str(tmp_path / "fmu")])
    names = GridModel(load_scenario("paper-sg-trip").grid).state_names
    native, ours = (_states(tmp_path / d, names) for d in ("native", "fmu"))
    volts = [i for i, n in enumerate(names) if n.startswith(("Vo", "Vc_"))]
    amps = [i for i, n in enumerate(names) if n.startswith("I_")]
    assert np.abs(ours[:, volts] - native[:, volts]).max() < V_TOL
    assert np.abs(ours[:, amps] - native[:, amps]).max() < A_TOL
    t = np.linspace(0.0, 1.0, len(ours))
    assert np.all(ours[t >= 0.5, names.index("I_SGa")] == 0.0)
    assert np.abs(ours[t < 0.5, names.index("I_SGa")]).min() > 100.0
    summaries = [json.loads((tmp_path / d / "summary.json").read_text())
                 for d in ("native", "fmu")]
    assert all(summary["complete"] for summary in summaries)
    assert summaries[1]["plant_integrator"]["method"] == "fmu"
    for key in ("voltage_mape_continuous_pct", "operating_cost"):
        assert summaries[1][key] == pytest.approx(summaries[0][key], rel=REL_TOL), key


def droop_case() -> Scenario:
    """``paper`` for 1 s: SGb's R from 0.1 to 0.3 Ω at 0.3 s, SCa's C from 5 to 2 F at 0.6 s,
    a 4 MW load step at 0.45 s."""
    s = load_scenario("paper")
    events = (Event(kind=EventKind.DROOP, time=0.3, unit="SGb", R=0.3),
              Event(kind=EventKind.SHED, time=0.45, channel="cpl", value=4e6),
              Event(kind=EventKind.DROOP, time=0.6, unit="SCa", C=2.0))
    return replace(s, name="paper-droop", events=events,
                   simulation=replace(s.simulation, t_final=1.0)).with_controller(
                       "nmpc-central")


@pytest.mark.slow
@pytest.mark.parametrize("version", [2, 3])
def test_droop_events_run_on_the_fmu_as_on_shipgrids_plant(tmp_path: Path,
                                                            version: int) -> None:
    """Droop events set the FMU's tunable R and C between steps: every sample within 0.05 V
    and 0.5 A of the native run, MAPE and cost within 0.1 % (measured 1 mV, 1.3 mA; 1.1e-4,
    6e-7); and they act (the run differs from one without them by far more)."""
    s = droop_case()
    fmu = export_fmu(s, tmp_path / "ship.fmu", fmi_version=version)
    native = run_scenario(s)
    run = run_scenario(s, plant=functools.partial(FmuPlant, fmu))
    assert run.result.complete, run.result.message
    names = GridModel(s.grid).state_names
    dx = np.abs(run.result.x - native.result.x)
    volts = [i for i, n in enumerate(names) if n.startswith(("Vo", "Vc_"))]
    amps = [i for i, n in enumerate(names) if n.startswith("I_")]
    assert dx[:, volts].max() < V_TOL
    assert dx[:, amps].max() < A_TOL
    for key in ("voltage_mape_pct", "operating_cost"):
        assert run.metrics[key] == pytest.approx(native.metrics[key], rel=REL_TOL), key
    plain = run_scenario(replace(s, events=s.events[1:2]))
    assert np.abs(plain.result.x - native.result.x)[:, amps].max() > 50 * A_TOL


def test_an_fmu_without_the_event_variables_is_refused_in_one_line(tmp_path: Path) -> None:
    """As an older shipgrid's FMU: without ``connected_SGa`` it runs ``paper`` and is refused
    for ``paper-sg-trip``; with a fixed R it is refused for a droop event; each in one line
    naming the variable and the event."""
    fmu = export_fmu(load_scenario("paper"), tmp_path / "ship.fmu")
    old = _rewritten(fmu, tmp_path / "old.fmu",
                     rb'<ScalarVariable\s+name="connected_SGa".*?</ScalarVariable>', b"")
    FmuPlant(old, load_scenario("paper").plan())
    fixed = _rewritten(fmu, tmp_path / "fixed.fmu",
                       rb'(name="grid\.units\[1\]\.R"[^>]*variability=)"tunable"',
                       rb'\1"fixed"')
    for path, plan, message in (
            (old, load_scenario("paper-sg-trip").plan(),
             "no variable 'connected_SGa' for the unit SGa connected (false: tripped) "
             "(connected_SGa), which the trip event at t = 10 s sets"),
            (fixed, droop_case().plan(),
             "variable 'grid.units[1].R' (droop resistance of SGb (grid.units[1].R), which "
             "the droop event at t = 0.3 s sets) is a parameter Real (fixed), expected a "
             "tunable parameter or an input Real")):
        with pytest.raises(ConfigError) as err:
            FmuPlant(path, plan)
        assert message in str(err.value)
        assert "\n" not in str(err.value)


# ---- dead buses ------------------------------------------------------------------------

def _dead_island() -> tuple[Scenario, GridModel]:
    """``two-zone-split`` with its cross-ties open and the starboard island's sources (PGM2,
    B1) tripped: buses Z1S and Z2S dead."""
    s = load_scenario("two-zone-split")
    model = GridModel(s.grid)
    for line in ("XT1", "XT2"):
        model = model.switched(line, False)
    for unit in ("PGM2", "B1"):
        model = model.disconnected(unit)
    assert model.bus_live.tolist() == [1.0, 0.0, 1.0, 0.0]
    return s, model


def test_the_equations_hold_dead_buses_as_the_model() -> None:
    """On a topology with a dead island the generated right-hand side is the model's."""
    s, dead = _dead_island()
    plan = s.plan()
    d0 = plan.profile.loads(0.0, s.grid)
    eqs = plant_equations(s.grid, plan.x0, d0)
    p = np.array([q.value for q in eqs.parameters])
    x = dead.dead_state(plan.x0)
    u = np.linspace(-20.0, 20.0, dead.nu)
    got = np.asarray(eqs.rhs(x, u, load_inputs(dead, d0), dead.activity, p)).ravel()
    assert np.allclose(got, _plant_rhs(dead, u, d0)(x), rtol=1e-9, atol=1e-9)
    assert np.all(got[:len(dead.activity)][dead.activity == 0.0] == 0.0)


def _plant_rhs(model: GridModel, u: np.ndarray, d: np.ndarray):
    """x ↦ ``model.plant_rhs(x, u, d)`` as a flat array."""
    xs = ca.SX.sym("x", model.nx)
    f = ca.Function("f", [xs], [model.plant_rhs(xs, u, d)])
    return lambda x: np.asarray(f(x)).ravel()


@pytest.mark.slow
def test_a_dead_island_in_the_fmu_is_shipgrids(tmp_path: Path) -> None:
    """Breakers and trips through the FMU's Booleans leave the starboard island dead: its
    voltages and currents zero, and the live island 50 ms on within 1 mV and 10 mA of
    ``plant_rhs`` on that topology integrated by Radau from the same state."""
    s, dead = _dead_island()
    fmu = export_fmu(s, tmp_path / "ship.fmu")
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    folder = extract(str(fmu), str(tmp_path / "x"))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    states = [vr[n] for n in dead.state_names]
    slave.doStep(0.0, 0.01)
    x1 = np.array(slave.getReal(states))
    switches = ["closed_XT1", "closed_XT2", "connected_PGM2", "connected_B1"]
    slave.setBoolean([vr[n] for n in switches], [False] * 4)
    for k in range(5):
        slave.doStep(0.01 + 0.01 * k, 0.01)
    got = np.array(slave.getReal(states))
    slave.terminate()
    slave.freeInstance()
    held = dead.activity == 0.0
    assert np.all(got[:len(held)][held] == 0.0)
    d0 = s.plan().profile.loads(0.0, s.grid)
    f = _plant_rhs(dead, np.zeros(dead.nu), d0)
    ref = solve_ivp(lambda _, x: f(x), (0.01, 0.06), dead.dead_state(x1),
                    method="Radau", rtol=1e-11, atol=1e-9).y[:, -1]
    volts = [i for i, n in enumerate(dead.state_names) if n.startswith(("Vo", "Vc_"))]
    amps = [i for i, n in enumerate(dead.state_names) if n.startswith("I_")]
    assert np.abs(got[volts] - ref[volts]).max() < 1e-3
    assert np.abs(got[amps] - ref[amps]).max() < 1e-2


# ---- the embedded integrator's order ---------------------------------------------------

HARNESS = r"""
#include "core.c"
/* n RODAS4 steps of length h from x, in place: the fixed-step test hook of core.c */
void fixed_steps(double *x, double h, int n) {
    static Core m;
    int i;
    core_start(&m);
    memcpy(m.y, x, sizeof m.y);
    for (i = 0; i < n; i++) {
        rodas_step(&m, i * h, h, 1.0);
        memcpy(m.y, m.yn, sizeof m.y);
    }
    memcpy(x, m.y, sizeof m.y);
}
"""


def _fixed_step_rodas(folder: Path, a: np.ndarray) -> ctypes.CDLL:
    """core.c's RODAS4 step on dx/dt = A x, compiled with a harness that calls it h by h.

    The sources are the ``paper`` export's, ``config.h`` included, with the generated
    equations replaced by the linear system's (the same functions and arguments).
    """
    s = load_scenario("paper")
    plan = s.plan()
    d0 = plan.profile.loads(0.0, s.grid)
    eqs = plant_equations(s.grid, plan.x0, d0)
    model = eqs.model
    args = [ca.SX.sym(n, eqs.rhs.size1_in(i)) for i, n in enumerate("xuwap")]
    rates = [ca.SX.sym("ud", model.nu), ca.SX.sym("wd", eqs.rhs.size1_in(2))]
    x = args[0]
    linear = replace(
        eqs, rhs=ca.Function("sgfmu_rhs", args, [ca.mtimes(ca.DM(a), x)]),
        jacobian=ca.Function("sgfmu_jac", args, [ca.DM(a) + 0 * x[0]]),
        time_derivative=ca.Function("sgfmu_dfdt", [*args, *rates], [ca.SX.zeros(model.nx)]))
    folder.mkdir()
    _generate(linear, folder)
    table = variables(signals(model), list(plan.x0), list(load_inputs(model, d0)),
                      eqs.parameters, [True] * model.n_lines)
    (folder / "config.h").write_text(_config(linear, table, "{order}"), encoding="utf-8")
    for name in ("core.c", "core.h"):
        shutil.copy(CSOURCE / name, folder / name)
    (folder / "harness.c").write_text(HARNESS, encoding="utf-8")
    library = folder / "harness.so"
    subprocess.run([str(compiler()), "-O2", "-shared", "-fPIC", f"-I{folder}",
                    str(folder / "harness.c"), str(folder / "model.c"), "-o", str(library),
                    "-lm"], check=True, capture_output=True)
    lib = ctypes.CDLL(str(library))
    lib.fixed_steps.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.c_double, ctypes.c_int]
    return lib


def _paper_jacobian() -> np.ndarray:
    """The ``paper`` plant's ∂f/∂x at its operating point (eigenvalues −3.4 to −518 s⁻¹)."""
    s = load_scenario("paper")
    plan = s.plan()
    model = GridModel(s.grid)
    return model.linearize(plan.x0, np.zeros(model.nu), plan.profile.loads(0.0, s.grid))[0]


def _stiff(n: int) -> np.ndarray:
    """A symmetric A with eigenvalues −1 to −10⁶ s⁻¹, log-spaced, in a random basis."""
    q, _ = np.linalg.qr(np.random.default_rng(1).standard_normal((n, n)))
    return q @ np.diag(-np.logspace(0, 6, n)) @ q.T


@pytest.mark.slow
@pytest.mark.parametrize(("case", "t_end", "steps"), [
    ("paper", 0.05, (64, 128, 256, 512, 1024, 2048)),
    ("stiff", 1.0, (4, 8, 16, 32, 64))])
def test_rodas4_global_error_falls_as_h4(tmp_path: Path, case: str, t_end: float,
                                         steps: tuple[int, ...]) -> None:
    """With a fixed step h, core.c's RODAS4 has a global error at t_end (against the matrix
    exponential) that falls as h⁴: the fitted slope of log error on log h within ±0.3 of 4
    (measured 4.0 on ``paper``'s linearisation, h·|λ|max 0.01 to 0.4; 4.1 on the stiff
    spectrum, h·|λ|max 2.5·10⁵ to 1.6·10⁴), over steps where round-off does not dominate
    (errors 3e-3 to 3e-9 and 2e-4 to 2e-9 from a state of norm ~30)."""
    nx = len(GridModel(load_scenario("paper").grid).state_names)
    a = _paper_jacobian() if case == "paper" else _stiff(nx)
    lib = _fixed_step_rodas(tmp_path / "src", a)
    x0 = np.random.default_rng(0).standard_normal(nx) * 10.0
    exact = expm(a * t_end) @ x0
    errors = []
    for n in steps:
        x = x0.copy()
        lib.fixed_steps(x.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), t_end / n, n)
        errors.append(np.abs(x - exact).max())
    slope = np.polyfit(np.log(t_end / np.array(steps)), np.log(errors), 1)[0]
    assert abs(slope - 4.0) < 0.3, (slope, errors)
    assert max(errors) < 1e-2 * np.abs(x0).max()
