"""Sweeps: description and validation, local and Dask execution giving the same
results, resume, failing cells, interruption, results.csv, figures and the CLI.

The sweeps here are tiny (1 s runs, a few cells) so that the file runs in seconds; the
built-in sweeps are only loaded and validated, not run.
"""

from __future__ import annotations

import copy
import csv
import json
import shutil
from pathlib import Path
from typing import Any

import pytest
import tomli_w

from shipgrid.cli import main
from shipgrid.errors import ConfigError
from shipgrid.metrics import saving_pct
from shipgrid.scenario import Scenario, load_scenario
from shipgrid.studies.sweep import (
    CellStatus,
    Sweep,
    SweepInterrupted,
    apply_assignments,
    get_field,
    load_sweep,
    parse_field,
    run_sweep,
    set_field,
    with_assignments,
)
from shipgrid.studies.sweep.spec import SAVING_COLUMN

REQUIRED_METRICS = (
    "voltage_mape_pct", "Vo_min", "Vo_max", "time_outside_1pct_s", "time_outside_4pct_s",
    "recovery_time_mean_s", "power_settling_time_mean_s", "sc_return_time_mean_s",
    "sharing_ratio.SGa/SGb", "sharing_ratio.Ba/Bb", "power_balance_max_W", "operating_cost",
    "solve_time_ms.median", "solve_time_ms.p95", "solve_time_ms.max", "iterations.mean",
    "solver_failures",
)
"""Columns every results.csv must have (docs/model.md §10)."""

WALL_TIME_PREFIX = "solve_time_ms."
"""The only columns allowed to differ between two runs of the same cell (wall times)."""


def tiny_base() -> dict[str, Any]:
    """A 2 s scenario: constant 20 MW CPL, one 8 MW pulse at 1 s (after a 1 s steady window,
    so that the sharing ratios are defined), the paper grid."""
    return {
        "name": "tiny",
        "controller": "primary",
        "simulation": {"t_final": 2.0, "t_s": 0.05},
        "grid": load_scenario("paper").to_dict()["grid"],
        "profile": {"cpl": [{"kind": "constant", "value": 20e6}],
                    "ppl": [{"kind": "pulse", "start": 1.0, "duration": 0.25, "value": 8e6}]},
    }


def full_base() -> dict[str, Any]:
    """:func:`tiny_base` in the complete TOML form (every default written out), as a sweep
    holds its base."""
    return Scenario.from_dict(tiny_base()).to_dict()


def tiny_sweep_dict() -> dict[str, Any]:
    """2 controllers × 2 magnitudes × 2 durations = 8 cells, with heatmaps."""
    return {
        "name": "tiny",
        "description": "test sweep",
        "base": tiny_base(),
        "mode": "grid",
        "vary": [
            {"field": "controller", "values": ["primary", "nmpc-central"]},
            {"field": "profile.ppl[0].value", "values": [2e6, 8e6], "label": "PPL (MW)",
             "factor": 1e-6},
            {"field": "profile.ppl[0].duration", "values": [0.1, 0.25]},
        ],
        "plots": {"heatmap": {"x": "profile.ppl[0].duration", "y": "profile.ppl[0].value",
                              "panels": "controller"}},
    }


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def deterministic(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """Rows without the solver wall-time columns."""
    return [{k: v for k, v in r.items() if not k.startswith(WALL_TIME_PREFIX)} for r in rows]


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Sweep, Path, Any]:
    """The tiny sweep run once on the local pool (2 workers)."""
    out = tmp_path_factory.mktemp("sweep") / "local"
    sweep = Sweep.from_dict(tiny_sweep_dict())
    report = run_sweep(sweep, out, workers=2)
    return sweep, out, report


# ---- field paths ---------------------------------------------------------------------------
def test_field_paths_address_the_scenario_dict() -> None:
    base = full_base()
    assert parse_field("profile.ppl[0].value") == ("profile", "ppl", 0, "value")
    assert get_field(base, "grid.units[1].R") == pytest.approx(0.1)
    changed = set_field(base, "profile.ppl[0].duration", 2.0)
    assert get_field(changed, "profile.ppl[0].duration") == 2.0
    assert get_field(base, "profile.ppl[0].duration") == 0.25  # base untouched
    both = apply_assignments(base, [("controller", "nmpc-local"), ("simulation.t_final", 2.0)])
    assert both["controller"] == "nmpc-local"
    assert both["simulation"]["t_final"] == 2.0


def test_a_key_the_scenario_leaves_out_when_unset_can_be_set() -> None:
    """``to_dict`` writes no unset ``detection_delay`` and no infinite rating, yet their tables
    take them: a path to one is set (and the scenario reads it), a misspelt one is not."""
    base = load_scenario("paper-sg-trip").to_dict()
    assert "detection_delay" not in base["simulation"]
    assert "ramp_max" not in base["grid"]["units"][0]
    new = with_assignments(load_scenario("paper-sg-trip"), [
        ("simulation.detection_delay", 0.0), ("grid.units[0].ramp_max", 5e7),
        ("events[0].detection_delay", 0.1)], "--set")
    assert new.simulation.detection_delay == 0.0
    assert new.grid.units[0].ramp_max == 5e7
    assert new.events[0].detection_delay == 0.1
    with pytest.raises(ConfigError, match=r"did you mean 'simulation.detection_delay'"):
        set_field(base, "simulation.detection_dela", 0.0)
    with pytest.raises(ConfigError, match=r"did you mean 'grid.units\[0\].ramp_max'"):
        set_field(base, "grid.units[0].ramp_maxx", 1.0)
    with pytest.raises(ConfigError, match="unknown field 'events\\[0\\].R'"):
        set_field(base, "events[0].R", 1.0)  # a trip takes no R (a droop event does)


@pytest.mark.parametrize(("path", "words"), [
    ("profile.ppl[0].valeu", ["'valeu'", "did you mean 'profile.ppl[0].value'"]),
    ("nmpc.q", ["'q'", "did you mean 'nmpc.Q'"]),
    ("nmpc.N_p", ["'N_p'", "did you mean 'nmpc.horizon'"]),  # the symbol of the reports
    ("profile.ppl[3].value", ["has 1 entry", "[3]"]),
    ("profile.ppl.value", ["is a list", "profile.ppl[0].value"]),
    ("controller[0]", ["not a list"]),
    ("profile..ppl", ["segment ''"]),
])
def test_unknown_field_paths_are_named(path: str, words: list[str]) -> None:
    with pytest.raises(ConfigError) as err:
        set_field(full_base(), path, 1.0)
    for w in words:
        assert w in str(err.value), str(err.value)
    assert path in str(err.value)


# ---- validation of the description ---------------------------------------------------------
def _broken(edit: str) -> dict[str, Any]:
    d = tiny_sweep_dict()
    if edit == "unknown key":
        d["vari"] = d.pop("vary")
    elif edit == "values not a list":
        d["vary"][0]["values"] = "primary"
    elif edit == "bad mode":
        d["mode"] = "cartesian"
    elif edit == "unknown field":
        d["vary"][1]["field"] = "profile.ppl[0].valeu"
    elif edit == "unknown vary key":
        d["vary"][0]["value"] = d["vary"][0].pop("values")
    elif edit == "list lengths":
        d["mode"] = "list"
        d["vary"][0]["values"] = ["primary", "nmpc-central", "nmpc-local"]
        d.pop("plots")
    elif edit == "list duplicate row":
        d["mode"] = "list"
        d["vary"] = [{"field": "nmpc.Q", "values": [1.0, 2.0, 1.0]},
                     {"field": "nmpc.horizon", "values": [5, 5, 5]}]
        d.pop("plots")
    elif edit == "reference field":
        d["reference"] = {"nmpc.QQ": 1.0}
    elif edit == "bad cell value":
        d["vary"][0]["values"] = ["primary", "pid"]
    elif edit == "negative duration":
        d["vary"][2]["values"] = [0.1, -1.0]
    elif edit == "duplicate value":
        d["vary"][2]["values"] = [0.1, 0.1]
    elif edit == "heatmap field":
        d["plots"]["heatmap"]["x"] = "nmpc.Q"
    elif edit == "heatmap metric":
        d["plots"]["heatmap"]["metrics"] = ["voltage_mape"]
    elif edit == "missing base":
        d.pop("base")
    return d


@pytest.mark.parametrize(("edit", "words"), [
    ("unknown key", ["'vari'", "did you mean 'vary'"]),
    ("values not a list", ["vary[0].values", "list", "'primary'"]),
    ("bad mode", ["mode", "'cartesian'", "grid", "list"]),
    ("unknown field", ["profile.ppl[0].valeu", "did you mean"]),
    ("unknown vary key", ["vary[0]", "'value'", "did you mean 'values'"]),
    ("list lengths", ["same number of values", "'controller': 3"]),
    ("list duplicate row", ["row 2", "repeats"]),
    ("reference field", ["reference", "nmpc.QQ", "did you mean 'nmpc.Q'"]),
    ("bad cell value", ["controller", "'pid'", "nmpc-central"]),
    ("negative duration", ["duration", "-1.0", "> 0"]),
    ("duplicate value", ["duplicate", "0.1"]),
    ("heatmap field", ["plots.heatmap.x", "nmpc.Q"]),
    ("heatmap metric", ["'voltage_mape'", "did you mean 'voltage_mape_pct'"]),
    ("missing base", ["base"]),
])
def test_bad_sweep_descriptions_raise_config_error(edit: str, words: list[str]) -> None:
    with pytest.raises(ConfigError) as err:
        Sweep.from_dict(_broken(edit)).validate_cells()
    for w in words:
        assert w in str(err.value), str(err.value)


def test_sweep_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\nbase = 'paper'\n[[vary]]\nfield = 'nmpc.Q'\nvalues = [1, 2\n")
    with pytest.raises(ConfigError, match="bad.toml: malformed TOML"):
        load_sweep(bad)
    with pytest.raises(ConfigError, match="neither a built-in"):
        load_sweep("no-such-sweep")


def test_builtin_sweeps_are_valid() -> None:
    ppl = load_sweep("ppl")
    cells = ppl.validate_cells()
    sizes = {v.field: len(v.values) for v in ppl.vary}
    assert set(ppl.vary[0].values) == {"primary", "nmpc-central", "nmpc-local"}
    assert sizes["profile.ppl[0].value"] >= 6
    assert sizes["profile.ppl[0].duration"] >= 6
    assert len(cells) >= 108
    mags = ppl.vary[1].values
    durs = ppl.vary[2].values
    assert min(mags) <= 2e6
    assert max(mags) >= 12e6
    assert min(durs) <= 0.05
    assert max(durs) >= 2.0
    # the longest pulse leaves time to recover inside the run
    start = get_field(ppl.base.to_dict(), "profile.ppl[0].start")
    assert ppl.base.simulation.t_final >= start + max(durs) + 1.0
    pareto = load_sweep("pareto")
    cells = pareto.validate_cells()
    assert pareto.base.controller.value == "nmpc-local"
    assert dict(pareto.reference) == {"controller": "nmpc-central"}
    assert len(pareto.vary[0].values) >= 6
    assert cells[-1].role.value == "reference"


def test_cell_keys_are_stable_and_distinct() -> None:
    a = Sweep.from_dict(tiny_sweep_dict()).cells()
    b = Sweep.from_dict(copy.deepcopy(tiny_sweep_dict())).cells()
    assert [c.key for c in a] == [c.key for c in b]
    assert len({c.key for c in a}) == len(a) == 8


# ---- running -------------------------------------------------------------------------------
@pytest.mark.slow
def test_local_run_writes_one_row_per_cell(local_run: tuple[Sweep, Path, Any]) -> None:
    sweep, out, report = local_run
    assert report.all_ok
    assert report.computed == 8
    assert report.skipped == 0
    rows = read_rows(out / "results.csv")
    assert len(rows) == 8
    header = list(rows[0])
    assert header[:3] == list(sweep.fields)
    for m in REQUIRED_METRICS:
        assert m in header, m
    assert "events" not in header  # per-event lists stay in the cell JSON
    assert all(r["status"] == "ok" for r in rows)
    cell = json.loads(next((out / "cells").glob("*.json")).read_text())
    assert cell["status"] == "ok"
    assert cell["metrics"]["events"]
    definition = json.loads((out / "sweep.json").read_text())
    assert definition["fingerprint"] == sweep.fingerprint()
    assert definition["cells"] == 8
    for metric in ("voltage_mape_pct", "Vo_min", "recovery_time_mean_s", "operating_cost"):
        assert (out / "figures" / f"heatmap_{metric}.png").stat().st_size > 0


@pytest.mark.slow
def test_physics_of_the_tiny_sweep(local_run: tuple[Sweep, Path, Any]) -> None:
    _, out, _ = local_run
    rows = read_rows(out / "results.csv")

    def mape(ctrl: str, mag: float, dur: float) -> float:
        r = next(r for r in rows if r["controller"] == ctrl
                 and float(r["profile.ppl[0].value"]) == mag
                 and float(r["profile.ppl[0].duration"]) == dur)
        return float(r["voltage_mape_pct"])

    # droop: a bigger or longer pulse lowers the voltage more; the NMPC restores it
    assert mape("primary", 8e6, 0.25) > mape("primary", 2e6, 0.25)
    assert mape("primary", 8e6, 0.25) > mape("primary", 8e6, 0.1)
    assert mape("nmpc-central", 8e6, 0.25) < 0.5 * mape("primary", 8e6, 0.25)


@pytest.mark.slow
def test_dask_cluster_gives_the_same_results(local_run: tuple[Sweep, Path, Any],
                                             tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    sweep, out, _ = local_run
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0", host="127.0.0.1") as cluster:
        report = run_sweep(sweep, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert report.all_ok
    assert report.computed == 8
    assert "Dask" in report.executor
    assert deterministic(read_rows(tmp_path / "dask" / "results.csv")) == \
        deterministic(read_rows(out / "results.csv"))


@pytest.mark.slow
def test_resume_computes_only_the_missing_cells(local_run: tuple[Sweep, Path, Any],
                                                tmp_path: Path) -> None:
    sweep, out, _ = local_run
    folder = tmp_path / "resumed"
    shutil.copytree(out, folder)
    files = sorted((folder / "cells").glob("*.json"))
    gone = files[3]
    gone.unlink()
    before = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in files if f != gone}
    seen: list[str] = []
    report = run_sweep(sweep, folder, workers=1, on_cell=lambda rec: seen.append(rec["key"]))
    assert report.computed == 1
    assert report.skipped == 7
    assert report.all_ok
    assert seen == [gone.stem]
    assert gone.exists()
    after = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in files if f != gone}
    assert after == before
    assert deterministic(read_rows(folder / "results.csv")) == \
        deterministic(read_rows(out / "results.csv"))
    # nothing left to do: nothing is computed
    assert run_sweep(sweep, folder, workers=1, figures=False).computed == 0


@pytest.mark.slow
def test_folder_of_another_sweep_is_refused(local_run: tuple[Sweep, Path, Any],
                                            tmp_path: Path) -> None:
    _, out, _ = local_run
    folder = tmp_path / "other"
    shutil.copytree(out, folder)
    d = tiny_sweep_dict()
    d["vary"][2]["values"] = [0.1, 0.5]
    with pytest.raises(ConfigError, match="different sweep.*varied fields or values"):
        run_sweep(Sweep.from_dict(d), folder, workers=1)


@pytest.mark.slow
def test_failing_cell_is_recorded_and_the_others_complete(tmp_path: Path) -> None:
    d = tiny_sweep_dict()
    d.pop("plots")
    # 400 MW is beyond the collapse limit (V_ref²/(4 R_th) ≈ 330 MW): no equilibrium exists
    d["vary"] = [{"field": "profile.cpl[0].value", "values": [20e6, 400e6, 10e6]}]
    sweep = Sweep.from_dict(d)
    out = tmp_path / "fail"
    report = run_sweep(sweep, out, workers=2)
    assert report.computed == 3
    assert len(report.failed) == 1
    assert not report.all_ok
    rows = {float(r["profile.cpl[0].value"]): r for r in read_rows(out / "results.csv")}
    assert rows[400e6]["status"] == "error"
    assert "VoltageCollapseError" in rows[400e6]["error"]
    assert rows[400e6]["voltage_mape_pct"] == ""
    assert rows[20e6]["status"] == rows[10e6]["status"] == "ok"
    record = json.loads((out / "cells" / f"{report.failed[0]}.json").read_text())
    assert record["status"] == CellStatus.ERROR.value
    assert "collapse" in record["error"].lower()
    # failed cells are kept on resume, and computed again on request
    assert run_sweep(sweep, out, workers=1).computed == 0
    assert run_sweep(sweep, out, workers=1, retry_failed=True).computed == 1


@pytest.mark.slow
def test_interrupted_sweep_keeps_finished_cells_and_resumes(tmp_path: Path) -> None:
    d = tiny_sweep_dict()
    d.pop("plots")
    sweep = Sweep.from_dict(d)
    out = tmp_path / "interrupted"
    calls: list[str] = []

    def ctrl_c(rec: dict[str, Any]) -> None:
        calls.append(rec["key"])
        if len(calls) == 1:
            raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted) as stop:
        run_sweep(sweep, out, workers=1, on_cell=ctrl_c)
    done = stop.value.report.done
    assert 1 <= done < 8
    assert len(list((out / "cells").glob("*.json"))) == done
    assert "run the same command again to resume" in str(stop.value)
    assert len(read_rows(out / "results.csv")) == done
    report = run_sweep(sweep, out, workers=2)
    assert report.computed == 8 - done
    assert report.all_ok


@pytest.mark.slow
def test_list_mode_with_reference_gives_savings_and_pareto(tmp_path: Path) -> None:
    d = {
        "name": "tiny-pareto",
        "base": tiny_base(),
        "set": {"controller": "nmpc-local"},
        "mode": "list",
        "vary": [{"field": "nmpc.Q", "values": [1.0, 1000.0]},
                 {"field": "nmpc.horizon", "values": [5, 5]}],
        "reference": {"controller": "nmpc-central"},
        "plots": {"pareto": {"x": "voltage_mape_pct", "y": SAVING_COLUMN,
                             "label": "nmpc.Q"}},
    }
    sweep = Sweep.from_dict(d)
    out = tmp_path / "pareto"
    report = run_sweep(sweep, out, workers=2)
    assert report.all_ok
    assert report.total == 3
    rows = read_rows(out / "results.csv")
    ref = next(r for r in rows if r["role"] == "reference")
    assert float(ref[SAVING_COLUMN]) == 0.0
    cells = [r for r in rows if r["role"] == "cell"]
    for r in cells:
        assert float(r[SAVING_COLUMN]) == pytest.approx(
            saving_pct(float(r["operating_cost"]), float(ref["operating_cost"])))
    low_q, high_q = cells
    assert float(low_q["voltage_mape_pct"]) > float(high_q["voltage_mape_pct"])
    assert float(low_q[SAVING_COLUMN]) > float(high_q[SAVING_COLUMN]) > 0.0
    assert (out / "figures" / "pareto.png").stat().st_size > 0


# ---- command line --------------------------------------------------------------------------
@pytest.mark.slow
def test_cli_sweep(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tiny_sweep_dict()
    d["vary"][0]["values"] = ["primary"]
    d["plots"]["heatmap"]["metrics"] = ["voltage_mape_pct"]
    path = tmp_path / "tiny.toml"
    path.write_text(tomli_w.dumps(d))
    out = tmp_path / "cli"
    code = main(["sweep", str(path), "--out", str(out), "--workers", "2", "--keep-runs",
                 "--quiet"])
    assert code == 0
    assert len(read_rows(out / "results.csv")) == 4
    assert "4/4 cells" in capsys.readouterr().out
    run_dirs = list((out / "runs").iterdir())
    assert len(run_dirs) == 4
    for r in run_dirs:
        assert (r / "summary.json").exists()
        assert (r / "timeseries.csv").exists()
    assert (out / "figures" / "heatmap_voltage_mape_pct.png").exists()

    bad = tmp_path / "bad.toml"
    bad.write_text(tomli_w.dumps(_broken("unknown field")))
    assert main(["sweep", str(bad), "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "profile.ppl[0].valeu" in err
    assert "did you mean" in err
    assert main(["sweep", str(path), "--out", str(out), "--workers", "2",
                 "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0"]) == 2


@pytest.mark.slow
def test_sweep_workers_keep_solver_output_off_the_console(tmp_path: Path,
                                                         capfd: pytest.CaptureFixture[str]
                                                         ) -> None:
    """A 60 MW pulse on the 20 MW load collapses the bus and CVODES complains in the worker:
    nothing of it on the console (file-descriptor level), all of it in DIR/solver.log under
    the cell's key, and in the cell's run folder."""
    d = tiny_sweep_dict()
    d.pop("plots")
    d["vary"] = [{"field": "profile.ppl[0].value", "values": [8e6, 60e6]}]
    path = tmp_path / "collapse.toml"
    path.write_text(tomli_w.dumps(d))
    out = tmp_path / "collapse"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "2", "--keep-runs"]) == 1
    shown = capfd.readouterr()
    for noise in ("[CVODES", "mxstep", "Internal t ="):
        assert noise not in shown.err
        assert noise not in shown.out
    log = (out / "solver.log").read_text()
    assert "== cell " in log
    assert "mxstep steps taken" in log
    logs = [p.read_text() for p in (out / "runs").glob("*/solver.log")]
    assert len(logs) == 1
    assert "mxstep steps taken" in logs[0]



@pytest.mark.slow
def test_results_carry_the_run_status_and_figures_mark_degraded_cells(
        local_run: tuple[Sweep, Path, Any]) -> None:
    """Every row of results.csv has the run's status and its reasons (the cell JSON's, read
    back); the heatmap panels share one colour scale, and a degraded cell's value is marked
    in the figure (its text ends with the mark), a complete one's is not."""
    from shipgrid.studies.sweep import results_rows
    from shipgrid.studies.sweep.figures import DEGRADED_MARK, plot_heatmap

    sweep, out, _ = local_run
    rows = read_rows(out / "results.csv")
    cells = {json.loads(p.read_text())["key"]: json.loads(p.read_text())
             for p in (out / "cells").glob("*.json")}
    for r in rows:
        assert r["run_status"] == cells[r["key"]]["run_status"]
        assert r["run_status"] in {"complete", "degraded"}
        assert (r["status_reasons"] == "") == (r["run_status"] == "complete")
    spec = sweep.heatmap
    assert spec is not None
    # the figures read the typed rows; mark one cell degraded by hand: exactly its value
    # gets the mark
    typed = results_rows(sweep, cells)
    edited = [dict(r, run_status="complete", status_reasons="") for r in typed]
    edited[0]["run_status"] = "degraded"
    fig = plot_heatmap(edited, sweep, spec, "voltage_mape_pct")
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert sum(t.endswith(DEGRADED_MARK) for t in texts) == 1
    images = [im for ax in fig.axes for im in ax.get_images()]
    assert len(images) == 2
    assert images[0].norm.vmin == images[1].norm.vmin
    assert images[0].norm.vmax == images[1].norm.vmax


def test_results_hold_the_varied_values_in_si() -> None:
    """A value varied as "2 MW" is 2000000.0 in results.csv's column, as the scenario holds
    it, so that the column is numbers."""
    from shipgrid.studies.sweep.store import results_rows

    d = tiny_sweep_dict()
    d["vary"][1]["values"] = ["2 MW", "8000 kW"]
    sweep = Sweep.from_dict(d)
    record = {"status": "ok", "run_status": "complete", "status_reasons": [], "error": None,
              "complete": True, "message": "completed", "metrics": {}}
    rows = results_rows(sweep, {c.key: record for c in sweep.cells()})
    assert sorted({r["profile.ppl[0].value"] for r in rows}) == [2e6, 8e6]


def test_a_sweep_judges_every_cell_by_its_envelope(tmp_path) -> None:
    """`envelope = "paper-band"` in a sweep: results.csv's compliance column is each cell's
    verdict, as `shipgrid check` gives it on the cell's own run; the envelope is part of
    the sweep's definition (another envelope is another sweep)."""
    d = tiny_sweep_dict()
    d["vary"] = [{"field": "controller", "values": ["primary", "nmpc-central"]}]
    d.pop("plots")
    d["envelope"] = "paper-band"
    sweep = Sweep.from_dict(d)
    other = Sweep.from_dict({**d, "envelope": "template"})
    assert sweep.fingerprint() != other.fingerprint()
    assert Sweep.from_dict(sweep.to_dict()).envelope == sweep.envelope
    run_sweep(sweep, tmp_path / "s", workers=1, keep_runs=True)
    rows = read_rows(tmp_path / "s" / "results.csv")
    for row in rows:
        rundir = tmp_path / "s" / "runs" / row["key"]
        assert main(["check", str(rundir), "--envelope", "paper-band"]) in (0, 3)
        verdict = json.loads((rundir / "compliance.json").read_text())["verdict"]
        assert row["compliance"] == verdict
