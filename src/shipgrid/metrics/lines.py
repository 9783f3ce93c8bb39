"""A run's metrics as the lines ``shipgrid run`` prints after the run."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..controllers.solvers import describe_solver
from .registry import metric
from .values import flatten_metrics


def summary_lines(metrics: Mapping[str, Any], controller: str) -> list[str]:
    """The metrics printed after ``shipgrid run``.

    The units, formats and the words saying where each voltage figure is taken (continuous
    or at the samples) come from the registry (:mod:`shipgrid.metrics.registry`).
    """
    flat = flatten_metrics(metrics)

    def v(key: str) -> str:  # the value by the registry's format
        return metric(key).format(flat.get(key))

    def vu(key: str) -> str:  # with its unit
        spec = metric(key)
        return f"{spec.format(flat.get(key))} {spec.unit}".rstrip()

    def where(key: str) -> str:
        return metric(key).where_words

    mape, mape_c = "voltage_mape_pct", "voltage_mape_continuous_pct"
    out1, out4 = "time_outside_1pct_s", "time_outside_4pct_s"
    ms = metric("solve_time_ms.median").unit
    mj = metric("energy_delivered_MJ.<unit>").unit
    return [
        f"  controller            {controller}",
        *([f"  solver used           {describe_solver(metrics['solver'])}"]
          if metrics.get("solver") else []),
        f"  voltage MAPE          {vu(mape_c)} {where(mape_c)}, {vu(mape)} {where(mape)}",
        f"  Vo min / max          {v('Vo_min')} / {vu('Vo_max')} {where('Vo_min')}; "
        f"{v('Vo_min_sampled')} / {vu('Vo_max_sampled')} {where('Vo_min_sampled')}",
        f"  outside ±1 % / ±4 %   {v(out1)} / {vu(out4)} {where(out1)}",
        f"  operating cost        {v('operating_cost')}",
        "  sharing ratios        " + ", ".join(f"{k} {v(f'sharing_ratio.{k}')}"
                                               for k in metrics["sharing_ratio"]),
        *_topology_lines(metrics.get("sharing_by_topology") or []),
        f"  solve time ({ms})       median {v('solve_time_ms.median')}, "
        f"p95 {v('solve_time_ms.p95')}, max {v('solve_time_ms.max')}; "
        f"fallbacks {v('solver_failures')}, overruns {v('overruns.count')}",
        f"  energy ({mj})           " + ", ".join(f"{k} {v(f'energy_delivered_MJ.{k}')}"
                                                  for k in metrics["energy_delivered_MJ"]),
        *[f"  ramp {k:<16} max {vu(f'ramp.{k}.max_MW_per_s')}"
          + (f" (limit {v(f'ramp.{k}.limit_MW_per_s')}, above it {vu(f'ramp.{k}.exceeded_s')})"
             if "limit_MW_per_s" in r else "")
          for k, r in metrics["ramp"].items()],
        *[f"  SOC {k:<17} {v(f'soc.{k}.min')} – {v(f'soc.{k}.max')} (bounds "
          f"{s['bounds'][0]:g} – {s['bounds'][1]:g}, outside {vu(f'soc.{k}.outside_s')})"
          for k, s in metrics["soc"].items()],
        *([f"  estimation            {v('estimation.estimator')}: Vo offset "
           f"{vu('estimation.offset_V')} (without {vu('estimation.offset_without_V')}) "
           f"{where('estimation.offset_V')}; "
           f"step median {vu('estimation.step_us.median')}"] if metrics.get("estimation")
          else []),
    ]


__all__ = ["summary_lines"]


def _topology_lines(topologies: list[dict[str, Any]]) -> list[str]:
    """The sharing of each topology, island by island, where the run went through several."""
    if len(topologies) < 2:
        return []
    out = []
    for top in topologies:
        when = f"{top['from_s']:.2f}–{top['to_s']:.2f} s"
        for isl in top["islands"]:
            ratios = ", ".join(f"{k} {r:.3f}" for k, r in isl["sharing_ratio"].items()) or "–"
            out.append(f"    {when:<18}  {','.join(isl['buses'])}: {ratios}")
    return out
