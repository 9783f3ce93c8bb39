"""The schema of a settings field as data: its unit, its bounds, its default as the page says.

Every field of a settings dataclass that a scenario TOML sets declares these once, in the
metadata of its :func:`dataclasses.field`, by :func:`quantity` (a number, its unit and its
interval), :func:`choice` (one of fixed values), :func:`flag` (true or false) or
:func:`described` (bounds in words only)::

    t_s: float = quantity(0.05, unit="s", minimum=0.0, strict=True, maximum=60.0)

The dataclass's ``__post_init__`` validates by them (:func:`check_fields`, :func:`checked`);
:func:`shipgrid.units.with_quantities` converts ``"50 ms"`` into the field's unit by them;
docs/scenarios.md (:mod:`shipgrid.docs_reference`) and the notebook's tables read them. Being
data, not docstring text, they hold under ``python -OO`` too, which strips the docstrings;
the docstring keeps the prose.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import MISSING, dataclass, field, fields
from functools import cache
from typing import Any

from .config_check import number
from .errors import ConfigError

KEY = "shipgrid.schema"
"""The key of a field's :class:`FieldSchema` in its ``dataclasses.field`` metadata."""
UNIT_MISTAKE = "a larger value is almost surely a unit mistake"
"""The reason of a sanity bound (:attr:`FieldSchema.why`)."""


def end_text(value: float | str, integer: bool = False) -> str:
    """An interval end as the page writes it: ``∞``, ``60``, ``1e3``, ``1e-14``, ``t_s``."""
    if isinstance(value, str):
        return value
    if math.isinf(value):
        return "∞" if value > 0 else "-∞"
    if integer:
        return str(int(value))
    text = f"{value:g}"
    if "e" in text:
        mantissa, _, power = text.partition("e")
        return f"{mantissa}e{int(power)}"
    exponent = round(math.log10(abs(value))) if value else 0
    if abs(exponent) >= 3 and value == 10.0 ** exponent:
        return f"1e{exponent}"
    return text


@dataclass(frozen=True)
class Interval:
    """A numeric bound: lo < x < hi, ≤ where closed.

    An end that is a string names another field of the same table (``dense_dt`` ≤ ``t_s``).
    """

    lo: float | str = -math.inf
    hi: float | str = math.inf
    lo_closed: bool = True
    hi_closed: bool = True
    integer: bool = False

    def text(self) -> str:
        """``(0, 60]``, ``integer in [2, 1000]``, or ``any finite number``."""
        if self.lo == -math.inf and self.hi == math.inf and not self.integer:
            return "any finite number"
        lo, hi = end_text(self.lo, self.integer), end_text(self.hi, self.integer)
        text = (f"{'[' if self.lo_closed and lo != '-∞' else '('}{lo}, "
                f"{hi}{']' if self.hi_closed and hi != '∞' else ')'}")
        return f"integer in {text}" if self.integer else text


@dataclass(frozen=True)
class Choice:
    """The accepted values of a string or boolean field."""

    values: tuple[Any, ...]

    def text(self) -> str:
        """``true or false``, or ``one of "x", "y"``."""
        if self.values == (True, False):
            return "true or false"
        return "one of " + ", ".join(f'"{v}"' for v in self.values)


@dataclass(frozen=True)
class FieldSchema:
    """What a field accepts, in what unit, and what its page row says.

    Attributes
    ----------
    unit
        The field's unit (SI, as written in a TOML file), or "": what a quantity such as
        ``"0.4 mH"`` is converted into.
    bounds
        What the validation accepts, as data; None where only :attr:`note` says it.
    infinite
        Where ``inf`` is accepted too, what it means (``"no rating"``); "" where not.
    note
        What else the field must satisfy, in words (rules between fields); it may name module
        constants, which the page replaces by their values.
    why
        Why the upper end is where it is, in the message that refuses a value beyond it.
    default
        The default as the page states it, where that is not the field's own default (a
        key of no field, or a default that depends on another setting); "" otherwise.
    """

    unit: str = ""
    bounds: Interval | Choice | None = None
    infinite: str = ""
    note: str = ""
    why: str = ""
    default: str = ""

    def bounds_text(self) -> str:
        """What the field accepts, as the page writes it (before constants are replaced)."""
        parts = [self.bounds.text()] if self.bounds is not None else []
        if self.infinite:
            parts.append(f"or inf, {self.infinite}")
        if self.note:
            parts.append(self.note)
        return "; ".join(parts)

    def check(self, value: Any, where: str, owner: object = None) -> Any:
        """``value`` if :attr:`bounds` accept it (a number as a float, or an int).

        Parameters
        ----------
        value
            The field's value.
        where
            The field in messages (``simulation.t_s``, ``R of unit SGa``).
        owner
            The object that holds the field, where an end names another of its fields.

        Raises
        ------
        ConfigError
            Naming ``where``, the bound and the value, when they do not.
        """
        bounds = self.bounds
        if isinstance(bounds, Choice):
            if bounds.values == (True, False):
                if not isinstance(value, bool):
                    raise ConfigError(f"{where} must be true or false, got {value!r}")
            elif not isinstance(value, str) or value not in bounds.values:
                raise ConfigError(f"{where} must be one of {list(bounds.values)}, got {value!r}")
            return value
        if bounds is None:
            return value
        if self.infinite and isinstance(value, float) and value == math.inf:
            return value
        unit = "" if self.unit.startswith(("fraction", "1/")) else self.unit
        lo = _limit(bounds.lo, owner)
        v = number(value, where, minimum=None if math.isinf(lo) else lo,
                   strict=not bounds.lo_closed, integer=bounds.integer, unit=unit)
        hi = _limit(bounds.hi, owner)
        if v > hi or (v == hi and not bounds.hi_closed):
            named = f"{bounds.hi} = {hi:g}" if isinstance(bounds.hi, str) else end_text(hi)
            raise ConfigError(f"{where} must be {'≤' if bounds.hi_closed else '<'} {named}"
                              f"{' ' + unit if unit else ''}"
                              f"{f' ({self.why})' if self.why else ''}, got {value!r}")
        return v


def _limit(end: float | str, owner: object) -> float:
    """An interval end as a number: the value of the field it names, where it names one."""
    return float(getattr(owner, end)) if isinstance(end, str) else end


def _field(default: Any, schema: FieldSchema, kw: Mapping[str, Any]) -> Any:
    """A :func:`dataclasses.field` carrying ``schema``."""
    return field(default=default, metadata={KEY: schema}, **kw)


def quantity(default: Any = MISSING, *, unit: str = "", minimum: float | str = -math.inf,
             maximum: float | str = math.inf, strict: bool = False, strict_max: bool = False,
             integer: bool = False, infinite: str = "", note: str = "", why: str = "",
             shown: str = "", **kw: Any) -> Any:
    """A number field: its unit and the interval it must lie in.

    Parameters
    ----------
    default
        The field's default (none: required).
    unit
        Its unit (:attr:`FieldSchema.unit`).
    minimum, maximum
        The interval's ends; a string names another field of the table.
    strict, strict_max
        Whether the lower, the upper end is excluded.
    integer
        Whether the value must be an integer.
    infinite, note, why
        As :class:`FieldSchema`.
    shown
        The default as the page states it (:attr:`FieldSchema.default`).
    **kw
        Passed on to :func:`dataclasses.field` (``default_factory``, ``compare``…).
    """
    bounds = Interval(minimum, maximum, not strict, not strict_max, integer)
    return _field(default, FieldSchema(unit, bounds, infinite, note, why, shown), kw)


def choice(default: Any = MISSING, *, values: Iterable[str], note: str = "",
           shown: str = "", **kw: Any) -> Any:
    """A string field that takes one of ``values``."""
    return _field(default, FieldSchema(bounds=Choice(tuple(values)), note=note, default=shown),
                  kw)


def flag(default: Any = MISSING, *, shown: str = "", **kw: Any) -> Any:
    """A boolean field: true or false."""
    return _field(default, FieldSchema(bounds=Choice((True, False)), default=shown), kw)


def described(default: Any = MISSING, *, unit: str = "", note: str = "", shown: str = "",
              **kw: Any) -> Any:
    """A field whose bounds are told in words only (``note``), checked by its class."""
    return _field(default, FieldSchema(unit=unit, note=note, default=shown), kw)


@cache
def schemas(cls: type) -> dict[str, FieldSchema]:
    """Field name → its :class:`FieldSchema`, for the fields of dataclass ``cls`` that have one."""
    return {f.name: f.metadata[KEY] for f in fields(cls) if KEY in f.metadata}


def checked(obj: object, name: str, where: str) -> Any:
    """``obj.name``, validated by its field's schema (:meth:`FieldSchema.check`)."""
    cls: type = type(obj)
    return schemas(cls)[name].check(getattr(obj, name), where, obj)


def check_fields(obj: object, where: Callable[[str], str],
                 names: Iterable[str] | None = None) -> None:
    """Validate fields of the frozen dataclass ``obj``, each set to its checked value.

    ``names`` (default: every field with bounds, in field order) are checked, but for those
    whose default is None while they are left at it; ``where`` gives the name of a field in
    messages.
    """
    cls: type = type(obj)
    table, optional = schemas(cls), _optional(cls)
    for name in (names if names is not None else table):
        if table[name].bounds is not None and not (name in optional
                                                   and getattr(obj, name) is None):
            object.__setattr__(obj, name, checked(obj, name, where(name)))


@cache
def _optional(cls: type) -> frozenset[str]:
    """The fields of ``cls`` whose default is None (unset)."""
    return frozenset(f.name for f in fields(cls) if f.default is None)
