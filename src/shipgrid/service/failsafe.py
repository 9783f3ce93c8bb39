"""The converter's fail-safe to droop when a set-point from the network is missing.

A sample without a timely answer (late, the link down, the measurement rejected) is a
missed sample. On the first ``hold`` missed samples in a row the last applied set-point is
held; on the next ``ramp`` ones δV falls linearly to zero, δV_k = δV_held · (1 − j/ramp) at
the j-th, and it stays at zero (droop alone) until an answer comes in time again: δV is zero
at the latest ``(hold + ramp)·t_s`` after the first missed sample. An answer in time ends
the episode at once.

The rule needs no OPC UA: the options of ``shipgrid plant`` (:mod:`.commands`) read their
defaults here without loading the network library, which :mod:`.remote` (the controller
across the network that applies the rule) does.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from ..arrays import FloatArray

LOCKSTEP_DEADLINE_S = 1.0
"""Default deadline of an answer in lock-step (s)."""

DEFAULT_HOLD = 4
"""Default number of missed samples on which the last set-point is held."""

DEFAULT_RAMP = 10
"""Default number of samples over which δV then ramps to zero."""


class Applied(StrEnum):
    """What the plant applied at a sample."""

    ANSWER = "answer"
    """The service's answer to this sample's measurement."""
    HOLD = "hold"
    """The last applied set-point, held."""
    RAMP = "ramp"
    """The held set-point ramping down to zero."""
    DROOP = "droop"
    """δV = 0: droop alone."""


@dataclass(frozen=True)
class FailSafeSettings:
    """When a set-point counts as missing and what the plant then does (see the module).

    Parameters
    ----------
    deadline
        Seconds after sending by which the answer must be in.
    hold
        Missed samples on which the last set-point is held.
    ramp
        Samples over which δV then falls to zero.
    """

    deadline: float
    hold: int = DEFAULT_HOLD
    ramp: int = DEFAULT_RAMP


@dataclass(frozen=True)
class FailSafe:
    """The fail-safe's state: the last applied answer and the missed samples since."""

    held: FloatArray
    missed: int = 0

    def answered(self, u: FloatArray) -> FailSafe:
        """The state after an answer in time."""
        return FailSafe(held=np.asarray(u, float), missed=0)

    def miss(self, settings: FailSafeSettings) -> tuple[FailSafe, FloatArray, Applied]:
        """The state after one more missed sample, the input to apply and what it is."""
        n = self.missed + 1
        j = n - settings.hold
        if j <= 0:
            return replace(self, missed=n), self.held, Applied.HOLD
        if j < settings.ramp:
            return replace(self, missed=n), self.held * (1.0 - j / settings.ramp), Applied.RAMP
        return replace(self, missed=n), np.zeros_like(self.held), Applied.DROOP
