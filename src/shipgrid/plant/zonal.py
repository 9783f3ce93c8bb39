"""A two-zone MVDC ship: the network of docs/model.md §11.3.

A 12 kV ship after the public two-zone MVDC reference model: two 36 MW power-generation
modules (PGMs), port and starboard buses in two zones joined by longitudinal cables and by a
cross-tie in each zone (a ring of four buses), a battery and a supercapacitor per zone (the
paper's storage, scaled to 12 kV), propulsion on both sides and a pulsed load in zone 2.
Every value is an **assumption**, stated with its reasoning where it is set.
"""

from __future__ import annotations

from .grid import Bus, Grid, Line, Unit, UnitKind
from .profiles import LoadProfile
from .signals import Pulse, PulseTrain, Table

V_REF = 12e3
"""Bus voltage (V): 12 kV, the reference model's MVDC bus."""

P_PGM = 36e6
"""Rating of each power-generation module (W)."""

R_BASE = V_REF**2 / P_PGM
"""Per-unit base resistance of a PGM, V²/P = 4 Ω."""

IMPEDANCE_SCALE = (V_REF / 6e3) ** 2
"""The paper's storage moved from 6 kV to 12 kV at the same power: R and L × 4, C / 4."""

BUS_C = 2e-3
"""Capacitance of each bus (F): the 2 mF DC link of the drives and converters on it."""

CABLES: dict[str, tuple[float, float]] = {
    "A": (0.20e-3, 5.00e-6),
    "B": (0.32e-3, 5.32e-6),
    "C": (0.16e-3, 2.63e-6),
    "D": (0.21e-3, 3.47e-6),
}
"""Series R (Ω) and L (H) of one segment of each cable type of the reference model."""

SEGMENTS = 20
"""Segments per cable run (**assumption**: a longitudinal run of a few hundred metres is many
reference segments; R and L scale together, so R/L, the cable's own damping, is the
segment type's)."""


def _cable(name: str, src: str, dst: str, kind: str, segments: int = SEGMENTS) -> Line:
    r, ind = CABLES[kind]
    return Line(name=name, src=src, dst=dst, R=r * segments, L=ind * segments)


def two_zone_grid() -> Grid:
    """The two-zone ship (docs/model.md §11.3).

    - PGM1 on the zone-1 port bus and PGM2 on the zone-2 starboard bus, 36 MW each, in 2:1
      droop: 0.05 and 0.025 per unit on their own rating (R = 0.2 and 0.1 Ω), so PGM2 takes
      twice PGM1's share; branch L/R = 10 ms as in the paper's generators; rated 3000 A.
    - Per zone the paper's battery and supercapacitor scaled to 12 kV at the same power
      (:data:`IMPEDANCE_SCALE`): zone 1 has the paper's Ba and SCa, zone 2 its Bb and SCb.
      The battery sits on the bus without a generator, so that every side of the ship has a
      resistive source; the supercapacitor on the other bus of its zone.
    - Buses of :data:`BUS_C`; cables: the port and starboard longitudinal runs of type A and
      B, the cross-ties of types C and D.
    """
    g, b, s = UnitKind.GENERATOR, UnitKind.BATTERY, UnitKind.SUPERCAPACITOR
    k = IMPEDANCE_SCALE
    units = (
        Unit(name="PGM1", kind=g, R=0.05 * R_BASE, L=0.05 * R_BASE * 0.01, psi=0.002,
             I_max=P_PGM / V_REF, bus="Z1P"),
        Unit(name="PGM2", kind=g, R=0.025 * R_BASE, L=0.025 * R_BASE * 0.01, psi=0.002,
             I_max=P_PGM / V_REF, bus="Z2S"),
        Unit(name="B1", kind=b, R=0.225 * k, L=0.0008 * k, psi=0.005, I_max=9e6 / V_REF,
             bus="Z1S"),
        Unit(name="B2", kind=b, R=0.45 * k, L=0.0008 * k, psi=0.005, I_max=9e6 / V_REF,
             bus="Z2P"),
        Unit(name="SC1", kind=s, R=0.05 * k, L=0.0004 * k, C=5.0 / k, psi=0.005,
             I_max=18e6 / V_REF, bus="Z1P"),
        Unit(name="SC2", kind=s, R=0.05 * k, L=0.0004 * k, C=10.0 / k, psi=0.005,
             I_max=18e6 / V_REF, bus="Z2S"),
    )
    buses = tuple(Bus(name=n, C=BUS_C) for n in ("Z1P", "Z1S", "Z2P", "Z2S"))
    lines = (
        _cable("LP", "Z1P", "Z2P", "A"),
        _cable("LS", "Z1S", "Z2S", "B"),
        _cable("XT1", "Z1P", "Z1S", "C"),
        _cable("XT2", "Z2P", "Z2S", "D"),
    )
    return Grid(units=units, V_ref=V_REF, buses=buses, lines=lines)


def two_zone_profile() -> LoadProfile:
    """Loads of the two-zone ship (docs/model.md §11.3), on the paper's 5–20 MW scale.

    - Propulsion (CPL) on both sides: 8 MW per side on 0–6 s, 12 MW per side from 6 s,
      9 MW per side from 14 s (zone 1 port and zone 2 starboard motors).
    - Ship-service loads (CPL) of 2 MW on each of the other two buses.
    - A pulsed load in zone 2 (port): one 6 MW pulse on 3–4 s and four 6 MW pulses of
      0.25 s every 0.5 s from 16 s.
    """
    prop = (0.0, 6.0, 14.0), (8e6, 12e6, 9e6)
    return LoadProfile(
        cpl=(Table(times=prop[0], values=prop[1], bus="Z1P"),
             Table(times=prop[0], values=prop[1], bus="Z2S"),
             Table(times=(0.0,), values=(2e6,), bus="Z1S"),
             Table(times=(0.0,), values=(2e6,), bus="Z2P")),
        ppl=(Pulse(start=3.0, duration=1.0, value_W=6e6, bus="Z2P"),
             PulseTrain(start=16.0, on=0.25, off=0.25, count=4, value_W=6e6, bus="Z2P")),
        source="two-zone",
    )
