"""What a run with an estimator leaves behind (docs/outputs.md §1, §4, §7): its estimates
beside the plant's truth in ``estimation.csv``, its time per step in ``solver.csv``, the
figure of its loads and voltage error in the report, and none of them without one.

The CSV's columns are read back and compared with the plant's own record (``result.x``,
``result.loads``) and with what the estimator recorded, not with the code that wrote them."""

from __future__ import annotations

import base64
import csv
import json
from dataclasses import replace

import numpy as np
import pytest

from shipgrid.estimation.base import Estimator
from shipgrid.estimation.model import AugmentedModel
from shipgrid.estimation.settings import EstimationSettings
from shipgrid.plant.model import GridModel
from shipgrid.plant.paper import paper_grid
from shipgrid.plant.uncertainty import UncertaintySettings
from shipgrid.plant.zonal import two_zone_grid
from shipgrid.plots.interactive import estimation_figure
from shipgrid.plots.labels import ESTIMATION_TITLE
from shipgrid.report.pages import run_report_html
from shipgrid.scenario import paper_scenario
from shipgrid.settings import SimulationSettings
from shipgrid.studies.run import run_scenario

SCENARIO = replace(paper_scenario().with_controller("nmpc-central"),
                   simulation=SimulationSettings(t_final=1.0),
                   estimation=EstimationSettings(estimator="ekf"),
                   uncertainty=UncertaintySettings(model_error_pct=10.0))
"""The paper's first second under CS-I with an EKF, the controller's model 10 % off: its
estimated load is visibly not the plant's (docs/nmpc.md §12, p̂ → −P·0.1/1.1)."""


@pytest.fixture(scope="module")
def runs():
    """The run with the EKF, and the same run without it (nor the model error)."""
    return {"ekf": run_scenario(SCENARIO),
            "none": run_scenario(replace(SCENARIO, estimation=EstimationSettings(),
                                         uncertainty=UncertaintySettings()))}


def _read(path, skip=()):
    """A CSV's header and its columns of numbers (an empty field: NaN), but those of ``skip``."""
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], {name: np.array([float(r[i]) if r[i] else np.nan for r in rows[1:]])
                     for i, name in enumerate(rows[0]) if name not in skip}


SOLVER_TEXT = ("status", "solver_status")
"""The columns of ``solver.csv`` that are words."""


def test_estimation_csv_holds_the_estimates_beside_the_plant(runs, tmp_path):
    run = runs["ekf"]
    r, est = run.result, run.estimates
    assert est is not None and est.estimator == "ekf"
    header, cols = _read(run.write(tmp_path / "run") / "estimation.csv")
    names = GridModel(r.grid).state_names
    assert header == ["t", "t_measured", *(c for n in names for c in (n, f"{n}_est")),
                      "P_load_bus", "P_load_bus_est", "nis"]
    n = r.n_steps
    assert len(cols["t"]) == n == len(est.times)
    close = {"rtol": 1e-9, "atol": 1e-9}  # ten significant digits
    np.testing.assert_allclose(cols["t"], r.t[:n], **close)
    np.testing.assert_allclose(cols["t_measured"], r.t[:n], **close)  # undelayed
    for i, name in enumerate(names):
        np.testing.assert_allclose(cols[name], r.x[:n, i], **close)
        np.testing.assert_allclose(cols[f"{name}_est"], est.states[:, i], **close)
    np.testing.assert_allclose(cols["P_load_bus"], r.loads[:n, 0] + r.loads[:n, 1], **close)
    np.testing.assert_allclose(cols["P_load_bus_est"], est.loads[:, 0], **close)
    np.testing.assert_allclose(cols["nis"], est.nis, **close)
    # the model error shows: the filter's load is the model's, some 9 % off the plant's
    off = cols["P_load_bus_est"][-5:] / cols["P_load_bus"][-5:] - 1.0
    assert np.all(off < -0.03)
    # the summary's load error is that of these columns
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    rms = float(np.sqrt(np.mean((cols["P_load_bus_est"] - cols["P_load_bus"]) ** 2)))
    assert summary["estimation"]["rmse_load_W"] == pytest.approx(rms, rel=1e-6)


def test_solver_csv_has_the_estimators_time_per_step(runs, tmp_path):
    run = runs["ekf"]
    _, cols = _read(run.write(tmp_path / "run") / "solver.csv", SOLVER_TEXT)
    assert len(cols["estimator_ms"]) == run.result.n_steps
    np.testing.assert_allclose(cols["estimator_ms"], run.estimates.times * 1e3, rtol=1e-5)
    assert np.all(cols["estimator_ms"] > 0)


def test_a_run_without_an_estimator_removes_a_stale_estimation_csv(runs, tmp_path):
    out = runs["ekf"].write(tmp_path / "run")
    assert (out / "estimation.csv").is_file()
    (out / ".estimation.csv.x1y2.tmp").write_text("half a file")
    plain = runs["none"]
    assert plain.estimates is None
    plain.write(out)
    assert not (out / "estimation.csv").exists()
    assert not (out / ".estimation.csv.x1y2.tmp").exists()
    _, cols = _read(out / "solver.csv", SOLVER_TEXT)
    assert len(cols["estimator_ms"]) == plain.result.n_steps
    assert np.all(np.isnan(cols["estimator_ms"]))  # the column is there, empty


def test_the_report_draws_the_estimates_only_with_an_estimator(runs):
    assert ESTIMATION_TITLE in run_report_html(runs["ekf"])
    assert 'id="plot-estimation"' in run_report_html(runs["ekf"])
    plain = run_report_html(runs["none"])
    assert ESTIMATION_TITLE not in plain and 'id="plot-estimation"' not in plain


def test_the_estimation_figure_is_what_plotlys_graph_objects_hold(runs):
    """Every bus's load twice (the plant's, the estimate) and each bus voltage's error; the
    dict validated by plotly's graph objects unchanged."""
    from plotly.graph_objects import Figure
    from plotly.io.json import to_json_plotly

    run = runs["ekf"]
    spec = estimation_figure(run.result, run.estimates)
    assert spec["layout"]["title"]["text"] == ESTIMATION_TITLE
    assert [t["yaxis"] for t in spec["data"]] == ["y", "y", "y2"]
    error = np.frombuffer(base64.b64decode(spec["data"][2]["y"]["bdata"]), np.float32)
    np.testing.assert_allclose(error, run.estimates.states[:, 0] - run.result.x[:-1, 0],
                               rtol=1e-6, atol=1e-3)
    assert json.loads(to_json_plotly(Figure(spec).to_dict())) == json.loads(
        to_json_plotly(spec))


class _Bare(Estimator):
    """An estimator that only records what it is handed (:meth:`Estimator.publish`)."""

    name = "bare"

    def _start(self):
        pass

    def _update(self, y, interval):
        raise NotImplementedError

    def _predict(self, z, u, d):
        raise NotImplementedError


@pytest.mark.parametrize("grid", [paper_grid, two_zone_grid], ids=["paper", "two-zone"])
def test_the_record_is_what_the_estimator_was_handed(grid):
    """Each bus's estimated load is the forecast's P_CPL + P_PPL of the interval plus the
    estimated deviation p̂ of that bus; the states, NIS and times are the estimator's."""
    model = GridModel(grid())
    aug = AugmentedModel(model, 0.05, tuple(range(model.nx)))
    bare = _Bare(aug, EstimationSettings(estimator="ekf"), np.zeros(model.nx),
                 np.zeros(model.nd))
    rng = np.random.default_rng(3)
    zs = [rng.normal(size=aug.nz) for _ in range(3)]
    forecasts = [rng.uniform(0, 5e6, size=(4, 2 * model.n_buses)) for _ in range(3)]
    for k, (z, f) in enumerate(zip(zs, forecasts, strict=True)):
        bare.publish(z, f, float(k), 0.0)
    record = bare.record()
    assert record.estimator == "bare"
    np.testing.assert_array_equal(record.states, np.array([z[:model.nx] for z in zs]))
    np.testing.assert_array_equal(record.nis, [0.0, 1.0, 2.0])
    assert record.times.shape == (3,)
    for k, (z, f) in enumerate(zip(zs, forecasts, strict=True)):
        for b in range(model.n_buses):
            assert record.loads[k, b] == pytest.approx(
                f[0, 2 * b] + f[0, 2 * b + 1] + z[model.nx + b], rel=1e-12)
