"""The fault schedule: when each event reaches the plant, and when the controller is told.

An event (a trip, a droop change, a breaker) changes the plant exactly at its time. A
model-based controller learns of it at its detection time, the event's time plus its own
``detection_delay`` or the scenario's (:func:`~shipgrid.plant.events.detected_at`), and is
then handed its own model with every event applied that it has been told of by then: the
event's model among :attr:`FaultSchedule.believed` (the controller's model after each event).
A model error (the controller's R, L, C off the plant's) thus survives a fault: the
controller learns the new topology, not the true parameters.

The queries by time (:meth:`FaultSchedule.plant_at`, :meth:`FaultSchedule.told_by`) serve a
loop whose times may jump, as the OPC UA service's; :meth:`FaultSchedule.apply_due` and
:meth:`FaultSchedule.notice` advance a run sample by sample and keep its record of faults.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..plant.events import Event, detected_at, planned_models
from ..plant.model import GridModel
from .plan import RunPlan
from .plant import Plant


class FaultSchedule:
    """The events of ``plan`` for a controller whose own model is ``believed``.

    Parameters
    ----------
    plan
        The run's plan: its plant events, their topologies and the detection delay.
    believed
        The controller's own model at t = 0 (the plant's, or one with a model error).

    Attributes
    ----------
    believed
        The controller's model after each event (cumulative, in time order).
    detections
        When the controller is told of each event (s).
    applied
        Every event applied to the plant so far: its time and fields.
    faults
        The record of each event applied: its fields, ``detected_at`` (the sample at which
        the controller was told; None if it was not, as a controller that does not adapt is
        never told) and, where it left buses dead, ``blackout`` (the buses and the load they
        shed, W).
    """

    def __init__(self, plan: RunPlan, believed: GridModel) -> None:
        self.plan = plan
        self.believed = tuple(planned_models(believed, plan.events))
        self.detections = tuple(detected_at(e, plan.detection_delay) for e in plan.events)
        self.applied: list[dict[str, Any]] = []
        self.faults: list[dict[str, Any]] = []
        self._reached = 0
        self._told = 0

    def reached_by(self, t: float) -> int:
        """How many events have changed the plant by ``t`` (to within the snap tolerance)."""
        return sum(e.time <= t + self.plan.snap for e in self.plan.events)

    def told_by(self, t: float) -> int:
        """1 + the index of the latest event the controller has been told of by ``t``; 0 if none.

        Its model, :attr:`believed` [``told_by(t)`` − 1], holds every event before it too.
        """
        told = [i for i, when in enumerate(self.detections) if when <= t + self.plan.snap]
        return max(told) + 1 if told else 0

    def plant_at(self, t: float) -> GridModel:
        """The plant's model at ``t``."""
        reached = self.reached_by(t)
        return self.plan.topologies[reached - 1] if reached else self.plan.model

    def apply_due(self, t: float, plant: Plant) -> None:
        """Apply to ``plant`` every event not yet applied with time ≤ ``t``, and record it."""
        events, grid = self.plan.events, self.plan.grid
        while self._reached < len(events) and events[self._reached].time <= t + self.plan.snap:
            e = events[self._reached]
            was_live = plant.model.bus_live
            plant.apply(e)
            self.applied.append({"time": e.time, **e.to_dict()})
            fault: dict[str, Any] = {**e.to_dict(), "time": e.time, "detected_at": None}
            dead = [grid.bus_names[b] for b in np.flatnonzero(was_live > plant.model.bus_live)]
            if dead:
                loads = self.plan.profile.loads(e.time, grid).reshape(-1, 2)
                fault["blackout"] = {
                    "buses": dead,
                    "shed_W": float(sum(loads[grid.bus_names.index(b)].sum() for b in dead))}
            self.faults.append(fault)
            self._reached += 1

    @property
    def told_events(self) -> tuple[Event, ...]:
        """The plant events the controller has been told of by the last :meth:`notice`."""
        return self.plan.events[:self._told]

    def notice(self, t: float) -> GridModel | None:
        """The model to hand the controller at sample ``t``, if it was told of a new event.

        Marks each applied fault whose detection time has come as detected at ``t``.
        """
        for fault, when in zip(self.faults, self.detections, strict=False):
            if fault["detected_at"] is None and when <= t + self.plan.snap:
                fault["detected_at"] = float(t)
        told = min(self.told_by(t), self._reached)
        if told <= self._told:
            return None
        self._told = told
        return self.believed[told - 1]
