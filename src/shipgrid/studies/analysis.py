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
from ..scenario import Scenario

MARGIN_RTOL = 1e-6
"""Relative tolerance of the load scale factor found by bisection."""

MAX_SCALE = 1e3
"""Largest load scale searched: a margin beyond it is reported as at least this much."""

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
        """ζ = −Re λ / |λ| (1 for a stable real mode, negative if unstable)."""
        mag = abs(self.eigenvalue)
        return -self.eigenvalue.real / mag if mag > 0 else 1.0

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
    of the submatrix of A on those states (one island's: islands do not couple).
    """
    a = model.linearize(x, np.zeros(model.nu), d)[0]
    keep = list(range(model.nx)) if states is None else states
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
    return sorted(out, key=lambda m: (m.damping_ratio, -m.frequency_hz, -m.eigenvalue.real))


def island_states(model: GridModel, island: int) -> list[int]:
    """The state indices of one island.

    Its buses and lines, its units' currents, their supercapacitor voltages and states of
    charge.
    """
    buses = set(model.islands[island])
    names = model.grid.bus_names
    units = [k for k, b in enumerate(model.unit_bus) if b in buses]
    o = model.current_slice.start
    out = list(buses) + [model.n_buses + i for i, ln in enumerate(model.grid.lines)
                         if names.index(ln.src) in buses and model.line_closed[i]]
    out += [o + k for k in units]
    out += [model.vc_slice.start + k - model.n_resistive for k in units
            if k >= model.n_resistive]
    out += [model.n_electrical + i for i, c in enumerate(model.soc_columns) if c in units]
    return sorted(out)


def _scaled(d: np.ndarray, model: GridModel, island: int, s: float) -> np.ndarray:
    """The loads with those of ``island`` scaled by ``s``."""
    mask = np.repeat([b in model.islands[island] for b in range(model.n_buses)], 2)
    return np.where(mask, d * s, d)


def _max_real(model: GridModel, d: np.ndarray, states: list[int]) -> float:
    """Largest real part of the island's eigenvalues at the operating point of ``d``."""
    x = power_flow(model, d)
    a = model.linearize(x, np.zeros(model.nu), d)[0]
    return float(np.max(np.linalg.eigvals(a[np.ix_(states, states)]).real))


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


def transferable_scale(model: GridModel, d: np.ndarray, island: int) -> float:
    """The largest scale of the island's loads with an operating point.

    On a single bus the closed form of docs/model.md §7; on a network by bisection on the
    power flow's existence (to a relative :data:`MARGIN_RTOL`), at most :data:`MAX_SCALE`.
    """
    base = float(np.sum(_scaled(d, model, island, 1.0) - _scaled(d, model, island, 0.0)))
    if not model.grid.is_network:
        return model.max_transferable_power(0.0) / max(base, 1.0)

    def exists(s: float) -> bool:
        try:
            power_flow(model, _scaled(d, model, island, s))
        except VoltageCollapseError:
            return False
        return True

    return MAX_SCALE if exists(MAX_SCALE) else _bisect(exists, 1.0, MAX_SCALE)[0]


def stability_margin(model: GridModel, d: np.ndarray, island: int = 0) -> dict[str, Any]:
    """The constant-power stability margin of one island, its loads ``d`` (W) scaled up.

    Returns
    -------
    dict
        ``cpl_stability_margin_W`` (the island's total load at which stability is lost, or
        the transferable limit), ``scale`` (that load over the island's load),
        ``limited_by`` (``"stability"`` or ``"transferable power"``) and
        ``max_transferable_power_W`` (the island's load at the transferable limit).
    """
    d = np.asarray(d, float)
    if not np.any(_scaled(d, model, island, 1.0) != _scaled(d, model, island, 0.0)):
        d = np.where(np.repeat([b in model.islands[island] for b in range(model.n_buses)], 2)
                     & (np.arange(model.nd) % 2 == 0), 1.0, d)  # an unloaded island: 1 W a bus
    base = float(np.sum(_scaled(d, model, island, 1.0) - _scaled(d, model, island, 0.0)))
    states = island_states(model, island)
    limit = transferable_scale(model, d, island)
    p_max = limit * base

    def stable(s: float) -> bool:
        return _max_real(model, _scaled(d, model, island, s), states) < 0

    if not stable(1.0):
        hi = _bisect(stable, 0.0, 1.0)[1] if stable(0.0) else 0.0
    else:
        top = min(MAX_SCALE, limit)
        edge = top * (1 - 1e-9) if not model.grid.is_network else top  # the closed form's
        if stable(edge):
            return {"cpl_stability_margin_W": top * base, "scale": top,
                    "limited_by": "transferable power", "max_transferable_power_W": p_max}
        hi = _bisect(stable, 1.0, edge)[1]
    return {"cpl_stability_margin_W": hi * base, "scale": hi, "limited_by": "stability",
            "max_transferable_power_W": p_max}


def analyze(scenario: Scenario) -> dict[str, Any]:
    """Power flow, modes and stability margin of ``scenario`` at its t = 0 loads.

    The content of ``analysis.json``: ``scenario``, ``islands`` (per island its buses, units,
    load, whether it collapsed, the power flow, the modes, whether it is stable, the margin)
    and ``cpl_stability_margin_W`` (the ship's: the total constant-power load at which the
    first island loses stability, all loads scaled up together; None if one collapsed).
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
        island: dict[str, Any] = {"buses": [names[b] for b in buses], "units": members,
                                  "load_W": float(sum(d[2 * b] + d[2 * b + 1] for b in buses))}
        islands.append(island)
        if not model.live_islands[i]:
            island.update(collapsed=False, live=False, message="no generator or battery: dead")
            continue
        try:
            x = power_flow(model, d)
        except VoltageCollapseError as err:
            island.update(collapsed=True, live=True, message=str(err))
            continue
        states = island_states(model, i)
        found = modes(model, x, d, states)
        island.update(
            collapsed=False, live=True,
            power_flow={model.state_names[k]: float(x[k]) for k in states},
            modes=[m.to_dict() for m in found],
            stable=bool(all(m.eigenvalue.real < 0 for m in found)),
            **stability_margin(model, d, i))
    if all(not isl["collapsed"] for isl in islands):
        out["cpl_stability_margin_W"] = _ship_margin(model, d)
    return out


def _ship_margin(model: GridModel, d: np.ndarray) -> float:
    """The total load at which the first island loses stability, all loads scaled up.

    Or at which it reaches its transferable limit, if that comes first.
    """
    if model.n_buses == 1 or len(model.islands) == 1:
        return float(stability_margin(model, d, 0)["cpl_stability_margin_W"])
    scales = [stability_margin(model, d, i)["scale"]
              for i, live in enumerate(model.live_islands) if live]
    return float(min(scales) * np.sum(d))


def analysis_lines(res: dict[str, Any], modes_shown: int = 4) -> list[str]:
    """A short table of :func:`analyze`'s result, for the console and ``analysis.md``."""
    lines = [f"# Analysis of scenario `{res['scenario']}` (t = 0 loads, droop)", ""]
    for i, isl in enumerate(res["islands"]):
        lines.append(f"## Island {i + 1}: {', '.join(isl['buses'])} "
                     f"({len(isl['units'])} units, load {isl['load_W'] / 1e6:.3f} MW)")
        if isl["collapsed"] or not isl["live"]:
            word = "Collapsed" if isl["collapsed"] else "Dead"
            lines += ["", f"**{word}**: {isl['message']}", ""]
            continue
        pf = isl["power_flow"]
        volts = ", ".join(f"{k} = {v:.1f} V" for k, v in pf.items() if k.startswith("Vo"))
        lines += ["", f"- bus voltage {volts}; "
                      f"{'stable' if isl['stable'] else 'UNSTABLE'}",
                  f"- constant-power stability margin: {isl['cpl_stability_margin_W'] / 1e6:.3f}"
                  f" MW ({isl['scale']:.3f} × the load; limited by {isl['limited_by']})",
                  f"- maximum transferable power: "
                  f"{isl['max_transferable_power_W'] / 1e6:.3f} MW", "",
                  "| mode | eigenvalue (1/s) | frequency (Hz) | damping ratio | states |",
                  "|---|---|---|---|---|"]
        for k, m in enumerate(isl["modes"][:modes_shown]):
            re_, im_ = m["eigenvalue"]
            who = ", ".join(f"{n} {p:.2f}" for n, p in m["states"].items())
            lines.append(f"| {k + 1} | {re_:.2f} ± {abs(im_):.2f}j | {m['frequency_Hz']:.1f} |"
                         f" {m['damping_ratio']:.3f} | {who} |")
        lines.append("")
    return lines
