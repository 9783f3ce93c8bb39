"""Secondary PI voltage restoration: the practitioner's baseline (centralized or per unit).

**Control law.** At every sample t_k, with e_k = V_ref − Vo(t_k) and the input held on
[t_k, t_k+1)::

    U_k = Kp e_k + S_k,        S_k = S_{k−1} + Ki t_s e_k + (sat(U_k) − U_k)     (S_{−1} = 0)

i.e. δV = Kp e + Ki Σe·t_s, with sat the clamp to ±δV_max (150 V) and δV = sat(U).

**Anti-windup: back-calculation** with tracking time constant T_t = t_s: whenever the
output saturates, the integral is reset so that the unclamped output equals the clamped
one (S_k = sat(U_k) − Kp e_k). The integral therefore never winds beyond the bound, and
the output leaves saturation at the first sample at which the error asks for less than
the bound: the loop recovers within a sample of the load coming back within reach.

**Tuning rule (pole placement on the sampled fast loop).** The bus responds to a step of δV
in two parts: within one sample the inductive branches settle and Vo moves by a fraction
``a`` of the step (the supercapacitors, still at their old V_C, absorb the rest), then it
creeps to the steady-state gain K ≈ 1 with the supercapacitor time constants (0.85 s and
0.3 s). The identified numbers come from the exact ZOH discretisation of the model
linearised at the initial operating point: a = [B_d 1]_{Vo} (the first sample of the step
response) and K = −[A⁻¹ B 1]_{Vo}. On the ``paper`` grid at 18 MW: a = 0.521, K = 1.014, the
63 % time of the slow part ≈ 0.85 s.

With the one-sample delay of the sampled loop, the fast part reads
e_{k+1} = e_k − a (δV_k − δV_{k−1}), so that the PI gives the characteristic polynomial::

    z² − (1 − a (Kp + Ki t_s)) z − a Kp = 0.

The gains place its roots at z₁ = 0.5 (the dominant pole: the fast error halves every
sample, time constant t_s / ln 2 = 72 ms) and z₂ = −0.1 (a small proportional action; a
larger |z₂| rings, z₂ = 0 is a pure integrator)::

    a Kp = −z₁ z₂,     a Ki t_s = 1 − z₁ − z₂ − a Kp.

The slow supercapacitor lag is left to the integral action. An IMC (λ) rule that cancels
the 0.85 s lag by the PI zero (Kp = τ Ki) does not suit this plant: with the feedthrough
``a`` the sampled loop is unstable once a Kp ≥ 1, so the IMC closed loop can be no faster
than λ = τ (1 + a Kp)/(K Kp) ≈ 0.9 s (≈ 1.3 s with a gain margin of 2). The pole-placement
gains give a gain margin of 3.1 on the fast loop (both gains may grow 3.1-fold before a root
reaches z = −1); ``a`` grows by 7 % from no load to the 33 MW restoration limit.
On the ``paper`` grid at 18 MW: **Kp = 0.096 V/V, Ki = 21.1 V/(V·s)** (δV per volt of error).

**Localized PI (``pi-local``).** One loop per resistive unit i, producing its own δV_i from
the same error (the bus voltage, measured locally: cable impedance is neglected). The
unit's own one-sample gain is a_i (a_i ≈ a g_i/Σg, g_i = 1/R_i), so loop i tuned alone by
the rule above would get gains ∝ 1/a_i and the four loops together would act as a loop
about four times too strong. Each loop's gains are therefore scaled by a participation
factor α_i, Σα_i = 1::

    Kp_i = β_i Kp,   Ki_i = β_i Ki,   β_i = α_i K / K_i,   δV_i = sat(β_i U),

with K_i the unit's steady-state gain dVo/dδV_i (∝ g_i, Σ K_i = K), so that
Σ a_i β_i ≈ a (a_i/K_i differs between units by a few %, the aggregate fast gain by 1.7 % on
the paper grid with ``economic``): the aggregate loop has the central loop's poles. In a restored,
unsaturated steady state, at Vo = V_ref, I_i = g_i δV_i ∝ α_i. The default participation is
``economic``, α_i ∝ 1/ψ_i, the split that minimises Σψ_i I_i² for a given total current
(the steady state CS-II aims at, here without a model); ``droop`` (α_i ∝ a_i, β_i = 1)
reproduces the central PI exactly and ``equal`` (α_i = 1/n) shares the current equally. A
grid with a zero ψ_i falls back to ``droop``.

Every unit runs the same integrator S on the same measured error, and applies its own
β_i and its own ±δV_max clamp; S is anti-wound against sat_U, the clamp at
U_max = δV_max / min β_i at which the last unit saturates (each unit knows the static β of
all, no communication at run time). Units that saturate first (with ``economic`` on the
paper grid: Bb from ≈ 14 MW, then SGb, then Ba) stay at the bound while the others finish
the restoration, so the restoration limit stays Σ g_i δV_max ≈ 33 MW, and the sharing is a
function of the operating point only. Out of saturation the units come back in the reverse
order: the last to saturate leaves at the first sample of a reversed error, the others as
U falls past their bounds. **Why not four independent integrators**, each with
its own anti-windup: with one error for all, their sum is fixed by the voltage but the
split is neutrally stable, so every saturation episode shifts it for good (on the
``paper`` run such loops ended with δV_Bb ≈ 40 V instead of its 150 V share, and a higher
operating cost than the central PI).

**On a network** (docs/model.md §11) the measured Vo of a loop is the mean voltage of the
live buses of its island, and there is one loop S per live island: after a breaker splits
the ship each island's units restore their own island, each new loop starting from the
integral of the loop it came from. The gains stay those tuned for the whole ship at the
start, with a and K taken on the mean bus voltage.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum
from functools import cached_property
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..errors import ConfigError
from ..plant.grid import Grid
from ..plant.model import GridModel
from .allocation import Mode, allocation, decision_inputs, input_voltages
from .base import Action
from .linear_mpc import discrete_linear_model
from .settings import Preview

DOMINANT_POLE = 0.5
"""z₁: the dominant pole of the sampled fast loop (the error halves every sample)."""
SECOND_POLE = -0.1
"""z₂: the second pole of the sampled fast loop (sets the proportional action)."""


class Participation(StrEnum):
    """How a localized PI shares the restoration among the resistive units."""

    ECONOMIC = "economic"
    """α_i ∝ 1/ψ_i: steady-state currents that minimise Σψ_i I_i²."""
    DROOP = "droop"
    """α_i ∝ 1/R_i: the droop sharing, identical to the central PI."""
    EQUAL = "equal"
    """α_i = 1/n: equal currents."""


@dataclass(frozen=True)
class PIGains:
    """Gains of the PI and the identified plant numbers they came from.

    Attributes
    ----------
    kp, ki
        Proportional (V/V) and integral (V/(V·s)) gains of the common loop U = Kp e + S.
    beta
        β_i per resistive unit: δV_i = sat(β_i U) (all ones for the central PI).
    a
        One-sample gain of Vo to a common δV step (the fast part of the step response).
    K
        Steady-state gain dVo/dδV of the linearised model (common δV).
    participation
        α_i per resistive unit (the share of the restoration current).
    """

    kp: float
    ki: float
    beta: FloatArray
    a: float
    K: float
    participation: FloatArray

    @property
    def unit_kp(self) -> FloatArray:
        """Kp_i = β_i Kp of each unit's loop."""
        return self.beta * self.kp

    @property
    def unit_ki(self) -> FloatArray:
        """Ki_i = β_i Ki of each unit's loop."""
        return self.beta * self.ki


def participation_factors(model: GridModel, rule: Participation | str) -> FloatArray:
    """α_i (Σα_i = 1) of the resistive units for ``rule`` (see :class:`Participation`)."""
    rule = Participation(rule)
    g = 1.0 / np.array([u.R for u in model.grid.resistive])
    psi = np.array([u.psi for u in model.grid.resistive])
    if rule is Participation.ECONOMIC and np.all(psi > 0):
        w = 1.0 / psi
    elif rule is Participation.EQUAL:
        w = np.ones_like(g)
    else:
        w = g
    return w / w.sum()


def tune_pi(model: GridModel, x_op: FloatArray, t_s: float, mode: Mode = Mode.CENTRAL,
            participation: Participation | str = Participation.ECONOMIC,
            poles: tuple[float, float] = (DOMINANT_POLE, SECOND_POLE)) -> PIGains:
    """PI gains by the rule of the module docstring.

    They are identified at the operating point ``x_op`` (δV = 0 there, the load it carries).

    Parameters
    ----------
    model
        The grid model.
    x_op
        Operating point (normally the droop equilibrium the run starts from).
    t_s
        Sampling interval (s).
    mode
        Central (one δV) or local (one loop per resistive unit).
    participation
        Sharing rule of the local loops (ignored in central mode).
    poles
        (z₁, z₂), the roots of the sampled fast loop; z₁ ∈ (0, 1), z₂ ∈ (−1, 0].

    Returns
    -------
    PIGains
    """
    z1, z2 = poles
    if not (0.0 < z1 < 1.0 and -1.0 < z2 <= 0.0):
        raise ConfigError(f"PI poles must satisfy 0 < z1 < 1 and -1 < z2 <= 0, got {poles}")
    x_op = np.asarray(x_op, float)
    d = model.served_loads(x_op)
    lin = discrete_linear_model(model, x_op, np.zeros(model.nu), d, t_s)
    buses = np.flatnonzero(model.bus_live)  # the measured voltage: the mean of these
    a = float(lin.B[buses].sum(axis=1).mean())  # one-sample response to a common δV step
    if not a > 0:
        raise ConfigError(f"PI tuning: the bus does not respond to δV (a = {a:g})")
    a_c, b_c, _ = model.linearize(x_op, np.zeros(model.nu), d)
    n_e = model.n_electrical  # a state of charge is a pure integrator with no steady state
    act = model.active_states  # the states that move (dead buses, open lines held)
    sens = np.zeros((n_e, model.nu))
    sens[act] = -np.linalg.solve(a_c[np.ix_(act, act)], b_c[act])
    k_i = sens[buses].mean(axis=0)  # steady-state dVo/dδV_i
    k = float(k_i.sum())
    akp = -z1 * z2
    aki = (1.0 - z1 - z2 - akp) / t_s
    rule = participation if mode is Mode.LOCAL else Participation.DROOP
    alpha = participation_factors(model, rule)
    beta = (np.ones(model.nu) if Participation(rule) is Participation.DROOP
            else alpha * k / k_i)
    return PIGains(kp=akp / a, ki=aki / a, beta=beta, a=a, K=k, participation=alpha)


@dataclass(frozen=True)
class PIMemory:
    """The integral S of the common loop (V), one per live island, and the gains in use."""

    integral: FloatArray
    gains: PIGains


@dataclass(frozen=True)
class PIControl:
    """Secondary PI restoration of the bus voltage with back-calculation anti-windup.

    Parameters
    ----------
    model
        The grid model (used to tune the gains at the initial state).
    t_s
        Sampling interval (s).
    dv_max
        Bound |δV_i| ≤ dv_max (V).
    mode
        ``Mode.CENTRAL`` (``pi-central``) or ``Mode.LOCAL`` (``pi-local``).
    participation
        Sharing rule of the local loops.
    gains
        Fixed gains; if None, :func:`tune_pi` at the run's initial state.
    """

    model: GridModel
    t_s: float
    dv_max: float = 150.0
    mode: Mode = Mode.CENTRAL
    participation: Participation | str = Participation.ECONOMIC
    gains: PIGains | None = None

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "participation", Participation(self.participation))
        except ValueError:
            raise ConfigError(f"PI participation must be one of "
                              f"{[p.value for p in Participation]}, "
                              f"got {self.participation!r}") from None
        if not (np.isfinite(self.dv_max) and self.dv_max > 0):
            raise ConfigError(f"PI dv_max must be > 0 V, got {self.dv_max!r}")

    @property
    def name(self) -> str:
        """``pi-central`` or ``pi-local``."""
        return f"pi-{self.mode.value}"

    @property
    def horizon(self) -> int:
        """1: the PI uses no forecast."""
        return 1

    @property
    def preview(self) -> Preview:
        """Hold: only the present is known (and not used)."""
        return Preview.HOLD

    def start(self, grid: Grid, x0: FloatArray, t0: float) -> PIMemory:
        """Integral at zero (δV = 0 before t0); gains tuned at x0 unless given."""
        gains = self.gains or tune_pi(self.model, x0, self.t_s, self.mode, self.participation)
        if gains.beta.shape != (self.model.nu,) or not np.all(gains.beta > 0):
            raise ConfigError(f"{self.name}: beta must be {self.model.nu} positive numbers, "
                              f"got {gains.beta}")
        return PIMemory(integral=np.zeros(self.loops.shape[1]), gains=gains)

    @cached_property
    def loops(self) -> FloatArray:
        """The map from the loops (one per live island) to the units: ``allocation``."""
        return allocation(self.model, Mode.CENTRAL)

    def adapted(self, plant: GridModel) -> PIControl:
        """The same PI after a change of topology: one loop per live island from then on.

        The gains stay those tuned at the start; a new island's loop starts from the
        integral of the loop it came from (their mean, for islands merged).
        """
        if plant.islands == self.model.islands and plant.live_islands == self.model.live_islands:
            return self
        return replace(self, model=plant)

    def u_max(self, gains: PIGains) -> float:
        """U at which the last unit saturates: δV_max / min β_i."""
        return self.dv_max / float(np.min(gains.beta))

    def step(self, t: float, x: FloatArray, forecast: FloatArray, memory: PIMemory) -> Action:
        """One PI update with back-calculation; returns δV per resistive unit."""
        g = memory.gains
        integral = decision_inputs(memory.integral, self.loops.shape[1])
        e = self.model.grid.V_ref - input_voltages(self.model, Mode.CENTRAL, x)
        cand = integral + g.ki * self.t_s * e
        big_u = g.kp * e + cand
        u_max = self.u_max(g)
        sat = np.clip(big_u, -u_max, u_max)
        integral = cand + (sat - big_u)        # back-calculation, T_t = t_s
        u = np.clip(g.beta * (self.loops @ sat), -self.dv_max, self.dv_max)
        return Action(u=u, memory=PIMemory(integral=integral, gains=g), stats=None)


def pi_gains_summary(gains: PIGains) -> dict[str, Any]:
    """The gains as plain numbers (for reports)."""
    return {"kp": gains.kp, "ki": gains.ki, "unit_kp": gains.unit_kp.tolist(),
            "unit_ki": gains.unit_ki.tolist(), "a": gains.a, "K": gains.K,
            "participation": gains.participation.tolist()}
