"""The two condensings side by side in ``shipgrid bench`` (``--parts condensing``).

The paper's CS-I and CS-II by ``sqp``, ``sqp-codegen`` and ``rti-codegen``, each once with the
symbolic condensing and once condensed by stage blocks, the closed loops alternated
``repeats`` times in one process so that both see the same machine; the median of the runs'
medians per path. It is the evidence for ``auto`` keeping the symbolic condensing on one bus
(the network part has the same comparison on `two-zone`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..controllers.settings import Condensing
from ..controllers.solvers import RTI, GaussNewtonSQP
from ..scenario import load_scenario
from .loops import MODES, alternated, counted, nmpc

PATHS = (GaussNewtonSQP(), GaussNewtonSQP(compiled=True), replace(RTI, compiled=True))
"""The SQP paths timed with either condensing."""


def bench_condensing(repeats: int, progress: Callable[[str], None]) -> list[dict[str, Any]]:
    """One row per case and path: the symbolic and the structured median (ms), alternated."""
    sc = load_scenario("paper")
    rows = []
    for case, mode in MODES.items():
        for path in PATHS:
            built = {c: nmpc(sc.grid, sc.nmpc, mode, replace(path, condensing=c))[0]
                     for c in (Condensing.SYMBOLIC, Condensing.STRUCTURED)}
            label = f"condensing: {case} {path.name}"
            runs = alternated(built, sc.grid, sc.profile, sc.simulation.t_final, repeats,
                              counted(progress, label, repeats))
            medians = {c: [r["median_ms"] for r in v] for c, v in runs.items()}
            rows.append({"case": case, "solver": path.name, "runs": repeats,
                         **{f"{c.value}_ms": float(np.median(v)) for c, v in medians.items()},
                         **{f"{c.value}_runs_ms": v for c, v in medians.items()}})
    return rows


def condensing_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The table: per case and path, the symbolic and the structured median."""
    out = ["### The two condensings on `paper` (400 steps; median of the alternated runs' "
           "medians, ms)", "", "| case | solver | runs | symbolic ms | structured ms |",
           "|---|---|---|---|---|"]
    out += [f"| {r['case']} | {r['solver']} | {r['runs']} | {r['symbolic_ms']:.3f} | "
            f"{r['structured_ms']:.3f} |" for r in rows]
    return [*out, ""]
