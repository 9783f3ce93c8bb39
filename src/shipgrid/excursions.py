"""Excursions of a bus voltage beyond its bands, on the continuous trajectory.

An *excursion* beyond a band b is a maximal time interval on which the bus voltage is
outside it on one side: V(t) > V_ref (1 + b) (side +1) or V(t) < V_ref (1 − b) (side −1).
They are found on the same cubic Hermite interpolant of V(t) as the continuous figures of
:mod:`shipgrid.envelope`: on each monotone piece of the interpolant the crossing of the level
is found by bisection (to 2⁻⁵² of a grid interval), the outside parts of neighbouring pieces
are joined into one excursion, and the excursion's peak is the largest deviation |V − V_ref|
of the pieces it covers. Magnitude–duration limits (docs/compliance.md) are judged on these.

The bands recorded are :data:`LEVELS`, and those of an envelope a run is asked to judge.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .arrays import FloatArray

LEVELS: tuple[float, ...] = (0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.04, 0.05, 0.06, 0.08,
                             0.10, 0.15, 0.20)
"""The bands (fractions of V_ref) whose excursions every run records, so that an envelope file
with bands among them can be judged after the run (``shipgrid check``)."""

JOIN_S = 1e-9
"""Two outside parts this close (s) are one excursion: the end of one grid interval and the
start of the next are the same instant up to rounding."""


@dataclass(frozen=True)
class Excursions:
    """The excursions of one bus beyond one band on one side, in time order.

    Attributes
    ----------
    band
        The band b (fraction of V_ref).
    side
        +1 above V_ref (1 + b), −1 below V_ref (1 − b).
    start, end
        When each excursion begins and ends (s).
    peak
        The largest |V − V_ref| during each (V).
    """

    band: float
    side: int
    start: FloatArray
    end: FloatArray
    peak: FloatArray

    @classmethod
    def none(cls, band: float, side: int) -> Excursions:
        """No excursion."""
        z = np.zeros(0)
        return cls(band, side, z, z, z)

    @property
    def duration(self) -> FloatArray:
        """How long each lasts (s)."""
        return self.end - self.start

    def joined(self, later: Excursions) -> Excursions:
        """These and the ``later`` ones, an excursion that runs across the seam made one."""
        if len(self.start) and len(later.start) and later.start[0] - self.end[-1] <= JOIN_S:
            head = Excursions(self.band, self.side, self.start, self.end.copy(),
                              self.peak.copy())
            head.end[-1] = later.end[0]
            head.peak[-1] = max(head.peak[-1], later.peak[0])
            later = Excursions(later.band, later.side, later.start[1:], later.end[1:],
                               later.peak[1:])
            return head.joined(later)
        return Excursions(self.band, self.side, np.r_[self.start, later.start],
                          np.r_[self.end, later.end], np.r_[self.peak, later.peak])

    def until(self, t: float) -> Excursions:
        """Those that begin before ``t``, the last cut at ``t`` (a partial run's)."""
        keep = self.start < t
        return Excursions(self.band, self.side, self.start[keep],
                          np.minimum(self.end[keep], t), self.peak[keep])

    def to_dict(self) -> dict[str, Any]:
        """JSON form: the band in %, the side and the rows [start_s, end_s, peak_V]."""
        return {"band_pct": round(self.band * 100, 10), "side": self.side,
                "excursions": np.column_stack([self.start, self.end, self.peak]).tolist()}

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> Excursions:
        """Inverse of :meth:`to_dict`."""
        rows = np.asarray(raw["excursions"], float).reshape(-1, 3)
        return cls(float(raw["band_pct"]) / 100, int(raw["side"]), rows[:, 0], rows[:, 1],
                   rows[:, 2])


def from_pieces(band: float, side: int, t0: FloatArray, t1: FloatArray,
                inside: NDArray[np.bool_], peak: FloatArray) -> Excursions:
    """The excursions of the outside parts of the interpolant's monotone pieces.

    Parameters
    ----------
    band, side
        As in :class:`Excursions`.
    t0, t1
        Start and end (s) of the outside part of every piece, shape ``(n, m)`` (n grid
        intervals in time order, m pieces each in order).
    inside
        Whether each piece has an outside part.
    peak
        The largest |V − V_ref| on each grid interval (V), shape ``(n,)``.
    """
    rows, cols = np.nonzero(inside)
    if len(rows) == 0:
        return Excursions.none(band, side)
    a, b = t0[rows, cols], t1[rows, cols]
    new = np.r_[True, a[1:] - b[:-1] > JOIN_S]
    first = np.flatnonzero(new)
    last = np.r_[first[1:] - 1, len(a) - 1]
    return Excursions(band, side, a[first], b[last], np.maximum.reduceat(peak[rows], first))


def join_all(done: Sequence[Excursions], more: Sequence[Excursions]) -> list[Excursions]:
    """Each of ``done`` joined with its counterpart (same band and side) of ``more``."""
    return [d.joined(m) for d, m in zip(done, more, strict=True)]
