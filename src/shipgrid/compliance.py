"""Does every bus meet its tolerance envelope? Magnitude–duration verdicts (docs/compliance.md).

A tolerance envelope is data: a list of limits, each a band about V_ref (symmetric, or with
its own lower and upper percentages) and the longest time an excursion beyond it may last,
with where the numbers come from and whether anyone has checked them::

    name = "ship-spec-x"
    source = "the ship's power-quality specification, clause 4.2"
    verified = true
    [[limits]]
    band_pct = 4.0      # no excursion beyond ±4 % at all
    max_s = 0.0
    [[limits]]
    lower_pct = 1.0     # below −1 % for at most 0.5 s at a time
    upper_pct = 2.0
    max_s = 0.5

A run is judged on the excursions of :mod:`shipgrid.excursions` (the continuous trajectory of
every live bus, crossing times exact on the interpolant): for each bus and limit the longest
excursion beyond the limit's band on either side (``worst_s``, when it began, how far it went)
and the margin ``max_s − worst_s``. The verdict is ``compliant`` when every margin is ≥ 0,
``non-compliant`` when one is negative, and ``not-evaluable`` when the run cannot say: it
stopped early, its excursions were not recorded, a band of the envelope is not among those the
run recorded, or a limit's ``max_s`` is shorter than the trajectory's time resolution (the
envelope grid step).
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config_check import check_keys, number, read_toml, require_table
from .errors import ConfigError
from .excursions import Excursions
from .results import SimulationResult

RECORD_FILE = "excursions.json"
"""The run folder's record of its excursions, which ``shipgrid check`` judges."""

VERDICTS = ("compliant", "non-compliant", "not-evaluable")
"""The three verdicts, in the order of their exit codes 0, 3, 1."""

BUILTIN_ENVELOPES: dict[str, str] = {
    "paper-band": '''\
name = "paper-band"
source = "the paper's bus-voltage band, ±4 % of V_ref (docs/nmpc.md §3, docs/model.md §12)"
verified = true

[[limits]]
band_pct = 4.0
max_s = 0.0
''',
    "template": '''\
# A starting point for one's own envelope: replace every number by the specification's and
# set verified = true once someone has checked them against it. Until then every verdict
# says the envelope is a placeholder.
name = "template"
source = "placeholder numbers, from no specification"
verified = false

[[limits]]            # never beyond ±10 %
band_pct = 10.0
max_s = 0.0

[[limits]]            # beyond ±4 % for at most 20 ms at a time
band_pct = 4.0
max_s = 0.02

[[limits]]            # below −1 % or above +2 % for at most 0.5 s at a time
lower_pct = 1.0
upper_pct = 2.0
max_s = 0.5
''',
}
"""The built-in envelopes: only numbers with a source are verified; ``template`` is a
placeholder to copy (``shipgrid envelope show template``)."""


@dataclass(frozen=True)
class Limit:
    """Excursions below V_ref (1 − lower) or above V_ref (1 + upper) last at most ``max_s``.

    ``lower`` and ``upper`` are fractions of V_ref.
    """

    lower: float
    upper: float
    max_s: float

    @property
    def label(self) -> str:
        """``±4 %`` or ``−1 %/+2 %``, with ``for at most 0.5 s`` (``never`` for 0)."""
        band = (f"±{self.lower * 100:g} %" if self.lower == self.upper
                else f"−{self.lower * 100:g} %/+{self.upper * 100:g} %")
        return f"{band} {'never' if self.max_s == 0 else f'for at most {self.max_s:g} s'}"


@dataclass(frozen=True)
class Recovery:
    """After each load event, back within ±``band`` (fraction of V_ref) within ``within_s``.

    Back means: no excursion beyond the band runs past e + within_s, for the event e, before
    the next event.
    """

    band: float
    within_s: float

    @property
    def label(self) -> str:
        """``back within ±1 % within 0.5 s of each load event``."""
        return (f"back within ±{self.band * 100:g} % within {self.within_s:g} s of each load "
                f"event")


@dataclass(frozen=True)
class ToleranceEnvelope:
    """A magnitude–duration envelope (module docstring), with its provenance."""

    name: str
    source: str
    verified: bool
    limits: tuple[Limit, ...]
    recovery: tuple[Recovery, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The TOML table that :meth:`from_dict` reads back to this envelope."""
        def limit(lim: Limit) -> dict[str, float]:
            band = ({"band_pct": lim.lower * 100} if lim.lower == lim.upper
                    else {"lower_pct": lim.lower * 100, "upper_pct": lim.upper * 100})
            return {**band, "max_s": lim.max_s}
        out: dict[str, Any] = {"name": self.name, "source": self.source,
                               "verified": self.verified,
                               "limits": [limit(lim) for lim in self.limits]}
        if self.recovery:
            out["recovery"] = [{"band_pct": r.band * 100, "within_s": r.within_s}
                               for r in self.recovery]
        return out

    @property
    def bands(self) -> set[float]:
        """Every band a limit reads (fractions of V_ref)."""
        return ({b for lim in self.limits for b in (lim.lower, lim.upper)}
                | {r.band for r in self.recovery})

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], where: str) -> ToleranceEnvelope:
        """An envelope from its TOML table; a ConfigError naming the field if it is wrong."""
        require_table(raw, where)
        check_keys(raw, ("name", "source", "verified", "limits", "recovery"), where)
        for key in ("name", "source"):
            if not isinstance(raw.get(key), str) or not raw[key].strip():
                raise ConfigError(f"{where}: {key} must be a non-empty string, got "
                                  f"{raw.get(key)!r}")
        if not isinstance(raw.get("verified"), bool):
            raise ConfigError(f"{where}: verified must be true or false (whether the numbers "
                              f"were checked against their source), got {raw.get('verified')!r}")
        limits = raw.get("limits")
        if not isinstance(limits, list) or not limits:
            raise ConfigError(f"{where}: limits must be a non-empty list of [[limits]] tables")
        recovery = raw.get("recovery", [])
        if not isinstance(recovery, list):
            raise ConfigError(f"{where}: recovery must be a list of [[recovery]] tables")
        return cls(raw["name"], raw["source"], raw["verified"],
                   tuple(_limit(lim, f"{where}: limits[{i}]") for i, lim in enumerate(limits)),
                   tuple(_recovery(r, f"{where}: recovery[{i}]")
                         for i, r in enumerate(recovery)))


def _limit(raw: Any, where: str) -> Limit:
    require_table(raw, where)
    check_keys(raw, ("band_pct", "lower_pct", "upper_pct", "max_s"), where)
    if "band_pct" in raw and ({"lower_pct", "upper_pct"} & set(raw)):
        raise ConfigError(f"{where}: give band_pct, or lower_pct and upper_pct, not both")
    names = ("band_pct", "band_pct") if "band_pct" in raw else ("lower_pct", "upper_pct")
    for name in names:
        if name not in raw:
            raise ConfigError(f"{where}: {name} is missing (a band in % of V_ref)")
    lower, upper = (number(raw[n], f"{where}.{n}", minimum=0.0, strict=True, maximum=100.0)
                    / 100 for n in names)
    if "max_s" not in raw:
        raise ConfigError(f"{where}: max_s is missing (the longest excursion allowed, s; "
                          f"0 for none)")
    return Limit(lower, upper, number(raw["max_s"], f"{where}.max_s", minimum=0.0, unit="s"))


def _recovery(raw: Any, where: str) -> Recovery:
    require_table(raw, where)
    check_keys(raw, ("band_pct", "within_s"), where)
    for key, what in (("band_pct", "a band in % of V_ref"),
                      ("within_s", "the time to be back within it, s")):
        if key not in raw:
            raise ConfigError(f"{where}: {key} is missing ({what})")
    return Recovery(number(raw["band_pct"], f"{where}.band_pct", minimum=0.0, strict=True,
                           maximum=100.0) / 100,
                    number(raw["within_s"], f"{where}.within_s", minimum=0.0, unit="s"))


def load_envelope(name: str, base_dir: Path | None = None) -> ToleranceEnvelope:
    """A built-in envelope by name, or one read from a TOML file (relative to ``base_dir``)."""
    if name in BUILTIN_ENVELOPES:
        return ToleranceEnvelope.from_dict(tomllib.loads(BUILTIN_ENVELOPES[name]), name)
    path = Path(name) if base_dir is None else base_dir / name
    if path.suffix != ".toml" and not path.exists():
        raise ConfigError(f"envelope {name!r}: neither a built-in envelope "
                          f"({', '.join(BUILTIN_ENVELOPES)}) nor a TOML file")
    return ToleranceEnvelope.from_dict(read_toml(path, "envelope file"), str(path))


# ---- the record a run leaves -------------------------------------------------------------
def excursion_record(result: SimulationResult, events: Sequence[float] = ()
                     ) -> dict[str, Any]:
    """What a run folder keeps for ``shipgrid check`` (:data:`RECORD_FILE`).

    Its completeness, the envelope grid step (the time resolution), the worst interpolation
    error, the bands recorded, the load events (``events``: the profile's breakpoints inside
    the run, which a recovery limit is judged after) and, per bus, its excursions on the
    times it was live (a dead bus is blacked out: its own reason in the status, not an
    excursion).
    """
    names = result.model.bus_state_names
    live = np.asarray(result.bus_live, float)
    buses = {}
    for b, (name, recorded) in enumerate(zip(names, result.excursions, strict=False)):
        dead = _dead_spans(result, live[:, b] if live.size else np.ones(result.n_steps))
        buses[name] = [_without(e, dead).to_dict() for e in recorded]
    bands = sorted({e.band for bus in result.excursions for e in bus})
    error = result.envelope.error_V
    return {"complete": bool(result.complete), "message": result.message,
            "V_ref": result.grid.V_ref, "t_final_s": float(result.t[-1]),
            "resolution_s": result.envelope.step,
            "error_V": float(np.nanmax(error)) if len(error) else None,
            "bands_pct": [round(b * 100, 10) for b in bands],
            "events_s": [float(e) for e in events if 0.0 < e < float(result.t[-1])],
            "buses": buses}


def _dead_spans(result: SimulationResult, live: np.ndarray) -> list[tuple[float, float]]:
    """The maximal time spans (s) of the sample intervals on which a bus was dead."""
    spans: list[tuple[float, float]] = []
    for k in np.flatnonzero(np.asarray(live) <= 0):
        a, b = float(result.t[k]), float(result.t[k]) + result.t_s
        if spans and a - spans[-1][1] <= 1e-9:
            spans[-1] = (spans[-1][0], b)
        else:
            spans.append((a, b))
    return spans


def _without(e: Excursions, spans: Sequence[tuple[float, float]]) -> Excursions:
    """``e`` with the times in ``spans`` (a dead bus's) cut out.

    An excursion inside one is dropped, one that runs into or out of one cut at its edge.
    """
    start, end, peak = e.start.copy(), e.end.copy(), e.peak.copy()
    for a, b in spans:
        start = np.where((start >= a) & (start < b), b, start)
        end = np.where((end > a) & (end <= b), a, end)
    keep = end > start
    return Excursions(e.band, e.side, start[keep], end[keep], peak[keep])


# ---- the verdict ------------------------------------------------------------------------
def judge(record: Mapping[str, Any], envelope: ToleranceEnvelope) -> dict[str, Any]:
    """The verdict of ``envelope`` on a run's :func:`excursion_record` (module docstring).

    Returns
    -------
    dict
        ``envelope`` (name, source, verified), ``limits`` (each limit's ``lower``, ``upper``
        (fractions of V_ref) and ``max_s``), ``verdict``, ``why`` (the reasons it is not
        evaluable, or the limits broken, one sentence each) and per bus, per limit:
        ``limit``, ``max_s``, ``worst_s``, ``worst_at_s``, ``worst_pct`` (the farthest any
        excursion beyond the band went, % of V_ref), ``excursions`` (how many), ``margin_s``
        and ``verdict``.
    """
    why: list[str] = []
    if not record.get("complete"):
        why.append(f"the run stopped early ({record.get('message')}): its trajectory does not "
                   f"cover the time it was asked to")
    recorded = {round(b, 8) for b in record.get("bands_pct", [])}
    missing = sorted({round(b * 100, 8) for b in envelope.bands} - recorded)
    if missing:
        why.append(f"the run did not record the bands {', '.join(f'{b:g} %' for b in missing)}"
                   f" (it recorded {', '.join(f'{b:g}' for b in sorted(recorded))} %): run it "
                   f"again with --envelope to record them")
    if envelope.recovery and "events_s" not in record:
        why.append("the record holds no load events (a folder written before recovery limits "
                   "were judged): run it again")
    resolution = float(record.get("resolution_s") or 0.0)
    for lim in envelope.limits:
        if 0 < lim.max_s < resolution:
            why.append(f"{lim.label}: max_s is shorter than the trajectory's time resolution "
                       f"({resolution * 1e3:.3g} ms)")
    buses: dict[str, list[dict[str, Any]]] = {}
    broken: list[str] = []
    if not missing:
        v_ref = float(record["V_ref"])
        for bus, rows in record["buses"].items():
            by_band = {(round(r["band_pct"], 8), r["side"]): Excursions.from_dict(r)
                       for r in rows}
            buses[bus] = [_judge_limit(lim, by_band, v_ref, bus, broken)
                          for lim in envelope.limits]
            buses[bus] += [_judge_recovery(rec, by_band, record, bus, broken)
                           for rec in envelope.recovery]
    verdict = ("not-evaluable" if why else "non-compliant" if broken else "compliant")
    if not envelope.verified:
        why.append(f"the envelope {envelope.name!r} is a placeholder (verified = false): its "
                   f"numbers were checked against no specification")
    return {"envelope": {"name": envelope.name, "source": envelope.source,
                         "verified": envelope.verified},
            "limits": [{"lower": lim.lower, "upper": lim.upper, "max_s": lim.max_s}
                       for lim in envelope.limits],
            "verdict": verdict, "why": why + broken, "buses": buses}


def _judge_limit(lim: Limit, by_band: Mapping[tuple[float, int], Excursions], v_ref: float,
                 bus: str, broken: list[str]) -> dict[str, Any]:
    above = by_band[(round(lim.upper * 100, 8), 1)]
    below = by_band[(round(lim.lower * 100, 8), -1)]
    start = np.r_[above.start, below.start]
    duration = np.r_[above.duration, below.duration]
    peak = np.r_[above.peak, below.peak]
    row: dict[str, Any] = {"limit": lim.label, "max_s": lim.max_s, "excursions": len(start),
                           "worst_s": 0.0, "worst_at_s": None, "worst_pct": None,
                           "margin_s": lim.max_s, "verdict": "compliant"}
    if len(start):
        k = int(np.argmax(duration))
        row.update(worst_s=float(duration[k]), worst_at_s=float(start[k]),
                   worst_pct=float(peak.max() / v_ref * 100),
                   margin_s=lim.max_s - float(duration[k]))
    if row["margin_s"] < 0 or (lim.max_s == 0 and len(start)):
        row["verdict"] = "non-compliant"
        broken.append(f"{bus}: {lim.label} broken: {len(start)} excursion(s), the longest "
                      f"{row['worst_s'] * 1e3:.3g} ms from t = {row['worst_at_s']:.4f} s, "
                      f"up to {row['worst_pct']:.3g} % from V_ref")
    return row


def _judge_recovery(rec: Recovery, by_band: Mapping[tuple[float, int], Excursions],
                    record: Mapping[str, Any], bus: str, broken: list[str]) -> dict[str, Any]:
    """How long the bus took to be back within the band after each load event, the worst."""
    key = round(rec.band * 100, 8)
    above, below = by_band[(key, 1)], by_band[(key, -1)]
    start = np.r_[above.start, below.start]
    end = np.r_[above.end, below.end]
    events = list(record.get("events_s", []))
    stops = [*events[1:], float(record["t_final_s"])][:len(events)]
    worst, at, count = 0.0, None, 0
    for e, stop in zip(events, stops, strict=True):
        mine = (end > e) & (start < stop)  # beyond the band in this event's window
        count += int(mine.sum())
        back = float(min(end[mine].max(), stop) - e) if mine.any() else 0.0
        if at is None or back > worst:
            worst, at = back, e
    row = {"limit": rec.label, "max_s": rec.within_s, "excursions": count, "worst_s": worst,
           "worst_at_s": at, "worst_pct": None, "margin_s": rec.within_s - worst,
           "verdict": "compliant" if worst <= rec.within_s else "non-compliant"}
    if row["verdict"] == "non-compliant":
        broken.append(f"{bus}: {rec.label} broken: back only {worst * 1e3:.3g} ms after the "
                      f"load event at t = {at:.4f} s")
    return row


def verdict_lines(res: Mapping[str, Any]) -> list[str]:
    """The verdict, what it judged and why, for the console."""
    env = res["envelope"]
    out = [f"compliance with {env['name']!r} ({env['source']}): {res['verdict']}"]
    for bus, rows in res["buses"].items():
        for r in rows:
            far = f", up to {r['worst_pct']:.3g} %" if r["worst_pct"] is not None else ""
            worst = (f"longest {r['worst_s'] * 1e3:.3g} ms at t = {r['worst_at_s']:.4f} s{far}"
                     if r["excursions"] else "no excursion")
            out.append(f"  {bus}: {r['limit']}: {r['verdict']} ({r['excursions']} "
                       f"excursion(s), {worst}; margin {r['margin_s'] * 1e3:.3g} ms)")
    out += [f"  - {w}" for w in res["why"]]
    return out


def exit_code(verdict: str) -> int:
    """0 compliant, 3 non-compliant, 1 not evaluable."""
    return {"compliant": 0, "non-compliant": 3, "not-evaluable": 1}[verdict]

