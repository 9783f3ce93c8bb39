"""Analysis of a scenario without simulating it (``shipgrid analyze``).

The power flow, the modes and the constant-power stability margin.

At the scenario's t = 0 loads, with every δV = 0 (droop):

1. **Power flow.** The steady state of the electrical equations (docs/model.md §3),
   f(x, 0, d) = 0, solved by Newton's method (CasADi's ``rootfinder``) from a flat start
   (Vo = V_ref, no current). No solution exists beyond the maximum transferable power
   (docs/model.md §7): the bus collapses, and the analysis says so.
2. **Modes.** The eigenvalues λ of A = ∂f/∂x at the operating point; for each, the frequency
   |Im λ|/2π, the damping ratio ζ = −Re λ/|λ| and the states that take part, by the
   participation factors p_ki = |v_ki w_ik| / Σ_k |v_ki w_ik| (right and left eigenvectors
   v_i, w_i, normalised so that w_iᵀ v_i = 1).
3. **Constant-power stability margin.** The loads scaled up together, s·d: a constant-power
   load draws more current as the voltage falls (incremental conductance −P/V²), which
   undamps the bus. The margin is the total load s*·ΣP at which the first eigenvalue
   crosses into the right half-plane (bisection on s to a relative 1e-6), or the maximum
   transferable power if the equilibrium disappears first.

On a network (docs/model.md §11) each island is analysed on its own: its states, its modes,
its loads scaled (the other islands' held), its transferable limit found by bisection on the
power flow's existence. The ship's margin is the total load at which the first island loses
stability, every load scaled up together.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import VoltageCollapseError
from ..plant.model import GridModel
from ..plant.modes import acting_states, island_states, least_stable
from ..scenario import Scenario

MARGIN_RTOL = 1e-6
"""Relative tolerance of the load scale factor found by bisection."""

PARTICIPANTS = 3
"""States named per mode: those with the largest participation factors."""


@dataclass(frozen=True)
class Mode:
    """One eigenvalue of the linearised plant, with what it means."""

    eigenvalue: complex
    participation: dict[str, float]

    @property
    def frequency_hz(self) -> float:
        """|Im λ| / 2π (Hz); 0 for a real mode."""
        return abs(self.eigenvalue.imag) / (2 * math.pi)

    @property
    def damping_ratio(self) -> float:
        """ζ = −Re λ / |λ| (1 for a stable real mode, negative if unstable; NaN for λ = 0)."""
        mag = abs(self.eigenvalue)
        return -self.eigenvalue.real / mag if mag > 0 else math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"eigenvalue": [self.eigenvalue.real, self.eigenvalue.imag],
                "frequency_Hz": self.frequency_hz, "damping_ratio": self.damping_ratio,
                "states": self.participation}


def power_flow(model: GridModel, d: np.ndarray) -> np.ndarray:
    """The droop operating point (δV = 0) at the bus loads ``d`` (W), by Newton's method.

    :meth:`~shipgrid.plant.model.GridModel.operating_point`; on a single bus the load beyond
    the maximum transferable power is reported with that limit.

    Raises
    ------
    VoltageCollapseError
        If there is no operating point (the loads beyond what the grid can transfer), or
        Newton's method does not converge.
    """
    d = np.asarray(d, float)
    if not model.grid.is_network:
        load = float(d.sum())
        p_max = model.max_transferable_power(0.0)
        if load > p_max:
            raise VoltageCollapseError(
                f"power flow: a load of {load / 1e6:.3f} MW exceeds the maximum transferable "
                f"power {p_max / 1e6:.3f} MW: no operating point exists (voltage collapse)")
    return model.operating_point(d)


def modes(model: GridModel, x: np.ndarray, d: np.ndarray,
          states: list[int] | None = None) -> list[Mode]:
    """The modes at operating point ``x``, least damped first.

    Among modes of equal damping (the real ones), the slowest first. With ``states``, those
    of the submatrix of A on those states (one island's: islands do not couple); in either
    case of the states that act on the others (:func:`acting_states`).
    """
    a = model.linearize(x, np.zeros(model.nu), d)[0]
    keep = acting_states(a, list(range(model.nx)) if states is None else states)
    lam, right = np.linalg.eig(a[np.ix_(keep, keep)])
    left = np.linalg.inv(right)  # rows: left eigenvectors with w_i v_i = 1
    names = [model.state_names[k] for k in keep]
    out = []
    for i, value in enumerate(lam):
        if value.imag < -1e-9:
            continue  # one of each complex pair
        p = np.abs(right[:, i] * left[i, :])
        p = p / p.sum() if p.sum() > 0 else p
        top = np.argsort(-p)[:PARTICIPANTS]
        out.append(Mode(complex(value), {names[k]: float(p[k]) for k in top if p[k] > 0}))
    # a mode at λ = 0 (its damping undefined) counts as the least damped
    return sorted(out, key=lambda m: (-math.inf if math.isnan(m.damping_ratio)
                                      else m.damping_ratio, -m.frequency_hz,
                                      -m.eigenvalue.real))


def _island_loads(model: GridModel, island: int) -> np.ndarray:
    """True at the entries of the bus loads d (P_CPL, P_PPL per bus) on ``island``."""
    return np.repeat([b in model.islands[island] for b in range(model.n_buses)], 2)


def load_pattern(model: GridModel, d: np.ndarray, island: int) -> tuple[np.ndarray, float]:
    """How the island's load grows, per W of its total, and its total at t = 0 (W).

    Its own t = 0 loads in proportion (those of the other islands at zero: islands do not
    couple), or, where they add up to nothing, an equal constant-power load on each of its
    buses.
    """
    mask = _island_loads(model, island)
    own = np.where(mask, d, 0.0)
    total = float(own.sum())
    if total > 0:
        return own / total, total
    cpl = (mask & (np.arange(model.nd) % 2 == 0)).astype(float)
    return cpl / cpl.sum(), total


def _max_real(model: GridModel, d: np.ndarray, states: list[int]) -> float:
    """Largest real part of the island's eigenvalues at the operating point of ``d``."""
    u = np.zeros(model.nu)
    return least_stable(model, power_flow(model, d), u, d, states).real


def _bisect(ok: Callable[[float], bool], lo: float, hi: float) -> tuple[float, float]:
    """Bisection: (a, b) with ok(a) true, ok(b) false and b − a ≤ MARGIN_RTOL·b.

    From ok(lo) true and ok(hi) false.
    """
    while hi - lo > MARGIN_RTOL * hi:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def transferable_power(model: GridModel, d: np.ndarray, island: int) -> float:
    """The largest load of the island (W, grown by :func:`load_pattern`) with an operating point.

    On a single bus the closed form of docs/model.md §7; on a network by bisection on the
    power flow's existence (to a relative :data:`MARGIN_RTOL`) below the island's upper
    bound, its lines lossless (:meth:`GridModel.max_transferable_power`).
    """
    if not model.grid.is_network:
        return model.max_transferable_power(0.0)
    pattern, _ = load_pattern(model, d, island)

    def exists(p: float) -> bool:
        try:
            power_flow(model, p * pattern)
        except VoltageCollapseError:
            return False
        return True

    bound = model.max_transferable_power(0.0, island)  # the island's lines lossless
    return _bisect(exists, 0.0, bound * (1 + 1e-9))[0]


def stability_margin(model: GridModel, d: np.ndarray, island: int = 0) -> dict[str, Any]:
    """The constant-power stability margin of one island, its loads ``d`` (W) grown.

    The island's load P grows as :func:`load_pattern` says; stability is that of the states
    that act on the others (:func:`acting_states`).

    Returns
    -------
    dict
        ``cpl_stability_margin_W`` (the island's total load at which stability is lost, or
        the transferable limit), ``scale`` (that load over the island's t = 0 load; None
        when that is zero), ``limited_by`` (``"stability"`` or ``"transferable power"``)
        and ``max_transferable_power_W`` (the island's load at the transferable limit).
    """
    d = np.asarray(d, float)
    pattern, base = load_pattern(model, d, island)
    states = island_states(model, island)
    p_max = transferable_power(model, d, island)

    def stable(p: float) -> bool:
        return _max_real(model, p * pattern, states) < 0

    def result(p: float, limited_by: str) -> dict[str, Any]:
        return {"cpl_stability_margin_W": p, "scale": p / base if base > 0 else None,
                "limited_by": limited_by, "max_transferable_power_W": p_max}

    if base > 0 and not stable(base):
        return result(_bisect(stable, 0.0, base)[1] if stable(0.0) else 0.0, "stability")
    edge = p_max * (1 - 1e-9)  # just inside the limit, where the equilibrium still exists
    if stable(edge):
        return result(p_max, "transferable power")
    return result(_bisect(stable, base, edge)[1], "stability")


def _rating_notes(model: GridModel, x: np.ndarray, island: int) -> list[str]:
    """The units of the island whose rating the operating point exceeds.

    The power flow is that of the droop equations; the plant's limiter would hold such a
    unit at its rating, and the ship at another point.
    """
    out = []
    for k, unit in enumerate(model.grid.ordered_units):
        if model.unit_bus[k] not in model.islands[island] or not model.unit_connected[k]:
            continue
        i = float(x[model.current_slice][k])
        p = i * float(x[model.unit_bus[k]])
        if abs(i) > unit.I_max or abs(p) > unit.P_max:
            rating = (f"{unit.I_max:.0f} A" if abs(i) > unit.I_max
                      else f"{unit.P_max / 1e6:.3f} MW")
            out.append(f"{unit.name} carries {i:.0f} A ({p / 1e6:.3f} MW) at this point, "
                       f"above its rating {rating}: the plant's limiter holds it there, so "
                       f"the ship settles elsewhere; these figures are of the droop "
                       f"equations without limits")
    return out


def analyze(scenario: Scenario) -> dict[str, Any]:
    """Power flow, modes and stability margin of ``scenario`` at its t = 0 loads.

    The content of ``analysis.json``: ``scenario``, ``islands`` (per island its buses, units,
    load, whether it collapsed, the power flow, the modes, whether it is stable, the margin,
    ``notes``) and ``cpl_stability_margin_W`` (the ship's: the total constant-power load of
    its live islands at which the first loses stability, all loads scaled up together; None
    if one collapsed or none carries a load) and ``config`` (the scenario analysed, every
    ``--set`` applied, as in ``summary.json``). Each island is solved on its own (islands do
    not couple): one that collapses leaves the others' figures.
    """
    grid = scenario.grid
    model = GridModel(grid)
    d = scenario.profile.loads(0.0, grid)
    names = grid.bus_names
    units = grid.ordered_units
    islands: list[dict[str, Any]] = []
    out: dict[str, Any] = {"scenario": scenario.name, "islands": islands,
                           "cpl_stability_margin_W": None}
    for i, buses in enumerate(model.islands):
        members = [units[k].name for k, b in enumerate(model.unit_bus) if b in buses]
        own = np.where(_island_loads(model, i), d, 0.0)
        island: dict[str, Any] = {"buses": [names[b] for b in buses], "units": members,
                                  "load_W": float(own.sum())}
        islands.append(island)
        if not model.live_islands[i]:
            island.update(collapsed=False, live=False,
                          message="no generator or battery on this island")
            continue
        try:
            x = power_flow(model, own)
        except VoltageCollapseError as err:
            island.update(collapsed=True, live=True, message=str(err))
            continue
        states = island_states(model, i)
        found = modes(model, x, own, states)
        island.update(
            collapsed=False, live=True,
            power_flow={model.state_names[k]: float(x[k]) for k in states},
            modes=[m.to_dict() for m in found],
            stable=bool(all(m.eigenvalue.real < 0 for m in found)),
            **stability_margin(model, d, i), notes=_rating_notes(model, x, i))
    if all(not isl["collapsed"] for isl in islands):
        out["cpl_stability_margin_W"] = _ship_margin(islands)
    out["config"] = scenario.to_dict()
    return out


def _ship_margin(islands: list[dict[str, Any]]) -> float | None:
    """The total load of the live islands at which the first loses stability.

    Or reaches its transferable limit, if that comes first; every island's t = 0 load
    scaled up together (an island without load is never the first). None if no live
    island carries a load.
    """
    live = [isl for isl in islands if isl["live"] and isl["scale"] is not None]
    if not live:
        return None
    return float(min(isl["scale"] for isl in live) * sum(isl["load_W"] for isl in live))


def analysis_lines(res: dict[str, Any], modes_shown: int = 4) -> list[str]:
    """A short table of :func:`analyze`'s result, for the console and ``analysis.md``."""
    lines = [f"# Analysis of scenario `{res['scenario']}` (t = 0 loads, droop)", ""]
    for i, isl in enumerate(res["islands"]):
        n = len(isl["units"])
        lines.append(f"## Island {i + 1}: {', '.join(isl['buses'])} "
                     f"({n} unit{'' if n == 1 else 's'}, load {isl['load_W'] / 1e6:.3f} MW)")
        if isl["collapsed"] or not isl["live"]:
            word = "Collapsed" if isl["collapsed"] else "Dead"
            lines += ["", f"{word}: {isl['message']}", ""]
            continue
        pf = isl["power_flow"]
        volts = ", ".join(f"{k} = {v:.1f} V" for k, v in pf.items() if k.startswith("Vo"))
        times = (f"{isl['scale']:.3f} × the load" if isl["scale"] is not None
                 else "the t = 0 load is zero: an equal constant-power load on each bus")
        lines += ["", f"- bus voltage {volts}; "
                      f"{'stable' if isl['stable'] else 'UNSTABLE'}",
                  f"- constant-power stability margin: {isl['cpl_stability_margin_W'] / 1e6:.3f}"
                  f" MW of total load ({times}, "
                  f"{(isl['cpl_stability_margin_W'] - isl['load_W']) / 1e6:.3f} MW above the "
                  f"t = 0 load; limited by {isl['limited_by']})",
                  f"- maximum transferable power: "
                  f"{isl['max_transferable_power_W'] / 1e6:.3f} MW",
                  *(f"- note: {note}" for note in isl["notes"]), "",
                  f"The {min(modes_shown, len(isl['modes']))} least-damped of its "
                  f"{len(isl['modes'])} modes (all in analysis.json):", "",
                  "| mode | eigenvalue (1/s) | frequency (Hz) | damping ratio | states |",
                  "|---|---|---|---|---|"]
        for k, m in enumerate(isl["modes"][:modes_shown]):
            re_, im_ = m["eigenvalue"]
            who = ", ".join(f"{n} {p:.2f}" for n, p in m["states"].items())
            lines.append(f"| {k + 1} | {re_:.2f} ± {abs(im_):.2f}j | {m['frequency_Hz']:.1f} |"
                         f" {m['damping_ratio']:.3f} | {who} |")
        lines.append("")
    return lines
