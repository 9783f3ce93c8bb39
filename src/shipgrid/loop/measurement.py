"""What the controller receives of the plant at each sample: the measurement step.

It sits between the plant and the controller, where an estimator can sit: which signals
are measured, their noise, their delay. Today the controller receives the full state,
with seeded Gaussian noise where the scenario has some
(:class:`~shipgrid.plant.uncertainty.MeasurementNoise`), ``delay`` samples late.
"""

from __future__ import annotations

from collections import deque

from ..arrays import FloatArray
from ..config_check import number
from ..plant.uncertainty import MeasurementNoise


class Measurement:
    """The plant's state as the controller receives it, one sample at a time.

    Parameters
    ----------
    noise
        Noise added to every measured state (not to the plant), or None for exact ones.
    delay
        Samples between a measurement and its arrival: at t_k the controller receives
        y_{k−delay} (y_0 until then).
    """

    def __init__(self, noise: MeasurementNoise | None = None, delay: int = 0) -> None:
        self.noise = noise
        self.delay = int(number(delay, "measurement.delay", minimum=0, integer=True))
        self._rng = noise.generator() if noise is not None else None
        self._queue: deque[FloatArray] = deque()

    def observe(self, x: FloatArray) -> FloatArray:
        """What the controller receives at this sample, the plant being in state ``x``.

        y_k = x_k + ε_k (ε_k ~ N(0, diag(std²)) where there is noise), delivered ``delay``
        samples later.
        """
        y = (x.copy() if self.noise is None or self._rng is None
             else self.noise.apply(x, self._rng))
        self._queue.append(y)
        if len(self._queue) > self.delay + 1:
            self._queue.popleft()
        return self._queue[0]
