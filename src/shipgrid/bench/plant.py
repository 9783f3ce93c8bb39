"""The plant's two integrators side by side on recorded closed loops (``--parts plant``).

Each scenario's CS-I closed loop (the default NMPC path) is run once under CVODES, and every
segment the loop integrated (its start state, input, affine load and output grid) is
recorded. The segments are then replayed, each from its recorded start state, by the
compiled DOP853 steps (``auto``) and by CVODES alone, alternated ``repeats`` times in one
process; the figure is the median replay's time per sample. Each is compared with a replay
by CVODES' BDF at rtol 1e-12, atol 1e-10 (the largest difference on the output grid, V and
A; a method other than the default Adams–Moulton) and counts the segments CVODES finished
under ``auto``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..integration import PlantIntegrator
from ..plant.model import GridModel
from ..scenario import load_scenario
from ..settings import Multistep, PlantMethod, SimulationSettings
from ..studies.run import run_scenario

SCENARIOS = ("paper", "paper-limits", "two-zone")
"""The scenarios whose CS-I closed loops are replayed."""
REFERENCE = SimulationSettings(rtol=1e-12, atol=1e-10, integrator=PlantMethod.CVODES,
                               multistep=Multistep.BDF)
"""The replay the others are measured against."""

Segment = tuple[FloatArray, FloatArray, FloatArray, FloatArray, float, tuple[float, ...]]


@contextmanager
def recorded_segments() -> Iterator[list[tuple[GridModel, Segment]]]:
    """Every :meth:`PlantIntegrator.segment` call made inside the block, with its model."""
    calls: list[tuple[GridModel, Segment]] = []
    original = PlantIntegrator.segment

    def record(self: PlantIntegrator, *args: Any) -> tuple[FloatArray, FloatArray]:
        calls.append((self.model, tuple(np.copy(a) if isinstance(a, np.ndarray) else a
                                        for a in args)))  # type: ignore[arg-type]
        return original(self, *args)

    PlantIntegrator.segment = record  # type: ignore[method-assign, assignment]
    try:
        yield calls
    finally:
        PlantIntegrator.segment = original  # type: ignore[method-assign]


def replay(calls: list[tuple[GridModel, Segment]], settings: SimulationSettings
           ) -> tuple[float, list[FloatArray], PlantIntegrator]:
    """The recorded segments integrated again (s per segment, the states, the integrator).

    The integrators are built (and compiled) before the clock starts.
    """
    plants = {m: PlantIntegrator(m, settings) for m, _ in calls}
    states = []
    tic = time.perf_counter()
    for m, seg in calls:
        states.append(plants[m].segment(*seg)[0])
    elapsed = time.perf_counter() - tic
    return elapsed / len(calls), states, next(iter(plants.values()))


def bench_plant(repeats: int, progress: Callable[[str], None]) -> list[dict[str, Any]]:
    """One row per scenario and integrator: ms per segment, error against the reference."""
    rows = []
    for name in SCENARIOS:
        sc = load_scenario(name).with_controller("nmpc-central")
        sc = replace(sc, simulation=replace(sc.simulation, integrator=PlantMethod.CVODES))
        progress(f"plant: {name} (recording the closed loop)")
        with recorded_segments() as calls:
            run_scenario(sc)
        _, ref, _ = replay(calls, REFERENCE)
        nx = calls[0][0].nx
        times: dict[PlantMethod, list[float]] = {m: [] for m in PlantMethod}
        last: dict[PlantMethod, tuple[list[FloatArray], PlantIntegrator]] = {}
        for k in range(repeats):
            for method in PlantMethod:
                progress(f"plant: {name} {method.value} ({k + 1}/{repeats})")
                per, states, plant = replay(calls, SimulationSettings(integrator=method))
                times[method].append(per)
                last[method] = (states, plant)
        for method in PlantMethod:
            states, plant = last[method]
            diff = np.abs(np.concatenate(states) - np.concatenate(ref)).reshape(-1, nx)
            rows.append({"scenario": name, "method": method.value, "used": plant.method,
                         "segments": len(calls), "runs": repeats,
                         "ms_per_segment": float(np.median(times[method])) * 1e3,
                         "runs_ms": [t * 1e3 for t in times[method]],
                         "error_V": float(diff[:, 0].max()),
                         "error_A": float(diff[:, 1:].max()) if nx > 1 else 0.0,
                         "cvodes_segments": plant.counts.cvodes if method is PlantMethod.AUTO
                         else len(calls)})
    return rows


def plant_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The table: per scenario, both integrators side by side."""
    out = ["### The plant's integrators on the recorded CS-I closed loops (median replay, ms "
           "per segment; errors against CVODES BDF at rtol 1e-12, atol 1e-10 on the output grid)",
           "", "| scenario | integrator | ran as | segments | ms per segment | ratio to CVODES "
           "| error V | error A | segments CVODES finished |",
           "|---|---|---|---|---|---|---|---|---|"]
    base = {r["scenario"]: r["ms_per_segment"] for r in rows if r["method"] == "cvodes"}
    for r in rows:
        out.append(f"| {r['scenario']} | {r['method']} | {r['used']} | {r['segments']} | "
                   f"{r['ms_per_segment']:.3f} | {r['ms_per_segment'] / base[r['scenario']]:.2f}"
                   f" | {r['error_V']:.1e} | {r['error_A']:.1e} | {r['cvodes_segments']} |")
    return [*out, ""]


def plant_goal(rows: list[dict[str, Any]]) -> list[tuple[str, str, bool | None]]:
    """The plant's goal on the `paper` replay, by the default integrator.

    One sample within 0.05 V / 0.5 A of the reference at ≤ 0.3 ms.
    """
    r = next((r for r in rows if r["scenario"] == "paper" and r["method"] == "auto"), None)
    if r is None:
        return []
    return [("plant: one `paper` sample within 0.05 V / 0.5 A of the reference at ≤ 0.3 ms "
             "(replayed)", f"{r['ms_per_segment']:.3f} ms, {r['error_V']:.1e} V, "
             f"{r['error_A']:.1e} A ({r['used']})",
             r["ms_per_segment"] <= 0.3 and r["error_V"] <= 0.05 and r["error_A"] <= 0.5)]
