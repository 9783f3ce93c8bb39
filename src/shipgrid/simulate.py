"""The closed loop, in one place: plant integration, sample-and-hold, load breakpoints.

The plant of docs/model.md §3, §5 is integrated at tight tolerance by
:class:`~shipgrid.integration.PlantIntegrator` (compiled explicit steps certified by their
error estimates, or SUNDIALS CVODES). The controller is called at every t_k = k·t_s; its
input is held on [t_k, t_k+1). The integration is restarted exactly at every load
breakpoint, including one inside a sampling interval, so that no step of the integrator
straddles a discontinuity.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from .arrays import FloatArray
from .config_check import number
from .controllers.base import Action, Controller, Preview, StepStats
from .controllers.codegen import compile_clock
from .envelope import EnvelopeRecorder, envelope_step, worst_bus
from .errors import ConfigError, ControllerError, SolverError
from .excursions import LEVELS
from .integration import IntegratorSettings, PlantIntegrator
from .plant.events import (
    Event,
    after,
    check_events,
    detected_at,
    planned_models,
    plant_events,
    with_sheds,
)
from .plant.grid import Grid
from .plant.model import GridModel
from .plant.profiles import LoadProfile
from .plant.uncertainty import MeasurementNoise
from .results import DenseOutput, SimulationResult
from .settings import sample_count

SNAP = 1e-9
"""Breakpoints closer than this fraction of t_s to a sample instant are taken to be on it."""

COLLAPSE_FRACTION = 0.5
"""The run ends as a voltage collapse if Vo falls below this fraction of V_ref."""

_STOP = threading.Event()


def request_stop() -> None:
    """Ask every running simulation to stop after its current step and return what it has.

    For signal handlers: a KeyboardInterrupt raised while a solver runs may be swallowed by
    the solver (CasADi reports it as a failed solve); this flag is not.
    """
    _STOP.set()


def stop_requested() -> bool:
    """Whether :func:`request_stop` was called in this process."""
    return _STOP.is_set()


def simulate(grid: Grid, controller: Controller, profile: LoadProfile, *, t_final: float,
             t_s: float, x0: FloatArray | None = None, dense_dt: float | None = None,
             integrator: IntegratorSettings | None = None,
             events: Sequence[Event] = (),
             detection_delay: float | None = None,
             noise: MeasurementNoise | None = None,
             progress: Callable[[int, int], None] | None = None,
             checkpoint: Callable[[SimulationResult], None] | None = None,
             checkpoint_every: int = 50,
             levels: Sequence[float] = LEVELS) -> SimulationResult:
    """Simulate the closed loop of ``grid`` under ``controller`` and the loads of ``profile``.

    Parameters
    ----------
    grid
        The plant.
    controller
        Called at every t_k; see :class:`~shipgrid.controllers.base.Controller`.
    profile
        The loads d(t) = [P_CPL(t), P_PPL(t)].
    t_final, t_s
        Final time and sampling interval (s); t_final must be a whole multiple of t_s.
    x0
        Initial plant state; default the droop equilibrium for the load at t = 0
        (docs/model.md §8); :class:`~shipgrid.errors.VoltageCollapseError` if none exists.
    dense_dt
        If given, also record the trajectory every ``dense_dt`` seconds.
    integrator
        Plant integrator tolerances and method (:class:`~shipgrid.integration.
        IntegratorSettings`); the result's ``info["plant_integrator"]`` says which
        integrator answered how many segments.
    events
        Faults and load sheds (:mod:`shipgrid.plant.events`), applied to the plant exactly at their
        time (the integration restarts there). A controller with an ``adapted(model)``
        method is handed its own model (its ``model``, or the plant's if it has none) with
        the same events applied once the fault is detected: at the first sample t_k ≥ time
        + detection delay. A model error (the controller's R, L, C off the plant's) thus
        survives the fault: the controller learns the new topology, not the true parameters.
        The time it takes to adapt (rebuild its problem) is counted in the solve time of that
        step, as on a real controller.
    detection_delay
        Delay (s) between a fault (trip, droop change) and the moment a model-based
        controller is told of it; default one sample, t_s. An event's own
        ``detection_delay`` overrides it.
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

    Returns
    -------
    SimulationResult
        With ``complete=False`` and the part computed so far if the bus voltage collapsed,
        the integrator failed, or the run was interrupted (KeyboardInterrupt). Its
        ``info["wall_time_s"]`` says where the time went (s): ``build`` (the controller's
        start: building, compiling and warming up its solver), ``plant`` (the integration,
        and the plant integrators' build: a compilation the first time on a machine),
        ``controller`` (its steps, rebuilds after a fault included), ``loop`` (the closed
        loop after the build, those two included, the checkpoints not) and ``output`` (the
        checkpoints).
    """
    t_s = number(t_s, "simulation.t_s", minimum=0.0, strict=True, unit="s")
    t_final = number(t_final, "simulation.t_final", minimum=0.0, strict=True, unit="s")
    n = sample_count(t_final, t_s)
    checkpoint_every = int(number(checkpoint_every, "checkpoint_every", minimum=1,
                                  integer=True))
    check_events(events, grid)
    profile = with_sheds(profile, events)
    model = GridModel(grid)
    settings = integrator or IntegratorSettings()
    plants: dict[GridModel, PlantIntegrator] = {}

    def plant_of(m: GridModel) -> PlantIntegrator:
        if m not in plants:  # its build counts as plant time, a compilation as compile time
            tic = time.perf_counter()
            with compile_clock() as compiled:
                plants[m] = PlantIntegrator(m, settings)
            clock["plant"] += time.perf_counter() - tic - compiled[0]
            clock["compile"] += compiled[0]
        return plants[m]

    profile.check_buses(grid)
    dead = [grid.bus_names[b] for b in np.flatnonzero(model.bus_live == 0)]
    if dead:
        raise ConfigError(f"grid: {', '.join(map(repr, dead))} "
                          f"{'has' if len(dead) == 1 else 'have'} no generator or battery "
                          f"on {'its' if len(dead) == 1 else 'their'} island at t = 0 (no "
                          f"closed line to one): give it a source or close a line to one")
    if x0 is None:
        x0 = model.operating_point(profile.loads(0.0, grid))
    x0 = np.asarray(x0, dtype=float)
    if (x0.shape != (model.nx,) or not np.all(np.isfinite(x0))
            or np.any(x0[model.bus_slice] <= 0)):
        raise ConfigError(f"x0 must be {model.nx} finite numbers with every bus voltage > 0, "
                          f"got {x0}")

    t = np.arange(n + 1, dtype=float) * t_s
    horizon = max(1, int(controller.horizon))
    means = profile.means(np.arange(n + horizon + 1) * t_s, grid)
    sample_loads = profile.affines(t[:-1], t[1:], grid)  # (d(t_k⁺), ḋ) of every sample
    loads = profile.loads(t, grid)

    pending = plant_events(events)
    inner = _inner_breakpoints([*profile.breakpoints(0.0, n * t_s),
                                *(e.time for e in pending)], t_s, n)
    dense_times = _dense_times(dense_dt, t_final) if dense_dt is not None else None
    rng = noise.generator() if noise is not None else None
    recorder = EnvelopeRecorder(grid.V_ref, envelope_step(
        model.eigenvalues(x0, np.zeros(model.nu), loads[0]), t_s), buses=model.n_buses,
        levels=levels)
    live = np.ones((n, model.n_buses))

    xs = np.full((n + 1, model.nx), np.nan)
    us = np.full((n, model.nu), np.nan)
    cost = np.full(n, np.nan)
    balance = np.full(n, np.nan)
    energy = np.full((n, len(grid.units)), np.nan)
    stats: list[StepStats] = []
    applied: list[dict] = []
    dense_t: list[float] = [0.0] if dense_times is not None else []
    dense_x: list[FloatArray] = [x0] if dense_times is not None else []
    dense_u: list[FloatArray] = []
    plant_model = model
    # the model-based controller's own model (the plant's, or one with a model error) with
    # the same events applied: what it is handed once a fault is detected
    own = getattr(controller, "model", None)
    believed = own if isinstance(own, GridModel) else model
    delay = t_s if detection_delay is None else number(
        detection_delay, "simulation.detection_delay", minimum=0.0, unit="s")
    notices: list[tuple[float, GridModel, dict]] = []  # (detected at, plant model, fault)
    faults: list[dict] = []

    def plant_record() -> dict[str, object]:
        """Which integrator answered how many segments (every plant model of the run)."""
        counts = [p.counts for p in plants.values()]
        reasons = sorted({c.reason for c in counts if c.reason})
        return {"method": settings.method.value,
                "explicit_segments": sum(c.explicit for c in counts),
                "cvodes_segments": sum(c.cvodes for c in counts),
                "reason": "; ".join(reasons) or None}

    def apply_due(tt: float, x: FloatArray) -> FloatArray:
        """Apply every pending plant event with time ≤ tt (to within the snap tolerance)."""
        nonlocal plant_model, believed
        while pending and pending[0].time <= tt + SNAP * t_s:
            e = pending.pop(0)
            was_live = plant_model.bus_live
            plant_model, believed = after(plant_model, e), after(believed, e)
            x = plant_model.dead_state(x)
            applied.append({"time": e.time, **e.to_dict()})
            fault = {**e.to_dict(), "time": e.time, "detected_at": None}
            dead = [grid.bus_names[b] for b in np.flatnonzero(was_live > plant_model.bus_live)]
            if dead:
                fault["blackout"] = {
                    "buses": dead,
                    "shed_W": float(sum(profile.loads(e.time, grid).reshape(-1, 2)[
                        grid.bus_names.index(b)].sum() for b in dead))}
            faults.append(fault)
            notices.append((detected_at(e, delay), believed, fault))
        return x

    def partial(done: int, message: str) -> SimulationResult:
        dense = None
        if dense_times is not None:
            du = dense_u + [dense_u[-1] if dense_u else np.zeros(model.nu)]
            td = np.asarray(dense_t)
            m = min(len(td), len(du))
            dense = DenseOutput(t=td[:m], x=np.asarray(dense_x)[:m], u=np.asarray(du)[:m],
                                loads=profile.loads(td[:m], grid))
        envelopes = [e.head(done) for e in recorder.results()]
        loads[done] = profile.loads(t[done], grid) * np.repeat(plant_model.bus_live, 2)
        return SimulationResult(
            grid=grid, controller=controller.name, t_s=t_s, t=t[: done + 1], x=xs[: done + 1],
            u=us[:done], loads=loads[: done + 1], cost=cost[:done], balance=balance[:done],
            energy=energy[:done],
            envelope=worst_bus(envelopes, live[:done]),
            bus_envelopes=tuple(envelopes) if grid.is_network else (),
            bus_live=live[:done], excursions=recorder.excursions(float(t[done])),
            stats=tuple(stats), dense=dense, complete=done == n and message == "completed",
            message=message, info={"events": list(applied), "faults": list(faults),
                                   "plant_integrator": plant_record()},
        )

    xs[0] = apply_due(0.0, x0)
    clock = {"build": 0.0, "compile": 0.0, "plant": 0.0, "controller": 0.0, "loop": 0.0,
             "output": 0.0}
    tic = time.perf_counter()
    with compile_clock() as compiled:
        plant_of(plant_model)  # the plant's build (and compilation) before the loop
        if hasattr(controller, "prepare"):  # the problems of the topologies ahead, built now
            controller = controller.prepare(planned_models(believed, events))
        memory = controller.start(grid, xs[0], 0.0)
    clock["build"] = time.perf_counter() - tic - compiled[0] - clock["plant"]
    clock["compile"] = compiled[0]
    loop_start = time.perf_counter()
    done, message = 0, "completed"
    try:
        for k in range(n):
            adapt_time = 0.0
            due = [note for note in notices if note[0] <= t[k] + SNAP * t_s]
            if due:
                notices = [note for note in notices if note[0] > t[k] + SNAP * t_s]
                if hasattr(controller, "adapted"):
                    tic = time.perf_counter()
                    controller = controller.adapted(due[-1][1])
                    adapt_time = time.perf_counter() - tic
                    for *_, fault in due:
                        fault["detected_at"] = float(t[k])
            if controller.preview is Preview.SCHEDULE:
                forecast = means[k:k + horizon]
            else:
                forecast = np.repeat(loads[k][None, :], horizon, axis=0)
            live[k] = plant_model.bus_live
            if not live[k].all():  # what a dead bus would draw is shed
                loads[k] *= np.repeat(live[k], 2)
                forecast = forecast * np.repeat(live[k], 2)
            measured = (xs[k].copy() if noise is None or rng is None
                        else noise.apply(xs[k], rng))
            tic = time.perf_counter()
            action = controller.step(float(t[k]), measured, forecast, memory)
            clock["controller"] += time.perf_counter() - tic + adapt_time
            u = _checked_input(action, model, controller.name, t[k])
            memory = action.memory
            if action.stats is not None:
                stats.append(replace(action.stats,
                                     solve_time=action.stats.solve_time + adapt_time))
            us[k] = u
            edges = [t[k], *inner.get(k, ()), t[k + 1]]
            x = xs[k]
            q = np.zeros(2 + len(grid.units))
            for a, b in zip(edges[:-1], edges[1:], strict=True):
                if a > t[k]:
                    x = apply_due(a, x)
                if len(edges) == 2:  # the whole sample: its loads computed for every one at once
                    d0, slope = sample_loads[0][k], sample_loads[1][k]
                else:
                    d0, slope = profile.affine(a, b, grid)
                taus, inside = _segment_grid(dense_times, a, b, recorder.step)
                plant = plant_of(plant_model)
                tic = time.perf_counter()
                traj, qs = plant.segment(x, u, d0, slope, b - a, taus)
                clock["plant"] += time.perf_counter() - tic
                tt = a + (b - a) * np.array([0.0, *taus])
                states = np.vstack([x, traj])
                recorder.add(k, tt, states, u, d0 + slope * (tt - a)[:, None], plant.vo_rate)
                if dense_times is not None:
                    picked = np.searchsorted(taus, _inside_taus(inside, a, b))
                    dense_t.extend(inside)
                    dense_x.extend(traj[picked])
                    dense_t.append(b)
                    dense_x.append(traj[-1])
                x = traj[-1]
                q += qs
            if dense_times is not None:
                dense_u.extend([u] * (len(dense_t) - len(dense_u) - 1))
            cost[k] = q[0]
            energy[k] = q[2:]
            balance[k] = (model.energy_change(xs[k], x) - q[1]) / t_s
            xs[k + 1] = apply_due(t[k + 1], x)
            done = k + 1
            if progress is not None:
                progress(done, n)
            if _STOP.is_set():
                raise KeyboardInterrupt
            if checkpoint is not None and done % checkpoint_every == 0 and done < n:
                tic = time.perf_counter()
                checkpoint(partial(done, f"running: {done} of {n} steps"))
                clock["output"] += time.perf_counter() - tic
            v_live = x[model.bus_slice][plant_model.bus_live > 0]
            if v_live.size and v_live.min() < COLLAPSE_FRACTION * grid.V_ref:
                low = model.bus_state_names[int(np.argmin(
                    np.where(plant_model.bus_live > 0, x[model.bus_slice], np.inf)))]
                message = (f"voltage collapse at t = {t[k + 1]:.3f} s: {low} = "
                           f"{v_live.min():.1f} V fell below {COLLAPSE_FRACTION:.0%} of V_ref")
                break
    except ControllerError as err:  # the run so far is kept, and says why it stopped
        message = f"stopped at t = {t[done]:.3f} s: {err}"
    except SolverError as err:
        if _STOP.is_set():  # the integrator turned our interruption into a failure
            message = f"interrupted at t = {t[done]:.3f} s"
        else:
            message = _failure_message(plant_model, profile, us, t, done, err,
                                       float(xs[done, 0]))
    except KeyboardInterrupt:
        message = f"interrupted at t = {t[done]:.3f} s"
    clock["loop"] = time.perf_counter() - loop_start - clock["output"]
    result = partial(done, message)
    result.info["wall_time_s"] = clock
    return result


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


def _inner_breakpoints(times: Sequence[float], t_s: float, n: int
                       ) -> dict[int, tuple[float, ...]]:
    """The times strictly inside sampling intervals, sorted and keyed by interval index k."""
    out: dict[int, list[float]] = {}
    for b in sorted(set(times)):
        if not 0.0 < b < n * t_s:
            continue
        k = math.floor(b / t_s)
        frac = b / t_s - k
        if frac < SNAP or frac > 1.0 - SNAP:
            continue  # on a sample instant: the interval edges already restart there
        out.setdefault(k, []).append(b)
    return {k: tuple(v) for k, v in out.items()}


def _dense_times(dense_dt: float, t_final: float) -> FloatArray:
    dt = number(dense_dt, "simulation.dense_dt", minimum=0.0, strict=True, unit="s")
    return np.arange(1, math.floor(t_final / dt + 1e-9) + 1, dtype=float) * dt


_ENVELOPE_GRIDS: dict[int, tuple[float, ...]] = {}
"""Normalised envelope grids by their number of points."""


def _inside_taus(inside: Sequence[float], a: float, b: float) -> list[float]:
    """Normalised times (t − a)/(b − a) of ``inside``, rounded as the output grid is."""
    return [round((v - a) / (b - a), 12) for v in inside]


def _segment_grid(dense_times: FloatArray | None, a: float, b: float, step: float
                  ) -> tuple[tuple[float, ...], list[float]]:
    """Normalised output grid for [a, b], and the dense points inside (s).

    The grid holds the continuous-envelope grid (points at most ``step`` apart, see
    :mod:`shipgrid.envelope`) and the dense points strictly inside, sorted, ending at 1.0.
    """
    h = b - a
    n_env = max(1, math.ceil(h / step - 1e-9))
    env = _ENVELOPE_GRIDS.get(n_env)
    if env is None:
        env = _ENVELOPE_GRIDS[n_env] = tuple(np.round(np.arange(1, n_env + 1) / n_env, 12))
    if dense_times is None:
        return env, []
    tol = SNAP * h
    lo = np.searchsorted(dense_times, a + tol, side="right")
    hi = np.searchsorted(dense_times, b - tol, side="left")
    inside = [float(v) for v in dense_times[lo:hi]]
    return tuple(sorted({*env, *_inside_taus(inside, a, b)})), inside
