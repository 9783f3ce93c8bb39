"""The ``estimation`` part of ``shipgrid bench``: the EKF and the MHE side by side, and do-mpc's.

Both on the ``paper`` scenario under CS-I (nmpc-central), its model's R, L, C 10 % off, the
propulsion load deviating by σ = 5 % (τ = 2 s) unknown to the controller, noise 1 V / 1 A,
the bus voltage and the unit currents measured (seed 1).

- **Closed loop** (:func:`closed_loops`): one run per estimator of :data:`ESTIMATORS`, the
  controller acting on its estimates: each estimator's time per step (median, worst) and
  its errors against the plant's truth (``estimation`` of ``summary.json``,
  :func:`~shipgrid.estimation.build.estimation_summary`).
- **Replayed** (:func:`replayed`): the measurements, inputs and forecasts of one closed loop
  (under the EKF) recorded, then fed unchanged to every estimator: shipgrid's EKF and MHE,
  and with do-mpc installed its MHE and its EKF
  (:class:`~.dompc_estimation.DoMPCEstimator`): the same measurements, noise and seed for
  all; each one's time per step and its RMSE against the plant's truth from the sample
  the windows are full (the N-th) on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..estimation.base import Estimator
from ..estimation.build import state_rmse
from ..estimation.ekf import ExtendedKalmanFilter
from ..estimation.mhe import MovingHorizonEstimator
from ..estimation.settings import EstimationSettings
from ..loop.measurement import Measurement, MeasurementSettings
from ..plant.events import Event
from ..plant.uncertainty import UncertaintySettings
from ..scenario import Scenario, paper_scenario

ESTIMATORS = ("ekf", "mhe")
"""The estimators compared."""
UNITS = ("Vo*", "I_SG*", "I_B*", "I_SC*")
"""The measured signals: the bus voltage and the unit currents."""


def bench_scenario(estimator: str) -> Scenario:
    """The bench's scenario (module docstring) with ``estimator`` in the measurement step."""
    return replace(paper_scenario().with_controller("nmpc-central"),
                   uncertainty=UncertaintySettings(model_error_pct=10.0, load_sigma_pct=5.0,
                                                   noise_V=1.0, noise_A=1.0, seed=1),
                   measurement=MeasurementSettings(signals=UNITS),
                   estimation=EstimationSettings(estimator=estimator))


def bench_estimation(progress: Any, with_dompc: bool = False) -> dict[str, list[dict[str, Any]]]:
    """The closed loops and the replay of the module docstring."""
    return {"closed_loop": closed_loops(progress), "replayed": replayed(progress, with_dompc)}


def closed_loops(progress: Any) -> list[dict[str, Any]]:
    """One closed loop per estimator of :data:`ESTIMATORS` (module docstring)."""
    from ..studies.run import run_scenario

    rows = []
    for name in ESTIMATORS:
        progress(f"estimation: {name}")
        metrics = run_scenario(bench_scenario(name)).metrics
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


class Tape:
    """An observer that records what the loop hands ``inner`` (an estimator) and delegates.

    ``y``, ``loads`` (the forecast's first row) and ``u``: one entry per sample.
    """

    def __init__(self, inner: Estimator) -> None:
        self.inner, self.name, self.delay = inner, inner.name, inner.delay
        self.y: list[FloatArray] = []
        self.loads: list[FloatArray] = []
        self.u: list[FloatArray] = []

    def estimate(self, y: FloatArray, forecast: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Record y_k and the forecast's first row; ``inner``'s estimate."""
        self.y.append(np.array(y, float))
        self.loads.append(np.array(forecast[0], float))
        return self.inner.estimate(y, forecast)

    def applied(self, u: FloatArray) -> None:
        """Record u_k; hand it to ``inner``."""
        self.u.append(np.array(u, float))
        self.inner.applied(u)

    def follow(self, events: Sequence[Event], t: float) -> None:
        """Hand the events told to ``inner``."""
        self.inner.follow(events, t)


def replayed(progress: Any, with_dompc: bool) -> list[dict[str, Any]]:
    """Every estimator on the recorded measurements of one closed loop (module docstring)."""
    from ..simulate import close_loop
    from ..studies.run import scenario_controller, scenario_observer

    sc = bench_scenario("ekf")
    plan = sc.plan()
    observer = scenario_observer(sc, plan)
    assert observer is not None
    tape = Tape(observer)
    progress("estimation: the closed loop to replay")
    result = close_loop(plan, scenario_controller(sc), observer=tape, measurement=Measurement(
        sc.uncertainty.noise(plan.model), rows=sc.measurement.rows(plan.model.state_names)))
    aug, settings, x0 = observer.aug, sc.estimation, plan.x0
    d0 = plan.profile.loads(0.0, sc.grid)
    estimators: list[Estimator] = [ExtendedKalmanFilter(aug, settings, x0, d0),
                                   MovingHorizonEstimator(aug, settings, x0, d0)]
    if with_dompc:
        from .dompc_estimation import KINDS, DoMPCEstimator

        estimators += [DoMPCEstimator(aug, settings, x0, d0, kind, degree=sc.nmpc.degree,
                                      elements=sc.nmpc.elements) for kind in KINDS]
    start, rows = settings.horizon, []
    truth = result.x[start:len(tape.y)]
    for est in estimators:
        progress(f"estimation: {est.name} replayed")
        for y, d, u in zip(tape.y, tape.loads, tape.u, strict=True):
            est.estimate(y, d[None, :])
            est.applied(u)
        rmse_v, rmse_a = state_rmse(aug.model, np.asarray(est.states)[start:], truth)
        times = np.asarray(est.times) * 1e6
        rows.append({"estimator": est.name, "samples": len(times),
                     "median_us": float(np.median(times)), "worst_us": float(times.max()),
                     "rmse_V": rmse_v, "rmse_A": rmse_a, "failures": est.failures})
    return rows


def estimation_markdown(res: dict[str, list[dict[str, Any]]]) -> list[str]:
    """The tables of :func:`bench_estimation`."""
    out = ["### Estimators on paper CS-I (model error 10 %, load σ 5 %, noise 1 V / 1 A)", "",
           "In the closed loop:", "",
           "| estimator | median µs | worst µs | compiled | RMSE V | RMSE A | RMSE load kW | "
           "Vo offset V | without V | MAPE % | diverged | fell back |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    out += [f"| {r['estimator']} | {r['median_us']:.0f} | {r['worst_us']:.0f} | "
            f"{'yes' if r['compiled'] else 'no'} | {r['rmse_V']:.3f} | {r['rmse_A']:.2f} | "
            f"{r['rmse_load_W'] / 1e3:.1f} | {r['offset_V']:.3f} | "
            f"{r['offset_without_V']:.3f} | {r['voltage_mape_pct']:.4f} | "
            f"{'yes' if r['diverged'] else 'no'} | {r['failures']} |"
            for r in res["closed_loop"]]
    out += ["", "The same measurements replayed into each (RMSE from the N-th sample on):", "",
            "| estimator | samples | median µs | worst µs | RMSE V | RMSE A | fell back |",
            "|---|---|---|---|---|---|---|"]
    out += [f"| {r['estimator']} | {r['samples']} | {r['median_us']:.0f} | "
            f"{r['worst_us']:.0f} | {r['rmse_V']:.3f} | {r['rmse_A']:.2f} | {r['failures']} |"
            for r in res["replayed"]]
    return [*out, ""]


def estimation_goals(res: dict[str, list[dict[str, Any]]]
                     ) -> list[tuple[str, str, bool | None]]:
    """The MHE's goals: ≤ 1 ms per step, median; ≥ 10× faster than do-mpc's estimators."""
    replay = {r["estimator"]: r for r in res["replayed"]}
    mhe = next((r for r in res["closed_loop"] if r["estimator"] == "mhe"), None)
    out: list[tuple[str, str, bool | None]] = []
    if mhe is not None:
        out.append(("MHE (N = 10) on paper: median ≤ 1 ms per step",
                    f"{mhe['median_us'] / 1e3:.3f} ms", mhe["median_us"] <= 1e3))
    for ours, theirs in (("mhe", "do-mpc-mhe"), ("ekf", "do-mpc-ekf")):
        if ours in replay and theirs in replay:
            ratio = replay[theirs]["median_us"] / replay[ours]["median_us"]
            out.append((f"{ours.upper()} on paper ≥ 10× faster than do-mpc's "
                        f"{ours.upper()} (median per step, replayed)", f"{ratio:.0f}×",
                        ratio >= 10.0))
    return out
