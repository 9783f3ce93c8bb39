"""Small helpers shared by every ``from_dict``: table type, unknown keys, number fields."""

from __future__ import annotations

import difflib
import math
import numbers
import sys
import tomllib
from collections.abc import Iterable, Mapping
from enum import Enum
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from .errors import ConfigError

E = TypeVar("E", bound=Enum)


def enum_value(cls: type[E], value: Any, where: str) -> E:
    """The member of ``cls`` whose value is ``value``, or a ConfigError listing them."""
    try:
        return cls(value)
    except ValueError:
        accepted = [k.value for k in cls]
        raise ConfigError(f"{where} must be one of {accepted}, got {value!r}") from None


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """Parse a TOML file.

    An unreadable file, one that is not UTF-8 text or a syntax error (with its line and
    column) becomes a ConfigError naming the file.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"cannot read {what} file {p}: {err.strerror}") from None
    except UnicodeDecodeError as err:
        raise ConfigError(not_utf8(p, what, err)) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{p}: malformed TOML: {err}") from None


def not_utf8(path: Path, what: str, err: UnicodeDecodeError) -> str:
    """The message for a file that is not UTF-8 text."""
    return (f"{what} file {path}: not UTF-8 text (byte 0x{err.object[err.start]:02x} at "
            f"offset {err.start}); save it as UTF-8")


def require_table(data: Any, where: str) -> None:
    """Raise unless ``data`` is a mapping (a TOML table)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where} must be a table, got {type(data).__name__} {data!r}")


def check_keys(data: Mapping[str, Any], allowed: Iterable[str], where: str) -> None:
    """Reject keys not in ``allowed``, with a "did you mean" hint."""
    allowed = list(allowed)
    for key in data:
        if key not in allowed:
            hint = difflib.get_close_matches(str(key), allowed, n=1)
            extra = f"; did you mean {hint[0]!r}?" if hint else f"; accepted keys: {allowed}"
            raise ConfigError(f"{where}: unknown key {key!r}{extra}")


def number(value: Any, where: str, *, minimum: float | None = None, strict: bool = False,
           integer: bool = False, unit: str = "", maximum: float | None = None) -> float:
    """Return ``value`` as a finite number, checked against ``minimum`` and ``maximum``.

    Parameters
    ----------
    strict
        If True the value must be > ``minimum``, else ≥ ``minimum``.
    integer
        Require an integer (``int`` or a NumPy integer, not ``bool``).
    maximum
        Largest accepted value (inclusive): a sanity bound that catches unit mistakes.
    """
    kind = "an integer" if integer else "a number"
    # NumPy's scalars too (np.int64, np.float32: what a notebook computes), never a bool
    ok_type = (isinstance(value, numbers.Integral) if integer
               else isinstance(value, numbers.Real))
    if isinstance(value, bool | np.bool_) or not ok_type:
        raise ConfigError(f"{where} must be {kind}{_range(minimum, strict, unit)}, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{where} must be finite, got {value!r}")
    if 0 < abs(value) < sys.float_info.min:
        raise ConfigError(f"{where} must be {kind}{_range(minimum, strict, unit)}, got "
                          f"{value!r}: below the smallest normal float "
                          f"({sys.float_info.min:.3g}), whose reciprocal overflows")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ConfigError(f"{where} must be {kind}{_range(minimum, strict, unit)}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ConfigError(f"{where} must be ≤ {maximum:g}{' ' + unit if unit else ''} (a larger "
                          f"value is almost surely a unit mistake), got {value!r}")
    return int(value) if integer else float(value)


def _range(minimum: float | None, strict: bool, unit: str) -> str:
    if minimum is None:
        return ""
    op = ">" if strict else ">="
    return f" {op} {minimum:g}{' ' + unit if unit else ''}"
