"""A two-zone MVDC ship: the network of docs/model.md §11.3.

A 12 kV ship after the public two-zone MVDC reference model: two 36 MW power-generation
modules (PGMs), port and starboard buses in two zones joined by longitudinal cables and by a
cross-tie in each zone (a ring of four buses), a battery and a supercapacitor per zone (the
paper's storage, scaled to 12 kV), propulsion on both sides and a pulsed load in zone 2.
Every value is an **assumption**, stated with its reasoning where it is set.
"""

from __future__ import annotations

from ..errors import ConfigError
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
    """A run of ``segments`` reference segments of cable ``kind``: R and L times ``segments``.

    The products are rounded to 12 significant digits (the segment values have four), so
    that a scenario file shows 4.2 mΩ, not the float product 0.004200000000000001.
    """
    r, ind = CABLES[kind]
    return Line(name=name, src=src, dst=dst, R=float(f"{r * segments:.12g}"),
                L=float(f"{ind * segments:.12g}"))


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
    buses = tuple(Bus(name=n, C=BUS_C, zone=n[:2]) for n in ("Z1P", "Z1S", "Z2P", "Z2S"))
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


# ---------------------------------------------------------------------------------------------
# The notional zonal ship of any size (docs/model.md §11.5): `four-zone` and `scenario zonal`.

P_MTG = 36e6
"""Rating of each main turbine generator (W): the 36 MW class of a destroyer's integrated
power system (two main and two auxiliary turbine generators, 78 MW in all)."""

P_ATG = 3.8e6
"""Rating of each auxiliary turbine generator (W), the 3.8 MW class of the same plant."""

P_PROPULSION = 34.6e6
"""Full power of each of the two propulsion motors (W), the 34.6 MW class of the same plant."""

SHIP_SERVICE_W = 8e6
"""Ship-service load of the whole ship (W), shared evenly by its buses (**assumption**: a
tenth of the installed generation, the order of a warship's hotel and combat-system load)."""

PULSED_W = 10e6
"""The pulsed load's power (W) (**assumption**: a pulsed weapon or radar of a tenth of the
installed generation, served by the storage while the generators ramp)."""

PROPULSION_BUS_C = BUS_C * P_PROPULSION / 12e6
"""Capacitance of a bus with a propulsion motor (F): the two-zone ship's 2 mF per 12 MW motor
drive scaled to the 34.6 MW drive's DC link (5.8 mF, about 4 ms of its rated power)."""

MAX_ZONES = 64
"""The largest ship :func:`zonal_grid` builds (128 buses)."""


def _zone_buses(zone: int, buses_per_zone: int) -> tuple[str, ...]:
    return (f"Z{zone}",) if buses_per_zone == 1 else (f"Z{zone}P", f"Z{zone}S")


def _check_size(zones: int, buses_per_zone: int) -> None:
    if isinstance(zones, bool) or not isinstance(zones, int) or not 1 <= zones <= MAX_ZONES:
        raise ConfigError(f"zones must be an integer in [1, {MAX_ZONES}], got {zones!r}")
    if buses_per_zone not in (1, 2):
        raise ConfigError("buses per zone must be 1 (one bus a zone, a chain along the ship) "
                          f"or 2 (port and starboard, a ring), got {buses_per_zone!r}")


def zonal_grid(zones: int, buses_per_zone: int = 2) -> Grid:
    """A notional zonal 12 kV ship of ``zones`` zones (docs/model.md §11.5).

    - Buses: port and starboard (``Z<i>P``, ``Z<i>S``) in every zone, joined by a cross-tie
      (``XT<i>``, cable types C and D alternately) and to the next zone by the port and
      starboard longitudinal runs (``LP<i>``, ``LS<i>``: types A and B); every segment is a
      line with its breaker. With one bus a zone (``Z<i>``) the zones form a chain along the
      ship (``L<i>``, type A).
    - Two main turbine generators of :data:`P_MTG` at the ends (``MTG1`` aft on zone 1 port,
      ``MTG2`` forward on the last zone's starboard bus), in equal droop of 0.05 per unit on
      their rating with the two-zone PGMs' L/R = 10 ms; two auxiliary turbine generators of
      :data:`P_ATG` amidships (``ATG1``, ``ATG2``), in twice that per-unit droop (each takes
      half the share per MW of a load change) and a slower branch, L/R = 20 ms.
    - Per zone the two-zone ship's storage: a battery (``B<i>``, the two-zone B1's values in
      odd zones, B2's in even ones) and a supercapacitor (``SC<i>``, SC1's and SC2's), on the
      zone's two buses in turn, so that both sides of the ship have storage in every pair of
      zones.
    - Buses of :data:`BUS_C`, those of zone 1, where the propulsion motors are, of
      :data:`PROPULSION_BUS_C`.

    Every value but the ratings of :data:`P_MTG` and :data:`P_ATG` is an **assumption** of
    the two-zone ship's (its source and reasoning: docs/model.md §11.3, §11.5).
    """
    _check_size(zones, buses_per_zone)
    g, b, s = UnitKind.GENERATOR, UnitKind.BATTERY, UnitKind.SUPERCAPACITOR
    k = IMPEDANCE_SCALE
    first, last = _zone_buses(1, buses_per_zone), _zone_buses(zones, buses_per_zone)
    mid_a = _zone_buses((zones + 1) // 2, buses_per_zone)
    mid_b = _zone_buses(zones // 2 + 1, buses_per_zone)
    r_mtg = 0.05 * V_REF**2 / P_MTG
    r_atg = 0.10 * V_REF**2 / P_ATG
    units = [
        Unit(name="MTG1", kind=g, R=r_mtg, L=r_mtg * 0.01, psi=0.002, I_max=P_MTG / V_REF,
             bus=first[0]),
        Unit(name="MTG2", kind=g, R=r_mtg, L=r_mtg * 0.01, psi=0.002, I_max=P_MTG / V_REF,
             bus=last[-1]),
        Unit(name="ATG1", kind=g, R=r_atg, L=r_atg * 0.02, psi=0.004, I_max=P_ATG / V_REF,
             bus=mid_a[-1]),
        Unit(name="ATG2", kind=g, R=r_atg, L=r_atg * 0.02, psi=0.004, I_max=P_ATG / V_REF,
             bus=mid_b[0]),
    ]
    for z in range(1, zones + 1):
        here = _zone_buses(z, buses_per_zone)
        odd = z % 2 == 1
        units.append(Unit(name=f"B{z}", kind=b, R=(0.225 if odd else 0.45) * k,
                          L=0.0008 * k, psi=0.005, I_max=9e6 / V_REF,
                          bus=here[-1] if odd else here[0]))
        units.append(Unit(name=f"SC{z}", kind=s, R=0.05 * k, L=0.0004 * k,
                          C=(5.0 if odd else 10.0) / k, psi=0.005, I_max=18e6 / V_REF,
                          bus=here[0] if odd else here[-1]))
    buses = tuple(Bus(name=n, C=PROPULSION_BUS_C if z == 1 else BUS_C, zone=f"Z{z}")
                  for z in range(1, zones + 1) for n in _zone_buses(z, buses_per_zone))
    lines: list[Line] = []
    for z in range(1, zones + 1):
        here = _zone_buses(z, buses_per_zone)
        if buses_per_zone == 2:
            lines.append(_cable(f"XT{z}", here[0], here[1], "C" if z % 2 else "D"))
        if z < zones:
            ahead = _zone_buses(z + 1, buses_per_zone)
            if buses_per_zone == 2:
                lines.append(_cable(f"LP{z}", here[0], ahead[0], "A"))
                lines.append(_cable(f"LS{z}", here[1], ahead[1], "B"))
            else:
                lines.append(_cable(f"L{z}", here[0], ahead[0], "A"))
    return Grid(units=tuple(units), V_ref=V_REF, buses=buses, lines=tuple(lines))


def zonal_profile(zones: int, buses_per_zone: int = 2) -> LoadProfile:
    """Loads of the notional zonal ship of :func:`zonal_grid` (docs/model.md §11.5), 20 s.

    - Two propulsion motors (CPL) aft in zone 1, one a side: 15 MW each on 0–6 s (cruise),
      :data:`P_PROPULSION` each on 6–12 s (a full-power run, 69.2 MW of the 79.6 MW
      installed), 25 MW each from 12 s.
    - Ship service (CPL): :data:`SHIP_SERVICE_W` shared evenly by every bus.
    - A pulsed load of :data:`PULSED_W` forward (the last zone, port): one pulse on 3–3.5 s
      and four pulses of 0.25 s every 0.5 s from 16 s.

    The ship's installed power and loads are the same at every size; more zones spread the
    same ship over a longer network.
    """
    _check_size(zones, buses_per_zone)
    aft = _zone_buses(1, buses_per_zone)
    fwd = _zone_buses(zones, buses_per_zone)
    prop = (0.0, 6.0, 12.0), (15e6, P_PROPULSION, 25e6)
    every = tuple(n for z in range(1, zones + 1) for n in _zone_buses(z, buses_per_zone))
    service = SHIP_SERVICE_W / len(every)
    return LoadProfile(
        cpl=(Table(times=prop[0], values=prop[1], bus=aft[0]),
             Table(times=prop[0], values=prop[1], bus=aft[-1]),
             *(Table(times=(0.0,), values=(service,), bus=n) for n in every)),
        ppl=(Pulse(start=3.0, duration=0.5, value_W=PULSED_W, bus=fwd[0]),
             PulseTrain(start=16.0, on=0.25, off=0.25, count=4, value_W=PULSED_W,
                        bus=fwd[0])),
        source=f"zonal-{zones}",
    )
