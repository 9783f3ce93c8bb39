"""The rules by which ``shipgrid reproduce`` says a figure agrees with the paper's: a test per
rule, on numbers whose verdict is known by hand."""

from __future__ import annotations

import pytest

from shipgrid.studies.reproduce import paired_difference, resolution_note, within_factor


@pytest.mark.parametrize(("value", "agrees"), [(0.5, True), (0.25, True), (1.0, True),
                                               (0.075, False), (1.2, False), (None, None)])
def test_a_factor_of_two_is_two_sided(value, agrees):
    """The SC return time of CS-I against the paper's 0.5 s: 0.075 s (ours) is a factor of
    6.7 below it, and does not agree, as 1.2 s above does not."""
    assert within_factor(value, 0.5) is agrees


def test_a_figure_under_two_samples_is_said_to_be_at_the_resolution():
    assert "1.5 samples" in resolution_note(0.075, 0.05)
    assert "below the time resolution" in resolution_note(0.075, 0.05)
    assert resolution_note(0.5, 0.05) == "" and resolution_note(None, 0.05) == ""


def test_a_difference_of_means_pairs_the_same_events():
    """Droop returns after 2 of 4 events, CS-I after all 4: the difference is taken over
    those 2 (3.0 − 0.5 and 2.0 − 0.5), not droop's mean over 2 less CS-I's over 4."""
    droop = {"events": [{"sc_return_time": 3.0}, {"sc_return_time": None},
                        {"sc_return_time": 2.0}, {"sc_return_time": None}]}
    cs1 = {"events": [{"sc_return_time": 0.5}, {"sc_return_time": 0.1},
                      {"sc_return_time": 0.5}, {"sc_return_time": 0.1}]}
    assert paired_difference(droop, cs1, "sc_return_time") == (pytest.approx(2.0), 2, 4)
    assert paired_difference({"events": []}, cs1, "sc_return_time") == (None, 0, 4)
