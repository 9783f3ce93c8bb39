"""How the restoration signals are allocated: one δV for every unit, or one per unit.

The modes of docs/nmpc.md §2 (CS-I central, CS-II local), the map from the decision inputs to
the units' δV, and the bus voltages each input acts on. Shared by the model predictive
controllers and the PI baselines.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from ..arrays import FloatArray
from ..plant.model import GridModel


class Mode(StrEnum):
    """How the restoration signals are allocated."""

    CENTRAL = "central"
    """One δV for all resistive units (CS-I)."""
    LOCAL = "local"
    """One δV per resistive unit (CS-II)."""


def allocation(model: GridModel, mode: Mode) -> FloatArray:
    """The map M from decision inputs to the δV of every resistive unit, δV = M u.

    Central: one column per live island (an island with a source), 1 for the units in it
    (one column of ones on a single bus); local: the identity.
    """
    if mode is Mode.LOCAL:
        return np.eye(model.nu)
    live = [i for i, on in enumerate(model.live_islands) if on]
    alloc = np.zeros((model.nu, len(live)))
    for k in range(model.nu):
        island = model.bus_island[model.unit_bus[k]]
        if island in live:
            alloc[k, live.index(island)] = 1.0
    return alloc


def input_voltages(model: GridModel, mode: Mode, x: FloatArray) -> FloatArray:
    """The bus voltage each decision input acts on, at state ``x``.

    Local: each unit's bus; central: the mean of each live island's buses.
    """
    v = np.asarray(x, float)[model.bus_slice]
    if mode is Mode.LOCAL:
        return v[list(model.unit_bus[:model.nu])]
    return np.array([v[list(isl)].mean() for isl, on in zip(model.islands, model.live_islands,
                                                             strict=True) if on])


def decision_inputs(u_prev: FloatArray, nu: int) -> FloatArray:
    """A previous decision input of another topology carried to one of ``nu`` inputs.

    The same size: unchanged; else (central control after a split or a merge of islands)
    the mean of the previous inputs, on every island.
    """
    u_prev = np.asarray(u_prev, float).reshape(-1)
    if u_prev.shape == (nu,):
        return u_prev
    return np.full(nu, float(u_prev.mean()) if u_prev.size else 0.0)
