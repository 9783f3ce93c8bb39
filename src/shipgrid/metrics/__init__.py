"""The metrics of a run (docs/model.md §10), and every metric defined once.

- :mod:`~shipgrid.metrics.registry`: one :class:`MetricSpec` per scalar metric (key, label,
  unit, better direction, format, continuous or at the samples) and :func:`metric`, the
  lookup every table, figure and summary line takes its words from;
- :mod:`~shipgrid.metrics.values`: :class:`Metrics`, a run's metrics as a read-only mapping
  with typed attributes, and :func:`flatten_metrics`;
- :mod:`~shipgrid.metrics.compute`: :func:`compute_metrics` and the figures it is made of.
"""

from .compute import (
    RAMP_TOLERANCE,
    SETTLING_FLOOR_W,
    compute_metrics,
    continuous_voltage,
    energy_delivered,
    event_windows,
    limit_metrics,
    sampled_voltage,
    saving_pct,
    sharing_ratios,
    soc_series,
    solver_metrics,
    trip_times,
    voltage_mape,
)
from .registry import (
    DEGRADATION_METRICS,
    METRICS,
    RATING_TOLERANCE,
    RECOVERY_BAND,
    SAVING_COLUMN,
    SC_RETURN_W,
    SETTLING_BAND,
    SHARING_WINDOW,
    SOC_TOLERANCE,
    MetricSpec,
    UnknownMetricError,
    band_key,
    find_metric,
    metric,
    metric_keys,
    saving_key,
    table_rank,
)
from .values import Metrics, flatten_metrics

__all__ = [
    "DEGRADATION_METRICS", "METRICS", "RAMP_TOLERANCE", "RATING_TOLERANCE", "RECOVERY_BAND",
    "SAVING_COLUMN", "SC_RETURN_W", "SETTLING_BAND", "SETTLING_FLOOR_W", "SHARING_WINDOW",
    "SOC_TOLERANCE", "MetricSpec", "Metrics", "UnknownMetricError", "band_key",
    "compute_metrics", "continuous_voltage", "energy_delivered", "event_windows",
    "find_metric", "flatten_metrics", "limit_metrics", "metric", "metric_keys",
    "sampled_voltage", "saving_key", "saving_pct", "sharing_ratios", "soc_series",
    "solver_metrics", "table_rank", "trip_times", "voltage_mape",
]
