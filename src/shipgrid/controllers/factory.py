"""Build the controller a scenario names."""

from __future__ import annotations

from typing import Any

from ..plant.model import GridModel
from ..settings import ControllerKind
from .allocation import Mode
from .base import Controller
from .linear_mpc import LinearMPC
from .nmpc import NMPC
from .pi import PIControl
from .primary import PrimaryControl
from .settings import NMPCSettings
from .zones import ZonalNMPC, decomposed


def make_controller(kind: ControllerKind, model: GridModel, settings: NMPCSettings,
                    t_s: float, solver_options: dict[str, Any] | None = None) -> Controller:
    """The controller of ``kind`` for ``model``.

    Parameters
    ----------
    kind
        Primary, nmpc-central, nmpc-local, linear-mpc, pi-central or pi-local.
    model
        The prediction model (the NMPCs') and the grid whose inputs are produced.
    settings
        NMPC settings (ignored by primary control); linear-mpc uses the same OCP settings
        (and ``settings.linearization``), the PIs only ``settings.dv_max``.
    t_s
        Sampling interval (s).
    solver_options
        Extra solver options for the NMPCs.
    """
    if kind is ControllerKind.PRIMARY:
        return PrimaryControl(model.nu)
    if kind is ControllerKind.LINEAR_MPC:
        return LinearMPC(model, settings, t_s)
    if kind in (ControllerKind.PI_CENTRAL, ControllerKind.PI_LOCAL):
        pi_mode = Mode.CENTRAL if kind is ControllerKind.PI_CENTRAL else Mode.LOCAL
        return PIControl(model, t_s, settings.dv_max, pi_mode)
    mode = Mode.CENTRAL if kind is ControllerKind.NMPC_CENTRAL else Mode.LOCAL
    if decomposed(model, settings):
        return ZonalNMPC(model, settings, t_s, mode, dict(solver_options or {}))
    return NMPC(model, settings, t_s, mode, dict(solver_options or {}))
