"""Estimation in the measurement step (shipgrid.estimation, shipgrid.loop.measurement): the
filter's interval map against the NMPC's own Radau map solved by Newton's method, the
detectability test, the refusals, the scenario tables, and the EKF in the loop against the
plant's truth."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from shipgrid.controllers.collocation import RadauCollocation
from shipgrid.controllers.factory import make_controller
from shipgrid.errors import ConfigError
from shipgrid.estimation.build import make_observer, steady_offsets
from shipgrid.estimation.ekf import ExtendedKalmanFilter
from shipgrid.estimation.model import AugmentedModel
from shipgrid.estimation.settings import EstimationSettings
from shipgrid.loop.measurement import Measurement, MeasurementSettings, Observer
from shipgrid.loop.plan import RunPlan
from shipgrid.plant.model import GridModel
from shipgrid.plant.paper import paper_grid, paper_limits_grid
from shipgrid.plant.profiles import LoadProfile
from shipgrid.plant.signals import Constant
from shipgrid.plant.uncertainty import UncertaintySettings
from shipgrid.results import SimulationResult
from shipgrid.scenario import Scenario, paper_scenario
from shipgrid.settings import ControllerKind, SimulationSettings
from shipgrid.simulate import close_loop

T_S = 0.05
UNITS = ("Vo*", "I_SG*", "I_B*", "I_SC*")
"""The bus voltage and the unit currents: what the issue's goal measures."""


def _point(grid):
    model = GridModel(grid)
    d0 = np.array([18e6, 0.0])
    return model, model.operating_point(d0), d0


@pytest.mark.parametrize("grid", [paper_grid, paper_limits_grid], ids=["paper", "limits"])
def test_the_interval_map_is_the_nmpcs_radau_map(grid) -> None:
    """F(x, u, d) by the fixed-point iteration equals the collocation equations of the NMPC
    solved by CasADi's Newton rootfinder (its abstol 1e-6), off the operating point and
    with a state of charge: to 1e-6 V and A, 1e-9 in SOC."""
    model, x0, d0 = _point(grid())
    aug = AugmentedModel(model, T_S, tuple(range(model.nx)))
    u = np.linspace(-40.0, 60.0, model.nu)
    ours = np.asarray(aug.interval(x0, u, 1.3 * d0)).ravel()
    theirs = np.asarray(RadauCollocation(model, T_S).step_function()(x0, u, 1.3 * d0)).ravel()
    soc = model.soc_slice
    np.testing.assert_allclose(np.delete(ours, range(model.nx)[soc]),
                               np.delete(theirs, range(model.nx)[soc]), rtol=0, atol=1e-6)
    np.testing.assert_allclose(ours[soc], theirs[soc], rtol=0, atol=1e-9)


def test_detectability_names_what_no_signal_sees() -> None:
    """On the paper's ship the bus voltage and the unit currents see every state and
    disturbance; on the limits grid a state of charge, which acts back on nothing, is
    undetectable unless measured, and the refusal names it in one line."""
    model, x0, d0 = _point(paper_grid())
    rows = MeasurementSettings(signals=UNITS).rows(model.state_names)
    assert AugmentedModel(model, T_S, rows).undetectable(x0, np.zeros(model.nu), d0) is None
    model, x0, d0 = _point(paper_limits_grid())
    rows = MeasurementSettings(signals=UNITS).rows(model.state_names)
    with pytest.raises(ConfigError, match=r"SOC_\w+ is undetectable") as err:
        make_observer(EstimationSettings(estimator="ekf"), model, T_S, rows, x0, d0)
    assert "\n" not in str(err.value)


def test_measurement_settings_and_their_refusals() -> None:
    """Patterns pick states in state order; one that matches none, an empty list and a
    reduced measurement without an estimator are refused naming the field; so are a bad
    delay for an estimator, and an estimator whose delay is not the measurement's."""
    names = GridModel(paper_grid()).state_names
    assert MeasurementSettings().rows(names) == tuple(range(len(names)))
    assert MeasurementSettings(signals=("I_SG*", "Vo")).rows(names) == (0, 1, 2)
    with pytest.raises(ConfigError, match=r"measurement.signals\[1\] = 'I_X\*' matches no"):
        MeasurementSettings(signals=("Vo", "I_X*")).rows(names)
    with pytest.raises(ConfigError, match="measurement.signals must be a non-empty list"):
        MeasurementSettings(signals=())
    plan = RunPlan.build(paper_grid(), LoadProfile(cpl=(Constant(value_W=18e6),)),
                         SimulationSettings(t_final=0.1, t_s=T_S))
    controller = make_controller(ControllerKind.PRIMARY, plan.model, paper_scenario().nmpc, T_S)
    with pytest.raises(ConfigError, match="Vc_SCa, Vc_SCb not measured.*estimation.estimator"):
        close_loop(plan, controller, measurement=Measurement(rows=(0, 1, 2, 3, 4, 5, 6)))
    model, x0, d0 = _point(paper_grid())
    for bad in (-1, 1.5):
        with pytest.raises(ConfigError, match="measurement.delay") as err:
            make_observer(EstimationSettings(estimator="ekf"), model, T_S, (0,), x0, d0,
                          delay=bad)
        assert "\n" not in str(err.value)
    ekf = ExtendedKalmanFilter(AugmentedModel(model, T_S, tuple(range(model.nx))),
                               EstimationSettings(estimator="ekf"), x0, d0, compiled=False,
                               delay=1)
    with pytest.raises(ConfigError, match="measurement.delay = 2, but the estimator ekf "
                                          "assumes 1"):
        close_loop(plan, controller, measurement=Measurement(delay=2), observer=ekf)


def test_the_tables_round_trip() -> None:
    sc = replace(paper_scenario(), measurement=MeasurementSettings(signals=UNITS, delay=0),
                 estimation=EstimationSettings(estimator="ekf", q_load=1e5, window=30))
    back = Scenario.from_dict(sc.to_dict())
    assert back.measurement == sc.measurement and back.estimation == sc.estimation
    assert Scenario.from_dict(sc.to_dict("eng")).estimation == sc.estimation
    with pytest.raises(ConfigError, match="estimation.estimator"):
        EstimationSettings(estimator="ukf")


def model_error_case(delay: int = 0) -> tuple[GridModel, RunPlan, tuple[int, ...],
                                             Callable[[Observer | None], SimulationResult]]:
    """CS-I on a constant 18 MW load for 4 s, its model's R, L, C 10 % off: the model it
    believes, the plan, the measured rows (bus voltage and unit currents) and the closed
    loop under an observer (None: the full state measured, no estimator), the measurements
    ``delay`` samples late."""
    grid = paper_grid()
    believed = GridModel(UncertaintySettings(model_error_pct=10.0).controller_grid(grid))
    plan = RunPlan.build(grid, LoadProfile(cpl=(Constant(value_W=18e6),)),
                         SimulationSettings(t_final=4.0, t_s=T_S))
    rows = tuple(MeasurementSettings(signals=UNITS).rows(plan.model.state_names))

    def run(observer: Observer | None) -> SimulationResult:
        controller = make_controller(ControllerKind.NMPC_CENTRAL, believed,
                                     paper_scenario().nmpc, T_S)
        return close_loop(plan, controller, observer=observer,
                          measurement=Measurement(rows=None if observer is None else rows,
                                                  delay=delay))

    return believed, plan, rows, run


def test_the_ekf_removes_the_offset_of_a_model_error() -> None:
    """CS-I on a constant 18 MW load for 4 s, its model's R, L, C 10 % off, the bus voltage
    and unit currents measured without noise (the full state without the estimator).
    Without the estimator the bus settles several
    volts off V_ref (5 V measured); with it, below 0.5 V (the issue's goal). The filter's Vo
    tracks the plant's truth to 0.5 V after the first second (its disturbances converge
    from their prior). The load it estimates tends to the analytic steady state of its
    model: every unit current (V_ref + δV − Vo)/R' is the plant's over 1.1, so the load
    the model's bus balance needs is Vo Σ I / 1.1 = 18 MW / 1.1 = 16.36 MW (within 0.5 %
    at 4 s, still converging by ~0.1 %); the biases take the currents' difference."""
    believed, plan, rows, run = model_error_case()
    grid = plan.grid
    ekf = ExtendedKalmanFilter(AugmentedModel(believed, T_S, rows),
                               EstimationSettings(estimator="ekf"), plan.x0,
                               plan.profile.loads(0.0, grid), compiled=False)
    with_ekf, without = run(ekf), run(None)
    assert abs(steady_offsets(without, [])[0]) > 3.0
    assert abs(steady_offsets(with_ekf, [])[0]) < 0.5
    late = plan.t[:-1] >= 1.0
    vo_hat = np.asarray(ekf.states)[:, 0]
    assert np.max(np.abs(vo_hat[late] - with_ekf.x[:-1, 0][late])) < 0.5
    load = np.asarray(ekf.loads)[:, 0] + np.asarray(ekf.disturbances)[:, 0]
    assert load[-1] == pytest.approx(18e6 / 1.1, rel=5e-3)
    assert not ekf.innovation_test()["diverged"]
