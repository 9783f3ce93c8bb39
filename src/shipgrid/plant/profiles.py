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
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..config_check import check_keys, not_utf8, require_table
from ..errors import ConfigError
from ..schema import Choice, FieldSchema, check_fields, choice, described
from ..units import factor, scaled
from .grid import Grid
from .signals import (
    INTERPOLATIONS,
    Pulse,
    PulseTrain,
    Signal,
    Table,
    signal_from_dict,
)

PROFILE_FIELDS = ("cpl", "ppl", "csv", "interpolation", "columns", "extend")
"""The keys of a scenario TOML ``[profile]`` table."""
COLUMN_FIELDS = ("kind", "interpolation", "bus")
"""The keys of a ``[profile.columns.<name>]`` table."""
DEFAULT_COLUMNS = {"P_CPL": "cpl", "P_PPL": "ppl"}
"""The load columns of a CSV table read without ``[profile.columns]``, and their channels."""
EXTEND = ("refuse", "hold")
"""What ``profile.extend`` accepts: a CSV table that does not cover the run is refused, or
its first and last rows are held before and after it."""
CHANNELS = ("cpl", "ppl")
"""The load channels: constant-power and pulsed-power."""
KEY_SCHEMAS: dict[str, FieldSchema] = {
    "csv": FieldSchema(default="none"),
    "interpolation": FieldSchema(bounds=Choice(INTERPOLATIONS), default='"hold"'),
    "columns": FieldSchema(default="P_CPL and P_PPL, the channels they name"),
    "extend": FieldSchema(bounds=Choice(EXTEND), default='"refuse"'),
}
"""The schemas of the ``[profile]`` keys that are no field of :class:`LoadProfile`."""


@dataclass(frozen=True, kw_only=True)
class Column:
    """One load column of a CSV table, ``[profile.columns.<header name>]``.

    Parameters
    ----------
    kind
        The channel the column's load adds to: constant-power (``"cpl"``) or pulsed-power
        (``"ppl"``). Several columns may add to one channel.
    interpolation
        Between rows this column is held (``"hold"``, a staircase: a pulse stays a pulse)
        or interpolated linearly (``"linear"``, a ramp).
    bus
        The bus the load is on, once the grid has several; "" (the default) is the single
        bus.
    """

    kind: str = choice(values=CHANNELS)
    interpolation: str = choice("hold", values=INTERPOLATIONS, shown="profile.interpolation")
    bus: str = described("", note='a bus name, or ""')

    def __post_init__(self) -> None:
        check_fields(self, str)
        if not isinstance(self.bus, str):
            raise ConfigError(f"bus must be a bus name (a string), got {self.bus!r}")

    def signal(self, times: tuple[float, ...], values: tuple[float, ...]) -> Table:
        """The column as a :class:`Table` signal on its bus."""
        return Table(times=times, values=values, interpolation=self.interpolation,
                     bus=self.bus)


@dataclass(frozen=True, kw_only=True)
class LoadProfile:
    """The two load channels, each a sum of signals: d(t) = [P_CPL(t), P_PPL(t)] (W).

    Parameters
    ----------
    cpl
        Signals summed into the constant-power load (W).
    ppl
        Signals summed into the pulsed-power load (W).
    source
        Where the profile came from (a built-in name or a CSV path), for the record.

    Other Parameters
    ----------------
    span
        The times a CSV table covers, checked against the run's (``extend``); None for
        signals defined at every time.
    keys
        The scenario file's key of each load, ``cpl`` then ``ppl``, where it is not
        ``profile.cpl[i]``: ``profile.columns.<name>`` for a CSV table's column (for the
        messages); () otherwise.

    Other Parameters
    ----------------
    csv : str
        In a scenario TOML instead of ``cpl`` and ``ppl``: the path of a CSV table,
        relative to the scenario file (:meth:`from_csv`). Its first column is the time
        ``t``, every other column one load, named by its header; a header may give its unit
        in brackets (``t [s]``, ``P_prop [MW]``; default s and W). A byte-order mark
        (a spreadsheet's "CSV UTF-8") is accepted, and ``;`` as the separator, with a
        decimal comma (``0,5``) or a decimal point, one of them in a file; a number that
        could also read as digits grouped by thousands (``9.500``) is refused unless the
        file's other numbers say which. Without ``columns`` the header must be
        ``t,P_CPL,P_PPL``.
    interpolation : str
        With ``csv`` only: the default of every column's ``interpolation``: held between
        rows (``"hold"``) or interpolated linearly (``"linear"``).
    columns : table
        With ``csv`` only: one table per load column, named by its header without the
        unit, ``[profile.columns.P_prop]``, with the column's ``kind`` (``"cpl"`` or
        ``"ppl"``), ``interpolation`` and ``bus`` (§10). Every load column of the file must
        have one.
    extend : str
        With ``csv`` only: a table that begins after t = 0 or ends before
        ``simulation.t_final`` is refused (``"refuse"``), or its first and last rows are
        held before and after it (``"hold"``).
    """

    cpl: tuple[Signal, ...] = ()
    ppl: tuple[Signal, ...] = ()
    source: str = field(default="", compare=False)
    span: tuple[float, float] | None = field(default=None, compare=False)
    keys: tuple[str, ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "cpl", tuple(self.cpl))
        object.__setattr__(self, "ppl", tuple(self.ppl))

    @staticmethod
    def _sum(signals: Sequence[Signal], t: FloatArray, slope: bool) -> FloatArray:
        out = np.zeros_like(t)
        for s in signals:
            out = out + (s.slope(t) if slope else s.value(t))
        return out

    def check_buses(self, grid: Grid) -> None:
        """Raise a :class:`ConfigError` unless every load is on a bus of ``grid``.

        The message names the load by its key in the scenario file: ``profile.cpl[0]``, or
        ``profile.columns.<name>`` for a column of a CSV table.
        """
        where = iter(self.keys or [f"profile.{ch}[{i}]" for ch, sigs in
                                   (("cpl", self.cpl), ("ppl", self.ppl))
                                   for i in range(len(sigs))])
        for s, key in zip((*self.cpl, *self.ppl), where, strict=True):
            grid.bus_index(s.bus, f"{key}.bus")

    def _stacked(self, t: FloatArray, slope: bool, grid: Grid | None) -> FloatArray:
        if grid is None:
            return np.stack([self._sum(self.cpl, t, slope), self._sum(self.ppl, t, slope)], -1)
        out = np.zeros((*t.shape, 2 * len(grid.bus_names)))
        for col, signals in ((0, self.cpl), (1, self.ppl)):
            for s in signals:
                b = grid.bus_index(s.bus, "bus of a load")
                out[..., 2 * b + col] += s.slope(t) if slope else s.value(t)
        return out

    def loads(self, t: ArrayLike, grid: Grid | None = None) -> FloatArray:
        """[P_CPL, P_PPL] at ``t``: shape ``(*t.shape, 2)``, right-hand limit at breakpoints.

        With ``grid``, the loads of each of its buses, [P_CPL,b, P_PPL,b, ...]: shape
        ``(*t.shape, 2 n_b)`` (the same for a grid of one bus).
        """
        return self._stacked(np.asarray(t, dtype=float), False, grid)

    def slopes(self, t: ArrayLike, grid: Grid | None = None) -> FloatArray:
        """Right derivative of :meth:`loads` (W/s), same shape."""
        return self._stacked(np.asarray(t, dtype=float), True, grid)

    def total(self, t: ArrayLike) -> FloatArray:
        """P_CPL + P_PPL at ``t``."""
        return self.loads(t).sum(-1)

    def breakpoints(self, t0: float = -math.inf, t1: float = math.inf) -> tuple[float, ...]:
        """Sorted distinct breakpoints strictly inside (t0, t1)."""
        pts = {b for s in (*self.cpl, *self.ppl) for b in s.breakpoints(t0, t1)}
        return tuple(sorted(b for b in pts if t0 < b < t1))

    def affine(self, a: float, b: float, grid: Grid | None = None
               ) -> tuple[FloatArray, FloatArray]:
        """(d(a⁺), ḋ) on an interval [a, b] that contains no breakpoint inside.

        One interval of :meth:`affines`.
        """
        d0, slope = self.affines(np.array([a]), np.array([b]), grid)
        return d0[0], slope[0]

    def affines(self, a: ArrayLike, b: ArrayLike, grid: Grid | None = None
                ) -> tuple[FloatArray, FloatArray]:
        """(d(a⁺), ḋ) on each interval [a_i, b_i], none with a breakpoint inside.

        Evaluated at the midpoints, so that floating-point round-off at a or b cannot pick
        the value of the neighbouring segment: d(a⁺) = d(m) − ḋ·(m − a), m = (a + b)/2.
        """
        lo, hi = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        mid = 0.5 * (lo + hi)
        slope = self.slopes(mid, grid)
        return self.loads(mid, grid) - slope * (mid - lo)[:, None], slope

    def mean(self, a: float, b: float, grid: Grid | None = None) -> FloatArray:
        """Mean of :meth:`loads` over [a, b] (exact for piecewise-affine signals)."""
        return self.means(np.array([a, b]), grid)[0]

    def means(self, edges: ArrayLike, grid: Grid | None = None) -> FloatArray:
        """Mean of :meth:`loads` over each [edges_i, edges_i+1] (edges increasing).

        Exact for piecewise-affine signals: (1/(b − a)) Σ_j d(m_j)·(c_j+1 − c_j) over the
        pieces [c_j, c_j+1] that the breakpoints cut [a, b] into, m_j their midpoints.
        """
        edges = np.asarray(edges, dtype=float)
        cuts = np.union1d(edges, self.breakpoints(edges[0], edges[-1]))
        mids = 0.5 * (cuts[:-1] + cuts[1:])
        weighted = self.loads(mids, grid) * np.diff(cuts)[:, None]
        starts = np.searchsorted(cuts, edges[:-1])
        return np.add.reduceat(weighted, starts, axis=0) / np.diff(edges)[:, None]

    def scaled(self, factor: float) -> LoadProfile:
        """The same profile with every load multiplied by ``factor`` (times unchanged)."""
        def scale(sig: Signal) -> Signal:
            kw = {}
            for k, v in ((f.name, getattr(sig, f.name)) for f in fields(sig)):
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
        for ch in CHANNELS:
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
            why = "a folder, not a CSV file" if p.is_dir() else "file not found"
            raise ConfigError(f"profile.csv: {why}: {p}")
        for key, value in (("interpolation", interpolation), ("extend", extend)):
            KEY_SCHEMAS[key].check(value, f"profile.{key}")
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
        names = {ch: tuple(name for name in loads if columns[name].kind == ch)
                 for ch in CHANNELS}
        return cls(cpl=tuple(columns[n].signal(tt, tuple(loads[n])) for n in names["cpl"]),
                   ppl=tuple(columns[n].signal(tt, tuple(loads[n])) for n in names["ppl"]),
                   source=str(p), span=(tt[0], tt[-1]) if extend == "refuse" else None,
                   keys=tuple(f"profile.columns.{n}" for n in (*names["cpl"], *names["ppl"])))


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

_GROUPED = re.compile(r"\s*[+-]?[1-9]\d{0,2}(?:([.,])\d{3})+\s*")
"""A number that reads as digits grouped by thousands: ``9.500``, ``1,250``, ``12.345.678``."""


def _decimal_marks(p: Path, cells: Sequence[tuple[int, str, str]]) -> dict[int, str]:
    """The decimal mark of each cell of a ``;`` table, read one way only, or a ConfigError.

    A ``;`` table may use a decimal comma or a decimal point, not both (a spreadsheet of one
    locale writes one). The file's mark is the one that its unambiguous cells use
    (``0,5``, ``12.25``: not three digits after the mark). A cell whose digits could be
    grouped by thousands (``9.500``: 9.5 with a decimal point, 9 500 with a thousands
    separator) reads as a decimal only where the file's mark is that cell's mark; otherwise
    it is refused with its row, column and both readings. Thousands separators are never
    read: a number with two marks, or two groups (``1.234.567``), is refused.

    Parameters
    ----------
    cells
        (line, column, text) of every cell.

    Returns
    -------
    Per cell index, ``"."`` or ``","``; a cell without a mark gets the file's.
    """
    clear: dict[str, tuple[int, str, str]] = {}
    for line, col, text in cells:
        marks = {m for m in ".," if m in text}
        if len(marks) == 2 or text.count(next(iter(marks), "?")) > 1:
            raise ConfigError(f"{p}:{line}: column {col!r}: {text.strip()!r} has a thousands "
                              "separator, which is not read: write the number without it")
        if marks and not _GROUPED.fullmatch(text):
            clear.setdefault(marks.pop(), (line, col, text))
    if len(clear) == 2:
        (l1, c1, t1), (l2, c2, t2) = clear[","], clear["."]
        raise ConfigError(f"{p}: mixed decimal marks: {t1.strip()!r} (line {l1}, column "
                          f"{c1!r}) has a decimal comma and {t2.strip()!r} (line {l2}, column "
                          f"{c2!r}) a decimal point; a table uses one")
    mark = next(iter(clear), None)
    out: dict[int, str] = {}
    for i, (line, col, text) in enumerate(cells):
        grouped = _GROUPED.fullmatch(text)
        if grouped and grouped.group(1) != mark:
            m = grouped.group(1)
            as_decimal = float(text.replace(",", "."))
            as_grouped = float(text.replace(m, ""))
            raise ConfigError(
                f"{p}:{line}: column {col!r}: {text.strip()!r} reads as {as_decimal:g} (a "
                f"decimal {'comma' if m == ',' else 'point'}) or as {as_grouped:g} (a "
                f"thousands separator), and the table's other numbers do not say which: "
                f"write it with the table's decimal mark and no thousands separator")
        out[i] = mark or "."
    return out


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
    table: list[tuple[int, list[str]]] = []
    for line, row in rows:
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(names):
            raise ConfigError(f"{p}:{line}: expected {len(names)} columns "
                              f"{','.join(names)}, got {len(row)}")
        table.append((line, row))
    if delim == ";":
        cells = [(line, h, c) for line, row in table for h, c in zip(head, row, strict=True)]
        marks = iter(_decimal_marks(p, cells).values())
        table = [(line, [c.replace(",", ".") if next(marks) == "," else c for c in row])
                 for line, row in table]
    times: list[float] = []
    cols: list[list[float]] = [[] for _ in loads]
    for line, row in table:
        try:
            vals = [scaled(c, s) for c, s in zip(row, scale, strict=True)]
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
