"""The closed loop's parts (shipgrid.loop): the plan, the fault schedule, the plant protocol,
the measurement step and the wall clock, each against what it must do on its own."""

from __future__ import annotations

import os
import signal

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import shipgrid as sg
from shipgrid.controllers.base import Adaptive, ModelBased, Preparing
from shipgrid.controllers.codegen import _book
from shipgrid.controllers.primary import PrimaryControl
from shipgrid.errors import ConfigError
from shipgrid.loop.faults import FaultSchedule
from shipgrid.loop.measurement import Measurement
from shipgrid.loop.plan import RunPlan
from shipgrid.loop.plant import ModelPlant, Plant, Segment
from shipgrid.loop.timing import building, timed
from shipgrid.plant.events import Event, after
from shipgrid.plant.model import GridModel
from shipgrid.plant.paper import paper_grid
from shipgrid.plant.profiles import LoadProfile
from shipgrid.plant.signals import Constant, Pulse
from shipgrid.plant.uncertainty import MeasurementNoise
from shipgrid.results import WallClock
from shipgrid.settings import SimulationSettings
from shipgrid.simulate import close_loop, request_stop, simulate

T_S = 0.05


def _profile() -> LoadProfile:
    return LoadProfile(cpl=(Constant(value_W=18e6),),
                       ppl=(Pulse(start=0.513, duration=0.1, value_W=8e6),))


class RadauPlant:
    """A plant by the Plant protocol, integrated by SciPy's Radau (rtol 1e-10) rather than by
    shipgrid's integrators: the model's right-hand side and the quadratures of the
    protocol (∫Σψ I² dt, ∫(ΣP − P_load) dt, ∫P_k dt) as one augmented ODE."""

    def __init__(self, model: GridModel, x0: np.ndarray) -> None:
        self._model, self._x = model, np.asarray(x0, float)
        self.calls = 0
        self._f = self._build(model)

    @staticmethod
    def _build(model: GridModel) -> ca.Function:
        x, u, d = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("d", model.nd)
        powers = model.unit_powers(x)
        quad = ca.vertcat(ca.dot(ca.DM(model.psi), x[model.current_slice] ** 2),
                          ca.sum1(powers) - ca.sum1(d), powers)
        z = ca.vertcat(model.plant_rhs(x, u, d), quad)
        return ca.Function("f", [x, u, d], [z, ca.jacobian(z, x)])

    @property
    def model(self) -> GridModel:
        return self._model

    @property
    def state(self) -> np.ndarray:
        return self._x

    @property
    def output_step(self) -> None:
        return None

    def apply(self, event: Event) -> None:
        self._model = after(self._model, event)
        self._x = self._model.dead_state(self._x)
        self._f = self._build(self._model)

    def advance(self, u, d0, slope, h, taus) -> Segment:
        self.calls += 1
        nx, nq = self._model.nx, 2 + len(self._model.grid.units)
        def jac(t, z):
            out = np.zeros((nx + nq, nx + nq))
            out[:, :nx] = np.asarray(self._f(z[:nx], u, d0 + slope * t)[1])
            return out

        sol = solve_ivp(lambda t, z: np.asarray(self._f(z[:nx], u, d0 + slope * t)[0]).ravel(),
                        (0.0, h), np.concatenate([self._x, np.zeros(nq)]), method="Radau",
                        rtol=1e-10, atol=1e-8, t_eval=h * np.asarray(taus), jac=jac)
        states = sol.y[:nx].T.copy()
        self._x = states[-1]
        return Segment(states=states, quadratures=sol.y[nx:, -1].copy(), rate=self.rate)

    def rate(self, x, u, d):
        out = np.column_stack([np.asarray(self._f(x[:, j], u[:, j], d[:, j])[0]).ravel()
                               [self._model.bus_slice] for j in range(x.shape[1])])
        return out.reshape(-1) if out.shape[0] == 1 else out

    def record(self) -> dict:
        return {"method": "scipy-radau", "explicit_segments": 0, "cvodes_segments": 0,
                "reason": None}


@pytest.mark.slow
def test_another_plant_takes_the_place_of_shipgrids_own():
    """A plant written by the protocol alone, with another integrator (Radau), closes the same
    loop: every sample state within 1e-4 V / 1e-4 A of shipgrid's own plant (both at tight
    tolerance; 1e-4 is far above their errors, far below any figure), the cost within 1e-6
    relative, and the pulse inside a sample split as for the own plant."""
    plan = RunPlan.build(paper_grid(), _profile(), SimulationSettings(t_final=0.7, t_s=T_S))
    ours = close_loop(plan, PrimaryControl(4))
    plant = RadauPlant(plan.model, plan.x0)
    assert isinstance(plant, Plant)
    theirs = close_loop(plan, PrimaryControl(4), plant=plant)
    assert theirs.complete, theirs.message
    assert theirs.info["plant_integrator"]["method"] == "scipy-radau"
    assert plant.calls == plan.n + 2  # the pulse's two edges fall inside samples
    np.testing.assert_allclose(theirs.x, ours.x, rtol=0, atol=1e-4)
    np.testing.assert_allclose(theirs.cost, ours.cost, rtol=1e-6)
    np.testing.assert_allclose(theirs.envelope.v_min, ours.envelope.v_min, rtol=0, atol=1e-3)


def test_the_plan_is_derived_once_with_sheds_and_breakpoints():
    """The plan folds a shed into the profile, keys the breakpoints inside samples by their
    interval, lists the topologies the events produce and computes x0 only when asked."""
    events = [Event(kind="shed", time=0.2, channel="cpl", value=2e6),
              Event(kind="trip", time=0.33, unit="SGa")]
    plan = RunPlan.build(paper_grid(), _profile(), SimulationSettings(t_final=1.0, t_s=T_S),
                         events)
    assert float(plan.profile.total(0.25)) == pytest.approx(16e6)
    assert plan.inner_breakpoints == {6: (0.33,), 10: (0.513,), 12: (0.613,)}
    assert plan.edges(6) == [pytest.approx(0.3), 0.33, pytest.approx(0.35)]
    assert [e.kind.value for e in plan.events] == ["trip"]
    assert len(plan.topologies) == 1
    assert plan.topologies[0] == after(plan.model, plan.events[0])
    assert "x0" not in plan.__dict__  # not computed until asked
    np.testing.assert_allclose(plan.x0, plan.model.operating_point(plan.profile.loads(
        0.0, plan.grid)))
    assert plan.event_times == (0.2, 0.33, 0.513, pytest.approx(0.613))


def test_a_bad_initial_state_is_refused_naming_what_is_expected():
    with pytest.raises(ConfigError, match="x0 must be 9 finite numbers"):
        RunPlan.build(paper_grid(), _profile(), SimulationSettings(), x0=np.zeros(3))


def test_the_fault_schedule_tells_the_latest_event_heard_of():
    """Detection times out of order (a slow detection of the first fault, a fast one of the
    second): once the second is told, the controller keeps the model with both, and the
    first's later detection does not take it back to the model with the first only."""
    events = [Event(kind="trip", time=1.0, unit="SGa", detection_delay=5.0),
              Event(kind="trip", time=2.0, unit="SGb", detection_delay=0.05)]
    plan = RunPlan.build(paper_grid(), _profile(), SimulationSettings(t_final=10.0, t_s=T_S),
                         events)
    schedule = FaultSchedule(plan, plan.model)
    assert [schedule.told_by(t) for t in (1.5, 2.05, 6.0)] == [0, 2, 2]
    assert schedule.plant_at(0.5) == plan.model
    assert schedule.plant_at(1.0) == plan.topologies[0]
    assert schedule.plant_at(2.5) == plan.topologies[1]
    plant = ModelPlant(plan.model, plan.x0, plan.settings, WallClock())
    schedule.apply_due(1.5, plant)
    assert schedule.notice(1.5) is None
    schedule.apply_due(2.05, plant)
    assert schedule.notice(2.05) is schedule.believed[1]
    assert [f["detected_at"] for f in schedule.faults] == [None, 2.05]
    assert schedule.notice(6.0) is None  # nothing new to hand over
    assert [f["detected_at"] for f in schedule.faults] == [6.0, 2.05]


def test_the_measurement_step_delays_and_adds_seeded_noise():
    x = [np.full(3, float(k)) for k in range(5)]
    late = Measurement(delay=2)
    assert [float(late.observe(v)[0]) for v in x] == [0.0, 0.0, 0.0, 1.0, 2.0]
    noise = MeasurementNoise(std=np.array([1.0, 0.0, 2.0]), seed=7)
    rng = noise.generator()
    noisy = Measurement(noise)
    for v in x:
        np.testing.assert_array_equal(noisy.observe(v), noise.apply(v, rng))
    with pytest.raises(ConfigError, match="measurement.delay"):
        Measurement(delay=-1)


def test_a_delayed_measurement_changes_the_closed_loop_of_a_model_based_controller():
    """A pure wiring check: a two-sample delay reaches the controller (the PI integrates an
    older error), so its inputs differ from the undelayed run's after the first samples."""
    plan = RunPlan.build(paper_grid(), _profile(), SimulationSettings(t_final=1.0, t_s=T_S))
    model = GridModel(paper_grid())
    now = close_loop(plan, sg.PIControl(model, T_S))
    late = close_loop(plan, sg.PIControl(model, T_S), measurement=Measurement(delay=2))
    assert late.complete
    assert not np.allclose(late.u[12:], now.u[12:])


def test_a_compilation_inside_the_build_is_booked_once():
    """The plant's build inside the run's build: its compile second is booked once, under
    compile, never as build or plant time."""
    clock = WallClock()
    with building(clock):
        with timed(clock, "plant"):
            _book(0.5)
    assert clock.compile == pytest.approx(0.5)
    assert clock.plant < 0.01
    assert clock.build < 0.01


def test_a_stop_asked_of_one_run_does_not_stop_the_next():
    request_stop()
    r = simulate(paper_grid(), PrimaryControl(4), _profile(), t_final=0.2, t_s=T_S)
    assert r.complete, r.message


def test_ctrl_c_inside_a_checkpoint_stops_the_run_after_its_step_with_the_record_whole():
    """SIGINT sent while a checkpoint is being taken (Python's own handler installed, as in a
    script): the checkpoint finishes, the loop stops at the end of the next step, and the run
    so far comes back whole, its message saying it was interrupted. (Raised as a
    KeyboardInterrupt at whatever line was running, it could leave the recorder half way
    through a step; the command failed so once, its final files never written.)"""
    plan = RunPlan.build(paper_grid(), _profile(), SimulationSettings(t_final=2.0, t_s=T_S))
    taken: list[int] = []

    def checkpoint(partial: sg.SimulationResult) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        taken.append(len(partial.u))  # reached: the signal did not raise inside it

    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a script
    try:  # (a library imported by another test may have left SIGINT ignored)
        r = close_loop(plan, PrimaryControl(4), checkpoint=checkpoint, checkpoint_every=10)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # given back
    finally:
        signal.signal(signal.SIGINT, before)
    assert taken == [10]
    assert not r.complete and r.message == f"interrupted at t = {11 * T_S:.3f} s"
    assert len(r.u) == 11 and r.x.shape[0] == 12 and len(r.cost) == 11


def test_simulate_takes_settings_fields_by_name_and_refuses_others():
    r = simulate(paper_grid(), PrimaryControl(4), _profile(),
                 SimulationSettings(t_final=0.1, t_s=T_S), integrator="cvodes")
    assert r.info["plant_integrator"]["cvodes_segments"] == 2
    assert r.wall_time.plant > 0
    with pytest.raises(ConfigError, match="'t_end'.*t_final"):
        simulate(paper_grid(), PrimaryControl(4), _profile(), t_end=1.0)


def test_the_capabilities_of_controllers_are_declared_protocols():
    model = GridModel(paper_grid())
    nmpc = sg.NMPC(model, sg.NMPCSettings(), T_S, sg.Mode.CENTRAL)
    assert isinstance(nmpc, Adaptive)
    assert isinstance(nmpc, Preparing)
    assert isinstance(nmpc, ModelBased)
    droop = PrimaryControl(4)
    assert not isinstance(droop, Adaptive)
    assert not isinstance(droop, ModelBased)


def test_the_loop_runs_blas_on_one_thread_and_gives_it_back():
    """Every step of a run sees BLAS on one thread (the controllers' blocks are too small
    for threads to pay, and threads competing on a loaded machine made steps overrun); the
    caller's own setting is back after the run."""
    from threadpoolctl import threadpool_info, threadpool_limits

    seen: list[int] = []

    class Spy(PrimaryControl):
        def step(self, t, x, forecast, memory):
            seen.extend(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")
            return super().step(t, x, forecast, memory)

    with threadpool_limits(limits=2, user_api="blas"):
        simulate(paper_grid(), Spy(4), _profile(), t_final=0.1, t_s=T_S)
        after = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    assert seen
    assert set(seen) == {1}
    assert after == [2] * len(after)
