"""One BLAS thread against the library's default, side by side in one process.

Run from the repository root::

    python benchmarks/blas_threads.py

Each case is a closed loop (``close_loop``) run alternately with BLAS held to one thread (as
every run is) and with BLAS left at its default (``close_loop.__wrapped__``, the function
without that limit), three times each; it prints the median and worst control step (ms) of
each variant, over the repeats, and the threads BLAS would use by default.
"""

from __future__ import annotations

import statistics
from dataclasses import replace

import numpy as np
from threadpoolctl import threadpool_info

from shipgrid.controllers.factory import make_controller
from shipgrid.plant.model import GridModel
from shipgrid.scenario import load_scenario, zonal_scenario
from shipgrid.simulate import close_loop

CASES = (("two-zone", "nmpc-local", 4.0), ("four-zone", "nmpc-local", 2.0),
         ("zonal-8", "nmpc-central", 1.0))
"""(scenario, controller, t_final s): 4, 8 and 16 buses."""

REPEATS = 3


def _scenario(name: str):
    if name.startswith("zonal-"):
        return zonal_scenario(int(name.removeprefix("zonal-")))
    return load_scenario(name)


def main() -> None:
    """Print one row per case and variant."""
    blas = [i for i in threadpool_info() if i["user_api"] == "blas"]
    print("BLAS:", ", ".join(f"{i['internal_api']} {i['num_threads']} threads" for i in blas))
    print("| case | controller | BLAS threads | median ms | worst ms |")
    print("|---|---|---|---|---|")
    for name, kind, t_final in CASES:
        sc = _scenario(name).with_controller(kind)
        sc = replace(sc, simulation=replace(sc.simulation, t_final=t_final))
        plan = sc.plan()
        times: dict[str, list[np.ndarray]] = {"1": [], "default": []}
        for _ in range(REPEATS):
            for variant, run in (("1", close_loop), ("default", close_loop.__wrapped__)):
                ctrl = make_controller(sc.controller, GridModel(sc.grid), sc.nmpc,
                                       sc.simulation.t_s)
                result = run(plan, ctrl)
                times[variant].append(np.array([s.solve_time for s in result.stats]) * 1e3)
        for variant, runs in times.items():
            med = statistics.median(float(np.median(r)) for r in runs)
            worst = max(float(r.max()) for r in runs)
            print(f"| {name} | {kind} | {variant} | {med:.2f} | {worst:.1f} |")


if __name__ == "__main__":
    main()
