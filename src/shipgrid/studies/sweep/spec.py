"""A sweep's description (:class:`Sweep`, read from TOML) and the cells it consists of.

A base scenario, the fields to vary and how they combine (a cartesian ``grid`` or a zipped
``list``), an optional reference cell and the figures to draw.
"""

from __future__ import annotations

import hashlib
import itertools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import tomli_w

from ...compliance import ToleranceEnvelope, load_envelope
from ...config_check import check_keys, enum_value, number, read_toml, require_table
from ...errors import ConfigError
from ...metrics import SAVING_COLUMN, UnknownMetricError, metric
from ...scenario import BUILTIN_SCENARIOS, Scenario, load_scenario
from .paths import apply_assignments, canonical, get_field, parse_field, with_assignments

SWEEP_DIR = Path(__file__).parents[2] / "data" / "sweeps"
"""Where the built-in sweeps (``<name>.toml``) live."""


SWEEP_FIELDS = ("name", "description", "base", "set", "mode", "vary", "reference", "envelope",
                "plots")


VARY_FIELDS = ("field", "values", "label", "factor")


HEATMAP_FIELDS = ("x", "y", "panels", "metrics")


PARETO_FIELDS = ("x", "y", "label", "series")


SWEEP_SOURCES = ("run", "uncertainty", "estimation", "sweep")
"""The registry's metrics a sweep figure may name: every scalar a run records (its
``results.csv`` column) and the sweep's own :data:`SAVING_COLUMN`."""


HEATMAP_METRICS = ("voltage_mape_continuous_pct", "voltage_mape_pct", "Vo_min",
                   "recovery_time_mean_s", "operating_cost")
"""Heatmaps drawn when ``[plots.heatmap]`` names no ``metrics``: the continuous MAPE first
(the sampled one rewards a longer t_s, which sees less of the ringing between samples)."""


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
        Metric columns, one figure each: keys of the registry
        (:func:`shipgrid.metrics.metric`), nested ones dotted (``solve_time_ms.median``).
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
    text = canonical({"role": role.value, "set": [list(a) for a in assignments]})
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
    envelope
        A tolerance envelope every cell is judged by (docs/compliance.md): its verdict in
        the ``compliance`` column of ``results.csv``; None for none. In the TOML form a
        built-in name, a path relative to the sweep file, or an ``[envelope]`` table.
    """

    name: str
    description: str = ""
    base: Scenario
    vary: tuple[Vary, ...]
    mode: SweepMode = SweepMode.GRID
    reference: tuple[tuple[str, Any], ...] = ()
    heatmap: HeatmapSpec | None = None
    pareto: ParetoSpec | None = None
    envelope: ToleranceEnvelope | None = None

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
                    if canonical(x) in seen:
                        raise ConfigError(f"vary {v.field!r}: values has the duplicate {x!r}")
                    seen.add(canonical(x))
            return
        rows: set[str] = set()
        for i, row in enumerate(zip(*(v.values for v in self.vary), strict=True)):
            if canonical(row) in rows:
                shown = dict(zip(self.fields, row, strict=True))
                raise ConfigError(f"sweep: mode 'list' row {i} {shown} repeats an earlier row")
            rows.add(canonical(row))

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
        try:
            metric(name, SWEEP_SOURCES)
        except UnknownMetricError as err:
            raise ConfigError(f"{where}: {err}") from None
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
            "envelope": None if self.envelope is None else self.envelope.to_dict(),
        }

    def fingerprint(self) -> str:
        """SHA-256 of :meth:`definition` (a results folder belongs to one fingerprint)."""
        return hashlib.sha256(canonical(self.definition()).encode()).hexdigest()

    def to_dict(self) -> dict[str, Any]:
        """The sweep as a TOML table (the base written out inline)."""
        d: dict[str, Any] = {"name": self.name, "description": self.description,
                             "base": self.base.to_dict(), "mode": self.mode.value,
                             "vary": [v.to_dict() for v in self.vary]}
        if self.reference:
            d["reference"] = dict(self.reference)
        if self.envelope is not None:
            d["envelope"] = self.envelope.to_dict()
        plots = {}
        if self.heatmap is not None:
            plots["heatmap"] = self.heatmap.to_dict()
        if self.pareto is not None:
            plots["pareto"] = self.pareto.to_dict()
        if plots:
            d["plots"] = plots
        return d

    def to_toml(self) -> str:
        """The sweep as a TOML file that ``shipgrid sweep`` runs (``shipgrid sweep show``)."""
        head = (f"# shipgrid sweep {self.name!r}: {self.description}\n"
                f"# Run it with: shipgrid sweep THIS_FILE.toml --out DIR\n")
        return head + tomli_w.dumps(self.to_dict())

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
            envelope=_envelope_from(data.get("envelope"), base_dir),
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


def _envelope_from(raw: Any, base_dir: Path | None) -> ToleranceEnvelope | None:
    """The sweep's ``envelope``: a built-in name or a path, or an inline table; None."""
    if raw is None:
        return None
    if isinstance(raw, str):
        return load_envelope(raw, base_dir)
    return ToleranceEnvelope.from_dict(raw, "sweep: envelope")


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
    return with_assignments(base, _assignments_from(raw, "set"), "set")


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
