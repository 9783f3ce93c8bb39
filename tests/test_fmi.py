"""The plant as an FMU: export, FMPy's checks, the round trip against shipgrid's own plant.

The reference is always shipgrid's own plant (ModelPlant, CVODES/DOP853 at rtol 1e-10, atol
1e-8). The FMU integrates by RODAS4 at its default rtol 1e-6, atol 1e-6, which measured
1e-3 V and 1e-2 A from it at the samples, and MAPE and cost within 4e-4 and 3e-6 relative in
the closed loop; the goals asserted (0.05 V and 0.5 A at every sample, MAPE and cost within
0.1 %) hold at that tolerance with those margins.
"""

from __future__ import annotations

import functools
import json
import re
import shutil
import subprocess
import time
import zipfile
from dataclasses import replace
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from shipgrid.cli import main
from shipgrid.errors import ConfigError
from shipgrid.fmi.export import export_fmu
from shipgrid.fmi.plant import FmuPlant
from shipgrid.fmi.variables import load_inputs
from shipgrid.integration import PlantIntegrator
from shipgrid.plant.events import Event, EventKind
from shipgrid.plant.model import GridModel
from shipgrid.scenario import Scenario, load_scenario
from shipgrid.studies.run import run_scenario

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="the export compiles C")

V_TOL, A_TOL = 0.05, 0.5
"""The round trip's goals at every sample (V, A)."""

REL_TOL = 1e-3
"""MAPE and cost of the closed loop around the FMU against the native run: within 0.1 %."""


def _short(s: Scenario) -> Scenario:
    return replace(s, simulation=replace(s.simulation, t_final=1.0)).with_controller(
        "nmpc-central")


def paper_case() -> Scenario:
    """``paper`` for 1 s with a 4 MW load step at 0.5 s (its own profile is flat until 4 s)."""
    s = load_scenario("paper")
    return _short(replace(s, events=(Event(kind=EventKind.SHED, time=0.5, channel="cpl",
                                           value=4e6),)))


def split_case() -> Scenario:
    """``two-zone-split`` for 1 s with its cross-ties opened at 0.5 s instead of 10 s."""
    s = load_scenario("two-zone-split")
    return _short(replace(s, events=tuple(replace(e, time=0.5) for e in s.events)))


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Scenario, Path, object]]:
    """Each case: the scenario, its FMU and its native run."""
    folder = tmp_path_factory.mktemp("fmu")
    out = {}
    for s in (paper_case(), split_case()):
        out[s.name] = (s, export_fmu(s, folder / f"{s.name}.fmu"), run_scenario(s))
    return out


@pytest.mark.parametrize("name", ["paper", "two-zone-split"])
def test_export_passes_fmpys_validation(cases, name: str) -> None:
    s, fmu, _ = cases[name]
    assert validate_fmu(str(fmu)) == []
    md = fmpy.read_model_description(str(fmu), validate=True)
    by_name = {v.name: v for v in md.modelVariables}
    model = GridModel(s.grid)
    x0 = s.plan().x0
    for n, x in zip(model.state_names, x0, strict=True):
        assert by_name[n].causality == "output"
        assert float(by_name[n].start) == pytest.approx(x, rel=1e-12)
    assert {by_name[f"P_{u.name}"].unit for u in s.grid.units} == {"W"}
    assert by_name["grid.units[0].R"].unit == "Ohm"
    assert by_name["grid.units[0].R"].causality == "parameter"
    if s.grid.is_network:
        assert by_name["closed_XT1"].type == "Boolean"
        assert by_name["grid.lines[0].L"].unit == "H"
        assert by_name["grid.buses[0].C"].unit == "F"
        assert by_name[f"P_load_{s.grid.bus_names[0]}"].unit == "W"
    else:
        assert by_name["P_CPL"].causality == "input"


@pytest.mark.skipif(shutil.which("readelf") is None, reason="needs readelf")
def test_binary_links_no_python(cases) -> None:
    _, fmu, _ = cases["paper"]
    with zipfile.ZipFile(fmu) as zf:
        names = [n for n in zf.namelist() if n.startswith("binaries/linux64/")]
        assert names == ["binaries/linux64/shipgrid_paper.so"]
        data = zf.read(names[0])
    lib = fmu.parent / "lib.so"
    lib.write_bytes(data)
    dynamic = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True,
                             check=True).stdout
    needed = set(re.findall(r"Shared library: \[(.+?)\]", dynamic))
    assert needed <= {"libc.so.6", "libm.so.6"}, needed


def test_a_parameter_set_in_the_fmu_acts(cases) -> None:
    """Setting grid.units[0].R before initialisation: 20 ms of the FMU against the native
    plant of the re-tuned grid from the same state (held δV = 0 and loads)."""
    s, fmu, _ = cases["paper"]
    plan = s.plan()
    r = 1.5 * s.grid.units[0].R
    res = fmpy.simulate_fmu(str(fmu), stop_time=0.02, output_interval=0.001,
                            start_values={"grid.units[0].R": r})
    tuned = replace(s.grid, units=(replace(s.grid.units[0], R=r), *s.grid.units[1:]))
    model = GridModel(tuned)
    taus = tuple(np.arange(1, 21) / 20)
    native, _ = PlantIntegrator(model, s.simulation).segment(
        plan.x0, np.zeros(model.nu), plan.profile.loads(0.0, s.grid), np.zeros(model.nd),
        0.02, taus)
    got = np.column_stack([res[n] for n in model.state_names])[1:]
    assert np.abs(got[:, 0] - native[:, 0]).max() < V_TOL
    assert np.abs(got[:, 1:] - native[:, 1:]).max() < A_TOL
    assert abs(native[-1, 1] - plan.x0[1]) > 10 * A_TOL  # the change is seen, not noise


def _input_table(s: Scenario, run) -> np.ndarray:
    """The recorded run's δV and loads (piecewise constant over the samples) and breakers,
    as FMPy's input table: two rows per sample instant, before and after it."""
    model = GridModel(s.grid)
    res = run.result
    t, u = res.t, res.u
    w = np.array([load_inputs(model, d) for d in res.loads])
    breakers = [ln.name for ln in s.grid.lines]
    opened = {e.line: e.time for e in s.events if e.kind is EventKind.BREAKER}
    names = [*model.input_names, *(f"P_{c}" if not s.grid.is_network else f"P_load_{c}"
                                   for c in (("CPL", "PPL") if not s.grid.is_network
                                             else s.grid.bus_names)),
             *(f"closed_{b}" for b in breakers)]
    dtype = [("time", float), *((n, bool if n.startswith("closed_") else float)
                                for n in names)]
    rows = []
    for k in range(len(t) - 1):
        for tt in (t[k], t[k + 1]):
            closed = [opened.get(b, np.inf) > t[k] for b in breakers]
            rows.append((tt, *u[k], *w[k], *closed))
    return np.array(rows, dtype=dtype)


@pytest.mark.parametrize("name", ["paper", "two-zone-split"])
def test_fmpy_simulation_matches_the_native_plant(cases, name: str) -> None:
    """FMPy's own co-simulation of the FMU under the recorded run's inputs: every sample
    within 0.05 V and 0.5 A of shipgrid's plant."""
    s, fmu, run = cases[name]
    _round_trip(s, fmu, run)


def _round_trip(s: Scenario, fmu: Path, run) -> np.ndarray:
    """FMPy's co-simulation of ``fmu`` under ``run``'s inputs, checked against ``run``;
    its sampled states."""
    name = s.name
    plan = s.plan()
    assert not plan.inner_breakpoints  # the loads are constant between samples
    res = fmpy.simulate_fmu(str(fmu), stop_time=s.simulation.t_final,
                            output_interval=s.simulation.t_s / 5,
                            input=_input_table(s, run))
    model = GridModel(s.grid)
    native = run.result
    idx = np.searchsorted(res["time"], native.t - 1e-9)
    assert np.allclose(res["time"][idx], native.t, atol=1e-9)
    got = np.column_stack([res[n] for n in model.state_names])[idx]
    opened = plan.topologies[-1] if plan.topologies else model
    at = native.t >= 0.5 - 1e-12  # the state recorded at an event's instant is the one after
    got[at] = [opened.dead_state(x) for x in got[at]]  # it; the FMU applies it at the next step
    volts = [i for i, n in enumerate(model.state_names) if n.startswith(("Vo", "Vc_"))]
    amps = [i for i, n in enumerate(model.state_names) if n.startswith("I_")]
    assert np.abs(got[:, volts] - native.x[:, volts]).max() < V_TOL
    assert np.abs(got[:, amps] - native.x[:, amps]).max() < A_TOL
    if name == "two-zone-split":
        assert np.all(got[native.t > 0.5][:, model.state_names.index("I_XT1")] == 0.0)
    return got


@pytest.mark.parametrize("name", ["paper", pytest.param("two-zone-split",
                                                         marks=pytest.mark.slow)])
def test_closed_loop_around_the_fmu(cases, name: str) -> None:
    """nmpc-central around FmuPlant against the native run: MAPE and cost within 0.1 %."""
    s, fmu, native = cases[name]
    run = run_scenario(s, plant=functools.partial(FmuPlant, fmu))
    assert run.result.complete, run.result.message
    assert run.metrics["plant_integrator"]["method"] == "fmu"
    for key in ("voltage_mape_pct", "operating_cost"):
        assert run.metrics[key] == pytest.approx(native.metrics[key], rel=REL_TOL), key
    assert np.abs(run.result.x - native.result.x).max() < A_TOL


def test_a_coarser_communication_step_is_the_figures_resolution_and_said(cases) -> None:
    """FmuPlant(step=5 ms): the output grid, and so the continuous figures, are 5 ms apart
    (the envelope's step), the run says they are coarser than the bus's fastest mode needs,
    and the sampled states stay those of the native run (the FMU's own integrator is the
    same; only the points it reports change): 1 A, far above the FMU's error at its
    tolerance, far below any figure. A step beyond t_s is refused naming plant.step."""
    s, fmu, native = cases["paper"]
    run = run_scenario(s, plant=functools.partial(FmuPlant, fmu, step=0.005))
    assert run.result.envelope.step == 0.005
    record = run.metrics["plant_integrator"]
    assert record["output_step_s"] == 0.005
    assert record["mode_step_s"] < 0.005
    assert any("communication step 5 ms, coarser" in r for r in run.status_reasons)
    assert np.abs(run.result.x - native.result.x).max() < 1.0
    fine = run_scenario(s, plant=functools.partial(FmuPlant, fmu))
    assert not any("communication step" in r for r in fine.status_reasons)
    with pytest.raises(ConfigError, match="plant.step"):
        FmuPlant(fmu, s.plan(), step=0.1)


# ---- what is refused -----------------------------------------------------------------------

def _rewritten(fmu: Path, out: Path, old: bytes, new: bytes) -> Path:
    """``fmu`` with the first match of the pattern ``old`` in its description replaced."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename == "modelDescription.xml":
                data, n = re.subn(old, new, data, count=1, flags=re.DOTALL)
                assert n == 1
            dst.writestr(info, data)
    return out


def test_bad_fmus_are_refused_in_one_line(cases, tmp_path: Path) -> None:
    s, fmu, _ = cases["paper"]
    plan = s.plan()
    junk = tmp_path / "junk.fmu"
    junk.write_bytes(b"not a zip")
    bad = {
        "not an FMU (not a zip file)": junk,
        "FMI 4.0; FmuPlant runs FMI 2.0 and 3.0": _rewritten(
            fmu, tmp_path / "v4.fmu", b'fmiVersion="2.0"', b'fmiVersion="4.0"'),
        "model exchange only": _rewritten(fmu, tmp_path / "me.fmu",
                                          rb"<CoSimulation .*?</CoSimulation>",
                                          b'<ModelExchange modelIdentifier="shipgrid_paper"/>'),
        "no variable 'Vo' for the voltage of the bus (Vo)": _rewritten(
            fmu, tmp_path / "novo.fmu", b'name="Vo"', b'name="V_bus"'),
        "variable 'I_SGa' (current of unit SGa (I_SGa)) has unit 'V', expected 'A'":
            _rewritten(fmu, tmp_path / "unit.fmu",
                       b'<Real unit="A" start="1659', b'<Real unit="V" start="1659'),
    }
    for message, path in bad.items():
        with pytest.raises(ConfigError) as err:
            FmuPlant(path, plan)
        assert message in str(err.value)
        assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="no variable 'V_bus'"):
        FmuPlant(fmu, plan, mapping={"Vo": "V_bus"})


def test_cli_export_and_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ship.fmu"
    assert main(["fmu", "export", "paper", "--out", str(out)]) == 0
    assert validate_fmu(str(out)) == []
    for args, message in ((["--fmi", "3"], "cannot read scenario file"),
                          ([], "cannot read scenario file")):
        target = tmp_path / "refused.fmu"
        assert main(["fmu", "export", str(tmp_path / "none.toml"), "--out", str(target),
                     *args]) == 2
        err = capsys.readouterr().err
        assert message in err
        assert err.count("\n") == 1
        assert not target.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ship.fmu"]  # no partial file left
    with pytest.raises(ConfigError, match="FMI 4 is not supported; this export writes FMI 2, 3"):
        export_fmu(load_scenario("paper"), tmp_path / "v4.fmu", fmi_version=4)


@pytest.mark.slow
def test_shipgrid_run_closes_the_loop_around_an_fmu(cases, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """``shipgrid run paper --plant ship.fmu`` under CS-I: the continuous voltage MAPE and the
    cost within 0.1 % of the native run (the issue's goal), the plant named in the summary;
    the power balance, computed on the FMU's outputs by the trapezoidal rule, is reported
    with that reason rather than the native integrator's remedy. A missing FMU is one line
    and exit 2 before the run."""
    _, fmu, _ = cases["paper"]
    common = ["--controller", "nmpc-central", "--set", "simulation.t_final=2", "--quiet"]
    main(["run", "paper", *common, "--out", str(tmp_path / "native")])
    main(["run", "paper", *common, "--plant", str(fmu), "--out", str(tmp_path / "fmu")])
    native, ours = (json.loads((tmp_path / d / "summary.json").read_text())
                    for d in ("native", "fmu"))
    assert ours["complete"]
    assert ours["plant_integrator"]["method"] == "fmu"
    for key in ("voltage_mape_continuous_pct", "operating_cost"):
        assert ours[key] == pytest.approx(native[key], rel=1e-3)
    said = any("the plant is an FMU" in r for r in ours["status_reasons"])
    assert said == (ours["power_balance_max_W"] > 1.0)  # said exactly when it does not close
    capsys.readouterr()
    assert main(["run", "paper", "--plant", str(tmp_path / "none.fmu"), "--quiet",
                 "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "none.fmu: no such file" in err
    assert err.count("\n") == 1


def test_shipgrid_run_loads_its_fmu_once_booked_as_build(
        cases, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """``shipgrid run --plant``: the FMU's binary is loaded once (the check before the run
    reads its description only), and its loading and initialisation, made 0.5 s longer
    here, are in the run's ``build`` time (the primary controller's own start is ~0); an FMU
    that lacks a variable is refused in one line before the run, loading nothing."""
    import shipgrid.fmi.plant as fmi_plant

    _, fmu, _ = cases["paper"]
    loaded = []

    def slow_slave(md, folder):
        loaded.append(folder)
        time.sleep(0.5)
        return slave(md, folder)

    slave = fmi_plant.fmu_slave
    monkeypatch.setattr(fmi_plant, "fmu_slave", slow_slave)
    out = tmp_path / "run"
    assert main(["run", "paper", "--controller", "primary", "--set", "simulation.t_final=0.2",
                 "--plant", str(fmu), "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plant_integrator"]["method"] == "fmu"
    assert len(loaded) == 1
    assert summary["wall_time_s"]["build"] >= 0.5
    capsys.readouterr()
    bad = _rewritten(fmu, tmp_path / "novo.fmu", b'name="Vo"', b'name="V_bus"')
    assert main(["run", "paper", "--plant", str(bad), "--quiet",
                 "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "no variable 'Vo' for the voltage of the bus (Vo)" in err
    assert err.count("\n") == 1
    assert len(loaded) == 1
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_a_scenario_names_its_fmu_plant(cases, tmp_path: Path) -> None:
    """``[plant]`` in a scenario file: its FMU (a path from the file's folder), its
    communication step; the run closes the loop around it as ``--plant`` does, and the
    table reads back."""
    _, fmu, _ = cases["paper"]
    folder = tmp_path / "ship"
    folder.mkdir()
    shutil.copy(fmu, folder / "ship.fmu")
    text = load_scenario("paper").to_toml().replace(
        '[plant]\nfmu = ""', '[plant]\nfmu = "ship.fmu"\nstep = "5 ms"')
    (folder / "s.toml").write_text(text, encoding="utf-8")
    scenario = load_scenario(str(folder / "s.toml"))
    assert scenario.plant.fmu == str(folder / "ship.fmu")
    assert scenario.plant.step == 0.005
    assert main(["run", str(folder / "s.toml"), "--controller", "nmpc-central", "--set",
                 "simulation.t_final=1", "--quiet", "--out", str(tmp_path / "out")]) == 3
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["plant_integrator"]["method"] == "fmu"
    assert summary["plant_integrator"]["output_step_s"] == 0.005
    assert summary["config"]["plant"]["step"] == 0.005


def test_the_plant_table_is_checked_naming_the_field() -> None:
    base = load_scenario("paper")
    for table, message in (
            ({"step": 0.001}, "plant.step and plant.map apply to an FMU plant"),
            ({"fmu": "a.fmu", "step": 0.1}, "plant.step must be at most simulation.t_s"),
            ({"fmu": "a.fmu", "map": {"Vo": 3}}, "plant.map must be a table of"),
            ({"fmu": "a.fmu", "stp": 1}, "did you mean 'step'")):
        data = base.to_dict()
        data["plant"] = table
        with pytest.raises(ConfigError, match=re.escape(message)):
            Scenario.from_dict(data)


# ---- FMI 3.0 -------------------------------------------------------------------------------

class _Fmi3Cases(dict):
    """Each case as an FMI 3.0 FMU, exported when first asked for (its native run is that
    of ``cases``)."""

    def __init__(self, cases: dict, folder: Path) -> None:
        super().__init__()
        self._cases, self._folder = cases, folder

    def __missing__(self, name: str) -> tuple[Scenario, Path]:
        s = self._cases[name][0]
        self[name] = (s, export_fmu(s, self._folder / f"{name}.fmu", fmi_version=3))
        return self[name]


@pytest.fixture(scope="module")
def cases3(cases, tmp_path_factory: pytest.TempPathFactory) -> _Fmi3Cases:
    return _Fmi3Cases(cases, tmp_path_factory.mktemp("fmu3"))


@pytest.mark.parametrize("name", ["paper", pytest.param("two-zone-split",
                                                        marks=pytest.mark.slow)])
def test_fmi3_export_passes_fmpys_validation(cases3, name: str) -> None:
    """FMI 3.0: fmiVersion, instantiationToken, Float64/Boolean variables with their
    starts and units, the independent time, Output and InitialUnknown elements, the
    x86_64-linux binary, buildDescription.xml and the shared core among the sources."""
    s, fmu = cases3[name]
    assert validate_fmu(str(fmu)) == []
    md = fmpy.read_model_description(str(fmu), validate=True)
    assert md.fmiVersion == "3.0"
    assert re.fullmatch(r"\{[0-9a-f-]{36}\}", md.instantiationToken)
    by_name = {v.name: v for v in md.modelVariables}
    model = GridModel(s.grid)
    for n, x in zip(model.state_names, s.plan().x0, strict=True):
        assert (by_name[n].type, by_name[n].causality, by_name[n].initial) == (
            "Float64", "output", "exact")
        assert float(by_name[n].start) == pytest.approx(x, rel=1e-12)
    assert by_name["time"].causality == "independent"
    assert {by_name[f"P_{u.name}"].unit for u in s.grid.units} == {"W"}
    assert by_name["grid.units[0].R"].unit == "Ohm"
    assert {u.name for u in md.unitDefinitions} >= {"V", "A", "W", "Ohm", "s"}
    refs = [v.valueReference for v in md.modelVariables]
    assert len(set(refs)) == len(refs)  # unique across types
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert [u.variable for u in md.outputs] == outputs
    assert [u.variable for u in md.initialUnknowns] == [
        v for v in outputs if v.initial == "calculated"]
    if s.grid.is_network:
        assert by_name["closed_XT1"].type == "Boolean"
        assert by_name["closed_XT1"].start in ("true", True)
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
    assert f"binaries/x86_64-linux/shipgrid_{name.replace('-', '_')}.so" in names
    assert {"sources/buildDescription.xml", "sources/fmu3.c", "sources/core.c",
            "sources/core.h"} <= set(names)
    assert "sources/fmu2.c" not in names


@pytest.mark.parametrize("name", ["paper", pytest.param("two-zone-split",
                                                        marks=pytest.mark.slow)])
def test_fmi3_simulation_matches_the_native_plant(cases, cases3, name: str) -> None:
    """FMPy's co-simulation of the FMI 3 FMU under the recorded run's inputs: within 0.05 V
    and 0.5 A of shipgrid's plant at every sample, and the FMI 2 FMU's numbers exactly (the
    same equations, the same integrator)."""
    s, fmu2, run = cases[name]
    got3 = _round_trip(s, cases3[name][1], run)
    np.testing.assert_array_equal(got3, _round_trip(s, fmu2, run))


def test_fmi3_c_api(cases3) -> None:
    """The FMI 3 calls themselves: doStep's outputs, lastSuccessfulTime, time, a Reset that
    starts over to the same numbers, an unsupported call is fmi3Error with its reason, a
    wrong instantiation token is refused."""
    from fmpy.fmi3 import FMU3Slave

    s, fmu = cases3["paper"]
    md = fmpy.read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    folder = fmpy.extract(str(fmu))
    slave = FMU3Slave(guid=md.instantiationToken, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="t")

    def run_once() -> list[float]:
        slave.enterInitializationMode(startTime=0.0)
        slave.setFloat64([vr["P_CPL"]], [6e6])
        slave.exitInitializationMode()
        for k in range(4):
            assert slave.doStep(0.005 * k, 0.005) == (False, False, False,
                                                       pytest.approx(0.005 * (k + 1)))
        assert slave.getFloat64([vr["time"]]) == [pytest.approx(0.02)]
        return slave.getFloat64([vr["Vo"], vr["P_SGa"]])

    try:
        slave.instantiate()
        first = run_once()
        assert abs(first[0] - s.plan().x0[0]) > 1.0  # the load step is seen
        slave.reset()
        assert run_once() == first
        with pytest.raises(Exception, match=r"status 3 \(error\)"):
            slave.getFMUState()
        with pytest.raises(Exception, match=r"status 3 \(error\)"):
            slave.setFloat64([vr["Vo"]], [1.0])  # a state, after initialisation
        slave.terminate()
    finally:
        slave.freeInstance()
    bad = FMU3Slave(guid="{0}", unzipDirectory=folder,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="b")
    with pytest.raises(Exception, match="Failed to instantiate"):
        bad.instantiate()
    shutil.rmtree(folder, ignore_errors=True)


@pytest.mark.slow
def test_fmi3_cli_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ship.fmu"
    assert main(["fmu", "export", "paper", "--out", str(out), "--fmi", "3"]) == 0
    assert "(FMI 3.0 co-simulation)" in capsys.readouterr().out
    assert fmpy.read_model_description(str(out), validate=True).fmiVersion == "3.0"


def test_closed_loop_around_the_fmi3_fmu(cases, cases3) -> None:
    """nmpc-central around FmuPlant of the FMI 3 FMU (FMU3Slave; its inputs held over each
    communication step) against the native run: MAPE and cost within 0.1 %."""
    s, _, native = cases["paper"]
    run = run_scenario(s, plant=functools.partial(FmuPlant, cases3["paper"][1]))
    assert run.result.complete, run.result.message
    assert run.metrics["plant_integrator"]["method"] == "fmu"
    for key in ("voltage_mape_pct", "operating_cost"):
        assert run.metrics[key] == pytest.approx(native.metrics[key], rel=REL_TOL), key
    assert np.abs(run.result.x - native.result.x).max() < A_TOL
