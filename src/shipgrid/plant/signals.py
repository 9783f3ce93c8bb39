"""Load signals: constants, steps, pulses, pulse trains, ramps and tables (docs/scenarios.md §9).

Every signal is piecewise affine in time and right-continuous: at a breakpoint it takes the
value that holds just after it, and it exposes its breakpoints, so the simulator can restart
its integrator exactly there. Each is on a bus (``bus``, in a grid with buses).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..config_check import check_keys, number, require_table
from ..errors import ConfigError
from ..schema import checked, choice, described, quantity
from ..units import as_written, with_quantities

INTERPOLATIONS = ("hold", "linear")
"""How a tabulated load goes between its rows: held (a staircase) or linearly."""
_BUS = described("", note="a bus name of the grid", shown='"" (the single bus)')
"""The field ``bus`` of every signal."""


@dataclass(frozen=True, kw_only=True)
class Signal:
    """Base class of a scalar, piecewise-affine, right-continuous load signal (W)."""

    kind: ClassVar[str] = ""
    bus: str = _BUS
    """The bus the load is on, in a grid with buses ("" for the single bus)."""

    def __post_init__(self) -> None:
        for name, v in vars(self).items():  # a list or an array of numbers: kept as a tuple
            if isinstance(v, list | np.ndarray):
                object.__setattr__(self, name, tuple(np.asarray(v).tolist()))
        _check_signal(self, f"{self.kind} signal")

    def value(self, t: ArrayLike) -> FloatArray:
        """Signal value at ``t`` (right-hand limit at breakpoints)."""
        raise NotImplementedError

    def slope(self, t: ArrayLike) -> FloatArray:
        """Right derivative at ``t`` (W/s); non-zero only inside ramps and linear tables."""
        return np.zeros_like(np.asarray(t, dtype=float))

    def breakpoints(self, t0: float = -math.inf, t1: float = math.inf) -> tuple[float, ...]:
        """Times in [t0, t1] at which the value or the slope changes."""
        return tuple(b for b in self._breakpoints() if t0 <= b <= t1)

    def _breakpoints(self) -> tuple[float, ...]:
        """Every time at which the value or the slope changes."""
        return ()

    def to_dict(self) -> dict[str, Any]:
        """Dict form ``{"kind": ..., fields...}`` as in a scenario TOML (height as ``value``)."""
        d: dict[str, Any] = {"kind": self.kind}
        for k, v in ((f.name, getattr(self, f.name)) for f in fields(self)):
            if k == "bus" and not v:
                continue
            d[_TOML_NAME.get(k, k)] = list(v) if isinstance(v, tuple) else v
        return d


def _window(t: ArrayLike, start: float, stop: float) -> FloatArray:
    t = np.asarray(t, dtype=float)
    return ((t >= start) & (t < stop)).astype(float)


@dataclass(frozen=True, kw_only=True)
class Constant(Signal):
    """P(t) = value for all t.

    Parameters
    ----------
    value_W
        The load's height (W); ``value`` in a scenario TOML.
    bus
        The bus the load is on, in a grid with buses.
    """

    kind: ClassVar[str] = "constant"
    value_W: float = quantity(unit="W")

    def value(self, t: ArrayLike) -> FloatArray:
        """``value_W`` at every ``t``."""
        return np.full_like(np.asarray(t, dtype=float), self.value_W)


@dataclass(frozen=True, kw_only=True)
class Step(Signal):
    """P(t) = value · H(t − time), H the right-continuous unit step.

    Parameters
    ----------
    time
        When the step happens (s).
    value_W
        The load's height (W); ``value`` in a scenario TOML.
    bus
        The bus the load is on, in a grid with buses.
    """

    kind: ClassVar[str] = "step"
    time: float = quantity(unit="s")
    value_W: float = quantity(unit="W")

    def value(self, t: ArrayLike) -> FloatArray:
        """``value_W`` from ``time`` on, 0 before."""
        return self.value_W * _window(t, self.time, math.inf)

    def _breakpoints(self) -> tuple[float, ...]:
        """The step time."""
        return (self.time,)


@dataclass(frozen=True, kw_only=True)
class Pulse(Signal):
    """Rectangular pulse: P(t) = value on [start, start + duration), 0 elsewhere.

    Parameters
    ----------
    start
        When the pulse begins (s).
    duration
        How long it lasts (s).
    value_W
        The load's height (W); ``value`` in a scenario TOML.
    bus
        The bus the load is on, in a grid with buses.
    """

    kind: ClassVar[str] = "pulse"
    start: float = quantity(unit="s")
    duration: float = quantity(unit="s", minimum=0.0, strict=True)
    value_W: float = quantity(unit="W")

    def value(self, t: ArrayLike) -> FloatArray:
        """``value_W`` on [start, start + duration), 0 elsewhere."""
        return self.value_W * _window(t, self.start, self.start + self.duration)

    def _breakpoints(self) -> tuple[float, ...]:
        """The pulse's start and end."""
        return (self.start, self.start + self.duration)


@dataclass(frozen=True, kw_only=True)
class PulseTrain(Signal):
    """``count`` pulses of height value, each ``on`` s long, separated by ``off`` s.

    The first starts at ``start``.

    Parameters
    ----------
    start
        When the first pulse begins (s).
    on
        Length of each pulse (s).
    off
        Gap between one pulse's end and the next one's start (s).
    count
        Number of pulses.
    value_W
        The load's height (W); ``value`` in a scenario TOML.
    bus
        The bus the load is on, in a grid with buses.
    """

    kind: ClassVar[str] = "pulse_train"
    start: float = quantity(unit="s")
    on: float = quantity(unit="s", minimum=0.0, strict=True)
    off: float = quantity(unit="s", minimum=0.0)
    count: int = quantity(minimum=1, integer=True)
    value_W: float = quantity(unit="W")

    def value(self, t: ArrayLike) -> FloatArray:
        """The pulse at ``t``: value_W where start + n·(on + off) ≤ t < that + on, n < count.

        The pulses n = ⌊(t − start)/(on + off)⌋ and its neighbours (rounding of the
        quotient) are the only ones that can hold t: the pulses are disjoint, so the sum over
        all of them is the sum over those, at any count.
        """
        t = np.asarray(t, dtype=float)
        period = self.on + self.off
        with np.errstate(invalid="ignore"):
            near = np.floor((t - self.start) / period)
        out = np.zeros_like(t)
        for n in (near - 1, near, near + 1):
            a = self.start + n * period
            out = out + self.value_W * ((n >= 0) & (n < self.count) & (t >= a)
                                        & (t < a + self.on))
        return out

    def breakpoints(self, t0: float = -math.inf, t1: float = math.inf) -> tuple[float, ...]:
        """The starts and ends of the pulses in [t0, t1] (only those pulses are visited)."""
        period = self.on + self.off
        first = 0 if t0 == -math.inf else max(0, math.floor((t0 - self.start) / period) - 1)
        last = self.count if t1 == math.inf else min(
            self.count, max(0, math.floor((t1 - self.start) / period) + 2))
        edges = ((a, a + self.on) for a in (self.start + n * period
                                            for n in range(first, last)))
        return tuple(b for w in edges for b in w if t0 <= b <= t1)


@dataclass(frozen=True, kw_only=True)
class Ramp(Signal):
    """Linear ramp: 0 before ``start``, rising linearly to ``value`` at ``end``, held after.

    Parameters
    ----------
    start
        When the ramp begins (s).
    end
        When it reaches ``value`` (s).
    value_W
        The load's height (W); ``value`` in a scenario TOML.
    bus
        The bus the load is on, in a grid with buses.
    """

    kind: ClassVar[str] = "ramp"
    start: float = quantity(unit="s")
    end: float = quantity(unit="s", note="end > start")
    value_W: float = quantity(unit="W")

    def value(self, t: ArrayLike) -> FloatArray:
        """0 before ``start``, linear up to ``value_W`` at ``end``, ``value_W`` after."""
        t = np.asarray(t, dtype=float)
        frac = np.clip((t - self.start) / (self.end - self.start), 0.0, 1.0)
        return self.value_W * frac

    def slope(self, t: ArrayLike) -> FloatArray:
        """value_W / (end − start) on [start, end), 0 elsewhere."""
        return self.value_W / (self.end - self.start) * _window(t, self.start, self.end)

    def _breakpoints(self) -> tuple[float, ...]:
        """The ramp's start and end."""
        return (self.start, self.end)


@dataclass(frozen=True, kw_only=True)
class Table(Signal):
    """Tabulated signal: ``values`` at ``times``, held or linear in between, the end values outside.

    Held (``interpolation="hold"``) or linearly interpolated (``"linear"``) in between; the
    first value before, the last value after.

    Parameters
    ----------
    times
        The table's times (s).
    values
        The load at each of ``times`` (W).
    interpolation
        ``"hold"`` (a staircase) or ``"linear"`` between the times.
    bus
        The bus the load is on, in a grid with buses.
    """

    kind: ClassVar[str] = "table"
    times: tuple[float, ...] = described(
        unit="s", note="a non-empty list of finite numbers, strictly increasing")
    values: tuple[float, ...] = described(
        unit="W", note="a list of finite numbers, as long as ``times``")
    interpolation: str = choice("hold", values=INTERPOLATIONS)

    @cached_property
    def _arrays(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``times``, ``values`` and the slopes after each time (0 after the last) as arrays.

        Made once: a long table is read at every segment.
        """
        ts, vs = np.asarray(self.times, dtype=float), np.asarray(self.values, dtype=float)
        return ts, vs, np.append(np.diff(vs) / np.diff(ts), 0.0)

    def value(self, t: ArrayLike) -> FloatArray:
        """The tabulated value at ``t``, held or interpolated."""
        t = np.asarray(t, dtype=float)
        ts, vs, _ = self._arrays
        if self.interpolation == "linear":
            return np.interp(t, ts, vs)
        idx = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 1)
        return vs[idx]

    def slope(self, t: ArrayLike) -> FloatArray:
        """The slope of the linear interpolation at ``t`` (0 when held, before and after)."""
        t = np.asarray(t, dtype=float)
        if self.interpolation != "linear" or len(self.times) < 2:
            return np.zeros_like(t)
        ts, _, slopes = self._arrays
        idx = np.searchsorted(ts, t, side="right") - 1
        return np.where(idx < 0, 0.0, slopes[np.clip(idx, 0, len(ts) - 1)])

    def _breakpoints(self) -> tuple[float, ...]:
        """The table's times."""
        return tuple(self.times)


SIGNAL_KINDS: dict[str, type[Signal]] = {
    c.kind: c for c in (Constant, Step, Pulse, PulseTrain, Ramp, Table)
}
# In TOML the height is written ``value`` (W); in Python it is ``value_W`` so it cannot
# shadow the method ``value(t)``.
_TOML_NAME = {"value_W": "value"}


def _signal_fields(cls: type[Signal]) -> list[str]:
    """The TOML keys of a signal kind's fields (``kind``, a class variable, is not one)."""
    return [_TOML_NAME.get(f.name, f.name) for f in fields(cls)]


def _check_signal(sig: Signal, where: str) -> None:
    """Validate the fields of one signal (their values kept as given)."""
    for name, v in sig.__dict__.items():
        fname = _TOML_NAME.get(name, name)
        if name == "bus":
            if not isinstance(v, str) or (v and not v.isidentifier()):
                raise ConfigError(f"{where}.bus must be a bus name, got {v!r}")
        elif name in ("times", "values"):
            if not isinstance(v, tuple) or not v:
                raise ConfigError(f"{where}.{fname} must be a non-empty list of numbers, got {v!r}")
            for i, e in enumerate(v):
                number(e, f"{where}.{fname}[{i}]")
        else:
            checked(sig, name, f"{where}.{fname}")
    if isinstance(sig, Ramp) and not sig.end > sig.start:
        raise ConfigError(f"{where}: ramp end must be > start, got start={sig.start}, "
                          f"end={sig.end}")
    if isinstance(sig, Table):
        if len(sig.times) != len(sig.values):
            raise ConfigError(f"{where}: times and values must have the same length, got "
                              f"{len(sig.times)} and {len(sig.values)}")
        if any(b <= a for a, b in zip(sig.times, sig.times[1:], strict=False)):
            raise ConfigError(f"{where}.times must be strictly increasing, got {list(sig.times)}")


def signal_from_dict(data: Mapping[str, Any], where: str) -> Signal:
    """Build one signal from its TOML table (``kind`` plus that kind's fields)."""
    require_table(data, where)
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in SIGNAL_KINDS:
        raise ConfigError(f"{where}.kind must be one of {sorted(SIGNAL_KINDS)}, got {kind!r}")
    cls = SIGNAL_KINDS[kind]
    keys = _signal_fields(cls)
    check_keys(data, ["kind", *keys], where)
    missing = [f for f in keys if f not in data and f not in ("interpolation", "bus")]
    if missing:
        raise ConfigError(f"{where}: a {kind} signal needs {missing}")
    kw: dict[str, Any] = {}
    for f, v in with_quantities(cls, data, where, {"value": "value_W"}).items():
        if f == "kind":
            continue
        py = "value_W" if f == "value" else f
        kw[py] = tuple(v) if isinstance(v, list) else v
    try:
        with as_written(data):
            return cls(**kw)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
