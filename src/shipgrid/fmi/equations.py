"""The plant's equations for the FMU: GridModel.plant_rhs with parameters, breakers and trips.

The right-hand side is :meth:`~shipgrid.plant.model.GridModel.plant_rhs` itself, evaluated
on a copy of the grid whose R, L and C (units, lines, buses), C_eq, V_ref and the units'
limits are CasADi symbols, so that the generated C takes them as parameters (the FMU's
``grid....`` variables, named by their scenario path). The limits are every unit's power
rating ``P_max``, every generator's ramp limit ``ramp_max`` and every storage unit's
``E_max``, ``soc_min`` and ``soc_max`` where it has a state of charge; a unit the scenario
gives no rating or ramp limit has one all the same, at :data:`NO_RATING`, where the plant's
clip never acts (so it can be given one before initialisation). A unit's current rating
``I_max`` is no parameter: the plant does not enforce it (the NMPC does, docs/model.md
§6.2). Each unit's droop resistance R and each supercapacitor's C are *tunable*: a droop
event sets them between communication steps. Two things are added, each reproducing what
:meth:`~shipgrid.plant.model.GridModel.switched`,
:meth:`~shipgrid.plant.model.GridModel.disconnected` and the model's own arithmetic do:

- **Breakers, trips and dead buses**: the model is built with every line closed and every
  unit connected, and takes the topology's activity a ∈ {0, 1}ⁿᵇ⁺ⁿˡ⁺ⁿᵏ
  (:attr:`~shipgrid.plant.topology.Topology.activity`, which the FMU's C computes from its
  breakers ``closed_<line>`` and connections ``connected_<unit>`` as ``Topology`` does):
  the row of each bus, line and unit current (and a supercapacitor's V_C) is multiplied by
  its entry, as ``GridModel`` masks them, and a dead bus's voltage enters shifted by
  1 − a_b (1 V, as ``GridModel.load_current`` shifts it) so that its rows stay finite before
  they are zeroed. The FMU sets what the topology stops to zero when it changes
  (``GridModel.dead_state``: a dead bus's voltage, an open line's or a tripped unit's
  current), so that the right-hand side is exactly the switched model's, dead buses included.
- **Supercapacitor C**: the model holds a supercapacitor's C as a number (its
  dV_Cj/dt = I_j / C_j row); that row is rescaled by C_j⁰ / C_j, the exported value over the
  parameter, which makes it I_j / C_j exactly.

:func:`plant_equations` checks the result against the numeric model at the scenario's
operating point, every breaker closed and every unit connected, then each line opened alone
and each unit tripped alone (dead buses included), before anything is written.
"""

from __future__ import annotations

import copy
import math
import sys
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..errors import ConfigError
from ..plant.grid import Grid, UnitKind
from ..plant.model import GridModel
from .variables import load_inputs, load_vector

CHECK_RTOL = 1e-9
"""How closely the generated right-hand side must equal ``GridModel.plant_rhs`` (relative to
each row's scale, 1 + |f_i|): rounding only."""

NO_RATING = sys.float_info.max
"""The value of a rating or ramp limit the scenario does not give (the largest double,
1.7976931348623157e308): the clip it sets never acts, as without one. The scenario's "none"
is ``inf``; FMI's ``xs:double`` admits ``INF`` as a start value, but many importers do not
read it, so the FMU's start values are finite; an ``inf`` set through the FMI API is kept
as this value (at inf the clip's Jacobian would be NaN)."""


@dataclass(frozen=True)
class Parameter:
    """One tunable parameter of the FMU.

    Attributes
    ----------
    name
        Its scenario path (``grid.units[0].R``, as ``--set`` writes it).
    unit
        ``Ohm``, ``H``, ``F``, ``V``, ``W``, ``W/s``, ``J`` or ``1``.
    description
        What it is.
    value
        The scenario's value (:data:`NO_RATING` for a rating it does not give), the FMU's
        start value.
    minimum
        The least value it takes, itself excluded where ``strict``.
    strict
        Whether ``minimum`` itself is refused.
    tunable
        Whether it may be set between communication steps (a unit's R, a supercapacitor's
        C: the droop gains a droop event changes); the others are fixed at initialisation.
    maximum
        The largest value it takes: None for any finite value, ``inf`` for a rating (which
        may be infinite: none), else a bound (1 for a state-of-charge bound).
    """

    name: str
    unit: str
    description: str
    value: float
    minimum: float = 0.0
    strict: bool = True
    maximum: float | None = None
    tunable: bool = False

    @property
    def rule(self) -> str:
        """What its value must be, as the FMU's error message says it."""
        low = f"{'>' if self.strict else '>='} {self.minimum:g}"
        if self.maximum is None:
            return f"finite and {low}"
        if self.maximum == math.inf:
            return f"{low} (inf or {NO_RATING:.17g}: none)"
        return f"{low} and <= {self.maximum:g}"


@dataclass(frozen=True)
class SocWindow:
    """A state of charge and its tunable bounds: soc_min + 2·SOC_TAPER < soc_max, SOC within.

    Attributes
    ----------
    state
        The index of ``SOC_<unit>`` in the state.
    low, high
        The indices of its ``soc_min`` and ``soc_max`` among the parameters.
    """

    state: int
    low: int
    high: int


@dataclass(frozen=True)
class PlantEquations:
    """The CasADi functions the FMU's C is generated from.

    Every function takes (x, u, w, a, p): the state, the δV inputs, the load inputs
    (:func:`~shipgrid.fmi.variables.load_names`), the topology's activity
    (:attr:`~shipgrid.plant.topology.Topology.activity`) and the parameters.

    Attributes
    ----------
    model
        The numeric model with every line closed and every unit connected (names,
        dimensions).
    parameters
        The entries of p, in order.
    soc_windows
        Each state of charge with its bounds among the parameters (the FMU checks them).
    rhs
        f(x, u, w, a, p) = dx/dt.
    jacobian
        ∂f/∂x, dense (nx × nx, column-major in C).
    time_derivative
        ∂f/∂t = ∂f/∂u·u̇ + ∂f/∂w·ẇ for input rates (u̇, ẇ), the two extra arguments.
    powers
        The unit powers P_k = V_b(k)·I_k.
    """

    model: GridModel
    parameters: tuple[Parameter, ...]
    soc_windows: tuple[SocWindow, ...]
    rhs: ca.Function
    jacobian: ca.Function
    time_derivative: ca.Function
    powers: ca.Function

    @property
    def functions(self) -> tuple[ca.Function, ...]:
        """The four functions, for code generation."""
        return (self.rhs, self.jacobian, self.time_derivative, self.powers)


def _with(obj: Any, **values: Any) -> Any:
    """A copy of the frozen dataclass ``obj`` with ``values`` set, unvalidated (symbols)."""
    out = copy.copy(obj)
    for key, value in values.items():
        object.__setattr__(out, key, value)
    return out


def _symbolic_grid(grid: Grid) -> tuple[Grid, list[Parameter], list[ca.SX]]:
    """``grid`` with its R, L, C, C_eq, V_ref and limits as symbols; the parameters, symbols.

    The parameters are in this order: each unit's R and L, each line's R and L, each bus's
    C (or C_eq), V_ref, each supercapacitor's C, then each unit's limits (``P_max``, a
    generator's ``ramp_max``, a storage unit's ``E_max``, ``soc_min``, ``soc_max``).
    """
    params: list[Parameter] = []
    syms: list[ca.SX] = []

    def sym(name: str, unit: str, description: str, value: float, **bounds: Any) -> ca.SX:
        params.append(Parameter(name, unit, description, float(value), **bounds))
        syms.append(ca.SX.sym(f"p{len(syms)}"))
        return syms[-1]

    def rating(name: str, unit: str, description: str, value: float) -> ca.SX:
        given = value if math.isfinite(value) else NO_RATING
        return sym(name, unit, description, given, maximum=math.inf)

    units = []
    for i, u in enumerate(grid.units):
        where = f"grid.units[{i}]"
        units.append(_with(u, R=sym(f"{where}.R", "Ohm", f"droop resistance of {u.name}", u.R,
                                    tunable=True),
                           L=sym(f"{where}.L", "H", f"branch inductance of {u.name}", u.L)))
    lines = tuple(_with(ln, R=sym(f"grid.lines[{i}].R", "Ohm", f"resistance of line {ln.name}",
                                  ln.R, strict=False),
                        L=sym(f"grid.lines[{i}].L", "H", f"inductance of line {ln.name}", ln.L))
                  for i, ln in enumerate(grid.lines))
    buses = tuple(_with(b, C=sym(f"grid.buses[{i}].C", "F", f"capacitance of bus {b.name}", b.C))
                  for i, b in enumerate(grid.buses))
    fields: dict[str, Any] = {"lines": lines, "buses": buses}
    if not grid.buses:
        fields["C_eq"] = sym("grid.C_eq", "F", "bus capacitance", grid.C_eq)
    fields["V_ref"] = sym("grid.V_ref", "V", "reference bus voltage", grid.V_ref)
    for i, u in enumerate(grid.units):  # the supercapacitors' C, applied by rescaling
        if u.C is not None:
            sym(f"grid.units[{i}].C", "F", f"droop capacitance of {u.name}", u.C, tunable=True)
    for i, (u, s) in enumerate(zip(grid.units, units, strict=True)):
        where, limits = f"grid.units[{i}]", {}
        limits["P_max"] = rating(f"{where}.P_max", "W", f"power rating of {u.name}", u.P_max)
        if u.kind is UnitKind.GENERATOR:
            limits["ramp_max"] = rating(f"{where}.ramp_max", "W/s",
                                        f"ramp-rate limit of {u.name}'s prime mover", u.ramp_max)
        if u.has_soc:
            limits["E_max"] = sym(f"{where}.E_max", "J", f"energy capacity of {u.name}",
                                  u.E_max)
            for bound in ("soc_min", "soc_max"):
                limits[bound] = sym(f"{where}.{bound}", "1",
                                    f"{bound[4:]}imum state of charge of {u.name} "
                                    f"(a fraction of E_max)", getattr(u, bound),
                                    strict=False, maximum=1.0)
        units[i] = _with(s, **limits)
    fields["units"] = tuple(units)
    return _with(grid, **fields), params, syms


def _soc_windows(model: GridModel, params: list[Parameter]) -> tuple[SocWindow, ...]:
    """Each state of charge of ``model`` with the indices of its bounds in ``params``."""
    index = {p.name: k for k, p in enumerate(params)}
    units = [u.name for u in model.grid.units]
    out = []
    for j, u in enumerate(model.soc_units):
        where = f"grid.units[{units.index(u.name)}]"
        out.append(SocWindow(model.soc_slice.start + j, index[f"{where}.soc_min"],
                             index[f"{where}.soc_max"]))
    return tuple(out)


def plant_equations(grid: Grid, x_check: FloatArray, d_check: FloatArray) -> PlantEquations:
    """The FMU's functions for ``grid``, checked at the state ``x_check`` and loads ``d_check``.

    Raises
    ------
    ConfigError
        If the generated right-hand side differs from ``GridModel.plant_rhs`` (everything
        closed and connected, one line opened or one unit tripped) by more than
        :data:`CHECK_RTOL`: the grid uses the model in a way this export does not reproduce.
    """
    closed = (True,) * len(grid.lines)
    model = GridModel(grid, closed=closed)
    sgrid, params, syms = _symbolic_grid(grid)
    smodel = GridModel(sgrid, closed=closed)
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    w = ca.SX.sym("w", len(load_inputs(model, d_check)))
    nb, moving = model.n_buses, model.current_slice.stop
    a = ca.SX.sym("a", moving)  # the activity: buses, lines, units, as the state's first rows
    p = ca.vertcat(*syms)
    shifted = ca.vertcat(x[:nb] + (1 - a[:nb]), x[nb:])
    f = smodel.plant_rhs(shifted, u, load_vector(model, w))
    rows = [f[i] * a[i] if i < moving else f[i] for i in range(model.nx)]
    sc_params = {prm.name: s for prm, s in zip(params, syms, strict=True)}
    sc_index = [i for i, v in enumerate(grid.units) if v.C is not None]
    for j, row in enumerate(range(model.vc_slice.start, model.vc_slice.stop)):
        unit = grid.supercaps[j]
        i = next(i for i in sc_index if grid.units[i].name == unit.name)
        rows[row] = rows[row] * (float(unit.C or 0.0) / sc_params[f"grid.units[{i}].C"]
                                 * a[model.current_slice.start + model.n_resistive + j])
    f = ca.vertcat(*rows)
    args, names = [x, u, w, a, p], ["x", "u", "w", "a", "p"]
    ud, wd = ca.SX.sym("ud", model.nu), ca.SX.sym("wd", w.numel())
    eqs = PlantEquations(
        model=model, parameters=tuple(params), soc_windows=_soc_windows(model, params),
        rhs=ca.Function("sgfmu_rhs", args, [f], names, ["xdot"]),
        jacobian=ca.Function("sgfmu_jac", args, [ca.densify(ca.jacobian(f, x))], names, ["J"]),
        time_derivative=ca.Function("sgfmu_dfdt", [*args, ud, wd],
                                    [ca.jtimes(f, ca.vertcat(u, w), ca.vertcat(ud, wd))],
                                    [*names, "ud", "wd"], ["ft"]),
        powers=ca.Function("sgfmu_powers", args, [model.unit_powers(x)], names, ["P"]))
    _check(eqs, x_check, d_check)
    return eqs


def _check(eqs: PlantEquations, x: FloatArray, d: FloatArray) -> None:
    """Refuse equations that differ from ``GridModel.plant_rhs`` at (x, δV = 1 V, d).

    On the model as exported, each line opened alone and each unit tripped alone.
    """
    model = eqs.model
    p = np.array([prm.value for prm in eqs.parameters])
    u = np.ones(model.nu)
    w = load_inputs(model, d)
    xs, us, ds = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("d", model.nd)
    cases = [("as exported", model)]
    cases += [(f"line {ln.name} opened", model.switched(ln.name, False))
              for ln in model.grid.lines]
    cases += [(f"unit {v.name} tripped", model.disconnected(v.name))
              for v in model.grid.ordered_units]
    for case, ref in cases:
        xc = ref.dead_state(x)
        want = np.asarray(ca.Function("ref", [xs, us, ds], [ref.plant_rhs(xs, us, ds)])(
            xc, u, d)).ravel()
        got = np.asarray(eqs.rhs(xc, u, w, ref.activity, p)).ravel()
        err = np.abs(got - want) / (1.0 + np.abs(want))
        if not np.all(np.isfinite(got)) or err.max() > CHECK_RTOL:
            worst = model.state_names[int(np.nanargmax(np.where(np.isfinite(err), err,
                                                                np.inf)))]
            raise ConfigError(f"fmu export: the generated equations differ from the model's "
                              f"(row {worst}, {case}): this grid "
                              f"cannot be exported")
