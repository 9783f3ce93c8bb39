"""A run's plan: the scenario compiled once for the closed loop.

The loop, the pre-run checks and the OPC UA service read the same :class:`RunPlan` instead of
each re-deriving it: the load profile with the sheds folded in, the sample instants and the
load breakpoints inside sampling intervals, the t = 0 operating point (docs/model.md §8) and
the plant models that the events produce (:func:`~shipgrid.plant.events.planned_models`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from ..arrays import FloatArray
from ..errors import ConfigError
from ..plant.deviation import LoadDeviation
from ..plant.events import Event, check_events, planned_models, plant_events, with_sheds
from ..plant.grid import Grid
from ..plant.model import GridModel
from ..plant.profiles import LoadProfile
from ..settings import SimulationSettings, sample_count

SNAP = 1e-9
"""Breakpoints closer than this fraction of t_s to a sample instant are taken to be on it."""


@dataclass(frozen=True)
class RunPlan:
    """What a run of ``grid`` under ``profile`` and ``events`` needs, derived once.

    Build it with :meth:`build`, which checks what it is given.

    Attributes
    ----------
    grid
        The plant's grid.
    profile
        The loads the plant draws: the schedule with every shed event folded in as a step
        (:func:`~shipgrid.plant.events.with_sheds`) and, where the loads deviate from it,
        that deviation (:mod:`shipgrid.plant.deviation`).
    settings
        Length, sampling, integrator and detection delay of the run.
    events
        The events that change the plant (trip, droop, breaker), in time order.
    model
        The plant's model at t = 0, before any event.
    given_x0
        The initial state given, or None for the droop equilibrium (:attr:`x0`).
    topologies
        The plant's model after each of ``events`` (one per event, cumulative).
    forecast_profile
        The schedule, sheds folded in: what the forecast (:meth:`schedule`), the event times
        and the warnings read; ``profile`` itself where the loads follow it.
    """

    grid: Grid
    profile: LoadProfile
    settings: SimulationSettings
    events: tuple[Event, ...]
    model: GridModel
    given_x0: FloatArray | None
    topologies: tuple[GridModel, ...]
    forecast_profile: LoadProfile

    @classmethod
    def build(cls, grid: Grid, profile: LoadProfile, settings: SimulationSettings,
              events: Sequence[Event] = (), x0: FloatArray | None = None,
              deviation: LoadDeviation | None = None) -> RunPlan:
        """The plan of a run, or a :class:`~shipgrid.errors.ConfigError` naming what is wrong.

        ``deviation``: how the plant's loads deviate from ``profile``, their schedule
        (None: they follow it).

        Raises
        ------
        ConfigError
            If an event or the profile names what the grid lacks, a bus has no source on its
            island at t = 0, or ``x0`` is not a state with every bus voltage positive.
        """
        check_events(events, grid)
        profile = with_sheds(profile, events)
        profile.check_buses(grid)
        model = GridModel(grid)
        dead = [grid.bus_names[b] for b in np.flatnonzero(model.bus_live == 0)]
        if dead:
            one = len(dead) == 1
            raise ConfigError(f"grid: {', '.join(map(repr, dead))} "
                              f"{'has' if one else 'have'} no generator or battery on "
                              f"{'its' if one else 'their'} island at t = 0 (no closed line "
                              f"to one): give it a source or close a line to one")
        if x0 is not None:
            x0 = _checked_state(model, x0)
        changes = tuple(plant_events(events))
        drawn = (profile if deviation is None
                 else deviation.applied(profile, grid, settings.t_final, settings.t_s))
        return cls(grid=grid, profile=drawn, settings=settings, events=changes, model=model,
                   given_x0=x0, topologies=tuple(planned_models(model, changes)),
                   forecast_profile=profile)

    def on_schedule(self) -> RunPlan:
        """The same plan with the plant's loads on their schedule (no deviation)."""
        if self.profile is self.forecast_profile:
            return self
        return replace(self, profile=self.forecast_profile)

    @cached_property
    def x0(self) -> FloatArray:
        """The initial state: the one given, or the droop equilibrium for the loads at t = 0.

        Raises
        ------
        VoltageCollapseError
            If none was given and the loads at t = 0 have no droop equilibrium
            (docs/model.md §8).
        ConfigError
            If the equilibrium is not a state with every bus voltage positive and finite
            (values that overflow, a resistance of 1e-300 Ω).
        """
        if self.given_x0 is not None:
            return self.given_x0
        return _checked_state(self.model, self.model.operating_point(
            self.profile.loads(0.0, self.grid)), "the droop equilibrium at t = 0 (x0)")

    @property
    def event_times(self) -> tuple[float, ...]:
        """The schedule's breakpoints and the event times inside the run (s), sorted."""
        t_final = self.settings.t_final
        times = set(self.forecast_profile.breakpoints(0.0, t_final))
        times |= {e.time for e in self.events if 0.0 < e.time < t_final}
        return tuple(sorted(times))

    @property
    def t_s(self) -> float:
        """The sampling interval (s)."""
        return self.settings.t_s

    @cached_property
    def n(self) -> int:
        """The number of samples N = t_final / t_s."""
        return sample_count(self.settings.t_final, self.settings.t_s)

    @cached_property
    def t(self) -> FloatArray:
        """The sample instants t_k = k·t_s, k = 0..N (s)."""
        return np.arange(self.n + 1, dtype=float) * self.t_s

    @property
    def snap(self) -> float:
        """Times closer than this to a sample instant are on it (s): :data:`SNAP` · t_s."""
        return SNAP * self.t_s

    @property
    def detection_delay(self) -> float:
        """The scenario's delay (s) from a fault to the controller's notice; default t_s."""
        delay = self.settings.detection_delay
        return self.t_s if delay is None else delay

    def loads(self) -> FloatArray:
        """The bus loads d(t_k⁺) at every sample instant (W), a fresh array."""
        return self.profile.loads(self.t, self.grid)

    def schedule(self, horizon: int) -> FloatArray:
        """The mean load of every sampling interval up to N + ``horizon`` (a forecast's rows)."""
        return self.forecast_profile.means(np.arange(self.n + horizon + 1) * self.t_s,
                                           self.grid)

    @cached_property
    def sample_loads(self) -> tuple[FloatArray, FloatArray]:
        """(d(t_k⁺), ḋ) of every sampling interval, for those without a breakpoint inside."""
        return self.profile.affines(self.t[:-1], self.t[1:], self.grid)

    @cached_property
    def inner_breakpoints(self) -> dict[int, tuple[float, ...]]:
        """The load breakpoints and event times strictly inside sampling intervals, by k.

        Those within :data:`SNAP` · t_s of a sample instant are on it: the interval's edges
        already restart the integration there.
        """
        times = [*self.profile.breakpoints(0.0, self.n * self.t_s),
                 *(e.time for e in self.events)]
        out: dict[int, list[float]] = {}
        for b in sorted(set(times)):
            if not 0.0 < b < self.n * self.t_s:
                continue
            k = math.floor(b / self.t_s)
            frac = b / self.t_s - k
            if frac < SNAP or frac > 1.0 - SNAP:
                continue
            out.setdefault(k, []).append(b)
        return {k: tuple(v) for k, v in out.items()}

    def edges(self, k: int) -> list[float]:
        """The segments' edges of sampling interval ``k``: t_k, its breakpoints, t_k+1."""
        return [float(self.t[k]), *self.inner_breakpoints.get(k, ()), float(self.t[k + 1])]

    def segment_loads(self, k: int, a: float, b: float) -> tuple[FloatArray, FloatArray]:
        """The affine loads (d(a⁺), ḋ) on the segment [a, b] of interval ``k``."""
        if k not in self.inner_breakpoints:  # the whole sample: computed for all at once
            return self.sample_loads[0][k], self.sample_loads[1][k]
        return self.profile.affine(a, b, self.grid)


def _checked_state(model: GridModel, x0: FloatArray, what: str = "x0") -> FloatArray:
    """``x0`` as a state of ``model``, or a ConfigError: finite, every bus voltage > 0.

    ``what`` names it in the message.
    """
    x0 = np.asarray(x0, dtype=float)
    if (x0.shape != (model.nx,) or not np.all(np.isfinite(x0))
            or np.any(x0[model.bus_slice] <= 0)):
        hint = "" if what == "x0" else " (a value of the grid overflows it)"
        raise ConfigError(f"{what} must be {model.nx} finite numbers with every bus voltage "
                          f"> 0, got {x0}{hint}")
    return x0
