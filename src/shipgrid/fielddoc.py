"""The numpydoc entries of a dataclass's docstring, read as data.

Every field of a scenario TOML is described once, in the ``Parameters`` (or ``Other
Parameters``) section of the dataclass that holds it, and its description may end with the
tags ``Unit:``, ``Bounds:`` and ``Default:`` (:mod:`shipgrid.docs_reference` renders them on
docs/scenarios.md; :mod:`shipgrid.units` reads ``Unit:`` to convert a quantity such as
``"0.4 mH"`` into the field's unit).
"""

from __future__ import annotations

import inspect
import re
from dataclasses import dataclass

SECTIONS = ("Parameters", "Other Parameters", "Attributes")
"""The numpydoc sections whose entries describe fields."""
TAGS = ("Unit", "Bounds", "Default")
"""The tags an entry's description may end with."""

_TAG_RE = re.compile(r"\b(Unit|Bounds|Default):\s*")


@dataclass(frozen=True)
class Entry:
    """One entry of a numpydoc parameter list.

    Attributes
    ----------
    names
        The names the entry describes (``soc0, soc_min, soc_max`` describes three).
    type
        The type after ``name :``, or "".
    description
        The description without its tags, one paragraph.
    tags
        ``{"Unit": ..., "Bounds": ..., "Default": ...}``, those present.
    """

    names: tuple[str, ...]
    type: str
    description: str
    tags: dict[str, str]


def parse_entries(doc: str | None) -> dict[str, Entry]:
    """The entries of a numpydoc docstring's sections, by name.

    The sections read are ``Parameters``, ``Other Parameters`` and ``Attributes``.
    """
    lines = inspect.cleandoc(doc or "").splitlines()
    out: dict[str, Entry] = {}
    section = None
    head: str | None = None
    body: list[str] = []

    def flush() -> None:
        if head is None:
            return
        name_part, _, type_part = head.partition(" : ")
        names = tuple(n.strip() for n in name_part.split(","))
        entry = _entry(names, type_part.strip(), body)
        for n in names:
            out[n] = entry

    for i, line in enumerate(lines):
        if i + 1 < len(lines) and re.fullmatch(r"-{3,}", lines[i + 1].strip()) and line.strip():
            flush()
            head, body = None, []
            section = line.strip()
            continue
        if re.fullmatch(r"-{3,}", line.strip()) or section not in SECTIONS:
            continue
        if line and not line[0].isspace():
            flush()
            head, body = line.strip(), []
        elif head is not None:
            body.append(line.strip())
    flush()
    return out


def _entry(names: tuple[str, ...], type_: str, body: list[str]) -> Entry:
    text = " ".join(b for b in body if b)
    tags: dict[str, str] = {}
    first = next((i for i, b in enumerate(body) if _TAG_RE.match(b)), None)
    if first is not None:
        text = " ".join(b for b in body[:first] if b)
        tag_text = " ".join(b for b in body[first:] if b)
        marks = list(_TAG_RE.finditer(tag_text))
        for m, nxt in zip(marks, [*marks[1:], None], strict=True):
            end = nxt.start() if nxt is not None else len(tag_text)
            tags[m.group(1)] = tag_text[m.end():end].strip().removesuffix(".")
    return Entry(names, type_, text, tags)
