"""The estimator a run asks for, checked before it starts, and what it reports after.

:func:`make_observer` builds the ``[estimation]`` estimator on the controller's model, for
the measurement's delay and the topologies the run's events produce, and refuses, in one
line naming why, what it cannot estimate at t = 0: an undetectable disturbance or state
(:meth:`~.model.AugmentedModel.undetectable`); a loss of detectability after an event is
recorded instead (:attr:`~.base.Estimator.lost`), and degrades the run.
:func:`estimation_summary` is ``estimation`` in ``summary.json``: the estimates against
the plant's truth at the times they are of, the steady offsets of the bus voltage, the
filter's time per step, its innovation test and what became undetectable.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..errors import ConfigError
from ..plant.events import Event
from ..plant.model import GridModel
from ..results import SimulationResult
from .base import Estimator
from .ekf import ExtendedKalmanFilter
from .mhe import MovingHorizonEstimator
from .model import AugmentedModel
from .settings import EstimationSettings

STEADY_FRACTION = 0.5
"""The steady part of a constant-load window: its last half."""
MIN_WINDOW_S = 1.0
"""Constant-load windows shorter than this (s) have no steady part."""


def make_observer(settings: EstimationSettings, model: GridModel, t_s: float,
                  rows: Sequence[int], x0: FloatArray, d0: FloatArray, *,
                  elements: int = 2, degree: int = 3, delay: int = 0,
                  events: Sequence[Event] = ()) -> Estimator | None:
    """The estimator ``settings`` names on ``model`` (the controller's), or None for none.

    Parameters
    ----------
    settings
        The ``[estimation]`` table.
    model
        The controller's own model (a model error included).
    t_s
        The sampling interval (s).
    rows
        The measured states (:meth:`~shipgrid.loop.measurement.MeasurementSettings.rows`).
    x0, d0
        The operating point at t = 0 and its loads: the filter's prior and where the
        detectability is tested (δV = 0).
    elements, degree
        The NMPC's Radau discretisation, which the filter's model shares.
    delay
        ``measurement.delay`` (samples): the estimator runs at the measurement's time and
        predicts its estimate forward (:mod:`.base`).
    events
        The run's plant events: the estimator's models of the topologies they produce are
        built here, before the run, and it follows them when told (:mod:`.base`).

    Raises
    ------
    ConfigError
        One line naming why: the undetectable state or disturbance at t = 0, or a bad
        ``measurement.delay``.
    """
    if not settings.active:
        return None
    aug = AugmentedModel(model, t_s, tuple(int(r) for r in rows), elements, degree)
    lost = aug.undetectable(np.asarray(x0, float), np.zeros(model.nu), np.asarray(d0, float))
    if lost is not None:
        raise ConfigError(f"measurement.signals: with {', '.join(aug.names[r] for r in rows)} "
                          f"measured, {lost} is undetectable (the augmented model fails the "
                          f"PBH rank test at the t = 0 operating point): measure a signal it "
                          f"moves")
    kind = MovingHorizonEstimator if settings.estimator == "mhe" else ExtendedKalmanFilter
    return kind(aug, settings, x0, d0, delay=delay, events=events)


def steady_offsets(result: SimulationResult, breakpoints: Sequence[float]) -> list[float]:
    """Mean Vo − V_ref (V; on a network over the live buses) in the steady part of every window.

    The windows are the stretches between ``breakpoints`` (the schedule's and the events')
    at least :data:`MIN_WINDOW_S` long; the steady part is the last :data:`STEADY_FRACTION`
    of each, at the samples.
    """
    edges = [0.0, *sorted(b for b in breakpoints if 0.0 < b < result.t[-1]), float(result.t[-1])]
    model, v_ref = GridModel(result.grid), result.grid.V_ref
    vo = result.x[:, model.bus_slice]
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b - a < MIN_WINDOW_S:
            continue
        pick = (result.t >= b - STEADY_FRACTION * (b - a)) & (result.t < b)
        if pick.any():
            out.append(float(np.mean(vo[pick] - v_ref)))
    return out


def _rmse(a: FloatArray, b: FloatArray) -> float | None:
    return float(np.sqrt(np.mean((a - b) ** 2))) if a.size else None


def state_rmse(model: GridModel, estimates: FloatArray, truth: FloatArray
               ) -> tuple[float | None, float | None]:
    """(RMSE of the voltage states, of the current states) of ``estimates`` against ``truth``.

    The voltages: the bus voltages and the V_C; the currents: the units' and lines'; both
    arrays one row per sample (None where there are none).
    """
    volts = np.r_[np.arange(model.nx)[model.bus_slice], np.arange(model.nx)[model.vc_slice]]
    amps = np.arange(model.nx)[model.current_slice]
    return (_rmse(estimates[:, volts], truth[:, volts]),
            _rmse(estimates[:, amps], truth[:, amps]))


def estimation_summary(observer: Estimator, result: SimulationResult,
                       without: SimulationResult | None,
                       breakpoints: Sequence[float]) -> dict[str, Any]:
    """``estimation`` in ``summary.json``: what the estimator got right, and what it cost.

    Parameters
    ----------
    observer
        The run's estimator, with its estimates.
    result
        The run: its states are the plant's truth at the samples, its loads the plant's.
    without
        The same run without the estimator (the full state measured), or None.
    breakpoints
        The schedule's breakpoints and the events' times (:func:`steady_offsets`).

    Returns
    -------
    dict
        ``estimator``; ``delay_samples``, the measurement delay d; ``rmse_V``, ``rmse_A``
        (the voltage and current states handed to the controller, x̂_{k|k−d}, against the
        plant's at t_k) and ``rmse_load_W`` (each bus's load, the forecast's plus p̂,
        :attr:`~.base.EstimatorRecord.loads`, against the plant's just after t_k);
        ``rmse_filtered_V``, ``rmse_filtered_A``, the estimates at the measurement's time,
        x̂_{k−d|k−d}, against the plant's at t_{k−d} (the same as ``rmse_V``, ``rmse_A``
        without a delay);
        ``offset_V`` and ``offset_without_V``, the mean |Vo − V_ref| of the steady windows
        with and without it, ``offset_removed_V`` their difference;
        ``step_us`` median and worst of the estimator's steps; ``compiled`` (or why not);
        ``failures`` the samples whose estimate fell back (the MHE's on its EKF's);
        ``innovation`` the innovation test (:meth:`~.base.Estimator.innovation_test`);
        ``undetectable``, every loss of detectability after an event
        (:attr:`~.base.Estimator.lost`).
    """
    record = observer.record()
    n = record.samples(result)
    offsets = [abs(v) for v in steady_offsets(result, breakpoints)]
    base = None if without is None else [abs(v) for v in steady_offsets(without, breakpoints)]
    offset = float(np.mean(offsets)) if offsets else None
    offset_without = float(np.mean(base)) if base else None
    times = record.times * 1e6
    model = observer.aug.model
    rmse_v, rmse_a = state_rmse(model, record.states[:n], result.x[:n])
    filtered_v, filtered_a = state_rmse(model, record.filtered[:n],
                                        result.x[record.measured_at(result)])
    return {
        "estimator": observer.name,
        "delay_samples": record.delay,
        "rmse_V": rmse_v,
        "rmse_A": rmse_a,
        "rmse_filtered_V": filtered_v,
        "rmse_filtered_A": filtered_a,
        "rmse_load_W": _rmse(record.loads[:n], result.bus_loads[:n]),
        "offset_V": offset,
        "offset_without_V": offset_without,
        "offset_removed_V": (None if offset is None or offset_without is None
                             else offset_without - offset),
        "step_us": {"median": float(np.median(times)) if times.size else None,
                    "worst": float(np.max(times)) if times.size else None},
        "compiled": observer.compiled_reason is None,
        "failures": observer.failures,
        "innovation": observer.innovation_test(),
        "undetectable": list(record.lost),
    }
