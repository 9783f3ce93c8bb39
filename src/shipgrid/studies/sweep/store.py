"""A sweep's folder, and what of it is already computed (for resuming).

``sweep.json``, one file per finished cell (written atomically at once) and ``results.csv``.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

from ...errors import ConfigError, ShipgridError
from ...metrics import flatten_metrics, saving_pct
from ...output import atomic_write, write_json
from ...scenario import Scenario
from ...version import __version__
from .cells import CellOutcome
from .paths import apply_assignments, canonical, get_field
from .spec import SAVING_COLUMN, Cell, CellRole, CellStatus, Sweep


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
    diffs = [k for k in ("base", "mode", "vary", "reference", "envelope")
             if canonical(old.get(k)) != canonical(new[k])]
    names = {"base": "the base scenario", "mode": "the mode", "vary": "the varied fields or "
             "values", "reference": "the reference cell", "envelope": "the envelope"}
    return "differs in " + ", ".join(names[d] for d in diffs) if diffs else "another definition"


def cell_record(cell: Cell, outcome: CellOutcome) -> dict[str, Any]:
    """The JSON record of a finished cell."""
    return {
        "key": cell.key, "index": cell.index, "role": cell.role.value,
        "values": {f: v for f, v in cell.values}, "assignments": [list(a) for a in
                                                                  cell.assignments],
        "status": outcome.status.value, "error": outcome.error,
        "complete": outcome.complete, "message": outcome.message,
        "run_status": outcome.run_status, "status_reasons": list(outcome.status_reasons),
        "compliance": outcome.compliance,
        "metrics": outcome.metrics, "traceback": outcome.traceback,
        "elapsed_s": outcome.elapsed_s, "worker": outcome.worker,
        "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "shipgrid_version": __version__,
    }


def results_rows(sweep: Sweep, records: Mapping[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per recorded cell, in sweep order.

    The varied fields, then every metric, then the saving against the reference (if any),
    status, error, role and key. A varied value is written as the scenario holds it, in SI
    (``"2 MW"`` as 2000000.0), so that the column is numbers (:func:`_si_values`).
    """
    cells = [c for c in sweep.cells() if c.key in records]
    ref = next((records[c.key] for c in cells if c.role is CellRole.REFERENCE), None)
    ref_cost = None
    if ref is not None and ref["status"] == CellStatus.OK.value and ref.get("complete"):
        ref_cost = (ref.get("metrics") or {}).get("operating_cost")
    rows = []
    for c in cells:
        rec = records[c.key]
        row: dict[str, Any] = _si_values(sweep, c.assignments, dict(c.values))
        metrics = flatten_metrics(rec.get("metrics"))
        row.update(metrics)
        if sweep.reference:
            cost = metrics.get("operating_cost")
            # a cell that stopped early has the cost of the part it ran: no saving
            row[SAVING_COLUMN] = (saving_pct(cost, ref_cost) if cost is not None
                                  and ref_cost is not None and rec.get("complete") else None)
        if sweep.envelope is not None:
            row["compliance"] = rec.get("compliance")
        row.update({"status": rec["status"], "run_status": rec.get("run_status", ""),
                    "status_reasons": "; ".join(rec.get("status_reasons") or []),
                    "error": rec.get("error"),
                    "complete": rec.get("complete"), "message": rec.get("message"),
                    "role": c.role.value, "key": c.key})
        rows.append(row)
    return rows


def _si_values(sweep: Sweep, assignments: Sequence[tuple[str, Any]],
               values: dict[str, Any]) -> dict[str, Any]:
    """The varied ``values`` as the cell's scenario holds them (SI numbers), where it loads."""
    try:
        data = Scenario.from_dict(apply_assignments(sweep.base.to_dict(), assignments)).to_dict()
        return {f: get_field(data, f) for f in values}
    except ShipgridError:  # a cell whose scenario is refused keeps what was asked
        return values


def _columns(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    tail = [*(["compliance"] if sweep.envelope is not None else []), "status", "run_status",
            "status_reasons", "error", "complete", "message", "role", "key"]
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
        return canonical(v)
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
