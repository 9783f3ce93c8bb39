"""``shipgrid reproduce``: the paper's case studies, its figures and a metrics table.

The table puts the paper's reported values beside ours.
"""

from __future__ import annotations

import csv
import io
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..metrics import metric, saving_pct
from ..output import atomic_write, write_json
from ..plots import run as plots
from ..plots.compare import OVERLAY_STEMS
from ..plots.labels import CENTRAL_CASE, LOCAL_CASE
from ..record import Run
from ..scenario import Scenario, paper_scenario
from ..settings import ControllerKind
from .compare import compare as compare_controllers
from .compare import scenario_for
from .limits import PREFIX, limits_figures, limits_jobs, limits_rows, write_limits_table
from .runner import STORE_DIR, check_backend, run_many

CASES = (ControllerKind.PRIMARY, ControllerKind.NMPC_CENTRAL, ControllerKind.NMPC_LOCAL)
"""The paper's controllers: droop and those of its case studies CS-I and CS-II. Each run is
named by its controller (and so is its folder, ``out/<controller>``)."""
PRIMARY, CENTRAL, LOCAL = (kind.value for kind in CASES)
TRADEOFF_Q = (1.0, 10.0, 100.0, 1000.0, 10000.0)
"""Voltage weights of the CS-II trade-off (Q = 1 is the paper's literal setting)."""
DENSE_DT = 1e-3
"""Dense-output step of the reproduced runs (s), for the transient zoom."""
BASELINES = ("primary", "pi-central", "pi-local", "linear-mpc", "linear-mpc-nominal",
             "nmpc-central", "nmpc-local")
"""The extra comparison table: the paper's controllers beside secondary PI
control and linear MPC, in ``out/comparison/``."""


@dataclass(frozen=True)
class Row:
    """One line of the metrics table."""

    quantity: str
    paper: str
    ours: str
    agrees: bool | None
    note: str
    rule: str = "not compared"
    """How ``ours`` is judged against ``paper``, in words; a loose rule says so."""


def _fmt(v: float | None, nd: int = 3) -> str:
    return "n/a" if v is None or not np.isfinite(v) else f"{v:.{nd}g}"


def _quantity(key: str, case: str) -> str:
    """A metric of one case, named by the registry: ``voltage MAPE at the samples, CS-I (%)``.

    The name says where the figure is taken (continuous or at the samples), so that the two
    MAPE rows of a case read apart.
    """
    spec = metric(key)
    name = spec.brief
    return f"{name}, {case} ({spec.unit})" if spec.unit else f"{name}, {case}"


def within_factor(value: float | None, paper: float, factor: float = 2.0) -> bool | None:
    """Whether ``value`` is within ``factor`` of ``paper`` either way: paper/f ≤ v ≤ paper·f."""
    return None if value is None else paper / factor <= value <= paper * factor


def resolution_note(value: float | None, t_s: float) -> str:
    """What a time figure of the samples means at the sample time ``t_s``.

    A figure under two samples is at the samples' resolution: it says the event is over by
    the next sample or the one after, not how long it took.
    """
    if value is None or value >= 2 * t_s:
        return ""
    return (f"{value:.3g} s is {value / t_s:.2g} samples of t_s = {t_s:g} s: below the "
            f"time resolution of the samples")


def paired_difference(first: Mapping[str, Any], second: Mapping[str, Any], key: str
                      ) -> tuple[float | None, int, int]:
    """Mean of first − second of a per-event figure over the events both define.

    Like for like: the same events on both sides (the runs share their profile). Returns
    the mean (None if no event has both), the events paired and the events in all.
    """
    a, b = first.get("events") or [], second.get("events") or []
    pairs = [(x[key], y[key]) for x, y in zip(a, b, strict=False)
             if x.get(key) is not None and y.get(key) is not None]
    mean = float(np.mean([x - y for x, y in pairs])) if pairs else None
    return mean, len(pairs), max(len(a), len(b))


def _max_abs_dv(run: Run) -> float:
    return float(np.max(np.abs(run.result.u))) if run.result.u.size else 0.0


def paper_rows(runs: dict[str, Run], tradeoff: Sequence[dict[str, float]]) -> list[Row]:
    """The comparison of ``runs`` (by controller, :data:`CASES`) with the paper's results.

    Agreement rules: MAPE and cost saving by the acceptance bounds of the project's issues
    (droop 1.5–1.9 %, CS-I ≤ 0.02 %, saving ≥ 12 %); ratios 2.0 ± 0.1; times and speed-up
    factors within a factor of two of the paper's value.
    """
    p, c1, c2 = (runs[k].metrics for k in (PRIMARY, CENTRAL, LOCAL))
    # the continuous MAPE leads: the sampled one the paper reports falls as t_s grows
    rows = [Row(_quantity("voltage_mape_continuous_pct", case), "not reported",
                _fmt(m["voltage_mape_continuous_pct"]), None,
                "the time average of |Vo(t) − V_ref| between the samples too; the paper "
                "reports the MAPE at the samples (the rows below)")
            for case, m in ((PRIMARY, p), (CENTRAL_CASE, c1), (LOCAL_CASE, c2))]
    rows += [
        Row(_quantity("voltage_mape_pct", PRIMARY), "1.67", _fmt(p["voltage_mape_pct"]),
            1.5 <= p["voltage_mape_pct"] <= 1.9,
            "profile reconstructed (docs/model.md §9.1): the paper's load figure is not available",
            rule="within 1.5–1.9 % (±14 % of the paper's)"),
        Row(_quantity("voltage_mape_pct", CENTRAL_CASE), "0.02", _fmt(c1["voltage_mape_pct"]),
            c1["voltage_mape_pct"] <= 0.02, "", rule='upper bound: ≤ 0.02 %'),
        Row(_quantity("voltage_mape_pct", LOCAL_CASE), "0.02 (conclusion)",
            _fmt(c2["voltage_mape_pct"]),
            c2["voltage_mape_pct"] <= 0.02,
            "with the paper's weights in SI units the economic term outweighs Q(Vo−V_ref)²; "
            "the δV ≤ 150 V bound of Bb caps the cheap redistribution, so the optimum trades "
            "bus voltage for cost (see the trade-off rows)", rule='upper bound: ≤ 0.02 %'),
        Row(f"max abs(δV), {CENTRAL_CASE} / {LOCAL_CASE} (V)", "≤ 150",
            f"{_max_abs_dv(runs[CENTRAL]):.1f} / {_max_abs_dv(runs[LOCAL]):.1f}",
            max(_max_abs_dv(runs[CENTRAL]), _max_abs_dv(runs[LOCAL])) <= 150 + 1e-6, "",
            rule='upper bound: ≤ 150 V'),
    ]
    sc1 = c1["sc_return_time_mean_s"]
    t_s = runs[CENTRAL].result.t_s
    rows.append(Row(f"SC back below 0.05 MW after an event, {CENTRAL_CASE} (s)", "0.5", _fmt(sc1),
                    within_factor(sc1, 0.5), "; ".join(
                        w for w in ("mean over load events", resolution_note(sc1, t_s)) if w),
                    rule="within a factor of two either way: 0.25–1 s"))
    longer, paired, events = paired_difference(p, c1, "sc_return_time")
    rows.append(Row(f"SC back below 0.05 MW, droop less {CENTRAL_CASE} (s)",
                    "≈ 2 s longer than NMPC", _fmt(longer),
                    None if longer is None else 1.0 <= longer <= 4.0,
                    f"like for like: the mean difference over the {paired} of {events} events "
                    f"after which the SCs return before the next one under both (under droop "
                    f"they often do not return in time)",
                    rule=f"1–4 s longer than {CENTRAL_CASE} (loose)"))
    ts_p, ts_1 = p["power_settling_time_mean_s"], c1["power_settling_time_mean_s"]
    speed = ts_p / ts_1 if ts_p and ts_1 else None
    rows.append(Row(f"unit power settling, droop ÷ {CENTRAL_CASE} (×)", "≈ 4", _fmt(speed),
                    None if speed is None else 2.0 <= speed <= 8.0,
                    f"settling within 2 % of final value: droop {_fmt(ts_p)} s, "
                    f"{CENTRAL_CASE} {_fmt(ts_1)} s (mean over events)",
                    rule='within a factor of two of 4: 2–8 (loose)'))
    for pair in c1["sharing_ratio"]:
        r1, r2 = c1["sharing_ratio"][pair], c2["sharing_ratio"][pair]
        rows.append(Row(f"steady-state {pair}, {CENTRAL_CASE}", "≈ 2", _fmt(r1, 4),
                        abs(r1 - 2.0) <= 0.1, "mean over the last 1 s before each event",
                        rule='within ±0.1 of 2 (5 %)'))
        rows.append(Row(f"steady-state {pair}, {LOCAL_CASE}", "towards 1:1", _fmt(r2, 4),
                        abs(r2 - 1.0) < abs(r1 - 1.0), "",
                        rule=f"same direction: closer to 1:1 than {CENTRAL_CASE} (loose)"))
    sav = saving_pct(c2["operating_cost"], c1["operating_cost"])
    rows.append(Row(f"operating-cost saving, {LOCAL_CASE} vs {CENTRAL_CASE} (%)", "15", _fmt(sav),
                    sav >= 12.0, "∫ Σ ψ_k I_k² dt over the run",
                    rule='lower bound: ≥ 12 % (paper 15 %)'))
    for pt in tradeoff:
        rows.append(Row(f"{LOCAL_CASE} with Q = {pt['Q']:g}: MAPE (%) / saving (%)", "not reported",
                        f"{_fmt(pt['voltage_mape_pct'])} / {_fmt(pt['saving_pct'])}", None,
                        "trade-off: raising Q restores the voltage and shrinks the saving"))
    return rows


INCOMPLETE_MARKER = "INCOMPLETE"
"""The file that marks a reproduction folder as unfinished (removed when it is done)."""


def write_table(out: Path, rows: Sequence[Row], runs: dict[str, Run] | None = None) -> None:
    """Write ``metrics.md`` and ``metrics.csv``: each row with its agreement rule in words.

    Below the table of ``metrics.md``, the status of each run and its reasons.
    """
    def verdict(r: Row) -> str:
        return "–" if r.agrees is None else ("agrees" if r.agrees else "differs")

    md = ["| quantity | paper | ours | agreement | rule | note |", "|---|---|---|---|---|---|"]
    md += [f"| {r.quantity} | {r.paper} | {r.ours} | {verdict(r)} | {r.rule} | {r.note} |"
           for r in rows]
    md += ["", "MAPE: at the 50 ms samples (paper eq. 8); the continuous-time figures are in "
           "each run's summary.json. Run status:"] if runs else []
    for case, run in (runs or {}).items():
        md.append(f"- {case}: {run.status.value}"
                  + "".join(f"; {reason}" for reason in run.status_reasons))
    atomic_write(out / "metrics.md", lambda fh: fh.write("\n".join(md) + "\n"))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["quantity", "paper", "ours", "agreement", "rule", "note"])
    w.writerows([[r.quantity, r.paper, r.ours, verdict(r), r.rule, r.note] for r in rows])
    atomic_write(out / "metrics.csv", lambda fh: fh.write(buf.getvalue()))


def figures(scenario: Scenario, runs: dict[str, Run], tradeoff: Sequence[dict[str, float]]
            ) -> dict[str, Figure]:
    """Every paper figure (docs/model.md §10) (and the CS-II trade-off), by file stem."""
    p, c1, c2 = (runs[k].result for k in (PRIMARY, CENTRAL, LOCAL))
    onset = next((b for b in scenario.profile.breakpoints(0, scenario.simulation.t_final)
                  if scenario.profile.loads(b)[1] > scenario.profile.loads(b - 1e-6)[1]), 4.0)
    return {
        "fig1_load_profile": plots.plot_load_profile(scenario.profile,
                                                     scenario.simulation.t_final),
        "fig2_power_balance": plots.plot_power_balance([p, c1]),
        "fig3_cs1_voltage": plots.plot_voltage([p, c1], c1, f"{CENTRAL_CASE}: bus voltage"),
        "fig4_cs2_voltage": plots.plot_voltage([p, c2], c2, f"{LOCAL_CASE}: bus voltage"),
        "fig5_unit_powers": plots.plot_unit_powers([p, c1]),
        "fig6_cs1_sharing": plots.plot_sharing(c1, f"{CENTRAL_CASE}: power sharing, δV$^c$-NMPC"),
        "fig7_cs2_sharing": plots.plot_sharing(c2, f"{LOCAL_CASE}: power sharing, δV$^l$-ENMPC"),
        "fig8_transient_zoom": plots.plot_transient([p, c1], onset - 0.05, onset + 0.1),
        "fig9_cs2_tradeoff": plots.plot_tradeoff(tradeoff),
    }


def reproduce(out: str | Path, *, base: Scenario | None = None, fmt: str = "png",
              workers: int | None = None,
              scheduler: str | None = None,
              progress: Callable[[str, int, int], None] | None = None) -> dict[str, Any]:
    """Run primary, CS-I and CS-II on the ``paper`` and ``paper-limits`` scenarios.

    Writes ``out/primary``, ``out/nmpc-central``, ``out/nmpc-local`` (run folders of
    docs/outputs.md, one per controller of :data:`CASES`),
    ``out/figures/*.{fmt}``, ``out/metrics.md``, ``out/metrics.csv`` and
    ``out/tradeoff.json``; the three cases on the ``paper-limits`` scenario
    (``out/paper-limits/``, ``out/limits.md``/``.csv`` beside the unlimited case measured
    against the same limits, figures 10–13); the comparison with the baselines of
    :data:`BASELINES`
    (``out/comparison/``: run folders, ``comparison.csv``, ``comparison.md``, overlay
    figures), and ``out/report.html``, a self-contained page of it all
    (:func:`shipgrid.report.pages.write_reproduce_report`). The independent runs share
    ``workers`` processes (:func:`run_many`). ``base`` replaces the ``paper`` scenario
    (``shipgrid reproduce --set``). Returns a dict of the key numbers.
    """
    out = Path(out)
    check_backend(workers, scheduler)
    out.mkdir(parents=True, exist_ok=True)
    marker = out / INCOMPLETE_MARKER
    atomic_write(marker, lambda fh: fh.write(
        f"shipgrid reproduce started at {datetime.now(UTC).isoformat(timespec='seconds')}: "
        f"this folder is incomplete until it finishes (this file is then removed).\n"))
    base = base or paper_scenario()
    base = replace(base, simulation=replace(base.simulation, dense_dt=DENSE_DT))

    plain = replace(base, simulation=replace(base.simulation, dense_dt=0.0))
    jobs: dict[str, Scenario] = {kind.value: base.with_controller(kind) for kind in CASES}
    for q in TRADEOFF_Q:
        if q != base.nmpc.Q:
            jobs[f"{LOCAL} Q={q:g}"] = replace(plain.with_controller(LOCAL),
                                               nmpc=replace(base.nmpc, Q=q))
    for name in BASELINES:
        if name not in jobs:
            jobs[name] = scenario_for(plain, name)
    limited_jobs = limits_jobs(plain, CASES)  # the paper-limits case
    # the limited NMPCs are the longest jobs: start them first, so the workers end together
    jobs = {**limited_jobs, **jobs}
    store = out / STORE_DIR
    done = run_many(jobs, workers=workers, scheduler=scheduler, progress=progress,
                    store=store)
    runs = {kind.value: done[kind.value] for kind in CASES}
    for name, run in runs.items():
        run.write(out / name, dense=False)  # its 1 ms dense output feeds figure 8
    limited = {kind.value: done[PREFIX + kind.value] for kind in CASES}
    for name, run in limited.items():
        run.write(out / "paper-limits" / name)
    limits_grid = limited_jobs[PREFIX + PRIMARY].grid
    limits_table = limits_rows(runs, limited, limits_grid)
    write_limits_table(out, limits_table)
    ref_cost = runs[CENTRAL].metrics["operating_cost"]
    tradeoff = []
    for q in TRADEOFF_Q:
        m = runs[LOCAL].metrics if q == base.nmpc.Q else done[f"{LOCAL} Q={q:g}"].metrics
        tradeoff.append({"Q": q, "voltage_mape_pct": m["voltage_mape_pct"],
                         "operating_cost": m["operating_cost"],
                         "saving_pct": saving_pct(m["operating_cost"], ref_cost)})
    write_json(out / "tradeoff.json", {"points": tradeoff})
    rows = paper_rows(runs, tradeoff)
    write_table(out, rows, runs)
    figdir = out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    figs = {**figures(base, runs, tradeoff), **limits_figures(runs, limited, limits_grid)}
    for stem, fig in figs.items():
        fig.savefig(figdir / f"{stem}.{fmt}", dpi=130)
    # the baselines beside the paper's controllers, as an extra table
    reuse = {name: done[name] for name in BASELINES if name in done}
    comparison = compare_controllers(plain, BASELINES, out / "comparison", fmt=fmt,
                                     progress=progress, predictions=True, reuse=reuse)
    res = {"rows": rows, "runs": runs, "tradeoff": tradeoff, "comparison": comparison,
           "limits": limits_table, "limited_runs": limited}
    from ..report.pages import write_reproduce_report  # the page of all of the above

    # the page embeds the files just written (PNG, SVG) rather than drawing them again
    shown: dict[str, Any] = figs
    if fmt != "pdf":
        shown = {**{stem: figdir / f"{stem}.{fmt}" for stem in figs},
                 **{stem: out / "comparison" / f"{stem}.{fmt}" for stem in OVERLAY_STEMS}}
    write_reproduce_report(res, out / "report.html", shown, scenario=base)
    shutil.rmtree(store, ignore_errors=True)
    marker.unlink(missing_ok=True)
    return res
