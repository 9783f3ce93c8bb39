"""Where the plant's time goes on a large ship, and what the tolerances buy (docs/tolerances.md).

Run from the repository root::

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src python benchmarks/plant_large_ship.py [ZONES]

On the zonal ship of ``ZONES`` zones (default 16: 32 buses, 130 states, integrated by CVODES
throughout), two closed loops are recorded segment by segment (``bench.plant.
recorded_segments``): droop for 20 s (the scale bench's plant series) and CS-II decomposed
by zone for 6 s (its set-points change at every sample). Each recording is replayed by
CVODES at the default tolerances and at looser pairs inside the accepted ranges, alternated
twice in one process (the best of the two is printed), against a replay at rtol 1e-12,
atol 1e-10: ms per sample, and the largest difference at the end of a sample (bus voltage
V, any state) and on the output grid (V).

It also prints the least-damped oscillatory modes of the plant's Jacobian at the droop
loop's state at 15 s: the cable and bus-capacitor modes whose ringing, excited by every
load step and every new set-point, CVODES resolves to rtol·|V|.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import casadi as ca
import numpy as np

from shipgrid.bench.plant import Segment, recorded_segments, replay
from shipgrid.controllers.settings import Decomposition
from shipgrid.errors import ConfigError
from shipgrid.plant.model import GridModel
from shipgrid.plant.zonal import MAX_ZONES
from shipgrid.scenario import Scenario, zonal_scenario
from shipgrid.settings import PlantMethod, SimulationSettings
from shipgrid.studies.run import run_scenario

PAIRS = ((1e-10, 1e-8), (1e-10, 1e-6), (1e-10, 1e-5), (1e-9, 1e-5), (1e-8, 1e-5))
"""(rtol, atol): the defaults first, then looser pairs inside the accepted ranges."""
REFERENCE = (1e-12, 1e-10)
"""The replay the others are measured against (as ``shipgrid bench --parts plant``'s)."""

Calls = list[tuple[GridModel, Segment]]


def record(ship: Scenario, controller: str, t_final: float) -> Calls:
    """The segments of one closed loop on ``ship`` (decomposed by zone), with its model."""
    sc = replace(ship, simulation=replace(ship.simulation, t_final=t_final))
    sc = sc.with_controller(controller)
    sc = replace(sc, nmpc=replace(sc.nmpc, decomposition=Decomposition.ZONES))
    with recorded_segments() as calls:
        run_scenario(sc)
    return calls


def settings(rtol: float, atol: float) -> SimulationSettings:
    """CVODES throughout at ``rtol``, ``atol``."""
    return SimulationSettings(rtol=rtol, atol=atol, integrator=PlantMethod.CVODES)


def compare(name: str, calls: Calls) -> None:
    """The table of :data:`PAIRS` against :data:`REFERENCE` on the recorded ``calls``."""
    model = calls[0][0]
    buses = model.bus_slice
    _, ref, _ = replay(calls, settings(*REFERENCE))
    best = {pair: np.inf for pair in PAIRS}
    states = {}
    for _ in range(2):
        for pair in PAIRS:
            per, states[pair], _ = replay(calls, settings(*pair))
            best[pair] = min(best[pair], per)
    print(f"\n{name}: {len(calls)} samples, {model.nx} states")
    print("| rtol | atol | ms per sample | sample end, V | sample end, any state | grid, V |")
    print("|---|---|---|---|---|---|")
    for pair in PAIRS:
        pairs = list(zip(states[pair], ref, strict=True))
        end_v = max(np.abs(s[-1, buses] - r[-1, buses]).max() for s, r in pairs)
        end_x = max(np.abs(s[-1] - r[-1]).max() for s, r in pairs)
        grid_v = max(np.abs(s[:, buses] - r[:, buses]).max() for s, r in pairs)
        print(f"| {pair[0]:.0e} | {pair[1]:.0e} | {1e3 * best[pair]:.2f} | {end_v:.1e} | "
              f"{end_x:.1e} | {grid_v:.1e} |")


def modes(calls: Calls, at: int) -> None:
    """The least-damped oscillatory modes of the plant at the start of segment ``at``."""
    model: GridModel = calls[0][0]
    x0, u, d0 = calls[at][1][:3]
    x = ca.SX.sym("x", model.nx)
    jac = np.array(ca.Function("j", [x], [ca.jacobian(model.plant_rhs(x, u, d0), x)])(x0))
    ev = np.linalg.eigvals(jac)
    osc = ev[ev.imag > 1.0]
    q = np.abs(osc) / (2.0 * np.abs(osc.real))
    print(f"\nleast-damped oscillatory modes at sample {at} (decay 1/s, frequency Hz, Q):")
    for k in np.argsort(-q)[:4]:
        print(f"  {osc[k].real:8.2f}  {osc[k].imag / (2 * np.pi):8.1f}  {q[k]:6.1f}")
    print(f"  fastest |λ| {np.abs(ev).max():.0f} 1/s")


def main() -> None:
    """Both recordings, the modes and the two tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("zones", nargs="?", type=int, default=16,
                        metavar="ZONES",
                        help=f"zones of the zonal ship, 1 to {MAX_ZONES} (default 16)")
    zones = parser.parse_args().zones
    try:
        ship = zonal_scenario(zones)
    except ConfigError as err:  # its size, refused by the ship's own check
        parser.error(str(err))
    droop = record(ship, "primary", 20.0)
    modes(droop, 300)
    compare(f"droop, {zones} zones", droop)
    compare(f"CS-II by zone, {zones} zones", record(ship, "nmpc-local", 6.0))


if __name__ == "__main__":
    main()
