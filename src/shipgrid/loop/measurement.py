"""What the controller receives of the plant at each sample: the measurement step.

It sits between the plant and the controller, where an estimator sits: which signals
are measured (``[measurement] signals``), their noise (``[uncertainty]``), their delay
(``[measurement] delay``). Without an estimator the controller receives the full state,
with seeded Gaussian noise where the scenario has some
(:class:`~shipgrid.plant.uncertainty.MeasurementNoise`), ``delay`` samples late; with one
(:class:`Observer`), the estimator receives the measured signals as they arrive (y_{k−delay}
at t_k) and hands the controller its estimate x̂_k of the present state and the forecast it
completes; it follows the plant's events as the controller does.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from fnmatch import fnmatchcase
from typing import Protocol, runtime_checkable

import numpy as np

from ..arrays import FloatArray
from ..config_check import number
from ..errors import ConfigError
from ..plant.events import Event
from ..plant.uncertainty import MeasurementNoise
from ..schema import check_fields, described, quantity

ALL = ("*",)
"""The default ``signals``: every state."""


@dataclass(frozen=True, kw_only=True)
class MeasurementSettings:
    """Which states are measured, and how late they arrive.

    Parameters
    ----------
    signals
        The measured states, as patterns over the state names of ``timeseries.csv``
        (``Vo``, ``Vo_<bus>``, ``I_<unit or line>``, ``Vc_<supercap>``, ``SOC_<unit>``;
        ``*`` any characters, ``?`` one, ``[…]`` a set), e.g. ``["Vo*", "I_SG*"]``. Default
        ``["*"]``: the full state. A controller receives the full state only, so a reduced
        set needs an estimator (``[estimation]``).
    delay
        Samples between a measurement and its arrival: at t_k the controller (or the
        estimator) receives y_{k−delay} (y_0 until then). An estimator estimates the state
        of t_{k−delay} from it and predicts it forward to t_k (docs/nmpc.md §12).
    """

    signals: tuple[str, ...] = described(
        ALL, note="a non-empty list of patterns, each matching a state name",
        shown='["*"]')
    delay: int = quantity(0, unit="samples", minimum=0, integer=True)

    def __post_init__(self) -> None:
        raw = self.signals
        if isinstance(raw, str) or not isinstance(raw, Sequence) or not raw:
            raise ConfigError(f"measurement.signals must be a non-empty list of patterns "
                              f"(e.g. [\"Vo*\", \"I_*\"]), got {raw!r}")
        for i, p in enumerate(raw):
            if not isinstance(p, str) or not p.strip():
                raise ConfigError(f"measurement.signals[{i}] must be a non-empty pattern "
                                  f"string, got {p!r}")
        object.__setattr__(self, "signals", tuple(raw))
        check_fields(self, lambda name: f"measurement.{name}")

    def rows(self, names: Sequence[str]) -> tuple[int, ...]:
        """The indices of the measured states among ``names`` (the state's), in state order.

        Raises
        ------
        ConfigError
            Naming a pattern that matches no state, and the state names.
        """
        for i, p in enumerate(self.signals):
            if not any(fnmatchcase(n, p) for n in names):
                raise ConfigError(f"measurement.signals[{i}] = {p!r} matches no state; the "
                                  f"states are {', '.join(names)}")
        return tuple(i for i, n in enumerate(names)
                     if any(fnmatchcase(n, p) for p in self.signals))


@runtime_checkable
class Observer(Protocol):
    """An estimator in the measurement step: y_k → the state and forecast the controller gets.

    Called once per sample, in order: :meth:`follow` where the controller is told of events,
    :meth:`estimate` with the measurement, then :meth:`applied` with the input the
    controller answered.
    """

    @property
    def name(self) -> str:
        """Its name in results (``ekf``)."""
        ...

    @property
    def delay(self) -> int:
        """The samples between a measurement and its arrival it assumes: the measurement's."""
        ...

    def follow(self, events: Sequence[Event], t: float) -> None:
        """The plant events told by the sample ``t`` (s), all of them so far, in time order."""
        ...

    def estimate(self, y: FloatArray, forecast: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The state estimate x̂_k and the forecast the controller receives.

        Parameters
        ----------
        y
            The measured signals that arrived at t_k (:attr:`Measurement.rows` of the state,
            noisy, :attr:`delay` samples old).
        forecast
            The loads the loop would forecast, shape ``(horizon, nd)``.
        """
        ...

    def applied(self, u: FloatArray) -> None:
        """The input δV held over [t_k, t_k+1)."""
        ...


class Measurement:
    """The plant's state as the controller receives it, one sample at a time.

    Parameters
    ----------
    noise
        Noise added to every measured state (not to the plant), or None for exact ones.
    delay
        Samples between a measurement and its arrival: at t_k the controller receives
        y_{k−delay} (y_0 until then).
    rows
        The measured states' indices (:meth:`MeasurementSettings.rows`); None: every state.
    """

    def __init__(self, noise: MeasurementNoise | None = None, delay: int = 0,
                 rows: Sequence[int] | None = None) -> None:
        self.noise = noise
        self.delay = int(number(delay, "measurement.delay", minimum=0, integer=True))
        self.rows = None if rows is None else np.asarray(rows, dtype=int)
        self._rng = noise.generator() if noise is not None else None
        self._queue: deque[FloatArray] = deque()

    def full(self, nx: int) -> bool:
        """Whether every one of the ``nx`` states is measured."""
        return self.rows is None or len(self.rows) == nx

    def observe(self, x: FloatArray) -> FloatArray:
        """What the controller receives at this sample, the plant being in state ``x``.

        y_k = x_k + ε_k (ε_k ~ N(0, diag(std²)) where there is noise), delivered ``delay``
        samples later; every state (the measured ones are :attr:`rows` of it).
        """
        y = (x.copy() if self.noise is None or self._rng is None
             else self.noise.apply(x, self._rng))
        self._queue.append(y)
        if len(self._queue) > self.delay + 1:
            self._queue.popleft()
        return self._queue[0]
