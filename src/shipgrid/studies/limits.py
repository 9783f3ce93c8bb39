"""The extra case of ``shipgrid reproduce`` (docs/model.md §6.3).

The paper's controllers on a grid with ratings, ramp rates and states of charge (the
``paper-limits`` scenario), beside the unlimited paper case measured against the same
limits.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from ..metrics import limit_metrics
from ..output import atomic_write
from ..plant.grid import Grid
from ..plots import run as plots
from ..plots.labels import CENTRAL_CASE, LOCAL_CASE
from ..record import Run
from ..scenario import Scenario, with_limits
from ..settings import ControllerKind

PREFIX = "limits "
"""Job-name prefix of the ``paper-limits`` runs in :func:`shipgrid.studies.reproduce.run_many`."""


def limits_jobs(base: Scenario, kinds: Sequence[ControllerKind]) -> dict[str, Scenario]:
    """One job per controller of ``kinds``, named :data:`PREFIX` and the controller.

    Each runs on ``base`` with the limits of :func:`~shipgrid.scenario.with_limits`.
    """
    limited = with_limits(base)
    return {PREFIX + kind.value: limited.with_controller(kind) for kind in kinds}


def limits_rows(paper: Mapping[str, Run], limited: Mapping[str, Run], grid: Grid
                ) -> list[dict[str, Any]]:
    """One row per run (``paper`` and ``limited``: the runs by controller).

    Voltage, cost and solver health, then the ramp rates and states of charge of
    :func:`~shipgrid.metrics.limit_metrics` measured against ``grid``'s limits.
    """
    rows = []
    for scenario, runs in (("paper", paper), ("paper-limits", limited)):
        for controller, run in runs.items():
            m = run.metrics
            lm = limit_metrics(run.result, grid)
            row: dict[str, Any] = {
                "scenario": scenario, "controller": controller,
                "voltage_mape_pct": m["voltage_mape_pct"], "Vo_min": m["Vo_min"],
                "operating_cost": m["operating_cost"],
                "fallbacks": sum(m["fallbacks"].values()),
            }
            for unit, r in lm["ramp"].items():
                row[f"ramp_max_{unit}_MW_per_s"] = r["max_MW_per_s"]
                if "exceeded_s" in r:
                    row[f"ramp_exceeded_{unit}_s"] = r["exceeded_s"]
            for unit, s in lm["soc"].items():
                row[f"soc_min_{unit}"] = s["min"]
                row[f"soc_max_{unit}"] = s["max"]
                row[f"soc_outside_{unit}_s"] = s["outside_s"]
            rows.append(row)
    return rows


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def write_limits_table(out: Path, rows: list[dict[str, Any]]) -> None:
    """``out/limits.md`` and ``out/limits.csv``."""
    cols = list(rows[0])
    md = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    md += ["| " + " | ".join(_cell(r.get(c, "")) for c in cols) + " |" for r in rows]
    atomic_write(out / "limits.md", lambda fh: fh.write("\n".join(md) + "\n"))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols)
    w.writeheader()
    w.writerows(rows)
    atomic_write(out / "limits.csv", lambda fh: fh.write(buf.getvalue()))


def limits_figures(paper: Mapping[str, Run], limited: Mapping[str, Run], grid: Grid
                   ) -> dict[str, Figure]:
    """The figure set of the limited case, by file stem (the runs by controller)."""
    central, local = ControllerKind.NMPC_CENTRAL.value, ControllerKind.NMPC_LOCAL.value
    p, c1, c2 = (limited[k].result for k in (ControllerKind.PRIMARY.value, central, local))
    overlay = {f"paper {CENTRAL_CASE}": paper[central].result,
               f"paper {LOCAL_CASE}": paper[local].result,
               "limits droop": p, f"limits {CENTRAL_CASE}": c1, f"limits {LOCAL_CASE}": c2}
    return {
        "fig10_limits_overview": plots.plot_limits(overlay, grid),
        "fig11_limits_voltage": plots.plot_voltage([p, c1, c2], c2,
                                                   "paper-limits: bus voltage"),
        "fig12_limits_cs1_sharing": plots.plot_sharing(
            c1, f"paper-limits {CENTRAL_CASE}: power sharing"),
        "fig13_limits_cs2_sharing": plots.plot_sharing(
            c2, f"paper-limits {LOCAL_CASE}: power sharing"),
    }
