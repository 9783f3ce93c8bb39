"""The closed loop: forecast, step, integrate the segments, record, check.

The loop is assembled from named parts (:mod:`shipgrid.loop`): the run's plan (the
profile with its sheds, the sample and breakpoint times, the t = 0 operating point), the
fault schedule, the plant (:class:`~shipgrid.loop.plant.Plant`; shipgrid's own integrates the
model of docs/model.md §3, §5 at tight tolerance), the measurement step and the recorder.
The controller is called at every t_k = k·t_s; its input is held on [t_k, t_k+1). The
integration is restarted exactly at every load breakpoint and event, including one inside a
sampling interval, so that no step of the integrator straddles a discontinuity.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import fields, replace
from typing import Any

import numpy as np

from .arrays import FloatArray
from .config_check import number
from .controllers.base import (
    Action,
    Adaptive,
    Controller,
    ModelBased,
    Preparing,
    Preview,
    StepStats,
)
from .errors import ConfigError, ControllerError, SolverError
from .excursions import LEVELS
from .loop.faults import FaultSchedule
from .loop.measurement import Measurement, Observer
from .loop.plan import RunPlan
from .loop.plant import ModelPlant, Plant
from .loop.recorder import Recorder
from .loop.timing import building, one_blas_thread
from .plant.events import Event
from .plant.grid import Grid
from .plant.model import GridModel
from .plant.profiles import LoadProfile
from .plant.uncertainty import MeasurementNoise
from .results import SimulationResult, WallClock
from .settings import SimulationSettings

COLLAPSE_FRACTION = 0.5
"""The run ends as a voltage collapse if Vo falls below this fraction of V_ref."""

_STOP = threading.Event()
_LOOPING = threading.Event()


def request_stop() -> None:
    """Ask the running simulation to stop after its current step and return what it has.

    Each run clears the request as it starts, so that a stop asked of one run never stops
    the next.
    """
    _STOP.set()


def stop_requested() -> bool:
    """Whether :func:`request_stop` was called since the present run started."""
    return _STOP.is_set()


def stop_or_interrupt() -> None:
    """For SIGINT and SIGTERM handlers: stop a run's loop after its step, else interrupt.

    Inside the loop of :func:`close_loop` the request is only noted: the loop ends at the
    end of the step it is in, with its recorder whole, and returns the run so far (an
    exception raised at an arbitrary point of the step could leave a step half recorded,
    or be turned by native code into another error). Outside it (building, compiling,
    writing) KeyboardInterrupt is raised at once.
    """
    request_stop()
    if not _LOOPING.is_set():
        raise KeyboardInterrupt


@contextmanager
def _looping() -> Iterator[None]:
    """Within the block a run's loop is going: SIGINT and SIGTERM stop it after its step.

    The shipgrid commands' handlers see it through :func:`stop_or_interrupt`. So that Ctrl-C
    in a script or a notebook does too, Python's own SIGINT handler (KeyboardInterrupt at
    whatever line is running) is replaced by :func:`stop_or_interrupt` for the block, when
    this is the main thread.
    """
    ours = (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler)
    if ours:
        signal.signal(signal.SIGINT, lambda signum, frame: stop_or_interrupt())
    _LOOPING.set()
    try:
        yield
    finally:
        _LOOPING.clear()
        if ours:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def simulate(grid: Grid, controller: Controller, profile: LoadProfile,
             settings: SimulationSettings | None = None, *, x0: FloatArray | None = None,
             events: Sequence[Event] = (), noise: MeasurementNoise | None = None,
             progress: Callable[[int, int], None] | None = None,
             checkpoint: Callable[[SimulationResult], None] | None = None,
             checkpoint_every: int = 50, levels: Sequence[float] = LEVELS,
             **changes: Any) -> SimulationResult:
    """Simulate the closed loop of ``grid`` under ``controller`` and the loads of ``profile``.

    Parameters
    ----------
    grid
        The plant.
    controller
        Called at every t_k; see :class:`~shipgrid.controllers.base.Controller`.
    profile
        The loads d(t) = [P_CPL(t), P_PPL(t)] (on a network, per bus).
    settings
        Length, sampling, integrator and detection delay of the run
        (:class:`~shipgrid.settings.SimulationSettings`; its defaults if None).
    x0
        Initial plant state; default the droop equilibrium for the load at t = 0
        (docs/model.md §8); :class:`~shipgrid.errors.VoltageCollapseError` if none exists.
    events
        Faults and load sheds (:mod:`shipgrid.plant.events`), applied to the plant exactly at
        their time (the integration restarts there). A controller that is
        :class:`~shipgrid.controllers.base.Adaptive` is handed its own model (its ``model``,
        or the plant's if it has none) with the same events applied once it is told of them
        (:mod:`shipgrid.loop.faults`); the time it takes to adapt counts in the solve time of
        that step, as on a real controller.
    noise
        Measurement noise added to the state the controller sees (not to the plant).
    progress
        Called as ``progress(k, N)`` after each step.
    checkpoint
        Called with the partial result every ``checkpoint_every`` steps, so that a caller can
        save what is computed while a long run goes on.
    levels
        The bands (fractions of V_ref) whose excursions every bus records on the continuous
        trajectory (:mod:`shipgrid.excursions`; the result's ``excursions``).
    **changes
        Fields of ``settings`` to change, by name (``t_final``, ``t_s``, ``dense_dt``,
        ``rtol``, ``atol``, ``integrator``, ``detection_delay``), checked as a scenario's are.

    Returns
    -------
    SimulationResult
        With ``complete=False`` and the part computed so far if the bus voltage collapsed,
        the integrator failed, the controller failed, or the run was interrupted. Its
        ``wall_time`` says where the time went (:class:`~shipgrid.results.WallClock`).
    """
    plan = RunPlan.build(grid, profile, _changed(settings or SimulationSettings(), changes),
                         events, x0)
    return close_loop(plan, controller, measurement=Measurement(noise), progress=progress,
                      checkpoint=checkpoint, checkpoint_every=checkpoint_every, levels=levels)


@one_blas_thread()
def close_loop(plan: RunPlan, controller: Controller, *,
               plant: Plant | Callable[[RunPlan], Plant] | None = None,
               measurement: Measurement | None = None, observer: Observer | None = None,
               progress: Callable[[int, int], None] | None = None,
               checkpoint: Callable[[SimulationResult], None] | None = None,
               checkpoint_every: int = 50, levels: Sequence[float] = LEVELS
               ) -> SimulationResult:
    """Run ``plan`` under ``controller``: :func:`simulate` from a plan made beforehand.

    At every sample t_k: the controller is told of the faults due (adapting if it can),
    receives the measurement and the load forecast, and answers δV; the plant advances
    over the interval's segments (split at the breakpoints and events inside) under that
    δV held; the recorder keeps the trajectory; the run stops at a collapse, a failure or a
    stop request, keeping what it computed. ``plant`` is shipgrid's own model of
    ``plan.grid`` (:class:`~shipgrid.loop.plant.ModelPlant`) unless another is given, or
    a function that builds one from ``plan`` (an FMU's, whose loading and initialisation
    are then booked under the run's ``build`` time); ``measurement`` the full state, exact,
    unless given. The run keeps BLAS on one thread
    (:func:`~shipgrid.loop.timing.one_blas_thread`). An ``observer`` (an estimator) turns
    the measured signals into the state and forecast the controller receives, and is told of
    every input it answers, and follows the faults when the controller is told of them
    (:func:`_told`); without one the measurement must be the full state.

    Raises
    ------
    ConfigError
        If the measurement leaves states out and no observer reconstructs them, or the
        observer assumes another delay than the measurement's.
    """
    every = int(number(checkpoint_every, "checkpoint_every", minimum=1, integer=True))
    _STOP.clear()
    clock, measurement = WallClock(), measurement or Measurement()
    if observer is None and not measurement.full(plan.model.nx):
        raise ConfigError(unobserved(plan.model, () if measurement.rows is None
                                     else measurement.rows))
    if observer is not None and observer.delay != measurement.delay:
        raise ConfigError(f"measurement.delay = {measurement.delay}, but the estimator "
                          f"{observer.name} assumes {observer.delay} samples: build it with "
                          f"the measurement's delay")
    faults = FaultSchedule(plan, controller.model if isinstance(controller, ModelBased)
                           else plan.model)
    horizon = max(1, int(controller.horizon))
    schedule = plan.schedule(horizon)
    with building(clock):
        if plant is None:
            plant = ModelPlant(plan.model, plan.x0, plan.settings, clock)
        elif not isinstance(plant, Plant):
            plant = plant(plan)
        faults.apply_due(0.0, plant)
        if isinstance(controller, Preparing):  # the problems of the topologies ahead
            controller = controller.prepare(faults.believed)
        memory = controller.start(plan.grid, plant.state, 0.0)
    record = Recorder(plan, controller.name, levels, clock, plant.output_step)
    record.x[0] = plant.state
    loop_start, done, message = time.perf_counter(), 0, "completed"
    try:
        with _looping():
            for k in range(plan.n):
                t_k = float(plan.t[k])
                controller, adapt = _told(faults, t_k, controller, observer)
                live = plant.model.bus_live
                forecast = (schedule[k:k + horizon] if controller.preview is Preview.SCHEDULE
                            else np.repeat(record.loads[k][None, :], horizon, axis=0))
                forecast = forecast * np.repeat(live, 2)  # what a dead bus would draw is shed
                y = measurement.observe(plant.state)
                tic = time.perf_counter()
                if observer is not None:
                    y, forecast = observer.estimate(
                        y if measurement.rows is None else y[measurement.rows], forecast)
                action = controller.step(t_k, y, forecast, memory)
                clock.book("controller", time.perf_counter() - tic + adapt)
                u, memory = _checked_input(action, plan.model, controller.name, t_k), action.memory
                if observer is not None:
                    observer.applied(u)
                record.sample(k, live, u, action.stats, adapt)
                x_end = _integrate(plan, k, u, plant, faults, record, clock)
                done = k + 1
                if progress is not None:
                    progress(done, plan.n)
                if _STOP.is_set():
                    raise KeyboardInterrupt
                if checkpoint is not None and done % every == 0 and done < plan.n:
                    tic = time.perf_counter()
                    checkpoint(record.result(done, f"running: {done} of {plan.n} steps",
                                             plant.model.bus_live, _info(faults, plant)))
                    clock.book("output", time.perf_counter() - tic)
                if (collapse := _collapse(plan, plant.model, x_end, done)) is not None:
                    message = collapse
                    break
    except ControllerError as err:  # the run so far is kept, and says why it stopped
        message = f"stopped at t = {plan.t[done]:.3f} s: {err}"
    except SolverError as err:
        message = (f"interrupted at t = {plan.t[done]:.3f} s" if _STOP.is_set() else
                   _failure_message(plant.model, plan.profile, record.u, plan.t, done, err,
                                    float(record.x[done, 0])))
    except KeyboardInterrupt:
        message = f"interrupted at t = {plan.t[done]:.3f} s"
    result = record.result(done, message, plant.model.bus_live, _info(faults, plant))
    result.wall_time.loop = time.perf_counter() - loop_start - clock.output
    return result


def _told(faults: FaultSchedule, t: float, controller: Controller,
          observer: Observer | None) -> tuple[Controller, float]:
    """The controller and the observer at sample ``t``, told of the faults detected by then.

    A controller that is :class:`~shipgrid.controllers.base.Adaptive` is adapted to its own
    model with them applied; an observer follows them
    (:meth:`~shipgrid.loop.measurement.Observer.follow`). Returns the controller and the
    time that took (0 when nothing new was told). Where neither adapts nor follows, the
    faults are not noticed (their ``detected_at`` stays None).
    """
    if not isinstance(controller, Adaptive) and observer is None:
        return controller, 0.0
    told = faults.notice(t)
    if told is None:
        return controller, 0.0
    tic = time.perf_counter()
    if isinstance(controller, Adaptive):
        controller = controller.adapted(told)
    if observer is not None:
        observer.follow(faults.told_events, t)
    return controller, time.perf_counter() - tic


def _integrate(plan: RunPlan, k: int, u: FloatArray, plant: Plant, faults: FaultSchedule,
               record: Recorder, clock: WallClock) -> FloatArray:
    """Advance ``plant`` over interval ``k`` under ``u`` held, segment by segment.

    The segments end at the interval's load breakpoints and event times (each event applied
    there); the recorder keeps each. Returns the state at t_k+1 before the events there,
    which are applied after it.
    """
    edges = plan.edges(k)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if a > edges[0]:
            faults.apply_due(a, plant)
        loads, x_a = plan.segment_loads(k, a, b), plant.state
        taus, inside = record.grid(a, b)
        tic = time.perf_counter()
        segment = plant.advance(u, *loads, b - a, taus)
        clock.book("plant", time.perf_counter() - tic)
        record.segment(k, a, b, x_a, u, loads, taus, inside, segment)
    x_end = plant.state
    faults.apply_due(edges[-1], plant)
    record.close(k, x_end, plant.state)
    return x_end


def unobserved(model: GridModel, rows: Iterable[int]) -> str:
    """Why a run measuring only the states ``rows`` cannot start without an estimator."""
    measured = {int(i) for i in rows}
    missing = [n for i, n in enumerate(model.state_names) if i not in measured]
    return (f"measurement.signals: {', '.join(missing)} not measured, and the controller "
            f"needs the full state: measure every state (signals = [\"*\"]) or set "
            f"estimation.estimator = \"ekf\" (or \"mhe\") to estimate them")


def _changed(settings: SimulationSettings, changes: dict[str, Any]) -> SimulationSettings:
    """``settings`` with the fields ``changes`` names set, checked as a scenario's are."""
    names = [f.name for f in fields(SimulationSettings)]
    unknown = sorted(set(changes) - set(names))
    if unknown:
        raise ConfigError(f"simulate() got {', '.join(map(repr, unknown))}: the settings it "
                          f"takes by name are the fields of SimulationSettings: "
                          f"{', '.join(names)}")
    return replace(settings, **changes) if changes else settings


def _info(faults: FaultSchedule, plant: Plant) -> dict[str, Any]:
    """The result's ``info``: the events applied, the faults, the plant's integration."""
    return {"events": list(faults.applied), "faults": list(faults.faults),
            "plant_integrator": plant.record()}


def _collapse(plan: RunPlan, model: GridModel, x: FloatArray, done: int) -> str | None:
    """Why the run ends at t_done if a live bus fell below :data:`COLLAPSE_FRACTION` · V_ref.

    None if none did.
    """
    v_live = x[model.bus_slice][model.bus_live > 0]
    if not v_live.size or v_live.min() >= COLLAPSE_FRACTION * plan.grid.V_ref:
        return None
    low = plan.model.bus_state_names[int(np.argmin(
        np.where(model.bus_live > 0, x[model.bus_slice], np.inf)))]
    return (f"voltage collapse at t = {plan.t[done]:.3f} s: {low} = {v_live.min():.1f} V fell "
            f"below {COLLAPSE_FRACTION:.0%} of V_ref")


def _failure_message(model: GridModel, profile: LoadProfile, us: FloatArray, t: FloatArray,
                     done: int, err: SolverError, vo_last: float) -> str:
    """Why the run stopped in interval ``done``.

    The plant equations are singular only at Vo = 0 (the load current P/Vo), so when CVODES
    fails the bus voltage has collapsed: statically, if the load there exceeds what the grid
    can transfer, or dynamically, the constant-power load having destabilised the bus.
    """
    t0 = t[done]
    if done < len(us) and np.all(np.isfinite(us[done])):
        t1 = t0 + (t[1] - t[0])
        peak = max(float(profile.total(b)) for b in (t0, *profile.breakpoints(t0, t1)))
        p_max = model.max_transferable_power(us[done])
        if peak > p_max:
            return (f"voltage collapse at t = {t0:.3f} s: a load of {peak / 1e6:.3f} MW "
                    f"exceeds the maximum transferable power {p_max / 1e6:.3f} MW")
    return (f"voltage collapse at t = {t0:.3f} s: the bus voltage diverged (last sample "
            f"Vo = {vo_last:.1f} V; a constant-power load destabilises the bus) and the plant "
            f"integration failed ({str(err).splitlines()[-1][:120]})")


def _checked_input(action: object, model: GridModel, name: str, t: float) -> FloatArray:
    """The δV of a controller's answer, or a :class:`ControllerError` saying what is wrong."""
    if not isinstance(action, Action):
        raise ControllerError(f"controller {name}: step() must return a shipgrid.Action, got "
                              f"{type(action).__name__} at t = {t:.3f} s")
    if action.stats is not None and not isinstance(action.stats, StepStats):
        raise ControllerError(f"controller {name}: step() returned stats of type "
                              f"{type(action.stats).__name__}; expected a StepStats or None")
    nu = model.nu
    try:
        u = np.asarray(action.u, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        u = np.array([np.nan])
    if u.shape != (nu,) or not np.all(np.isfinite(u)):
        raise ControllerError(f"controller {name}: step() returned δV = {action.u!r} at "
                              f"t = {t:.3f} s; expected {nu} finite numbers (V), one per "
                              f"resistive unit: {', '.join(model.input_names)}")
    return u
