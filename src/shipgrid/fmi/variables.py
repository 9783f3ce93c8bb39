"""The FMU's variables: the names both the export and :class:`~shipgrid.fmi.plant.FmuPlant` use.

The names are the timeseries names of :mod:`shipgrid.results`:

=====================  ======  =========  ====================================================
name                   unit    causality  what
=====================  ======  =========  ====================================================
``Vo`` / ``Vo_<bus>``  V       output     bus voltage (a state)
``I_<line>``           A       output     line current, positive from its ``from`` bus (a state)
``I_<unit>``           A       output     unit current (a state)
``Vc_<sc>``            V       output     supercapacitor droop-capacitor voltage (a state)
``SOC_<unit>``         1       output     state of charge (a state; units with ``E_max``)
``P_<unit>``           W       output     unit power V_b(k)·I_k
``dV_<unit>``          V       input      restoration signal δV of a generator or battery
``P_load_<bus>``       W       input      the load of a bus (P_CPL + P_PPL); on the single bus
                                          ``P_CPL`` and ``P_PPL``
``closed_<line>``      —       input      the line's breaker (Boolean)
``connected_<unit>``   —       input      the unit connected (Boolean; false: tripped)
=====================  ======  =========  ====================================================

A droop event changes a unit's droop gain, the FMU's tunable parameter of the same scenario
path (:func:`gain_signals`: ``grid.units[i].R``, a supercapacitor's ``grid.units[i].C``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..plant.events import Event
from ..plant.model import GridModel


class Role(StrEnum):
    """What a variable is to the plant."""

    STATE = "state"
    POWER = "power"
    INPUT = "input"
    LOAD = "load"
    BREAKER = "breaker"
    CONNECTION = "connection"
    GAIN = "gain"


@dataclass(frozen=True)
class Signal:
    """One variable of the plant's interface.

    Attributes
    ----------
    name
        The timeseries name (:mod:`shipgrid.results`), the FMU variable's by default.
    role
        State, unit power, δV input, load input, breaker or connection input, or droop gain.
    unit
        ``V``, ``A``, ``W``, ``1``, ``Ohm`` or ``F``; ``""`` for a Boolean (a breaker, a
        connection).
    description
        What it is, in a few words.
    """

    name: str
    role: Role
    unit: str
    description: str


def _state_signal(model: GridModel, name: str) -> Signal:
    grid = model.grid
    lines = {ln.name: ln for ln in grid.lines}
    if name in model.bus_state_names:
        bus = name.removeprefix("Vo").removeprefix("_") or "the bus"
        return Signal(name, Role.STATE, "V", f"voltage of {bus}")
    if name.startswith("SOC_"):
        return Signal(name, Role.STATE, "1", f"state of charge of {name[4:]}")
    if name.startswith("Vc_"):
        return Signal(name, Role.STATE, "V", f"droop-capacitor voltage of {name[3:]}")
    what = name[2:]
    if what in lines:
        ln = lines[what]
        return Signal(name, Role.STATE, "A", f"current of line {what}, {ln.src} to {ln.dst}")
    return Signal(name, Role.STATE, "A", f"current of unit {what}")


def signals(model: GridModel) -> tuple[Signal, ...]:
    """Every variable of the plant's interface, in the order of their roles' blocks.

    The states (``model.state_names``), the unit powers, the δV inputs, the load inputs
    (:func:`load_names`), the breakers and the units' connections.
    """
    grid = model.grid
    out = [_state_signal(model, n) for n in model.state_names]
    out += [Signal(f"P_{u.name}", Role.POWER, "W", f"power {u.name} delivers to its bus")
            for u in grid.ordered_units]
    out += [Signal(n, Role.INPUT, "V", f"restoration signal δV of {n[3:]}")
            for n in model.input_names]
    if grid.is_network:
        out += [Signal(n, Role.LOAD, "W", f"load of bus {b} (constant power)")
                for n, b in zip(load_names(model), grid.bus_names, strict=True)]
    else:
        out += [Signal("P_CPL", Role.LOAD, "W", "constant-power load"),
                Signal("P_PPL", Role.LOAD, "W", "pulsed-power load")]
    out += [Signal(f"closed_{ln.name}", Role.BREAKER, "",
                   f"breaker of line {ln.name} closed") for ln in grid.lines]
    out += [Signal(f"connected_{u.name}", Role.CONNECTION, "",
                   f"unit {u.name} connected (false: tripped)") for u in grid.ordered_units]
    return tuple(out)


def gain_signals(model: GridModel) -> tuple[Signal, ...]:
    """The droop gains a droop event sets: each unit's R, each supercapacitor's C.

    Named by their scenario paths, ``grid.units[i].R`` and ``.C`` (``i`` in the scenario's
    order), as the exported FMU's tunable parameters are.
    """
    out = []
    for u in model.grid.units:
        out.append(Signal(_gain(model, u.name, "R"), Role.GAIN, "Ohm",
                          f"droop resistance of {u.name}"))
        if u.C is not None:
            out.append(Signal(_gain(model, u.name, "C"), Role.GAIN, "F",
                              f"droop capacitance of {u.name}"))
    return tuple(out)


def _gain(model: GridModel, unit: str, field: str) -> str:
    """The scenario path of ``unit``'s gain ``field`` (``R`` or ``C``)."""
    return f"grid.units[{[u.name for u in model.grid.units].index(unit)}].{field}"


def droop_gains(model: GridModel, event: Event) -> dict[str, float]:
    """The gains the droop ``event`` sets, by signal name (:func:`gain_signals`): new values."""
    return {_gain(model, event.unit, k): float(v) for k, v in (("R", event.R), ("C", event.C))
            if v is not None}


def load_names(model: GridModel) -> tuple[str, ...]:
    """The load inputs: ``P_load_<bus>`` for each bus, or ``P_CPL``, ``P_PPL`` on one bus."""
    if not model.grid.is_network:
        return ("P_CPL", "P_PPL")
    return tuple(f"P_load_{b}" for b in model.grid.bus_names)


def load_inputs(model: GridModel, d: FloatArray) -> FloatArray:
    """The load inputs from the model's d = [P_CPL,b, P_PPL,b, ...] (W).

    On a network each bus's P_CPL,b + P_PPL,b (the model draws only their sum, docs/model.md
    §11); on the single bus d itself.
    """
    d = np.asarray(d, dtype=float)
    return d[0::2] + d[1::2] if model.grid.is_network else d.copy()


def load_vector(model: GridModel, w: Any) -> Any:
    """The model's d from the load inputs ``w`` (CasADi): [w_b, 0, ...] on a network, else w."""
    if not model.grid.is_network:
        return w
    return ca.vertcat(*[ca.vertcat(w[b], 0.0) for b in range(model.n_buses)])
