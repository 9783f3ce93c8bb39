"""Dotted field paths into a scenario's TOML form, read and set; a scenario with fields set.

For example ``controller``, ``nmpc.Q``, ``profile.ppl[0].value``, ``grid.units[3].psi``.
"""

from __future__ import annotations

import copy
import difflib
import json
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from typing import Any

from ...errors import ConfigError
from ...scenario import Scenario, table_keys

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


SYMBOLS = {"N_p": "horizon", "N": "horizon", "beta": "v_band", "β": "v_band"}
"""The symbols that docs and reports write for a key (N_p for ``nmpc.horizon``): a path that
names one gets that key as its did-you-mean."""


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
        keys = list(dict.fromkeys([*(str(k) for k in node), *table_keys(done, node)]))
        hint = ([k for k in keys if k.lower() == part.lower()]
                or [k for k in keys if SYMBOLS.get(part) == k]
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
    """A deep copy of ``data`` with the field at ``path`` set to ``value``.

    The field must exist, or be a key its table takes that the scenario leaves out when
    unset (:func:`~shipgrid.scenario.table_keys`): ``simulation.detection_delay``, a unit's
    ``I_max``.
    """
    out = copy.deepcopy(dict(data))
    parts = parse_field(path)
    node: Any = out
    for i, part in enumerate(parts[:-1]):
        node = _child(node, part, parts[:i], path)
    last = parts[-1]
    # the field itself must exist, or be one its table takes that the scenario left out
    if not (isinstance(node, Mapping) and isinstance(last, str)
            and last in table_keys(parts[:-1], node)):
        _child(node, last, parts[:-1], path)
    node[last] = copy.deepcopy(value)
    return out


def apply_assignments(base: Mapping[str, Any], assignments: Iterable[tuple[str, Any]]
                      ) -> dict[str, Any]:
    """``base`` with every (field path, value) of ``assignments`` set, in order."""
    out = copy.deepcopy(dict(base))
    for path, value in assignments:
        out = set_field(out, path, value)
    return out


def with_assignments(base: Scenario, assignments: Sequence[tuple[str, Any]],
                     where: str = "set") -> Scenario:
    """``base`` with every (dotted field path, value) set, validated as a scenario file is.

    A value may be a quantity with a unit (``"8 MW"``). Where no path is under ``profile``
    the profile is kept as it is (its source and the span of a CSV table, checked against
    the new ``simulation.t_final``).

    Raises
    ------
    ConfigError
        Prefixed by ``where``: an unknown path (with the nearest existing one) or a value
        the scenario refuses.
    """
    if not assignments:
        return base
    try:
        new = Scenario.from_dict(apply_assignments(base.to_dict(), assignments))
        if not any(parse_field(path)[0] == "profile" for path, _ in assignments):
            new = replace(new, profile=base.profile)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    return new


def canonical(obj: Any) -> str:
    """A value as compact JSON with sorted keys: one text per value, for keys and digests."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
