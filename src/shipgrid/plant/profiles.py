"""Load profiles P_CPL(t) and P_PPL(t) (docs/scenarios.md §8–§10).

They are built from steps, pulses, pulse trains, ramps, piecewise tables (CSV) and sums
of these.

Every signal is piecewise affine in time and right-continuous: at a breakpoint it takes the
value that holds just after it. Every profile exposes its breakpoints, so the simulator can
restart its integrator exactly there.
"""

from __future__ import annotations

import csv
import difflib
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config_check import check_keys, not_utf8, number, require_table
from ..errors import ConfigError
from ..units import factor, scaled, with_quantities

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


PROFILE_FIELDS = ("cpl", "ppl", "csv", "interpolation", "columns", "extend")
"""The keys of a scenario TOML ``[profile]`` table."""
COLUMN_FIELDS = ("kind", "interpolation", "bus")
"""The keys of a ``[profile.columns.<name>]`` table."""
DEFAULT_COLUMNS = {"P_CPL": "cpl", "P_PPL": "ppl"}
"""The load columns of a CSV table read without ``[profile.columns]``, and their channels."""
EXTEND = ("refuse", "hold")
"""What ``profile.extend`` accepts: a CSV table that does not cover the run is refused, or
its first and last rows are held before and after it."""


@dataclass(frozen=True, kw_only=True)
class Column:
    """One load column of a CSV table, ``[profile.columns.<header name>]``.

    Parameters
    ----------
    kind
        The channel the column's load adds to: constant-power (``"cpl"``) or pulsed-power
        (``"ppl"``). Several columns may add to one channel.
        Bounds: one of "cpl", "ppl".
    interpolation
        Between rows this column is held (``"hold"``, a staircase: a pulse stays a pulse)
        or interpolated linearly (``"linear"``, a ramp).
        Bounds: one of "hold", "linear". Default: profile.interpolation.
    bus
        The bus the load is on, once the grid has several; "" (the default) is the single
        bus.
        Bounds: a bus name, or "".
    """

    kind: str
    interpolation: str = "hold"
    bus: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("cpl", "ppl"):
            raise ConfigError(f"kind must be 'cpl' or 'ppl', got {self.kind!r}")
        if self.interpolation not in ("hold", "linear"):
            raise ConfigError(f"interpolation must be 'hold' or 'linear', "
                              f"got {self.interpolation!r}")
        if not isinstance(self.bus, str):
            raise ConfigError(f"bus must be a bus name (a string), got {self.bus!r}")
        if self.bus and "bus" not in Table.__dataclass_fields__:
            raise ConfigError(f"bus {self.bus!r}: this version has a single bus; leave bus "
                              f"out")

    def signal(self, times: tuple[float, ...], values: tuple[float, ...]) -> Table:
        """The column as a :class:`Table` signal (on its bus, where signals have one)."""
        bus: dict[str, Any] = {"bus": self.bus} if self.bus else {}
        return Table(times=times, values=values, interpolation=self.interpolation, **bus)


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
    span
        The times a CSV table covers, checked against the run's (``extend``); None for
        signals defined at every time.

    Other Parameters
    ----------------
    csv : str
        In a scenario TOML instead of ``cpl`` and ``ppl``: the path of a CSV table,
        relative to the scenario file (:meth:`from_csv`). Its first column is the time
        ``t``, every other column one load, named by its header; a header may give its unit
        in brackets (``t [s]``, ``P_prop [MW]``; default s and W). A byte-order mark
        (a spreadsheet's "CSV UTF-8") is accepted, and ``;`` as the separator, with a
        decimal comma then allowed (``0,5``). Without ``columns`` the header must be
        ``t,P_CPL,P_PPL``.
        Default: none.
    interpolation : str
        With ``csv`` only: the default of every column's ``interpolation``: held between
        rows (``"hold"``) or interpolated linearly (``"linear"``).
        Default: "hold". Bounds: one of "hold", "linear".
    columns : table
        With ``csv`` only: one table per load column, named by its header without the
        unit, ``[profile.columns.P_prop]``, with the column's ``kind`` (``"cpl"`` or
        ``"ppl"``), ``interpolation`` and ``bus`` (§10). Every load column of the file must
        have one.
        Default: P_CPL and P_PPL, the channels they name.
    extend : str
        With ``csv`` only: a table that begins after t = 0 or ends before
        ``simulation.t_final`` is refused (``"refuse"``), or its first and last rows are
        held before and after it (``"hold"``).
        Default: "refuse". Bounds: one of EXTEND.
    """

    cpl: tuple[Signal, ...] = ()
    ppl: tuple[Signal, ...] = ()
    source: str = field(default="", compare=False)
    span: tuple[float, float] | None = field(default=None, compare=False)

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
        optional ``interpolation``, ``columns`` and ``extend``.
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
            interpolation = data.get("interpolation", "hold")
            columns = None
            if "columns" in data:
                columns = _columns(data["columns"], interpolation, f"{where}.columns")
            return cls.from_csv(p, interpolation=interpolation, columns=columns,
                                extend=data.get("extend", "refuse"))
        for key in ("interpolation", "columns", "extend"):
            if key in data:
                raise ConfigError(f"{where}.{key} applies only with csv")
        chans: dict[str, tuple[Signal, ...]] = {}
        for ch in ("cpl", "ppl"):
            raw = data.get(ch, [])
            if not isinstance(raw, list):
                raise ConfigError(f"{where}.{ch} must be a list of signal tables, got {raw!r}")
            chans[ch] = tuple(signal_from_dict(s, f"{where}.{ch}[{i}]") for i, s in enumerate(raw))
        return cls(cpl=chans["cpl"], ppl=chans["ppl"])

    @classmethod
    def from_csv(cls, path: str | Path, interpolation: str = "hold",
                 columns: Mapping[str, Column] | None = None,
                 extend: str = "hold") -> LoadProfile:
        """Read a CSV load table: a time column ``t``, then one column per load.

        Parameters
        ----------
        path
            The file (docs/scenarios.md §10: units in the headers, a byte-order mark, ``;``
            separators).
        interpolation
            How the columns of ``t,P_CPL,P_PPL`` (no ``columns``) go between rows:
            ``"hold"`` (a staircase) or ``"linear"``.
        columns
            Header name → :class:`Column` (its channel and interpolation); None for
            ``t,P_CPL,P_PPL``.
        extend
            ``"refuse"``: the profile records the span the table covers, which a
            :class:`~shipgrid.scenario.Scenario` checks against its run; ``"hold"``: the
            first and last rows hold before and after the table.
        """
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"profile.csv: file not found: {p}")
        if interpolation not in ("hold", "linear"):
            raise ConfigError(f"profile.interpolation must be 'hold' or 'linear', "
                              f"got {interpolation!r}")
        if extend not in EXTEND:
            raise ConfigError(f"profile.extend must be one of {list(EXTEND)}, got {extend!r}")
        if columns is None:
            columns = {name: Column(kind=kind, interpolation=interpolation)
                       for name, kind in DEFAULT_COLUMNS.items()}
        try:
            text = p.read_text(encoding="utf-8-sig")
        except UnicodeDecodeError as err:
            raise ConfigError(not_utf8(p, "profile.csv", err)) from None
        except OSError as err:
            raise ConfigError(f"cannot read profile.csv file {p}: {err.strerror}") from None
        times, loads = _read_table(p, text, columns)
        tt = tuple(times)
        sigs = {ch: tuple(columns[name].signal(tt, tuple(vals)) for name, vals in loads.items()
                          if columns[name].kind == ch) for ch in ("cpl", "ppl")}
        return cls(cpl=sigs["cpl"], ppl=sigs["ppl"], source=str(p),
                   span=(tt[0], tt[-1]) if extend == "refuse" else None)


def _columns(raw: Any, interpolation: str, where: str) -> dict[str, Column]:
    """The ``[profile.columns]`` tables as :class:`Column` objects, by header name."""
    require_table(raw, where)
    out = {}
    for name, col in raw.items():
        require_table(col, f"{where}.{name}")
        check_keys(col, COLUMN_FIELDS, f"{where}.{name}")
        if "kind" not in col:
            raise ConfigError(f"{where}.{name}: missing required key 'kind' (\"cpl\" or "
                              f"\"ppl\")")
        try:
            out[name] = Column(**{"interpolation": interpolation, **col})
        except ConfigError as err:
            raise ConfigError(f"{where}.{name}.{err}") from None
    if not out:
        raise ConfigError(f"{where} must name at least one load column")
    return out


_HEADER = re.compile(r"\s*(.*?)\s*(?:\[\s*(.*?)\s*\])?\s*")


def _read_table(p: Path, text: str, columns: Mapping[str, Column]
                ) -> tuple[list[float], dict[str, list[float]]]:
    """The times (s) and each load column (W) of a CSV table's text, checked row by row."""
    lines = text.splitlines()
    first = next((i for i, line in enumerate(lines) if line.strip()), None)
    if first is None:
        raise ConfigError(f"{p}: no header and no data rows")
    head_line = lines[first]
    delim = ";" if head_line.count(";") > head_line.count(",") else ","
    rows = enumerate(csv.reader(lines[first:], delimiter=delim), start=first + 1)
    head_no, head = next(rows)
    parsed = [_HEADER.fullmatch(h).groups() for h in head]  # type: ignore[union-attr]
    names = [name for name, _ in parsed]
    where = f"{p}:{head_no}"
    if names[0] != "t":
        raise ConfigError(f"{where}: header must begin with the time column t, got "
                          f"{delim.join(head)}")
    loads = names[1:]
    if set(columns) == set(DEFAULT_COLUMNS) and sorted(loads) != sorted(DEFAULT_COLUMNS):
        raise ConfigError(f"{where}: header must be t,P_CPL,P_PPL (or name every load column "
                          f"in [profile.columns]), got {delim.join(head)}")
    for name in loads:
        if name not in columns or loads.count(name) > 1:
            hint = difflib.get_close_matches(name, list(columns), n=1)
            why = "appears twice" if name in columns else (
                f"has no [profile.columns.{name}] table" + (f"; did you mean {hint[0]!r}?"
                                                            if hint else ""))
            raise ConfigError(f"{where}: header column {name!r} {why}")
    missing = [c for c in columns if c not in loads]
    if missing:
        raise ConfigError(f"{where}: profile.columns names {missing}, which the header "
                          f"{delim.join(head)} does not have")
    scale = [factor(unit or ("s" if i == 0 else "W"), "s" if i == 0 else "W",
                    f"{where}: column {names[i]!r}") for i, (_, unit) in enumerate(parsed)]
    times: list[float] = []
    cols: list[list[float]] = [[] for _ in loads]
    for line, row in rows:
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(names):
            raise ConfigError(f"{p}:{line}: expected {len(names)} columns "
                              f"{','.join(names)}, got {len(row)}")
        try:
            vals = [scaled(c.replace(",", ".") if delim == ";" else c, s)
                    for c, s in zip(row, scale, strict=True)]
        except ValueError:
            raise ConfigError(f"{p}:{line}: values must be numbers, got {row}") from None
        if not all(math.isfinite(v) for v in vals):
            raise ConfigError(f"{p}:{line}: values must be finite, got {row}")
        if times and vals[0] <= times[-1]:
            raise ConfigError(f"{p}:{line}: t must be strictly increasing, "
                              f"got {vals[0]} after {times[-1]}")
        times.append(vals[0])
        for col, v in zip(cols, vals[1:], strict=True):
            col.append(v)
    if not times:
        raise ConfigError(f"{p}: no data rows")
    return times, dict(zip(loads, cols, strict=True))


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
