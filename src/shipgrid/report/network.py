"""The report sections of a network: its buses and islands, and ``shipgrid analyze``'s page.

The bus and island tables show the ``buses`` and ``islands`` entries of a network run's
metrics (docs/model.md §11.4); the analysis page the power flow, the least-damped modes and
the constant-power stability margin of each island (``analysis.json``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..markup import esc
from ..output import atomic_write
from ..scenario import Scenario
from .html import html_table, markdown_table_html, page, scenario_html


def network_html(metrics: Mapping[str, Any]) -> str:
    """Tables of a network run: every bus's voltage figures, every island at the end."""
    buses = metrics.get("buses") or {}
    rows = [(name, f"{b['Vo_min'] / 1e3:.4f}", f"{b['Vo_max'] / 1e3:.4f}",
             f"{b['time_outside_1pct_s'] * 1e3:.1f}", f"{b['time_outside_4pct_s'] * 1e3:.1f}",
             f"{b['voltage_mape_pct']:.4f}", f"{b['dead_s']:.2f}")
            for name, b in buses.items()]
    head = ["bus", "Vo min (kV, continuous)", "Vo max (kV, continuous)",
            "outside ±1 % (ms)", "outside ±4 % (ms)", "MAPE (%, samples)", "dead (s)"]
    islands = [(", ".join(isl["buses"]), ", ".join(isl["units"]),
                "live" if isl["live"] else "DEAD", f"{isl['since_s']:g}",
                f"{isl['load_W'] / 1e6:.3f}",
                ", ".join(f"{k} = {v:.3f}" for k, v in isl["sharing_ratio"].items()) or "–")
               for isl in metrics.get("islands") or []]
    topologies = [(f"{top['from_s']:.2f}–{top['to_s']:.2f}", ", ".join(isl["buses"]),
                   ", ".join(f"{k} = {v:.3f}" for k, v in isl["sharing_ratio"].items()) or "–")
                  for top in metrics.get("sharing_by_topology") or [] for isl in top["islands"]]
    return ("<p>Each bus over the time it is live; the islands of the topology at the end of "
            "the run, their sharing ratios in the steady windows since then; the sharing of "
            "every topology the run went through, island by island.</p>"
            + html_table(head, rows, table_id="buses")
            + html_table(["island buses", "units", "state", "since (s)", "load (MW)",
                          "sharing P_first/P_other"], islands, table_id="islands")
            + html_table(["time (s)", "live island", "sharing P_first/P_other"], topologies,
                         table_id="topologies"))


def analysis_report_html(lines: Sequence[str], margin: float | None,
                         scenario: Scenario) -> str:
    """The page of ``shipgrid analyze``.

    The scenario, and its Markdown ``lines`` (``studies.analysis.analysis_lines``) with their
    tables, under the ship's constant-power stability ``margin`` (W).
    """
    sub = (f"{esc(scenario.name)}: constant-power stability margin "
           + (f"{margin / 1e6:.3f} MW of total load" if margin is not None
              else "none (an island collapsed, or no live island carries a load)"))
    sections = [("scenario", "Scenario", scenario_html(scenario)),
                ("analysis", "Power flow, modes and stability margin",
                 markdown_table_html("\n".join(
                     line.lstrip("#").strip() if line.startswith("## ") else line
                     for line in lines)))]  # an island's heading: a line
    return page(f"shipgrid analyze: {scenario.name}", sub, sections, plotly=False)


def write_analysis_report(lines: Sequence[str], margin: float | None, scenario: Scenario,
                          path: str | Path) -> Path:
    """Write :func:`analysis_report_html` to ``path``; returns ``path``."""
    text = analysis_report_html(lines, margin, scenario)
    p = Path(path)
    atomic_write(p, lambda fh: fh.write(text))
    return p
