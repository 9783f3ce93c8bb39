"""Load profiles P_CPL(t) and P_PPL(t) (docs/scenarios.md §8–§10).

They are built from steps, pulses, pulse trains, ramps, piecewise tables (CSV) and sums
of these.

Every signal is piecewise affine in time and right-continuous: at a breakpoint it takes the
value that holds just after it. Every profile exposes its breakpoints, so the simulator can
restart its integrator exactly there.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config_check import check_keys, not_utf8, number, require_table
from ..errors import ConfigError
from ..units import with_quantities

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class Signal:
    """Base class of a scalar, piecewise-affine, right-continuous load signal (W)."""

    kind: ClassVar[str] = ""

    def __post_init__(self) -> None:
        _check_signal(self, f"{self.kind} signal")

    def value(self, t: ArrayLike) -> FloatArray:
        """Signal value at ``t`` (right-hand limit at breakpoints)."""
        raise NotImplementedError

    def slope(self, t: ArrayLike) -> FloatArray:
        """Right derivative at ``t`` (W/s); non-zero only inside ramps and linear tables."""
        return np.zeros_like(np.asarray(t, dtype=float))

    def breakpoints(self) -> tuple[float, ...]:
        """Times at which the value or the slope changes."""
        return ()

    def to_dict(self) -> dict[str, Any]:
        """Dict form ``{"kind": ..., fields...}`` as in a scenario TOML (height as ``value``)."""
        d: dict[str, Any] = {"kind": self.kind}
        for k, v in self.__dict__.items():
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
        Unit: W. Bounds: any finite number.
    """

    kind: ClassVar[str] = "constant"
    value_W: float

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
        Unit: s. Bounds: any finite number.
    value_W
        The load's height (W); ``value`` in a scenario TOML.
        Unit: W. Bounds: any finite number.
    """

    kind: ClassVar[str] = "step"
    time: float
    value_W: float

    def value(self, t: ArrayLike) -> FloatArray:
        """``value_W`` from ``time`` on, 0 before."""
        return self.value_W * _window(t, self.time, math.inf)

    def breakpoints(self) -> tuple[float, ...]:
        """The step time."""
        return (self.time,)


@dataclass(frozen=True, kw_only=True)
class Pulse(Signal):
    """Rectangular pulse: P(t) = value on [start, start + duration), 0 elsewhere.

    Parameters
    ----------
    start
        When the pulse begins (s).
        Unit: s. Bounds: any finite number.
    duration
        How long it lasts (s).
        Unit: s. Bounds: (0, ∞).
    value_W
        The load's height (W); ``value`` in a scenario TOML.
        Unit: W. Bounds: any finite number.
    """

    kind: ClassVar[str] = "pulse"
    start: float
    duration: float
    value_W: float

    def value(self, t: ArrayLike) -> FloatArray:
        """``value_W`` on [start, start + duration), 0 elsewhere."""
        return self.value_W * _window(t, self.start, self.start + self.duration)

    def breakpoints(self) -> tuple[float, ...]:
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
        Unit: s. Bounds: any finite number.
    on
        Length of each pulse (s).
        Unit: s. Bounds: (0, ∞).
    off
        Gap between one pulse's end and the next one's start (s).
        Unit: s. Bounds: [0, ∞).
    count
        Number of pulses.
        Bounds: integer in [1, ∞).
    value_W
        The load's height (W); ``value`` in a scenario TOML.
        Unit: W. Bounds: any finite number.
    """

    kind: ClassVar[str] = "pulse_train"
    start: float
    on: float
    off: float
    count: int
    value_W: float

    def _pulses(self) -> list[Pulse]:
        period = self.on + self.off
        return [Pulse(start=self.start + n * period, duration=self.on, value_W=self.value_W)
                for n in range(self.count)]

    def value(self, t: ArrayLike) -> FloatArray:
        """The sum of the pulses at ``t``."""
        t = np.asarray(t, dtype=float)
        return sum((p.value(t) for p in self._pulses()), np.zeros_like(t))

    def breakpoints(self) -> tuple[float, ...]:
        """The start and end of every pulse."""
        return tuple(b for p in self._pulses() for b in p.breakpoints())


@dataclass(frozen=True, kw_only=True)
class Ramp(Signal):
    """Linear ramp: 0 before ``start``, rising linearly to ``value`` at ``end``, held after.

    Parameters
    ----------
    start
        When the ramp begins (s).
        Unit: s. Bounds: any finite number.
    end
        When it reaches ``value`` (s).
        Unit: s. Bounds: any finite number; end > start.
    value_W
        The load's height (W); ``value`` in a scenario TOML.
        Unit: W. Bounds: any finite number.
    """

    kind: ClassVar[str] = "ramp"
    start: float
    end: float
    value_W: float

    def value(self, t: ArrayLike) -> FloatArray:
        """0 before ``start``, linear up to ``value_W`` at ``end``, ``value_W`` after."""
        t = np.asarray(t, dtype=float)
        frac = np.clip((t - self.start) / (self.end - self.start), 0.0, 1.0)
        return self.value_W * frac

    def slope(self, t: ArrayLike) -> FloatArray:
        """value_W / (end − start) on [start, end), 0 elsewhere."""
        return self.value_W / (self.end - self.start) * _window(t, self.start, self.end)

    def breakpoints(self) -> tuple[float, ...]:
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
        Unit: s. Bounds: a non-empty list of finite numbers, strictly increasing.
    values
        The load at each of ``times`` (W).
        Unit: W. Bounds: a list of finite numbers, as long as ``times``.
    interpolation
        ``"hold"`` (a staircase) or ``"linear"`` between the times.
        Bounds: one of "hold", "linear".
    """

    kind: ClassVar[str] = "table"
    times: tuple[float, ...]
    values: tuple[float, ...]
    interpolation: str = "hold"

    def value(self, t: ArrayLike) -> FloatArray:
        """The tabulated value at ``t``, held or interpolated."""
        t = np.asarray(t, dtype=float)
        ts, vs = np.asarray(self.times), np.asarray(self.values)
        if self.interpolation == "linear":
            return np.interp(t, ts, vs)
        idx = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 1)
        return vs[idx]

    def slope(self, t: ArrayLike) -> FloatArray:
        """The slope of the linear interpolation at ``t`` (0 when held, before and after)."""
        t = np.asarray(t, dtype=float)
        if self.interpolation != "linear" or len(self.times) < 2:
            return np.zeros_like(t)
        ts, vs = np.asarray(self.times), np.asarray(self.values)
        slopes = np.append(np.diff(vs) / np.diff(ts), 0.0)
        idx = np.searchsorted(ts, t, side="right") - 1
        return np.where(idx < 0, 0.0, slopes[np.clip(idx, 0, len(ts) - 1)])

    def breakpoints(self) -> tuple[float, ...]:
        """The table's times."""
        return tuple(self.times)


SIGNAL_KINDS: dict[str, type[Signal]] = {
    c.kind: c for c in (Constant, Step, Pulse, PulseTrain, Ramp, Table)
}
# In TOML the height is written ``value`` (W); in Python it is ``value_W`` so it cannot
# shadow the method ``value(t)``.
_TOML_NAME = {"value_W": "value"}


def _signal_fields(cls: type[Signal]) -> list[str]:
    return [_TOML_NAME.get(f, f) for f in cls.__dataclass_fields__]


def _check_signal(sig: Signal, where: str) -> None:
    """Validate the numbers of one signal."""
    for name, v in sig.__dict__.items():
        fname = _TOML_NAME.get(name, name)
        if name == "count":
            number(v, f"{where}.{fname}", minimum=1, integer=True)
        elif name in ("duration", "on", "off"):
            number(v, f"{where}.{fname}", minimum=0.0, strict=name != "off", unit="s")
        elif name in ("times", "values"):
            if not isinstance(v, tuple) or not v:
                raise ConfigError(f"{where}.{fname} must be a non-empty list of numbers, got {v!r}")
            for i, e in enumerate(v):
                number(e, f"{where}.{fname}[{i}]")
        elif name == "interpolation":
            if v not in ("hold", "linear"):
                raise ConfigError(f"{where}.interpolation must be 'hold' or 'linear', got {v!r}")
        else:
            number(v, f"{where}.{fname}")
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
    fields = _signal_fields(cls)
    check_keys(data, ["kind", *fields], where)
    missing = [f for f in fields if f not in data and f != "interpolation"]
    if missing:
        raise ConfigError(f"{where}: a {kind} signal needs {missing}")
    kw = {}
    for f, v in with_quantities(cls, data, where, {"value": "value_W"}).items():
        if f == "kind":
            continue
        py = "value_W" if f == "value" else f
        kw[py] = tuple(v) if isinstance(v, list) else v
    try:
        return cls(**kw)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None


PROFILE_FIELDS = ("cpl", "ppl", "csv", "interpolation")
"""The keys of a scenario TOML ``[profile]`` table."""


@dataclass(frozen=True, kw_only=True)
class LoadProfile:
    """The two load channels, each a sum of signals: d(t) = [P_CPL(t), P_PPL(t)] (W).

    Parameters
    ----------
    cpl, ppl
        Signals summed into the constant-power load and the pulsed-power load.
    source
        Where the profile came from (a built-in name or a CSV path), for the record.

    Other Parameters
    ----------------
    csv : str
        In a scenario TOML instead of ``cpl`` and ``ppl``: the path of a CSV table
        ``t,P_CPL,P_PPL`` (s, W, W), relative to the scenario file (:meth:`from_csv`).
        Default: none.
    interpolation : str
        With ``csv`` only: the loads are held between rows (``"hold"``) or interpolated
        linearly (``"linear"``).
        Default: "hold". Bounds: one of "hold", "linear".
    """

    cpl: tuple[Signal, ...] = ()
    ppl: tuple[Signal, ...] = ()
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "cpl", tuple(self.cpl))
        object.__setattr__(self, "ppl", tuple(self.ppl))

    @staticmethod
    def _sum(signals: Sequence[Signal], t: FloatArray, slope: bool) -> FloatArray:
        out = np.zeros_like(t)
        for s in signals:
            out = out + (s.slope(t) if slope else s.value(t))
        return out

    def loads(self, t: ArrayLike) -> FloatArray:
        """[P_CPL, P_PPL] at ``t``: shape ``(*t.shape, 2)``, right-hand limit at breakpoints."""
        t = np.asarray(t, dtype=float)
        return np.stack([self._sum(self.cpl, t, False), self._sum(self.ppl, t, False)], -1)

    def slopes(self, t: ArrayLike) -> FloatArray:
        """Right derivative of :meth:`loads` (W/s), same shape."""
        t = np.asarray(t, dtype=float)
        return np.stack([self._sum(self.cpl, t, True), self._sum(self.ppl, t, True)], -1)

    def total(self, t: ArrayLike) -> FloatArray:
        """P_CPL + P_PPL at ``t``."""
        return self.loads(t).sum(-1)

    def breakpoints(self, t0: float = -math.inf, t1: float = math.inf) -> tuple[float, ...]:
        """Sorted distinct breakpoints strictly inside (t0, t1)."""
        pts = {b for s in (*self.cpl, *self.ppl) for b in s.breakpoints()}
        return tuple(sorted(b for b in pts if t0 < b < t1))

    def affine(self, a: float, b: float) -> tuple[FloatArray, FloatArray]:
        """(d(a⁺), ḋ) on an interval [a, b] that contains no breakpoint inside.

        Evaluated at the midpoint, so that floating-point round-off at a or b cannot pick the
        value of the neighbouring segment.
        """
        mid = 0.5 * (a + b)
        slope = self.slopes(mid)
        return self.loads(mid) - slope * (mid - a), slope

    def mean(self, a: float, b: float) -> FloatArray:
        """Mean of [P_CPL, P_PPL] over [a, b] (exact for piecewise-affine signals)."""
        edges = [a, *self.breakpoints(a, b), b]
        total = np.zeros(2)
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            total += self.loads(0.5 * (lo + hi)) * (hi - lo)
        return total / (b - a)

    def scaled(self, factor: float) -> LoadProfile:
        """The same profile with every load multiplied by ``factor`` (times unchanged)."""
        def scale(sig: Signal) -> Signal:
            kw = {}
            for k, v in sig.__dict__.items():
                if k == "value_W":
                    v = v * factor
                elif k == "values":
                    v = tuple(e * factor for e in v)
                kw[k] = v
            return type(sig)(**kw)
        return LoadProfile(cpl=tuple(map(scale, self.cpl)), ppl=tuple(map(scale, self.ppl)),
                           source=f"{self.source} ×{factor:g}")

    # ---- (de)serialisation -------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """TOML form: ``{"cpl": [signal...], "ppl": [signal...]}``."""
        return {"cpl": [s.to_dict() for s in self.cpl], "ppl": [s.to_dict() for s in self.ppl]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "profile",
                  base_dir: Path | None = None) -> LoadProfile:
        """Build from a TOML ``[profile]`` table.

        Either ``cpl``/``ppl`` signal lists, or ``csv = "path"`` (relative to ``base_dir``) with
        an optional ``interpolation``.
        """
        require_table(data, where)
        check_keys(data, PROFILE_FIELDS, where)
        if "csv" in data:
            if "cpl" in data or "ppl" in data:
                raise ConfigError(f"{where}: give either csv or cpl/ppl signal lists, not both")
            path = data["csv"]
            if not isinstance(path, str):
                raise ConfigError(f"{where}.csv must be a file path string, got {path!r}")
            p = Path(path)
            if base_dir is not None and not p.is_absolute():
                p = base_dir / p
            return cls.from_csv(p, interpolation=data.get("interpolation", "hold"))
        if "interpolation" in data:
            raise ConfigError(f"{where}.interpolation applies only with csv")
        chans: dict[str, tuple[Signal, ...]] = {}
        for ch in ("cpl", "ppl"):
            raw = data.get(ch, [])
            if not isinstance(raw, list):
                raise ConfigError(f"{where}.{ch} must be a list of signal tables, got {raw!r}")
            chans[ch] = tuple(signal_from_dict(s, f"{where}.{ch}[{i}]") for i, s in enumerate(raw))
        return cls(cpl=chans["cpl"], ppl=chans["ppl"])

    @classmethod
    def from_csv(cls, path: str | Path, interpolation: str = "hold") -> LoadProfile:
        """Read a CSV with header ``t,P_CPL,P_PPL`` (s, W, W).

        Rows must have strictly increasing t. Between rows the loads are held
        (``"hold"``, a staircase) or interpolated linearly (``"linear"``).
        """
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"profile.csv: file not found: {p}")
        try:
            return cls._read_csv(p, interpolation)
        except UnicodeDecodeError as err:
            raise ConfigError(not_utf8(p, "profile.csv", err)) from None
        except OSError as err:
            raise ConfigError(f"cannot read profile.csv file {p}: {err.strerror}") from None

    @classmethod
    def _read_csv(cls, p: Path, interpolation: str) -> LoadProfile:
        times: list[float] = []
        cols: list[list[float]] = [[], []]
        with p.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header = [h.strip() for h in next(reader, [])]
            if header != ["t", "P_CPL", "P_PPL"]:
                raise ConfigError(f"{p}:1: header must be t,P_CPL,P_PPL, got {','.join(header)}")
            for line, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != 3:
                    raise ConfigError(f"{p}:{line}: expected 3 columns t,P_CPL,P_PPL, "
                                      f"got {len(row)}")
                try:
                    vals = [float(c) for c in row]
                except ValueError:
                    raise ConfigError(f"{p}:{line}: values must be numbers, got {row}") from None
                if not all(math.isfinite(v) for v in vals):
                    raise ConfigError(f"{p}:{line}: values must be finite, got {row}")
                if times and vals[0] <= times[-1]:
                    raise ConfigError(f"{p}:{line}: t must be strictly increasing, "
                                      f"got {vals[0]} after {times[-1]}")
                times.append(vals[0])
                cols[0].append(vals[1])
                cols[1].append(vals[2])
        if not times:
            raise ConfigError(f"{p}: no data rows")
        if interpolation not in ("hold", "linear"):
            raise ConfigError(f"profile.interpolation must be 'hold' or 'linear', "
                              f"got {interpolation!r}")
        tt = tuple(times)
        return cls(cpl=(Table(times=tt, values=tuple(cols[0]), interpolation=interpolation),),
                   ppl=(Table(times=tt, values=tuple(cols[1]), interpolation=interpolation),),
                   source=str(p))


def paper_profile() -> LoadProfile:
    """The built-in ``paper`` profile (docs/model.md §9.1).

    P_CPL: 18 MW on 0–8 s, 24 MW on 8–16 s, 20 MW on 16–20 s.
    P_PPL: one 8 MW pulse on 4.0–6.0 s, and four 8 MW pulses of 0.25 s every 0.5 s from 12 s.
    """
    return LoadProfile(
        cpl=(Table(times=(0.0, 8.0, 16.0), values=(18e6, 24e6, 20e6)),),
        ppl=(Pulse(start=4.0, duration=2.0, value_W=8e6),
             PulseTrain(start=12.0, on=0.25, off=0.25, count=4, value_W=8e6)),
        source="paper",
    )
