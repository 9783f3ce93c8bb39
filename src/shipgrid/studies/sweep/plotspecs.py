"""The figures a sweep asks for (``[plots]``): heatmaps over two varied fields, trade-offs.

Each read from its TOML table and checked, naming the field that is wrong.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ...config_check import check_keys, require_table
from ...errors import ConfigError

HEATMAP_FIELDS = ("x", "y", "panels", "metrics")


PARETO_FIELDS = ("x", "y", "label", "series")


HEATMAP_METRICS = ("voltage_mape_continuous_pct", "voltage_mape_pct", "Vo_min",
                   "recovery_time_mean_s", "operating_cost")
"""Heatmaps drawn when ``[plots.heatmap]`` names no ``metrics``: the continuous MAPE first
(the sampled one rewards a longer t_s, which sees less of the ringing between samples)."""


@dataclass(frozen=True, kw_only=True)
class HeatmapSpec:
    """Heatmaps of metrics over two varied fields, one panel per value of a third.

    Parameters
    ----------
    x, y
        Varied fields on the horizontal and vertical axis.
    panels
        Varied field with one panel per value (e.g. ``controller``), or empty.
    metrics
        Metric columns, one figure each: keys of the registry
        (:func:`shipgrid.metrics.metric`), nested ones dotted (``solve_time_ms.median``).
    """

    x: str
    y: str
    panels: str = ""
    metrics: tuple[str, ...] = HEATMAP_METRICS

    def to_dict(self) -> dict[str, Any]:
        """TOML form."""
        d: dict[str, Any] = {"x": self.x, "y": self.y, "metrics": list(self.metrics)}
        if self.panels:
            d["panels"] = self.panels
        return d


@dataclass(frozen=True, kw_only=True)
class ParetoSpec:
    """A trade-off plot of one metric against another, over every cell.

    Parameters
    ----------
    x, y
        Metric columns (e.g. ``voltage_mape_pct`` and ``operating_cost_saving_pct``).
    label
        Varied field whose value annotates each point (e.g. ``nmpc.Q``), or empty.
    series
        Varied field with one line per value (e.g. ``nmpc.psi_scale``), or empty.
    """

    x: str
    y: str
    label: str = ""
    series: str = ""

    def to_dict(self) -> dict[str, Any]:
        """TOML form."""
        d = {"x": self.x, "y": self.y, "label": self.label, "series": self.series}
        return {k: v for k, v in d.items() if v}


def plots_from(raw: Any) -> dict[str, Any]:
    """The figures of a sweep's ``[plots]`` table: ``heatmap`` and ``pareto`` specs."""
    require_table(raw, "plots")
    check_keys(raw, ("heatmap", "pareto"), "plots")
    out: dict[str, Any] = {}
    if "heatmap" in raw:
        h = raw["heatmap"]
        require_table(h, "plots.heatmap")
        check_keys(h, HEATMAP_FIELDS, "plots.heatmap")
        metrics = h.get("metrics", list(HEATMAP_METRICS))
        if not isinstance(metrics, list) or not metrics:
            raise ConfigError(f"plots.heatmap.metrics must be a non-empty list of metric "
                              f"names, got {metrics!r}")
        out["heatmap"] = HeatmapSpec(
            x=_string_field(h, "x", "plots.heatmap", True),
            y=_string_field(h, "y", "plots.heatmap", True),
            panels=_string_field(h, "panels", "plots.heatmap", False), metrics=tuple(metrics))
    if "pareto" in raw:
        p = raw["pareto"]
        require_table(p, "plots.pareto")
        check_keys(p, PARETO_FIELDS, "plots.pareto")
        out["pareto"] = ParetoSpec(
            x=_string_field(p, "x", "plots.pareto", True),
            y=_string_field(p, "y", "plots.pareto", True),
            label=_string_field(p, "label", "plots.pareto", False),
            series=_string_field(p, "series", "plots.pareto", False))
    return out


def _string_field(raw: Mapping[str, Any], key: str, where: str, required: bool) -> str:
    """The non-empty string at ``raw[key]``; "" if absent and optional."""
    if key not in raw:
        if required:
            raise ConfigError(f"{where}: missing required key {key!r}")
        return ""
    v = raw[key]
    if not isinstance(v, str) or not v:
        raise ConfigError(f"{where}.{key} must be a non-empty string, got {v!r}")
    return v
