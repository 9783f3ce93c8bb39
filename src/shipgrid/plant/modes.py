"""Which states of a grid's linearisation say whether its buses are stable.

A = ∂f/∂x at an operating point holds states that only integrate (a state of charge: the
integral of its unit's power, read back by nothing while it is inside its window) and the
states of islands that do not couple. The stability of the buses is that of the states that
act on the others, island by island; this module names them, for ``shipgrid analyze`` and for
the run's own stability check (docs/model.md §12).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .model import GridModel


def island_states(model: GridModel, island: int) -> list[int]:
    """The state indices of one island.

    Its buses and lines, its units' currents, their supercapacitor voltages and states of
    charge.
    """
    buses = set(model.islands[island])
    names = model.grid.bus_names
    units = [k for k, b in enumerate(model.unit_bus) if b in buses]
    o = model.current_slice.start
    out = list(buses) + [model.n_buses + i for i, ln in enumerate(model.grid.lines)
                         if names.index(ln.src) in buses and model.line_closed[i]]
    out += [o + k for k in units]
    out += [model.vc_slice.start + k - model.n_resistive for k in units
            if k >= model.n_resistive]
    out += [model.n_electrical + i for i, c in enumerate(model.soc_columns) if c in units]
    return sorted(out)


def acting_states(a: np.ndarray, states: list[int]) -> list[int]:
    """The ``states`` that act on another (or on themselves) through A = ∂f/∂x.

    A state whose column of A on ``states`` is zero (a state of charge: an integral of its
    unit's power that nothing reads back while it is inside its window) only adds an
    eigenvalue 0 that says nothing of the bus's stability; it is left out, and so, in turn,
    is a state that acts on such states only. The eigenvalues of A on the rest are those of A
    on ``states`` less those zeros (A is block triangular in that order).
    """
    keep = list(states)
    while True:
        kept = [k for k in keep if np.any(a[np.ix_(keep, [k])] != 0)]
        if kept == keep:
            return keep
        keep = kept


def least_stable(model: GridModel, x: ArrayLike, u: ArrayLike, d: ArrayLike,
                 states: list[int] | None = None) -> complex:
    """The eigenvalue of largest real part of A = ∂f/∂x at (x, u, d) on the acting states.

    Of ``states`` (one island's, :func:`island_states`), or of every live island's: the
    operating point is stable when its real part is negative. Of a complex pair, the one
    with Im λ ≥ 0.
    """
    a = model.linearize(x, u, d)[0]
    if states is None:
        states = sorted(k for i, live in enumerate(model.live_islands) if live
                        for k in island_states(model, i))
    keep = acting_states(a, states)
    if not keep:
        return complex(-np.inf)
    lam = np.linalg.eigvals(a[np.ix_(keep, keep)])
    top = lam[np.argsort(-lam.real, kind="stable")]
    best = top[0]
    pair = [z for z in top if abs(z.real - best.real) <= 1e-12 * abs(best) and z.imag >= 0]
    return complex(pair[0] if pair else best)
