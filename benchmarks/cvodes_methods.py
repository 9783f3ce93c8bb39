"""CVODES' two linear multistep methods side by side on the built-in and zonal ships.

Run from the repository root::

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src python benchmarks/cvodes_methods.py \
        [SHIP:CONTROLLER:SECONDS ...]

Each case is run with CVODES for every segment (``simulation.integrator = "cvodes"``) at the
default tolerances, by Adams–Moulton and by BDF (``simulation.multistep``), alternated twice
in this process (the best of each printed), and once by BDF at rtol 1e-12, atol 1e-10 as the
reference. For each it prints the plant's ms per sample, the largest difference from the
reference at the samples (bus voltages in V, any state in V or A), and the MAPE and the
operating cost. A ship is a built-in scenario's name or ``zonalN`` (the zonal ship of N zones).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from shipgrid.errors import ShipgridError
from shipgrid.plant.model import GridModel
from shipgrid.scenario import Scenario, load_scenario, zonal_scenario
from shipgrid.settings import Multistep, PlantMethod
from shipgrid.studies.run import run_scenario

CASES = ("paper:primary:20", "paper:nmpc-local:20", "stress:primary:10",
         "paper-limits:nmpc-local:20", "paper-sg-trip:nmpc-central:20",
         "two-zone:nmpc-local:20", "two-zone-split:nmpc-local:20", "four-zone:nmpc-local:20",
         "four-zone-split:pi-local:20", "zonal16:primary:20", "zonal16:nmpc-local:6")
"""The cases run when none is named."""


def scenario(ship: str, controller: str, seconds: float) -> Scenario:
    """The case's scenario, CVODES for every segment."""
    sc = zonal_scenario(int(ship[5:])) if ship.startswith("zonal") else load_scenario(ship)
    sc = sc.with_controller(controller)
    return replace(sc, simulation=replace(sc.simulation, t_final=seconds,
                                          integrator=PlantMethod.CVODES))


def main() -> None:
    """Every case: the reference, then each method twice, alternated."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", default=list(CASES),
                        metavar="SHIP:CONTROLLER:SECONDS")
    for case in parser.parse_args().cases:
        try:
            ship, controller, seconds = case.split(":")
            base = scenario(ship, controller, float(seconds))
        except ShipgridError as refused:  # a ship, controller or length the scenario refuses
            parser.error(f"{case}: {refused}")
        except ValueError:
            parser.error(f"a case reads SHIP:CONTROLLER:SECONDS, got {case!r}")
        sim = base.simulation
        ref = run_scenario(replace(base, simulation=replace(
            sim, rtol=1e-12, atol=1e-10, multistep=Multistep.BDF))).result.x
        buses = GridModel(base.grid).bus_slice
        best: dict[Multistep, float] = {}
        print(f"{case}: {len(ref) - 1} samples")
        for method in (Multistep.ADAMS, Multistep.BDF) * 2:
            run = run_scenario(replace(base, simulation=replace(sim, multistep=method)))
            r = run.result
            ms = r.wall_time.as_dict()["plant"] / len(r.u) * 1e3
            best[method] = min(best.get(method, np.inf), ms)
            err = np.abs(r.x - ref)
            print(f"  {method.value:5s} {ms:7.2f} ms/sample, "
                  f"max |ΔV_b| {err[:, buses].max():.1e} V,"
                  f" max |Δx| {err.max():.1e}, MAPE {run.metrics['voltage_mape_pct']:.9f} %,"
                  f" cost {run.metrics['operating_cost']:.9g}, {run.status.value}")
        print(f"  best: adams {best[Multistep.ADAMS]:.2f}, bdf {best[Multistep.BDF]:.2f} ms/sample,"
              f" bdf / adams {best[Multistep.BDF] / best[Multistep.ADAMS]:.2f}", flush=True)


if __name__ == "__main__":
    main()
