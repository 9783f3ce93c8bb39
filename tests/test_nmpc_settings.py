"""The ``[nmpc]`` table's fixed vocabularies: StrEnums that compare, write and read as their
names, refused outside them with a message naming the key and the accepted names; the
economic term's ``auto`` rule."""

from __future__ import annotations

import json

import pytest

from shipgrid.controllers.settings import (
    Condensing,
    Economic,
    Linearization,
    NMPCSettings,
    Preview,
    SolverName,
    Transcription,
)
from shipgrid.errors import ConfigError
from shipgrid.settings import from_table, to_table

VOCABULARIES = {"economic": Economic, "preview": Preview, "solver": SolverName,
                "condensing": Condensing, "transcription": Transcription,
                "linearization": Linearization}


@pytest.mark.parametrize("key", sorted(VOCABULARIES))
def test_a_vocabulary_is_an_enum_written_as_its_name(key: str) -> None:
    enum = VOCABULARIES[key]
    for member in enum:
        settings = NMPCSettings(**{key: member.value})
        value = getattr(settings, key)
        assert value is member
        assert value == member.value
        table = to_table(settings)
        assert type(table[key]) is str and table[key] == member.value
        assert json.dumps(table[key]) == json.dumps(member.value)
        assert from_table(NMPCSettings, table, "nmpc") == settings


@pytest.mark.parametrize("key", sorted(VOCABULARIES))
def test_a_value_outside_the_vocabulary_is_refused_naming_the_key(key: str) -> None:
    with pytest.raises(ConfigError) as err:
        NMPCSettings(**{key: "no-such-value"})
    message = str(err.value)
    assert message.startswith(f"nmpc.{key} must be one of ")
    assert all(repr(m.value) in message for m in VOCABULARIES[key])


@pytest.mark.parametrize("economic,local,used", [
    ("auto", True, True), ("auto", False, False), ("on", False, True), ("on", True, True),
    ("off", True, False), ("off", False, False)])
def test_the_economic_term_rule(economic: str, local: bool, used: bool) -> None:
    assert Economic(economic).used(local) is used
