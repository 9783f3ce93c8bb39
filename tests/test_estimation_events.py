"""The estimator across plant events (shipgrid.estimation.base.Estimator.follow): the
estimate and covariance carried by name onto the new topology, a split ship estimated on
its islands against the plant's truth, a tripped unit's frozen state held, and a loss of
detectability after an event reported."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import shipgrid as sg
from shipgrid.estimation.base import carried
from shipgrid.estimation.model import AugmentedModel
from shipgrid.estimation.settings import EstimationSettings
from shipgrid.loop.measurement import MeasurementSettings
from shipgrid.plant.events import Event
from shipgrid.plant.model import GridModel
from shipgrid.plant.paper import paper_grid
from shipgrid.scenario import paper_scenario
from shipgrid.settings import SimulationSettings

T_S = 0.05


def test_the_estimate_is_carried_by_name_onto_the_new_topology() -> None:
    """From the paper's ship measuring Vo and I_SG* onto the ship after SGa's trip measuring
    Vo and every unit current: every state and disturbance of both keeps its estimate and
    its covariance with every other; the biases of I_B*, I_SC*, new, take their prior
    (uncorrelated); I_SGa, which the trip holds at zero, is 0 without variance. The
    expected values are looked up name by name here."""
    model = GridModel(paper_grid())
    old = AugmentedModel(model, T_S, MeasurementSettings(signals=("Vo", "I_SG*")).rows(
        model.state_names))
    new = AugmentedModel(model.disconnected("SGa"), T_S, MeasurementSettings(
        signals=("Vo", "I_*")).rows(model.state_names))
    trip = new.names.index("I_SGa")
    assert new.known == (trip,) and old.known == ()
    rng = np.random.default_rng(1)
    z = rng.normal(size=old.nz)
    root = rng.normal(size=(old.nz, old.nz))
    p = root @ root.T
    z0, p0 = rng.normal(size=new.nz), rng.uniform(1.0, 2.0, new.nz)
    z_new, p_new = carried(old, new, z, p, z0, p0)
    for j, a in enumerate(new.names):
        if j == trip:
            assert z_new[j] == 0.0 and not p_new[j].any() and not p_new[:, j].any()
            continue
        if a not in old.names:
            assert a.startswith(("bias of I_B", "bias of I_SC"))
            assert z_new[j] == z0[j] and p_new[j, j] == p0[j]
            assert np.count_nonzero(p_new[j]) == 1
            continue
        i = old.names.index(a)
        assert z_new[j] == z[i]
        for jj, b in enumerate(new.names):
            if b in old.names and jj != trip:
                assert p_new[j, jj] == p[i, old.names.index(b)]


def _split(estimator: str) -> sg.Scenario:
    sc = sg.load_scenario("two-zone").with_controller("nmpc-central")
    return replace(sc, simulation=replace(sc.simulation, t_final=3.0),
                   events=tuple(Event(kind="breaker", time=1.0, line=line, closed=False)
                                for line in ("XT1", "XT2")),
                   measurement=MeasurementSettings(signals=("Vo_*", "I_PGM*", "I_B*", "I_SC*")),
                   estimation=EstimationSettings(estimator=estimator))


@pytest.mark.slow
@pytest.mark.parametrize("estimator", ["ekf", "mhe"])
def test_a_ship_split_at_its_cross_ties_is_estimated_on_its_islands(estimator: str) -> None:
    """The two-zone ship under CS-I, its cross-ties opened at 1 s (the controller and the
    estimator told at 1.05 s), the bus voltages and unit currents measured exactly, the
    models the plant's. The run completes; from 2 s on (the estimator re-formed on the two
    islands) every bus voltage and V_C is within 0.1 V of the plant's, every unit current
    within 1 A, the longitudinal lines' currents (no signal measures them) within 25 A, and
    the open cross-ties' are zero (the topology holds them) to 1e-6 A. Measured (both
    estimators): 0.029 V, 0.27 A, 12.8 A, 0. An estimator left on the ring instead is 4 V,
    19–39 A and 1.6 kA (cross-ties) off there and diverges. Nothing becomes undetectable."""
    run = sg.run_scenario(_split(estimator))
    assert run.result.complete, run.result.message
    assert not any("estimator" in reason for reason in run.status_reasons), run.status_reasons
    est = run.metrics["estimation"]
    assert est["undetectable"] == [] and not est["innovation"]["diverged"]
    result, record = run.result, run.estimates
    n = record.samples(result)
    late = result.t[:n] >= 2.0
    err = np.abs(record.states[:n] - result.x[:n])[late]
    names = result.model.state_names
    bound = {"Vo_": 0.1, "Vc_": 0.1, "I_PGM": 1.0, "I_B": 1.0, "I_SC": 1.0, "I_LP": 25.0,
             "I_LS": 25.0, "I_XT": 1e-6}
    for i, name in enumerate(names):
        limit = next(v for k, v in bound.items() if name.startswith(k))
        assert err[:, i].max() < limit, (name, err[:, i].max())


def test_a_tripped_supercapacitors_frozen_voltage_is_held_not_lost() -> None:
    """The paper's ship under droop, the bus voltage and unit currents measured, SCa tripped
    at 0.5 s: its V_C, frozen with its current held at zero, acts on nothing and no signal
    sees it. That is not a loss of detectability (the controller's model has SCa off too):
    the run is not degraded for it, nothing is recorded undetectable, and the estimate of
    V_C stays where it was at the trip (to 1 mV; its process noise is the known states')
    while the plant's stays at its value there, so the two agree after the trip as well as
    before it (to 0.5 V, the filter's error on V_C at the trip)."""
    sc = replace(paper_scenario(), simulation=SimulationSettings(t_final=1.0),
                 events=(Event(kind="trip", time=0.5, unit="SCa"),),
                 measurement=MeasurementSettings(signals=("Vo*", "I_SG*", "I_B*", "I_SC*")),
                 estimation=EstimationSettings(estimator="ekf"))
    run = sg.run_scenario(sc)
    assert run.result.complete
    assert run.metrics["estimation"]["undetectable"] == []
    assert not any("undetectable" in r for r in run.status_reasons), run.status_reasons
    result, record = run.result, run.estimates
    n = record.samples(result)
    i = result.model.state_names.index("Vc_SCa")
    after = result.t[:n] >= 0.6
    held = record.states[:n, i][after]
    assert np.ptp(held) < 1e-3, np.ptp(held)
    assert np.abs(held - result.x[:n, i][after]).max() < 0.5


def test_a_loss_of_detectability_after_an_event_degrades_the_run(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The reporting of a loss, the test itself made to fail after the event: no built-in
    ship with a choice of signals detectable at t = 0 loses detectability at a trip once
    the frozen states are left out (every trip of `paper` and `two-zone` with 2–6 of their
    signals measured, searched), so the loss is injected. SCa tripped at 0.5 s: the run
    completes, degraded, its reason naming the trip and the state; the summary records
    it."""
    real = AugmentedModel.undetectable

    def after_the_trip(aug: AugmentedModel, x, u, d):  # type: ignore[no-untyped-def]
        if not aug.model.unit_connected.all():
            return "P_load"
        return real(aug, x, u, d)

    monkeypatch.setattr(AugmentedModel, "undetectable", after_the_trip)
    sc = replace(paper_scenario(), simulation=SimulationSettings(t_final=1.0),
                 events=(Event(kind="trip", time=0.5, unit="SCa"),),
                 measurement=MeasurementSettings(signals=("Vo*", "I_SG*", "I_B*", "I_SC*")),
                 estimation=EstimationSettings(estimator="ekf"))
    run = sg.run_scenario(sc)
    assert run.result.complete and run.status.value == "degraded"
    assert run.metrics["estimation"]["undetectable"] == [
        {"t": 0.55, "event": {"kind": "trip", "time": 0.5, "unit": "SCa"},
         "undetectable": "P_load"}]
    assert any(r.startswith("after the trip of SCa at t = 0.500 s (told at t = 0.550 s) "
                            "P_load is undetectable") for r in run.status_reasons)
