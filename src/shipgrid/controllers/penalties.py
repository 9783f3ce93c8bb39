"""The stage terms of the optimal control problem (docs/nmpc.md §2–§3), row by row.

The tracking cost, the soft rows of the voltage band, the current ratings and the units'
physical limits (power, ramp, state of charge), their slacks and the weights of the exact L1
penalty that keeps each soft row exact whenever it can be held.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..plant.grid import SOC_TAPER, UnitKind
from ..plant.model import GridModel
from .allocation import Mode
from .settings import NMPCSettings


def soft_rows(model: GridModel, v_band: float, x: ca.SX, slack: ca.SX) -> list[ca.SX]:
    """The soft bounds of one stage as rows g ≤ 0 (paper eq. 4d, docs/nmpc.md §3).

    The rows are::

        ±(V_b − V_ref) − β V_ref − s^V ≤ 0,   I_k − I_hi,k − s^I ≤ 0,   I_lo,k − I_k − s^I ≤ 0

    for every live bus b (the one bus Vo of a grid without buses) and the finite current
    bounds only (a unit without a rating has no row).
    """
    v_ref = model.grid.V_ref
    cur = x[model.current_slice]
    lo, hi = model.current_limits
    rows = []
    for b in np.flatnonzero(model.bus_live):
        dv = x[int(b)] - v_ref
        rows += [dv - v_band * v_ref - slack[0], -dv - v_band * v_ref - slack[0]]
    rows += [cur[int(k)] - float(hi[k]) - slack[1] for k in np.flatnonzero(np.isfinite(hi))]
    rows += [float(lo[k]) - cur[int(k)] - slack[1] for k in np.flatnonzero(np.isfinite(lo))]
    return rows


def tracking_cost(model: GridModel, x: ca.SX) -> ca.SX:
    """The tracking term of one stage, Σ_b w_b (V_b − V_ref)², over the live buses.

    w_b is the bus's ``weight``; (Vo − V_ref)² on a grid without buses.
    """
    v_ref = model.grid.V_ref
    if not model.grid.is_network:
        return (x[0] - v_ref) ** 2
    return sum((bus.weight * (x[b] - v_ref) ** 2 for b, bus in enumerate(model.grid.buses)
                if model.bus_live[b]), ca.SX(0))


def _power_rated(model: GridModel) -> bool:
    return any(np.isfinite(u.P_max) for u in model.grid.units)


def limit_slacks(model: GridModel, ramp_rows: bool) -> int:
    """Slacks per stage.

    s^V, s^I, then s^P if a unit has a power rating, s^R with ramp rows and s^E if a unit has
    a state of charge.
    """
    return 2 + _power_rated(model) + ramp_rows + bool(model.soc_units)


def ramped_columns(model: GridModel, mode: Mode) -> tuple[int, ...]:
    """Indices into x of the currents whose ramp limits the problem carries.

    Those of the ramp-limited generators in local mode, none in central mode.

    A central δV moves every unit together, so it cannot hold a generator back while
    storage takes a load step; soft ramp rows would only make it sag the bus to slow
    the generators down (on ``paper-limits``, 0–8 s, the voltage MAPE rose from 0.87 %
    to 1.68 % and the supercapacitors were drained). Central control leaves the ramp
    to the plant's limiter.
    """
    if mode is Mode.CENTRAL:
        return ()
    o = model.current_slice.start
    return tuple(o + k for k, unit in enumerate(model.grid.ordered_units)
                 if np.isfinite(unit.ramp_max))


def plan_slacks(s: FloatArray) -> tuple[float, float]:
    """The largest slack of a plan: of the voltage band (V) and of the units' limits (A).

    ``s`` holds each stage's slacks in a row (shape ``(N, n_slack)``), in the order of
    :func:`limit_slacks`: s^V (the band, V) first, then the limits' (A): the current and
    power ratings, ramps and state-of-charge windows. 0 for a kind the problem has none of.
    """
    return float(max(0.0, s[:, 0].max())), float(max(0.0, s[:, 1:].max(initial=0.0)))


def slack_weights(settings: NMPCSettings, n: int) -> list[float]:
    """Weights of the ``n`` slacks of one stage, in the order of :func:`limit_slacks`.

    ``limit_weight`` (per A) for the current ratings s^I, ``slack_weight`` for the others (the
    band, per V; the power ratings, ramps and SOC windows, in A).

    The priorities of an exact penalty: a current rating that the load makes impossible
    to hold must not be bought with the band, nor with the tracking of V_ref (a sag of
    1 V moves some 40 A onto the supercapacitors of the paper ship for a while, worth
    40·limit_weight against 2·Q·ΔV of tracking), while the power ratings, ramps and SOC
    windows, which the plant's converters enforce and storage can meet, stay exact.
    """
    return [settings.slack_weight, settings.limit_weight] + [settings.slack_weight] * (n - 2)


def limit_rows(model: GridModel, t_s: float, x: ca.SX, ramped: tuple[int, ...],
               previous: ca.SX, x_end: ca.SX, slack: ca.SX) -> list[ca.SX]:
    """The soft rows g ≤ 0 of the units' physical limits in one stage (docs/nmpc.md §3).

    Each is in amperes so that one slack weight serves them all:

    - power rating at x_j: (Vo I_k − P_max,k)/V_ref − s^P ≤ 0, and for storage also
      (−P_max,k − Vo I_k)/V_ref − s^P ≤ 0 (a generator's I ≥ 0 row is in :func:`soft_rows`);
    - ramp rate of a generator from the previous sample, at the plant's scale r/V_ref
      (:meth:`GridModel.plant_rhs`): ±(I_k,j − I_k,j−1) − r_k t_s/V_ref − s^R ≤ 0 for the
      currents x[c], c in ``ramped``, with I_k,j−1 from ``previous`` (in the same order). The
      plan keeps the sampled ramp; within an interval the plant's limiter
      clips the fast swings that a piecewise-constant δV cannot follow;
    - state of charge at x_{j+1}, within the window where the plant does not derate,
      [SOC_min + τ, SOC_max − τ]: (SOC_min + τ − SOC) E_max/(V_ref t_s) − s^E ≤ 0 and
      (SOC − SOC_max + τ) E_max/(V_ref t_s) − s^E ≤ 0 (a violation reads as the mean
      current over one sample that it amounts to).
    """
    grid = model.grid
    v_ref = grid.V_ref
    rows: list[ca.SX] = []
    powered = _power_rated(model)
    s_p = slack[2] if powered else slack[0]  # (only read when there is a power row)
    s_r = slack[2 + powered] if ramped else slack[0]  # (only read when there are ramp rows)
    o = model.current_slice.start
    for k, unit in enumerate(grid.ordered_units):
        col = o + k
        if np.isfinite(unit.P_max):
            power = x[model.unit_bus[k]] * x[col]
            rows.append((power - unit.P_max) / v_ref - s_p)
            if unit.kind is not UnitKind.GENERATOR:
                rows.append((-unit.P_max - power) / v_ref - s_p)
        if col in ramped:
            step = x[col] - previous[ramped.index(col)]
            allowed = unit.ramp_max * t_s / v_ref
            rows += [step - allowed - s_r, -step - allowed - s_r]
    s_e = slack[2 + powered + bool(ramped)] if model.soc_units else slack[0]  # (SOC rows only)
    for i, unit in enumerate(model.soc_units):
        soc = x_end[model.soc_slice][i]
        scale = unit.E_max / (v_ref * t_s)
        rows += [(unit.soc_min + SOC_TAPER - soc) * scale - s_e,
                 (soc - unit.soc_max + SOC_TAPER) * scale - s_e]
    return rows
