"""Domain errors raised by shipgrid.

Every error a user can cause by configuration is a :class:`ConfigError`; the CLI turns it
into one line on stderr and exit code 2.
"""

from __future__ import annotations


class ShipgridError(Exception):
    """Base class of every error shipgrid raises on purpose."""


class ConfigError(ShipgridError, ValueError):
    """A grid, profile, scenario or controller setting is invalid.

    The message names the field, the value and what is expected.
    """


class VoltageCollapseError(ShipgridError, ValueError):
    """No bus-voltage equilibrium exists: the load exceeds the maximum transferable power."""


class ControllerError(ShipgridError, TypeError):
    """A controller broke its contract (a programming error, not a failed solve).

    Its ``step`` did not return a :class:`~shipgrid.controllers.base.Action` with one finite
    δV per resistive unit. A run ends there, incomplete, with this message.
    """


class SolverError(ShipgridError, RuntimeError):
    """A numerical solver (integrator or optimiser) failed where no fallback was configured."""
