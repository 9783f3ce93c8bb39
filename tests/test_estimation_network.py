"""The estimator on a network (``two-zone``): what a ship measures there — its bus voltages
and its units' currents, no line current — is detectable and makes CS-I offset-free; a
choice that leaves a load undetectable is refused before the run, naming it."""

from __future__ import annotations

from dataclasses import replace

import pytest

import shipgrid as sg
from shipgrid.errors import ConfigError
from shipgrid.estimation.settings import EstimationSettings
from shipgrid.loop.measurement import MeasurementSettings
from shipgrid.plant.uncertainty import UncertaintySettings

MEASURED = ("Vo_*", "I_PGM*", "I_B*", "I_SC*")


def _two_zone(t_final: float, signals: tuple[str, ...], estimator: str) -> sg.Scenario:
    sc = sg.load_scenario("two-zone").with_controller("nmpc-central")
    return replace(sc, simulation=replace(sc.simulation, t_final=t_final),
                   uncertainty=UncertaintySettings(model_error_pct=10.0),
                   measurement=MeasurementSettings(signals=signals),
                   estimation=EstimationSettings(estimator=estimator))


@pytest.mark.slow
def test_two_zone_measuring_bus_voltages_and_unit_currents_is_offset_free() -> None:
    """6 s under CS-I with the controller's model 10 % off. Without an estimator (the full
    state measured) the steady offset of the bus voltages is 7.0 V, measured; with the EKF
    on the four bus voltages and the six unit currents, 0.011 V. Asserted: below 0.5 V
    (the issue's bound) and at least 5× less MAPE, both with a wide margin."""
    without = sg.run_scenario(_two_zone(6.0, ("*",), "none"))
    ekf = sg.run_scenario(_two_zone(6.0, MEASURED, "ekf"))
    est = ekf.metrics["estimation"]
    assert est["offset_without_V"] > 3.0  # the offset there is to remove
    assert est["offset_V"] < 0.5
    assert ekf.metrics["voltage_mape_pct"] * 5 < without.metrics["voltage_mape_pct"]
    assert ekf.status.value == "complete", ekf.status_reasons


@pytest.mark.parametrize(("signals", "missing"), [
    (("Vo_Z1P",), r"P_Z\d[PS]"),  # one bus voltage: the other buses' loads are not seen
    (("I_PGM*", "I_B*", "I_SC*"), r"(bias of )?I_\w+"),  # no voltage: no level
])
def test_an_undetectable_choice_of_signals_is_refused_before_the_run(
        signals: tuple[str, ...], missing: str) -> None:
    """Refused in one line naming what cannot be seen (which one the rank test meets first
    depends on the operating point's numbers: the pattern, not the name, is asserted)."""
    with pytest.raises(ConfigError, match=f"measurement.signals: with .* measured, "
                                          f"{missing} is undetectable"):
        sg.run_scenario(_two_zone(0.1, signals, "ekf"))
