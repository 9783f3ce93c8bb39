"""The exported FMU's tunable ratings and limits (docs/fmi.md, "The variables").

Every rating and limit the plant enforces (P_max, a generator's ramp_max, a storage unit's
E_max, soc_min, soc_max) is a parameter under its scenario path, set before initialisation.
The references are independent of the FMU: the scenario with the same value set by its path
(``with_assignments``, as ``--set`` does), and shipgrid's own plant on that scenario's grid
(CVODES at rtol 1e-10), against the FMU's own RODAS4 at rtol 1e-6.
"""

from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

import casadi as ca
import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from shipgrid.fmi.equations import NO_RATING, plant_equations
from shipgrid.fmi.export import export_fmu
from shipgrid.fmi.variables import load_inputs
from shipgrid.integration import PlantIntegrator
from shipgrid.plant.grid import SOC_TAPER, UnitKind
from shipgrid.plant.model import GridModel
from shipgrid.scenario import Scenario, load_scenario
from shipgrid.studies.sweep import with_assignments

pytestmark = [pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                 reason="the export compiles C"),
              pytest.mark.slow]  # three FMUs compiled: the slow lane

V_TOL, A_TOL = 0.05, 0.5
"""Within these of shipgrid's plant at every sample (V, A): the goals of the round trip of
tests/test_fmi.py, whose measured error at the FMU's rtol 1e-6 is 1e-3 V and 1e-2 A; the
same integrator and tolerances run here, only the parameters differ."""

SOC_TOL = 1e-5
"""A state of charge within this of shipgrid's plant: ten times the FMU's atol on a state of
charge (1e-6), its error control's scale (measured: 2e-6 at most, where SCa's E_max cut to
4 % makes its SOC fall by 0.39 in the 50 ms)."""

LOAD_STEP = 22e6
"""The constant-power load over the runs (W), up from paper's 18 MW at t = 0."""


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], Path]:
    """The FMUs of ``paper-limits`` (FMI 2 and 3) and ``paper`` (no ratings, FMI 2)."""
    folder = tmp_path_factory.mktemp("fmu-params")
    return {(name, v): export_fmu(load_scenario(name), folder / f"{name}-{v}.fmu",
                                  fmi_version=v)
            for name, v in (("paper-limits", 2), ("paper-limits", 3), ("paper", 2))}


def _limits(s: Scenario) -> dict[str, tuple[str, float]]:
    """The limits the plant enforces, by scenario path: (unit, the scenario's value)."""
    out = {}
    for i, u in enumerate(s.grid.units):
        fields = ["P_max", *(["ramp_max"] if u.kind is UnitKind.GENERATOR else []),
                  *(["E_max", "soc_min", "soc_max"] if u.has_soc else [])]
        out |= {f"grid.units[{i}].{f}": ({"P_max": "W", "ramp_max": "W/s", "E_max": "J"}.get(
            f, "1"), getattr(u, f)) for f in fields}
    return out


@pytest.mark.parametrize(("name", "version"), [("paper-limits", 2), ("paper-limits", 3),
                                               ("paper", 2)])
def test_every_limit_is_a_parameter_under_its_path(fmus, name: str, version: int) -> None:
    """modelDescription.xml lists each limit as a fixed parameter under its scenario path,
    with its unit (in UnitDefinitions), a description, min (and max for a SOC bound) and
    the scenario's value as start (the largest double for a rating it does not give); no
    unit's I_max (the plant does not enforce it)."""
    s = load_scenario(name)
    md = fmpy.read_model_description(str(fmus[name, version]), validate=True)
    by_name = {v.name: v for v in md.modelVariables}
    defined = {u.name for u in md.unitDefinitions}
    for path, (unit, value) in _limits(s).items():
        v = by_name[path]
        assert (v.causality, v.variability, v.unit) == ("parameter", "fixed", unit), path
        assert unit in defined
        assert float(v.start) == (value if math.isfinite(value) else NO_RATING), path
        unit_name = s.grid.units[int(re.match(r"grid\.units\[(\d+)]", path)[1])].name
        assert unit_name in v.description
        assert float(v.min) == 0.0
        assert v.max == ("1.0" if unit == "1" else None), path
    assert not [n for n in by_name if n.endswith(".I_max")]
    assert sum(n.startswith("grid.units[") and n.endswith(("P_max", "ramp_max", "E_max", "min",
                                                           "max")) for n in by_name) == len(
        _limits(s))


@pytest.mark.parametrize("name", ["two-zone", "paper-limits"])
def test_tuned_equations_are_those_of_the_tuned_scenario(name: str) -> None:
    """The FMU's equations at every parameter changed equal GridModel.plant_rhs of the
    scenario with the same values set by their paths, at a point where the limits act (δV
    of ±500 V, each state of charge inside the taper of its soc_min); every parameter
    enters them (none is a constant compiled in)."""
    s = load_scenario(name)
    plan = s.plan()
    d0 = plan.profile.loads(0.0, s.grid)
    eqs = plant_equations(s.grid, plan.x0, d0)
    rng = np.random.default_rng(3)
    values = {}
    for p in eqs.parameters:
        if p.value == NO_RATING:  # a rating given where the scenario has none
            values[p.name] = rng.uniform(2e6, 8e6)
        elif p.name.endswith(("soc_min", "soc_max")):
            values[p.name] = min(p.value * rng.uniform(0.9, 1.1), 1.0)
        else:
            values[p.name] = p.value * rng.uniform(0.7, 1.4)
    ref = GridModel(with_assignments(s, list(values.items())).grid)
    x = plan.x0 * rng.uniform(0.98, 1.02, len(plan.x0))
    for w in eqs.soc_windows:
        x[w.state] = values[eqs.parameters[w.low].name] + 0.5 * SOC_TAPER
    u = rng.choice([-500.0, 500.0], ref.nu)
    xs, us, ds = ca.SX.sym("x", ref.nx), ca.SX.sym("u", ref.nu), ca.SX.sym("d", ref.nd)
    want = np.asarray(ca.Function("f", [xs, us, ds], [ref.plant_rhs(xs, us, ds)])(x, u, d0))
    got = np.asarray(eqs.rhs(x, u, load_inputs(ref, d0), ref.activity,
                             np.array(list(values.values()))))
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-9)
    entries = np.diff(eqs.rhs.sparsity_jac(4, 0).colind())  # ∂f/∂p's entries by parameter
    assert [p.name for p, k in zip(eqs.parameters, entries, strict=True) if k == 0] == []


def _native(s: Scenario, changes: dict[str, float], h: float, n: int) -> np.ndarray:
    """shipgrid's plant of ``s`` with ``changes`` set by their paths, from the FMU's start
    (the scenario's x0), under δV = 0 and the load step: the states at n points over h."""
    grid = with_assignments(s, list(changes.items())).grid
    model = GridModel(grid)
    d = np.array([LOAD_STEP, 0.0])
    xs, _ = PlantIntegrator(model, s.simulation).segment(
        s.plan().x0, np.zeros(model.nu), d, np.zeros(model.nd), h,
        tuple(np.arange(1, n + 1) / n))
    return xs


CHANGES = {
    "P_max of SGa below its load": ("paper-limits", {"grid.units[0].P_max": 9e6}),
    "ramp_max of SGa": ("paper-limits", {"grid.units[0].ramp_max": 1e5}),
    "soc_min of Ba at its SOC": ("paper-limits", {"grid.units[2].soc_min": 0.6 - SOC_TAPER / 2}),
    "E_max of SCa": ("paper-limits", {"grid.units[4].E_max": 2e5}),
    "P_max given to paper's Ba": ("paper", {"grid.units[2].P_max": 1e6}),
}


@pytest.mark.parametrize(("case", "version"), [(c, v) for c, (name, _) in CHANGES.items()
                                               for v in (2, 3)
                                               if v == 2 or name == "paper-limits"])
def test_a_tuned_limit_changes_the_run_as_the_plants(fmus, case: str, version: int) -> None:
    """FMPy's run of the FMU (50 ms after a 4 MW load step) with one limit set before
    initialisation (fmi2SetReal / fmi3SetFloat64) against shipgrid's plant of the scenario
    with that value: every sample within 0.05 V, 0.5 A and 1e-5 of a state of charge (the
    measured errors are 1e-3 V, 4e-3 A, 2e-6); and away from the FMU's run at the scenario's
    value by more than ten times that, so an FMU that ignored the value would fail."""
    name, changes = CHANGES[case]
    s = load_scenario(name)
    model = GridModel(s.grid)
    h, n = 0.05, 50

    def run(start: dict[str, float]) -> np.ndarray:
        res = fmpy.simulate_fmu(str(fmus[name, version]), stop_time=h, output_interval=h / n,
                                start_values={"P_CPL": LOAD_STEP, **start})
        return np.column_stack([res[k] for k in model.state_names])[1:]

    got, want = run(changes), _native(s, changes, h, n)
    volts = [i for i, k in enumerate(model.state_names) if k.startswith(("Vo", "Vc_"))]
    amps = [i for i, k in enumerate(model.state_names) if k.startswith("I_")]
    socs = [i for i, k in enumerate(model.state_names) if k.startswith("SOC_")]
    assert np.abs(got[:, volts] - want[:, volts]).max() < V_TOL
    assert np.abs(got[:, amps] - want[:, amps]).max() < A_TOL
    if socs:
        assert np.abs(got[:, socs] - want[:, socs]).max() < SOC_TOL
    change = np.abs(got - run({}))
    assert (change[:, amps].max() > 10 * A_TOL
            or (socs and change[:, socs].max() > 10 * SOC_TOL)), "the change is not seen"


def _initialise(fmu: Path, values: dict[str, float]) -> tuple[FMU2Slave, Path]:
    """The FMU instantiated, ``values`` set in initialisation mode (exit still to call)."""
    md = fmpy.read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    folder = Path(fmpy.extract(str(fmu)))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(folder),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="t")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([vr[k] for k in values], list(values.values()))
    return slave, folder


@pytest.mark.parametrize(("values", "message"), [
    ({"grid.units[0].P_max": -1e6}, "parameter grid.units[0].P_max = -1e+06: must be > 0 "
                                     f"(inf or {NO_RATING:.17g}: none)"),
    ({"grid.units[0].ramp_max": 0.0}, "parameter grid.units[0].ramp_max = 0: must be > 0 "
                                      f"(inf or {NO_RATING:.17g}: none)"),
    ({"grid.units[2].E_max": math.inf},
     "parameter grid.units[2].E_max = inf: must be finite and > 0"),
    ({"grid.units[2].soc_max": 1.5},
     "parameter grid.units[2].soc_max = 1.5: must be >= 0 and <= 1"),
    ({"grid.units[2].soc_min": 0.5, "grid.units[2].soc_max": 0.51},
     "parameters grid.units[2].soc_min = 0.5 and grid.units[2].soc_max = 0.51: must leave "
     "more than 0.02 between them"),
    ({"grid.units[2].soc_min": 0.7},
     "SOC_Ba = 0.6 at the start: must lie within [grid.units[2].soc_min, "
     "grid.units[2].soc_max] = [0.7, 0.9]"),
    ({"grid.units[0].R": math.nan}, "parameter grid.units[0].R = nan: must be finite and > 0"),
])
def test_a_bad_limit_is_an_fmi2_error(fmus, capsys: pytest.CaptureFixture[str],
                                      values: dict[str, float], message: str) -> None:
    """A value the scenario would refuse, set before initialisation: exitInitializationMode
    returns fmi2Error (status 3) and logs which parameter and what it must be."""
    slave, folder = _initialise(fmus["paper-limits", 2], values)
    try:
        with pytest.raises(Exception, match=r"fmi2ExitInitializationMode.*status 3 \(error\)"):
            slave.exitInitializationMode()
        assert capsys.readouterr().out.splitlines() == [f"[ERROR] {message}"]
    finally:
        slave.freeInstance()
        shutil.rmtree(folder, ignore_errors=True)


def test_a_bad_limit_is_an_fmi3_error(fmus, capsys: pytest.CaptureFixture[str]) -> None:
    """The same check behind FMI 3: fmi3ExitInitializationMode is fmi3Error (status 3)."""
    with pytest.raises(Exception, match=r"fmi3ExitInitializationMode.*status 3 \(error\)"):
        fmpy.simulate_fmu(str(fmus["paper-limits", 3]), stop_time=0.01,
                          start_values={"grid.units[1].P_max": -1.0})
    assert "parameter grid.units[1].P_max = -1: must be > 0" in capsys.readouterr().out


def test_inf_is_no_rating(fmus) -> None:
    """A rating set to inf (the scenario's "none") is kept as the largest double, and runs
    as it does: the same outputs to the last bit."""
    names = ("grid.units[0].P_max", "grid.units[0].ramp_max")
    md = fmpy.read_model_description(str(fmus["paper", 2]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    states = GridModel(load_scenario("paper").grid).state_names
    outputs = []
    for value in (math.inf, NO_RATING):
        slave, folder = _initialise(fmus["paper", 2], dict.fromkeys(names, value))
        try:
            assert slave.getReal([vr[n] for n in names]) == [NO_RATING, NO_RATING]
            slave.exitInitializationMode()
            slave.doStep(0.0, 0.01)
            outputs.append(slave.getReal([vr[n] for n in states]))
            slave.terminate()
        finally:
            slave.freeInstance()
            shutil.rmtree(folder, ignore_errors=True)
    assert outputs[0] == outputs[1]
