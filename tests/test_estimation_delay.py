"""Delayed measurements (shipgrid.estimation.base): the estimate handed to the controller
at t_k, predicted from the measurement of t_{k−d}, against the plant's own state at t_k;
the samples before the first delayed measurement arrives; and the offset of a model error
removed under a delay as without one."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
from test_estimation import T_S, UNITS, model_error_case

from shipgrid.controllers.factory import make_controller
from shipgrid.estimation.build import steady_offsets
from shipgrid.estimation.ekf import ExtendedKalmanFilter
from shipgrid.estimation.mhe import MovingHorizonEstimator
from shipgrid.estimation.model import AugmentedModel
from shipgrid.estimation.settings import EstimationSettings
from shipgrid.loop.measurement import Measurement, MeasurementSettings
from shipgrid.loop.plan import RunPlan
from shipgrid.plant.paper import paper_grid
from shipgrid.plant.profiles import LoadProfile
from shipgrid.plant.signals import Constant, Step
from shipgrid.plant.uncertainty import UncertaintySettings
from shipgrid.scenario import paper_scenario
from shipgrid.settings import ControllerKind, SimulationSettings
from shipgrid.simulate import close_loop
from shipgrid.studies.run import run_scenario

DELAY = 3


@pytest.mark.slow
@pytest.mark.parametrize("kind", [ExtendedKalmanFilter, MovingHorizonEstimator],
                         ids=["ekf", "mhe"])
def test_a_delayed_estimate_is_the_plants_present_state(kind) -> None:
    """CS-I on the paper's ship, 18 MW and a 4 MW step at 0.5 s (in the schedule the
    forecast knows), the bus voltage and unit currents measured exactly, 3 samples late;
    the estimator's model the plant's, its interval map the Radau collocation at 8 × 7
    points per t_s (the controller's 2 × 3 leave up to 0.5 V, 0.75 A over one interval
    after a 40 V step of δV against CVODES at 1e-10: the order reduction of Radau on the
    stiff supercapacitor branches; at 8 × 7, 6 mV). So the prediction over the 3 intervals
    since the measurement is exact to that map: the estimate handed over at t_k is the
    plant's x(t_k) from CVODES to 0.02 V and 0.1 A at every sample (5.6 mV and 31 mA
    measured), where the measurement's own state x(t_{k−3}) is up to 83 V and 1.4 kA off
    it. The first sample corrects by y_0 once; t_1 … t_3, which deliver y_0 again, have no
    innovation and predict from t_0; from t_4 on y_{k−3} arrives."""
    plan = RunPlan.build(paper_grid(), LoadProfile(cpl=(Constant(value_W=18e6),
                                                        Step(time=0.5, value_W=4e6))),
                         SimulationSettings(t_final=1.5, t_s=T_S))
    rows = MeasurementSettings(signals=UNITS).rows(plan.model.state_names)
    settings = EstimationSettings(estimator=kind.name, horizon=5)
    est = kind(AugmentedModel(plan.model, T_S, rows, elements=8, degree=7), settings, plan.x0,
               plan.profile.loads(0.0, plan.grid), compiled=False, delay=DELAY)
    controller = make_controller(ControllerKind.NMPC_CENTRAL, plan.model,
                                 paper_scenario().nmpc, T_S)
    result = close_loop(plan, controller, observer=est,
                        measurement=Measurement(rows=rows, delay=DELAY))
    assert result.complete, result.message
    record = est.record()
    n = record.samples(result)
    assert n == plan.n
    np.testing.assert_array_equal(record.lags, np.minimum(np.arange(n), DELAY))
    assert np.isfinite(record.nis[0]) and np.isnan(record.nis[1:DELAY + 1]).all()
    assert np.isfinite(record.nis[DELAY + 1:]).all()
    names = plan.model.state_names
    volts = [i for i, name in enumerate(names) if name.startswith(("Vo", "Vc_"))]
    amps = [i for i, name in enumerate(names) if name.startswith("I_")]
    err = np.abs(record.states[:n] - result.x[:n])
    assert err[:, volts].max() < 0.02 and err[:, amps].max() < 0.1, err.max(axis=0)
    stale = np.abs(result.x[record.measured_at(result)] - result.x[:n])
    assert stale[:, 0].max() > 50.0 and stale[:, amps].max() > 1000.0  # what it predicts


@pytest.mark.slow
def test_a_delayed_ekf_removes_the_offset_of_a_model_error() -> None:
    """The model-error case of tests/test_estimation.py (CS-I, 18 MW, R, L, C 10 % off)
    with the bus voltage and unit currents 2 samples late. At a steady state the
    prediction over the 2 intervals since the measurement, under the constant input, is the
    filter's own steady state (a fixed point of its model with p̂ and b̂), so the
    undelayed filter's offset-free property carries over: the bus settles within 0.5 V of
    V_ref (the issue's goal; 0.10 V measured, 0.065 V undelayed, the delay slowing the
    convergence), where without the estimator (the full state measured, as late) it
    settles 4.1 V off."""
    believed, plan, rows, run = model_error_case(delay=2)
    ekf = ExtendedKalmanFilter(AugmentedModel(believed, T_S, rows),
                               EstimationSettings(estimator="ekf"), plan.x0,
                               plan.profile.loads(0.0, plan.grid), compiled=False, delay=2)
    with_ekf, without = run(ekf), run(None)
    assert abs(steady_offsets(without, [])[0]) > 3.0
    assert abs(steady_offsets(with_ekf, [])[0]) < 0.5
    assert not ekf.innovation_test()["diverged"]


@pytest.mark.slow
def test_a_delayed_runs_records_say_what_time_each_estimate_is_of(tmp_path) -> None:
    """The paper's first second under CS-I, its model 10 % off, measured 2 samples late
    with the EKF, written to a folder: ``estimation.csv``'s ``t_measured`` is t_{k−2} (t_0
    for k ≤ 2), its ``nis`` empty at t_1, t_2 (y_0 delivered again), and the summary's
    ``rmse_V`` is that of the CSV's voltages (``Vo``, ``Vc_SC*``) and their estimates on
    the same row t_k (the estimate handed over is of the present state), read back from the
    files."""
    sc = replace(paper_scenario().with_controller("nmpc-central"),
                 simulation=SimulationSettings(t_final=1.0),
                 measurement=MeasurementSettings(signals=UNITS, delay=2),
                 estimation=EstimationSettings(estimator="ekf"),
                 uncertainty=UncertaintySettings(model_error_pct=10.0))
    out = run_scenario(sc).write(tmp_path / "run")
    with (out / "estimation.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    np.testing.assert_allclose([float(r["t_measured"]) for r in rows],
                               np.maximum(t - 2 * T_S, 0.0), atol=1e-9)
    assert [r["nis"] == "" for r in rows[:4]] == [False, True, True, False]
    error = np.array([[float(r[f"{v}_est"]) - float(r[v]) for v in ("Vo", "Vc_SCa", "Vc_SCb")]
                      for r in rows])
    summary = json.loads((out / "summary.json").read_text())["estimation"]
    assert summary["delay_samples"] == 2
    assert summary["rmse_V"] == pytest.approx(np.sqrt(np.mean(error ** 2)), rel=1e-6)
