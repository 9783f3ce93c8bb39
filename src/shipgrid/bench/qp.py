"""The QP solved by its bounds first, or by qpOASES alone, side by side (``--parts qp``).

The SQP paths ``sqp-codegen`` and ``rti-codegen`` on the paper's ship, the `two-zone` network
and `paper-limits` (whose current and ramp rows bind), each once with the certified
bounds-only QP first (the default, :func:`~shipgrid.controllers.feedback.bounds_only_qp`) and once
with qpOASES on every QP (``bounds_first=False``), the closed loops alternated ``repeats``
times in one process; the median of the runs' medians, the share of QPs the bounds-only QP
answered, and both answers (MAPE, cost).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..controllers.solvers import RTI, GaussNewtonSQP
from ..scenario import load_scenario
from .loops import MODES, alternated, counted, nmpc

CASES = (("paper", "cs1"), ("paper", "cs2"), ("two-zone", "cs1"), ("two-zone", "cs2"),
         ("paper-limits", "cs1"))
"""The scenarios and cases timed."""
PATHS = (GaussNewtonSQP(compiled=True), replace(RTI, compiled=True))
"""The SQP paths timed both ways."""
VARIANTS = {"qpoases": False, "bounds": True}
"""The two ways, by name: ``bounds_first``."""


def bench_qp(repeats: int, progress: Callable[[str], None]) -> list[dict[str, Any]]:
    """One row per scenario, case and path: both ways' medians (ms), alternated."""
    rows = []
    for name, case in CASES:
        sc = load_scenario(name)
        for path in PATHS:
            built = {v: nmpc(sc.grid, sc.nmpc, MODES[case], replace(path, bounds_first=first))[0]
                     for v, first in VARIANTS.items()}
            label = f"qp: {name} {case} {path.name}"
            runs = alternated(built, sc.grid, sc.profile, sc.simulation.t_final, repeats,
                              counted(progress, label, repeats))
            row: dict[str, Any] = {"scenario": name, "case": case, "solver": path.name,
                                   "runs": repeats}
            for v, results in runs.items():
                last, medians = results[-1], [r["median_ms"] for r in results]
                row |= {f"{v}_ms": float(np.median(medians)), f"{v}_runs_ms": medians,
                        f"{v}_feedback_ms": float(np.median([r["feedback_median_ms"]
                                                             for r in results])),
                        f"{v}_bounds_qp_pct": last["bounds_qp_pct"],
                        f"{v}_mape_pct": last["voltage_mape_pct"],
                        f"{v}_cost": last["operating_cost"]}
            rows.append(row)
    return rows


def qp_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The table: per scenario, case and path, both ways side by side."""
    out = ["### The QP by its bounds first against qpOASES alone (median of the alternated "
           "runs' medians, ms)", "",
           "| scenario | case | solver | runs | qpOASES ms | bounds first ms | ratio | "
           "feedback ms (qpOASES / bounds) | bounds-only QPs % | MAPE % (qpOASES / bounds) | "
           "cost (qpOASES / bounds) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        fb = (f"{r['qpoases_feedback_ms']:.3f} / {r['bounds_feedback_ms']:.3f}"
              if np.isfinite(r["bounds_feedback_ms"]) else "–")
        out.append(f"| {r['scenario']} | {r['case']} | {r['solver']} | {r['runs']} | "
                   f"{r['qpoases_ms']:.3f} | {r['bounds_ms']:.3f} | "
                   f"{r['bounds_ms'] / r['qpoases_ms']:.2f} | {fb} | "
                   f"{r['bounds_bounds_qp_pct']:.0f} | {r['qpoases_mape_pct']:.6f} / "
                   f"{r['bounds_mape_pct']:.6f} | {r['qpoases_cost']:.7g} / "
                   f"{r['bounds_cost']:.7g} |")
    return [*out, ""]
