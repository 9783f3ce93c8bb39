"""Controllers: every one answers ``step(t, x, forecast, memory) -> Action``."""

from .base import Action, Controller, StepStats, StepStatus
from .primary import PrimaryControl
from .settings import Preview

__all__ = ["Action", "Controller", "Preview", "PrimaryControl", "StepStats", "StepStatus"]
