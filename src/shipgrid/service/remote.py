"""A controller across the network, with the converter's fail-safe to droop.

:class:`RemoteController` is a :class:`~shipgrid.controllers.base.Controller`: the closed
loop of :func:`shipgrid.simulate.simulate` calls it at every sample as it calls a controller
in process. It sends the measured state and the present loads to the service, waits for the
answer until the deadline and returns the set-point; the plant integration, events, noise
and the run's records are the loop's own.

- **Lock-step** (default): it waits up to the deadline (default
  :data:`~.failsafe.LOCKSTEP_DEADLINE_S`) for every answer; the plant runs as fast as the
  loop allows.
- **Real time**: each sample is sent at its wall-clock time (the run's start plus t_k), and
  what has arrived by the deadline (default half a sample) is applied.

**Fail-safe** (:mod:`.failsafe`). A sample without a timely answer (late, the link down, the
measurement rejected) is a missed sample. On the first ``hold`` missed samples in a row the
last applied set-point is held; on the next ``ramp`` ones δV falls linearly to zero, and it
stays at zero (droop alone) until an answer comes in time again. After a link failure the
next exchange connects again and begins a new session (``Start``) at the measured state, a
fresh warm start.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field

import numpy as np
from asyncua.ua.uaerrors import UaStatusCodeError

from ..arrays import FloatArray
from ..controllers.base import Action, StepStats, StepStatus
from ..controllers.settings import Preview
from ..controllers.solvers import SolverRecord
from ..plant.grid import Grid
from ..status import NETWORK_MISS
from .failsafe import Applied, FailSafe, FailSafeSettings
from .link import Link, Reply, ServiceInfo
from .records import StepRecord


@dataclass(frozen=True)
class RemoteMemory:
    """What the remote controller carries from one sample to the next."""

    seq: int
    fresh: bool
    failsafe: FailSafe
    pending: Future[Reply] | None = None


@dataclass
class RemoteController:
    """The service's controller, reached over ``link`` (see the module).

    Parameters
    ----------
    link
        The connection.
    info
        What the service said of itself.
    failsafe
        Deadline, hold and ramp.
    realtime
        Pace the samples to the wall clock.
    rows
        The measured states sent (``Service.MeasurementNames``' states, indices into the
        state the loop hands over), or None: every state.
    records
        One :class:`StepRecord` per sample of the run, filled as it goes.
    """

    link: Link
    info: ServiceInfo
    failsafe: FailSafeSettings
    realtime: bool = False
    rows: tuple[int, ...] | None = None
    records: list[StepRecord] = field(default_factory=list)
    _origin: float = 0.0

    @property
    def name(self) -> str:
        """The served controller's name."""
        return self.info.controller

    @property
    def horizon(self) -> int:
        """One: the service builds its own forecast from the present loads or its schedule."""
        return 1

    @property
    def preview(self) -> Preview:
        """The present load, sent with the state."""
        return Preview.HOLD

    @property
    def solver_record(self) -> SolverRecord | None:
        """The served controller's solver path, as the service reports it."""
        return SolverRecord(**json.loads(self.info.solver)) if self.info.solver else None

    def adapted(self, model: object) -> RemoteController:
        """Itself: the service follows the scenario's faults on its own.

        It hands its controller the model after each fault at the fault's detection time,
        by the same rule as ``simulate`` (``plant.events.detected_at``), so the run records
        that time as when the controller was told (``faults[].detected_at``).
        """
        return self

    def _now(self) -> float:
        return time.perf_counter() - self._origin

    def start(self, grid: Grid, x0: FloatArray, t0: float) -> RemoteMemory:
        """A new run: the clock starts at ``t0``; the first sample opens the session."""
        self.records.clear()
        self._origin = time.perf_counter() - t0
        return RemoteMemory(seq=0, fresh=True, failsafe=FailSafe(np.zeros(len(
            self.info.setpoints))))

    def step(self, t: float, x: FloatArray, forecast: FloatArray, memory: RemoteMemory
             ) -> Action:
        """Send the measurement of ``t``; the answer if in time, else the fail-safe's input."""
        if self.realtime:
            time.sleep(max(0.0, t - self._now()))
        if self.rows is not None:  # only the measured signals go on the wire
            x = np.asarray(x, float)[list(self.rows)]
        measurement = np.concatenate([x, forecast[0]])
        seq, fresh, pending = memory.seq, memory.fresh, memory.pending
        if pending is not None and pending.done():
            fresh = fresh or pending.exception() is not None
            pending = None
        sent = self._now()
        reply: Reply | None = None
        if pending is not None:
            cause = "the previous exchange is still unanswered"
        else:
            future = self.link.exchange(seq, t, measurement, fresh, len(x))
            try:
                reply = future.result(timeout=max(0.0, sent + self.failsafe.deadline
                                                  - self._now()))
                cause = "" if reply.seq == seq else f"answer to sequence number {reply.seq}"
            except FutureTimeout:
                pending, cause = future, "no answer by the deadline"
            except UaStatusCodeError as err:
                cause = f"refused: {type(err).__name__}"
            except Exception as err:  # any failure of the link is a miss
                fresh, cause = True, f"link down: {type(err).__name__}"
        answered = self._now()
        if reply is not None and not cause:
            state, u, applied = memory.failsafe.answered(reply.u), reply.u, Applied.ANSWER
            stats = StepStats(status=StepStatus(reply.status), solver_status=reply.solver_status,
                              iterations=reply.iterations, solve_time=reply.solve_time,
                              objective=reply.objective, slack=reply.slack,
                              limit_slack=reply.limit_slack)
            fresh = False
        else:
            state, u, applied = memory.failsafe.miss(self.failsafe)
            answered = float("nan")
            status = StepStatus.FALLBACK_SHIFT if applied is Applied.HOLD else (
                StepStatus.FALLBACK_DROOP)
            stats = StepStats(status=status, solver_status=f"{NETWORK_MISS}{cause}")
        self.records.append(StepRecord(t=t, seq=seq, sent_s=sent, answered_s=answered,
                                       late=applied is not Applied.ANSWER, applied=applied,
                                       cause=cause))
        return Action(u=np.asarray(u, float), stats=stats,
                      memory=RemoteMemory(seq=seq + 1, fresh=fresh, failsafe=state,
                                          pending=pending))
