"""The plant's tolerances on the zonal ships, closed loop against a tight reference.

Run from the repository root::

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src python benchmarks/zonal_tolerances.py

Each closed loop (20 s, the controller's default path) runs at the default tolerances
(rtol 1e-10, atol 1e-8), at atol 1e-5 (the accepted range's upper end) and at the
reference rtol 1e-12, atol 1e-10, and prints against the reference: the largest |ΔV_b| at
the samples, ΔMAPE, the relative Δ of the operating cost, Δ``power_balance_max_W``, and the
plant's ms per sample — the criterion of docs/tolerances.md (ΔVo < 0.01 V, Δbalance < 1 W)
on ships of 8 and 32 buses.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from shipgrid.plant.model import GridModel
from shipgrid.record import Run
from shipgrid.scenario import zonal_scenario
from shipgrid.studies.run import run_scenario

CASES = ((4, "nmpc-local"), (16, "primary"), (16, "nmpc-local"))
"""(zones, controller) of each closed loop."""
TOLERANCES = {"default": (1e-10, 1e-8), "atol 1e-5": (1e-10, 1e-5),
              "reference": (1e-12, 1e-10)}


def run(zones: int, controller: str, rtol: float, atol: float) -> Run:
    """The zonal ship's closed loop at these tolerances."""
    sc = zonal_scenario(zones).with_controller(controller)
    return run_scenario(replace(sc, simulation=replace(sc.simulation, rtol=rtol, atol=atol)))


def main() -> None:
    """Every case at every tolerance pair, against the reference."""
    print("| ship | controller | tolerances | max ΔV_b at the samples, V | ΔMAPE, % | "
          "Δcost, relative | Δbalance, W | plant ms per sample | status |")
    print("|---|---|---|---|---|---|---|---|---|")
    for zones, controller in CASES:
        out = {name: run(zones, controller, *pair) for name, pair in TOLERANCES.items()}
        ref = out["reference"]
        buses = GridModel(ref.result.grid).bus_slice
        for name, r in out.items():
            dv = np.abs(r.result.x[:, buses] - ref.result.x[:, buses]).max()
            m, mr = r.metrics, ref.metrics
            plant = 1e3 * r.result.wall_time.plant / r.result.n_steps
            print(f"| {2 * zones} buses | {controller} | {name} | {dv:.1e} | "
                  f"{m['voltage_mape_pct'] - mr['voltage_mape_pct']:+.1e} | "
                  f"{m['operating_cost'] / mr['operating_cost'] - 1:+.1e} | "
                  f"{m['power_balance_max_W'] - mr['power_balance_max_W']:+.2f} | "
                  f"{plant:.2f} | {r.status.value} |")


if __name__ == "__main__":
    main()
