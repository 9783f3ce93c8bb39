"""Loads that do not follow their schedule: an Ornstein–Uhlenbeck deviation, pulses late.

Each bus's constant-power load P_CPL,b(t) (the schedule) is drawn by the plant as

    P̃_CPL,b(t) = P_CPL,b(t) · (1 + ξ_b(t)),

ξ_b an Ornstein–Uhlenbeck process of stationary standard deviation σ (relative) and
correlation time τ, dξ = −ξ/τ dt + σ √(2/τ) dW, one independent path per bus, ξ_b(0) = 0
(the run starts on its schedule). It is sampled on the grid t_i = i Δt, Δt = t_s /
:data:`POINTS_PER_SAMPLE`, by its exact discretisation

    ξ_{i+1} = a ξ_i + σ √(1 − a²) ε_i,   a = e^{−Δt/τ},   ε_i ~ N(0, 1),

and the deviation P_CPL,b(t_i⁺)·ξ_b(t_i) is interpolated linearly in between (a
piecewise-affine :class:`~shipgrid.plant.signals.Table` per bus, added to the bus's
constant-power loads): the plant's integration restarts at every t_i, exactly as at the
schedule's own breakpoints. Across a step of the schedule inside (t_i, t_i+1) the
deviation interpolates between the values scaled by the load on either side.

The pulsed-power loads keep their height and length; with a timing jitter σ_t each pulse
(each of a :class:`~shipgrid.plant.signals.PulseTrain`'s, and every
:class:`~shipgrid.plant.signals.Pulse`) starts at its scheduled time plus δ ~ N(0, σ_t²),
drawn independently per pulse, and not before t = 0: a weapon fired or a radar keyed when
the operator does, not when the schedule says. Other pulsed loads (steps, ramps, tables)
keep their schedule.

The draws depend on the seed only (their own streams, :data:`STREAM` and
:data:`JITTER_STREAM`, apart from the measurement noise's), so that the same seed gives the
same plant under any controller.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..arrays import FloatArray
from .grid import Grid
from .profiles import LoadProfile
from .signals import Pulse, PulseTrain, Signal, Table

POINTS_PER_SAMPLE = 10
"""Points of the deviation's table per sampling interval: Δt = t_s / 10."""

STREAM = 1
"""The seed's stream for the load deviation (``default_rng([seed, STREAM])``); the noise
draws from ``default_rng(seed)``."""

JITTER_STREAM = 2
"""The seed's stream for the pulses' timing (``default_rng([seed, JITTER_STREAM])``)."""


def ou_path(n: int, dt: float, tau: float, sigma: float,
            rng: np.random.Generator) -> FloatArray:
    """ξ_0 … ξ_n of the Ornstein–Uhlenbeck process above, ξ_0 = 0, by its exact discretisation.

    Parameters
    ----------
    n
        Steps.
    dt
        Step Δt (s).
    tau
        Correlation time τ (s).
    sigma
        Stationary standard deviation σ.
    rng
        The generator the ε_i are drawn from (n of them, in order).
    """
    a = math.exp(-dt / tau)
    eps = rng.standard_normal(n) * sigma * math.sqrt(1.0 - a * a)
    out = np.zeros(n + 1)
    for i in range(n):
        out[i + 1] = a * out[i] + eps[i]
    return out


@dataclass(frozen=True)
class LoadDeviation:
    """The plant's deviation of every constant-power load from its schedule.

    Parameters
    ----------
    sigma_pct
        Stationary standard deviation σ of ξ, in percent of the scheduled load (0: the
        constant-power loads follow their schedule).
    tau
        Correlation time τ (s).
    seed
        Seed of the draw.
    jitter
        Standard deviation σ_t of each pulse's start against its schedule (s); 0: on time.
    """

    sigma_pct: float
    tau: float
    seed: int = 0
    jitter: float = 0.0

    def paths(self, n: int, dt: float, buses: int) -> FloatArray:
        """ξ of every bus on the grid t_i = i Δt, i = 0..n: shape ``(n + 1, buses)``.

        The buses draw their ε in bus order from one generator, each a whole path.
        """
        rng = np.random.default_rng([self.seed, STREAM])
        sigma = self.sigma_pct / 100.0
        return np.stack([ou_path(n, dt, self.tau, sigma, rng) for _ in range(buses)], -1)

    def applied(self, profile: LoadProfile, grid: Grid, t_final: float,
                t_s: float) -> LoadProfile:
        """``profile`` (the schedule) as the plant draws it over [0, t_final].

        Each bus with a constant-power load gets one linear :class:`Table` more, P_CPL,b(t_i⁺)
        ξ_b(t_i) at t_i = i t_s/:data:`POINTS_PER_SAMPLE` up to the first t_i ≥ t_final (held
        after it). The buses are named as the schedule names them (``""``: the single bus).
        """
        extra: tuple[Table, ...] = ()
        if self.sigma_pct:
            dt = t_s / POINTS_PER_SAMPLE
            n = math.ceil(t_final / dt - 1e-9)
            times = np.arange(n + 1) * dt
            xi = self.paths(n, dt, len(grid.bus_names))
            loads = profile.loads(times, grid)
            buses = {grid.bus_index(s.bus, "bus of a load"): s.bus for s in profile.cpl}
            extra = tuple(Table(times=tuple(times.tolist()),
                                values=tuple((loads[:, 2 * b] * xi[:, b]).tolist()),
                                interpolation="linear", bus=bus)
                          for b, bus in sorted(buses.items()))
        ppl = self.jittered(profile.ppl) if self.jitter else profile.ppl
        return LoadProfile(cpl=(*profile.cpl, *extra), ppl=ppl, source=profile.source)

    def jittered(self, signals: Sequence[Signal]) -> tuple[Signal, ...]:
        """``signals`` with every pulse moved by its own δ ~ N(0, jitter²), none before 0.

        A pulse train becomes its pulses, each moved by its own δ; the draws are made in
        the order of ``signals`` and of each train's pulses.
        """
        rng = np.random.default_rng([self.seed, JITTER_STREAM])
        out: list[Signal] = []
        for sig in signals:
            if isinstance(sig, PulseTrain):
                starts = sig.start + np.arange(sig.count) * (sig.on + sig.off)
                pulses = [Pulse(start=float(t), duration=sig.on, value_W=sig.value_W,
                                bus=sig.bus) for t in starts]
            elif isinstance(sig, Pulse):
                pulses = [sig]
            else:
                out.append(sig)
                continue
            shifts = rng.normal(0.0, self.jitter, len(pulses))
            out.extend(replace(p, start=max(0.0, p.start + float(d)))
                       for p, d in zip(pulses, shifts, strict=True))
        return tuple(out)
