"""Every metric defined once: its key, label, unit, better direction and format.

One :class:`MetricSpec` per scalar metric of :func:`~shipgrid.metrics.compute_metrics`, a
nested one by its dotted key as in a sweep's ``results.csv`` (``solve_time_ms.median``), a
family of them by a pattern (``sharing_ratio.<pair>``, ``ramp.<unit>.max_MW_per_s``); then the
columns a study derives from its runs (the sweep's saving against its reference cell, the
comparison's rating columns). The report's tables, the sweep figures, the comparison table
and ``shipgrid run``'s summary take their words from here; :func:`metric` looks a key up and
names the nearest known key for a typo.

The voltage figures say in their label which trajectory they are taken from: the continuous
Vo(t) (``where = "continuous"``, from the envelope of :mod:`shipgrid.envelope`) or the
samples t_k = k·t_s (``where = "samples"``).
"""

from __future__ import annotations

import difflib
import typing
from collections.abc import Collection
from typing import Any

from ..envelope import BANDS
from ..errors import ConfigError
from .spec import MetricSpec, Source, Where

RECOVERY_BAND = 0.001
"""Voltage recovered: |Vo − V_ref| < 0.1 % of V_ref (docs/model.md §10.4)."""
SETTLING_BAND = 0.02
"""Unit power settled: within 2 % of its final value (docs/model.md §10.5)."""
SC_RETURN_W = 0.05e6
"""Supercapacitors returned: |P_SC| < 0.05 MW (docs/model.md §10.6)."""
SHARING_WINDOW = 1.0
"""Steady-state sharing ratios: mean over the last 1 s before an event (docs/model.md §10.7)."""
SHARING_FLOOR_W = 1e3
"""A unit carrying less than this mean power (W) in a window shares nothing there: the ratio
of two powers of ~1e-6 W (an island without load) is rounding, not sharing."""
RATING_TOLERANCE = 0.01
"""A current or power above its rating by less than this fraction is not counted as time
above it: the plant clips a converter's current reference, and the current follows it with
the branch time constant L/R."""
SOC_TOLERANCE = 1e-3
"""State of charge beyond a bound by less than this (a fraction of E_max) is not counted as
time outside: the plant's taper acts on the current reference, and the current follows it
with its branch time constant L/R (≈ 2–8 ms), which overshoots a bound by ~1e-4."""


def power_ratio(first: float, other: float) -> float:
    """The sharing ratio P_first / P_other of two mean powers (W) (docs/model.md §10.7).

    NaN when either carries less than :data:`SHARING_FLOOR_W` in magnitude.
    """
    if min(abs(first), abs(other)) < SHARING_FLOOR_W:
        return float("nan")
    return float(first / other)


DEGRADATION_METRICS = ("voltage_mape_pct", "Vo_min", "operating_cost", "time_outside_1pct_s")
"""The metrics ``degradation`` compares with and without uncertainty."""

SAVING_COLUMN = "operating_cost_saving_pct"
"""Operating-cost saving of a sweep cell against the reference cell (%), docs/model.md §10.9."""


def band_key(band: float) -> str:
    """The metric key of the time outside ±``band`` (a fraction): ``time_outside_1pct_s``."""
    return f"time_outside_{band * 100:.0f}pct_s"


def saving_key(reference: str) -> str:
    """The comparison's column of the saving against ``reference``: ``saving_vs_primary_pct``."""
    return f"saving_vs_{reference}_pct"


class UnknownMetricError(ConfigError, KeyError):
    """A metric key that the registry does not know; the message names the nearest one."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def _band(band: float) -> str:
    return f"±{band * 100:g} %"


def _voltage() -> list[MetricSpec]:
    out = [
        MetricSpec("voltage_mape_pct", "voltage MAPE at the samples", "%", "lower", ".4f",
                   "samples", "(1/N) Σ_k |Vo(k) − V_ref| / V_ref × 100 over the samples "
                   "k = 1..N: the paper's measure (eq. 8)", short="voltage MAPE",
                   log_scale=True),
        MetricSpec("voltage_mape_continuous_pct", "voltage MAPE of the continuous Vo(t)", "%",
                   "lower", ".4f", "continuous", "the time average of |Vo(t) − V_ref| / V_ref "
                   "× 100 over [0, T_f]", short="voltage MAPE", log_scale=True),
        MetricSpec("Vo_min", "minimum bus voltage Vo, continuous", "V", "higher", ".1f",
                   "continuous", "smallest bus voltage of the continuous trajectory Vo(t)",
                   short="Vo min"),
        MetricSpec("Vo_max", "maximum bus voltage Vo, continuous", "V", "lower", ".1f",
                   "continuous", "largest bus voltage of the continuous trajectory Vo(t)",
                   short="Vo max"),
        MetricSpec("Vo_min_time_s", "time of the minimum bus voltage, continuous", "s", None,
                   ".3f", "continuous", "when Vo_min occurs", short="time of Vo min"),
        MetricSpec("Vo_max_time_s", "time of the maximum bus voltage, continuous", "s", None,
                   ".3f", "continuous", "when Vo_max occurs", short="time of Vo max"),
    ]
    out += [MetricSpec(band_key(b), f"time outside {_band(b)}, continuous", "s", "lower",
                       ".3f", "continuous", f"measure of the times with |Vo(t) − V_ref| > "
                       f"{b * 100:g} % of V_ref", short=f"outside {_band(b)}") for b in BANDS]
    out += [
        MetricSpec("voltage_envelope.step_s", "grid step of the continuous voltage envelope",
                   "s", None, ".3g", "continuous", "the grid step of the interpolant of Vo(t) "
                   "between the samples", short="envelope step"),
        MetricSpec("voltage_envelope.error_V",
                   "estimated error of the continuous voltage figures", "V", "lower", ".2g",
                   "continuous", "the envelope's largest estimated error",
                   short="envelope error"),
        MetricSpec("Vo_min_sampled", "minimum bus voltage Vo at the samples", "V", "higher",
                   ".1f", "samples", "smallest bus voltage at the samples k = 1..N",
                   short="Vo min"),
        MetricSpec("Vo_max_sampled", "maximum bus voltage Vo at the samples", "V", "lower",
                   ".1f", "samples", "largest bus voltage at the samples k = 1..N",
                   short="Vo max"),
    ]
    out += [MetricSpec(band_key(b) + "_sampled", f"time outside {_band(b)} at the samples",
                       "s", "lower", ".3f", "samples", f"t_s × the number of samples k = 1..N "
                       f"with |Vo − V_ref| > {b * 100:g} % of V_ref",
                       short=f"outside {_band(b)}") for b in BANDS]
    return out


def _events() -> list[MetricSpec]:
    rec, settle = f"{RECOVERY_BAND * 100:g} %", f"{SETTLING_BAND * 100:g} %"
    sc = f"{SC_RETURN_W * 1e-6:g} MW"
    return [
        MetricSpec("recovery_time_mean_s", f"voltage recovery time (|Vo − V_ref| < {rec} at "
                   f"the samples), mean over events", "s", "lower", ".3g", "samples",
                   f"mean over the events that recovered of the time after which Vo stays "
                   f"within {rec} of V_ref until the next event", short="recovery",
                   missing=f"the bus never came back within {rec} of V_ref and stayed there "
                   f"(droop's steady offset; CS-II's economic trade-off)", log_scale=True),
        MetricSpec("events_not_recovered", "events not recovered", "", "lower", "d", None,
                   f"events after which Vo did not settle within {rec} before the next one",
                   short="not recovered"),
        MetricSpec("power_settling_time_mean_s", f"DGU power settling time (within {settle}), "
                   f"mean over events", "s", "lower", ".3g", None,
                   f"mean over the events where every resistive unit settled of the time "
                   f"after which its power stays within {settle} of its final value",
                   short="power settling", missing=f"no event after which every resistive "
                   f"unit settled within {settle} before the next one"),
        MetricSpec("sc_return_time_mean_s", f"SC return time (|P_SC| < {sc}), mean over events",
                   "s", "lower", ".3g", None, f"mean over the events where the supercapacitors "
                   f"returned of the time after which |P_SC| < {sc}", short="SC return",
                   missing=f"the supercapacitors did not return below {sc} before the next "
                   f"event"),
        MetricSpec("sharing_ratio.<pair>", "sharing ratio {pair}, steady state", "", None,
                   ".3f", None, f"P_first / P_other of two units of one kind, the mean over "
                   f"the last {SHARING_WINDOW:g} s before each event, over the steady windows",
                   short="sharing ratio {pair}", missing="no steady window with both units "
                   "connected"),
        MetricSpec("power_balance_max_W", "power balance residual, max", "W", "lower", ".3g",
                   None, "largest residual of the bus energy balance over an interval",
                   short="balance residual"),
        MetricSpec("operating_cost", "operating cost ∫ Σ ψ_k I_k² dt", "ψ·A²·s", "lower", ".6g",
                   None, "∫ Σ_k ψ_k I_k² dt over the run", short="operating cost"),
    ]


def _solver() -> list[MetricSpec]:
    q = {"median": "median", "p95": "95th percentile", "max": "max"}
    return [
        *(MetricSpec(f"solve_time_ms.{k}", f"solve time per step, {words}", "ms", "lower",
                     ".2f", None, f"{words} of the wall time of the controller's solve per "
                     f"step (0 without a solver)", short=f"solve {k}") for k, words in q.items()),
        MetricSpec("iterations.mean", "solver iterations per step, mean", "", "lower", ".3g",
                   None, "solver iterations per step (SQP steps for sqp/rti)",
                   short="iterations mean"),
        MetricSpec("iterations.max", "solver iterations per step, max", "", "lower", "d", None,
                   "most solver iterations of a step", short="iterations max"),
        MetricSpec("solver_failures", "solver failures (fallback steps)", "", "lower", "d",
                   None, "steps whose solve failed (each then fell back)", short="fallbacks"),
        MetricSpec("fallbacks.fallback_shift", "steps with the shifted previous plan "
                   "(fallback_shift)", "", "lower", "d", None, "steps whose solve failed and "
                   "the shifted previous plan was applied", short="fallback_shift"),
        MetricSpec("fallbacks.fallback_droop", "steps with droop only (fallback_droop)", "",
                   "lower", "d", None, "steps whose solve failed with no plan left: δV = 0 "
                   "was applied", short="fallback_droop"),
        MetricSpec("max_slack_V", "largest slack of the voltage band in a plan", "V", "lower",
                   ".3g", None, "largest violation of the soft ±band |Vo − V_ref| ≤ band·V_ref "
                   "in any applied plan", short="max band slack"),
        MetricSpec("max_slack_A", "largest slack of a unit limit in a plan", "A", "lower",
                   ".3g", None, "largest violation of a soft unit limit (current or power "
                   "rating, ramp, state-of-charge window; each row in amperes) in any applied "
                   "plan", short="max limit slack"),
        MetricSpec("overruns.count", "solves longer than the sample time t_s", "", "lower", "d",
                   None, "steps whose solve took longer than t_s", short="overruns"),
        MetricSpec("overruns.worst_ms", "longest solve over t_s", "ms", "lower", ".1f", None,
                   "the longest of the solves over t_s (0 if none)", short="worst overrun"),
        MetricSpec("overruns.worst_at_s", "time of the longest solve over t_s", "s", None,
                   ".3f", None, "when the longest solve over t_s happened",
                   short="time of worst overrun", missing="no solve took longer than t_s"),
    ]


def _solver_record() -> list[MetricSpec]:
    return [
        MetricSpec("solver.requested", "solver path asked for", "", None, "s", None,
                   "the nmpc.solver asked for (for linear-mpc its QP solver)",
                   short="solver asked for", source="solver"),
        MetricSpec("solver.used", "solver path used", "", None, "s", None,
                   "the path that ran (sqp where auto picked it, fatrop where fatrop-codegen "
                   "found no C compiler)", short="solver used", source="solver"),
        MetricSpec("solver.compiled", "solver compiled to C", "", None, "s", None,
                   "whether the solver's functions ran compiled to C", short="compiled",
                   source="solver"),
        MetricSpec("solver.fallback", "why the solver ran without (part of) its compiled code",
                   "", None, "s", None, "why a compiled path ran without compiled code, or part "
                   "of it without (null if it did not)", short="not compiled",
                   missing="not a fallback", source="solver"),
        MetricSpec("solver.condensing", "how the SQP condenses its QP", "", None, "s", None,
                   "symbolic (one expression of the horizon) or structured (stage by stage in "
                   "dense blocks), for the SQP paths; null for the others", short="condensing",
                   missing="not an SQP path", source="solver"),
        MetricSpec("solver.reason", "why auto picked the path it did", "", None, "s", None,
                   "why auto picked the path that ran, by the problem's structure and size "
                   "(null where a path was named)", short="chosen because",
                   missing="a path was named", source="solver"),
    ]


def _plant_integrator() -> list[MetricSpec]:
    return [
        MetricSpec("plant_integrator.method", "plant integrator asked for", "", None, "s",
                   None, "simulation.integrator: auto (compiled DOP853 steps, certified) or "
                   "cvodes", short="plant integrator", source="integrator"),
        MetricSpec("plant_integrator.explicit_segments", "segments by the compiled DOP853 "
                   "steps", "", None, "d", None, "segments whose every step passed its error "
                   "test at the run's rtol and atol", short="DOP853 segments", source="integrator"),
        MetricSpec("plant_integrator.cvodes_segments", "segments by CVODES", "", None, "d",
                   None, "segments integrated by CVODES: every one under cvodes, under auto "
                   "those with a step that failed its error test", short="CVODES segments",
                   source="integrator"),
        MetricSpec("plant_integrator.reason", "why the plant ran on CVODES alone", "", None,
                   "s", None, "why auto ran without the compiled steps (no C compiler, a "
                   "failed compilation); null if it had them", short="CVODES alone",
                   missing="the compiled steps were available", source="integrator"),
    ]


def _limits() -> list[MetricSpec]:
    rating = f"{RATING_TOLERANCE * 100:g} %"
    return [
        MetricSpec("energy_delivered_MJ.<unit>", "energy delivered by {unit}", "MJ", None,
                   ".2f", None, "∫ Vo·I dt {unit} delivered to the bus (negative: absorbed)",
                   short="energy {unit}"),
        MetricSpec("ramp.<unit>.max_MW_per_s", "largest sampled ramp of {unit}", "MW/s",
                   "lower", ".3g", None, "the largest sampled V_ref·|ΔI|/t_s of {unit} while "
                   "connected", short="ramp {unit}"),
        MetricSpec("ramp.<unit>.limit_MW_per_s", "ramp limit of {unit}", "MW/s", None, ".3g",
                   None, "the ramp limit of {unit}", short="ramp limit {unit}"),
        MetricSpec("ramp.<unit>.exceeded_s", "time {unit} ramped faster than its limit", "s",
                   "lower", ".2f", None, "time with the sampled ramp of {unit} above its limit",
                   short="ramp exceeded {unit}"),
        MetricSpec("ramp.<unit>.max_excess_pct", "largest ramp of {unit} above its limit", "%",
                   "lower", ".3g", None, "how far the largest ramp of {unit} exceeds its limit",
                   short="ramp excess {unit}"),
        *(MetricSpec(f"soc.<unit>.{k}", f"state of charge of {{unit}}, {words}", "", None,
                     ".3f", None, f"the {words} state of charge of {{unit}} (a fraction of "
                     f"E_max)", short=f"SOC {words} {{unit}}")
          for k, words in (("min", "minimum"), ("max", "maximum"), ("final", "final"))),
        MetricSpec("soc.<unit>.violation", "largest excursion of the state of charge of {unit} "
                   "beyond its bounds", "", "lower", ".3g", None, "the largest excursion of "
                   "the state of charge of {unit} beyond [soc_min, soc_max]",
                   short="SOC violation {unit}"),
        MetricSpec("soc.<unit>.outside_s", "time the state of charge of {unit} spent outside "
                   "its bounds", "s", "lower", ".2f", None, f"time with the state of charge "
                   f"of {{unit}} beyond its bounds by more than {SOC_TOLERANCE:g}",
                   short="SOC outside {unit}"),
        MetricSpec("rating.<unit>.max_current_pct", "largest current of {unit}, of its rating "
                   "I_max", "%", "lower", ".3g", None,
                   "the largest |I|/I_max of {unit} at the samples k = 1..N",
                   short="current {unit}"),
        MetricSpec("rating.<unit>.max_power_pct", "largest power of {unit}, of its rating "
                   "P_max", "%", "lower", ".3g", None,
                   "the largest |P|/P_max of {unit} at the samples k = 1..N",
                   short="power {unit}"),
        MetricSpec("rating.<unit>.exceeded_s", "time {unit} ran above its rating", "s", "lower",
                   ".2f", None, f"time with {{unit}} above its current or power rating by more "
                   f"than {rating}", short="over rating {unit}"),
    ]


def _stability() -> list[MetricSpec]:
    """The final point's least stable mode, an oscillation's growth (metrics/stability.py)."""
    osc = "the stretch whose continuous peak-to-peak bus voltage grows fastest"
    none = "no oscillation grows"
    return [
        MetricSpec("final_mode.time_s", "time of the final operating point", "s", None, ".3f",
                   None, "the end of the run, where its equilibrium is taken",
                   short="final point at", missing="a run without samples"),
        MetricSpec("final_mode.exists", "final operating point exists", "", None, "s", None,
                   "whether the plant has an equilibrium under the last input and the final "
                   "loads, in its last topology", short="final point exists",
                   missing="a run without samples"),
        MetricSpec("final_mode.stable", "final operating point stable", "", None, "s", None,
                   "whether every mode acting on the buses decays there (Re λ ≤ 1e-3 1/s)",
                   short="final point stable", missing="a run without samples"),
        MetricSpec("final_mode.growth_per_s", "growth rate of the least stable final mode",
                   "1/s", "lower", ".4g", None, "Re λ of the least stable eigenvalue of "
                   "∂f/∂x at the final operating point (negative: it decays)",
                   short="final mode growth", missing="no final operating point"),
        MetricSpec("final_mode.frequency_Hz", "frequency of the least stable final mode",
                   "Hz", None, ".4g", None, "|Im λ|/2π of that eigenvalue",
                   short="final mode frequency", missing="no final operating point"),
        MetricSpec("growing_oscillation.from_s", "start of a growing oscillation, continuous",
                   "s", None, ".3f", "continuous", f"start of the second half of {osc}",
                   short="growing from", missing=none),
        MetricSpec("growing_oscillation.to_s", "end of a growing oscillation, continuous",
                   "s", None, ".3f", "continuous", f"end of {osc}", short="growing to",
                   missing=none),
        MetricSpec("growing_oscillation.peak_to_peak_start_V",
                   "continuous peak-to-peak bus voltage where it starts to grow", "V", None, ".3g",
                   "continuous", "the fit of its peak-to-peak at the start of the half judged",
                   short="growing p-p start", missing=none),
        MetricSpec("growing_oscillation.peak_to_peak_end_V",
                   "continuous peak-to-peak bus voltage it grows to", "V", "lower", ".3g",
                   "continuous",
                   "the fit of its peak-to-peak at the end of the half judged",
                   short="growing p-p end", missing=none),
        MetricSpec("growing_oscillation.growth_per_s", "growth rate of the continuous oscillation",
                   "1/s", "lower", ".4g", "continuous", "σ of the least-squares fit "
                   "log p_k ≈ a + σ t_k of the peak-to-peak p_k per sample interval",
                   short="growth rate",
                   missing=none),
    ]


def _estimation() -> list[MetricSpec]:
    def spec(key: str, label: str, unit: str, better: Any, text: str, short: str = "",
             where: Where | None = None) -> MetricSpec:
        return MetricSpec(f"estimation.{key}", label, unit, better, ".3g", where, text,
                          short=short, source="estimation")

    steady = ("the mean, over the windows between load events of at least 1 s, of "
              "|mean Vo − V_ref| over the last half of each window")
    return [
        spec("estimator", "estimator", "", None, "the estimator in the measurement step "
             "([estimation] estimator)"),
        spec("offset_V", "steady offset of Vo with the estimator, at the samples", "V", "lower",
             steady, short="Vo offset", where="samples"),
        spec("offset_without_V", "steady offset of Vo without an estimator, at the samples",
             "V", "lower", f"{steady}, in the run beside it: the full state measured, no "
                           f"estimator", short="Vo offset without", where="samples"),
        spec("offset_removed_V", "steady offset removed by the estimator, at the samples",
             "V", "higher", "offset_without_V − offset_V", short="offset removed",
             where="samples"),
        spec("rmse_V", "RMS error of the estimated voltages, at the samples", "V", "lower",
             "bus voltages and V_C, estimated against the plant's", where="samples"),
        spec("rmse_A", "RMS error of the estimated currents, at the samples", "A", "lower",
             "unit and line currents, estimated against the plant's"),
        spec("rmse_load_W", "RMS error of the estimated loads, at the samples", "W", "lower",
             "the loads the filter's model needs against the plant's (under a model error "
             "not the load deviation itself, docs/nmpc.md §12)"),
        spec("step_us.median", "estimator step, median", "µs", "lower",
             "wall time of one estimator step", short="estimator median"),
        spec("step_us.worst", "estimator step, worst", "µs", "lower",
             "wall time of the longest estimator step", short="estimator worst"),
    ]


def _degradation(by_key: dict[str, MetricSpec]) -> list[MetricSpec]:
    parts = (("with_uncertainty", "with uncertainty"),
             ("nominal", "nominal run (no uncertainty)"),
             ("change", "change under uncertainty"))
    return [MetricSpec(f"degradation.{key}.{part}", f"{inner.label}, {words}", inner.unit,
                       inner.better, inner.fmt, inner.where,
                       f"{inner.label}: the run with noise and model error, a second run "
                       f"without, and the change (with − nominal)",
                       short=f"{inner.brief}, {words}", source="uncertainty")
            for key in DEGRADATION_METRICS for inner in (by_key[key],) for part, words in parts]


BUS_METRICS = ("Vo_min", "Vo_max", *(band_key(b) for b in BANDS), "voltage_mape_pct",
               "voltage_mape_continuous_pct")
"""The voltage figures ``summary.json`` gives for every bus of a network (``buses.<bus>.…``,
:func:`shipgrid.metrics.network.bus_metrics`), beside its ``dead_s``."""


def _buses(by_key: dict[str, MetricSpec]) -> list[MetricSpec]:
    dead = MetricSpec("buses.<bus>.dead_s", "bus {bus}: time dead (no source)", "s", "lower",
                      ".2f", None, "t_s × the samples at which bus {bus} was dead "
                      "(blacked out)", short="{bus} dead")
    return [dead, *(MetricSpec(f"buses.<bus>.{key}", f"bus {{bus}}: {inner.label}", inner.unit,
                               inner.better, inner.fmt, inner.where,
                               f"{inner.description}, of bus {{bus}} over the time it is live",
                               short=f"{{bus}} {inner.short or inner.label}")
                    for key in BUS_METRICS for inner in (by_key[key],))]


def _studies() -> list[MetricSpec]:
    return [
        MetricSpec(SAVING_COLUMN, "operating-cost saving vs the reference cell", "%", "higher",
                   ".3g", None, "(1 − cost / cost of the reference cell) × 100",
                   short="saving vs reference", source="sweep"),
        MetricSpec(saving_key("<reference>"), "operating-cost saving vs {reference}", "%",
                   "higher", ".3g", None, "(1 − cost / cost of {reference}) × 100",
                   short="saving vs {reference}", source="compare"),
        MetricSpec("rating_excess_max_A", "largest unit current above its rating", "A", "lower",
                   ".1f", None, "max over the samples of max_i (I_i − I_hi,i, I_lo,i − I_i)⁺",
                   short="rating excess", source="compare"),
        MetricSpec("time_over_rating_s", "time with a unit over its rating", "s", "lower",
                   ".3g", None, f"t_s × the samples k = 1..N with any unit above its current "
                   f"or power rating by more than {RATING_TOLERANCE * 100:g} %",
                   short="over rating", source="compare"),
    ]


def _build() -> tuple[MetricSpec, ...]:
    specs = [*_voltage(), *_events(), *_solver(), *_solver_record(), *_plant_integrator(),
             *_limits(), *_stability(), *_estimation()]
    by_key = {s.key: s for s in specs}
    specs += _degradation(by_key) + _buses(by_key)
    specs += _studies()
    keys = [s.key for s in specs]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise RuntimeError(f"metric keys registered twice: {dup}")
    return tuple(specs)


METRICS: tuple[MetricSpec, ...] = _build()
"""Every metric, in the order tables show them."""

_BY_KEY = {s.key: s for s in METRICS if not s.is_pattern}
_PATTERNS = tuple(s for s in METRICS if s.is_pattern)


def _group_ranks() -> dict[str, int]:
    ranks: dict[str, int] = {}
    for rank, spec in enumerate(METRICS):
        ranks.setdefault(spec.key.split(".", 1)[0], rank)
    return ranks


_GROUP_RANK = _group_ranks()


def find_metric(key: str, sources: Collection[str] | None = None) -> MetricSpec | None:
    """The spec of ``key`` (a pattern's, resolved to ``key``), or None if none is registered.

    ``sources`` restricts the search to those :attr:`MetricSpec.source` values.
    """
    spec = _BY_KEY.get(key)
    if spec is None:
        spec = next((m for p in _PATTERNS if (m := p.match(key)) is not None), None)
    if spec is not None and sources is not None and spec.source not in sources:
        return None
    return spec


def metric_keys(sources: Collection[str] | None = None) -> list[str]:
    """Every registered key (patterns with their ``<part>``), in table order."""
    return [s.key for s in METRICS if sources is None or s.source in sources]


def metric(key: Any, sources: Collection[str] | None = None) -> MetricSpec:
    """The spec of the metric ``key``.

    Raises
    ------
    UnknownMetricError
        (a :class:`~shipgrid.errors.ConfigError` and a KeyError) for a key the registry does
        not know, naming the nearest known key.
    """
    known_sources = typing.get_args(Source)
    if sources is not None and (isinstance(sources, str)
                                or not set(sources) <= set(known_sources)):
        raise ConfigError(f"sources must be a collection of {known_sources}, got {sources!r}")
    spec = find_metric(key, sources) if isinstance(key, str) else None
    if spec is None:
        known = metric_keys(sources)
        hint = difflib.get_close_matches(str(key), known, n=1)
        extra = f"; did you mean {hint[0]!r}?" if hint else f"; one of {tuple(known)}"
        raise UnknownMetricError(f"unknown metric {key!r}{extra}")
    return spec


def table_rank(key: str) -> int:
    """Where ``key`` goes in a table: the position of its group in :data:`METRICS`.

    The group is the top-level key (``solve_time_ms`` of ``solve_time_ms.median``); an
    unknown key goes after every known one.
    """
    return _GROUP_RANK.get(key.split(".", 1)[0], len(METRICS))
