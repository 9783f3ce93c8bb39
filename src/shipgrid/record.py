"""A finished run: its scenario, result, metrics, set-up warnings and status; its folder."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

from .estimation.base import EstimatorRecord
from .markup import HtmlView
from .metrics import Metrics
from .output import write_run
from .results import SimulationResult
from .scenario import Scenario, event_times
from .status import RunStatus, assess
from .version import __version__


@dataclass(frozen=True)
class Run(HtmlView):
    """A finished run.

    The scenario, its result, its metrics (:func:`shipgrid.metrics.compute_metrics`), the
    warnings about its set-up (:func:`scenario_warnings`) and, with an estimator in its
    measurement step, what the estimator recorded (its estimates, at the samples of
    ``result``); None without one.
    """

    scenario: Scenario
    result: SimulationResult
    metrics: Metrics
    warnings: tuple[str, ...] = ()
    estimates: EstimatorRecord | None = None

    @cached_property
    def assessment(self) -> tuple[RunStatus, list[str]]:
        """The run's status and its reasons (:func:`shipgrid.status.assess`)."""
        return assess(self.result, self.metrics)

    @property
    def status(self) -> RunStatus:
        """complete, degraded, incomplete or collapsed."""
        return self.assessment[0]

    @property
    def status_reasons(self) -> list[str]:
        """One sentence with numbers per caveat."""
        return self.assessment[1]

    def summary(self, written_s: float = 0.0) -> dict[str, Any]:
        """The content of ``summary.json`` (docs/outputs.md §2).

        ``written_s``: the seconds spent writing the run's other files, which its
        ``wall_time_s.output`` counts.
        """
        return {
            "scenario": self.scenario.name,
            "controller": self.result.controller,
            "status": self.status.value,
            "status_reasons": self.status_reasons,
            "warnings": list(self.warnings),
            "complete": self.result.complete,
            "message": self.result.message,
            **self.metrics,
            "wall_time_s": self.wall_time(written_s),
            "shipgrid_version": __version__,
            "config": self.scenario.to_dict(),
        }

    def wall_time(self, written_s: float = 0.0) -> dict[str, float]:
        """Where the run's time went (s): build, plant, controller, loop, output, per step.

        ``output`` is computing the metrics, the checkpoints and ``written_s``; the per-step
        figures (ms) are the plant's and the controller's totals over the steps run.
        """
        clock = self.result.wall_time.as_dict()
        clock["output"] += written_s
        steps = max(1, len(self.result.u))
        return {**clock, "plant_per_step_ms": clock["plant"] / steps * 1e3,
                "controller_per_step_ms": clock["controller"] / steps * 1e3}

    def write(self, out: str | Path, *, dense: bool = True) -> Path:
        """Write the run folder (docs/outputs.md §1) and return it.

        ``dense=False`` leaves out ``dense.csv`` (for a dense output the caller made for its
        own figures rather than one the user asked for).
        """
        path = Path(out)
        write_run(path, self.result, self.summary, dense=dense,
                  events=event_times(self.scenario), estimates=self.estimates)
        return path
