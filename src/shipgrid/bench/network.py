"""The zonal network in ``shipgrid bench`` (``--parts network``): the `two-zone` ship.

CS-I and CS-II on the `two-zone` scenario (four buses, four lines, 16 states) by ``sqp``
(what the default path runs on a first run, nothing compiled), ``sqp-codegen`` (which
compiles the stage function that the default path then loads from the cache), the default
path, the compiled real-time iteration, the converged SQP with the symbolic condensing
(side by side with the structured one that the others use on a network) and the IPOPT
reference, each closed loop with its answer beside its speed; and CS-I against the horizon
on the structure-exploiting path (fatrop's Riccati recursion over the stages), whose cost
should grow linearly in N_p.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from ..controllers.allocation import Mode
from ..controllers.settings import Condensing, NMPCSettings
from ..controllers.solvers import (
    LINEAR_STRATEGY,
    RTI,
    GaussNewtonSQP,
    Ipopt,
    SolverStrategy,
    chosen_strategy,
)
from ..scenario import load_scenario
from .loops import MODES, closed_loop, compare_to_ipopt, nmpc, solver_table

SCENARIO = "two-zone"
RTI_COMPILED = replace(RTI, compiled=True)
"""The real-time iteration the network rows time: its stage function compiled (seconds)."""


def _row(settings: NMPCSettings, mode: Mode, path: SolverStrategy) -> dict[str, Any]:
    sc = load_scenario(SCENARIO)
    c, build = nmpc(sc.grid, settings, mode, path)
    return {"solver": c.solver_record.used, "requested": path.name, "build_s": build,
            **closed_loop(c, sc.grid, sc.profile, sc.simulation.t_final)}


def bench_network(horizons: Sequence[int], progress: Callable[[str], None]) -> dict[str, Any]:
    """The `two-zone` rows: ``solvers`` (per case and path) and ``horizon`` (CS-I, N_p)."""
    base = load_scenario(SCENARIO).nmpc
    default = chosen_strategy(base)
    rows = []
    symbolic = GaussNewtonSQP(condensing=Condensing.SYMBOLIC)  # what the network had before
    # sqp first: the default path of a first run, with nothing compiled; then sqp-codegen,
    # which compiles the stage function whose cached build auto then loads
    plain, compiled, rti = GaussNewtonSQP(), GaussNewtonSQP(compiled=True), RTI_COMPILED
    for case, mode in MODES.items():
        for path in (plain, compiled, default, rti, symbolic, Ipopt()):
            progress(f"network: {case} {path.name}")
            rows.append({"case": case, **_row(base, mode, path)})
    compare_to_ipopt(rows)
    sweep: list[dict[str, Any]] = []
    for n in horizons:
        progress(f"network: horizon {LINEAR_STRATEGY.name}, N_p = {n}")
        row = {"horizon": n, **_row(replace(base, horizon=n), Mode.CENTRAL, LINEAR_STRATEGY)}
        row["ratio_to_first"] = row["median_ms"] / (sweep[0]["median_ms"] if sweep
                                                    else row["median_ms"])
        row["per_stage_ratio"] = row["ratio_to_first"] * horizons[0] / n
        sweep.append(row)
    return {"scenario": SCENARIO, "default_solver": default.name, "solvers": rows,
            "horizon": sweep}


def network_markdown(res: dict[str, Any], rate: float | None) -> list[str]:
    """The `two-zone` tables."""
    out = [f"### The `{res['scenario']}` network (4 buses, 4 lines, 16 states; 400 steps)", "",
           *solver_table(res["solvers"], rate),
           "CS-I against the horizon, the structure-exploiting path (time per stage relative to "
           "the shortest horizon: 1.00 is linear):", "",
           "| solver | N_p | median ms | p95 ms | max ms | ratio to the shortest | "
           "per-stage ratio | MAPE % |", "|---|---|---|---|---|---|---|---|"]
    out += [f"| {r['solver']} | {r['horizon']} | {r['median_ms']:.3f} | {r['p95_ms']:.3f} | "
            f"{r['max_ms']:.3f} | {r['ratio_to_first']:.2f} | {r['per_stage_ratio']:.2f} | "
            f"{r['voltage_mape_pct']:.5f} |" for r in res["horizon"]]
    return [*out, ""]


def network_goals(res: dict[str, Any]) -> list[tuple[str, str, bool | None]]:
    """The goals of the network rows: converged CS-II, the RTI, the worst step, linearity."""
    rows, t_s_ms = res["solvers"], 1e3 * load_scenario(SCENARIO).simulation.t_s
    out: list[tuple[str, str, bool | None]] = []
    conv = [r for r in rows if r["requested"] == res["default_solver"]]
    cs2 = next((r for r in conv if r["case"] == "cs2"), None)
    if cs2:
        out.append(("two-zone CS-II converged (default path): median ≤ 5 ms",
                    f"{cs2['median_ms']:.3f} ms ({cs2['solver']})", cs2["median_ms"] <= 5.0))
    for r in (r for r in rows if r["requested"] == RTI_COMPILED.name):
        name = "CS-I" if r["case"] == "cs1" else "CS-II"
        out.append((f"two-zone {name} real-time iteration: median ≤ 1 ms",
                    f"{r['median_ms']:.3f} ms", r["median_ms"] <= 1.0))
    fast = [r for r in rows if r["requested"] in (res["default_solver"], RTI_COMPILED.name)]
    if fast:
        worst = max(r["max_ms"] for r in fast)
        out.append(("two-zone worst step ≤ t_s (default path and RTI)", f"{worst:.2f} ms",
                    worst <= t_s_ms))
    sweep = res["horizon"]
    if sweep and sweep[-1]["horizon"] >= 50:
        per = sweep[-1]["per_stage_ratio"]
        out.append((f"two-zone cost linear in N_p up to {sweep[-1]['horizon']} "
                    f"({sweep[-1]['solver']}): per-stage ratio ≤ 1.5", f"{per:.2f}", per <= 1.5))
    return out
