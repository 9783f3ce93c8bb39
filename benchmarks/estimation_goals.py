"""The estimation goals on the paper's ship under CS-I (nmpc-central), docs/nmpc.md §12.

Run from the repository root::

    PYTHONPATH=src python benchmarks/estimation_goals.py

It prints the MAPE of each run and, with the EKF, its ``estimation`` summary: the error-free
run; a 10 % model error without and with the EKF (the full state measured); and the goal's
case, model error 10 %, propulsion (the constant-power load) deviating by σ = 5 %, τ = 2 s
unknown to the controller, noise 1 V / 1 A, without an estimator (full state) and with the
EKF measuring the bus voltage and the unit currents only. Same seed (1) throughout.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from typing import Any

from shipgrid.estimation.settings import EstimationSettings
from shipgrid.loop.measurement import MeasurementSettings
from shipgrid.plant.uncertainty import UncertaintySettings
from shipgrid.scenario import paper_scenario
from shipgrid.studies.run import run_scenario

UNITS = ("Vo*", "I_SG*", "I_B*", "I_SC*")
"""The bus voltage and the unit currents."""


def run(estimator: str = "none", model_error: float = 0.0, sigma: float = 0.0,
        noise: float = 0.0, signals: tuple[str, ...] = ("*",)) -> dict[str, Any]:
    """One run of ``paper`` under nmpc-central; prints its MAPE and estimation summary."""
    sc = replace(paper_scenario().with_controller("nmpc-central"),
                 uncertainty=UncertaintySettings(model_error_pct=model_error,
                                                 load_sigma_pct=sigma, noise_V=noise,
                                                 noise_A=noise, seed=1),
                 measurement=MeasurementSettings(signals=signals),
                 estimation=EstimationSettings(estimator=estimator))
    tic = time.perf_counter()
    metrics = run_scenario(sc).metrics
    print(f"{estimator:4s} model error {model_error:g} %, σ {sigma:g} %, noise {noise:g}, "
          f"signals {list(signals)}: MAPE {metrics['voltage_mape_pct']:.4f} % "
          f"({time.perf_counter() - tic:.1f} s)")
    if "estimation" in metrics:
        print("    ", json.dumps(metrics["estimation"]))
    return dict(metrics)


if __name__ == "__main__":
    run()
    run(model_error=10.0)
    run("ekf", model_error=10.0)
    run(model_error=10.0, sigma=5.0, noise=1.0)
    run("ekf", model_error=10.0, sigma=5.0, noise=1.0, signals=UNITS)
