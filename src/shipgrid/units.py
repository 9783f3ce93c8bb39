"""Quantities with units: ``"30 MW"``, ``"0.4 mH"``, ``"12 kV"``, ``"250 ms"``, converted once.

A number is in the field's SI unit, as it always was; a string is a magnitude and a unit,
converted by pint into that unit. The unit of every field is stated once, in its schema
(:mod:`shipgrid.schema`), the unit docs/scenarios.md shows; :func:`with_quantities` reads
it. The conversion is exact in decimal: ``"0.4 mH"`` gives the float ``0.0004``, the same
number as the SI form, so a scenario written with units is the same scenario as its SI
twin. :func:`engineering` writes the inverse (``30e6`` W → ``"30 MW"``), which reads back to
the same float.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from decimal import Decimal, InvalidOperation
from functools import cache
from typing import TYPE_CHECKING, Any

from .errors import ConfigError
from .schema import schemas

if TYPE_CHECKING:
    import pint

DIMENSIONS = {"W": "power", "V": "voltage", "A": "current", "Ω": "resistance",
              "H": "inductance", "F": "capacitance", "J": "energy", "s": "time",
              "W/s": "power per time", "1": "dimensionless"}
"""The SI units of the scenario fields and the names of their dimensions (for messages)."""
PREFIXES = {-12: "p", -9: "n", -6: "µ", -3: "m", 0: "", 3: "k", 6: "M", 9: "G", 12: "T"}
"""The engineering prefixes :func:`engineering` writes, by power of ten."""
ENGINEERING_UNITS = ("W", "V", "A", "Ω", "H", "F", "J", "s", "W/s")
"""The units whose values ``scenario show --units eng`` writes with a prefix."""
_LARGEST = {"s": 0}
"""Largest prefix per unit (time stays in s rather than ks)."""
_SMALLEST = {"H": -3, "Ω": 0}
"""Smallest prefix per unit (inductances in mH, resistances in Ω, as engineers write them)."""
_NUMBER = re.compile(r"\s*([-+]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|(?i:inf|infinity|nan)))"
                     r"\s*(.*?)\s*")
"""A number (``inf`` and ``nan`` too, which the field's own check then takes or refuses) and
its unit."""


@cache
def registry() -> pint.UnitRegistry:
    """The one pint unit registry (built on first use: importing pint takes a while)."""
    import pint

    return pint.UnitRegistry()


def _pint_unit(unit: str) -> pint.Unit | None:
    """The pint unit of a field's unit, or None where it is not a physical unit."""
    if unit.startswith("fraction") or unit == "1":
        unit = "dimensionless"
    try:
        return registry().Unit(unit)
    except Exception:  # pint raises several kinds for text that is not a unit
        return None


def _dimension(u: pint.Unit, unit: str = "") -> str:
    """What ``u`` measures, with its article: ``a power``, ``an inductance``.

    A dimension without a name is told by ``unit``, else by pint's dimensionality.
    """
    for si, name in DIMENSIONS.items():
        if registry().Unit("dimensionless" if si == "1" else si).dimensionality == u.dimensionality:
            return f"{'an' if name[0] in 'aeiou' else 'a'} {name}"
    return f"a quantity in {unit}" if unit else f"a quantity of dimension {u.dimensionality}"


def factor(unit_text: str, unit: str, where: str, given: str = "") -> Decimal:
    """How many ``unit`` one ``unit_text`` is (``"MW"``, ``"W"`` → 1e6), exactly in decimal.

    Parameters
    ----------
    unit_text
        The unit written (``"MW"``; ``""`` for none).
    unit
        The field's unit (:attr:`shipgrid.schema.FieldSchema.unit`).
    where
        The field, for messages.
    given
        The text the unit was written in (``"30 MW"``), for messages.

    Raises
    ------
    ConfigError
        One line naming ``where``, the expected dimension and what was given, when
        ``unit_text`` is not a unit or not of the dimension of ``unit``.
    """
    given = given or unit_text
    target = _pint_unit(unit)
    if target is None:
        raise ConfigError(f"{where} takes a plain number ({unit or 'no unit'}), got {given!r}")
    want = _dimension(target, unit)
    want += "" if want.endswith(unit) else f" ({unit})"
    try:
        written = registry().Unit(unit_text or "dimensionless")
    except Exception:  # pint raises several kinds for text that is not a unit
        raise ConfigError(f"{where}: expected {want}, got {given!r}: {unit_text!r} is not "
                          f"a unit") from None
    if written.dimensionality != target.dimensionality:
        raise ConfigError(f"{where}: expected {want}, got {given!r} ({_dimension(written)})")
    ratio = registry().Quantity(1.0, written).to(target).magnitude
    return Decimal(f"{ratio:.15g}")


def quantity(value: Any, unit: str, where: str) -> Any:
    """``value`` in ``unit``: a string ``"<number> <unit>"`` converted, anything else as it is.

    A string that is not a quantity (a bare number in quotes too) is returned as it is, for
    the field's own check to refuse it with its message.

    Raises
    ------
    ConfigError
        When the string is a number with a unit of the wrong dimension (:func:`factor`).
    """
    if not isinstance(value, str):
        return value
    m = _NUMBER.fullmatch(value)
    if m is None or not m.group(2):
        return value
    exact = Decimal(m.group(1)) * factor(m.group(2), unit, where, value)
    return float(exact)


def scaled(text: str, by: Decimal) -> float:
    """The number ``text`` times ``by``, exact in decimal (ValueError if not a number)."""
    try:
        return float(Decimal(text.strip()) * by)
    except InvalidOperation:
        raise ValueError(text) from None


@cache
def field_units(cls: type) -> dict[str, str]:
    """Field name → its unit (its schema's), for the fields of ``cls`` that have one."""
    return {name: s.unit for name, s in schemas(cls).items() if s.unit}


def with_quantities(cls: type, data: Mapping[str, Any], where: str,
                    names: Mapping[str, str] | None = None) -> dict[str, Any]:
    """``data`` (a TOML table of ``cls``) with every quantity string in its field's unit.

    Parameters
    ----------
    cls
        The dataclass the table builds; the units are its fields' schemas'.
    data
        The table.
    where
        The table's name in messages (``grid.units[0]``).
    names
        TOML key → dataclass field, where they differ (``value`` → ``value_W``).
    """
    units = field_units(cls)
    out = dict(data)
    for key, value in data.items():
        unit = units.get((names or {}).get(key, key))
        if unit is None:
            continue
        if isinstance(value, list):
            out[key] = [quantity(v, unit, f"{where}.{key}[{i}]") for i, v in enumerate(value)]
        else:
            out[key] = quantity(value, unit, f"{where}.{key}")
    return out


def _exponent(value: float, unit: str) -> int:
    """The power of ten of the engineering prefix for ``value`` (a multiple of 3)."""
    exp = 3 * math.floor(math.log10(abs(value)) / 3)
    return min(max(exp, _SMALLEST.get(unit, -12)), _LARGEST.get(unit, 12))


def engineering(value: Any, unit: str) -> Any:
    """A number of ``unit`` as an engineer writes it (``30e6``, ``"W"`` → ``"30 MW"``).

    Values of other units, zero, infinite or non-numbers are returned as they are.
    :func:`quantity` reads the text back to the same float.
    """
    if (unit not in ENGINEERING_UNITS or isinstance(value, bool)
            or not isinstance(value, int | float) or value == 0 or not math.isfinite(value)):
        return value
    exp = _exponent(value, unit)
    mantissa = Decimal(repr(float(value))).scaleb(-exp).normalize()
    return f"{mantissa:f} {PREFIXES[exp]}{unit}"


def in_engineering(cls: type, table: Mapping[str, Any],
                   names: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The TOML table of ``cls`` with its quantities as :func:`engineering` writes them."""
    units = field_units(cls)
    out = dict(table)
    for key, value in table.items():
        unit = units.get((names or {}).get(key, key), "")
        out[key] = ([engineering(v, unit) for v in value] if isinstance(value, list)
                    else engineering(value, unit))
    return out


def display(value: float, unit: str) -> tuple[float, str]:
    """``value`` of an SI ``unit`` scaled for a table or an axis: (30e6, "W") → (30, "MW").

    The prefix is the one :func:`engineering` would choose.
    """
    if unit not in ENGINEERING_UNITS or value == 0 or not math.isfinite(value):
        return value, unit
    exp = _exponent(value, unit)
    return value / 10.0 ** exp, f"{PREFIXES[exp]}{unit}"


@contextmanager
def as_written(data: Mapping[str, Any]) -> Iterator[None]:
    """Say the text a table wrote where a value it gave as a quantity is refused.

    A ConfigError raised inside, whose message names a key of ``data`` whose value is text
    (``R = "-5 mΩ"``), is raised again with that text: ``… got -0.005 (written "-5 mΩ")``,
    so the message shows what the file says as well as the SI number checked.
    """
    try:
        yield
    except ConfigError as err:
        message = str(err)
        for key, value in data.items():
            if (isinstance(value, str) and _is_quantity(value)
                    and re.search(rf"(?<!\w){re.escape(key)}\b", message)):
                raise ConfigError(f'{message} (written "{value}")') from None
        raise


def _is_quantity(text: str) -> bool:
    """Whether ``text`` is written as a quantity, a number and its unit (not a name)."""
    m = _NUMBER.fullmatch(text)
    return m is not None and bool(m.group(2))
