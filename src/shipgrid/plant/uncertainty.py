"""Measurement noise and plant–model mismatch."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..schema import check_fields, quantity
from .deviation import LoadDeviation
from .grid import Grid
from .model import GridModel


@dataclass(frozen=True)
class MeasurementNoise:
    """Zero-mean Gaussian noise on the state the controller measures, seeded.

    Parameters
    ----------
    std
        Standard deviation per state entry (V for voltages, A for currents).
    seed
        Seed of the generator: the same seed gives the same noise sequence.
    """

    std: np.ndarray
    seed: int = 0

    def generator(self) -> np.random.Generator:
        """A fresh generator for one run."""
        return np.random.default_rng(self.seed)

    def apply(self, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """x̂ = x + ε, ε ~ N(0, diag(std²))."""
        return x + rng.normal(0.0, 1.0, size=x.shape) * self.std


@dataclass(frozen=True, kw_only=True)
class UncertaintySettings:
    """What the controller gets wrong.

    Parameters
    ----------
    noise_V
        Standard deviation of the noise on measured voltages (Vo, V_C), V.
    noise_A
        Standard deviation of the noise on measured currents, A.
    seed
        Seed of the noise.
    model_error_pct
        The NMPC's model has every R, L, C and C_eq off by this percentage from the plant's
        (R' = R·(1 + e/100), …); −100 < e.
    load_sigma_pct
        The plant's constant-power loads deviate from their schedule by a seeded
        Ornstein–Uhlenbeck process of this stationary standard deviation, in percent of the
        scheduled load (:mod:`shipgrid.plant.deviation`); 0: they follow it. The
        controller's forecast stays the schedule.
    load_tau
        The correlation time τ of that deviation (s).
    pulse_jitter
        Each pulse of the pulsed-power loads (of a ``pulse`` or a ``pulse_train``) starts
        early or late by a seeded δ ~ N(0, pulse_jitter²) of its own, in seconds, not
        before t = 0 (:mod:`shipgrid.plant.deviation`); 0: on time. The controller's
        forecast keeps the schedule's times.
    """

    noise_V: float = quantity(0.0, unit="V", minimum=0.0)
    noise_A: float = quantity(0.0, unit="A", minimum=0.0)
    seed: int = quantity(0, minimum=0, integer=True)
    model_error_pct: float = quantity(0.0, unit="%", minimum=-100.0, strict=True,
                                      maximum=1000.0)
    load_sigma_pct: float = quantity(0.0, unit="%", minimum=0.0, maximum=50.0,
                                     why="a load deviating by more is no schedule")
    load_tau: float = quantity(2.0, unit="s", minimum=0.0, strict=True)
    pulse_jitter: float = quantity(0.0, unit="s", minimum=0.0, maximum=60.0)

    def __post_init__(self) -> None:
        check_fields(self, lambda name: f"uncertainty.{name}")

    @property
    def active(self) -> bool:
        """Whether anything is uncertain."""
        return bool(self.noise_V or self.noise_A or self.model_error_pct
                    or self.load_sigma_pct or self.pulse_jitter)

    @property
    def load_deviation(self) -> LoadDeviation | None:
        """The plant's deviation of its loads from their schedule, or None without one."""
        if not (self.load_sigma_pct or self.pulse_jitter):
            return None
        return LoadDeviation(self.load_sigma_pct, self.load_tau, self.seed,
                             jitter=self.pulse_jitter)

    def noise(self, model: GridModel) -> MeasurementNoise | None:
        """The measurement noise for ``model``'s state, or None without noise.

        noise_V on the bus voltages and the V_C, noise_A on the currents (of the units and the
        lines); a state of charge is measured exactly.
        """
        if not (self.noise_V or self.noise_A):
            return None
        std = np.full(model.nx, self.noise_A)
        std[model.bus_slice] = self.noise_V
        std[model.vc_slice] = self.noise_V
        std[model.soc_slice] = 0.0
        return MeasurementNoise(std=std, seed=self.seed)

    def controller_grid(self, grid: Grid) -> Grid:
        """The grid the controller believes in: every R, L, C, C_eq scaled by 1 + e/100.

        On a network the buses' C and the lines' R and L too.
        """
        if not self.model_error_pct:
            return grid
        f = 1.0 + self.model_error_pct / 100.0
        units = tuple(replace(u, R=u.R * f, L=u.L * f, C=None if u.C is None else u.C * f)
                      for u in grid.units)
        return replace(grid, units=units, C_eq=grid.C_eq * f,
                       buses=tuple(replace(b, C=b.C * f) for b in grid.buses),
                       lines=tuple(replace(ln, R=ln.R * f, L=ln.L * f) for ln in grid.lines))
