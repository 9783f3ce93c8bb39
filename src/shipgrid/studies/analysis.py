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

The ship is one island (one bus); the figures are reported per island so that a network of
several keeps the same form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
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


def power_flow(model: GridModel, load: float) -> np.ndarray:
    """The droop operating point (δV = 0) at a total load ``load`` (W), by Newton's method.

    Raises
    ------
    VoltageCollapseError
        If the load is beyond the maximum transferable power (no operating point), or
        Newton's method does not converge.
    """
    p_max = model.max_transferable_power(0.0)
    if load > p_max:
        raise VoltageCollapseError(
            f"power flow: a load of {load / 1e6:.3f} MW exceeds the maximum transferable "
            f"power {p_max / 1e6:.3f} MW: no operating point exists (voltage collapse)")
    ne = model.n_electrical
    x = ca.SX.sym("x", ne)
    full = ca.vertcat(x, ca.DM([u.soc0 for u in model.soc_units]))
    residual = model.rhs(full, ca.DM.zeros(model.nu), ca.DM([load, 0.0]))[:ne]
    solver = ca.rootfinder("power_flow", "newton",
                           ca.Function("f", [x], [residual]),
                           {"abstol": 1e-9, "max_iter": 100, "error_on_fail": False})
    start = np.zeros(ne)
    start[0] = model.grid.V_ref
    out = np.asarray(solver(start)).reshape(-1)
    if not solver.stats()["success"] or not np.all(np.isfinite(out)) or out[0] <= 0:
        raise VoltageCollapseError(f"power flow: Newton's method did not converge at "
                                   f"{load / 1e6:.3f} MW")
    x_full = np.concatenate([out, [u.soc0 for u in model.soc_units]])
    return x_full


def modes(model: GridModel, x: np.ndarray, load: float) -> list[Mode]:
    """The modes at operating point ``x``, least damped first.

    Among modes of equal damping (the real ones), the slowest first.
    """
    a = model.linearize(x, np.zeros(model.nu), [load, 0.0])[0]
    lam, right = np.linalg.eig(a)
    left = np.linalg.inv(right)  # rows: left eigenvectors with w_i v_i = 1
    names = model.state_names
    out = []
    for i, value in enumerate(lam):
        if value.imag < -1e-9:
            continue  # one of each complex pair
        p = np.abs(right[:, i] * left[i, :])
        p = p / p.sum() if p.sum() > 0 else p
        top = np.argsort(-p)[:PARTICIPANTS]
        out.append(Mode(complex(value), {names[k]: float(p[k]) for k in top if p[k] > 0}))
    return sorted(out, key=lambda m: (m.damping_ratio, -m.frequency_hz, -m.eigenvalue.real))


def _max_real(model: GridModel, load: float) -> float:
    """Largest real part of the eigenvalues at the operating point of ``load``."""
    x = power_flow(model, load)
    return float(np.max(np.linalg.eigvals(
        model.linearize(x, np.zeros(model.nu), [load, 0.0])[0]).real))


def stability_margin(model: GridModel, load: float) -> dict[str, Any]:
    """The constant-power stability margin from the load ``load`` (W), scaled up.

    Returns
    -------
    dict
        ``cpl_stability_margin_W`` (the total load at which stability is lost, or the
        transferable limit), ``scale`` (that load over ``load``), ``limited_by``
        (``"stability"`` or ``"transferable power"``) and ``max_transferable_power_W``.
    """
    p_max = model.max_transferable_power(0.0)
    base = max(load, 1.0)
    if _max_real(model, base) >= 0:
        lo, hi = 0.0, 1.0  # unstable already: find where it was lost, below
    else:
        lo, hi = 1.0, min(MAX_SCALE, p_max / base)
        if _max_real(model, hi * base * (1 - 1e-9)) < 0:
            return {"cpl_stability_margin_W": hi * base, "scale": hi,
                    "limited_by": "transferable power", "max_transferable_power_W": p_max}
    while hi - lo > MARGIN_RTOL * hi:
        mid = 0.5 * (lo + hi)
        if _max_real(model, mid * base) < 0:
            lo = mid
        else:
            hi = mid
    return {"cpl_stability_margin_W": hi * base, "scale": hi, "limited_by": "stability",
            "max_transferable_power_W": p_max}


def analyze(scenario: Scenario) -> dict[str, Any]:
    """Power flow, modes and stability margin of ``scenario`` at its t = 0 loads.

    The content of ``analysis.json``: ``scenario``, ``islands`` (per island its buses, units,
    load, whether it collapsed, the power flow, the modes, whether it is stable, the margin)
    and ``cpl_stability_margin_W`` (the ship's, None if it collapsed).
    """
    model = GridModel(scenario.grid)
    loads = scenario.profile.loads(np.array([0.0]))[0]
    load = float(np.sum(loads))
    island: dict[str, Any] = {"buses": ["bus"],
                              "units": [u.name for u in scenario.grid.ordered_units],
                              "load_W": load}
    try:
        x = power_flow(model, load)
    except VoltageCollapseError as err:
        island.update(collapsed=True, message=str(err))
        return {"scenario": scenario.name, "islands": [island],
                "cpl_stability_margin_W": None}
    found = modes(model, x, load)
    margin = stability_margin(model, load)
    island.update(
        collapsed=False,
        power_flow={name: float(v) for name, v in zip(model.state_names, x, strict=True)},
        modes=[m.to_dict() for m in found],
        stable=bool(all(m.eigenvalue.real < 0 for m in found)),
        **margin)
    return {"scenario": scenario.name, "islands": [island],
            "cpl_stability_margin_W": margin["cpl_stability_margin_W"]}


def analysis_lines(res: dict[str, Any], modes_shown: int = 4) -> list[str]:
    """A short table of :func:`analyze`'s result, for the console and ``analysis.md``."""
    lines = [f"# Analysis of scenario `{res['scenario']}` (t = 0 loads, droop)", ""]
    for i, isl in enumerate(res["islands"]):
        lines.append(f"## Island {i + 1}: {', '.join(isl['buses'])} "
                     f"({len(isl['units'])} units, load {isl['load_W'] / 1e6:.3f} MW)")
        if isl["collapsed"]:
            lines += ["", f"**Collapsed**: {isl['message']}", ""]
            continue
        pf = isl["power_flow"]
        lines += ["", f"- bus voltage Vo = {pf['Vo']:.1f} V; "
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
