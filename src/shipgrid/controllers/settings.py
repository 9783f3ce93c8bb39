"""The model-based controllers' own settings: the ``[nmpc]`` table and its vocabularies.

:class:`NMPCSettings` is what the NMPC, the linear MPC and do-mpc's controller read (the PI
controllers only ``dv_max``); each fixed vocabulary of it is a :class:`~enum.StrEnum` here,
so that a value compares equal to its name (``settings.transcription == "condensed"``) and
writes to TOML and JSON as that name. The strategy that ``solver`` and ``condensing`` pick
is :func:`shipgrid.controllers.solvers.chosen_strategy`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from ..config_check import enum_value
from ..schema import check_fields, flag, quantity

MAX_HORIZON = 1000
"""Longest NMPC horizon (samples)."""


class Preview(StrEnum):
    """What the controller knows of the future load."""

    SCHEDULE = "schedule"
    """The load schedule over the horizon (the paper's d(k+j))."""
    HOLD = "hold"
    """Only the present load, assumed to persist over the horizon."""


class Economic(StrEnum):
    """Whether the OCP's cost has the economic term Σ ψ_k I_k²."""

    AUTO = "auto"
    """On for a localized controller (one δV per unit, CS-II), off for a centralized one
    (CS-I), as in the paper."""
    ON = "on"
    """Always."""
    OFF = "off"
    """Never."""

    def used(self, local: bool) -> bool:
        """Whether the term is in the cost of a controller that is ``local`` or not."""
        return local if self is Economic.AUTO else self is Economic.ON


class SolverName(StrEnum):
    """The optimisation paths ``nmpc.solver`` and ``--solver`` name.

    Each is a strategy of :data:`shipgrid.controllers.solvers.STRATEGIES`, described in
    :data:`~shipgrid.controllers.solvers.SOLVERS`.
    """

    AUTO = "auto"
    IPOPT = "ipopt"
    IPOPT_CODEGEN = "ipopt-codegen"
    FATROP = "fatrop"
    FATROP_CODEGEN = "fatrop-codegen"
    RTI = "rti"
    RTI_CODEGEN = "rti-codegen"
    SQP = "sqp"
    SQP_CODEGEN = "sqp-codegen"


class Condensing(StrEnum):
    """How the SQP's preparation phase condenses the QP."""

    AUTO = "auto"
    """Structured where an interval lifts more than one load current per collocation point
    (a zonal network, or the ``collocation`` transcription), else symbolic: the symbolic
    form's size grows with the lifted block, and beyond the paper's ship it is too large
    to compile (benchmarks/RESULTS.md)."""
    SYMBOLIC = "symbolic"
    """One symbolic function of the whole horizon (:class:`~.rti.SymbolicCondensing`)."""
    STRUCTURED = "structured"
    """Stage by stage in dense blocks (:class:`~.structured.StructuredCondensing`)."""


class Transcription(StrEnum):
    """How the interval map F enters the NLP."""

    CONDENSED = "condensed"
    """Load currents at the collocation points lifted, collocation states eliminated."""
    COLLOCATION = "collocation"
    """Every collocation state lifted (direct collocation)."""


class Prediction(StrEnum):
    """Which model the NMPC predicts with."""

    FULL = "full"
    """The plant's model: bus voltages and line currents are states (docs/model.md §3, §11)."""
    REDUCED = "reduced"
    """Reduced by time-scale separation: the network's LC modes quasi-static, bus voltages and
    line currents algebraic, unit currents, V_C and SOC dynamic
    (:class:`~shipgrid.plant.reduced.ReducedModel`, docs/nmpc.md §11)."""


class Decomposition(StrEnum):
    """Whether the NMPC solves one problem for the ship or one per zone."""

    AUTO = "auto"
    """By zone on a ship of more than
    :data:`~shipgrid.controllers.zones.AUTO_MIN_BUSES` buses in zones that each have a
    generator or battery, else one problem (:func:`~shipgrid.controllers.zones.decomposed`)."""
    NONE = "none"
    """One problem for the whole ship."""
    ZONES = "zones"
    """One problem per zone (``grid.buses[*].zone``), coupled through the cross-zone lines
    at their measured flows (:class:`~shipgrid.controllers.zones.ZonalNMPC`,
    docs/nmpc.md §11)."""


class Linearization(StrEnum):
    """Where the linear MPC linearises the plant."""

    CURRENT = "current"
    """At the measured state, the applied input and the present load, every sample."""
    NOMINAL = "nominal"
    """Once, at the initial state of the run (δV = 0, the load it carries)."""


@dataclass(frozen=True, kw_only=True)
class NMPCSettings:
    """The optimal control problem of docs/nmpc.md and how it is solved.

    Parameters
    ----------
    horizon
        Prediction horizon N_p (samples), at least 2: the input of stage j first moves the
        state of stage j + 1, so with one stage it reaches no cost term and the controller
        would be droop (δV ≡ 0) while every solve converges.
    Q
        Weight of (Vo − V_ref)² (1/V²).
    R
        Weight of ‖Δu‖² (1/V²).
    economic
        Include the economic term Σ ψ_k I_k²: ``"auto"`` (on for nmpc-local, off for
        nmpc-central, as in the paper), ``"on"`` or ``"off"``.
    psi_scale
        Factor applied to every unit's ψ in the economic term.
    dv_max
        Bound |δV_i| ≤ dv_max (V).
    v_band
        Soft voltage band |Vo − V_ref| ≤ v_band·V_ref (fraction).
    slack_weight
        Weight of the exact (L1) penalty on the violation of the soft bounds (1/V).
    limit_weight
        Weight of the exact (L1) penalty on the violation of the units' current ratings
        I_max (1/A). Far below ``slack_weight``, so that the band and the tracking of V_ref
        come first: on a ship loaded beyond its current ratings the optimiser keeps the bus
        at V_ref and lets the ratings go, rather than sag the bus to spare a rating (the
        run is then reported degraded). Power ratings, ramps and SOC windows keep
        ``slack_weight``.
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
    condensing
        How the SQP paths (``sqp*``, ``rti*``, and ``auto`` when it picks the SQP) condense
        the QP: ``"auto"`` (structured on a zonal network, symbolic on one bus),
        ``"symbolic"`` (one CasADi function of the whole horizon, compiled by the
        ``-codegen`` paths) or ``"structured"`` (stage by stage in dense blocks, the NLP's
        derivatives compiled by the ``-codegen`` paths); the same QP either way.
    transcription
        ``"condensed"`` (collocation states eliminated, load currents lifted) or
        ``"collocation"`` (every collocation state lifted); the same discretisation.
    elements
        Radau collocation elements per sampling interval in the prediction model.
    degree
        Degree of the Radau collocation polynomial (3 gives Radau IIA of order 5).
    follow_plant
        After a fault event the NMPC's model follows the plant's change (True: the trip, the
        breaker or the new droop gains applied to its own model, a model error included), or
        keeps the pre-fault model (False: a deliberate plant–model mismatch).
    prebuild
        Build, before the run, the problems of the plant models the scenario's events will
        produce (after each trip, droop change or breaker), as a power-management system
        holds those of its planned reconfigurations; False: build each one when the fault is
        detected, inside that step's solve time.
    prediction
        The NMPC's prediction model: ``"full"`` (the plant's model) or ``"reduced"`` (the
        network's 100 Hz–1 kHz modes taken as quasi-static: bus voltages and line currents
        algebraic, the unit currents, V_C and SOC dynamic; the measured state enters through
        each island's capacitance-weighted mean voltage, docs/nmpc.md §11). The NMPCs only:
        the linear MPC linearises the full model.
    decomposition
        The NMPCs: ``"none"`` (one problem for the whole ship), ``"zones"`` (one problem
        per zone of ``grid.buses[*].zone``, each zone seeing the cross-zone lines as loads
        at the flows of the ship's steady-state dispatch, so that a step's cost grows
        linearly with the zones; docs/nmpc.md §11) or ``"auto"`` (zones on a ship of more
        than 8 buses whose zones each have a generator or battery; the solver record says
        which it chose).
    linearization
        linear-mpc only: linearise at the measured state every sample (``"current"``) or
        once at the initial operating point (``"nominal"``).
    """

    horizon: int = quantity(10, unit="samples", minimum=2, maximum=MAX_HORIZON, integer=True)
    Q: float = quantity(1.0, unit="1/V²", minimum=0.0)
    R: float = quantity(0.001, unit="1/V²", minimum=0.0)
    economic: Economic = Economic.AUTO
    psi_scale: float = quantity(1.0, minimum=0.0)
    dv_max: float = quantity(150.0, unit="V", minimum=0.0, strict=True)
    v_band: float = quantity(0.04, unit="fraction of V_ref", minimum=0.0, strict=True,
                             maximum=1.0, strict_max=True, why="a fraction of V_ref")
    slack_weight: float = quantity(1e5, unit="1/V", minimum=0.0, strict=True)
    limit_weight: float = quantity(10.0, unit="1/A", minimum=0.0, strict=True)
    preview: Preview = Preview.SCHEDULE
    solver: SolverName = SolverName.AUTO
    condensing: Condensing = Condensing.AUTO
    transcription: Transcription = Transcription.CONDENSED
    elements: int = quantity(2, minimum=1, maximum=20, integer=True)
    degree: int = quantity(3, minimum=1, maximum=9, integer=True)
    follow_plant: bool = flag(True)
    prebuild: bool = flag(True)
    prediction: Prediction = Prediction.FULL
    decomposition: Decomposition = Decomposition.AUTO
    linearization: Linearization = Linearization.CURRENT

    def __post_init__(self) -> None:
        check_fields(self, lambda name: f"nmpc.{name}")
        for name, vocabulary in (("economic", Economic), ("preview", Preview),
                                 ("solver", SolverName), ("condensing", Condensing),
                                 ("transcription", Transcription),
                                 ("prediction", Prediction),
                                 ("decomposition", Decomposition),
                                 ("linearization", Linearization)):
            object.__setattr__(self, name, enum_value(vocabulary, getattr(self, name),
                                                      f"nmpc.{name}"))
