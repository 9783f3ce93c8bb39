"""Parameter sweeps: many closed loops of one base scenario, run in parallel, resumable.

A sweep is a pure description (:class:`Sweep`, read from TOML): a base scenario, the fields
to vary and how to combine them (a cartesian ``grid`` or a zipped ``list``), an optional
reference cell (e.g. CS-I, for the cost saving of every cell against it) and the figures to
draw. :func:`run_sweep` runs it into a folder::

    DIR/sweep.json          the definition used (a folder made by another one is refused)
    DIR/cells/<key>.json    one file per finished cell, written atomically at once
    DIR/runs/<key>/         the cell's run folder (docs/outputs.md), with ``keep_runs``
    DIR/results.csv         one row per cell: the varied fields, then every metric
    DIR/figures/            heatmaps and the Pareto plot the sweep asks for

Every cell is computed by the same pure function, :func:`run_cell`, on a local process pool
or on an existing Dask ``distributed`` cluster; both give the same results (only the wall
times of the solver, ``solve_time_ms.*``, differ from run to run). Running a sweep again into
the same folder resumes it: only the cells without a file are computed.

Fields are addressed by dotted paths into the scenario's TOML form
(:meth:`~shipgrid.scenario.Scenario.to_dict`), e.g. ``controller``, ``nmpc.Q``,
``profile.ppl[0].value``, ``grid.units[3].psi``. Every cell is built through
:meth:`Scenario.from_dict`, so it is validated exactly like a user's scenario file.
"""

from __future__ import annotations

import copy
import csv
import difflib
import hashlib
import importlib.metadata
import itertools
import json
import math
import os
import re
import signal
import socket
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import as_completed as _futures_completed
from concurrent.futures import wait as _futures_wait
from contextlib import contextmanager
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from enum import StrEnum
from operator import methodcaller
from pathlib import Path
from types import FrameType
from typing import IO, Any, Protocol

from .version import __version__
from .config_check import check_keys, enum_value, number, read_toml, require_table
from .console import (
    LOG_NAME,
    append_log,
    capture_native_output,
    clipped,
    console,
    console_is_terminal,
)
from .errors import ConfigError, ShipgridError
from .metrics import saving_pct
from .output import atomic_write, write_json
from .scenario import BUILTIN_SCENARIOS, Scenario, load_scenario

SWEEP_DIR = Path(__file__).parent / "data" / "sweeps"
"""Where the built-in sweeps (``<name>.toml``) live."""

SWEEP_FIELDS = ("name", "description", "base", "set", "mode", "vary", "reference", "plots")
VARY_FIELDS = ("field", "values", "label", "factor")
HEATMAP_FIELDS = ("x", "y", "panels", "metrics")
PARETO_FIELDS = ("x", "y", "label", "series")

SAVING_COLUMN = "operating_cost_saving_pct"
"""Operating-cost saving of a cell against the reference cell (%), docs/model.md §10.9."""

METRIC_COLUMNS = (
    "voltage_mape_pct", "Vo_min", "Vo_max", "time_outside_1pct_s", "time_outside_4pct_s",
    "recovery_time_mean_s", "events_not_recovered", "power_settling_time_mean_s",
    "sc_return_time_mean_s", "power_balance_max_W", "operating_cost", SAVING_COLUMN,
    "solve_time_ms.median", "solve_time_ms.p95", "solve_time_ms.max", "iterations.mean",
    "iterations.max", "solver_failures", "max_slack_V",
)
"""Scalar metric columns a figure may name (plus ``sharing_ratio.*`` and ``fallbacks.*``)."""

HEATMAP_METRICS = ("voltage_mape_pct", "Vo_min", "recovery_time_mean_s", "operating_cost")
"""Heatmaps drawn when ``[plots.heatmap]`` names no ``metrics``."""

RESULTS_EVERY_S = 2.0
"""While a sweep runs, ``results.csv`` is rewritten at most this often (the cell files are
the durable record; the table is rewritten from them at the end, and on an interruption)."""

DASK_CONNECT_TIMEOUT_S = 20.0
"""How long to wait for the Dask scheduler to answer, and for its first worker."""


class SweepMode(StrEnum):
    """How the varied fields combine into cells."""

    GRID = "grid"
    """Cartesian product of every field's values (the first field varies slowest)."""
    LIST = "list"
    """The values zipped: cell i takes the i-th value of every field (equal lengths)."""


class CellStatus(StrEnum):
    """How a cell ended."""

    OK = "ok"
    """The run completed and its metrics are recorded."""
    ERROR = "error"
    """The run raised, or stopped early (e.g. voltage collapse); the error is recorded."""


class CellRole(StrEnum):
    """What a cell is for."""

    CELL = "cell"
    """A point of the sweep."""
    REFERENCE = "reference"
    """The reference run the cost saving of every cell is measured against."""


# ---- field paths ---------------------------------------------------------------------------
_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")

PathPart = str | int


def parse_field(path: Any, where: str = "field") -> tuple[PathPart, ...]:
    """Split a dotted field path into keys and list indices.

    ``"profile.ppl[0].value"`` → ``("profile", "ppl", 0, "value")``.

    Raises
    ------
    ConfigError
        If ``path`` is not a string of ``key`` / ``key[index]`` segments joined by dots.
    """
    if not isinstance(path, str) or not path:
        raise ConfigError(f"{where} must be a dotted field path such as 'nmpc.Q' or "
                          f"'profile.ppl[0].value', got {path!r}")
    parts: list[PathPart] = []
    for seg in path.split("."):
        m = _SEGMENT.fullmatch(seg)
        if m is None:
            raise ConfigError(f"{where} {path!r}: segment {seg!r} must be a key or key[index] "
                              f"(e.g. 'profile.ppl[0].value')")
        parts.append(m.group(1))
        parts.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return tuple(parts)


def _show(parts: Sequence[PathPart]) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out or "the scenario"


def _child(node: Any, part: PathPart, done: Sequence[PathPart], path: str) -> Any:
    """``node[part]``, or a ConfigError saying why the path does not exist there."""
    here = _show(done)
    if isinstance(part, int):
        if not isinstance(node, list):
            raise ConfigError(f"unknown field {path!r}: {here} is not a list, so it takes no "
                              f"index [{part}]")
        if part >= len(node):
            count = f"{len(node)} {'entry' if len(node) == 1 else 'entries'}"
            raise ConfigError(f"unknown field {path!r}: {here} has {count}, index [{part}] "
                              f"is out of range")
        return node[part]
    if isinstance(node, list):
        raise ConfigError(f"unknown field {path!r}: {here} is a list; index it, e.g. "
                          f"{here}[0].{part}")
    if not isinstance(node, Mapping):
        raise ConfigError(f"unknown field {path!r}: {here} is a value, not a table")
    if part not in node:
        keys = [str(k) for k in node]
        hint = ([k for k in keys if k.lower() == part.lower()]
                or difflib.get_close_matches(part, keys, n=1))
        extra = f"did you mean {_show([*done, hint[0]])!r}?" if hint else f"keys: {keys}"
        raise ConfigError(f"unknown field {path!r}: {here} has no key {part!r}; {extra}")
    return node[part]


def get_field(data: Mapping[str, Any], path: str) -> Any:
    """The value at ``path`` in a scenario dict (ConfigError with a hint if there is none)."""
    node: Any = data
    parts = parse_field(path)
    for i, part in enumerate(parts):
        node = _child(node, part, parts[:i], path)
    return node


def set_field(data: Mapping[str, Any], path: str, value: Any) -> dict[str, Any]:
    """A deep copy of ``data`` with the existing field at ``path`` replaced by ``value``."""
    out = copy.deepcopy(dict(data))
    parts = parse_field(path)
    node: Any = out
    for i, part in enumerate(parts[:-1]):
        node = _child(node, part, parts[:i], path)
    _child(node, parts[-1], parts[:-1], path)  # the field itself must exist
    node[parts[-1]] = copy.deepcopy(value)
    return out


def apply_assignments(base: Mapping[str, Any], assignments: Iterable[tuple[str, Any]]
                      ) -> dict[str, Any]:
    """``base`` with every (field path, value) of ``assignments`` set, in order."""
    out = copy.deepcopy(dict(base))
    for path, value in assignments:
        out = set_field(out, path, value)
    return out


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


# ---- the description -----------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class Vary:
    """One varied field.

    Parameters
    ----------
    field
        Dotted path into the scenario's TOML form, e.g. ``profile.ppl[0].duration``.
    values
        The values it takes (any TOML values: numbers, strings, tables, lists).
    label
        Axis and legend label for figures (default: the path).
    factor
        Display factor for figures (e.g. 1e-6 to show W as MW); the data are not scaled.
    """

    field: str
    values: tuple[Any, ...]
    label: str = ""
    factor: float = 1.0

    def __post_init__(self) -> None:
        parse_field(self.field, "vary.field")
        object.__setattr__(self, "values", tuple(self.values))
        if not self.values:
            raise ConfigError(f"vary {self.field!r}: values must be a non-empty list")
        if not isinstance(self.label, str):
            raise ConfigError(f"vary {self.field!r}: label must be a string, got {self.label!r}")
        object.__setattr__(self, "factor", number(self.factor, f"vary {self.field!r}: factor",
                                                  minimum=0.0, strict=True))

    @property
    def display(self) -> str:
        """The label figures use."""
        return self.label or self.field

    def to_dict(self) -> dict[str, Any]:
        """TOML form."""
        d: dict[str, Any] = {"field": self.field, "values": list(self.values)}
        if self.label:
            d["label"] = self.label
        if self.factor != 1.0:
            d["factor"] = self.factor
        return d


@dataclass(frozen=True, kw_only=True)
class HeatmapSpec:
    """Heatmaps of metrics over two varied fields, one panel per value of a third.

    Parameters
    ----------
    x, y
        Varied fields on the horizontal and vertical axis.
    panels
        Varied field with one panel per value (e.g. ``controller``), or empty.
    metrics
        Metric columns, one figure each.
    """

    x: str
    y: str
    panels: str = ""
    metrics: tuple[str, ...] = HEATMAP_METRICS

    def to_dict(self) -> dict[str, Any]:
        """TOML form."""
        d: dict[str, Any] = {"x": self.x, "y": self.y, "metrics": list(self.metrics)}
        if self.panels:
            d["panels"] = self.panels
        return d


@dataclass(frozen=True, kw_only=True)
class ParetoSpec:
    """A trade-off plot of one metric against another, over every cell.

    Parameters
    ----------
    x, y
        Metric columns (e.g. ``voltage_mape_pct`` and ``operating_cost_saving_pct``).
    label
        Varied field whose value annotates each point (e.g. ``nmpc.Q``), or empty.
    series
        Varied field with one line per value (e.g. ``nmpc.psi_scale``), or empty.
    """

    x: str
    y: str
    label: str = ""
    series: str = ""

    def to_dict(self) -> dict[str, Any]:
        """TOML form."""
        d = {"x": self.x, "y": self.y, "label": self.label, "series": self.series}
        return {k: v for k, v in d.items() if v}


@dataclass(frozen=True)
class Cell:
    """One closed loop of a sweep.

    Attributes
    ----------
    index
        Position in the sweep (the reference comes last).
    key
        Stable identity: a hash of ``role`` and ``assignments``; names its files.
    role
        A sweep point or the reference.
    assignments
        (field path, value) pairs set on the base scenario.
    values
        The value of every varied field in this cell, for ``results.csv``.
    """

    index: int
    key: str
    role: CellRole
    assignments: tuple[tuple[str, Any], ...]
    values: tuple[tuple[str, Any], ...]


def cell_key(role: CellRole, assignments: Sequence[tuple[str, Any]]) -> str:
    """Stable identity of a cell: the first 16 hex digits of a SHA-256 of its assignments."""
    text = _canonical({"role": role.value, "set": [list(a) for a in assignments]})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True, kw_only=True)
class Sweep:
    """A sweep: a base scenario and the fields to vary.

    Parameters
    ----------
    name
        Short name (figure titles, the default output folder).
    description
        One line saying what the sweep studies.
    base
        The base scenario, with the sweep's ``[set]`` table already applied.
    vary
        The varied fields.
    mode
        Cartesian ``grid`` or zipped ``list``.
    reference
        Assignments of the reference cell, or empty for none.
    heatmap, pareto
        Figures to draw, or None.
    """

    name: str
    description: str = ""
    base: Scenario
    vary: tuple[Vary, ...]
    mode: SweepMode = SweepMode.GRID
    reference: tuple[tuple[str, Any], ...] = ()
    heatmap: HeatmapSpec | None = None
    pareto: ParetoSpec | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"sweep: name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.description, str):
            raise ConfigError(f"sweep: description must be a string, got {self.description!r}")
        object.__setattr__(self, "mode", enum_value(SweepMode, self.mode, "sweep: mode"))
        object.__setattr__(self, "vary", tuple(self.vary))
        object.__setattr__(self, "reference", tuple(self.reference))
        if not self.vary:
            raise ConfigError("sweep: vary must list at least one field ([[vary]] tables)")
        base = self.base.to_dict()
        fields_seen: set[str] = set()
        for v in self.vary:
            if v.field in fields_seen:
                raise ConfigError(f"sweep: field {v.field!r} is varied twice")
            fields_seen.add(v.field)
            try:
                get_field(base, v.field)
            except ConfigError as err:
                raise ConfigError(f"vary: {err}") from None
        for path, _ in self.reference:
            try:
                get_field(base, path)
            except ConfigError as err:
                raise ConfigError(f"reference: {err}") from None
        if self.mode is SweepMode.LIST:
            lengths = {v.field: len(v.values) for v in self.vary}
            if len(set(lengths.values())) > 1:
                raise ConfigError(f"sweep: mode 'list' zips the values, so every vary needs "
                                  f"the same number of values; got {lengths}")
        self._check_duplicates()
        self._check_plots()

    def _check_duplicates(self) -> None:
        """Reject a value given twice (grid) or a row given twice (list).

        Two equal cells would share one key.
        """
        if self.mode is SweepMode.GRID:
            for v in self.vary:
                seen: set[str] = set()
                for x in v.values:
                    if _canonical(x) in seen:
                        raise ConfigError(f"vary {v.field!r}: values has the duplicate {x!r}")
                    seen.add(_canonical(x))
            return
        rows: set[str] = set()
        for i, row in enumerate(zip(*(v.values for v in self.vary), strict=True)):
            if _canonical(row) in rows:
                shown = dict(zip(self.fields, row, strict=True))
                raise ConfigError(f"sweep: mode 'list' row {i} {shown} repeats an earlier row")
            rows.add(_canonical(row))

    def _check_plots(self) -> None:
        varied = [v.field for v in self.vary]
        if self.heatmap is not None:
            h = self.heatmap
            axes = [f for f in (h.x, h.y, h.panels) if f]
            for name, f in (("x", h.x), ("y", h.y), ("panels", h.panels)):
                if f and f not in varied:
                    raise ConfigError(f"plots.heatmap.{name} must be one of the varied fields "
                                      f"{varied}, got {f!r}")
            if len(set(axes)) != len(axes):
                raise ConfigError(f"plots.heatmap: x, y and panels must be different fields, "
                                  f"got {axes}")
            if self.mode is not SweepMode.GRID or set(axes) != set(varied):
                raise ConfigError(f"plots.heatmap needs mode 'grid' with every varied field "
                                  f"on x, y or panels; varied: {varied}, used: {axes}")
            for m in h.metrics:
                self._check_metric(m, "plots.heatmap.metrics")
        if self.pareto is not None:
            p = self.pareto
            self._check_metric(p.x, "plots.pareto.x")
            self._check_metric(p.y, "plots.pareto.y")
            for name, f in (("label", p.label), ("series", p.series)):
                if f and f not in varied:
                    raise ConfigError(f"plots.pareto.{name} must be one of the varied fields "
                                      f"{varied}, got {f!r}")

    def _check_metric(self, name: Any, where: str) -> None:
        known = name in METRIC_COLUMNS or (isinstance(name, str) and name.startswith(
            ("sharing_ratio.", "fallbacks.")))
        if not known:
            hint = difflib.get_close_matches(str(name), METRIC_COLUMNS, n=1)
            extra = f"; did you mean {hint[0]!r}?" if hint else f"; one of {METRIC_COLUMNS}"
            raise ConfigError(f"{where}: unknown metric {name!r}{extra}")
        if name == SAVING_COLUMN and not self.reference:
            raise ConfigError(f"{where}: {SAVING_COLUMN!r} needs a [reference] cell to measure "
                              f"the saving against")

    @property
    def fields(self) -> tuple[str, ...]:
        """The varied field paths, in order."""
        return tuple(v.field for v in self.vary)

    def cells(self) -> list[Cell]:
        """Every cell, in sweep order, then the reference.

        In a grid the first field varies slowest.
        """
        if self.mode is SweepMode.GRID:
            combos: Iterable[tuple[Any, ...]] = itertools.product(*(v.values for v in self.vary))
        else:
            combos = zip(*(v.values for v in self.vary), strict=True)
        out = []
        for i, combo in enumerate(combos):
            assign = tuple(zip(self.fields, combo, strict=True))
            out.append(Cell(i, cell_key(CellRole.CELL, assign), CellRole.CELL, assign, assign))
        if self.reference:
            base = self.base.to_dict()
            ref = dict(self.reference)
            values = tuple((f, ref[f] if f in ref else get_field(base, f)) for f in self.fields)
            out.append(Cell(len(out), cell_key(CellRole.REFERENCE, self.reference),
                            CellRole.REFERENCE, self.reference, values))
        return out

    def cell_scenario(self, cell: Cell) -> Scenario:
        """The scenario a cell runs (validated as a scenario file would be)."""
        data = apply_assignments(self.base.to_dict(), cell.assignments)
        try:
            return Scenario.from_dict(data)
        except ConfigError as err:
            shown = ", ".join(f"{f} = {v!r}" for f, v in cell.assignments)
            raise ConfigError(f"sweep cell {cell.index} ({shown}): {err}") from None

    def validate_cells(self) -> list[Cell]:
        """Every cell, each checked to build a valid scenario (the first bad one raises)."""
        cells = self.cells()
        for c in cells:
            self.cell_scenario(c)
        return cells

    def definition(self) -> dict[str, Any]:
        """What determines the cells' results: base, mode, varied values, reference."""
        return {
            "base": self.base.to_dict(),
            "mode": self.mode.value,
            "vary": [{"field": v.field, "values": list(v.values)} for v in self.vary],
            "reference": [list(a) for a in self.reference],
        }

    def fingerprint(self) -> str:
        """SHA-256 of :meth:`definition` (a results folder belongs to one fingerprint)."""
        return hashlib.sha256(_canonical(self.definition()).encode()).hexdigest()

    def to_dict(self) -> dict[str, Any]:
        """The sweep as a TOML table (the base written out inline)."""
        d: dict[str, Any] = {"name": self.name, "description": self.description,
                             "base": self.base.to_dict(), "mode": self.mode.value,
                             "vary": [v.to_dict() for v in self.vary]}
        if self.reference:
            d["reference"] = dict(self.reference)
        plots = {}
        if self.heatmap is not None:
            plots["heatmap"] = self.heatmap.to_dict()
        if self.pareto is not None:
            plots["pareto"] = self.pareto.to_dict()
        if plots:
            d["plots"] = plots
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: Path | None = None,
                  default_name: str = "sweep") -> Sweep:
        """Build from the TOML form; unknown keys and wrong types are rejected, naming them.

        Parameters
        ----------
        data
            The sweep table.
        base_dir
            Folder that a ``base`` path (and a CSV profile inside it) is relative to.
        default_name
            Name used when ``data`` has none (the file's stem).
        """
        require_table(data, "sweep")
        check_keys(data, SWEEP_FIELDS, "sweep")
        if "base" not in data:
            raise ConfigError("sweep: missing required field 'base' (a built-in scenario name, "
                              "a scenario TOML path, or an inline [base] table)")
        base = _resolve_base(data["base"], base_dir)
        base = _apply_set(base, data.get("set", {}))
        raw_vary = data.get("vary")
        if not isinstance(raw_vary, list) or not raw_vary:
            raise ConfigError(f"sweep: vary must be a non-empty list of [[vary]] tables with "
                              f"'field' and 'values', got {raw_vary!r}")
        return cls(
            name=data.get("name", default_name),
            description=data.get("description", ""),
            base=base,
            mode=enum_value(SweepMode, data.get("mode", "grid"), "sweep: mode"),
            vary=tuple(_vary_from(v, i) for i, v in enumerate(raw_vary)),
            reference=_assignments_from(data.get("reference", {}), "reference"),
            **_plots_from(data.get("plots", {})),
        )

    @classmethod
    def from_toml(cls, path: str | Path) -> Sweep:
        """Read a sweep TOML file; syntax errors are reported with the file."""
        p = Path(path)
        data = read_toml(p, "sweep")
        try:
            return cls.from_dict(data, base_dir=p.parent, default_name=p.stem)
        except ConfigError as err:
            raise ConfigError(f"{p}: {err}") from None


def _resolve_base(raw: Any, base_dir: Path | None) -> Scenario:
    """The base scenario from a built-in name, a path (relative to ``base_dir``) or a table."""
    if isinstance(raw, Mapping):
        try:
            return Scenario.from_dict(raw, base_dir=base_dir)
        except ConfigError as err:
            raise ConfigError(f"base: {err}") from None
    if not isinstance(raw, str) or not raw:
        raise ConfigError(f"sweep: base must be a built-in scenario name "
                          f"({', '.join(BUILTIN_SCENARIOS)}), a scenario TOML path or an "
                          f"inline [base] table, got {raw!r}")
    if raw in BUILTIN_SCENARIOS:
        return load_scenario(raw)
    p = Path(raw)
    if base_dir is not None and not p.is_absolute():
        p = base_dir / p
    if not p.is_file():
        raise ConfigError(f"sweep: base {raw!r} is neither a built-in scenario "
                          f"({', '.join(BUILTIN_SCENARIOS)}) nor a file ({p} not found)")
    return Scenario.from_toml(p)


def _assignments_from(raw: Any, where: str) -> tuple[tuple[str, Any], ...]:
    """A ``{field path = value}`` table as (path, value) pairs."""
    require_table(raw, where)
    out = []
    for path, value in raw.items():
        parse_field(path, f"{where}: field")
        out.append((path, value))
    return tuple(out)


def _apply_set(base: Scenario, raw: Any) -> Scenario:
    assign = _assignments_from(raw, "set")
    if not assign:
        return base
    data = apply_assignments(base.to_dict(), assign)
    try:
        return Scenario.from_dict(data)
    except ConfigError as err:
        raise ConfigError(f"set: {err}") from None


def _vary_from(raw: Any, i: int) -> Vary:
    where = f"vary[{i}]"
    require_table(raw, where)
    check_keys(raw, VARY_FIELDS, where)
    for req in ("field", "values"):
        if req not in raw:
            raise ConfigError(f"{where}: missing required key {req!r}")
    values = raw["values"]
    if not isinstance(values, list):
        raise ConfigError(f"{where}.values must be a list, got {values!r}")
    try:
        return Vary(field=raw["field"], values=tuple(values), label=raw.get("label", ""),
                    factor=raw.get("factor", 1.0))
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None


def _str_field(raw: Mapping[str, Any], key: str, where: str, required: bool) -> str:
    if key not in raw:
        if required:
            raise ConfigError(f"{where}: missing required key {key!r}")
        return ""
    v = raw[key]
    if not isinstance(v, str) or not v:
        raise ConfigError(f"{where}.{key} must be a non-empty string, got {v!r}")
    return v


def _plots_from(raw: Any) -> dict[str, Any]:
    require_table(raw, "plots")
    check_keys(raw, ("heatmap", "pareto"), "plots")
    out: dict[str, Any] = {}
    if "heatmap" in raw:
        h = raw["heatmap"]
        require_table(h, "plots.heatmap")
        check_keys(h, HEATMAP_FIELDS, "plots.heatmap")
        metrics = h.get("metrics", list(HEATMAP_METRICS))
        if not isinstance(metrics, list) or not metrics:
            raise ConfigError(f"plots.heatmap.metrics must be a non-empty list of metric "
                              f"names, got {metrics!r}")
        out["heatmap"] = HeatmapSpec(
            x=_str_field(h, "x", "plots.heatmap", True),
            y=_str_field(h, "y", "plots.heatmap", True),
            panels=_str_field(h, "panels", "plots.heatmap", False), metrics=tuple(metrics))
    if "pareto" in raw:
        p = raw["pareto"]
        require_table(p, "plots.pareto")
        check_keys(p, PARETO_FIELDS, "plots.pareto")
        out["pareto"] = ParetoSpec(
            x=_str_field(p, "x", "plots.pareto", True), y=_str_field(p, "y", "plots.pareto", True),
            label=_str_field(p, "label", "plots.pareto", False),
            series=_str_field(p, "series", "plots.pareto", False))
    return out


def builtin_sweeps() -> list[str]:
    """Names of the built-in sweeps."""
    return sorted(p.stem for p in SWEEP_DIR.glob("*.toml"))


def load_sweep(name_or_path: str | Path) -> Sweep:
    """A built-in sweep by name (see :func:`builtin_sweeps`), or a sweep TOML file by path."""
    name = str(name_or_path)
    if name in builtin_sweeps():
        return Sweep.from_toml(SWEEP_DIR / f"{name}.toml")
    p = Path(name)
    if p.suffix == ".toml" or p.exists():
        return Sweep.from_toml(p)
    raise ConfigError(f"sweep {name!r} is neither a built-in ({', '.join(builtin_sweeps())}) "
                      f"nor a TOML file")


# ---- one cell ------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class CellOutcome:
    """What :func:`run_cell` returns (picklable, so it travels back from any worker).

    Attributes
    ----------
    status
        OK, or ERROR if the run raised or did not complete.
    error
        The error text (``Type: message``), or the simulator's message for an incomplete run.
    metrics
        Every metric of docs/model.md §10 (None if the run raised).
    complete, message
        The simulation's own completion flag and message.
    traceback
        The traceback of an unexpected exception (not a ShipgridError), for bug reports.
    elapsed_s
        Wall time of the cell on its worker (s).
    worker
        ``host:pid`` of the process that ran it.
    files
        The run folder's files (name → text) when asked for, else None.
    solver_log
        What the solver libraries printed while the cell ran (see
        :func:`shipgrid.console.capture_native_output`); appended to the sweep's
        ``solver.log``, not kept in the cell's record.
    """

    status: CellStatus
    error: str | None = None
    metrics: dict[str, Any] | None = None
    complete: bool = False
    message: str = ""
    traceback: str | None = None
    elapsed_s: float = 0.0
    worker: str = ""
    files: dict[str, str] | None = None
    solver_log: str = ""
    run_status: str = ""
    status_reasons: tuple[str, ...] = ()


class CellInterrupted(RuntimeError):
    """A cell's simulation was interrupted (a signal reached its worker); not a result."""


def _run_files(run: Any) -> dict[str, str]:
    """The files of a run folder, written to a temporary folder and read back as text."""
    with tempfile.TemporaryDirectory(prefix="shipgrid-cell-") as tmp:
        run.write(tmp)
        return {p.name: p.read_text(encoding="utf-8") for p in sorted(Path(tmp).iterdir())
                if p.is_file()}


def run_cell(base: Mapping[str, Any], assignments: Sequence[tuple[str, Any]],
             keep_run: bool = False) -> CellOutcome:
    """Run one cell: ``base`` with ``assignments`` set, through :func:`run_scenario`.

    A pure function of its arguments (the metrics are deterministic; only solver wall times
    vary), so it gives the same result on a local process or on a Dask worker. Errors of the
    cell (a bad value, a voltage collapse, a solver failure) are returned, not raised.

    Parameters
    ----------
    base
        The base scenario in TOML form.
    assignments
        (field path, value) pairs to set on it.
    keep_run
        Also return the run folder's files (``summary.json``, ``timeseries.csv``...).
    """
    with capture_native_output() as native:  # never on the worker's console
        outcome = _run_cell(base, assignments, keep_run)
    if not native.text:
        return outcome
    text = clipped(native.text)
    files = None if outcome.files is None else {**outcome.files, LOG_NAME: text}
    return replace(outcome, solver_log=text, files=files)


def _run_cell(base: Mapping[str, Any], assignments: Sequence[tuple[str, Any]],
              keep_run: bool) -> CellOutcome:
    from .run import run_scenario

    tic = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    try:
        scenario = Scenario.from_dict(apply_assignments(base, assignments))
        run = run_scenario(scenario)
        files = _run_files(run) if keep_run else None
    except Exception as err:  # noqa: BLE001  (every failure of a cell is its result)
        tb = None if isinstance(err, ShipgridError) else traceback.format_exc()
        return CellOutcome(status=CellStatus.ERROR, error=f"{type(err).__name__}: {err}",
                           traceback=tb, elapsed_s=time.perf_counter() - tic, worker=worker)
    res = run.result
    if not res.complete and res.message.startswith("interrupted"):
        raise CellInterrupted(res.message)
    return CellOutcome(
        status=CellStatus.OK if res.complete else CellStatus.ERROR,
        error=None if res.complete else res.message, metrics=run.metrics,
        complete=res.complete, message=res.message, elapsed_s=time.perf_counter() - tic,
        worker=worker, files=files, run_status=run.status.value,
        status_reasons=tuple(run.status_reasons))


# ---- execution backends --------------------------------------------------------------------
class _Backend(Protocol):
    """Where cells run: submit, collect as they finish, stop."""

    description: str

    def submit(self, base: dict[str, Any], cell: Cell, keep_run: bool) -> Any: ...

    def as_completed(self, futures: list[Any]) -> Iterator[Any]: ...

    def stop(self, futures: list[Any]) -> None: ...

    def close(self) -> None: ...


PARENT_POLL_S = 2.0
"""How often a local pool worker checks that the sweep that started it is still alive."""


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent:  # the sweep was killed (SIGKILL): do not linger
            os._exit(1)


def _init_worker() -> None:
    """Pool-worker initializer.

    Ctrl-C is for the parent, which stops the sweep cleanly; a worker whose parent died exits
    by itself.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True,
                     name="shipgrid-parent-watch").start()


class _LocalPool:
    """A pool of local worker processes (spawned, each reused for many cells)."""

    def __init__(self, workers: int) -> None:
        import multiprocessing

        self.description = f"{workers} local worker{'s' if workers != 1 else ''}"
        self._mp = multiprocessing
        self._others = set(multiprocessing.active_children())
        self._workers: set[Any] = set()
        self._pool = ProcessPoolExecutor(max_workers=workers,
                                         mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_init_worker)

    def submit(self, base: dict[str, Any], cell: Cell, keep_run: bool) -> Future[CellOutcome]:
        fut = self._pool.submit(run_cell, base, cell.assignments, keep_run)
        self._workers |= set(self._mp.active_children()) - self._others
        return fut

    def as_completed(self, futures: list[Any]) -> Iterator[Any]:
        return _futures_completed(futures)

    def stop(self, futures: list[Any]) -> None:
        """Drop the pending cells and let the running ones finish (their results are kept).

        A second Ctrl-C abandons them.
        """
        # Cancel here, synchronously: a future that the pool's manager thread cancels later
        # is never marked notified, and concurrent.futures.wait() would wait for it forever.
        for f in futures:
            f.cancel()
        self._pool.shutdown(wait=False, cancel_futures=True)
        running = [f for f in futures if not f.done()]
        try:
            while running:
                _, pending = _futures_wait(running, timeout=1.0)
                running = list(pending)
                if running and not any(p.is_alive() for p in self._workers):
                    break  # no worker left to finish them: they are lost, not waited for
        except KeyboardInterrupt:
            for proc in self._workers:
                proc.terminate()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class _DaskCluster:
    """An existing Dask ``distributed`` cluster, reached through its scheduler."""

    def __init__(self, address: str) -> None:
        try:
            import distributed
        except ImportError:
            raise ShipgridError("--scheduler needs Dask: pip install 'shipgrid[dask]' "
                                "(dask[distributed])") from None
        self._distributed = distributed
        try:
            self._client = distributed.Client(address, timeout=DASK_CONNECT_TIMEOUT_S,
                                              set_as_default=False)
        except (OSError, TimeoutError, ValueError) as err:
            raise ConfigError(f"--scheduler {address!r}: cannot connect to a Dask scheduler "
                              f"there ({err}); expected the address of a running scheduler, "
                              f"e.g. tcp://HOST:8786") from None
        try:
            self._check_workers(address)
        except BaseException:
            self._client.close()
            raise
        n = len(self._client.scheduler_info().get("workers", {}))
        self.description = f"Dask cluster {address} ({n} worker{'s' if n != 1 else ''})"

    def _check_workers(self, address: str) -> None:
        try:
            self._client.wait_for_workers(1, timeout=DASK_CONNECT_TIMEOUT_S)
        except TimeoutError:
            raise ShipgridError(f"the Dask scheduler {address} has no workers") from None
        mine = importlib.metadata.version("shipgrid")
        theirs = self._client.run(importlib.metadata.version, "shipgrid", on_error="return")
        bad = {w: (v if isinstance(v, str) else "not installed") for w, v in theirs.items()
               if v != mine}
        if bad:
            raise ShipgridError(f"every Dask worker must run shipgrid {mine} (the same code "
                                f"gives the same results); these do not: {bad}")

    def submit(self, base: dict[str, Any], cell: Cell, keep_run: bool) -> Any:
        return self._client.submit(run_cell, base, cell.assignments, keep_run, pure=False,
                                   key=f"shipgrid-cell-{cell.key}-{os.urandom(4).hex()}")

    def as_completed(self, futures: list[Any]) -> Iterator[Any]:
        return iter(self._distributed.as_completed(futures, loop=self._client.loop))

    def stop(self, futures: list[Any]) -> None:
        self._client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        self._client.close()


# ---- the results folder --------------------------------------------------------------------
@dataclass(frozen=True)
class SweepFolder:
    """The files of a sweep's output folder."""

    root: Path

    @property
    def definition(self) -> Path:
        """``sweep.json``."""
        return self.root / "sweep.json"

    @property
    def cells(self) -> Path:
        """``cells/``: one JSON file per finished cell."""
        return self.root / "cells"

    @property
    def runs(self) -> Path:
        """``runs/``: the cells' run folders (with ``keep_runs``)."""
        return self.root / "runs"

    @property
    def results(self) -> Path:
        """``results.csv``."""
        return self.root / "results.csv"

    @property
    def figures(self) -> Path:
        """``figures/``."""
        return self.root / "figures"

    def cell_file(self, key: str) -> Path:
        """``cells/<key>.json``."""
        return self.cells / f"{key}.json"

    def run_dir(self, key: str) -> Path:
        """``runs/<key>/``."""
        return self.runs / key

    def read_cell(self, key: str) -> dict[str, Any] | None:
        """The record of a finished cell, or None (missing or unreadable: to be computed)."""
        try:
            rec = json.loads(self.cell_file(key).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(rec, dict) or rec.get("key") != key:
            return None
        if rec.get("status") not in {s.value for s in CellStatus}:
            return None
        return rec

    def claim(self, sweep: Sweep) -> None:
        """Make the folder this sweep's, or check that it already is (resume).

        Raises
        ------
        ConfigError
            If the folder holds results of a different sweep definition.
        """
        fp = sweep.fingerprint()
        if self.definition.exists():
            try:
                old = json.loads(self.definition.read_text(encoding="utf-8"))
            except ValueError as err:
                raise ConfigError(f"{self.definition}: unreadable ({err}); use another --out "
                                  f"folder") from None
            if old.get("fingerprint") != fp:
                raise ConfigError(f"{self.root} holds results of a different sweep "
                                  f"({_difference(old.get('definition', {}), sweep)}); "
                                  f"use another --out folder, or remove this one")
        elif self.cells.exists() and any(self.cells.iterdir()):
            raise ConfigError(f"{self.root} has cell files but no sweep.json, so it cannot be "
                              f"checked against this sweep; use another --out folder")
        write_json(self.definition, {
            "name": sweep.name, "description": sweep.description, "fingerprint": fp,
            "cells": len(sweep.cells()), "shipgrid_version": __version__,
            "definition": sweep.definition(), "sweep": sweep.to_dict(),
        })


def _difference(old: Mapping[str, Any], sweep: Sweep) -> str:
    """What differs between a stored definition and ``sweep``'s, in words."""
    new = sweep.definition()
    diffs = [k for k in ("base", "mode", "vary", "reference")
             if _canonical(old.get(k)) != _canonical(new[k])]
    names = {"base": "the base scenario", "mode": "the mode", "vary": "the varied fields or "
             "values", "reference": "the reference cell"}
    return "differs in " + ", ".join(names[d] for d in diffs) if diffs else "another definition"


def _record(cell: Cell, outcome: CellOutcome) -> dict[str, Any]:
    """The JSON record of a finished cell."""
    return {
        "key": cell.key, "index": cell.index, "role": cell.role.value,
        "values": {f: v for f, v in cell.values}, "assignments": [list(a) for a in
                                                                  cell.assignments],
        "status": outcome.status.value, "error": outcome.error,
        "complete": outcome.complete, "message": outcome.message,
        "run_status": outcome.run_status, "status_reasons": list(outcome.status_reasons),
        "metrics": outcome.metrics, "traceback": outcome.traceback,
        "elapsed_s": outcome.elapsed_s, "worker": outcome.worker,
        "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "shipgrid_version": __version__,
    }


def flatten_metrics(metrics: Mapping[str, Any] | None, prefix: str = "") -> dict[str, Any]:
    """Scalar metrics with nested tables flattened (``solve_time_ms.median``).

    Lists (the per-event and per-window tables) are left out — they stay in the cell's JSON.
    """
    out: dict[str, Any] = {}
    for k, v in (metrics or {}).items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_metrics(v, f"{name}."))
        elif not isinstance(v, list | tuple):
            out[name] = v
    return out


def results_rows(sweep: Sweep, records: Mapping[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per recorded cell, in sweep order.

    The varied fields, then every metric, then the saving against the reference (if any),
    status, error, role and key.
    """
    cells = [c for c in sweep.cells() if c.key in records]
    ref = next((records[c.key] for c in cells if c.role is CellRole.REFERENCE), None)
    ref_cost = None
    if ref is not None and ref["status"] == CellStatus.OK.value:
        ref_cost = (ref.get("metrics") or {}).get("operating_cost")
    rows = []
    for c in cells:
        rec = records[c.key]
        row: dict[str, Any] = {f: v for f, v in c.values}
        metrics = flatten_metrics(rec.get("metrics"))
        row.update(metrics)
        if sweep.reference:
            cost = metrics.get("operating_cost")
            row[SAVING_COLUMN] = (saving_pct(cost, ref_cost) if cost is not None
                                  and ref_cost is not None else None)
        row.update({"status": rec["status"], "run_status": rec.get("run_status", ""),
                    "status_reasons": "; ".join(rec.get("status_reasons") or []),
                    "error": rec.get("error"),
                    "complete": rec.get("complete"), "message": rec.get("message"),
                    "role": c.role.value, "key": c.key})
        rows.append(row)
    return rows


def _columns(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    tail = ["status", "run_status", "status_reasons", "error", "complete", "message", "role",
            "key"]
    head = list(sweep.fields)
    metrics: list[str] = []
    for r in rows:
        metrics += [k for k in r if k not in head and k not in tail and k not in metrics]
    if SAVING_COLUMN in metrics:  # after the metric it is derived from, at the end
        metrics.remove(SAVING_COLUMN)
        metrics.append(SAVING_COLUMN)
    return head + metrics + tail


def _csv_value(v: Any) -> Any:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, list | dict):
        return _canonical(v)
    return v


def write_results(path: Path, sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> None:
    """``results.csv`` from :func:`results_rows`, atomically (floats written exactly)."""
    cols = _columns(sweep, rows)

    def write(fh: IO[str]) -> None:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow([_csv_value(r.get(c)) for c in cols])

    atomic_write(path, write)


# ---- running a sweep -----------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class SweepReport:
    """What a call of :func:`run_sweep` did.

    Attributes
    ----------
    out
        The results folder.
    total
        Cells in the sweep (the reference included).
    skipped
        Cells already on disk, not computed again.
    computed
        Cells computed by this call.
    failed
        Keys of the cells recorded with status error (this call's and earlier ones).
    lost
        (key, reason) of cells whose worker was lost: not recorded, computed on the next run.
    elapsed_s
        Wall time of the call (s).
    executor
        Where the cells ran.
    """

    out: Path
    total: int
    skipped: int
    computed: int
    failed: tuple[str, ...] = ()
    lost: tuple[tuple[str, str], ...] = ()
    elapsed_s: float = 0.0
    executor: str = ""

    @property
    def done(self) -> int:
        """Cells recorded on disk."""
        return self.skipped + self.computed

    @property
    def all_ok(self) -> bool:
        """Every cell recorded, none with an error."""
        return self.done == self.total and not self.failed and not self.lost

    def summary(self) -> str:
        """A few lines for the terminal."""
        how = (f"{self.computed} computed on {self.executor} in {self.elapsed_s:.1f} s, "
               f"{self.skipped} already done" if self.computed or self.lost
               else "all already done, nothing computed")
        lines = [f"{self.done}/{self.total} cells in {self.out}/ ({how}); results.csv, "
                 f"figures/"]
        if self.failed:
            lines.append(f"{len(self.failed)} cell(s) failed (status error in results.csv, "
                         f"details in cells/<key>.json): {', '.join(self.failed[:8])}"
                         + (" ..." if len(self.failed) > 8 else "")
                         + "; rerun with --retry-failed to compute them again")
        if self.lost:
            lines.append(f"{len(self.lost)} cell(s) not computed (worker lost: "
                         f"{self.lost[0][1]}); run the same command again to compute them")
        return "\n".join(lines)


class SweepInterrupted(KeyboardInterrupt):
    """The sweep was interrupted (Ctrl-C, SIGTERM); every finished cell is on disk."""

    def __init__(self, report: SweepReport) -> None:
        super().__init__(f"sweep interrupted: {report.done} of {report.total} cells done and "
                         f"saved in {report.out}/; run the same command again to resume")
        self.report = report


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM stops the sweep like Ctrl-C (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _to_compute(folder: SweepFolder, cells: Sequence[Cell], keep_runs: bool,
                retry_failed: bool) -> tuple[dict[str, dict[str, Any]], list[Cell]]:
    """(records already on disk to keep, cells to compute)."""
    records: dict[str, dict[str, Any]] = {}
    todo = []
    for c in cells:
        rec = folder.read_cell(c.key)
        missing_run = keep_runs and not (folder.run_dir(c.key) / "summary.json").exists()
        if rec is None or (retry_failed and rec["status"] == CellStatus.ERROR.value) or (
                missing_run and rec["status"] == CellStatus.OK.value):
            todo.append(c)
        else:
            records[c.key] = rec
    return records, todo


def _save(folder: SweepFolder, cell: Cell, outcome: CellOutcome) -> dict[str, Any]:
    """Write a finished cell (run folder first, then its JSON).

    Return its record as read back from disk.
    """
    if outcome.files:
        run_dir = folder.run_dir(cell.key)
        names = sorted(outcome.files, key=lambda n: n == "summary.json")
        for name in names:
            text = outcome.files[name]
            atomic_write(run_dir / name, methodcaller("write", text))
    if outcome.solver_log:
        append_log(folder.root / LOG_NAME, outcome.solver_log,
                   f"cell {cell.key} on {outcome.worker}")
    path = folder.cell_file(cell.key)
    write_json(path, _record(cell, outcome))
    return json.loads(path.read_text(encoding="utf-8"))


def _order(cells: Sequence[Cell]) -> list[Cell]:
    """Submission order: by key, i.e. a fixed shuffle.

    So that slow and fast cells mix and the progress bar's ETA is fair from the start.
    """
    return sorted(cells, key=lambda c: c.key)


def run_sweep(sweep: Sweep, out: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, keep_runs: bool = False,
              retry_failed: bool = False, figures: bool = True, fmt: str = "png",
              progress: bool = False, log: Callable[[str], None] | None = None,
              on_cell: Callable[[dict[str, Any]], None] | None = None) -> SweepReport:
    """Run every missing cell of ``sweep`` into ``out`` and write its results.

    Parameters
    ----------
    sweep
        What to run.
    out
        Results folder; a folder of the same sweep is resumed, one of another is refused.
    workers
        Local worker processes (default ``os.cpu_count()``); not with ``scheduler``.
    scheduler
        Address of an existing Dask scheduler (``tcp://HOST:PORT``) to run the cells on.
    keep_runs
        Also write every cell's run folder into ``out/runs/<key>/``.
    retry_failed
        Compute again the cells recorded with status error (by default they are kept).
    figures
        Draw the sweep's figures into ``out/figures/``.
    fmt
        Figure format (png, svg, pdf).
    progress
        Show a progress bar with an ETA on stderr.
    log
        Called with one-line messages (what is run where).
    on_cell
        Called with each cell's record as soon as it is on disk.

    Returns
    -------
    SweepReport
        Counts of skipped, computed, failed and lost cells.

    Raises
    ------
    ConfigError
        Bad arguments, a cell that is not a valid scenario, or a folder of another sweep.
    SweepInterrupted
        On Ctrl-C or SIGTERM, after the finished cells are saved.
    """
    tic = time.perf_counter()
    if scheduler is not None and workers is not None:
        raise ConfigError("--workers sets the size of the local pool; with --scheduler the "
                          "cluster's own workers run the cells")
    if scheduler is not None and (not isinstance(scheduler, str) or "://" not in scheduler):
        raise ConfigError(f"--scheduler must be a Dask scheduler address such as "
                          f"tcp://HOST:8786, got {scheduler!r}")
    n_workers = int(number(workers if workers is not None else (os.cpu_count() or 1),
                           "--workers", minimum=1, integer=True))
    if fmt not in ("png", "svg", "pdf"):
        raise ConfigError(f"figure format must be png, svg or pdf, got {fmt!r}")
    say = log or (lambda _m: None)
    cells = sweep.validate_cells()
    folder = SweepFolder(Path(out))
    folder.claim(sweep)
    records, todo = _to_compute(folder, cells, keep_runs, retry_failed)
    failed: set[str] = set()
    lost: list[tuple[str, str]] = []
    computed = 0
    executor = ""

    def report() -> SweepReport:
        fails = {k for k, r in records.items() if r["status"] == CellStatus.ERROR.value}
        return SweepReport(out=folder.root, total=len(cells), skipped=len(cells) - len(todo),
                           computed=computed, failed=tuple(sorted(fails | failed)),
                           lost=tuple(lost), elapsed_s=time.perf_counter() - tic,
                           executor=executor)

    write_results(folder.results, sweep, results_rows(sweep, records))
    if todo:
        backend: _Backend = (_DaskCluster(scheduler) if scheduler is not None
                             else _LocalPool(min(n_workers, len(todo))))
        executor = backend.description
        say(f"{sweep.name}: {len(cells)} cells, {len(cells) - len(todo)} already done, "
            f"computing {len(todo)} on {executor}")
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=sweep.name, unit="cell", file=console(),
                   disable=not progress or not console_is_terminal(), dynamic_ncols=True)
        base = sweep.base.to_dict()
        futures: list[Any] = []
        cell_of: dict[int, Cell] = {}
        seen: set[int] = set()
        last_table = time.perf_counter()

        def finish(fut: Any) -> None:
            nonlocal computed, last_table
            seen.add(id(fut))
            cell = cell_of[id(fut)]
            try:
                outcome = fut.result()
            except Exception as err:  # noqa: BLE001  (a lost worker, not the cell's error)
                lost.append((cell.key, f"{type(err).__name__}: {err}"))
                return
            rec = _save(folder, cell, outcome)
            records[cell.key] = rec
            computed += 1
            if rec["status"] == CellStatus.ERROR.value:
                failed.add(cell.key)
            if time.perf_counter() - last_table >= RESULTS_EVERY_S:
                write_results(folder.results, sweep, results_rows(sweep, records))
                last_table = time.perf_counter()
            bar.update(1)
            bar.set_postfix(failed=len(failed), refresh=False)
            if on_cell is not None:
                on_cell(rec)

        try:
            with _sigterm_as_interrupt():
                try:
                    for c in _order(todo):
                        fut = backend.submit(base, c, keep_runs)
                        futures.append(fut)
                        cell_of[id(fut)] = c
                    for fut in backend.as_completed(futures):
                        finish(fut)
                except KeyboardInterrupt:
                    bar.close()
                    say(f"{sweep.name}: interrupted; letting the running cells finish and "
                        f"saving them (Ctrl-C again to abandon them) ...")
                    backend.stop(futures)
                    for fut in futures:
                        if id(fut) not in seen and fut.done() and not fut.cancelled():
                            finish(fut)
                    write_results(folder.results, sweep, results_rows(sweep, records))
                    raise SweepInterrupted(report()) from None
        finally:
            bar.close()
            backend.close()
    rows = results_rows(sweep, records)
    write_results(folder.results, sweep, rows)
    if figures:
        from .sweep_plots import sweep_figures

        figs = sweep_figures(sweep, rows)
        if figs:
            folder.figures.mkdir(parents=True, exist_ok=True)
        for stem, fig in figs.items():
            fig.savefig(folder.figures / f"{stem}.{fmt}", dpi=130)
    return report()


__all__ = [
    "Cell", "CellOutcome", "CellRole", "CellStatus", "HeatmapSpec", "ParetoSpec", "Sweep",
    "SweepFolder", "SweepInterrupted", "SweepMode", "SweepReport", "Vary", "apply_assignments",
    "builtin_sweeps", "flatten_metrics", "get_field", "load_sweep", "parse_field",
    "results_rows", "run_cell", "run_sweep", "set_field", "write_results",
]
