"""Bad input, impossible loads, faults, uncertainty and interrupted runs."""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shipgrid as sg
from shipgrid.cli import main
from shipgrid.console import capture_native_output, console
from shipgrid.errors import ConfigError, ShipgridError
from shipgrid.plant.events import Event
from shipgrid.studies.run import bridging_energy, check_feasible

PAPER = sg.paper_scenario().to_dict()


def short(d: dict, t_final: float = 0.1) -> dict:
    d = copy.deepcopy(d)
    d["simulation"]["t_final"] = t_final
    return d


# ---- every input either runs or raises the configuration error ----------------------------
FIELDS = [
    ("name",), ("description",), ("controller",),
    ("simulation", "t_final"), ("simulation", "t_s"), ("simulation", "dense_dt"),
    ("simulation", "rtol"), ("simulation", "atol"),
    ("nmpc", "horizon"), ("nmpc", "Q"), ("nmpc", "R"), ("nmpc", "economic"),
    ("nmpc", "psi_scale"), ("nmpc", "dv_max"), ("nmpc", "v_band"), ("nmpc", "slack_weight"),
    ("nmpc", "preview"), ("nmpc", "solver"), ("nmpc", "transcription"),
    ("nmpc", "elements"), ("nmpc", "degree"), ("nmpc", "follow_plant"),
    ("uncertainty", "noise_V"), ("uncertainty", "seed"), ("uncertainty", "model_error_pct"),
    ("grid", "V_ref"), ("grid", "C_eq"), ("grid", "units", 1, "R"), ("grid", "units", 1, "L"),
    ("grid", "units", 4, "C"), ("grid", "units", 2, "kind"), ("grid", "units", 0, "name"),
    ("grid", "units", 3, "psi"), ("grid", "units", 0, "I_max"),
    ("profile", "cpl", 0, "times"), ("profile", "cpl", 0, "values"),
    ("profile", "cpl", 0, "interpolation"), ("profile", "ppl", 0, "start"),
    ("profile", "ppl", 0, "duration"), ("profile", "ppl", 0, "value"),
    ("profile", "ppl", 1, "count"), ("profile", "ppl", 1, "on"), ("profile", "ppl", 1, "off"),
    ("events",), ("grid", "units"), ("profile",), ("nmpc",),
]
VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 0.0, -1.0, 1e-300, 1e300, 0.05, 2, 10, 1e7, 5e8, 20.0]),
    st.text(max_size=8),
    st.sampled_from(["primary", "nmpc-central", "nmpc-local", "hold", "schedule", "on",
                     "off", "ipopt", "fatrop", "collocation", "generator", "battery",
                     "supercapacitor", "linear", "hold"]),
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=32), max_size=4),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
    st.just([{"kind": "trip", "time": 0.05, "unit": "SGa"}]),
)


def _set(d: dict, path: tuple, value: object) -> None:
    for key in path[:-1]:
        d = d[key]
    if value is None and isinstance(d, dict):
        d.pop(path[-1], None)  # None stands for "field missing"
    else:
        d[path[-1]] = value


@pytest.mark.slow
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(FIELDS), value=VALUES, extra_key=st.booleans())
def test_any_scenario_runs_or_raises_config_error(path, value, extra_key) -> None:
    """Break one field of the paper scenario (a 0.1 s run) with an arbitrary value: either
    the scenario builds and runs to a result, or a ShipgridError (ConfigError,
    VoltageCollapseError) is raised — never another exception, never a hang."""
    d = short(PAPER)
    _set(d, path, value)
    if extra_key:
        d["nmpc"] = {**d.get("nmpc", {}), "horizn": 3} if isinstance(d.get("nmpc"), dict) \
            else d.get("nmpc")
    try:
        sc = sg.Scenario.from_dict(d)
        if sc.simulation.t_final / sc.simulation.t_s > 40 or sc.nmpc.horizon > 40:
            return  # valid but long: building is covered elsewhere
        run = sg.run_scenario(sc)
        # it ran: to the end, or to a recorded reason (collapse, integrator failure)
        assert run.result.complete or run.result.message != "completed"
    except ShipgridError as err:
        assert str(err)


def test_a_subnormal_capacitance_is_refused_naming_the_field() -> None:
    """A positive number below the smallest normal float (found by the property test above:
    C_eq = 2.2e-313, whose reciprocal overflows to inf in the model's Jacobian) is refused
    as any other bad value is, naming the field."""
    d = short(PAPER)
    d["grid"]["C_eq"] = 2.2250738585e-313
    with pytest.raises(ConfigError, match=r"grid\.C_eq must be a number > 0 F.*smallest normal"):
        sg.Scenario.from_dict(d)


# ---- the CLI: exit 2, one line naming the field, no traceback ------------------------------
def _shown(tmp_path: Path) -> str:
    return sg.load_scenario("paper").to_toml()


BREAKAGES = {
    "value": (lambda s: s.replace("R = 0.1\n", "R = -0.1\n"), "R of unit SGb"),
    "type": (lambda s: s.replace("horizon = 10", 'horizon = "ten"'), "nmpc.horizon"),
    "one stage": (lambda s: s.replace("horizon = 10", "horizon = 1"),
                  "nmpc.horizon must be an integer >= 2 samples, got 1"),
    "key": (lambda s: s.replace("t_s = 0.05", "ts = 0.05"), "did you mean 't_s'"),
    "syntax": (lambda s: s.replace("t_s = 0.05", "t_s = = 0.05"), "malformed TOML"),
    "kind": (lambda s: s.replace('kind = "battery"', 'kind = "fuelcell"', 1), "kind"),
    "enum": (lambda s: s.replace('preview = "schedule"', 'preview = "psychic"'),
             "nmpc.preview"),
    "multiple": (lambda s: s.replace("t_final = 20.0", "t_final = 20.01"), "t_final"),
    "times": (lambda s: s.replace("    8.0,\n", "    -8.0,\n", 1), "times"),
    "collapse": (lambda s: s.replace("24000000.0", "400000000.0"), "collapse"),
    "atol": (lambda s: s.replace("atol = 1e-08", "atol = 1000.0"),
             "simulation.atol must be ≤ 1e-5 V, A (where the metrics can trust the plant "
             "integration), got 1000.0"),
    "rtol": (lambda s: s.replace("rtol = 1e-10", "rtol = 0.001"),
             "simulation.rtol must be ≤ 1e-8 (where the metrics can trust the plant "
             "integration), got 0.001"),
}


@pytest.mark.parametrize("case", sorted(BREAKAGES))
def test_cli_bad_scenario_exit_2(case: str, tmp_path: Path, capsys) -> None:
    edit, expected = BREAKAGES[case]
    text = edit(_shown(tmp_path))
    assert text != _shown(tmp_path)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    rc = main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "Traceback" not in err
    assert expected in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()  # refused: no empty run folder left behind


def test_cli_debug_shows_traceback(tmp_path: Path, capsys) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(_shown(tmp_path).replace("R = 0.1\n", "R = -0.1\n"))
    assert main(["--debug", "run", str(path), "--quiet"]) == 2
    assert "Traceback" in capsys.readouterr().err


def test_unknown_scenario_name(capsys) -> None:
    assert main(["run", "no-such-ship", "--quiet"]) == 2
    assert "neither a built-in" in capsys.readouterr().err


# ---- the console: solver output in solver.log, output folders, undecodable files -----------
def _collapsing_toml(tmp_path: Path) -> Path:
    """Primary control, 30 MW + a 30 MW step at 0.5 s: the bus collapses dynamically and
    CVODES complains (mxstep) before the run ends."""
    d = short(PAPER, 2.0)
    d["controller"] = "primary"
    d["profile"] = {"cpl": [{"kind": "constant", "value": 30e6},
                            {"kind": "step", "time": 0.5, "value": 30e6}]}
    p = tmp_path / "collapse.toml"
    p.write_text(tomli_w.dumps(d))
    return p


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shipgrid.cli", *args], capture_output=True,
                          text=True, timeout=300)


@pytest.mark.slow
def test_solver_output_goes_to_solver_log_not_the_console(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _cli("run", str(_collapsing_toml(tmp_path)), "--out", str(out))
    assert proc.returncode == 1, proc.stderr
    for noise in ("[CVODES", "mxstep", "Internal t ="):
        assert noise not in proc.stderr
        assert noise not in proc.stdout
    # nothing but the announcements of a first run's compilations (a fresh cache), and no
    # progress bar: stderr is not a terminal
    assert all(line.startswith("shipgrid: compil") for line in proc.stderr.splitlines())
    assert "voltage collapse" in proc.stdout
    assert "solver.log" in proc.stdout
    log = (out / "solver.log").read_text()
    assert log.startswith("== shipgrid run, ")
    assert "mxstep steps taken" in log
    proc = _cli("--debug", "run", str(_collapsing_toml(tmp_path)), "--out", str(out), "--quiet")
    assert "mxstep steps taken" in proc.stderr  # --debug shows it too
    assert (out / "solver.log").read_text().count("== shipgrid run") == 1  # a fresh log


def test_capture_keeps_python_console_and_nests(tmp_path: Path, capfd) -> None:
    """C-level writes to fds 1 and 2 and Python's sys.stdout/sys.stderr go to the log; the
    console stream reaches the terminal; an inner capture takes what is printed inside it."""
    log = tmp_path / "solver.log"
    with capture_native_output(log, header="outer") as outer:
        os.write(1, b"c stdout\n")
        os.write(2, b"c stderr\n")
        print("py stderr", file=sys.stderr)
        print("to the console", file=console())
        with capture_native_output(None) as inner:
            os.write(2, b"inner\n")
            print("also to the console", file=console())
    err = capfd.readouterr().err
    assert err == "to the console\nalso to the console\n"
    assert inner.text == "inner\n"
    assert outer.text == "c stdout\nc stderr\npy stderr\n"
    assert log.read_text() == "== outer ==\nc stdout\nc stderr\npy stderr\n"


@pytest.mark.slow
def test_pool_workers_hand_their_solver_output_to_the_capture(tmp_path: Path, capfd) -> None:
    """reproduce's process pool: what CVODES prints in a worker reaches the parent's
    solver.log, not the console."""
    from shipgrid.studies.runner import run_many

    collapse = sg.Scenario.from_toml(_collapsing_toml(tmp_path))
    calm = replace(collapse, profile=sg.LoadProfile(cpl=(sg.Constant(value_W=18e6),)))
    log = tmp_path / "solver.log"
    with capture_native_output(log):
        runs = run_many({"collapse": collapse, "calm": calm}, workers=2)
    assert not runs["collapse"].result.complete
    assert runs["calm"].result.complete
    shown = capfd.readouterr()
    assert "mxstep" not in shown.err + shown.out
    assert "mxstep steps taken" in log.read_text()


def _one_error_line(capsys, rc: int, *words: str) -> None:
    err = capsys.readouterr().err
    assert rc == 2
    assert "Traceback" not in err
    assert "internal error" not in err
    assert len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err, err


@pytest.mark.parametrize("command", [["run", "paper", "--quiet"], ["compare", "paper", "--quiet"],
                                     ["reproduce", "--quiet"], ["sweep", "ppl", "--quiet"],
                                     ["bench", "--quick"]])
def test_cli_out_that_is_a_file(command: list[str], tmp_path: Path, capsys) -> None:
    taken = tmp_path / "taken"
    taken.write_text("x")
    _one_error_line(capsys, main([*command, "--out", str(taken)]), "--out", str(taken),
                    "exists and is not a folder")


def test_cli_out_that_cannot_be_created(tmp_path: Path, capsys) -> None:
    (tmp_path / "file").write_text("x")
    out = tmp_path / "file" / "run"
    _one_error_line(capsys, main(["run", "paper", "--out", str(out), "--quiet"]), "--out",
                    str(out), "cannot create the folder", "Not a directory")


def test_cli_out_read_only(tmp_path: Path, capsys, monkeypatch) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        (ro / "probe").touch()
    except PermissionError:
        pass
    else:  # root ignores the mode: make the write fail as it does for everyone else
        (ro / "probe").unlink()

        def refuse(*args: object, **kwargs: object) -> None:
            raise PermissionError(13, "Permission denied")

        monkeypatch.setattr("shipgrid.commands.folders.tempfile.mkstemp", refuse)
    try:
        rc = main(["run", "paper", "--out", str(ro), "--quiet"])
    finally:
        ro.chmod(0o755)
    _one_error_line(capsys, rc, "--out", str(ro), "cannot write into the folder",
                    "Permission denied")


def test_cli_files_that_are_not_utf8(tmp_path: Path, capsys) -> None:
    latin1 = b'description = "caf\xe9 '
    scenario = tmp_path / "latin1.toml"
    scenario.write_bytes(_shown(tmp_path).encode().replace(b'description = "', latin1, 1))
    _one_error_line(capsys, main(["run", str(scenario), "--quiet", "--out", str(tmp_path / "o")]),
                    f"scenario file {scenario}: not UTF-8 text")

    from shipgrid.studies.sweep.spec import SWEEP_DIR

    sweep = tmp_path / "latin1-sweep.toml"
    sweep.write_bytes((SWEEP_DIR / "ppl.toml").read_bytes().replace(b'description = "', latin1,
                                                                   1))
    _one_error_line(capsys, main(["sweep", str(sweep), "--out", str(tmp_path / "s")]),
                    f"sweep file {sweep}: not UTF-8 text")

    table = tmp_path / "loads.csv"
    table.write_bytes(b"t,P_CPL,P_PPL\n0,18e6,0\n1,20e6,0\n# \xe9t\xe9\n")
    d = short(PAPER, 2.0)
    d["profile"] = {"csv": "loads.csv"}
    with_csv = tmp_path / "csv.toml"
    with_csv.write_text(tomli_w.dumps(d))
    _one_error_line(capsys, main(["run", str(with_csv), "--quiet", "--out", str(tmp_path / "c")]),
                    f"profile.csv file {table}: not UTF-8 text")


# ---- faults ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def trip_runs() -> dict[str, sg.Run]:
    sc = sg.load_scenario("paper-sg-trip")
    return {c: sg.run_scenario(sc.with_controller(c))
            for c in ("primary", "nmpc-central", "nmpc-local")}


@pytest.mark.slow
def test_sg_trip_completes_and_zeroes_the_unit(trip_runs) -> None:
    """SGa trips at 10 s: every controller completes; SGa's current is zero from then on
    (|I| < 1e-12 A: CVODES round-off on a branch whose derivative is held at zero)."""
    for run in trip_runs.values():
        r = run.result
        assert r.complete, r.message
        after = r.t >= 10.0
        assert np.all(np.abs(r.currents[after, 0]) < 1e-12)
        assert np.all(r.currents[~after, 0] > 1000.0)
        assert r.info["events"][0]["unit"] == "SGa"


@pytest.mark.slow
def test_sg_trip_nmpc_restores_where_inputs_allow(trip_runs) -> None:
    """After the trip CS-I either holds Vo within 0.1 % of V_ref or has its δV at the 150 V
    bound (the remaining units cannot do more), once the trip transient (0.5 s) is over."""
    r = trip_runs["nmpc-central"].result
    settled = r.t[:-1] >= 10.5
    ok = (np.abs(r.Vo[:-1] - 6000.0) < 6.0) | (r.u[:, 0] >= 150.0 - 1e-6)
    assert np.all(ok[settled])
    assert r.Vo[-1] > trip_runs["primary"].result.Vo[-1] + 50.0


def test_trip_inside_an_interval_is_applied_at_its_time() -> None:
    """A trip at 1.013 s (inside [1.0, 1.05)) acts then, not at a sample: the run differs from
    one with the trip at 1.05 s, and the current is zero from the next sample on."""
    base = replace(sg.paper_scenario(), simulation=sg.SimulationSettings(t_final=2.0))
    runs = {t: sg.run_scenario(replace(base, events=(Event(kind="trip", time=t, unit="SGb"),)))
            for t in (1.013, 1.05)}
    r1, r2 = runs[1.013].result, runs[1.05].result
    k = int(round(1.05 / 0.05))
    assert abs(r1.currents[k, 1]) < 1e-12
    assert r1.currents[k - 1, 1] > 0.0
    assert abs(r1.Vo[k] - r2.Vo[k]) > 1.0


def test_droop_change_reaches_the_analytic_steady_state() -> None:
    """Under droop, SGb's R changes 0.1 → 0.2 Ω at 1 s: 4 s later the state is the analytic
    equilibrium of the re-tuned grid at 18 MW (Vo within 0.05 V; the SC branches decay with
    τ ≈ 0.85–3.4 s, so 1 V would be ~e^{-1.2} of the initial shift)."""
    base = replace(sg.paper_scenario(), simulation=sg.SimulationSettings(t_final=15.0),
                   profile=sg.LoadProfile(cpl=(sg.Constant(value_W=18e6),)),
                   events=(Event(kind="droop", time=1.0, unit="SGb", R=0.2),))
    r = sg.run_scenario(base).result
    g = replace(sg.paper_grid(), units=tuple(replace(u, R=0.2) if u.name == "SGb" else u
                                             for u in sg.paper_grid().units))
    # hand-computed equilibrium of the re-tuned grid: G Vo² − A Vo + P = 0
    gs = np.array([1 / u.R for u in g.resistive])
    a, big_g = 6000.0 * gs.sum(), gs.sum()
    vo = (a + math.sqrt(a * a - 4 * big_g * 18e6)) / (2 * big_g)
    assert r.Vo[-1] == pytest.approx(vo, abs=0.05)


def test_shed_equals_a_lower_load() -> None:
    """Shedding 6 MW of CPL at 1 s gives the same run as a profile that steps down by 6 MW."""
    sim = sg.SimulationSettings(t_final=2.0)
    shed = replace(sg.paper_scenario(), simulation=sim,
                   events=(Event(kind="shed", time=1.0, channel="cpl", value=6e6),))
    explicit = replace(sg.paper_scenario(), simulation=sim, profile=sg.LoadProfile(
        cpl=(sg.Constant(value_W=18e6), sg.Step(time=1.0, value_W=-6e6))))
    a, b = sg.run_scenario(shed).result, sg.run_scenario(explicit).result
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)


@pytest.mark.slow
def test_follow_plant_false_keeps_the_old_model() -> None:
    """With follow_plant = false the NMPC keeps predicting with the tripped SGa: a deliberate
    mismatch that still completes, and differs from the run whose model follows."""
    sc = replace(sg.load_scenario("paper-sg-trip").with_controller("nmpc-central"),
                 simulation=sg.SimulationSettings(t_final=11.0))
    follow = sg.run_scenario(sc).result
    stale = sg.run_scenario(replace(sc, nmpc=replace(sc.nmpc, follow_plant=False))).result
    assert follow.complete
    assert stale.complete
    assert np.max(np.abs(follow.u - stale.u)) > 1.0


def test_bad_events_rejected() -> None:
    d = short(PAPER)
    for ev, msg in [({"kind": "trip", "time": 0.05, "unit": "SGz"}, "no unit named"),
                    ({"kind": "droop", "time": 0.05, "unit": "SGa"}, "needs a new R"),
                    ({"kind": "shed", "time": 0.05, "channel": "aux", "value": 1.0}, "channel"),
                    ({"kind": "melt", "time": 0.05}, "kind"),
                    ({"kind": "trip", "time": 0.05, "unit": "SGa", "R": 1.0}, "unknown key")]:
        d["events"] = [ev]
        with pytest.raises(sg.ConfigError, match=msg):
            sg.Scenario.from_dict(d)
    d["events"] = [{"kind": "trip", "time": 0.05, "unit": u} for u in ("SGa", "SGb", "Ba", "Bb")]
    with pytest.raises(sg.ConfigError, match="nothing would hold"):
        sg.Scenario.from_dict(d)


# ---- impossible loads -----------------------------------------------------------------------
def test_impossible_load_refused_before_the_run() -> None:
    sc = replace(sg.paper_scenario(), profile=sg.LoadProfile(
        cpl=(sg.Constant(value_W=18e6), sg.Step(time=5.0, value_W=400e6))))
    with pytest.raises(sg.VoltageCollapseError, match="at t = 5.000 s"):
        sg.run_scenario(sc)


def test_unrestorable_load_keeps_nmpc_feasible_and_reports() -> None:
    """45 MW cannot be restored (≈ 33 MW with δV ≤ 150 V): the NMPC solves every step thanks
    to the soft band, and the violation is reported."""
    sc = replace(sg.paper_scenario().with_controller("nmpc-central"),
                 simulation=sg.SimulationSettings(t_final=2.0),
                 profile=sg.LoadProfile(cpl=(sg.Constant(value_W=30e6),
                                             sg.Step(time=0.5, value_W=15e6))))
    run = sg.run_scenario(sc)
    m = run.metrics
    assert run.result.complete
    assert m["solver_failures"] == 0
    # the bus never comes back within 0.1 % of V_ref, and stays outside ±1 % for a while
    # (0.67 s of the 1.5 s after the step, continuous)
    assert m["events_not_recovered"] == 1
    assert m["time_outside_1pct_s"] > 0.5


def test_dynamic_collapse_ends_the_run_cleanly() -> None:
    """75 MW is below the static limit (360 MW at δV = 150 V) but beyond what the bus can
    stabilise (60 MW it holds under CS-I): the run ends early, says collapse, and keeps every
    sample before it."""
    sc = replace(sg.paper_scenario().with_controller("nmpc-central"),
                 simulation=sg.SimulationSettings(t_final=2.0),
                 profile=sg.LoadProfile(cpl=(sg.Constant(value_W=30e6),
                                             sg.Step(time=0.5, value_W=45e6))))
    run = sg.run_scenario(sc)
    r = run.result
    assert run.status is sg.RunStatus.COLLAPSED
    assert not r.complete
    assert "collapse" in r.message
    assert r.n_steps >= 10
    assert np.all(np.isfinite(r.x))


def _rated_scenario(profile: sg.LoadProfile, t_final: float, sc: dict | None = None,
                    events: tuple = ()) -> sg.Scenario:
    """Generator 10 MW, battery 5 MW and a supercapacitor C = 10 F (R·C = 0.5 s) under droop:
    the hand-made grid of the rating checks (C_eq = 0.01 F, V_ref = 6 kV)."""
    K = sg.UnitKind
    grid = sg.Grid(units=(
        sg.Unit(name="G", kind=K.GENERATOR, R=0.1, L=0.001, P_max=10e6),
        sg.Unit(name="B", kind=K.BATTERY, R=0.2, L=0.0008, P_max=5e6),
        sg.Unit(name="S", kind=K.SUPERCAPACITOR, R=0.05, L=0.0004, C=10.0, **(sc or {}))))
    return replace(sg.paper_scenario().with_controller("primary"), grid=grid, profile=profile,
                   simulation=sg.SimulationSettings(t_final=t_final), events=events)


def _step(base: float, step: float, at: float = 1.0, until: float | None = None
          ) -> sg.LoadProfile:
    extra = (sg.Step(time=at, value_W=step) if until is None
             else sg.Pulse(start=at, duration=until - at, value_W=step))
    return sg.LoadProfile(cpl=(sg.Constant(value_W=base), extra))


BRIDGE_MJ = 0.5 * (0.01 + 10.0) * (6000.0**2 - 3000.0**2) / 1e6
"""What C_eq and the supercapacitor release from V_ref to the collapse threshold V_ref/2:
½ (C_eq + C) (V_ref² − (V_ref/2)²) = 135.135 MJ."""


def test_load_above_every_rating_refused() -> None:
    """Every unit rated, 10 + 5 + 10 = 25 MW: 26 MW at 2 s is refused, 24.9 MW (0.1 s, so
    9.9 MW × 0.1 s = 0.99 MJ above the 15 MW sustained limit) passes."""
    with pytest.raises(sg.VoltageCollapseError,
                       match=r"26\.000 MW at t = 2\.000 s, beyond what the units' ratings let "
                             r"them deliver \(P_max, and I_max at V_ref \+ δV_max = \S+ V\), "
                             r"25\.000 MW"):
        check_feasible(_rated_scenario(_step(12e6, 14e6, at=2.0), 4.0, {"P_max": 10e6}))
    check_feasible(_rated_scenario(_step(12e6, 12.9e6, at=2.0, until=2.1), 4.0,
                                   {"P_max": 10e6}))


def test_sustained_load_above_the_resistive_ratings_refused() -> None:
    """20 MW from 1 s against the 15 MW of the generator and the battery (the
    supercapacitor unrated): 5 MW × 29 s = 145 MJ above it is refused, beyond the
    135.135 MJ the capacitors can bridge; 5 MW × 26 s = 130 MJ passes."""
    assert bridging_energy(_rated_scenario(_step(12e6, 8e6), 30.0)) / 1e6 == \
        pytest.approx(BRIDGE_MJ, rel=1e-12)
    with pytest.raises(sg.VoltageCollapseError) as err:
        check_feasible(_rated_scenario(_step(12e6, 8e6), 30.0))
    msg = str(err.value)
    assert "stays above 15.000 MW, what the generators' and batteries' ratings let them " \
        "deliver" in msg
    assert "from t = 1.000 s to 30.000 s (peak 20.000 MW at t = 1.000 s)" in msg
    assert "145.000 MJ above it, beyond the 135.135 MJ" in msg
    check_feasible(_rated_scenario(_step(12e6, 8e6), 27.0))


def test_sustained_limit_counts_the_supercapacitor_energy_and_trips() -> None:
    """With E_max = 5 MJ, soc0 0.8, soc_min 0.2 the supercapacitor gives at most 3 MJ, so the
    capacitors bridge 3 + ½ C_eq (V_ref² − V_ref²/4) = 3.135 MJ: 5 MW above the limit for
    0.7 s (3.5 MJ) is refused, for 0.6 s (3 MJ) passes. A generator trip at 1 s leaves the
    battery's 5 MW: 12 MW after it, 7 MW × 3 s = 21 MJ above, is refused."""
    soc = {"E_max": 5e6, "soc0": 0.8, "soc_min": 0.2}
    sc = _rated_scenario(_step(12e6, 8e6, until=1.7), 2.0, soc)
    assert bridging_energy(sc) == pytest.approx(3.135e6, rel=1e-12)
    with pytest.raises(sg.VoltageCollapseError, match=r"3\.500 MJ above it, beyond the "
                                                      r"3\.135 MJ"):
        check_feasible(sc)
    check_feasible(_rated_scenario(_step(12e6, 8e6, until=1.6), 2.0, soc))
    trip = (Event(kind="trip", time=1.0, unit="G"),)
    with pytest.raises(sg.VoltageCollapseError, match=r"stays above 5\.000 MW.* from "
                                                      r"t = 1\.000 s to 4\.000 s"):
        check_feasible(_rated_scenario(_step(12e6, 0.0), 4.0, soc, trip))


def test_capacitors_carry_an_excess_long_after_their_time_constant() -> None:
    """Why the sustained limit is an energy, not a hold time of a few R·C: 1 MW above the
    generator's and battery's 15 MW for 9 s (18 R·C) completes. At 10 s the supercapacitor
    still carries the whole excess (its current would have decayed by e⁻¹⁸ with the bus
    held), having delivered ≈ 9 MJ, while Vo follows its virtual capacitor down."""
    r = sg.run_scenario(_rated_scenario(_step(12e6, 4e6), 10.0)).result
    assert r.complete
    assert r.powers[-1, 2] == pytest.approx(1e6, rel=0.01)
    assert 9e6 < r.energy[20:, 2].sum() < 10e6
    assert 5000.0 < r.Vo[-1] < r.Vo[20] - 100.0


# ---- noise and mismatch ---------------------------------------------------------------------
@pytest.mark.slow
def test_noise_is_seeded_and_degradation_reported() -> None:
    base = replace(sg.paper_scenario().with_controller("nmpc-central"),
                   simulation=sg.SimulationSettings(t_final=2.0))
    unc = sg.UncertaintySettings(noise_V=5.0, noise_A=5.0, seed=7)
    a = sg.run_scenario(replace(base, uncertainty=unc))
    b = sg.run_scenario(replace(base, uncertainty=unc))
    c = sg.run_scenario(replace(base, uncertainty=replace(unc, seed=8)))
    nominal = sg.run_scenario(base)
    np.testing.assert_array_equal(a.result.u, b.result.u)
    assert np.max(np.abs(a.result.u - c.result.u)) > 0.1
    deg = a.metrics["degradation"]["voltage_mape_pct"]
    assert deg["nominal"] == nominal.metrics["voltage_mape_pct"]
    assert deg["with_uncertainty"] == a.metrics["voltage_mape_pct"]
    assert deg["change"] > 0


@pytest.mark.slow
def test_model_mismatch_degrades_but_runs() -> None:
    base = replace(sg.paper_scenario().with_controller("nmpc-central"),
                   simulation=sg.SimulationSettings(t_final=6.0))
    run = sg.run_scenario(replace(base, uncertainty=sg.UncertaintySettings(
        model_error_pct=30.0)))
    assert run.result.complete
    deg = run.metrics["degradation"]["voltage_mape_pct"]
    assert deg["with_uncertainty"] >= deg["nominal"]


# ---- nothing lost ---------------------------------------------------------------------------
def _long_scenario(tmp_path: Path) -> Path:
    d = sg.paper_scenario().to_dict()
    d["simulation"]["t_final"] = 200.0
    d["controller"] = "nmpc-local"
    d["nmpc"]["solver"] = "ipopt"
    p = tmp_path / "long.toml"
    p.write_text(tomli_w.dumps(d))
    return p


def _start(tmp_path: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "shipgrid.cli", "run",
                             str(_long_scenario(tmp_path)), "--out", str(out), "--quiet",
                             *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "no checkpoint written"
        time.sleep(0.2)


def _check_valid(out: Path) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    with (out / "timeseries.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) >= 2
    assert float(rows[-1]["t"]) == pytest.approx(0.05 * (len(rows) - 1))
    assert all(math.isfinite(float(r["Vo"])) for r in rows)
    return summary


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_interrupted_run_leaves_valid_files(tmp_path: Path, sig: int) -> None:
    out = tmp_path / "run"
    proc = _start(tmp_path, out)
    _wait_for(out / "summary.json", proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    summary = _check_valid(out)
    assert summary["complete"] is False
    assert "interrupted" in summary["message"], err


@pytest.mark.slow
def test_a_second_interrupt_does_not_lose_the_report(tmp_path: Path) -> None:
    """Ctrl-C twice, 0.1 s apart: the second while the results are written (the dense output
    at 0.1 ms makes the writing last ≈ 0.3 s, measured; a step of the run takes ≈ 15 ms). It
    is told to wait, and the run still writes every file, its report too. (Two signals that
    both arrive inside one call into C reach Python as one: the state machine itself is
    checked without timing in the next test.)"""
    out = tmp_path / "run"
    proc = _start(tmp_path, out, "--dense-dt", "1e-4")
    _wait_for(out / "summary.json", proc)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "writing what the run computed" in err
    summary = _check_valid(out)
    assert summary["complete"] is False
    assert "interrupted" in summary["message"]
    assert (out / "report.html").stat().st_size > 10_000


def test_the_interrupt_handler_stops_waits_and_abandons(capsys) -> None:
    """``shipgrid run``'s handler: the first signal stops the run (KeyboardInterrupt, the
    stop flag set); one while it stops is told to wait; once the results are being written,
    the first is told to wait and that a second abandons them, and the second does."""
    from shipgrid.commands.run import RunSignals
    from shipgrid.simulate import _STOP, stop_requested

    handler = RunSignals()
    try:
        with pytest.raises(KeyboardInterrupt):
            handler(signal.SIGINT, None)
        assert stop_requested()
        handler(signal.SIGINT, None)  # while it stops
        assert "a moment" in capsys.readouterr().err
        handler.writing = True
        handler(signal.SIGINT, None)
        assert "interrupt again to abandon it" in capsys.readouterr().err
        with pytest.raises(KeyboardInterrupt):
            handler(signal.SIGINT, None)
    finally:
        _STOP.clear()


@pytest.mark.slow
def test_killed_run_leaves_valid_checkpoint(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _start(tmp_path, out)
    _wait_for(out / "summary.json", proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    summary = _check_valid(out)
    assert summary["complete"] is False
    assert summary["message"].startswith("running")


def test_scenario_show_round_trips(capsys) -> None:
    assert main(["scenario", "show", "paper-sg-trip"]) == 0
    text = capsys.readouterr().out
    assert sg.Scenario.from_dict(tomllib.loads(text)) == sg.load_scenario("paper-sg-trip")


# ---- an interrupted reproduce resumes -------------------------------------------------------
def _short(controller: str, t_final: float = 0.5) -> sg.Scenario:
    sc = sg.paper_scenario().with_controller(controller)
    return replace(sc, simulation=replace(sc.simulation, t_final=t_final))


def test_run_many_keeps_each_finished_run_and_resumes(tmp_path: Path, monkeypatch) -> None:
    """A job whose run is in the store is not run again (counted by hand: the calls of
    run_scenario), a changed job is, and the kept run is the one computed."""
    import shipgrid.studies.runner as rep

    calls: list[str] = []
    real = rep.run_scenario

    def counting(sc, **kw):
        calls.append(sc.controller.value)
        return real(sc, **kw)

    monkeypatch.setattr(rep, "run_scenario", counting)
    jobs = {"a": _short("primary"), "b": _short("pi-central")}
    first = rep.run_many(jobs, workers=1, store=tmp_path)
    assert calls == ["primary", "pi-central"]
    assert len(list(tmp_path.glob("*.pickle"))) == 2
    again = rep.run_many(jobs, workers=1, store=tmp_path)
    assert calls == ["primary", "pi-central"]  # nothing recomputed
    np.testing.assert_array_equal(again["b"].result.x, first["b"].result.x)
    # (as JSON text: the metrics hold NaN, which is not equal to itself)
    assert json.dumps(again["b"].metrics, sort_keys=True, default=str) == json.dumps(
        first["b"].metrics, sort_keys=True, default=str)
    changed = {**jobs, "b": _short("pi-central", t_final=1.0)}
    rep.run_many(changed, workers=1, store=tmp_path)
    assert calls == ["primary", "pi-central", "pi-central"]


def test_an_interrupted_job_is_not_kept_and_stops_the_batch(tmp_path: Path,
                                                             monkeypatch) -> None:
    """A run cut short by a signal is not a result: run_many raises KeyboardInterrupt, keeps
    the jobs finished before it and not the interrupted one, and reproduce's folder keeps
    its INCOMPLETE marker."""
    import shipgrid.studies.runner as rep

    real = rep.run_scenario
    cut = {"pi-central"}

    def interrupted(sc, **kw):
        run = real(replace(sc, simulation=replace(sc.simulation, t_final=0.5)), **kw)
        if sc.controller.value in cut:
            return replace(run, result=replace(run.result, complete=False,
                                               message="interrupted at t = 0.100 s"))
        return run

    monkeypatch.setattr(rep, "run_scenario", interrupted)
    jobs = {"a": _short("primary"), "b": _short("pi-central"), "c": _short("primary", 1.0)}
    with pytest.raises(KeyboardInterrupt):
        rep.run_many(jobs, workers=1, store=tmp_path)
    kept = sorted(p.name.split("-")[0] for p in tmp_path.glob("*.pickle"))
    assert kept == ["a"]
    cut.update(k.value for k in sg.ControllerKind)  # reproduce: its first job is cut short
    import shipgrid.studies.reproduce as reproduce_mod

    with pytest.raises(KeyboardInterrupt):
        reproduce_mod.reproduce(tmp_path / "out", workers=1)
    assert (tmp_path / "out" / reproduce_mod.INCOMPLETE_MARKER).exists()


@pytest.mark.slow  # spawns a pool of two workers
def test_an_interrupt_lets_only_the_running_jobs_finish_each_handed_over_at_once():
    """Six jobs on two workers, interrupted when the first (0.2 s; the others 1 s) is handed
    over, with j1 and j2 then running: the caller is told at once, only those two finish
    (the pool is never handed more jobs than it has workers: a job in its own queue could
    not be cancelled), and each is handed over as it finishes."""
    from shipgrid.studies.runner import LocalPool, run_jobs

    events: list[str] = []

    def finished(name: str, result: object) -> None:
        events.append(name)
        if len(events) == 1:
            raise KeyboardInterrupt  # Ctrl-C, as the first result comes in

    jobs = {f"j{i}": (time.sleep, (0.2 if i == 0 else 1.0,)) for i in range(6)}
    with pytest.raises(KeyboardInterrupt):
        run_jobs(jobs, LocalPool(2), finished, interrupted=lambda: events.append("told"))
    assert events[:2] == ["j0", "told"]
    assert sorted(events[2:]) == ["j1", "j2"]  # j3–j5 never started


def test_the_python_api_names_a_wrong_argument():
    """A notebook's slips get one ConfigError saying what was expected, not an
    AttributeError from inside: a Run where its result is meant, events that are not times,
    a signal named by a number, a plot asked for a string instead of a list, a bad
    ``sources``."""
    sc = replace(sg.paper_scenario(), simulation=replace(sg.paper_scenario().simulation,
                                                         t_final=0.2))
    run = sg.run_scenario(sc)
    cases = [
        (lambda: sg.plot_run(run), "plot_run takes a SimulationResult, got Run (a Run: pass"),
        (lambda: sg.compute_metrics(run, []), "compute_metrics takes a SimulationResult"),
        (lambda: sg.compute_metrics(run.result, None), "events must be a sequence of times"),
        (lambda: run.result.signal(3), "a signal is named by a string"),
        (lambda: run.result.plot("Vo"), "write ['Vo']"),
        (lambda: sg.metric("voltage_mape_pct", sources="x"), "sources must be a collection"),
        (lambda: sg.NMPC(sg.GridModel(sg.paper_grid()), sg.NMPCSettings(), 0.05, "bogus"),
         "NMPC: mode must be one of ['central', 'local']"),
    ]
    for call, words in cases:
        with pytest.raises(sg.ConfigError) as err:
            call()
        assert words in str(err.value), (words, str(err.value))
    # a mode given as its string is the mode
    assert sg.NMPC(sg.GridModel(sg.paper_grid()), sg.NMPCSettings(), 0.05,
                   "central").name == "nmpc-central"


@pytest.mark.slow
def test_a_first_runs_compilations_are_announced_on_the_console(tmp_path: Path) -> None:
    """With nothing cached, `shipgrid run` says on stderr what it compiles and how long it
    took, while its run's capture sends the solvers' own output to solver.log (where the
    announcements went before, unseen)."""
    env = {**os.environ, "SHIPGRID_CACHE": str(tmp_path / "cache")}
    proc = subprocess.run([sys.executable, "-m", "shipgrid.cli", "run", "paper", "--controller",
                           "primary", "--set", "simulation.t_final=0.5", "--out",
                           str(tmp_path / "run")], capture_output=True, text=True, timeout=300,
                          env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    assert any(line.startswith("shipgrid: compiling the plant for this grid") for line in lines)
    assert any(re.match(r"shipgrid: compiled the plant for this grid .* in [0-9.]+ s$", line)
               for line in lines)
    log = tmp_path / "run" / "solver.log"
    assert not log.exists() or "compiling" not in log.read_text()


def test_a_closed_stdout_ends_the_command_silently() -> None:
    """`shipgrid … | head -1`: the reader closed the pipe. The command stops without an
    "internal error" or a traceback and exits 141, as a shell reports SIGPIPE."""
    read, write = os.pipe()
    os.close(read)  # every write to stdout now fails with EPIPE
    try:
        proc = subprocess.run([sys.executable, "-m", "shipgrid.cli", "scenario", "show", "paper"],
                              stdout=write, stderr=subprocess.PIPE, text=True, timeout=120,
                              check=False)
    finally:
        os.close(write)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""


def test_an_event_after_the_end_of_a_short_look_is_warned_of_not_refused(capsys) -> None:
    """`--set simulation.t_final=5` on a scenario with a trip at 10 s: the run goes ahead
    without the trip, and its warning says the event does not happen."""
    data = sg.load_scenario("paper-sg-trip").to_dict()
    data["simulation"]["t_final"] = 5.0  # as --set does: through the scenario's own checks
    run = sg.run_scenario(sg.Scenario.from_dict(data))
    assert run.result.complete
    assert not run.metrics["faults"]
    assert any("events[0] (trip at 10 s) comes after simulation.t_final = 5 s" in w
               for w in run.warnings)


@pytest.mark.parametrize(("old", "new", "said"), [
    ('R = "0.1 Ω"', 'R = "-5 mΩ"', 'R of unit SGb must be a number > 0 Ω, got -0.005 '
                                   '(written "-5 mΩ")'),
    ('dv_max = "150 V"', 'dv_max = "-150 V"', 'got -150.0 (written "-150 V")'),
])
def test_a_refused_quantity_is_echoed_as_the_file_wrote_it(old, new, said, tmp_path, capsys):
    text = sg.load_scenario("paper").to_toml("eng")
    assert old in text
    path = tmp_path / "eng.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert said in capsys.readouterr().err
