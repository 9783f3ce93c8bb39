"""Where CS-II decomposed by zone loses MAPE against the one problem (docs/nmpc.md §11).

Run from the repository root::

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src python benchmarks/zone_plans.py [ZONES]

On the zonal ship of ``ZONES`` zones (default 8: 16 buses), CS-II (nmpc-local) runs 20 s as
one problem and decomposed by zone. It prints both MAPEs and how much of their difference has
accumulated by each time (the mean over the buses of |V_b − V_ref| / V_ref at the samples,
summed as the MAPE sums it), then, for the decomposed run's first step, every zone's plan of
its buses' voltages at stages 1 and 3 of its horizon beside the plant's voltages at t = t_s.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import numpy as np

from shipgrid.arrays import FloatArray
from shipgrid.controllers import nmpc
from shipgrid.controllers.base import Action
from shipgrid.controllers.settings import Decomposition
from shipgrid.errors import ConfigError
from shipgrid.plant.model import GridModel
from shipgrid.plant.zonal import MAX_ZONES
from shipgrid.scenario import zonal_scenario
from shipgrid.studies.run import run_scenario

TIMES = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0)
"""The times (s) by which the accumulated MAPE difference is printed."""


@contextmanager
def first_plans() -> Iterator[list[tuple[nmpc.NMPC, FloatArray]]]:
    """Every NMPC step at t = 0 inside the block: the controller and its solution."""
    plans: list[tuple[nmpc.NMPC, FloatArray]] = []
    original = nmpc.NMPC.step

    def step(self: nmpc.NMPC, t: float, *args: Any) -> Action:
        action = original(self, t, *args)
        if t == 0.0 and action.memory.w is not None:
            plans.append((self, action.memory.w))
        return action

    nmpc.NMPC.step = step  # type: ignore[method-assign]
    try:
        yield plans
    finally:
        nmpc.NMPC.step = original  # type: ignore[method-assign]


def main() -> None:
    """The two runs, the accumulated difference and the first plans."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("zones", nargs="?", type=int, default=8,
                        metavar="ZONES",
                        help=f"zones of the zonal ship, 1 to {MAX_ZONES} (default 8)")
    try:
        base = zonal_scenario(parser.parse_args().zones).with_controller("nmpc-local")
    except ConfigError as err:  # its size, refused by the ship's own check
        parser.error(str(err))
    base = replace(base, simulation=replace(base.simulation, t_final=20.0))
    model = GridModel(base.grid)
    v_ref = base.grid.V_ref
    runs, plans = {}, []
    for dec in (Decomposition.NONE, Decomposition.ZONES):
        with first_plans() as seen:
            runs[dec] = run_scenario(replace(base, nmpc=replace(base.nmpc, decomposition=dec)))
        plans = seen if dec is Decomposition.ZONES else plans
    dev = {dec: np.abs(r.result.x[1:, model.bus_slice] - v_ref).mean(1) / v_ref * 100
           for dec, r in runs.items()}
    n = len(dev[Decomposition.NONE])
    gap = np.cumsum(dev[Decomposition.ZONES] - dev[Decomposition.NONE]) / n
    t = runs[Decomposition.NONE].result.t[1:]
    for dec, r in runs.items():
        print(f"{dec.value:5s}: MAPE {r.metrics['voltage_mape_pct']:.5f} %, "
              f"cost {r.metrics['operating_cost']:.6g}, {r.status.value}")
    print("MAPE difference (zones − one problem, %) accumulated by t:")
    for at in TIMES:
        print(f"  {at:5.2f} s: {gap[np.searchsorted(t, at, side='right') - 1]:.5f}")
    x1 = runs[Decomposition.ZONES].result.x[1]
    print("first step: each zone's planned V_b − V_ref (V) at stages 1 and 3; the plant's at t_s")
    for ctrl, w in plans:
        ocp = ctrl.ocp
        names = [b for b in ctrl.model.grid.bus_names if b in model.grid.bus_names]
        s1, s3 = (w[ocp.x_index(j)][ctrl.model.bus_slice][:len(names)] - v_ref for j in (1, 3))
        plant = [x1[model.bus_slice][model.grid.bus_names.index(b)] - v_ref for b in names]
        print(f"  {'+'.join(names):10s} plan {np.round(s1, 1)} → {np.round(s3, 1)}; "
              f"plant {np.round(plant, 1)}")


if __name__ == "__main__":
    main()
