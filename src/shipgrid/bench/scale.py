"""Cost against the ship's size in ``shipgrid bench`` (``--parts scale``): the notional zonal ship.

The zonal ship of :func:`~shipgrid.scenario.zonal_scenario` at 1, 2, 4, 8 and 16 zones (2 to
32 buses; the same installed power and loads at every size, spread over a longer network),
each row a closed loop in a fresh process (so that its peak memory is its own): the plant
under droop (ms per sample), CS-I and CS-II by the default path (converged), the real-time
iteration of CS-II (compiled), and do-mpc's CS-I as the peer. Each row says what its build
and its compilations cost, which are never booked as run time (``wall_time_s.build`` and
``.compile``), and carries its answer (MAPE, cost, overruns) beside its speed.

The cost of each series is fitted as c · buses^k by least squares on log–log axes, from 4
buses up (the smallest ship is below the sizes where the network's cost shows); the figure
(``scale.png``) draws every series with its fitted exponent.
"""

from __future__ import annotations

import math
import multiprocessing
import resource
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

ZONES = (1, 2, 4, 8, 16)
"""The ship sizes of the part (zones; two buses a zone)."""

SERIES = ("plant", "cs1", "cs2", "rti", "cs1-zones", "cs2-zones", "rti-zones", "do-mpc")
"""The rows of one size: the plant under droop, CS-I and CS-II by the default path, the
real-time iteration of CS-II (compiled), the three decomposed by zone
(``nmpc.decomposition = "zones"``), and do-mpc's CS-I."""

DOMPC_MAX_ZONES = 8
"""do-mpc's CS-I is timed up to this size (16 buses): beyond, its loop alone takes minutes."""

DOMPC_OPTIONS = {"ipopt.hessian_approximation": "limited-memory"}
"""do-mpc's IPOPT on the zonal ships: its Hessian by L-BFGS. With the exact Hessian of the
Lagrangian (the constant-power loads' curvature in it) IPOPT regularises its steps to a crawl
and stops at its iteration limit on every step from 4 buses (benchmarks/RESULTS.md); with
L-BFGS it converges, to shipgrid's optimum (4 buses, CS-I: δV within 3e-4 V)."""

DOMPC_T_FINAL = 0.5
"""do-mpc's runs are this long (s, 10 steps): its steps take hundreds of ms to seconds on
the networks (IPOPT often runs to its iteration limit there: the row counts the fallbacks),
and its per-step median needs no more."""

FIT_FROM_BUSES = 4
"""The fitted exponents use the sizes from this many buses up."""


def _measure(zones: int, series: str, t_final: float) -> dict[str, Any]:
    """One row in this (fresh) process: the closed loop of ``series`` on the ``zones`` ship."""
    from ..controllers.allocation import Mode
    from ..controllers.settings import Decomposition, SolverName
    from ..metrics import compute_metrics
    from ..plant.model import GridModel
    from ..scenario import zonal_scenario
    from ..settings import ControllerKind
    from ..studies.run import run_scenario

    sc = zonal_scenario(zones)
    sc = replace(sc, simulation=replace(sc.simulation, t_final=t_final))
    row: dict[str, Any] = {"zones": zones, "buses": len(sc.grid.buses), "series": series}
    tic = time.perf_counter()
    if series == "do-mpc":
        from ..simulate import simulate
        from .dompc import DoMPCController

        ctrl = DoMPCController(GridModel(sc.grid), sc.nmpc, sc.simulation.t_s, Mode.CENTRAL,
                               DOMPC_OPTIONS)
        result = simulate(sc.grid, ctrl, sc.profile, t_final=t_final, t_s=sc.simulation.t_s)
        metrics = compute_metrics(result, sc.profile.breakpoints(0.0, t_final))
        clock, status, solver = result.wall_time.as_dict(), "–", "do-mpc (IPOPT, L-BFGS)"
    else:
        kind = (ControllerKind.PRIMARY if series == "plant" else ControllerKind.NMPC_CENTRAL
                if series.startswith("cs1") else ControllerKind.NMPC_LOCAL)
        sc = sc.with_controller(kind.value)
        if series.startswith("rti"):
            sc = replace(sc, nmpc=replace(sc.nmpc, solver=SolverName.RTI_CODEGEN))
        sc = replace(sc, nmpc=replace(sc.nmpc, decomposition=Decomposition.ZONES
                                      if series.endswith("-zones") else Decomposition.NONE))
        run = run_scenario(sc)
        result, metrics, status = run.result, run.metrics, run.status.value
        clock = result.wall_time.as_dict()
        record = metrics.get("solver")
        solver = record["used"] if isinstance(record, dict) else "droop"
    steps = max(1, len(result.u))
    times = metrics["solve_time_ms"]
    stats = result.stats
    finite = [s.solve_time for s in stats if math.isfinite(s.solve_time)]
    row.update({
        "solver": solver, "status": status, "complete": result.complete,
        "wall_s": time.perf_counter() - tic, "steps": steps,
        "build_s": clock.get("build", 0.0), "compile_s": clock.get("compile", 0.0),
        "plant_ms": clock["plant"] / steps * 1e3,
        "median_ms": times["median"], "p99_ms": float(np.percentile(finite, 99)) * 1e3
        if finite else math.nan, "max_ms": times["max"],
        "prepare_ms": _median([s.prepare_time for s in stats]),
        "feedback_ms": _median([s.feedback_time for s in stats]),
        "overruns": sum(s.solve_time > sc.simulation.t_s for s in stats),
        "fallbacks": sum(s.status.value != "ok" for s in stats),
        "iteration_limits": sum(s.solver_status == "Maximum_Iterations_Exceeded"
                                for s in stats),
        "voltage_mape_pct": metrics["voltage_mape_pct"],
        "operating_cost": metrics["operating_cost"],
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    })
    return row


def _median(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.median(finite)) * 1e3 if finite else math.nan


def _in_fresh_process(zones: int, series: str, t_final: float) -> dict[str, Any]:
    """:func:`_measure` in a process of its own (its peak memory its own); errors as a row."""
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(1) as pool:
        try:
            return pool.apply(_measure, (zones, series, t_final))
        except Exception as err:  # a failed row is reported, the part goes on
            return {"zones": zones, "buses": 2 * zones, "series": series,
                    "error": f"{type(err).__name__}: {err}"}


def fitted_exponent(buses: Sequence[float], cost: Sequence[float]) -> float:
    """The exponent k of the least-squares fit log cost = log c + k log buses (or NaN).

    NaN with fewer than two sizes of at least :data:`FIT_FROM_BUSES` buses.
    """
    pts = [(math.log(b), math.log(c)) for b, c in zip(buses, cost, strict=True)
           if b >= FIT_FROM_BUSES and c > 0 and math.isfinite(c)]
    if len(pts) < 2:
        return math.nan
    x, y = np.array(pts).T
    return float(np.polyfit(x, y, 1)[0])


def answered(row: dict[str, Any]) -> bool:
    """Whether ``row`` ran and every one of its solves returned an answer (no fallback).

    A row with failed solves times solves that ran to their iteration limit: no cost of
    solving the problem, so it is neither fitted nor drawn as one.
    """
    return "error" not in row and not row.get("fallbacks", 0)


def exponents(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """The fitted exponent of every series' cost (the plant's per sample, others per step).

    Fitted on the rows that :func:`answered` only.
    """
    out = {}
    for series in SERIES:
        mine = [r for r in rows if r["series"] == series and answered(r)]
        key = "plant_ms" if series == "plant" else "median_ms"
        out[series] = fitted_exponent([r["buses"] for r in mine], [r[key] for r in mine])
    return out


def bench_scale(zones: Sequence[int], t_final: float, with_dompc: bool,
                progress: Callable[[str], None]) -> dict[str, Any]:
    """Every row of every size, and the fitted exponents."""
    rows = []
    for z in zones:
        for series in SERIES:
            if series == "do-mpc" and (not with_dompc or z > DOMPC_MAX_ZONES):
                continue
            progress(f"scale: {z} zones ({2 * z} buses), {series}")
            rows.append(_in_fresh_process(
                z, series, min(t_final, DOMPC_T_FINAL) if series == "do-mpc" else t_final))
    return {"zones": list(zones), "t_final": t_final, "rows": rows,
            "exponents": exponents(rows)}


def _cell(value: Any, fmt: str) -> str:
    return "–" if value is None or (isinstance(value, float) and not math.isfinite(value)) \
        else format(value, fmt)


def scale_markdown(res: dict[str, Any]) -> list[str]:
    """The scale table and the fitted exponents."""
    out = [f"### Against the ship's size (the zonal ship, {res['t_final']:g} s runs, each row "
           "a fresh process)", "",
           "Times per control step (the plant's per sample), medians unless named; build and "
           "compile are the run's own clocks before t = 0 (`wall_time_s`).", "",
           "| buses | series | solver | steps | median ms | p99 ms | max ms | prepare ms | "
           "feedback ms | plant ms/sample | build s | compile s | peak MB | overruns | "
           "fallbacks | MAPE % | status |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        if "error" in r:
            out.append(f"| {r['buses']} | {r['series']} | failed: {r['error']} |"
                       + " |" * 14)
            continue
        out.append(
            f"| {r['buses']} | {r['series']} | {r['solver']} | {r['steps']} | "
            f"{_cell(r['median_ms'], '.3f')} | "
            f"{_cell(r['p99_ms'], '.3f')} | {_cell(r['max_ms'], '.3f')} | "
            f"{_cell(r['prepare_ms'], '.3f')} | {_cell(r['feedback_ms'], '.3f')} | "
            f"{r['plant_ms']:.2f} | {r['build_s']:.2f} | {r['compile_s']:.1f} | "
            f"{r['peak_mb']:.0f} | {r['overruns']} | {r['fallbacks']} | "
            f"{r['voltage_mape_pct']:.4f} | "
            f"{r['status']} |")
    fits = ", ".join(f"{k} {_cell(v, '.2f')}" for k, v in res["exponents"].items())
    return [*out, "", f"Fitted exponent k of cost ∝ buses^k from {FIT_FROM_BUSES} buses up: "
            f"{fits}.", ""]


def _measured_as(goal: str) -> tuple[str, ...]:
    """The series a goal of ``goal`` (a controller) is measured on: itself, decomposed too."""
    return (goal,) if goal == "plant" else (goal, f"{goal}-zones")


def scale_goals(res: dict[str, Any]) -> list[tuple[str, str, bool | None]]:
    """The size goals: 16 and 32 buses, the exponents, memory, the peer."""
    rows = [r for r in res["rows"] if "error" not in r]

    def at(buses: int, series: str) -> dict[str, Any] | None:
        return next((r for r in rows if r["buses"] == buses and r["series"] == series), None)

    out: list[tuple[str, str, bool | None]] = []
    for buses, goal, key, limit in ((16, "cs2", "median_ms", 5.0), (16, "cs2", "max_ms", 25.0),
                                    (16, "cs1", "median_ms", 2.0), (16, "rti", "median_ms", 1.0),
                                    (32, "cs2", "median_ms", 15.0), (32, "cs2", "max_ms", 50.0),
                                    (32, "rti", "median_ms", 3.0)):
        for series in _measured_as(goal):
            r = at(buses, series)
            if r is not None:
                what = "worst step" if key == "max_ms" else "median"
                out.append((f"{buses} buses {series} {what} ≤ {limit:g} ms",
                            f"{r[key]:.2f} ms ({r['solver']})", r[key] <= limit))
    for buses, limit in ((16, 1.0), (32, 3.0)):  # the RTI's latency beside its whole step
        for series in _measured_as("rti"):
            r = at(buses, series)
            if r is not None and math.isfinite(r["feedback_ms"]):
                out.append((f"{buses} buses {series} feedback (the latency from measurement "
                            f"to input; the goal is on the whole step) ≤ {limit:g} ms",
                            f"{r['feedback_ms']:.2f} ms", r["feedback_ms"] <= limit))
    for series in ("cs1", "cs2", "rti", "cs1-zones", "cs2-zones", "rti-zones"):
        r = at(16, series)
        if r is not None:
            out.append((f"16 buses {series}: no overrun, build ≤ 10 s",
                        f"{r['overruns']} overruns, build {r['build_s'] + r['compile_s']:.1f} s",
                        r["overruns"] == 0 and r["build_s"] + r["compile_s"] <= 10.0))
    k = res["exponents"]
    for series, limit in (*((s, 1.3) for s in SERIES if s not in ("plant", "do-mpc")),
                          ("plant", 1.2)):
        if math.isfinite(k.get(series, math.nan)):
            out.append((f"fitted exponent of {series} against buses ≤ {limit:g}",
                        f"{k[series]:.2f}", k[series] <= limit))
    plant = at(32, "plant")
    if plant is not None:
        out.append(("plant ≤ 5 ms per sample at 32 buses", f"{plant['plant_ms']:.2f} ms",
                    plant["plant_ms"] <= 5.0))
    cs2 = at(32, "cs2")
    if cs2 is not None:
        out.append(("peak memory of a 32-bus CS-II run ≤ 2 GB", f"{cs2['peak_mb']:.0f} MB",
                    cs2["peak_mb"] <= 2048.0))
    peer = at(16, "do-mpc")
    for goal_series, factor in (("cs2", 40.0), ("cs1", 100.0)):
        for series in _measured_as(goal_series):
            r = at(16, series)
            if peer is not None and r is not None:
                out.append(_peer_goal(series, factor, peer, r))
    return out


def _peer_goal(series: str, factor: float, peer: dict[str, Any], r: dict[str, Any]
               ) -> tuple[str, str, bool | None]:
    """Whether ``series`` (row ``r``) is ``factor``× faster than do-mpc's CS-I (``peer``).

    A do-mpc step that stopped at IPOPT's iteration limit would have taken longer to
    converge, so where every failed step is one of those the peer's median is a lower bound
    of its converged median and the ratio a lower bound too; a step that failed otherwise
    leaves nothing to compare.
    """
    ratio = peer["median_ms"] / r["median_ms"]
    goal = f"16 buses {series} ≥ {factor:g}× faster than do-mpc's CS-I"
    failed, limits = peer["fallbacks"], peer.get("iteration_limits", 0)
    if not failed:
        return goal, f"{ratio:.0f}×", ratio >= factor
    if limits == failed:
        return (goal, f"≥ {ratio:.0f}× (a lower bound: do-mpc's IPOPT stopped at its "
                f"iteration limit on {failed} of {peer['steps']} steps)", ratio >= factor)
    return (goal, f"{ratio:.0f}×, but do-mpc's IPOPT failed on {failed} of {peer['steps']} "
            f"steps, {failed - limits} of them before its iteration limit: not comparable",
            None)


def scale_figure(res: dict[str, Any], path: Path) -> None:
    """The log–log figure of every series' cost against the buses, with its exponent."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.0, 4.4))
    failed = False
    for series in SERIES:
        mine = [r for r in res["rows"] if r["series"] == series and "error" not in r]
        if not mine:
            continue
        key = "plant_ms" if series == "plant" else "median_ms"
        k = res["exponents"].get(series)  # None where bench.json wrote a NaN
        k = math.nan if k is None else k
        label = (f"{series} (plant ms per sample)" if series == "plant"
                 else f"{series} (median ms per step)")
        (line,) = ax.loglog([r["buses"] for r in mine], [r[key] for r in mine], "-",
                            label=f"{label}, k = {k:.2f}" if math.isfinite(k) else label)
        for r in mine:  # a row with failed solves hollow: the time of unanswered solves
            ok = answered(r)
            failed |= not ok
            ax.plot(r["buses"], r[key], "o", color=line.get_color(),
                    markerfacecolor=line.get_color() if ok else "white")
    if failed:
        ax.plot([], [], "o", color="0.3", markerfacecolor="white",
                label="hollow: failed solves (fallbacks), not fitted")
    ax.axhline(50.0, color="0.5", ls="--", lw=0.8, label="t_s = 50 ms")
    buses = sorted({r["buses"] for r in res["rows"]})
    ax.set_xticks(buses, [str(b) for b in buses])
    ax.minorticks_off()
    ax.set_xlabel("buses")
    ax.set_ylabel("wall time (ms), measured, median over the run")
    ax.set_title("Cost against the ship's size (zonal ship)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # off the data
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
