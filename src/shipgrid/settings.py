"""Controller and simulation settings: frozen, validated, round-trip to TOML tables."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from enum import Enum, StrEnum
from typing import TYPE_CHECKING, Any, TypeVar

from .config_check import check_keys, enum_value, number, require_table
from .controllers.base import Preview
from .errors import ConfigError
from .units import as_written, with_quantities

if TYPE_CHECKING:
    from .controllers.solvers import SolverStrategy

T = TypeVar("T")

MAX_STEPS = 100_000
"""Most control steps a run may take (t_final / t_s): beyond that a typo, not a study."""
MAX_DENSE_POINTS = 2_000_000
"""Most dense-output points a run may keep (t_final / dense_dt)."""
MAX_HORIZON = 1000
"""Longest NMPC horizon (samples)."""
RTOL_RANGE = (1e-14, 1e-8)
"""Accepted ``simulation.rtol``, see :class:`SimulationSettings`."""
ATOL_RANGE = (1e-14, 1e-5)
"""Accepted ``simulation.atol``, see :class:`SimulationSettings`."""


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
    """CVODES BDF for every segment (the reference)."""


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
        Unit: s. Bounds: (0, ∞); t_final / t_s a whole number of steps, at most MAX_STEPS.
    t_s
        Sampling (sample-and-hold) interval of the controller (s).
        Unit: s. Bounds: (0, 60].
    dense_dt
        Step of the optional dense output (s); 0 for none.
        Unit: s. Bounds: [0, t_s]; at most MAX_DENSE_POINTS points (t_final / dense_dt).
    rtol
        Relative tolerance of the plant integrator, where the metrics can trust
        the integration (:data:`RTOL_RANGE`): the loose end is one decade inside the
        loosest tolerance at which every sampled Vo stayed within 0.01 V, and
        ``power_balance_max_W`` within 1 W, of a run at rtol 1e-12, atol 1e-10; the tight
        end is the tightest measured to integrate (docs/tolerances.md).
        Bounds: [1e-14, 1e-8].
    atol
        Absolute tolerance of the plant integrator, on every state; accepted by the
        rule of ``rtol`` (:data:`ATOL_RANGE`; far tighter values make CVODES fail, which
        the run would report as a collapse).
        Unit: V, A. Bounds: [1e-14, 1e-5].
    integrator
        ``"auto"``: compiled explicit steps (Dormand–Prince 8(5,3)), every step certified by
        its error estimate at ``rtol`` and ``atol`` as an adaptive integrator accepts a step,
        CVODES for a segment with a step that fails it (and throughout without a C
        compiler; the compiled build is cached per plant model); ``"cvodes"``: CVODES BDF
        for every segment. The run's ``summary.json`` says which integrated how many
        segments (``plant_integrator``).
        Bounds: one of "auto", "cvodes".
    detection_delay
        Time (s) between a fault (a trip, a droop change) and the moment a model-based
        controller is told of it; absent: one sample, t_s (the fault is seen in the next
        measurement). An event's own ``detection_delay`` overrides it.
        Unit: s. Bounds: [0, ∞). Default: one sample, t_s.
    """

    t_final: float = 20.0
    t_s: float = 0.05
    dense_dt: float = 0.0
    rtol: float = 1e-10
    atol: float = 1e-8
    integrator: PlantMethod = PlantMethod.AUTO
    detection_delay: float | None = None

    def __post_init__(self) -> None:
        w = "simulation"
        for name in ("t_final", "t_s", "rtol", "atol"):
            object.__setattr__(self, name, number(getattr(self, name), f"{w}.{name}",
                                                  minimum=0.0, strict=True))
        object.__setattr__(self, "dense_dt", number(self.dense_dt, f"{w}.dense_dt",
                                                    minimum=0.0, unit="s"))
        object.__setattr__(self, "integrator", enum_value(PlantMethod, self.integrator,
                                                          f"{w}.integrator"))
        if self.detection_delay is not None:
            object.__setattr__(self, "detection_delay", number(
                self.detection_delay, f"{w}.detection_delay", minimum=0.0, unit="s"))
        if self.t_s > 60.0:
            raise ConfigError(f"simulation.t_s must be ≤ 60 s (a controller's sample), got "
                              f"{self.t_s:g}")
        sample_count(self.t_final, self.t_s)
        if self.dense_dt and self.t_final / self.dense_dt > MAX_DENSE_POINTS:
            raise ConfigError(f"simulation.dense_dt gives {self.t_final / self.dense_dt:.3g} "
                              f"points; at most {MAX_DENSE_POINTS} are kept")
        if self.dense_dt > self.t_s:
            raise ConfigError(f"simulation.dense_dt must be ≤ t_s = {self.t_s:g} s "
                              f"(or 0 for none), got {self.dense_dt:g}")
        for name, (lo, hi) in (("rtol", RTOL_RANGE), ("atol", ATOL_RANGE)):
            if not lo <= getattr(self, name) <= hi:
                raise ConfigError(f"simulation.{name} must be in [{lo:g}, {hi:g}] (where the "
                                  f"metrics can trust the plant integration), got "
                                  f"{getattr(self, name):g}")


@dataclass(frozen=True, kw_only=True)
class NMPCSettings:
    """The optimal control problem of docs/nmpc.md and how it is solved.

    Parameters
    ----------
    horizon
        Prediction horizon N_p (samples), at least 2: the input of stage j first moves the
        state of stage j + 1, so with one stage it reaches no cost term and the controller
        would be droop (δV ≡ 0) while every solve converges.
        Unit: samples. Bounds: integer in [2, MAX_HORIZON].
    Q
        Weight of (Vo − V_ref)² (1/V²).
        Unit: 1/V². Bounds: [0, ∞).
    R
        Weight of ‖Δu‖² (1/V²).
        Unit: 1/V². Bounds: [0, ∞).
    economic
        Include the economic term Σ ψ_k I_k²: ``"auto"`` (on for nmpc-local, off for
        nmpc-central, as in the paper), ``"on"`` or ``"off"``.
        Bounds: one of "auto", "on", "off".
    psi_scale
        Factor applied to every unit's ψ in the economic term.
        Bounds: [0, ∞).
    dv_max
        Bound |δV_i| ≤ dv_max (V).
        Unit: V. Bounds: (0, ∞).
    v_band
        Soft voltage band |Vo − V_ref| ≤ v_band·V_ref (fraction).
        Unit: fraction of V_ref. Bounds: (0, 1).
    slack_weight
        Weight of the exact (L1) penalty on the violation of the soft bounds (1/V).
        Unit: 1/V. Bounds: (0, ∞).
    limit_weight
        Weight of the exact (L1) penalty on the violation of the units' current ratings
        I_max (1/A). Far below ``slack_weight``, so that the band and the tracking of V_ref
        come first: on a ship loaded beyond its current ratings the optimiser keeps the bus
        at V_ref and lets the ratings go, rather than sag the bus to spare a rating (the
        run is then reported degraded). Power ratings, ramps and SOC windows keep
        ``slack_weight``.
        Unit: 1/A. Bounds: (0, ∞).
    preview
        ``"schedule"`` (the load schedule over the horizon) or ``"hold"`` (present load).
    solver
        Optimisation path (see :data:`shipgrid.controllers.solvers.SOLVERS`): ``"auto"``
        (default: ``"sqp"`` for small condensed QPs, ``"fatrop-codegen"`` for large ones,
        see :class:`shipgrid.controllers.solvers.Auto`); ``"fatrop-codegen"`` (it falls back
        to ``"fatrop"`` without a C compiler), ``"fatrop"``, ``"ipopt-codegen"``,
        ``"ipopt"`` (the reference); ``"sqp-codegen"`` / ``"sqp"`` (Gauss–Newton SQP on the
        condensed QP, converged at every sample; the paper's CS-II symbolic condensing takes
        ~30 s to compile once); ``"rti-codegen"`` / ``"rti"`` (one SQP step per sample: the
        real-time iteration, not converged).
        Bounds: one of SOLVERS.
    condensing
        How the SQP paths (``sqp*``, ``rti*``, and ``auto`` when it picks the SQP) condense
        the QP: ``"auto"`` (structured on a zonal network, symbolic on one bus),
        ``"symbolic"`` (one CasADi function of the whole horizon, compiled by the
        ``-codegen`` paths) or ``"structured"`` (stage by stage in dense blocks, the NLP's
        derivatives compiled by the ``-codegen`` paths); the same QP either way.
        Bounds: one of "auto", "symbolic", "structured".
    transcription
        ``"condensed"`` (collocation states eliminated, load currents lifted) or
        ``"collocation"`` (every collocation state lifted); the same discretisation.
        Bounds: one of "condensed", "collocation".
    elements
        Radau collocation elements per sampling interval in the prediction model.
        Bounds: integer in [1, 20].
    degree
        Degree of the Radau collocation polynomial (3 gives Radau IIA of order 5).
        Bounds: integer in [1, 9].
    follow_plant
        After a fault event the NMPC's model follows the plant's change (True: the trip, the
        breaker or the new droop gains applied to its own model, a model error included), or
        keeps the pre-fault model (False: a deliberate plant–model mismatch).
        Bounds: true or false.
    prebuild
        Build, before the run, the problems of the plant models the scenario's events will
        produce (after each trip, droop change or breaker), as a power-management system
        holds those of its planned reconfigurations; False: build each one when the fault is
        detected, inside that step's solve time.
        Bounds: true or false.
    linearization
        linear-mpc only: linearise at the measured state every sample (``"current"``) or
        once at the initial operating point (``"nominal"``).
        Bounds: one of "current", "nominal".
    """

    horizon: int = 10
    Q: float = 1.0
    R: float = 0.001
    economic: str = "auto"
    psi_scale: float = 1.0
    dv_max: float = 150.0
    v_band: float = 0.04
    slack_weight: float = 1e5
    limit_weight: float = 10.0
    preview: Preview = Preview.SCHEDULE
    solver: str = "auto"
    condensing: str = "auto"
    transcription: str = "condensed"
    elements: int = 2
    degree: int = 3
    follow_plant: bool = True
    prebuild: bool = True
    linearization: str = "current"

    def __post_init__(self) -> None:
        w = "nmpc"
        object.__setattr__(self, "horizon", number(self.horizon, f"{w}.horizon", minimum=1,
                                                   integer=True))
        if self.horizon < 2:
            raise ConfigError(f"nmpc.horizon must be ≥ 2 (samples), got {self.horizon}: with "
                              "one stage the input reaches no cost term, and every MPC would "
                              "hold δV = 0 (droop) while reporting converged solves")
        for name in ("Q", "R", "psi_scale"):
            object.__setattr__(self, name, number(getattr(self, name), f"{w}.{name}",
                                                  minimum=0.0))
        for name in ("dv_max", "v_band", "slack_weight", "limit_weight"):
            object.__setattr__(self, name, number(getattr(self, name), f"{w}.{name}",
                                                  minimum=0.0, strict=True))
        if self.v_band >= 1:
            raise ConfigError(f"nmpc.v_band is a fraction of V_ref and must be < 1, "
                              f"got {self.v_band:g}")
        if self.economic not in ("auto", "on", "off"):
            raise ConfigError(f"nmpc.economic must be 'auto', 'on' or 'off', "
                              f"got {self.economic!r}")
        object.__setattr__(self, "preview", enum_value(Preview, self.preview, f"{w}.preview"))
        if self.transcription not in ("condensed", "collocation"):
            raise ConfigError(f"nmpc.transcription must be 'condensed' or 'collocation', "
                              f"got {self.transcription!r}")
        object.__setattr__(self, "elements", number(self.elements, f"{w}.elements",
                                                    minimum=1, integer=True))
        object.__setattr__(self, "degree", number(self.degree, f"{w}.degree", minimum=1,
                                                  integer=True))
        for flag in ("follow_plant", "prebuild"):
            if not isinstance(getattr(self, flag), bool):
                raise ConfigError(f"nmpc.{flag} must be true or false, "
                                  f"got {getattr(self, flag)!r}")
        if self.linearization not in ("current", "nominal"):
            raise ConfigError(f"nmpc.linearization must be 'current' or 'nominal', "
                              f"got {self.linearization!r}")
        if self.horizon > MAX_HORIZON:
            raise ConfigError(f"nmpc.horizon must be ≤ {MAX_HORIZON}, got {self.horizon}")
        if self.elements > 20 or self.degree > 9:
            raise ConfigError(f"nmpc.elements must be ≤ 20 and nmpc.degree ≤ 9, got "
                              f"{self.elements} and {self.degree}")
        from .controllers.solvers import parse_solver

        parse_solver(self.solver)  # else a ConfigError naming the accepted names
        if self.condensing not in ("auto", "symbolic", "structured"):
            raise ConfigError(f"nmpc.condensing must be 'auto', 'symbolic' or 'structured', "
                              f"got {self.condensing!r}")

    @property
    def strategy(self) -> SolverStrategy:
        """The solver strategy ``solver`` names, condensing by ``condensing``.

        See :func:`~.controllers.solvers.parse_solver`.
        """
        from .controllers.solvers import Condensing, parse_solver

        return parse_solver(self.solver).with_condensing(Condensing(self.condensing))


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
