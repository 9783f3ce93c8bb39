"""An FMU as the closed loop's plant: :class:`FmuPlant`, by the protocol of shipgrid.loop.plant.

Any FMI 2.0 or 3.0 co-simulation FMU with the plant's variables
(:mod:`~shipgrid.fmi.variables`, by their timeseries names or by a ``mapping``) takes the
place of shipgrid's own plant: the exported one, or one's own detailed model of the ship
under shipgrid's controllers. FMPy loads and calls it (``fmpy.fmi2.FMU2Slave``, or
``fmpy.fmi3.FMU3Slave`` behind the same calls, :class:`_Slave3`).

Over a segment [a, a + h] the plant holds δV and sets the loads d0 + ḋ·(t − a) at every
point of the output grid (with their rate ḋ as the inputs' derivative where the FMU
interpolates inputs, ``canInterpolateInputs``; else the mean load of each interval), steps
to each grid time by ``fmi2DoStep`` and reads the outputs there. The quadratures of the
segment (∫Σψ_k I_k² dt, the net power, each unit's energy) are the trapezoidal rule over
the outputs at the grid points, so their resolution is the output grid's (the continuous
envelope's step, :mod:`shipgrid.envelope`); dV_b/dt for the envelope is the controller's
model's (:meth:`~shipgrid.plant.model.GridModel.plant_rhs`) at the FMU's outputs.
"""

from __future__ import annotations

import functools
import shutil
import tempfile
import weakref
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..config_check import number
from ..envelope import envelope_step
from ..errors import ConfigError, SolverError
from ..loop.plan import RunPlan
from ..loop.plant import Segment
from ..plant.events import Event, EventKind, after
from ..plant.model import GridModel
from ..scenario import Scenario
from .variables import Role, Signal, droop_gains, gain_signals, load_inputs, signals

PLATFORM = "linux64"
"""The binaries FmuPlant loads (FMPy's name for FMI 2's linux64 and FMI 3's x86_64-linux)."""

VERSIONS = ("2.0", "3.0")
"""The FMI versions FmuPlant runs."""


def read_fmu(path: str | Path) -> Any:
    """The model description of the FMI 2.0 or 3.0 co-simulation FMU at ``path``, checked.

    Raises
    ------
    ConfigError
        One line naming what is wrong: no such file, not a zip file, no modelDescription.xml
        or one FMPy's validation refuses, another FMI version, no co-simulation interface
        (model exchange only), no binary for linux64.
    """
    import fmpy  # imported where it is used: `import shipgrid` does not load it
    p = Path(path)
    where = f"fmu {p}"
    if not p.is_file():
        raise ConfigError(f"{where}: no such file")
    if not zipfile.is_zipfile(p):
        raise ConfigError(f"{where}: not an FMU (not a zip file)")
    with zipfile.ZipFile(p) as zf:
        if "modelDescription.xml" not in zf.namelist():
            raise ConfigError(f"{where}: not an FMU (no modelDescription.xml)")
        xml = zf.read("modelDescription.xml")
    try:
        version = ET.fromstring(xml).get("fmiVersion")
    except ET.ParseError as err:
        raise ConfigError(f"{where}: modelDescription.xml is not XML ({err})") from None
    if version not in VERSIONS:
        raise ConfigError(f"{where}: FMI {version}; FmuPlant runs FMI 2.0 and 3.0 "
                          f"co-simulation FMUs")
    try:
        md = fmpy.read_model_description(str(p), validate=True)
    except Exception as err:  # FMPy raises bare exceptions for a broken description
        raise ConfigError(f"{where}: modelDescription.xml is not valid "
                          f"({' '.join(str(err).split())[:200]})") from None
    if md.coSimulation is None:
        raise ConfigError(f"{where}: model exchange only; FmuPlant needs a co-simulation FMU "
                          f"(one with its own integrator)")
    if PLATFORM not in fmpy.supported_platforms(str(p)):
        raise ConfigError(f"{where}: no binary for {PLATFORM} (binaries/{PLATFORM}/"
                          f"{md.coSimulation.modelIdentifier}.so)")
    return md


def _needs(model: GridModel, events: Sequence[Event]) -> dict[str, Event]:
    """Each event signal the events need, with the first event that sets it.

    A trip's ``connected_<unit>``, a droop event's gains
    (:func:`~shipgrid.fmi.variables.droop_gains`).
    """
    out: dict[str, Event] = {}
    for e in sorted(events, key=lambda e: e.time):
        names = ([f"connected_{e.unit}"] if e.kind is EventKind.TRIP
                 else list(droop_gains(model, e)) if e.kind is EventKind.DROOP else [])
        for name in names:
            out.setdefault(name, e)
    return out


def _kind_ok(s: Signal, v: Any, real: str) -> tuple[bool, str]:
    """Whether FMU variable ``v`` can be signal ``s``, and what it must be."""
    if s.role is Role.GAIN:  # set while stepping: a tunable parameter, or an input
        ok = v.type == real and (v.causality == "input" or (
            v.causality == "parameter" and v.variability == "tunable"))
        return ok, f"a tunable parameter or an input {real}"
    causality = "output" if s.role in (Role.STATE, Role.POWER) else "input"
    kind = "Boolean" if s.role in (Role.BREAKER, Role.CONNECTION) else real
    return v.causality == causality and v.type == kind, f"a {causality} {kind}"


def resolve(md: Any, model: GridModel, mapping: Mapping[str, str] | None = None,
            where: str = "fmu", events: Sequence[Event] = ()) -> dict[str, Any]:
    """Each signal of ``model`` (:func:`~shipgrid.fmi.variables.signals`) → its FMU variable.

    The connections ``connected_<unit>`` only of the units ``events`` trip, and the gains
    (:func:`~shipgrid.fmi.variables.gain_signals`) only those its droop events set: an FMU
    without them (exported by an older shipgrid, or another's) runs a scenario without such
    events. ``mapping`` renames signals (timeseries name → FMU variable name); the others go
    by their own names.

    Raises
    ------
    ConfigError
        Naming the first signal whose variable is missing, of the wrong causality, type or
        variability, or in another unit (and the event that needs it), or a mapping entry
        for no signal.
    """
    mapping = dict(mapping or {})
    sigs = signals(model) + gain_signals(model)
    unknown = sorted(set(mapping) - {s.name for s in sigs})
    if unknown:
        raise ConfigError(f"{where}: mapping names {', '.join(map(repr, unknown))}, no signal "
                          f"of this plant (its signals: {', '.join(s.name for s in sigs)})")
    needs = _needs(model, events)
    by_name = {v.name: v for v in md.modelVariables}
    real = "Float64" if md.fmiVersion == "3.0" else "Real"
    out = {}
    for s in sigs:
        if s.role in (Role.CONNECTION, Role.GAIN) and s.name not in needs:
            continue
        name = mapping.get(s.name, s.name)
        v = by_name.get(name)
        what = f"{s.description} ({s.name})"
        if s.name in needs:
            e = needs[s.name]
            what += f", which the {e.kind.value} event at t = {e.time:g} s sets"
        if v is None:
            raise ConfigError(f"{where}: no variable {name!r} for the {what}; map it with "
                              f"mapping={{{s.name!r}: '<its name in the FMU>'}}")
        ok, expected = _kind_ok(s, v, real)
        if not ok:
            raise ConfigError(f"{where}: variable {name!r} ({what}) is a {v.causality} "
                              f"{v.type} ({v.variability}), expected {expected}")
        if s.unit and (v.unit or "") != s.unit:
            raise ConfigError(f"{where}: variable {name!r} ({what}) has unit "
                              f"{v.unit or 'none'!r}, expected {s.unit!r}")
        out[s.name] = v
    return out


def check_fmu(fmu: str | Path, model: GridModel, events: Sequence[Event], t_s: float,
              mapping: Mapping[str, str] | None = None, step: float | None = None
              ) -> tuple[Any, dict[str, Any], float | None]:
    """Check the FMU at ``fmu`` as the plant of ``model``, from its description only.

    Parameters
    ----------
    fmu
        The FMU file.
    model, events, t_s
        The run's model (its signals), events (what a trip or droop event sets must be
        there) and sampling time (the largest ``step``).
    mapping, step
        As :class:`FmuPlant` takes them.

    Returns
    -------
    tuple
        The model description (:func:`read_fmu`), the variable of each signal
        (:func:`resolve`) and the communication step checked.

    Raises
    ------
    ConfigError
        One line naming what is wrong (:func:`read_fmu`, :func:`resolve`, a bad ``step``).
    """
    path = Path(fmu)
    if step is not None:
        step = number(step, "plant.step", minimum=0.0, strict=True, maximum=t_s, unit="s")
    md = read_fmu(path)
    return md, resolve(md, model, mapping, f"fmu {path}", events), step


class _Rate:
    """dV_b/dt of every bus by ``model``'s plant_rhs at columns of (x, u, d) (RateFunction)."""

    def __init__(self, model: GridModel) -> None:
        x, u, d = (ca.SX.sym(n, k) for n, k in (("x", model.nx), ("u", model.nu),
                                                 ("d", model.nd)))
        self._f = ca.Function("vo_rate", [x, u, d], [model.plant_rhs(x, u, d)[model.bus_slice]])
        self._one_bus = model.n_buses == 1
        self._maps: dict[int, ca.Function] = {}

    def __call__(self, x: FloatArray, u: FloatArray, d: FloatArray) -> FloatArray:
        m = x.shape[1]
        if m not in self._maps:
            self._maps[m] = self._f.map(m)
        out = np.asarray(self._maps[m](x, u, d))
        return out.reshape(-1) if self._one_bus else out


class _Slave3:
    """FMPy's FMU3Slave behind the FMI 2 calls FmuPlant makes.

    setReal/getReal are setFloat64/getFloat64, the start time of setupExperiment is given at
    enterInitializationMode, and a doStep that asks to terminate is an error.
    """

    def __init__(self, md: Any, folder: str) -> None:
        from fmpy.fmi3 import FMU3Slave

        self._fmu = FMU3Slave(guid=md.instantiationToken, unzipDirectory=folder,
                              modelIdentifier=md.coSimulation.modelIdentifier,
                              instanceName="shipgrid")
        self._start = 0.0

    @property
    def component(self) -> Any:
        return getattr(self._fmu, "component", None)

    def instantiate(self) -> None:
        self._fmu.instantiate()

    def setupExperiment(self, startTime: float = 0.0) -> None:
        self._start = startTime

    def enterInitializationMode(self) -> None:
        self._fmu.enterInitializationMode(startTime=self._start)

    def exitInitializationMode(self) -> None:
        self._fmu.exitInitializationMode()

    def setReal(self, vr: list[int], values: list[float]) -> None:
        self._fmu.setFloat64(vr, values)

    def getReal(self, vr: list[int]) -> list[float]:
        return list(self._fmu.getFloat64(vr))

    def setBoolean(self, vr: list[int], values: list[bool]) -> None:
        self._fmu.setBoolean(vr, values)

    def doStep(self, currentCommunicationPoint: float,
               communicationStepSize: float) -> None:
        _, stop, _, _ = self._fmu.doStep(currentCommunicationPoint, communicationStepSize)
        if stop:
            raise RuntimeError("fmi3DoStep asked to terminate the simulation")

    def reset(self) -> None:
        self._fmu.reset()

    def terminate(self) -> None:
        self._fmu.terminate()

    def freeInstance(self) -> None:
        self._fmu.freeInstance()


def fmu_slave(md: Any, folder: str) -> Any:
    """FMPy's co-simulation slave of the FMU of description ``md`` extracted in ``folder``.

    FMI 2: ``FMU2Slave``; FMI 3: ``FMU3Slave`` behind the same calls (:class:`_Slave3`).
    """
    if md.fmiVersion == "3.0":
        return _Slave3(md, folder)
    from fmpy.fmi2 import FMU2Slave

    return FMU2Slave(guid=md.guid, unzipDirectory=folder,
                     modelIdentifier=md.coSimulation.modelIdentifier, instanceName="shipgrid")


class FmuPlant:
    """A co-simulation FMU as the plant of ``plan``, by the protocol of shipgrid.loop.plant.

    Parameters
    ----------
    fmu
        The FMU file (FMI 2.0 or 3.0, co-simulation, a binary for Linux on x86-64).
    plan
        The run's plan: its model names the signals, its x0 is the initial state (set into
        the FMU where its state outputs can be set before initialisation, ``initial`` exact
        or approx; else the FMU starts from its own), its breakers at t = 0 are set.
    mapping
        FMU variable names by signal name where they differ (``{"Vo": "bus.v"}``).
    step
        The communication step (s): the FMU is stepped, and its outputs read, this far apart,
        so the run's continuous figures have this resolution. None: the grid the bus's
        fastest mode needs (:func:`~shipgrid.envelope.envelope_step` at x0), as for
        shipgrid's own plant.

    Raises
    ------
    ConfigError
        If the FMU is not one FmuPlant runs (:func:`read_fmu`), or lacks a variable the
        plan needs (an event's included) or has it in another unit (:func:`resolve`).
    """

    def __init__(self, fmu: str | Path, plan: RunPlan,
                 mapping: Mapping[str, str] | None = None, step: float | None = None) -> None:
        import fmpy

        self._path = Path(fmu)
        model = plan.model
        md, self._vars, self._step = check_fmu(self._path, model, plan.events, plan.t_s,
                                               mapping, step)
        self._native_step = envelope_step(model.eigenvalues(
            plan.x0, np.zeros(model.nu), plan.profile.loads(0.0, plan.grid)), plan.t_s)
        sigs = signals(model)
        vr = {name: v.valueReference for name, v in self._vars.items()}
        self._x_vr = [vr[n] for n in model.state_names]
        self._p_vr = [vr[s.name] for s in sigs if s.role is Role.POWER]
        self._u_vr = [vr[n] for n in model.input_names]
        self._w_vr = [vr[s.name] for s in sigs if s.role is Role.LOAD]
        self._b_vr = [vr[f"closed_{ln.name}"] for ln in model.grid.lines]
        self._k_vr = {k: vr[f"connected_{u.name}"] for k, u in enumerate(model.grid.ordered_units)
                      if f"connected_{u.name}" in vr}
        self._interpolates = bool(md.coSimulation.canInterpolateInputs)
        self._md = md
        self._dir = tempfile.mkdtemp(prefix="shipgrid-fmuplant-")
        try:
            fmpy.extract(str(self._path), self._dir)
            self._fmu = fmu_slave(md, self._dir)
        except Exception as err:  # a broken archive or binary
            shutil.rmtree(self._dir, ignore_errors=True)
            raise ConfigError(f"fmu {self._path}: cannot load its binary ({err})") from None
        weakref.finalize(self, _close, self._fmu, self._dir)
        self._model = model
        self._t = 0.0
        self._steps = 0
        self._rates: dict[GridModel, _Rate] = {}
        try:
            self._fmu.instantiate()
            self._fmu.setupExperiment(startTime=0.0)
            self._fmu.enterInitializationMode()
            if all(self._vars[n].initial in ("exact", "approx") for n in model.state_names):
                self._fmu.setReal(self._x_vr, [float(v) for v in plan.x0])
            self._fmu.setReal(self._w_vr, [float(v) for v in load_inputs(
                model, plan.profile.loads(0.0, plan.grid))])
            self._set_switches(model)
            self._fmu.exitInitializationMode()
        except Exception as err:  # FMPy's FMICallException, or the FMU's own
            raise ConfigError(f"fmu {self._path}: initialisation failed ({err})") from None
        self._x, self._p = self._read()

    def _set_switches(self, model: GridModel) -> None:
        """The breakers and the connections resolved (those the events trip) of ``model``."""
        vrs = self._b_vr + list(self._k_vr.values())
        values = list(model.line_closed) + [bool(model.unit_connected[k]) for k in self._k_vr]
        if vrs:
            self._fmu.setBoolean(vrs, values)

    def _read(self) -> tuple[FloatArray, FloatArray]:
        """The state and the unit powers, from the FMU's outputs."""
        return (np.array(self._fmu.getReal(self._x_vr)), np.array(self._fmu.getReal(self._p_vr)))

    @property
    def model(self) -> GridModel:
        """The plant's topology now."""
        return self._model

    @property
    def state(self) -> FloatArray:
        """The plant's state now (the FMU's state outputs)."""
        return self._x

    @property
    def output_step(self) -> float | None:
        """The communication step given (s), or None for the loop's own grid."""
        return self._step

    def apply(self, event: Event) -> None:
        """Apply ``event`` to the FMU at the current communication point.

        A breaker event sets ``closed_<line>``, a trip ``connected_<unit>`` (the FMU zeroes
        what they stop at its next step, as ``dead_state`` does here); a droop event sets
        its gains, the tunable parameters, which act from the next step on.

        Raises
        ------
        SolverError
            If the FMU refuses a droop event's value.
        """
        gains = droop_gains(self._model, event) if event.kind is EventKind.DROOP else {}
        self._model = after(self._model, event)
        if gains:
            try:
                self._fmu.setReal([self._vars[n].valueReference for n in gains],
                                  list(gains.values()))
            except Exception as err:  # FMPy's FMICallException: the FMU refused the value
                raise SolverError(f"fmu {self._path}: setting {', '.join(gains)} at the droop "
                                  f"event failed ({err})") from None
            return
        self._set_switches(self._model)
        self._x = self._model.dead_state(self._x)

    def advance(self, u: FloatArray, d0: FloatArray, slope: FloatArray, h: float,
                taus: tuple[float, ...]) -> Segment:
        """Step the FMU to every time a + h·τ of ``taus``; the segment from its outputs.

        Raises
        ------
        SolverError
            If a ``fmi2DoStep`` fails (the FMU's integrator, a collapsed bus).
        """
        model, a = self._model, self._t
        grid = np.array([0.0, *taus])
        n = len(taus)
        xs = np.empty((n + 1, model.nx))
        ps = np.empty((n + 1, len(self._p_vr)))
        xs[0], ps[0] = self._x, self._p
        self._fmu.setReal(self._u_vr, [float(v) for v in u])
        rate = load_inputs(model, slope)
        for i in range(n):
            t0, dt = a + h * grid[i], h * (grid[i + 1] - grid[i])
            at = t0 if self._interpolates else t0 + 0.5 * dt
            self._fmu.setReal(self._w_vr, [float(v) for v in load_inputs(
                model, d0 + slope * (at - a))])
            if self._interpolates:
                self._fmu.setRealInputDerivatives(self._w_vr, [1] * len(self._w_vr),
                                                  [float(v) for v in rate])
            try:
                self._fmu.doStep(currentCommunicationPoint=t0, communicationStepSize=dt)
            except Exception as err:  # FMPy's FMICallException
                raise SolverError(f"fmu {self._path}: doStep at t = {t0:.6f} s failed "
                                  f"({err})") from None
            self._steps += 1
            xs[i + 1], ps[i + 1] = self._read()
        self._t = a + h
        self._x, self._p = xs[-1], ps[-1]
        t = a + h * grid
        loads = d0[None, :] + (t - a)[:, None] * slope[None, :]
        served = loads @ np.repeat(model.bus_live, 2) + np.array(
            [float(model.line_losses(x)) for x in xs])
        psi = model.psi
        cur = xs[:, model.current_slice]
        q = np.column_stack([cur**2 @ psi, ps.sum(axis=1) - served, ps])
        quad = 0.5 * np.diff(t) @ (q[1:] + q[:-1])  # the trapezoidal rule
        if model not in self._rates:
            self._rates[model] = _Rate(model)
        return Segment(states=xs[1:], quadratures=quad, rate=self._rates[model])

    def record(self) -> dict[str, Any]:
        """The FMU, its generator and how many steps it made; how the quadratures are made."""
        return {"method": "fmu", "fmu": self._path.name, "model": self._md.modelName,
                "generation_tool": self._md.generationTool, "do_steps": self._steps,
                "quadratures": "trapezoidal rule on the output grid",
                "output_step_s": self._step if self._step is not None else self._native_step,
                "mode_step_s": self._native_step}


def scenario_plant(scenario: Scenario) -> Callable[[RunPlan], FmuPlant] | None:
    """What builds the plant ``scenario`` names in ``[plant]``: its FMU, or None for its own.

    An FmuPlant of ``plant.fmu`` with the scenario's ``plant.map`` and ``plant.step``, built
    from each run's plan.
    """
    settings = scenario.plant
    if not settings.fmu:
        return None
    return functools.partial(FmuPlant, settings.fmu, mapping=dict(settings.map) or None,
                             step=settings.step)


def check_scenario_plant(scenario: Scenario) -> None:
    """Check the FMU ``scenario`` names in ``[plant]`` (if any), loading nothing.

    :func:`check_fmu` on its description, against the scenario's grid with its breakers at
    t = 0 (the names do not depend on their states), events and sampling time: what a run
    would refuse in one line before it starts, without a second instance of the FMU (its
    binary loads, and initialises, once: when the run builds its plant).

    Raises
    ------
    ConfigError
        As :func:`check_fmu`.
    """
    settings = scenario.plant
    if settings.fmu:
        check_fmu(settings.fmu, GridModel(scenario.grid), scenario.events,
                  scenario.simulation.t_s, dict(settings.map) or None, settings.step)


def _close(fmu: Any, folder: str) -> None:
    """Terminate and free the FMU's instance (if instantiated), remove its extracted files."""
    if getattr(fmu, "component", None) is not None:
        try:
            fmu.terminate()
        except Exception:  # an FMU that failed may refuse terminate; it is freed all the same
            pass
        fmu.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)
