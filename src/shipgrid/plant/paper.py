"""The ship of the paper (docs/model.md §6, paper Table I), with and without real units' limits.

:func:`paper_grid` is the single bus of the paper's case studies; :func:`paper_limits_grid`
is that ship with the power ratings, ramp rates and stores of :data:`PAPER_LIMITS`
(docs/model.md §6.3).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TypedDict

from .grid import Grid, Unit, UnitKind


def paper_grid() -> Grid:
    """The ship of the paper (docs/model.md §6, paper Table I).

    Current ratings are not in the paper. **Assumption:** generators 4000 A (24 MW at 6 kV),
    batteries 1500 A (9 MW), supercapacitors 3000 A (18 MW): each comfortably above what the
    unit carries on the ``paper`` profile, so they bound the optimiser without shaping the
    reproduced result.
    """
    G, B, S = UnitKind.GENERATOR, UnitKind.BATTERY, UnitKind.SUPERCAPACITOR
    return Grid(
        units=(
            Unit(name="SGa", kind=G, R=0.05, L=0.001, psi=0.002, I_max=4000.0),
            Unit(name="SGb", kind=G, R=0.10, L=0.001, psi=0.002, I_max=4000.0),
            Unit(name="Ba", kind=B, R=0.225, L=0.0008, psi=0.005, I_max=1500.0),
            Unit(name="Bb", kind=B, R=0.45, L=0.0008, psi=0.005, I_max=1500.0),
            Unit(name="SCa", kind=S, R=0.05, L=0.0004, C=5.0, psi=0.005, I_max=3000.0),
            Unit(name="SCb", kind=S, R=0.05, L=0.0004, C=10.0, psi=0.005, I_max=3000.0),
        ),
        C_eq=0.01,
        V_ref=6000.0,
    )


class UnitLimits(TypedDict, total=False):
    """The optional limit fields of a :class:`Unit`, for :func:`dataclasses.replace`."""

    P_max: float
    ramp_max: float
    E_max: float
    soc0: float
    soc_min: float
    soc_max: float
    V_rated: float


PAPER_LIMITS: dict[str, UnitLimits] = {
    "SGa": {"P_max": 24e6, "ramp_max": 2e6},
    "SGb": {"P_max": 12e6, "ramp_max": 1e6},
    "Ba": {"P_max": 9e6, "E_max": 3.6e9, "soc0": 0.6, "soc_min": 0.2, "soc_max": 0.9},
    "Bb": {"P_max": 4.5e6, "E_max": 1.8e9, "soc0": 0.6, "soc_min": 0.2, "soc_max": 0.9},
    "SCa": {"P_max": 18e6, "E_max": 5e6, "soc0": 0.8, "V_rated": 1000.0},
    "SCb": {"P_max": 18e6, "E_max": 10e6, "soc0": 0.8, "V_rated": 1000.0},
}
"""The limits of :func:`paper_limits_grid`, by unit."""


def paper_limits_grid() -> Grid:
    """The ship of the paper with the limits real units have (docs/model.md §6.3).

    The paper gives none of these values; each is an **assumption**, chosen as typical:

    - Power ratings: each unit's current rating of :func:`paper_grid` at 6 kV (SGa 24 MW,
      SGb 12 MW, Ba 9 MW, Bb 4.5 MW, SCs 18 MW), the same assumption.
    - Generator ramp rates: 2 MW/s (SGa) and 1 MW/s (SGb), about 8 % of the rating per
      second, the order of magnitude of the loading rates of aero-derivative marine gas
      turbines (a few to ten per cent of rating per second).
    - Batteries: 1 MWh (Ba) and 0.5 MWh (Bb), so 9C and 9C at their ratings (high-power
      cells), operated within 20–90 % state of charge (a common Li-ion window), starting at
      60 %.
    - Supercapacitors: 5 MJ (SCa) and 10 MJ (SCb) of usable energy (in proportion to their
      droop capacitances), a 1 kV bank used between 500 V and 1 kV, starting at 80 %.
    """
    base = paper_grid()
    return replace(base, units=tuple(replace(u, **PAPER_LIMITS[u.name]) for u in base.units))
