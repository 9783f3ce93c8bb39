"""The run's settings: the controller it names and how it is simulated; TOML tables.

The model-based controllers' own settings (``[nmpc]``) are
:class:`shipgrid.controllers.settings.NMPCSettings`; :func:`to_table` and :func:`from_table`
write and read either kind of settings dataclass.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from enum import Enum, StrEnum
from typing import Any, TypeVar

from .config_check import check_keys, enum_value, require_table
from .errors import ConfigError
from .schema import check_fields, described, quantity
from .units import as_written, with_quantities

T = TypeVar("T")

MAX_STEPS = 100_000
"""Most control steps a run may take (t_final / t_s): beyond that a typo, not a study."""
MAX_DENSE_POINTS = 2_000_000
"""Most dense-output points a run may keep (t_final / dense_dt)."""
RTOL_RANGE = (1e-14, 1e-8)
"""Accepted ``simulation.rtol``, see :class:`SimulationSettings`."""
ATOL_RANGE = (1e-14, 1e-5)
"""Accepted ``simulation.atol``, see :class:`SimulationSettings`."""
TRUSTED = "where the metrics can trust the plant integration"
"""Why ``rtol`` and ``atol`` are bounded (:attr:`shipgrid.schema.FieldSchema.why`)."""


class ControllerKind(StrEnum):
    """The controllers a scenario can name."""

    PRIMARY = "primary"
    """Droop only (δV = 0), the paper's baseline."""
    NMPC_CENTRAL = "nmpc-central"
    """CS-I: centralized NMPC, one δV for all resistive units."""
    NMPC_LOCAL = "nmpc-local"
    """CS-II: localized economic NMPC, one δV per resistive unit."""
    LINEAR_MPC = "linear-mpc"
    """The NMPC's OCP on a linearised model (one QP per step), one δV for all units."""
    PI_CENTRAL = "pi-central"
    """Secondary PI voltage restoration, one loop producing the common δV."""
    PI_LOCAL = "pi-local"
    """Secondary PI voltage restoration, one loop per resistive unit."""

    @classmethod
    def parse(cls, value: Any, where: str = "controller") -> ControllerKind:
        """The kind named by ``value``, or a ConfigError listing the accepted names."""
        try:
            return cls(value)
        except ValueError:
            raise ConfigError(f"{where} must be one of {[k.value for k in cls]}, "
                              f"got {value!r}") from None


class PlantMethod(StrEnum):
    """How the plant is integrated (docs/tolerances.md, "The two integrators")."""

    AUTO = "auto"
    """Compiled Dormand–Prince 8(5,3) steps, each certified by its own error estimate at
    ``rtol`` and ``atol``; CVODES for a segment they do not certify, and throughout where no C
    compiler is found."""
    CVODES = "cvodes"
    """CVODES for every segment, by the method of ``simulation.multistep`` (the reference)."""


class Multistep(StrEnum):
    """CVODES' linear multistep method (docs/tolerances.md, "The two integrators").

    Both adapt step and order and solve each step's implicit equation by Newton's method.
    """

    ADAMS = "adams"
    """Adams–Moulton, orders 1–12: for a plant whose fastest modes are lightly damped and
    resolved (a ship's cable and bus-capacitor ringing), not stiff."""
    BDF = "bdf"
    """Backward differentiation formulas, orders 1–5: for a stiff plant, one with fast modes
    that decay and need not be followed."""


def sample_count(t_final: float, t_s: float) -> int:
    """The number of samples N = t_final / t_s of a run.

    Raises
    ------
    ConfigError
        Unless it is a whole number (to 1e-9) in [1, :data:`MAX_STEPS`].
    """
    n = t_final / t_s
    if round(n) < 1 or abs(n - round(n)) > 1e-9 * max(1.0, n):
        raise ConfigError(f"simulation.t_final must be a whole multiple of simulation.t_s "
                          f"= {t_s:.12g} s (at least one step), got {t_final:.12g} s "
                          f"({n:.12g} steps)")
    if round(n) > MAX_STEPS:
        raise ConfigError(f"simulation.t_final / t_s must be ≤ {MAX_STEPS} steps, got "
                          f"{n:.6g} ({t_final:g} s / {t_s:g} s)")
    return round(n)


@dataclass(frozen=True, kw_only=True)
class SimulationSettings:
    """How long and how finely to simulate.

    Parameters
    ----------
    t_final
        Final time T_f (s); must be a whole multiple of ``t_s``.
    t_s
        Sampling (sample-and-hold) interval of the controller (s).
    dense_dt
        Step of the optional dense output (s); 0 for none.
    rtol
        Relative tolerance of the plant integrator, where the metrics can trust
        the integration (:data:`RTOL_RANGE`): the loose end is one decade inside the
        loosest tolerance at which every sampled Vo stayed within 0.01 V, and
        ``power_balance_max_W`` within 1 W, of a run at rtol 1e-12, atol 1e-10; the tight
        end is the tightest measured to integrate (docs/tolerances.md).
    atol
        Absolute tolerance of the plant integrator, on every state; accepted by the
        rule of ``rtol`` (:data:`ATOL_RANGE`; far tighter values make CVODES fail, which
        the run would report as a collapse).
    integrator
        ``"auto"``: compiled explicit steps (Dormand–Prince 8(5,3)), every step certified by
        its error estimate at ``rtol`` and ``atol`` as an adaptive integrator accepts a step,
        CVODES for a segment with a step that fails it (and throughout without a C
        compiler; the compiled build is cached per plant model); ``"cvodes"``: CVODES for
        every segment. The run's ``summary.json`` says which integrated how many segments
        (``plant_integrator``).
    multistep
        CVODES' method, wherever CVODES integrates: ``"adams"`` (Adams–Moulton, orders
        1–12), the ship's network modes being lightly damped and resolved, not stiff (on
        every built-in ship and the zonal ships it takes less time than BDF, at errors of the
        same order or smaller: docs/tolerances.md);
        ``"bdf"`` (orders 1–5) for a stiff model of your own, whose fast modes decay.
    detection_delay
        Time (s) between a fault (a trip, a droop change) and the moment a model-based
        controller is told of it; absent: one sample, t_s (the fault is seen in the next
        measurement). An event's own ``detection_delay`` overrides it.
    """

    t_final: float = quantity(20.0, unit="s", minimum=0.0, strict=True,
                              note="t_final / t_s a whole number of steps, at most MAX_STEPS")
    t_s: float = quantity(0.05, unit="s", minimum=0.0, strict=True, maximum=60.0,
                          why="a controller's sample")
    dense_dt: float = quantity(0.0, unit="s", minimum=0.0, maximum="t_s",
                               note="at most MAX_DENSE_POINTS points (t_final / dense_dt)",
                               why="or 0 for none")
    rtol: float = quantity(1e-10, minimum=RTOL_RANGE[0], maximum=RTOL_RANGE[1], why=TRUSTED)
    atol: float = quantity(1e-8, unit="V, A", minimum=ATOL_RANGE[0], maximum=ATOL_RANGE[1],
                           why=TRUSTED)
    integrator: PlantMethod = PlantMethod.AUTO
    multistep: Multistep = Multistep.ADAMS
    detection_delay: float | None = quantity(None, unit="s", minimum=0.0,
                                             shown="one sample, t_s")

    def __post_init__(self) -> None:
        check_fields(self, lambda name: f"simulation.{name}")
        object.__setattr__(self, "integrator", enum_value(PlantMethod, self.integrator,
                                                          "simulation.integrator"))
        object.__setattr__(self, "multistep", enum_value(Multistep, self.multistep,
                                                         "simulation.multistep"))
        sample_count(self.t_final, self.t_s)
        if self.dense_dt and self.t_final / self.dense_dt > MAX_DENSE_POINTS:
            raise ConfigError(f"simulation.dense_dt gives {self.t_final / self.dense_dt:.3g} "
                              f"points; at most {MAX_DENSE_POINTS} are kept")


@dataclass(frozen=True, kw_only=True)
class PlantSettings:
    """Which plant the loop closes around: shipgrid's own model, or an FMU (docs/fmi.md).

    Parameters
    ----------
    fmu
        An FMI 2.0 co-simulation FMU to run as the plant, its variables named as the
        exported FMU's (``Vo``, ``I_<unit>``, ``dV_<unit>``, ``closed_<line>``, …) or
        renamed by ``map``; a relative path is taken from the scenario file's folder. Empty:
        shipgrid's own plant. The controller keeps its own model from the scenario.
    step
        The FMU's communication step (s): it is stepped, and its outputs read, this far
        apart, so the run's continuous figures have this resolution (the status says when
        it is coarser than the bus's fastest mode needs); absent: that mode's grid.
    map
        The FMU's variable names by shipgrid signal name where they differ
        (``Vo = "bus.v"``).
    """

    fmu: str = described("", note="a file path, or empty for shipgrid's own plant")
    step: float | None = quantity(None, unit="s", minimum=0.0, strict=True,
                                  note="at most simulation.t_s",
                                  shown="the grid the bus's fastest mode needs")
    map: dict[str, str] = described(default_factory=dict, hash=False, shown="none renamed",
                                    note="a table of strings: signal = FMU variable")

    def __post_init__(self) -> None:
        if not isinstance(self.fmu, str):
            raise ConfigError(f"plant.fmu must be a file path (a string), got {self.fmu!r}")
        if self.step is not None:
            check_fields(self, lambda name: f"plant.{name}", ["step"])
        if not isinstance(self.map, dict) or not all(
                isinstance(k, str) and isinstance(v, str) and v for k, v in self.map.items()):
            raise ConfigError(f"plant.map must be a table of signal = \"FMU variable\" "
                              f"strings, got {self.map!r}")
        if (self.step is not None or self.map) and not self.fmu:
            raise ConfigError("plant.step and plant.map apply to an FMU plant: set plant.fmu")


def to_table(obj: Any) -> dict[str, Any]:
    """Dataclass → TOML table (enums by value; a field left at None is not written)."""
    return {k: (v.value if isinstance(v, Enum) else v) for k, v in asdict(obj).items()
            if v is not None}


def from_table(cls: type[T], data: Any, where: str) -> T:
    """TOML table → settings dataclass, rejecting unknown keys with a hint."""
    require_table(data, where)
    check_keys(data, [f.name for f in fields(cls)], where)  # type: ignore[arg-type]
    with as_written(data):
        return cls(**with_quantities(cls, data, where))
