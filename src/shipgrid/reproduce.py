"""``shipgrid reproduce``: the paper's case studies, its figures and a metrics table that puts
the paper's reported values beside ours."""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from . import plots
from .metrics import saving_pct
from .output import atomic_write, write_json
from .run import Run, run_scenario
from .scenario import Scenario, paper_scenario
from .settings import ControllerKind

CASES = {"primary": ControllerKind.PRIMARY, "cs1": ControllerKind.NMPC_CENTRAL,
         "cs2": ControllerKind.NMPC_LOCAL}
TRADEOFF_Q = (1.0, 10.0, 100.0, 1000.0, 10000.0)
"""Voltage weights of the CS-II trade-off (Q = 1 is the paper's literal setting)."""
DENSE_DT = 1e-3
"""Dense-output step of the reproduced runs (s), for the transient zoom."""


@dataclass(frozen=True)
class Row:
    """One line of the metrics table."""

    quantity: str
    paper: str
    ours: str
    agrees: bool | None
    note: str


def _fmt(v: float | None, nd: int = 3) -> str:
    return "n/a" if v is None or not np.isfinite(v) else f"{v:.{nd}g}"


def _max_abs_dv(run: Run) -> float:
    return float(np.max(np.abs(run.result.u))) if run.result.u.size else 0.0


def paper_rows(runs: dict[str, Run], tradeoff: Sequence[dict[str, float]]) -> list[Row]:
    """The comparison with the paper's reported behaviour.

    Agreement rules: MAPE and cost saving by the acceptance bounds of the project's issues
    (droop 1.5–1.9 %, CS-I ≤ 0.02 %, saving ≥ 12 %); ratios 2.0 ± 0.1; times and speed-up
    factors within a factor of two of the paper's value.
    """
    p, c1, c2 = (runs[k].metrics for k in ("primary", "cs1", "cs2"))
    rows = [
        Row("voltage MAPE, primary (%)", "1.67", _fmt(p["voltage_mape_pct"]),
            1.5 <= p["voltage_mape_pct"] <= 1.9,
            "profile reconstructed (SPEC §3): the paper's load figure is not available"),
        Row("voltage MAPE, CS-I (%)", "0.02", _fmt(c1["voltage_mape_pct"]),
            c1["voltage_mape_pct"] <= 0.02, ""),
        Row("voltage MAPE, CS-II (%)", "0.02 (conclusion)", _fmt(c2["voltage_mape_pct"]),
            c2["voltage_mape_pct"] <= 0.02,
            "with the paper's weights in SI units the economic term outweighs Q(Vo−V_ref)²; "
            "the δV ≤ 150 V bound of Bb caps the cheap redistribution, so the optimum trades "
            "bus voltage for cost (see the trade-off rows)"),
        Row("max abs(δV), CS-I / CS-II (V)", "≤ 150",
            f"{_max_abs_dv(runs['cs1']):.1f} / {_max_abs_dv(runs['cs2']):.1f}",
            max(_max_abs_dv(runs["cs1"]), _max_abs_dv(runs["cs2"])) <= 150 + 1e-6, ""),
    ]
    sc1, scp = c1["sc_return_time_mean_s"], p["sc_return_time_mean_s"]
    rows.append(Row("SC back below 0.05 MW after an event, CS-I (s)", "0.5", _fmt(sc1),
                    sc1 is not None and sc1 <= 1.0, "mean over load events"))
    rows.append(Row("SC back below 0.05 MW, droop (s)", "≈ 2 s longer than NMPC",
                    _fmt(scp), None if scp is None or sc1 is None else 1.0 <= scp - sc1 <= 4.0,
                    "mean over the events after which the SCs return within the window; "
                    "under droop they often do not before the next event"))
    ts_p, ts_1 = p["power_settling_time_mean_s"], c1["power_settling_time_mean_s"]
    speed = ts_p / ts_1 if ts_p and ts_1 else None
    rows.append(Row("unit power settling, droop ÷ CS-I (×)", "≈ 4", _fmt(speed),
                    None if speed is None else 2.0 <= speed <= 8.0,
                    f"settling within 2 % of final value: droop {_fmt(ts_p)} s, "
                    f"CS-I {_fmt(ts_1)} s (mean over events)"))
    for pair in c1["sharing_ratio"]:
        r1, r2 = c1["sharing_ratio"][pair], c2["sharing_ratio"][pair]
        rows.append(Row(f"steady-state {pair}, CS-I", "≈ 2", _fmt(r1, 4),
                        abs(r1 - 2.0) <= 0.1, "mean over the last 1 s before each event"))
        rows.append(Row(f"steady-state {pair}, CS-II", "towards 1:1", _fmt(r2, 4),
                        abs(r2 - 1.0) < abs(r1 - 1.0), ""))
    sav = saving_pct(c2["operating_cost"], c1["operating_cost"])
    rows.append(Row("operating-cost saving, CS-II vs CS-I (%)", "15", _fmt(sav),
                    sav >= 12.0, "∫ Σ ψ_k I_k² dt over the run"))
    for pt in tradeoff:
        rows.append(Row(f"CS-II with Q = {pt['Q']:g}: MAPE (%) / saving (%)", "not reported",
                        f"{_fmt(pt['voltage_mape_pct'])} / {_fmt(pt['saving_pct'])}", None,
                        "trade-off: raising Q restores the voltage and shrinks the saving"))
    return rows


def write_table(out: Path, rows: Sequence[Row]) -> None:
    """``metrics.md`` and ``metrics.csv``."""
    def verdict(r: Row) -> str:
        return "–" if r.agrees is None else ("agrees" if r.agrees else "differs")

    md = ["| quantity | paper | ours | agreement | note |", "|---|---|---|---|---|"]
    md += [f"| {r.quantity} | {r.paper} | {r.ours} | {verdict(r)} | {r.note} |" for r in rows]
    atomic_write(out / "metrics.md", lambda fh: fh.write("\n".join(md) + "\n"))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["quantity", "paper", "ours", "agreement", "note"])
    w.writerows([[r.quantity, r.paper, r.ours, verdict(r), r.note] for r in rows])
    atomic_write(out / "metrics.csv", lambda fh: fh.write(buf.getvalue()))


def figures(scenario: Scenario, runs: dict[str, Run], tradeoff: Sequence[dict[str, float]]
            ) -> dict[str, Figure]:
    """Every paper figure of SPEC §4 (and the CS-II trade-off), by file stem."""
    p, c1, c2 = (runs[k].result for k in ("primary", "cs1", "cs2"))
    onset = next((b for b in scenario.profile.breakpoints(0, scenario.simulation.t_final)
                  if scenario.profile.loads(b)[1] > scenario.profile.loads(b - 1e-6)[1]), 4.0)
    return {
        "fig1_load_profile": plots.plot_load_profile(scenario.profile,
                                                     scenario.simulation.t_final),
        "fig2_power_balance": plots.plot_power_balance([p, c1]),
        "fig3_cs1_voltage": plots.plot_voltage([p, c1], c1, "CS-I: bus voltage"),
        "fig4_cs2_voltage": plots.plot_voltage([p, c2], c2, "CS-II: bus voltage"),
        "fig5_unit_powers": plots.plot_unit_powers([p, c1]),
        "fig6_cs1_sharing": plots.plot_sharing(c1, "CS-I: power sharing, δV$^c$-NMPC"),
        "fig7_cs2_sharing": plots.plot_sharing(c2, "CS-II: power sharing, δV$^l$-ENMPC"),
        "fig8_transient_zoom": plots.plot_transient([p, c1], onset - 0.05, onset + 0.1),
        "fig9_cs2_tradeoff": plots.plot_tradeoff(tradeoff),
    }


def reproduce(out: str | Path, *, fmt: str = "png",
              progress: Callable[[str, int, int], None] | None = None) -> dict[str, Any]:
    """Run primary, CS-I and CS-II on the ``paper`` scenario and write everything.

    Writes ``out/primary``, ``out/cs1``, ``out/cs2`` (run folders of SPEC §5),
    ``out/figures/*.{fmt}``, ``out/metrics.md``, ``out/metrics.csv`` and
    ``out/tradeoff.json``. Returns a dict of the key numbers.
    """
    out = Path(out)
    base = paper_scenario()
    base = replace(base, simulation=replace(base.simulation, dense_dt=DENSE_DT))

    def cb(name: str) -> Callable[[int, int], None] | None:
        return None if progress is None else (lambda k, n: progress(name, k, n))

    runs: dict[str, Run] = {}
    for case, kind in CASES.items():
        runs[case] = run_scenario(base.with_controller(kind), progress=cb(case))
        runs[case].write(out / case)
    ref_cost = runs["cs1"].metrics["operating_cost"]
    tradeoff = []
    for q in TRADEOFF_Q:
        if q == base.nmpc.Q:
            m = runs["cs2"].metrics
        else:
            sc = replace(base.with_controller(ControllerKind.NMPC_LOCAL),
                         nmpc=replace(base.nmpc, Q=q),
                         simulation=replace(base.simulation, dense_dt=0.0))
            m = run_scenario(sc, progress=cb(f"cs2 Q={q:g}")).metrics
        tradeoff.append({"Q": q, "voltage_mape_pct": m["voltage_mape_pct"],
                         "operating_cost": m["operating_cost"],
                         "saving_pct": saving_pct(m["operating_cost"], ref_cost)})
    write_json(out / "tradeoff.json", {"points": tradeoff})
    rows = paper_rows(runs, tradeoff)
    write_table(out, rows)
    figdir = out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    for stem, fig in figures(base, runs, tradeoff).items():
        fig.savefig(figdir / f"{stem}.{fmt}", dpi=130)
    return {"rows": rows, "runs": runs, "tradeoff": tradeoff}
