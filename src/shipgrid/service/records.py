"""What a run over the network reports: ``network.csv`` and ``summary.json``'s ``network``.

Both are documented in docs/outputs.md (§5 and §2).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import groupby
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..output import atomic_write
from .failsafe import Applied, FailSafeSettings


@dataclass(frozen=True)
class StepRecord:
    """One sample's exchange, a row of ``network.csv`` (docs/outputs.md §6)."""

    t: float
    seq: int
    sent_s: float
    answered_s: float
    late: bool
    applied: Applied
    cause: str

    @property
    def latency_ms(self) -> float:
        """Round-trip time (ms), NaN without an answer in time."""
        return (self.answered_s - self.sent_s) * 1e3


_DEPTH = tuple(Applied)
"""From the controller's answer to droop alone, in the order the fail-safe goes."""

NETWORK_COLUMNS = ("t", "seq", "sent_s", "answered_s", "latency_ms", "late", "applied",
                   "cause")
"""The columns of ``network.csv``."""


def write_network(path: Path, records: Sequence[StepRecord]) -> None:
    """``network.csv``: one row per sample (empty cells where there was no answer)."""
    def cell(v: float, fmt: str) -> str:
        return format(v, fmt) if math.isfinite(v) else ""

    def write(fh: IO[str]) -> None:
        w = csv.writer(fh)
        w.writerow(NETWORK_COLUMNS)
        for r in records:
            w.writerow([f"{r.t:.10g}", r.seq, cell(r.sent_s, ".6f"), cell(r.answered_s, ".6f"),
                        cell(r.latency_ms, ".4f"), int(r.late), r.applied.value, r.cause])
    atomic_write(path, write)


def network_summary(records: Sequence[StepRecord], *, endpoint: str, security: str,
                    realtime: bool, failsafe: FailSafeSettings, t_s: float,
                    reconnects: int) -> dict[str, Any]:
    """The ``network`` entry of ``summary.json``: counts, latency, fail-safe episodes."""
    latency = np.array([r.latency_ms for r in records if not r.late])
    episodes = []
    for late, group in groupby(records, key=lambda r: r.late):
        run = list(group)
        if late:
            deepest = max(run, key=lambda r: _DEPTH.index(r.applied))
            episodes.append({"start_s": run[0].t, "samples": len(run),
                             "duration_s": len(run) * t_s, "deepest": deepest.applied.value,
                             "cause": run[0].cause})
    applied = [r.applied.value for r in records]
    return {
        "endpoint": endpoint,
        "mode": "realtime" if realtime else "lock-step",
        "security": security,
        "deadline_ms": failsafe.deadline * 1e3,
        "hold_samples": failsafe.hold,
        "ramp_samples": failsafe.ramp,
        "steps": len(records),
        "answered": int(latency.size),
        "late": len(records) - int(latency.size),
        "reconnects": reconnects,
        "latency_ms": {
            "median": float(np.median(latency)) if latency.size else None,
            "p99": float(np.percentile(latency, 99)) if latency.size else None,
            "max": float(latency.max()) if latency.size else None,
        },
        "failsafe": {"episodes": len(episodes),
                     **{k.value: applied.count(k.value) for k in _DEPTH[1:]},
                     "longest_s": max((e["duration_s"] for e in episodes), default=0.0)},
        "episodes": episodes,
    }

