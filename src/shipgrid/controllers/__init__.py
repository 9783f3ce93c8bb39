"""Controllers: every one answers ``step(t, x, forecast, memory) -> Action``."""

from .base import Action, Controller, Preview, StepStats, StepStatus
from .primary import PrimaryControl

__all__ = ["Action", "Controller", "Preview", "PrimaryControl", "StepStats", "StepStatus"]
