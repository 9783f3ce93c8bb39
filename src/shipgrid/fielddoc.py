"""The numpydoc entries of a dataclass's docstring, read as data.

Every field of a scenario TOML is described once, in words, in the ``Parameters`` (or
``Other Parameters``) section of the dataclass that holds it; :mod:`shipgrid.docs_reference`
puts the description on docs/scenarios.md beside the field's unit, bounds and default, which
are data (:mod:`shipgrid.schema`), not docstring text.
"""

from __future__ import annotations

import inspect
import re
from dataclasses import dataclass

SECTIONS = ("Parameters", "Other Parameters", "Attributes")
"""The numpydoc sections whose entries describe fields."""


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
        The description, one paragraph.
    """

    names: tuple[str, ...]
    type: str
    description: str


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
        entry = Entry(names, type_part.strip(), " ".join(b for b in body if b))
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

