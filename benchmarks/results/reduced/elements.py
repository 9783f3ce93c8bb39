"""One interval element instead of two, on the full and the reduced model (RESULTS.md).

The prediction error of both models' Radau maps with 1 × 3 and 2 × 3 points along a CS-I
loop of the 16-bus ship, and CS-II (``sqp``) and its real-time iteration (``rti-codegen``)
at 16 and 32 buses, the four variants alternated twice in one process (3 s loops). Run from
the repository root as
``OPENBLAS_NUM_THREADS=1 PYTHONPATH=src python benchmarks/results/reduced/elements.py``;
writes ``elements.json`` beside it.
"""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from shipgrid.bench.loops import MODES, alternated, nmpc
from shipgrid.bench.reduced import _error_row, _predictions, _scenario
from shipgrid.controllers.collocation import RadauCollocation
from shipgrid.controllers.factory import make_controller
from shipgrid.controllers.settings import Prediction, SolverName
from shipgrid.controllers.solvers import chosen_strategy
from shipgrid.plant.model import GridModel
from shipgrid.plant.reduced import ReducedModel
from shipgrid.settings import ControllerKind
from shipgrid.simulate import simulate

out: dict[str, list[dict]] = {"errors": [], "loops": []}
sc = _scenario(8, 3.0)
t_s = sc.simulation.t_s
r = simulate(sc.grid, make_controller(ControllerKind.NMPC_CENTRAL, GridModel(sc.grid), sc.nmpc,
                                      t_s), sc.profile, sc.simulation)
full, n_p = r.model, sc.nmpc.horizon
means = sc.profile.means(np.arange(r.n_steps + 1) * t_s, sc.grid)
samples = r.n_steps - n_p + 1
plant_v = np.stack([r.x[k + 1:k + 1 + n_p, full.bus_slice] for k in range(samples)])
plant_i = np.stack([r.x[k + 1:k + 1 + n_p, full.current_slice] for k in range(samples)])
for model in (full, ReducedModel.of(full)):
    for elements in (1, 2):
        step = RadauCollocation(model, t_s, elements, 3).step_function()
        v, i = _predictions(model, r.x, r.u, means, n_p, step)
        out["errors"].append({"model": type(model).__name__, "elements": elements,
                              **_error_row(v - plant_v, i - plant_i)})
for zones in (8, 16):
    sc = _scenario(zones, 3.0)
    for series, solver in (("cs2", SolverName.SQP), ("rti", SolverName.RTI_CODEGEN)):
        variants = {}
        for pred in Prediction:
            for elements in (2, 1):
                st = replace(sc.nmpc, prediction=pred, elements=elements)
                variants[(pred.value, elements)] = nmpc(
                    sc.grid, st, MODES["cs2"], chosen_strategy(replace(st, solver=solver)))[0]
        runs = alternated(variants, sc.grid, sc.profile, 3.0, 2, lambda key, k: None)
        for key, loops in runs.items():
            c = variants[key]
            out["loops"].append({
                "buses": 2 * zones, "series": series, "prediction": key[0], "elements": key[1],
                "solver": c.solver_record.used, "compiled": c.solver_record.compiled,
                "median_ms": float(np.median([x["median_ms"] for x in loops])),
                "max_ms": float(np.median([x["max_ms"] for x in loops])),
                "mflop": c.solver.flops["prepare"] / 1e6,
                "mape": loops[0]["voltage_mape_pct"], "cost": loops[0]["operating_cost"],
                "iters": loops[0]["iterations_mean"]})
(Path(__file__).parent / "elements.json").write_text(json.dumps(out, indent=1))
