"""The closed loops every part of ``shipgrid bench`` times, and their table.

Each loop reports its per-step solve times (and the phases of the split real-time
iteration), where its time went, the flop estimate of one step and its answer (MAPE, cost),
so that speed is never shown without the answer it bought.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np

from ..controllers.allocation import Mode
from ..controllers.base import Controller
from ..controllers.nmpc import NMPC
from ..controllers.settings import NMPCSettings
from ..controllers.solvers import SolverStrategy
from ..metrics import compute_metrics
from ..plant.grid import Grid
from ..plant.model import GridModel
from ..plant.profiles import LoadProfile
from ..simulate import simulate

T_S = 0.05
MODES = {"cs1": Mode.CENTRAL, "cs2": Mode.LOCAL}


def flop_rate(size: int = 32, batch: int = 2000, repeats: int = 5) -> float:
    """The floor's rate (flop/s): tuned small-matrix code on this machine.

    The best of ``repeats`` batched products of ``size`` × ``size`` matrices (NumPy's
    matmul over a stack, one call: no per-product overhead), 2·size³ flops each.
    """
    a = np.random.default_rng(0).standard_normal((batch, size, size))
    best = float("inf")
    for _ in range(repeats):
        tic = time.perf_counter()
        np.matmul(a, a)
        best = min(best, time.perf_counter() - tic)
    return 2.0 * size ** 3 * batch / best


def _median_ms(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.median(finite)) * 1e3 if finite else float("nan")


def closed_loop(controller: Controller, grid: Grid, profile: LoadProfile,
                t_final: float = 20.0) -> dict[str, Any]:
    """Run one closed loop and return its per-step solve times, where the time went, its answer.

    For the RTI and SQP paths also the medians of the preparation and feedback phases, the
    flop estimate of one step (``flops``) and the share of the loop's QPs that the certified
    bounds-only QP answered (``bounds_qp_pct``,
    :func:`~shipgrid.controllers.feedback.bounds_only_qp`).
    """
    solver = getattr(controller, "solver", None)
    before = dict(getattr(solver, "qp_counts", {}))
    tic = time.perf_counter()
    r = simulate(grid, controller, profile, t_final=t_final, t_s=T_S)
    wall = time.perf_counter() - tic
    m = compute_metrics(r, profile.breakpoints(0.0, t_final))
    clock = r.wall_time.as_dict()
    flops = getattr(solver, "flops", None)
    qps = {k: v - before[k] for k, v in getattr(solver, "qp_counts", {}).items()}
    return {"median_ms": m["solve_time_ms"]["median"], "p95_ms": m["solve_time_ms"]["p95"],
            "max_ms": m["solve_time_ms"]["max"], "iterations_mean": m["iterations"]["mean"],
            "prepare_median_ms": _median_ms([s.prepare_time for s in r.stats]),
            "feedback_median_ms": _median_ms([s.feedback_time for s in r.stats]),
            "flops": sum(flops.values()) if flops else None,
            "bounds_qp_pct": 100.0 * qps["bounds"] / max(1, sum(qps.values())) if qps else None,
            "failures": m["solver_failures"], "voltage_mape_pct": m["voltage_mape_pct"],
            "operating_cost": m["operating_cost"], "loop_wall_s": wall,
            "plant_ms_per_step": clock["plant"] / max(1, len(r.u)) * 1e3,
            "condensing": getattr(getattr(controller, "solver_record", None), "condensing", None),
            "complete": r.complete}


K = TypeVar("K")


def alternated(controllers: Mapping[K, Controller], grid: Grid, profile: LoadProfile,
               t_final: float, repeats: int, progress: Callable[[K, int], None]
               ) -> dict[K, list[dict[str, Any]]]:
    """The closed loops of several controllers, alternated ``repeats`` times in one process.

    So that every variant sees the same machine: each round runs every controller once, and
    ``progress(key, round)`` is called before each loop. Returns each controller's
    :func:`closed_loop` results, one per round.
    """
    runs: dict[K, list[dict[str, Any]]] = {key: [] for key in controllers}
    for k in range(repeats):
        for key, controller in controllers.items():
            progress(key, k)
            runs[key].append(closed_loop(controller, grid, profile, t_final))
    return runs


def counted(progress: Callable[[str], None], label: str, repeats: int
            ) -> Callable[[object, int], None]:
    """``progress`` as :func:`alternated` calls it: ``"<label> <key> (<round>/<repeats>)"``."""
    def report(key: object, k: int) -> None:
        progress(f"{label} {key} ({k + 1}/{repeats})")
    return report


def nmpc(grid: Grid, settings: NMPCSettings, mode: Mode, strategy: SolverStrategy
          ) -> tuple[NMPC, float]:
    """The NMPC of ``grid`` by ``strategy``, built (and compiled), and its build time (s)."""
    c = NMPC(GridModel(grid), settings, T_S, mode, strategy=strategy)
    tic = time.perf_counter()
    _ = c.solver  # build (and compile) outside the timed loop
    return c, time.perf_counter() - tic


def compare_to_ipopt(rows: list[dict]) -> None:
    """Add each row's deviation from the IPOPT row of its case, and its speed-up on do-mpc."""
    for case in dict.fromkeys(r["case"] for r in rows):
        ref = next((r for r in rows if r["case"] == case and r["solver"] == "ipopt"), None)
        dompc = next((r for r in rows if r["case"] == "cs1" and r["solver"] == "do-mpc"), None)
        for r in rows:
            if r["case"] != case:
                continue
            if ref is not None:
                r["mape_vs_ipopt_pct"] = _rel(r["voltage_mape_pct"], ref["voltage_mape_pct"])
                r["cost_vs_ipopt_pct"] = _rel(r["operating_cost"], ref["operating_cost"])
            if dompc is not None:
                r["speedup_vs_dompc_cs1"] = dompc["median_ms"] / r["median_ms"]


def _rel(a: float, b: float) -> float:
    return (a / b - 1.0) * 100.0 if b else float("nan")


def solver_table(rows: list[dict], rate: float | None) -> list[str]:
    """The markdown table of closed-loop rows (one solver path and case each).

    With the phases of the split paths and, given the floor's ``rate`` (flop/s), the flop
    estimate of one step and the median's ratio to the floor's time for it.
    """
    out = ["| case | solver | median ms | p95 ms | max ms | prepare ms | feedback ms | iters | "
           "fails | MAPE % | cost | ΔMAPE vs IPOPT % | Δcost vs IPOPT % | speed-up vs do-mpc "
           "CS-I | kflop | × floor | bounds-only QPs % | plant ms/step | build s |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        asked = r.get("requested", r["solver"])
        name = r["solver"] if asked == r["solver"] else f"{r['solver']} (for {asked})"
        if r.get("condensing"):
            name += f", {r['condensing']}"
        flops = r.get("flops")
        floor = (f"{flops / 1e3:.0f} | {r['median_ms'] / (flops / rate * 1e3):.0f}×"
                 if flops and rate else "– | –")
        out.append(
            f"| {r['case']} | {name} | {r['median_ms']:.3f} | {r['p95_ms']:.3f} | "
            f"{r['max_ms']:.3f} | {_opt(r.get('prepare_median_ms'))} | "
            f"{_opt(r.get('feedback_median_ms'))} | {r['iterations_mean']:.1f} | "
            f"{r['failures']} | {r['voltage_mape_pct']:.5f} | {r['operating_cost']:.6g} | "
            f"{r.get('mape_vs_ipopt_pct', float('nan')):+.4f} | "
            f"{r.get('cost_vs_ipopt_pct', float('nan')):+.5f} | "
            f"{_times(r.get('speedup_vs_dompc_cs1'))} | {floor} | "
            f"{_pct(r.get('bounds_qp_pct'))} | {_opt(r.get('plant_ms_per_step'))} | "
            f"{r['build_s']:.2f} |")
    return [*out, ""]


def _times(value: float | None) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.1f}×"


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{value:.0f}"


def _opt(value: float | None) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.3f}"
