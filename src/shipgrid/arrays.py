"""The array types of the package's annotations, defined once."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
"""An array of float64: states, inputs, loads, times."""

IntArray = NDArray[np.int64]
"""An array of int64: indices of variables, states or buses."""
