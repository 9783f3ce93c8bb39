"""The reduced prediction model against the full one (``shipgrid bench --parts reduced``).

Two measurements on the zonal ship of :func:`~shipgrid.scenario.zonal_scenario`
(docs/nmpc.md §11, :mod:`shipgrid.plant.reduced`):

- **Prediction error** (:func:`prediction_errors`): along a recorded closed loop of CS-I on
  the full model, from every sample x_k each model predicts x_{k+1..k+N_p} by its Radau
  interval map (``nmpc.elements`` × ``nmpc.degree``, solved by Newton's method) under the
  inputs the plant received and the mean loads over each interval (the schedule forecast);
  the errors of the bus voltages (V) and the unit currents (A) against the recorded plant,
  the largest over the buses or units, after one sample and after N_p, as median and max
  over k, and the reduced model's prediction against the full model's (what the reduction
  alone changes; the full model's own error is that of its discretisation and of the mean
  load over an interval where a load steps).
- **Closed loops side by side** (:func:`side_by_side`): CS-I, CS-II (the converged SQP,
  ``auto``'s path) and the real-time iteration of CS-II (``rti-codegen``), on the full and
  the reduced model, each controller built once and its loop run ``repeats`` times, full
  and reduced alternately in one process (:func:`~shipgrid.bench.loops.alternated`); per
  row the medians over the repeats of each loop's median and worst step and of its
  preparation, the SQP steps per sample, the flops of one preparation and one feedback
  (:attr:`~shipgrid.controllers.sqp.CondensedSQP.flops`: what the time is made of, free of
  the machine's load), the MAPE and the operating cost (the first loop's; every loop gives
  the same answer), and the fitted exponent of the median step against the buses
  (:func:`~shipgrid.bench.scale.fitted_exponent`).

Run with ``OPENBLAS_NUM_THREADS=1`` on a shared machine: OpenBLAS' threads spin against
other work in the structured condensing's batched products (benchmarks/RESULTS.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..controllers.collocation import RadauCollocation
from ..controllers.factory import make_controller
from ..controllers.nmpc import NMPC
from ..controllers.settings import NMPCSettings, Prediction, SolverName
from ..controllers.solvers import chosen_strategy
from ..plant.model import GridModel
from ..plant.reduced import ReducedModel
from ..scenario import Scenario, zonal_scenario
from ..settings import ControllerKind
from ..simulate import simulate
from .loops import MODES, alternated, counted, nmpc
from .scale import fitted_exponent

ZONES = (4, 8, 16)
"""The ship sizes of the part (zones; 8, 16 and 32 buses)."""

PREDICTION_ZONES = (4, 8)
"""The sizes whose prediction error is measured (`four-zone` and the 16-bus ship)."""

SOLVERS = {"cs1": SolverName.SQP, "cs2": SolverName.SQP, "rti": SolverName.RTI_CODEGEN}
"""The series: CS-I and CS-II by the path ``auto`` takes on a zonal ship (the converged SQP,
condensed by stage blocks, named so that a compiled build cached by an earlier run does not
make one variant compiled and the other not), the real-time iteration of CS-II (compiled)."""

SERIES = tuple(SOLVERS)
"""The series' names."""


def _scenario(zones: int, t_final: float) -> Scenario:
    sc = zonal_scenario(zones)
    return replace(sc, simulation=replace(sc.simulation, t_final=t_final))


def _predictions(model: GridModel, x: FloatArray, u: FloatArray, loads: FloatArray,
                 n_p: int, step: Any) -> tuple[FloatArray, FloatArray]:
    """Bus voltages and unit currents predicted from every recorded sample, N_p ahead.

    ``x`` the recorded full states, ``u`` the inputs the plant received, ``loads`` the mean
    loads over each interval; shapes (samples, N_p, n_b) and (samples, N_p, units).
    """
    samples = len(u) - n_p + 1
    v = np.empty((samples, n_p, model.n_buses))
    cur = np.empty((samples, n_p, model.current_slice.stop - model.current_slice.start))
    for k in range(samples):
        xk = model.reduce(x[k]) if isinstance(model, ReducedModel) else x[k]
        for j in range(n_p):
            xk = np.asarray(step(xk, u[k + j], loads[k + j])).ravel()
            v[k, j], cur[k, j] = xk[model.bus_slice], xk[model.current_slice]
    return v, cur


def _error_row(v: FloatArray, cur: FloatArray) -> dict[str, float]:
    """Median and max over the samples of the largest error, after 1 sample and after N_p."""
    ev, ei = np.abs(v).max(2), np.abs(cur).max(2)
    return {"v1_median": float(np.median(ev[:, 0])), "v1_max": float(ev[:, 0].max()),
            "vN_median": float(np.median(ev[:, -1])), "vN_max": float(ev[:, -1].max()),
            "i1_median": float(np.median(ei[:, 0])), "i1_max": float(ei[:, 0].max()),
            "iN_median": float(np.median(ei[:, -1])), "iN_max": float(ei[:, -1].max())}


def prediction_errors(zones: int, t_final: float) -> list[dict[str, Any]]:
    """The prediction error of both models along a CS-I closed loop (module docstring).

    Three rows: each model against the recorded plant, and the reduced model's prediction
    against the full model's (what the reduction alone changes).
    """
    sc = _scenario(zones, t_final)
    t_s = sc.simulation.t_s
    ctrl = make_controller(ControllerKind.NMPC_CENTRAL, GridModel(sc.grid), sc.nmpc, t_s)
    r = simulate(sc.grid, ctrl, sc.profile, sc.simulation)
    full = r.model
    n, n_p = r.n_steps, sc.nmpc.horizon
    means = sc.profile.means(np.arange(n + 1) * t_s, sc.grid)
    samples = n - n_p + 1
    plant_v = np.stack([r.x[k + 1:k + 1 + n_p, full.bus_slice] for k in range(samples)])
    plant_i = np.stack([r.x[k + 1:k + 1 + n_p, full.current_slice] for k in range(samples)])
    pred = {}
    for model in (full, ReducedModel.of(full)):
        step = RadauCollocation(model, t_s, sc.nmpc.elements, sc.nmpc.degree).step_function()
        pred[type(model).__name__] = (model.nx, _predictions(model, r.x, r.u, means, n_p,
                                                             step))
    (nx_f, (v_f, i_f)), (nx_r, (v_r, i_r)) = pred["GridModel"], pred["ReducedModel"]
    base = {"zones": zones, "buses": full.n_buses, "samples": samples, "horizon": n_p}
    return [{**base, "model": "full", "against": "plant", "nx": nx_f,
             **_error_row(v_f - plant_v, i_f - plant_i)},
            {**base, "model": "reduced", "against": "plant", "nx": nx_r,
             **_error_row(v_r - plant_v, i_r - plant_i)},
            {**base, "model": "reduced", "against": "full", "nx": nx_r,
             **_error_row(v_r - v_f, i_r - i_f)}]


def _controller(sc: Scenario, series: str, prediction: Prediction) -> tuple[NMPC, float]:
    """The NMPC of ``series`` on ``prediction``, built (and compiled), and its build time."""
    settings: NMPCSettings = replace(sc.nmpc, prediction=prediction)
    strategy = chosen_strategy(replace(settings, solver=SOLVERS[series]))
    return nmpc(sc.grid, settings, MODES["cs1" if series == "cs1" else "cs2"], strategy)


def side_by_side(zones: Sequence[int], t_final: float, repeats: int,
                 progress: Callable[[str], None]) -> list[dict[str, Any]]:
    """Full and reduced in one process, alternately, ``repeats`` loops each (module docstring)."""
    rows = []
    for z in zones:
        sc = _scenario(z, t_final)
        for series in SERIES:
            progress(f"reduced: {2 * z} buses, {series}: build")
            built = {pred: _controller(sc, series, pred) for pred in Prediction}
            runs = alternated({pred: c for pred, (c, _) in built.items()}, sc.grid, sc.profile,
                              t_final, repeats,
                              counted(progress, f"reduced: {2 * z} buses, {series},", repeats))
            for pred, (ctrl, build_s) in built.items():
                mine = runs[pred]
                record = ctrl.solver_record
                flops = ctrl.solver.flops  # type: ignore[attr-defined]
                rows.append({
                    "zones": z, "buses": 2 * z, "series": series, "prediction": pred.value,
                    "nx": ctrl.ocp.model.nx, "solver": record.used, "compiled": record.compiled,
                    "build_s": build_s, "repeats": repeats,
                    "mflop_prepare": flops["prepare"] / 1e6,
                    "mflop_feedback": flops["feedback"] / 1e6,
                    **{key: float(np.median([m[key] for m in mine]))
                       for key in ("median_ms", "max_ms", "prepare_median_ms")},
                    **{key: mine[0][key] for key in ("voltage_mape_pct", "operating_cost",
                                                     "iterations_mean", "failures")}})
    return rows


def exponents(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """The fitted exponent of each series' median step against the buses, full and reduced."""
    out = {}
    for series in SERIES:
        for pred in Prediction:
            mine = [r for r in rows if r["series"] == series and r["prediction"] == pred.value]
            out[f"{series} {pred.value}"] = fitted_exponent([r["buses"] for r in mine],
                                                            [r["median_ms"] for r in mine])
    return out


def bench_reduced(zones: Sequence[int], prediction_zones: Sequence[int], t_final: float,
                  repeats: int, progress: Callable[[str], None]) -> dict[str, Any]:
    """The prediction errors, the closed loops side by side and the fitted exponents."""
    errors = []
    for z in prediction_zones:
        progress(f"reduced: prediction error, {2 * z} buses")
        errors += prediction_errors(z, t_final)
    loops = side_by_side(zones, t_final, repeats, progress)
    return {"t_final": t_final, "repeats": repeats, "errors": errors, "loops": loops,
            "exponents": exponents(loops)}


def reduced_markdown(res: dict[str, Any]) -> list[str]:
    """The prediction-error table, the side-by-side table and the fitted exponents."""
    out = [f"### The reduced prediction model (the zonal ship, {res['t_final']:g} s loops)", "",
           "Prediction error against the recorded plant along CS-I on the full model: the "
           "largest over the buses (V) or units (A), after one sample and after N_p, median "
           "and max over the samples.", "",
           "| buses | model | against | nx | samples | V 1 median | V 1 max | V N median | "
           "V N max | A 1 median | A 1 max | A N median | A N max |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    out += [f"| {r['buses']} | {r['model']} | {r['against']} | {r['nx']} | {r['samples']} | "
            + " | ".join(f"{r[k]:.3g}" for k in ("v1_median", "v1_max", "vN_median", "vN_max",
                                                  "i1_median", "i1_max", "iN_median", "iN_max"))
            + " |" for r in res["errors"]]
    out += ["", f"Closed loops, full and reduced alternately in one process, {res['repeats']} "
            "loops each; medians over the loops of each loop's median and worst step.", "",
            "| buses | series | prediction | nx | solver | median ms | worst ms | prepare ms | "
            "SQP steps | Mflop prepare | Mflop feedback | MAPE % | cost | build s |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    out += [f"| {r['buses']} | {r['series']} | {r['prediction']} | {r['nx']} | {r['solver']}"
            f"{', compiled' if r['compiled'] else ''} | {r['median_ms']:.2f} | "
            f"{r['max_ms']:.2f} | {r['prepare_median_ms']:.2f} | {r['iterations_mean']:.2f} | "
            f"{r['mflop_prepare']:.1f} | {r['mflop_feedback']:.2f} | {r['voltage_mape_pct']:.4f} | "
            f"{r['operating_cost']:.1f} | {r['build_s']:.1f} |" for r in res["loops"]]
    fits = ", ".join(f"{k} {v:.2f}" for k, v in res["exponents"].items())
    return [*out, "", f"Fitted exponent of the median step against the buses: {fits}.", ""]
