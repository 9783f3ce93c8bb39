"""The ``estimation`` part of ``shipgrid bench``: the EKF and the MHE side by side.

Both on the ``paper`` scenario under CS-I (nmpc-central), its model's R, L, C 10 % off, the
propulsion load deviating by σ = 5 % (τ = 2 s) unknown to the controller, noise 1 V / 1 A,
the bus voltage and the unit currents measured (seed 1): each estimator's time per step
(median, worst) and its errors against the plant's truth (``estimation`` of
``summary.json``, :func:`~shipgrid.estimation.build.estimation_summary`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from ..estimation.settings import EstimationSettings
from ..loop.measurement import MeasurementSettings
from ..plant.uncertainty import UncertaintySettings
from ..scenario import paper_scenario

ESTIMATORS = ("ekf", "mhe")
"""The estimators compared."""
UNITS = ("Vo*", "I_SG*", "I_B*", "I_SC*")
"""The measured signals: the bus voltage and the unit currents."""


def bench_estimation(progress: Any) -> list[dict[str, Any]]:
    """One closed loop per estimator of :data:`ESTIMATORS` (module docstring)."""
    from ..studies.run import run_scenario

    rows = []
    for name in ESTIMATORS:
        progress(f"estimation: {name}")
        sc = replace(paper_scenario().with_controller("nmpc-central"),
                     uncertainty=UncertaintySettings(model_error_pct=10.0, load_sigma_pct=5.0,
                                                     noise_V=1.0, noise_A=1.0, seed=1),
                     measurement=MeasurementSettings(signals=UNITS),
                     estimation=EstimationSettings(estimator=name))
        metrics = run_scenario(sc).metrics
        est = metrics["estimation"]
        rows.append({"estimator": name, "median_us": est["step_us"]["median"],
                     "worst_us": est["step_us"]["worst"], "compiled": est["compiled"],
                     "failures": est["failures"],
                     "rmse_V": est["rmse_V"], "rmse_A": est["rmse_A"],
                     "rmse_load_W": est["rmse_load_W"], "offset_V": est["offset_V"],
                     "offset_without_V": est["offset_without_V"],
                     "voltage_mape_pct": metrics["voltage_mape_pct"],
                     "diverged": est["innovation"]["diverged"]})
    return rows


def estimation_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The table of :func:`bench_estimation`."""
    out = ["### Estimators on paper CS-I (model error 10 %, load σ 5 %, noise 1 V / 1 A)", "",
           "| estimator | median µs | worst µs | compiled | RMSE V | RMSE A | RMSE load kW | "
           "Vo offset V | without V | MAPE % | diverged | fell back |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    out += [f"| {r['estimator']} | {r['median_us']:.0f} | {r['worst_us']:.0f} | "
            f"{'yes' if r['compiled'] else 'no'} | {r['rmse_V']:.3f} | {r['rmse_A']:.2f} | "
            f"{r['rmse_load_W'] / 1e3:.1f} | {r['offset_V']:.3f} | "
            f"{r['offset_without_V']:.3f} | {r['voltage_mape_pct']:.4f} | "
            f"{'yes' if r['diverged'] else 'no'} | {r['failures']} |" for r in rows]
    return [*out, ""]


def estimation_goals(rows: list[dict[str, Any]]) -> list[tuple[str, str, bool | None]]:
    """The MHE's goal: ≤ 1 ms per step, median."""
    mhe = next((r for r in rows if r["estimator"] == "mhe"), None)
    if mhe is None:
        return []
    return [("MHE (N = 10) on paper: median ≤ 1 ms per step",
             f"{mhe['median_us'] / 1e3:.3f} ms", mhe["median_us"] <= 1e3)]
