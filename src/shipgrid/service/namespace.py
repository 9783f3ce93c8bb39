"""The service's address space, derived from the model, and the check of a measurement.

The measurement variables are the model's states
(:attr:`~shipgrid.plant.model.GridModel.state_names`: ``Vo``, ``I_<unit>``, ``Vc_<sc>``,
``SOC_<unit>``, and on a network model ``Vo_<bus>``, ``I_<line>``) followed by the loads
``P_CPL``, ``P_PPL`` (on a network ``P_CPL_<bus>``, ``P_PPL_<bus>`` of every bus); the
set-points are its inputs (:attr:`~shipgrid.plant.model.GridModel.input_names`:
``dV_<unit>``). Nothing here names a particular state: a model with more buses gets more
variables. docs/opcua.md describes the whole namespace.

Every measurement is checked before it can reach the solver (:meth:`Namespace.check`): its
type and length, every value finite and inside the physical range of its kind (the bounds
below, by the name's prefix), the time finite and not negative, and the sequence number
rising. A rejected one raises :class:`Rejected` with the reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from asyncua import ua

from ..arrays import FloatArray
from ..plant.model import GridModel

URI = "urn:shipgrid:nmpc-service"
"""The namespace URI of the service's nodes."""

OBJECT = "ShipgridController"
"""Browse name of the service's object under Objects."""

LOAD_KINDS = ("P_CPL", "P_PPL")
"""The load measurements after the states (W): of the one bus, or ``P_CPL_<bus>``,
``P_PPL_<bus>`` of every bus of a network."""


def load_names(model: GridModel) -> tuple[str, ...]:
    """The names of the load measurements of ``model``, in the order of its loads d."""
    if not model.grid.is_network:
        return LOAD_KINDS
    return tuple(f"{k}_{b}" for b in model.grid.bus_names for k in LOAD_KINDS)

VOLTAGE_FACTOR = 2.0
"""A voltage measurement beyond this multiple of V_ref (either sign) is out of range; a bus
voltage (``Vo``, ``V_<bus>``) must also be positive."""

CURRENT_FACTOR = 2.0
"""A current beyond this multiple of V_ref / R_min (twice the short-circuit current of the
stiffest branch) is out of range."""

LOAD_FACTOR = 2.0
"""A load beyond this multiple of the grid's maximum transferable power (at the largest δV)
is out of range; a load must not be negative."""

POSITIVE = ("Vo",)
"""Measurements whose range is open at its lower end, 0: the single bus's voltage (a bus of a
network reads 0 while it is dead)."""

SOC_MARGIN = 0.01
"""A state of charge may lie this far outside [0, 1]."""

MAX_VALUES = 4096
"""The longest measurement array looked at: a longer one is refused unread."""


def node_id(name: str, idx: int) -> ua.NodeId:
    """The node id ``ns=<idx>;s=<name>`` of one of the service's nodes (docs/opcua.md)."""
    return ua.NodeId(ua.String(name), ua.Int16(idx))


MAX_TIME_S = 1e9
"""Largest sample time accepted (s, about 30 years): far beyond it a sample's t + t_s rounds
to t in floating point and the controller's schedule would have intervals of no length."""


class Rejected(ValueError):
    """A measurement refused before it reached the solver; the message says why.

    Parameters
    ----------
    message
        Why.
    code
        The OPC UA status code the call is answered with (its name).
    """

    def __init__(self, message: str, code: str = "BadInvalidArgument") -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class Namespace:
    """The measurement and set-point variables of one model, with their bounds.

    Parameters
    ----------
    measurements
        Names of the measurement array's entries, in order: the measured states (in state
        order), then the loads.
    setpoints
        Names of the set-point array's entries (one δV per resistive unit).
    lower, upper
        The physical range of every measurement (same order).
    """

    measurements: tuple[str, ...]
    setpoints: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]

    @classmethod
    def of(cls, model: GridModel, dv_max: float, rows: Sequence[int] | None = None
           ) -> Namespace:
        """The namespace of ``model`` for restoration signals of at most ``dv_max`` (V).

        ``rows``: the measured states (``[measurement] signals``,
        :meth:`~shipgrid.loop.measurement.MeasurementSettings.rows`); None, every state.
        """
        g = model.grid
        v_ref = g.V_ref
        i_max = CURRENT_FACTOR * v_ref / min(u.R for u in g.units)
        p_max = LOAD_FACTOR * model.max_transferable_power(dv_max)
        states = model.state_names if rows is None else [model.state_names[i] for i in rows]
        names = (*states, *load_names(model))
        lo, hi = zip(*(_bounds(n, v_ref, i_max, p_max) for n in names), strict=True)
        return cls(names, tuple(model.input_names), tuple(lo), tuple(hi))

    @property
    def n_states(self) -> int:
        """Number of state entries at the head of a measurement."""
        return sum(1 for n in self.measurements if not n.startswith(LOAD_KINDS))

    def check(self, seq: Any, t: Any, values: Any, last_seq: int | None
              ) -> tuple[int, float, FloatArray]:
        """The measurement as (sequence number, time, values), or :class:`Rejected`.

        Parameters
        ----------
        seq
            Its sequence number: an integer ≥ 0, above ``last_seq``.
        t
            Its sample time (s): finite, ≥ 0.
        values
            One number per entry of :attr:`measurements`.
        last_seq
            The sequence number of the last accepted measurement of the session, or None.
        """
        if not _is_int(seq):
            raise Rejected(f"sequence number must be an integer >= 0, got {_show(seq)}",
                           "BadTypeMismatch")
        if seq < 0:
            raise Rejected(f"sequence number must be an integer >= 0, got {_show(seq)}",
                           "BadOutOfRange")
        if last_seq is not None and seq <= last_seq:
            raise Rejected(f"sequence number {seq} does not follow {last_seq}: it must rise",
                           "BadSequenceNumberInvalid")
        return int(seq), self.check_time(t), self.check_values(values, self.measurements)

    @staticmethod
    def check_time(t: Any) -> float:
        """A sample time (s) if it is a number in [0, :data:`MAX_TIME_S`]."""
        if not _is_number(t):
            raise Rejected(f"time must be a number of seconds, got {_show(t)}",
                           "BadTypeMismatch")
        if not math.isfinite(t) or not 0 <= t <= MAX_TIME_S:
            raise Rejected(f"time must be in [0, {MAX_TIME_S:g}] s, got {_show(t)}",
                           "BadOutOfRange")
        return float(t)

    def check_state(self, values: Any) -> FloatArray:
        """A state alone (the ``Start`` method's), checked as :meth:`check` checks values."""
        return self.check_values(values, self.measurements[:self.n_states], "state")

    def check_values(self, values: Any, names: Sequence[str], what: str = "measurement"
                     ) -> FloatArray:
        """``values`` (a ``what``) as an array if they are one finite number in range per name."""
        if not isinstance(values, list | tuple):
            raise Rejected(f"{what} must be an array of {len(names)} numbers, got "
                           f"{type(values).__name__}", "BadTypeMismatch")
        if len(values) != len(names):
            raise Rejected(f"{what} must have {len(names)} entries ({', '.join(names)}), "
                           f"got {len(values) if len(values) <= MAX_VALUES else 'more'}")
        bad = next((i for i, v in enumerate(values) if not _is_number(v)), None)
        if bad is not None:
            raise Rejected(f"{names[bad]} must be a number, got {_show(values[bad])}",
                           "BadTypeMismatch")
        x = np.asarray(values, dtype=float)
        for i, name in enumerate(names):
            if not math.isfinite(x[i]):
                raise Rejected(f"{name} is not finite: {x[i]}", "BadOutOfRange")
            lo, hi = self.lower[i], self.upper[i]
            positive = name in POSITIVE  # (0, hi]: the single bus never reads 0 V
            if not (lo < x[i] if positive else lo <= x[i]) or not x[i] <= hi:
                raise Rejected(f"{name} = {x[i]:.6g} is out of its physical range "
                               f"{'(' if positive else '['}{lo:.6g}, {hi:.6g}]",
                               "BadOutOfRange")
        return x


def _bounds(name: str, v_ref: float, i_max: float, p_max: float) -> tuple[float, float]:
    """The physical range of a measurement, by the kind its name's prefix says."""
    v_max = VOLTAGE_FACTOR * v_ref
    if name.startswith("Vo"):  # the one bus (> 0: POSITIVE), or a network's (0 while dead)
        return 0.0, v_max
    if name.startswith("V"):  # a capacitor's voltage (Vc_<sc>, Vsc_<sc>)
        return -v_max, v_max
    if name.startswith("I_"):
        return -i_max, i_max
    if name.startswith("SOC_"):
        return -SOC_MARGIN, 1.0 + SOC_MARGIN
    if name.startswith("P_"):
        return 0.0, p_max
    return -math.inf, math.inf


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _show(v: Any) -> str:
    """A value for a log line: its type and a short repr, nothing longer than 40 characters."""
    text = repr(v)
    return f"{type(v).__name__} {text[:40]}{'…' if len(text) > 40 else ''}"
