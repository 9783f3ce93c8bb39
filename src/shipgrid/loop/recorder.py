"""The trajectory recorder: what a run keeps of the plant, and the result it makes of it.

At every sample the state, the input, the cost and energy quadratures, the energy-balance
residual and the controller's statistics; on every segment the continuous envelope of every
bus (:class:`~shipgrid.envelope.EnvelopeRecorder`) and the dense output at the points the
user asked for. :meth:`Recorder.result` makes the :class:`~shipgrid.results.SimulationResult`
of what is recorded so far: the whole run, or the part a checkpoint or a stop saves.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..controllers.base import StepStats
from ..envelope import EnvelopeRecorder, envelope_step, worst_bus
from ..results import DenseOutput, SimulationResult, WallClock
from .plan import SNAP, RunPlan
from .plant import Segment

_ENVELOPE_GRIDS: dict[int, tuple[float, ...]] = {}
"""Normalised envelope grids by their number of points."""


class Recorder:
    """Records a run of ``plan`` under the controller named ``controller``.

    Parameters
    ----------
    plan
        The run's plan.
    controller
        The controller's name, for the result.
    levels
        The bands (fractions of V_ref) whose excursions every bus records on the continuous
        trajectory (:mod:`shipgrid.excursions`).
    clock
        The run's wall clock, on which the reduction of the trajectory to its continuous
        figures is booked (``envelope``).
    step
        The output grid's spacing (s) where the plant sets it
        (:attr:`~shipgrid.loop.plant.Plant.output_step`); by default the one the fastest
        mode at x0 needs (:func:`~shipgrid.envelope.envelope_step`).
    """

    def __init__(self, plan: RunPlan, controller: str, levels: Sequence[float],
                 clock: WallClock, step: float | None = None) -> None:
        model, n = plan.model, plan.n
        self.plan = plan
        self.controller = controller
        self.clock = clock
        self.loads = plan.loads()
        if step is None:
            step = envelope_step(model.eigenvalues(plan.x0, np.zeros(model.nu), self.loads[0]),
                                 plan.t_s)
        self.envelopes = EnvelopeRecorder(plan.grid.V_ref, step, buses=model.n_buses,
                                          levels=levels)
        dense_dt = plan.settings.dense_dt
        self.dense_times = _dense_times(dense_dt, plan.settings.t_final) if dense_dt else None
        self.live = np.ones((n, model.n_buses))
        self.x = np.full((n + 1, model.nx), np.nan)
        self.u = np.full((n, model.nu), np.nan)
        self.cost = np.full(n, np.nan)
        self.balance = np.full(n, np.nan)
        self.energy = np.full((n, len(plan.grid.units)), np.nan)
        self.stats: list[StepStats] = []
        self._dense_t: list[float] = [0.0] if self.dense_times is not None else []
        self._dense_x: list[FloatArray] = [plan.x0] if self.dense_times is not None else []
        self._dense_u: list[FloatArray] = []
        self._quadratures = np.zeros(2 + len(plan.grid.units))

    def sample(self, k: int, live: FloatArray, u: FloatArray, stats: StepStats | None,
               adapt_time: float) -> None:
        """Record the start of interval ``k``: its live buses, its input, its statistics.

        A dead bus's loads are recorded as shed (0); ``adapt_time`` (s), the controller's
        rebuild at this step, is counted in its solve time.
        """
        self.live[k] = live
        if not live.all():
            self.loads[k] *= np.repeat(live, 2)
        self.u[k] = u
        if stats is not None:
            self.stats.append(replace(stats, solve_time=stats.solve_time + adapt_time))
        self._quadratures = np.zeros_like(self._quadratures)

    def grid(self, a: float, b: float) -> tuple[tuple[float, ...], list[float]]:
        """The normalised output grid of the segment [a, b], and the dense points inside.

        The grid holds the continuous-envelope grid (points at most the envelope's step
        apart, see :mod:`shipgrid.envelope`) and the dense points strictly inside, sorted,
        ending at 1.0.
        """
        h = b - a
        n_env = max(1, math.ceil(h / self.envelopes.step - 1e-9))
        env = _ENVELOPE_GRIDS.get(n_env)
        if env is None:
            env = _ENVELOPE_GRIDS[n_env] = tuple(np.round(np.arange(1, n_env + 1) / n_env, 12))
        if self.dense_times is None:
            return env, []
        tol = SNAP * h
        lo = np.searchsorted(self.dense_times, a + tol, side="right")
        hi = np.searchsorted(self.dense_times, b - tol, side="left")
        inside = [float(v) for v in self.dense_times[lo:hi]]
        return tuple(sorted({*env, *_inside_taus(inside, a, b)})), inside

    def segment(self, k: int, a: float, b: float, x_a: FloatArray, u: FloatArray,
                loads: tuple[FloatArray, FloatArray], taus: tuple[float, ...],
                inside: list[float], seg: Segment) -> None:
        """Record the segment [a, b] of interval ``k``, which began in state ``x_a``."""
        d0, slope = loads
        tt = a + (b - a) * np.array([0.0, *taus])
        tic = time.perf_counter()  # a batch of intervals is reduced when it is full
        self.envelopes.add(k, tt, np.vstack([x_a, seg.states]), u,
                           d0 + slope * (tt - a)[:, None], seg.rate)
        self.clock.book("envelope", time.perf_counter() - tic)
        if self.dense_times is not None:
            picked = np.searchsorted(taus, _inside_taus(inside, a, b))
            self._dense_t.extend(inside)
            self._dense_x.extend(seg.states[picked])
            self._dense_t.append(b)
            self._dense_x.append(seg.states[-1])
        self._quadratures += seg.quadratures

    def close(self, k: int, x_end: FloatArray, x_next: FloatArray) -> None:
        """Record the end of interval ``k``: the state x_{k+1} and the interval's figures.

        ``x_end`` is the state at t_k+1 before, ``x_next`` after, the events at t_k+1. The
        energy-balance residual is [ΔE − ∫ (Σ_k P_k − P_load) dt] / t_s (docs/model.md §10).
        """
        q = self._quadratures
        if self.dense_times is not None:
            self._dense_u.extend([self.u[k]] * (len(self._dense_t) - len(self._dense_u) - 1))
        self.cost[k] = q[0]
        self.energy[k] = q[2:]
        self.balance[k] = (self.plan.model.energy_change(self.x[k], x_end) - q[1]) / self.plan.t_s
        self.x[k + 1] = x_next

    def result(self, done: int, message: str, live: FloatArray, info: dict[str, Any]
               ) -> SimulationResult:
        """The result of the first ``done`` intervals; complete if they are all, uneventfully.

        ``live``: the plant's live buses at t_done, whose loads the last sample records. The
        result's wall clock is a copy of the recorder's: the time so far.
        """
        plan, n = self.plan, self.plan.n
        dense = None
        if self.dense_times is not None:
            du = self._dense_u + [self._dense_u[-1] if self._dense_u
                                  else np.zeros(plan.model.nu)]
            td = np.asarray(self._dense_t)
            m = min(len(td), len(du))
            dense = DenseOutput(t=td[:m], x=np.asarray(self._dense_x)[:m],
                                u=np.asarray(du)[:m], loads=plan.profile.loads(td[:m], plan.grid))
        tic = time.perf_counter()
        envelopes = [e.head(done) for e in self.envelopes.results()]
        excursions = self.envelopes.excursions(float(plan.t[done]))
        self.clock.book("envelope", time.perf_counter() - tic)
        self.loads[done] = plan.profile.loads(plan.t[done], plan.grid) * np.repeat(live, 2)
        return SimulationResult(
            grid=plan.grid, controller=self.controller, t_s=plan.t_s, t=plan.t[: done + 1],
            x=self.x[: done + 1], u=self.u[:done], loads=self.loads[: done + 1],
            cost=self.cost[:done], balance=self.balance[:done], energy=self.energy[:done],
            envelope=worst_bus(envelopes, self.live[:done]),
            bus_envelopes=tuple(envelopes) if plan.grid.is_network else (),
            bus_live=self.live[:done], excursions=excursions,
            stats=tuple(self.stats), dense=dense,
            complete=done == n and message == "completed", message=message, info=info,
            wall_time=replace(self.clock))


def _dense_times(dense_dt: float, t_final: float) -> FloatArray:
    return np.arange(1, math.floor(t_final / dense_dt + 1e-9) + 1, dtype=float) * dense_dt


def _inside_taus(inside: Sequence[float], a: float, b: float) -> list[float]:
    """Normalised times (t − a)/(b − a) of ``inside``, rounded as the output grid is."""
    return [round((v - a) / (b - a), 12) for v in inside]
