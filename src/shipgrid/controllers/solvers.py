"""How an NMPC's NLP is solved: solver strategies, and the record of what actually ran.

A strategy is a frozen dataclass with its typed options and its compile choice:

- :class:`Ipopt` and :class:`Fatrop`: an NLP solver plugin behind ``nlpsol``, solved to
  convergence at every sample;
- :class:`GaussNewtonSQP`: the Gauss–Newton SQP of :mod:`shipgrid.controllers.sqp` on the
  condensed QP of :mod:`shipgrid.controllers.rti`, to convergence, or one step per sample
  (``max_iter=1``: the real-time iteration);
- :class:`Auto`: the converged SQP for small condensed QPs, compiled fatrop for large ones.

``compiled`` chooses whether the problem's functions are evaluated by CasADi's virtual
machine or compiled to C (:mod:`shipgrid.controllers.codegen`).
:meth:`~SolverStrategy.build` returns the solver and a :class:`SolverRecord` saying which
path runs (``auto`` resolved, a compiled path that fell back without a compiler).
Strings name strategies only at the edges (``nmpc.solver`` in a scenario, ``--solver``):
:func:`parse_solver` turns the names of :data:`SOLVERS` into strategies.
Every path is called through :class:`~shipgrid.controllers.evaluation.BufferedFunction`, with
the OCP's constant bounds written once.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Any, Self

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..errors import ConfigError
from .codegen import (
    FIRST_RUN_BYTES,
    MAX_SOURCE_BYTES,
    CodegenError,
    compiled_library,
    recorded_functions,
)
from .evaluation import BufferedFunction, OCPSolver, Solution
from .rti import Preparation, SymbolicCondensing, objective_function, symbolic_recipe
from .settings import Condensing, NMPCSettings
from .sqp import CondensedSQP, bounds_recipe
from .structured import StructuredCondensing

if TYPE_CHECKING:
    from .ocp import OCP

log = logging.getLogger(__name__)


def resolve_condensing(ocp: OCP, condensing: Condensing) -> Condensing:
    """``condensing``, or for AUTO the one it picks for ``ocp`` (:attr:`Condensing.AUTO`)."""
    if condensing is not Condensing.AUTO:
        return condensing
    return (Condensing.STRUCTURED if ocp.layout.nz > ocp.collocation.n_points
            else Condensing.SYMBOLIC)


def preparation(ocp: OCP, condensing: Condensing, split: bool) -> Preparation:
    """The SQP's preparation phase for ``ocp`` by ``condensing`` (AUTO resolved)."""
    if resolve_condensing(ocp, condensing) is Condensing.STRUCTURED:
        return StructuredCondensing(ocp, split)
    return SymbolicCondensing(ocp, split)


AUTO_SQP_SIZE = 80
"""Largest condensed QP (N_p × (decision inputs + slacks) variables) for which ``auto`` picks
``sqp``: the crossover of ``sqp`` and ``fatrop-codegen`` measured side by side by
``shipgrid bench`` (its horizon and grid scaling; the times are in benchmarks/RESULTS.md).
The dense QP grows with the cube of its size, fatrop's Riccati recursion linearly in the
horizon."""


@dataclass(frozen=True)
class SolverRecord:
    """Which solver path a controller asked for and which one runs.

    Attributes
    ----------
    requested
        The path asked for (``"auto"``, ``"fatrop-codegen"``…).
    used
        The path that runs: ``"sqp"`` when ``auto`` picked it, ``"fatrop"`` when
        ``fatrop-codegen`` found no compiler.
    compiled
        Whether its functions run compiled to C.
    fallback
        None, or why a compiled path runs without compiled code, or part of it without (e.g.
        no C compiler; the SQP's bounds-only feedback where DAQP's library is missing).
    condensing
        For the SQP paths, how the QP is condensed (``"symbolic"`` or ``"structured"``,
        :class:`Condensing`); None for the others.
    reason
        Why ``auto`` picked the path it did (None for a path asked for by name).
    """

    requested: str
    used: str
    compiled: bool
    fallback: str | None = None
    condensing: str | None = None
    reason: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """``{"requested", "used", "compiled", "fallback", "condensing", "reason"}``.

        ``summary.json``'s ``solver``.
        """
        return asdict(self)


def describe_solver(record: SolverRecord | Mapping[str, Any]) -> str:
    """One line: the path used, what was asked for if another, compiled or why not."""
    d = record.as_dict() if isinstance(record, SolverRecord) else record
    text = str(d["used"])
    if d["requested"] != d["used"]:
        text += f" (for {d['requested']})"
    if d.get("condensing"):
        text += f", {d['condensing']} condensing"
    if d["compiled"]:
        text += ", compiled to C"
    if d["fallback"]:
        text += f"; {'partly ' if d['compiled'] else ''}not compiled: {d['fallback']}"
    if d.get("reason"):
        text += f"; chosen because {d['reason']}"
    return text


def solver_summary(controller: object) -> dict[str, Any] | None:
    """The :class:`SolverRecord` of ``controller`` as a dict, None for one without a solver."""
    record = getattr(controller, "solver_record", None)
    return record.as_dict() if isinstance(record, SolverRecord) else None


class NLPSolver:
    """An ``nlpsol`` solved to convergence, with the OCP's bounds written once.

    Its objective is the cost at the solution moved into the variables' bounds: an
    interior-point solver ends up to its bound relaxation outside them (IPOPT's
    ``bound_relax_factor``, 1e-8), and a slack at −1e-8 weighted 1e5 over ten stages would
    take 1e-2 off a cost that is never negative. The solution itself (the next warm start) is
    the solver's.

    Parameters
    ----------
    function
        The ``nlpsol``.
    ocp
        The problem whose bounds it is called with.
    """

    def __init__(self, function: ca.Function, ocp: OCP) -> None:
        lbw, ubw, lbg, ubg = ocp.bounds
        self._call = BufferedFunction(function, {"lbx": lbw, "ubx": ubw, "lbg": lbg,
                                                 "ubg": ubg})
        self._objective = BufferedFunction(objective_function(ocp))
        self._lbw, self._ubw = lbw, ubw

    def solve(self, w0: FloatArray, p: FloatArray) -> Solution:
        """Solve from ``w0`` to the solver's tolerance."""
        self._call(x0=w0, p=p)
        st = self._call.stats()
        out = self._call.outputs
        w = out["x"].copy()
        self._objective(w=np.clip(w, self._lbw, self._ubw), p=p)
        return Solution(w=w, objective=float(self._objective.outputs["f"][0]),
                        success=bool(st.get("success", False)) and bool(np.all(np.isfinite(w))),
                        status=str(st.get("return_status", "")),
                        iterations=int(st.get("iter_count", 0)), lam_g=out["lam_g"].copy(),
                        lam_x=out["lam_x"].copy())


class SolverStrategy(ABC):
    """A way of solving the NMPC's NLP (the concrete strategies are frozen dataclasses).

    Each has ``options``: raw options of the solver underneath (the ``nlpsol`` plugin's, or
    qpOASES' for :class:`GaussNewtonSQP`), applied over the typed ones — for what the typed
    fields do not cover, such as forcing a failure in a test.
    """

    options: Mapping[str, Any]

    def __post_init__(self) -> None:
        object.__setattr__(self, "options", dict(self.options))  # a copy: the caller's may change

    @property
    @abstractmethod
    def name(self) -> str:
        """The path's name in :data:`SOLVERS` (``"fatrop-codegen"``…)."""

    @property
    def converged(self) -> bool:
        """Whether the path returns the NLP's optimum at every sample."""
        return True

    def resolve(self, ocp: OCP) -> SolverStrategy:
        """The strategy that solves ``ocp`` (``auto`` picks one; any other is itself)."""
        return self

    def with_options(self, options: Mapping[str, Any]) -> Self:
        """The same strategy with ``options`` added to its raw options."""
        return replace(self, options={**self.options, **options})  # type: ignore[type-var]

    def with_condensing(self, condensing: Condensing) -> SolverStrategy:
        """The same strategy whose SQP, if it runs one, condenses by ``condensing``."""
        return self

    @abstractmethod
    def build(self, ocp: OCP) -> tuple[OCPSolver, SolverRecord]:
        """The solver of ``ocp`` (compiled where asked and possible) and its record."""


def _nlpsol(name: str, plugin: str, compiled: bool, options: dict[str, Any], ocp: OCP
            ) -> tuple[OCPSolver, SolverRecord]:
    """An ``nlpsol`` path: compiled if asked and a compiler is found, else without.

    A compiled path whose compilation fails (no compiler, too large a source) falls back to
    the same solver without compiled functions, logs why and records it.
    """
    opts = {"print_time": False, **options}
    fname = f"nmpc_{ocp.mode.value}_{plugin}"
    plain = ca.nlpsol(fname, plugin, ocp.nlp, {**opts, "expand": True})
    if not compiled:
        return NLPSolver(plain, ocp), SolverRecord(name, name, False)
    try:
        lib = compiled_library(plain, label=f"the {name} solver's functions")
    except CodegenError as err:
        log.warning("%s: %s; using %s without compiled functions", name, err, plugin)
        return NLPSolver(plain, ocp), SolverRecord(name, plugin, False, str(err))
    return (NLPSolver(ca.nlpsol(fname, plugin, str(lib), opts), ocp),
            SolverRecord(name, name, True))


def _suffix(compiled: bool) -> str:
    return "-codegen" if compiled else ""


@dataclass(frozen=True)
class Ipopt(SolverStrategy):
    """IPOPT on the full NLP: interior point, sparse LDLᵀ by MUMPS, exact Hessian.

    Parameters
    ----------
    tol
        IPOPT's ``tol``.
    max_iter
        Iterations per sample before the solve counts as failed.
    compiled
        Compile the NLP's functions to C.
    options
        Raw IPOPT options (``{"ipopt.bound_relax_factor": 0.0}``), over the typed ones.
    """

    tol: float = 1e-8
    max_iter: int = 200
    compiled: bool = False
    options: Mapping[str, Any] = field(default_factory=dict, hash=False)

    @property
    def name(self) -> str:
        """``ipopt`` or ``ipopt-codegen``."""
        return "ipopt" + _suffix(self.compiled)

    def build(self, ocp: OCP) -> tuple[OCPSolver, SolverRecord]:
        """The ``nlpsol`` of ``ocp`` and its record."""
        opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": self.tol,
                "ipopt.max_iter": self.max_iter, **self.options}
        return _nlpsol(self.name, "ipopt", self.compiled, opts, ocp)


@dataclass(frozen=True)
class Fatrop(SolverStrategy):
    """fatrop: interior point exploiting the stage structure by a Riccati recursion.

    Parameters
    ----------
    tol
        fatrop's ``tol``.
    max_iter
        Iterations per sample before the solve counts as failed.
    mu_init
        Initial barrier parameter: 1e-4 suits the warm-started closed loop (the barrier
        need not start far from the optimum).
    compiled
        Compile the NLP's functions to C.
    options
        Raw ``nlpsol`` options for fatrop (``{"fatrop.max_iter": 1}``), over the typed ones.
    """

    tol: float = 1e-8
    max_iter: int = 200
    mu_init: float = 1e-4
    compiled: bool = False
    options: Mapping[str, Any] = field(default_factory=dict, hash=False)

    @property
    def name(self) -> str:
        """``fatrop`` or ``fatrop-codegen``."""
        return "fatrop" + _suffix(self.compiled)

    def build(self, ocp: OCP) -> tuple[OCPSolver, SolverRecord]:
        """The ``nlpsol`` of ``ocp`` (stages read from its gap-closing rows), its record."""
        opts = {"structure_detection": "auto", "equality": [bool(v) for v in ocp.gap_mask],
                "fatrop.print_level": 0, "fatrop.tol": self.tol,
                "fatrop.max_iter": self.max_iter, "fatrop.mu_init": self.mu_init,
                **self.options}
        return _nlpsol(self.name, "fatrop", self.compiled, opts, ocp)


@dataclass(frozen=True)
class GaussNewtonSQP(SolverStrategy):
    """Gauss–Newton SQP on the condensed, scaled QP of :mod:`~.rti`.

    Parameters
    ----------
    max_iter
        SQP steps per sample: 1 is the real-time iteration (no convergence test, not
        converged); more: until the iterate is within ``tol`` of the solution by the
        contraction estimate of :func:`~.sqp.converged` (or ‖Δw‖∞ ≤ ``tol``), a failure if not
        within ``max_iter``.
    tol
        Convergence test on the iterate's estimated distance from the solution (V, A).
    compiled
        Compile the condensing and the bounds-only feedback to C.
    cached_only
        With ``compiled``: use the compiled condensing only if its build is cached, and
        never compile (what ``auto`` does: a first run stays uncompiled and says so).
    options
        Raw qpOASES options (``{"nWSR": 1}``) of the full QP, over the defaults: dense (the
        condensed QP has no sparsity worth exploiting), semidefinite Hessian (the L1 slacks
        carry no curvature), no ramping of the initial homotopy (with it, qpOASES' start
        divided by zero on the first QP of ``four-zone-split`` after its split, its inputs at
        their bounds: "initialisation failed", and every later hot start of that instance
        failed after it), a failed QP returns a non-zero code rather than an error. They
        do not reach the bounds-only QP (``bounds_first``).
    bounds_first
        Try the certified bounds-only QP (DAQP) before qpOASES
        (:func:`~.feedback.bounds_feedback_function`); False: qpOASES on every QP.
    budget
        With ``compiled``: the largest generated source of the condensing compiled (bytes);
        beyond, the condensing runs in CasADi's virtual machine and the record says why.
    """

    max_iter: int = 20
    tol: float = 1e-6
    compiled: bool = False
    cached_only: bool = False
    condensing: Condensing = Condensing.AUTO
    bounds_first: bool = True
    budget: float = MAX_SOURCE_BYTES
    options: Mapping[str, Any] = field(default_factory=dict, hash=False)

    @property
    def name(self) -> str:
        """``sqp`` / ``sqp-codegen``, or ``rti`` / ``rti-codegen`` for one step."""
        return ("rti" if self.max_iter == 1 else "sqp") + _suffix(self.compiled)

    @property
    def converged(self) -> bool:
        """False for the real-time iteration (one step per sample)."""
        return self.max_iter > 1

    def with_condensing(self, condensing: Condensing) -> SolverStrategy:
        """The same SQP condensing by ``condensing``."""
        return replace(self, condensing=condensing)

    def build(self, ocp: OCP) -> tuple[OCPSolver, SolverRecord]:
        """The SQP of ``ocp`` and its record."""
        opts = {"printLevel": "none", "sparse": False, "hessian_type": "semidef",
                "enableRamping": False, "error_on_fail": False, **self.options}
        condensing = resolve_condensing(ocp, self.condensing)
        split = self.max_iter == 1
        recipe = (symbolic_recipe(ocp, split)
                  if self.compiled and condensing is Condensing.SYMBOLIC else None)
        loaded = (recorded_functions(recipe, ("rti_prepare", "rti_objective"))
                  if recipe is not None else None)
        bounds = (recorded_functions(bounds_recipe(recipe), ("rti_bounds_feedback",))
                  if recipe is not None else None)
        if bounds is None:  # never compiled (or not compilable here): build everything
            loaded = None
        prep: Preparation = (preparation(ocp, condensing, split) if loaded is None
                             else SymbolicCondensing(ocp, split, compiled=loaded[0]))
        sqp = CondensedSQP(ocp, prep, opts, self.compiled, max_iter=self.max_iter,
                           tol=self.tol, cached_only=self.cached_only,
                           bounds_first=self.bounds_first, recipe=recipe,
                           compiled=None if loaded is None or bounds is None
                           else (loaded[1], bounds[0]), budget=self.budget)
        used = self.name if sqp.compiled or not self.compiled else replace(
            self, compiled=False).name
        fallback = sqp.fallback
        if fallback is None and sqp.bounds_fallback is not None:
            fallback = ("the bounds-only feedback runs in CasADi's virtual machine: "
                        + sqp.bounds_fallback)
        return sqp, SolverRecord(self.name, used, sqp.compiled, fallback, condensing.value)


RTI = GaussNewtonSQP(max_iter=1)
"""The real-time iteration: one SQP step per sample."""
AUTO_SQP = GaussNewtonSQP(compiled=True, cached_only=True)
"""The converged SQP as ``auto`` runs it on the symbolic condensing: compiled where its build
is cached (its one function of the whole horizon takes seconds to a minute to compile)."""
AUTO_STRUCTURED_SQP = GaussNewtonSQP(compiled=True, condensing=Condensing.STRUCTURED,
                                     budget=FIRST_RUN_BYTES)
"""The converged SQP as ``auto`` runs it on the structured condensing (a network): its stage
function, objective and bounds-only feedback compiled on the first run too, where their
source is within :data:`~.codegen.FIRST_RUN_BYTES` (a zone's problem, two-zone: compiled in
seconds; announced, booked under ``compile`` and cached by their recipe), since the stage
function in CasADi's virtual machine costs several times the compiled one at every
preparation (benchmarks/RESULTS.md). A larger one (four-zone as one problem, 1.1 MB and
6–11 s; a 16-bus ship, 4 MB and half a minute) runs in the virtual machine unless a
``-codegen`` run has cached it, and the record says so."""
LINEAR_STRATEGY = Fatrop(compiled=True)
"""The path whose cost grows linearly in the horizon (a Riccati recursion over the stages),
which ``auto`` picks for the larger problems."""


@dataclass(frozen=True)
class Auto(SolverStrategy):
    """The fastest path that returns the converged optimum (the default).

    The converged :class:`GaussNewtonSQP` when the condensed QP has at most ``sqp_size``
    variables, whenever the OCP carries ramp-rate rows (fatrop stalls short of its
    tolerance on those) and on a network (the structured condensing: fatrop's generated
    code for a network is tens of MB, beyond what is compiled, and fatrop in CasADi's virtual
    machine is an order of magnitude slower than the SQP on `four-zone`'s CS-II, over t_s;
    measured side by side in ``shipgrid bench --parts scale``), else
    :data:`LINEAR_STRATEGY`. On the symbolic condensing the SQP runs compiled when its
    compiled build is cached (``sqp-codegen`` built it once; :data:`AUTO_SQP`) and is never
    compiled by ``auto`` itself: compiling it takes seconds to a minute per configuration
    (benchmarks/RESULTS.md), so a first run stays uncompiled and its record says so. On the
    structured condensing ``auto`` compiles its functions on the first run too where their
    source is within :data:`~.codegen.FIRST_RUN_BYTES` (:data:`AUTO_STRUCTURED_SQP`). Both
    return the converged optimum (``shipgrid bench`` checks them against IPOPT).

    Parameters
    ----------
    sqp_size
        Largest condensed QP (N_p × (decision inputs + slacks) variables) for the SQP.
    condensing
        How the SQP, when picked, condenses (:class:`Condensing`).
    options
        Raw options handed to the strategy picked.
    """

    sqp_size: int = AUTO_SQP_SIZE
    condensing: Condensing = Condensing.AUTO
    options: Mapping[str, Any] = field(default_factory=dict, hash=False)

    @property
    def name(self) -> str:
        """``auto``."""
        return "auto"

    def resolve(self, ocp: OCP) -> SolverStrategy:
        """The SQP or compiled fatrop, by the structure and size of ``ocp`` (:meth:`reason`)."""
        if not self._sqp(ocp):
            picked: SolverStrategy = LINEAR_STRATEGY
        elif resolve_condensing(ocp, self.condensing) is Condensing.STRUCTURED:
            picked = AUTO_STRUCTURED_SQP
        else:
            picked = AUTO_SQP.with_condensing(self.condensing)
        return picked.with_options(self.options) if self.options else picked

    def _sqp(self, ocp: OCP) -> str | None:
        """Why the SQP is picked for ``ocp``, or None where fatrop-codegen is."""
        size = ocp.horizon * (ocp.nu + ocp.layout.ns)
        if ocp.ramped_columns:
            return "the problem has ramp-rate rows, on which fatrop stalls"
        if resolve_condensing(ocp, self.condensing) is Condensing.STRUCTURED:
            return ("a network: the SQP condenses it stage by stage, where fatrop's code is "
                    "too large to compile")
        if size <= self.sqp_size:
            return f"its condensed QP has {size} ≤ {self.sqp_size} variables"
        return None

    def reason(self, ocp: OCP) -> str:
        """Why :meth:`resolve` picks what it picks for ``ocp``, in words."""
        why = self._sqp(ocp)
        if why is not None:
            return why
        size = ocp.horizon * (ocp.nu + ocp.layout.ns)
        return (f"its condensed QP has {size} > {self.sqp_size} variables, where fatrop's "
                "Riccati recursion is faster than the dense QP")

    def with_condensing(self, condensing: Condensing) -> SolverStrategy:
        """``auto`` whose SQP, when picked, condenses by ``condensing``."""
        return replace(self, condensing=condensing)

    def build(self, ocp: OCP) -> tuple[OCPSolver, SolverRecord]:
        """The solver of the strategy picked for ``ocp``; the record names ``auto``."""
        solver, record = self.resolve(ocp).build(ocp)
        return solver, replace(record, requested=self.name, reason=self.reason(ocp))


_NAMED: tuple[tuple[SolverStrategy, str], ...] = (
    (Auto(), f"sqp for condensed QPs of up to {AUTO_SQP_SIZE} variables, with ramp limits or "
             "on a network (compiled where sqp-codegen's build is cached, and on a network "
             "on its first run too where the generated code is small), else "
             "fatrop-codegen (the default): the fastest converged path without a compile "
             "step of its own; the solver line says why"),
    (Ipopt(), "IPOPT (interior point, sparse LDLᵀ by MUMPS, exact Hessian), functions in "
              "CasADi's virtual machine: the reference"),
    (Ipopt(compiled=True), "IPOPT with the NLP's functions compiled to C"),
    (Fatrop(), "fatrop (interior point exploiting the stage structure by a Riccati "
               "recursion, exact Hessian)"),
    (Fatrop(compiled=True), "fatrop with the NLP's functions compiled to C"),
    (RTI, "real-time iteration: one Gauss–Newton SQP step per sample on the condensed, "
          "scaled QP (DAQP on its bounds alone where certified, else qpOASES), condensing in "
          "CasADi's virtual machine (and NumPy, condensed by stage blocks); not converged at "
          "every sample"),
    (replace(RTI, compiled=True), "real-time iteration with the condensing (the symbolic one, "
                                  "or the stage function of the structured one) compiled to C"),
    (GaussNewtonSQP(), "the real-time iteration's Gauss–Newton SQP step repeated until the "
                       "iterate is within 1e-6 of the solution (contraction estimate): "
                       "converged at every sample"),
    (GaussNewtonSQP(compiled=True), "converged Gauss–Newton SQP with the condensing (or its "
                                    "stage function) compiled to C"),
)
STRATEGIES: dict[str, SolverStrategy] = {s.name: s for s, _ in _NAMED}
"""The named strategies, by the name ``nmpc.solver`` and ``--solver`` accept (the values of
:class:`~shipgrid.controllers.settings.SolverName`, in its order)."""
SOLVERS: dict[str, str] = {s.name: text for s, text in _NAMED}
"""The same names, each with its one-line description (docs/scenarios.md §4.1)."""
PATHS: dict[str, SolverStrategy] = {n: s for n, s in STRATEGIES.items() if not isinstance(s, Auto)}
"""The named strategies other than ``auto``: every path ``shipgrid bench`` times."""


def parse_solver(name: object, where: str = "nmpc.solver") -> SolverStrategy:
    """The strategy named ``name`` (a key of :data:`SOLVERS`).

    Raises
    ------
    ConfigError
        Naming ``where`` and the accepted names, if ``name`` is none of them.
    """
    if isinstance(name, str) and name in STRATEGIES:
        return STRATEGIES[name]
    raise ConfigError(f"{where} must be one of {sorted(STRATEGIES)}, got {name!r}")


def chosen_strategy(settings: NMPCSettings) -> SolverStrategy:
    """The strategy ``settings.solver`` names, condensing by ``settings.condensing``."""
    return parse_solver(settings.solver).with_condensing(settings.condensing)
