"""Primary (droop-only) control: δV = 0, the paper's baseline."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..plant.grid import Grid
from .base import Action
from .settings import Preview


@dataclass(frozen=True)
class PrimaryControl:
    """Droop only: every restoration signal δV_i is zero.

    The units follow their droop laws I_i = (V_ref − Vo)/R_i in steady state, so the bus sits
    below V_ref by R_th·I_total.
    """

    n_inputs: int

    name: str = "primary"
    horizon: int = 1
    preview: Preview = Preview.HOLD

    def start(self, grid: Grid, x0: FloatArray, t0: float) -> Any:
        """No memory: droop needs none."""
        return None

    def step(self, t: float, x: FloatArray, forecast: FloatArray, memory: Any) -> Action:
        """δV = 0 for every unit."""
        return Action(u=np.zeros(self.n_inputs), memory=None, stats=None)
