"""Where CVODES overtakes the compiled explicit steps: the plant's time by the ship's size.

Run from the repository root::

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src python benchmarks/plant_crossover.py \
        CONTROLLER SECONDS SHIP...

Each SHIP (a built-in scenario's name, or a number N: the zonal ship of N zones) is run for
SECONDS under CONTROLLER three ways, twice each alternated in this process, and the best of
each printed as the plant's ms per sample: the compiled DOP853 steps (``auto``, allowed here
at every size: ``integration.EXPLICIT_MAX_STATES`` is lifted for the script), and CVODES for
every segment by Adams–Moulton and by BDF. A ship's first explicit run compiles its steps
(booked under ``compile``, not as plant time). ``integration.EXPLICIT_MAX_STATES`` is set
from these tables (docs/tolerances.md, "The two integrators").
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from typing import Any

from shipgrid import integration
from shipgrid.errors import ShipgridError
from shipgrid.plant.model import GridModel
from shipgrid.scenario import Scenario, load_scenario, zonal_scenario
from shipgrid.settings import Multistep, PlantMethod
from shipgrid.studies.run import run_scenario

WAYS: dict[str, dict[str, Any]] = {"dop853": {"integrator": PlantMethod.AUTO},
        "adams": {"integrator": PlantMethod.CVODES, "multistep": Multistep.ADAMS},
        "bdf": {"integrator": PlantMethod.CVODES, "multistep": Multistep.BDF}}
"""The three ways each ship is integrated, as settings of ``simulation``."""


def ship(name: str) -> Scenario:
    """A built-in scenario, or the zonal ship of ``name`` zones."""
    return zonal_scenario(int(name)) if name.isdigit() else load_scenario(name)


def main() -> None:
    """Every ship, the three ways alternated twice."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("controller")
    parser.add_argument("seconds", type=float)
    parser.add_argument("ships", nargs="+", metavar="SHIP")
    args = parser.parse_args()
    try:
        ships = {name: ship(name).with_controller(args.controller) for name in args.ships}
    except ShipgridError as err:  # a ship or controller the scenario refuses
        parser.error(str(err))
    integration.EXPLICIT_MAX_STATES = 10**6
    print(f"{args.controller}, {args.seconds:g} s; the plant's ms per sample, best of two")
    print("| ship | states | compiled DOP853 | CVODES Adams | CVODES BDF |")
    print("|---|---|---|---|---|")
    for name, base in ships.items():
        best = dict.fromkeys(WAYS, math.inf)
        for _ in range(2):
            for way, settings in WAYS.items():
                sc = replace(base, simulation=replace(base.simulation, t_final=args.seconds,
                                                      **settings))
                run = run_scenario(sc)
                used = run.metrics["plant_integrator"]
                if way == "dop853" and used["reason"] is not None:  # no compiled steps here
                    raise SystemExit(f"{name}: the explicit steps were not used: "
                                     f"{used['reason']}")
                ms = run.result.wall_time.as_dict()["plant"] / len(run.result.u) * 1e3
                best[way] = min(best[way], ms)
        print(f"| {name} | {GridModel(base.grid).nx} | {best['dop853']:.2f} | "
              f"{best['adams']:.2f} | {best['bdf']:.2f} |", flush=True)


if __name__ == "__main__":
    main()
