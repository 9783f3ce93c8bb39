"""The benchmark suite behind ``shipgrid bench``.

Every timing is measured in this process, side by side, on the same machine, so that ratios
between paths are meaningful even on a shared, noisy machine; absolute numbers are not.
Speed is never reported without the answer it bought: each closed loop also reports its
voltage MAPE and operating cost, and their deviation from the IPOPT reference.
"""

from __future__ import annotations

import platform
import tempfile
import time
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from ..controllers.allocation import Mode
from ..controllers.ocp import OCP
from ..controllers.settings import NMPCSettings
from ..controllers.solvers import LINEAR_STRATEGY, PATHS, SolverStrategy, chosen_strategy
from ..plant.model import GridModel
from ..plant.paper import paper_grid
from ..plant.profiles import paper_profile
from ..version import __version__
from .loops import MODES, T_S, closed_loop, compare_to_ipopt, flop_rate, nmpc, solver_table

RTI_PATHS = tuple(sorted((n for n, s in PATHS.items() if not s.converged),
                         key=lambda n: not getattr(PATHS[n], "compiled", False)))
"""The real-time iteration paths, compiled first (the goal is judged on the first run)."""

Progress = Callable[[str], None]

PARTS = ("solvers", "horizon", "grid", "reproduce", "latency", "network", "condensing", "qp",
         "plant", "process", "scale", "reduced", "estimation")
"""The parts of the suite (``shipgrid bench --parts``)."""


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    import os

    casadi_version: str = ca.__version__  # type: ignore[attr-defined]  # not in casadi's stubs
    return {"python": platform.python_version(), "casadi": casadi_version,
            "shipgrid": __version__, "machine": platform.machine(),
            "processor": platform.processor() or "unknown", "cpus": os.cpu_count(),
            "system": platform.platform()}


def bench_solvers(paths: Sequence[SolverStrategy], with_dompc: bool, progress: Progress
                  ) -> list[dict]:
    """Every solver strategy (and do-mpc) on CS-I and CS-II of the paper scenario."""
    grid, profile = paper_grid(), paper_profile()
    rows = []
    for case, mode in MODES.items():
        for path in paths:
            progress(f"solvers: {case} {path.name}")
            c, build = nmpc(grid, NMPCSettings(), mode, path)
            rows.append({"case": case, "solver": c.solver_record.used, "requested": path.name,
                         "build_s": build, **closed_loop(c, grid, profile)})
        if with_dompc:
            from .dompc import DoMPCController

            progress(f"solvers: {case} do-mpc")
            tic = time.perf_counter()
            d = DoMPCController(GridModel(grid), NMPCSettings(), T_S, mode)
            build = time.perf_counter() - tic
            rows.append({"case": case, "solver": "do-mpc", "build_s": build,
                         **closed_loop(d, grid, profile)})
    compare_to_ipopt(rows)
    return rows


def bench_horizon(paths: Sequence[SolverStrategy], horizons: Sequence[int],
                  progress: Progress) -> list[dict]:
    """CS-I median solve time of each path against the horizon N_p (ratio to the first)."""
    grid, profile = paper_grid(), paper_profile()
    rows = []
    for path in paths:
        first = None
        for n in horizons:
            progress(f"horizon: {path.name}, N_p = {n}")
            c, build = nmpc(grid, NMPCSettings(horizon=n), Mode.CENTRAL, path)
            row = {"horizon": n, "requested": path.name, "solver": c.solver_record.used,
                   "build_s": build,
                   **closed_loop(c, grid, profile)}
            first = first or row["median_ms"]
            row["ratio_to_first"] = row["median_ms"] / first
            rows.append(row)
    return rows


def bench_grid_size(path: SolverStrategy, copies: Sequence[int], progress: Progress
                    ) -> list[dict]:
    """CS-I and CS-II median solve time with 1, 2, 4… copies of every unit (loads scaled)."""
    rows = []
    for n in copies:
        grid, profile = paper_grid().replicated(n), paper_profile().scaled(n)
        for case, mode in MODES.items():
            progress(f"grid size: {n}× {case}")
            c, build = nmpc(grid, NMPCSettings(), mode, path)
            rows.append({"copies": n, "units": len(grid.units), "nx": GridModel(grid).nx,
                         "case": case, "solver": c.solver_record.used, "build_s": build,
                         **closed_loop(c, grid, profile)})
    return rows


def bench_reproduce(progress: Progress) -> dict[str, float]:
    """Wall time of the whole ``shipgrid reproduce`` (runs, figures, tables).

    It writes into a temporary folder and runs twice, the second time with every compiled
    library cached.
    """
    from ..studies.reproduce import reproduce

    out = {}
    for label in ("first", "second"):
        progress(f"reproduce ({label})")
        with tempfile.TemporaryDirectory() as tmp:
            tic = time.perf_counter()
            reproduce(tmp)
            out[f"{label}_s"] = time.perf_counter() - tic
    return out


def run_suite(*, parts: Sequence[str], paths: Sequence[SolverStrategy] | None = None,
              with_dompc: bool = True, quick: bool = False,
              progress: Progress = lambda _m: None) -> dict[str, Any]:
    """Run the chosen parts of :data:`PARTS`.

    ``paths``: the strategies of the ``solvers`` part, by default every named one but
    ``auto`` (:data:`~shipgrid.controllers.solvers.PATHS`).
    """
    paths = list(paths or PATHS.values())
    auto = chosen_strategy(NMPCSettings())
    default = auto.resolve(OCP(GridModel(paper_grid()), NMPCSettings(), T_S, Mode.CENTRAL))
    res: dict[str, Any] = {"machine": machine(), "default_solver": default.name,
                           "flop_rate": flop_rate()}
    if "solvers" in parts:
        res["solvers"] = bench_solvers(paths, with_dompc, progress)
    if "horizon" in parts:
        res["horizon"] = bench_horizon(list(dict.fromkeys((LINEAR_STRATEGY, default))),
                                       (10, 20) if quick else (10, 20, 40, 80), progress)
    if "grid" in parts:
        res["grid_size"] = bench_grid_size(auto, (1, 2) if quick else (1, 2, 4), progress)
    if "reproduce" in parts:
        res["reproduce"] = bench_reproduce(progress)
    if "latency" in parts:
        from .latency import bench_latency

        res["latency"] = bench_latency(progress)
    if "network" in parts:
        from .network import bench_network

        res["network"] = bench_network((10, 20) if quick else (10, 20, 30, 50), progress)
    if "condensing" in parts:
        from .condensing import bench_condensing

        res["condensing"] = bench_condensing(1 if quick else 3, progress)
    if "qp" in parts:
        from .qp import bench_qp

        res["qp"] = bench_qp(1 if quick else 3, progress)
    if "plant" in parts:
        from .plant import bench_plant

        res["plant"] = bench_plant(1 if quick else 3, progress)
    if "process" in parts:
        from .process import bench_process

        res["process"] = bench_process(1 if quick else 3, progress)
    if "scale" in parts:
        from .scale import ZONES, bench_scale

        res["scale"] = bench_scale((1, 2, 4) if quick else ZONES, 2.0 if quick else 20.0,
                                   with_dompc, progress)
    if "reduced" in parts:
        from . import reduced

        res["reduced"] = reduced.bench_reduced((1, 2) if quick else reduced.ZONES,
                                       (1,) if quick else reduced.PREDICTION_ZONES,
                                       1.0 if quick else 3.0, 1 if quick else 3, progress)
    if "estimation" in parts:
        from .estimation import bench_estimation

        res["estimation"] = bench_estimation(progress, with_dompc)
    return res


def markdown(res: dict[str, Any]) -> str:
    """The results as markdown tables."""
    out = [f"Machine: {res['machine']['system']}, {res['machine']['cpus']} CPUs, Python "
           f"{res['machine']['python']}, CasADi {res['machine']['casadi']}, shipgrid "
           f"{res['machine']['shipgrid']}. Default solver path: `{res['default_solver']}`.", ""]
    if "solvers" in res:
        out += ["### Solve time per step, paper scenario (400 steps)", "",
                *solver_table(res["solvers"], res.get("flop_rate"))]
    if "horizon" in res:
        out += ["### CS-I against the horizon", "",
                "| solver | N_p | median ms | p95 ms | max ms | ratio to the shortest | "
                "MAPE % |", "|---|---|---|---|---|---|---|"]
        out += [f"| {r['solver']} | {r['horizon']} | {r['median_ms']:.3f} | {r['p95_ms']:.3f} "
                f"| {r['max_ms']:.3f} | {r['ratio_to_first']:.2f} | "
                f"{r['voltage_mape_pct']:.5f} |" for r in res["horizon"]]
        out.append("")
    if "grid_size" in res:
        out += ["### Against the grid size (every unit repeated, loads scaled)", "",
                "| copies | units | nx | case | solver | median ms | p95 ms | max ms | MAPE % |",
                "|---|---|---|---|---|---|---|---|---|"]
        out += [f"| {r['copies']} | {r['units']} | {r['nx']} | {r['case']} | {r['solver']} | "
                f"{r['median_ms']:.3f} | {r['p95_ms']:.3f} | {r['max_ms']:.3f} | "
                f"{r['voltage_mape_pct']:.5f} |" for r in res["grid_size"]]
        out.append("")
    if "reproduce" in res:
        rp = res["reproduce"]
        out += ["### `shipgrid reproduce`, whole job (runs, figures, tables)", "",
                f"first run {rp['first_s']:.1f} s (compiled libraries may be built), second "
                f"run {rp['second_s']:.1f} s", ""]
    if "latency" in res:
        from .latency import latency_markdown

        out += latency_markdown(res["latency"])
    if "network" in res:
        from .network import network_markdown

        out += network_markdown(res["network"], res.get("flop_rate"))
    if "condensing" in res:
        from .condensing import condensing_markdown

        out += condensing_markdown(res["condensing"])
    if "qp" in res:
        from .qp import qp_markdown

        out += qp_markdown(res["qp"])
    if "plant" in res:
        from .plant import plant_markdown

        out += plant_markdown(res["plant"])
    if "process" in res:
        from .process import process_markdown

        out += process_markdown(res["process"])
    if "scale" in res:
        from .scale import scale_markdown

        out += scale_markdown(res["scale"])
    if "reduced" in res:
        from .reduced import reduced_markdown

        out += reduced_markdown(res["reduced"])
    if "estimation" in res:
        from .estimation import estimation_markdown

        out += estimation_markdown(res["estimation"])
    out += ["### Goals", "", "| goal | measured | met |", "|---|---|---|"]
    out += [f"| {g} | {v} | {'–' if ok is None else ('yes' if ok else 'no')} |"
            for g, v, ok in goals(res)]
    return "\n".join(out)


def goals(res: dict[str, Any]) -> list[tuple[str, str, bool | None]]:
    """The performance goals of the project's issue, each with the measured value.

    Each says whether it is met (None when its part was not run). The converged goals are
    judged on the fastest converged path of the run (every path but the real-time iteration),
    named beside its number; the default path's CS-I time is shown as well when it is another.
    """
    rows = res.get("solvers", [])
    default = res["default_solver"]

    def row(case: str, solver: str) -> dict | None:
        return next((r for r in rows if r["case"] == case and r["solver"] == solver), None)

    def fastest_converged(case: str) -> dict | None:
        conv = [r for r in rows if r["case"] == case and r["solver"] in PATHS
                and PATHS[r["solver"]].converged]
        return min(conv, key=lambda r: r["median_ms"], default=None)

    out: list[tuple[str, str, bool | None]] = []
    c1, c2, d1 = fastest_converged("cs1"), fastest_converged("cs2"), row("cs1", "do-mpc")
    if c1:
        out.append(("CS-I converged: median ≤ 1 ms per step",
                    f"{c1['median_ms']:.3f} ms ({c1['solver']})", c1["median_ms"] <= 1.0))
    if c1 and d1:
        sp = d1["median_ms"] / c1["median_ms"]
        out.append(("CS-I ≥ 20× faster than do-mpc (same run)", f"{sp:.1f}× ({c1['solver']})",
                    sp >= 20.0))
    if c2 and d1:
        sp = d1["median_ms"] / c2["median_ms"]
        out.append(("CS-II ≥ 10× faster than do-mpc's CS-I", f"{sp:.1f}× ({c2['solver']})",
                    sp >= 10.0))
    if c1 and c2:
        worst = max(c1["max_ms"], c2["max_ms"])
        out.append(("worst step ≤ 10 ms, CS-I and CS-II", f"{worst:.2f} ms", worst <= 10.0))
    c1_default = row("cs1", default)
    if c1_default and c1 is not c1_default:
        out.append((f"(default path {default}) CS-I converged: median ≤ 1 ms per step",
                    f"{c1_default['median_ms']:.3f} ms", c1_default["median_ms"] <= 1.0))
    rti = next((r for name in RTI_PATHS for r in rows
                if r["case"] == "cs1" and r["solver"] == name), None)
    if rti:
        out.append(("real-time iteration: median ≤ 0.2 ms per step (CS-I)",
                    f"{rti['median_ms']:.3f} ms ({rti['solver']})", rti["median_ms"] <= 0.2))
    elif rows:
        out.append(("real-time iteration: median ≤ 0.2 ms per step (CS-I)", "not run", None))
    linear = [r for r in res.get("horizon", []) if r["requested"] == LINEAR_STRATEGY.name]
    if linear and linear[-1]["horizon"] >= 80:
        ratio = linear[-1]["ratio_to_first"]
        out.append(("t(N_p = 80) / t(N_p = 10) ≤ 10", f"{ratio:.2f} ({linear[-1]['solver']}, "
                    "which `auto` uses for the larger problems)", ratio <= 10.0))
    rp = res.get("reproduce")
    if rp:
        out.append(("`shipgrid reproduce` ≤ 15 s wall", f"{rp['second_s']:.1f} s (cached)",
                    rp["second_s"] <= 15.0))
    out += closer_goals(rows, default, rti, d1, res.get("process"))
    fast = [r for r in rows if r["solver"] not in ("ipopt", "do-mpc")
            and "mape_vs_ipopt_pct" in r]
    if fast:
        dev = max(max(abs(r["mape_vs_ipopt_pct"]), abs(r["cost_vs_ipopt_pct"])) for r in fast)
        out.append(("every fast path within 0.01 % of IPOPT (MAPE, cost)", f"{dev:.4f} %",
                    dev <= 0.01))
    if "plant" in res:
        from .plant import plant_goal

        out += plant_goal(res["plant"])
    if "network" in res:
        from .network import network_goals

        out += network_goals(res["network"])
    if "scale" in res:
        from .scale import scale_goals

        out += scale_goals(res["scale"])
    if "estimation" in res:
        from .estimation import estimation_goals

        out += estimation_goals(res["estimation"])
    for r in res.get("latency", []):
        if r["mode"] == "lock-step":
            out.append(("CS-I over OPC UA, loopback: round trip p99 ≤ 10 ms",
                        f"{r['p99_ms']:.2f} ms (median {r['median_ms']:.2f} ms)",
                        r["p99_ms"] <= 10.0))
        else:
            out.append((f"`--realtime` at t_s = {r['t_s_ms']:g} ms: no late step",
                        f"{r['late']} of {r['steps']} late", r["late"] == 0))
    return out


def closer_goals(rows: list[dict], default: str, rti: dict | None, dompc: dict | None,
                 process: dict[str, Any] | None = None) -> list[tuple[str, str, bool | None]]:
    """The goals of getting close to the floor: RTI and feedback, converged, in process.

    With ``process`` (the ``process`` part), the goal of the whole ``shipgrid run`` as a
    process.
    """
    out: list[tuple[str, str, bool | None]] = []
    if rti:
        out.append(("CS-I real-time iteration: median ≤ 60 µs, feedback ≤ 15 µs",
                    f"{rti['median_ms'] * 1e3:.0f} µs, feedback "
                    f"{rti['feedback_median_ms'] * 1e3:.0f} µs ({rti['solver']})",
                    rti["median_ms"] <= 0.06 and rti["feedback_median_ms"] <= 0.015))
    conv = [r for r in rows if r["case"] == "cs1" and r["solver"] in PATHS
            and PATHS[r["solver"]].converged]
    best = min(conv, key=lambda r: r["median_ms"], default=None)
    if best:
        out.append(("CS-I converged: median ≤ 150 µs",
                    f"{best['median_ms'] * 1e3:.0f} µs ({best['solver']})",
                    best["median_ms"] <= 0.15))
    for case, limit in (("cs1", 1.0), ("cs2", 3.0)):
        r = next((r for r in rows if r["case"] == case and r["solver"] == default), None)
        if r is None:
            continue
        if case == "cs2":
            out.append(("CS-II converged by the default path: median ≤ 1 ms",
                        f"{r['median_ms']:.3f} ms ({default})", r["median_ms"] <= 1.0))
            if dompc:
                sp = dompc["median_ms"] / r["median_ms"]
                out.append(("CS-II by the default path ≥ 10× do-mpc's CS-I", f"{sp:.1f}×",
                            sp >= 10.0))
        out.append((f"{'CS-I' if case == 'cs1' else 'CS-II'} worst step ≤ {limit:g} ms "
                    f"(default path)", f"{r['max_ms']:.2f} ms", r["max_ms"] <= limit))
        if case == "cs1":
            total = r["build_s"] + r["loop_wall_s"]
            out.append(("paper CS-I closed loop in process (build, plant, controller): ≤ 0.3 s",
                        f"{total:.2f} s (build {r['build_s']:.2f} s, plant "
                        f"{r['plant_ms_per_step']:.3f} ms/step)", total <= 0.3))
            out.append(("plant: one sample ≤ 0.3 ms", f"{r['plant_ms_per_step']:.3f} ms",
                        r["plant_ms_per_step"] <= 0.3))
    if process is not None:
        from .process import process_goal

        out.append(process_goal(process))
    return out


def summary_ratios(res: dict[str, Any]) -> dict[str, float]:
    """The ratios the performance goals are stated in."""
    out: dict[str, float] = {}
    rows = res.get("solvers", [])
    d1 = next((r for r in rows if r["case"] == "cs1" and r["solver"] == "do-mpc"), None)
    default = res["default_solver"]
    for case in MODES:
        ours = next((r for r in rows if r["case"] == case and r["solver"] == default), None)
        if ours and d1:
            out[f"{case}_{default}_speedup_vs_dompc_cs1"] = d1["median_ms"] / ours["median_ms"]
    for path in dict.fromkeys(r["requested"] for r in res.get("horizon", [])):
        last = [r for r in res["horizon"] if r["requested"] == path][-1]
        out[f"horizon_ratio_last_first_{path}"] = last["ratio_to_first"]
    return {k: float(np.round(v, 3)) for k, v in out.items()}


__all__ = ["PARTS", "markdown", "run_suite", "summary_ratios"]
