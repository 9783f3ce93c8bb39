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
    assert resolution_note(0.5, 0.05) == ""
    assert resolution_note(None, 0.05) == ""


def test_a_difference_of_means_pairs_the_same_events():
    """Droop returns after 2 of 4 events, CS-I after all 4: the difference is taken over
    those 2 (3.0 − 0.5 and 2.0 − 0.5), not droop's mean over 2 less CS-I's over 4."""
    droop = {"events": [{"sc_return_time": 3.0}, {"sc_return_time": None},
                        {"sc_return_time": 2.0}, {"sc_return_time": None}]}
    cs1 = {"events": [{"sc_return_time": 0.5}, {"sc_return_time": 0.1},
                      {"sc_return_time": 0.5}, {"sc_return_time": 0.1}]}
    assert paired_difference(droop, cs1, "sc_return_time") == (pytest.approx(2.0), 2, 4)
    assert paired_difference({"events": []}, cs1, "sc_return_time") == (None, 0, 4)


def _runs(**change):
    """Three runs whose every figure agrees with the paper; ``change`` moves one across."""
    from types import SimpleNamespace

    import numpy as np

    m = {
        "primary": {"voltage_mape_continuous_pct": 1.7, "voltage_mape_pct": 1.7,
                    "sc_return_time_mean_s": 2.5, "events": [{"sc_return_time": 2.5}],
                    "power_settling_time_mean_s": 2.0, "sharing_ratio": {"SGa/SGb": 2.0},
                    "operating_cost": 110.0},
        "nmpc-central": {"voltage_mape_continuous_pct": 0.02, "voltage_mape_pct": 0.015,
                         "sc_return_time_mean_s": 0.5, "events": [{"sc_return_time": 0.5}],
                         "power_settling_time_mean_s": 0.5, "sharing_ratio": {"SGa/SGb": 2.0},
                         "operating_cost": 100.0},
        "nmpc-local": {"voltage_mape_continuous_pct": 0.02, "voltage_mape_pct": 0.015,
                       "sc_return_time_mean_s": 0.5, "events": [{"sc_return_time": 0.5}],
                       "power_settling_time_mean_s": 0.5, "sharing_ratio": {"SGa/SGb": 1.5},
                       "operating_cost": 85.0},
    }
    dv = {"nmpc-central": 100.0, "nmpc-local": 100.0, "primary": 0.0}
    for key, value in change.items():
        case, name = key.split("__")
        if name == "dv":
            dv[case] = value
        elif name == "sc":
            m[case]["events"] = [{"sc_return_time": value}]
            m[case]["sc_return_time_mean_s"] = value
        elif name == "ratio":
            m[case]["sharing_ratio"] = {"SGa/SGb": value}
        else:
            m[case][name] = value
    return {k: SimpleNamespace(metrics=v, result=SimpleNamespace(u=np.array([dv[k]]), t_s=0.05))
            for k, v in m.items()}


RULES = [
    ("voltage MAPE at the samples, primary", {"primary__voltage_mape_pct": 1.4}),
    ("voltage MAPE at the samples, CS-I", {"nmpc-central__voltage_mape_pct": 0.03}),
    ("voltage MAPE at the samples, CS-II", {"nmpc-local__voltage_mape_pct": 0.03}),
    ("max abs(δV)", {"nmpc-local__dv": 151.0}),
    ("SC back below 0.05 MW after an event, CS-I", {"nmpc-central__sc": 0.2}),
    ("SC back below 0.05 MW, droop less CS-I", {"primary__sc": 1.0}),
    ("unit power settling, droop ÷ CS-I", {"primary__power_settling_time_mean_s": 0.75}),
    ("steady-state SGa/SGb, CS-I", {"nmpc-central__ratio": 2.2, "nmpc-local__ratio": 2.0}),
    ("steady-state SGa/SGb, CS-II", {"nmpc-local__ratio": 2.5}),
    ("operating-cost saving, CS-II vs CS-I", {"nmpc-local__operating_cost": 90.0}),
]


@pytest.mark.parametrize(("quantity", "change"), RULES)
def test_each_rule_agrees_on_one_side_and_not_on_the_other(quantity, change):
    from shipgrid.studies.reproduce import paper_rows

    def verdict(runs):
        row = next(r for r in paper_rows(runs, []) if r.quantity.startswith(quantity))
        return row.agrees

    assert verdict(_runs()) is True
    assert verdict(_runs(**change)) is False
