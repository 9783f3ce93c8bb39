"""The plant as a part of the loop: one segment under held inputs at a time.

:class:`Plant` is what the loop asks of a plant; :class:`ModelPlant` is shipgrid's own, the
ODE of docs/model.md §3, §5 integrated by :class:`~shipgrid.integration.PlantIntegrator`. An
external plant (an FMU, a plant over the network) takes its place by the same protocol.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from ..arrays import FloatArray
from ..envelope import RateFunction
from ..integration import PlantIntegrator
from ..plant.events import Event, after
from ..plant.model import GridModel
from ..results import WallClock
from ..settings import SimulationSettings
from .timing import timed


@dataclass(frozen=True)
class Segment:
    """The plant over one segment [a, a + h] under held inputs and affine loads.

    Attributes
    ----------
    states
        The states at the segment's normalised output grid τ ∈ (0, 1] (t = a + h τ), shape
        ``(len(taus), nx)``; the last row at its end.
    quadratures
        [∫ Σψ_k I_k² dt, ∫ (Σ_k P_k − P_load − line losses) dt, ∫ P_k dt of every unit] over
        the segment (J; the first in A²·Ω·s).
    rate
        dV_b/dt of every bus under the segment's topology, at states, inputs and loads given
        column by column (for the continuous envelope, :mod:`shipgrid.envelope`).
    """

    states: FloatArray
    quadratures: FloatArray
    rate: RateFunction


@runtime_checkable
class Plant(Protocol):
    """What the closed loop asks of a plant.

    The plant holds its state and its topology; the loop applies each event at its time,
    advances it one segment at a time under the input it holds and the loads of the
    profile, and reads its state at every sample.
    """

    @property
    def model(self) -> GridModel:
        """The plant's topology now (its buses' liveness, its states' names)."""
        ...

    @property
    def state(self) -> FloatArray:
        """The plant's state now."""
        ...

    @property
    def output_step(self) -> float | None:
        """The spacing (s) at which it reports its state in a segment; None: any grid asked.

        The loop's output grid (and so the continuous figures) then has this spacing rather
        than the one the bus's fastest mode needs.
        """
        ...

    def apply(self, event: Event) -> None:
        """Apply ``event`` (a trip, a droop change, a breaker) now."""
        ...

    def advance(self, u: FloatArray, d0: FloatArray, slope: FloatArray, h: float,
                taus: tuple[float, ...]) -> Segment:
        """Advance over ``h`` seconds under δV ``u`` and loads d0 + slope·(t − a)."""
        ...

    def record(self) -> dict[str, Any]:
        """What the plant says of its integration, for the result's ``plant_integrator``."""
        ...


class ModelPlant:
    """shipgrid's own plant: the model's ODE integrated at tight tolerance.

    One :class:`~shipgrid.integration.PlantIntegrator` per topology, each built once (its
    build booked as plant time on ``clock``, a compilation as compile time).

    Parameters
    ----------
    model
        The plant's model at the start.
    x0
        The initial state.
    settings
        The run's integrator tolerances and method.
    clock
        The run's wall clock.
    """

    def __init__(self, model: GridModel, x0: FloatArray, settings: SimulationSettings,
                 clock: WallClock) -> None:
        self._settings = settings
        self._clock = clock
        self._integrators: dict[GridModel, PlantIntegrator] = {}
        self._model = model
        self._x = x0
        self._integrator = self._built(model)

    def _built(self, model: GridModel) -> PlantIntegrator:
        if model not in self._integrators:
            with timed(self._clock, "plant"):
                self._integrators[model] = PlantIntegrator(model, self._settings)
        return self._integrators[model]

    @property
    def model(self) -> GridModel:
        """The plant's topology now."""
        return self._model

    @property
    def state(self) -> FloatArray:
        """The plant's state now."""
        return self._x

    @property
    def output_step(self) -> None:
        """None: it integrates to any output grid the loop asks."""
        return None

    def apply(self, event: Event) -> None:
        """Switch to the topology after ``event``; what it disconnects is set to zero."""
        self._model = after(self._model, event)
        self._x = self._model.dead_state(self._x)
        self._integrator = self._built(self._model)

    def advance(self, u: FloatArray, d0: FloatArray, slope: FloatArray, h: float,
                taus: tuple[float, ...]) -> Segment:
        """Integrate over ``h`` (:meth:`~shipgrid.integration.PlantIntegrator.segment`)."""
        states, q = self._integrator.segment(self._x, u, d0, slope, h, taus)
        self._x = states[-1]
        return Segment(states=states, quadratures=q, rate=self._integrator.vo_rate)

    def record(self) -> dict[str, Any]:
        """Which integrator answered how many segments, over every topology of the run."""
        counts = [p.counts for p in self._integrators.values()]
        reasons = sorted({c.reason for c in counts if c.reason})
        return {"method": self._settings.integrator.value,
                "explicit_segments": sum(c.explicit for c in counts),
                "cvodes_segments": sum(c.cvodes for c in counts),
                "reason": "; ".join(reasons) or None}
