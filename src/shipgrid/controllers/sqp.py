"""The Gauss–Newton SQP on the condensed QP: its iteration, its convergence test, its phases.

One step prepares the condensed QP at the iterate (:mod:`shipgrid.controllers.rti`, or
:mod:`shipgrid.controllers.structured`) and feeds it back with the measured state
(:mod:`shipgrid.controllers.feedback`); the real-time iteration takes one step per sample,
the converged SQP repeats it until :func:`converged`.
"""

from __future__ import annotations

import logging
import math
import time
from functools import cached_property
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from .codegen import MAX_SOURCE_BYTES, compiled_functions
from .evaluation import BufferedFunction, Solution, quiet_stdout
from .feedback import bounds_feedback_function, feedback_flops, full_feedback_function
from .ocp import OCP
from .rti import Preparation, objective_function

log = logging.getLogger(__name__)


BOUNDS_OPTIMIZATION = "-O2"
"""The compiler's optimisation level for the bounds-only feedback (its own library).

Chosen by measurement in the closed loop (benchmarks/RESULTS.md): its feedback phase is faster
than at the default -O1, and it compiles as fast (it is small, mostly loops over sparse
products). The preparation's straight-line code stays at the default
(:data:`~.codegen.OPTIMIZATION`)."""


def bounds_recipe(recipe: str) -> str:
    """The recipe of the bounds-only feedback of the preparation built from ``recipe``.

    It is compiled into a library of its own (it links DAQP) at :data:`BOUNDS_OPTIMIZATION`,
    recorded under this recipe (which names the level).
    """
    return f"{recipe} | rti_bounds_feedback {BOUNDS_OPTIMIZATION}"


SAFETY = 0.1
"""κ of :func:`converged`: the contraction estimate must be ≤ κ · tol.

Hairer & Wanner (*Solving ODEs II*, IV.8) put κ between 1e-1 and 1e-2 in the same test of
simplified Newton iterations. The rate is estimated from two steps, and after the first step
from the warm start, which is not yet in the linear regime, the estimate is too small: by up
to 2.5× on the paper's CS-II closed loop (its iterates then 1.6e-6 from the solution with
κ = 1); κ = 0.1 covers that tenfold."""


def converged(step: float, previous: float, tol: float) -> bool:
    """Whether the SQP has converged after a step of ‖Δw_k‖∞ = ``step``.

    The full-step Gauss–Newton SQP is a fixed-point iteration w_{k+1} = Φ(w_k) that contracts
    linearly near the solution w* (the residuals are small; the constraints' curvature is
    left out of H). Its rate is estimated from the last two steps, Θ_k = ‖Δw_k‖ / ‖Δw_{k−1}‖,
    and for a contraction of rate Θ < 1 the iterate's distance from the fixed point is
    bounded a posteriori by (Banach; the stopping test of simplified Newton iterations in
    Hairer & Wanner, *Solving ODEs II*, IV.8)::

        ‖w_k − w*‖ ≤ Θ_k / (1 − Θ_k) · ‖Δw_k‖

    Converged when that estimate is ≤ κ · ``tol`` (κ = :data:`SAFETY`, for a rate estimated
    up to 1/κ too small), or when the step itself is ≤ ``tol`` (the only test after the first
    step, whose rate is unknown, ``previous`` = ∞; and the floor where the steps stop
    shrinking at rounding level). Where the estimate holds and Θ ≤ 1/2 the returned iterate
    is within ``tol``; a slower contraction stopped by the step test is within
    Θ/(1 − Θ) · tol.

    Parameters
    ----------
    step, previous
        ‖Δw_k‖∞ and ‖Δw_{k−1}‖∞ (V, A); ``previous`` = ∞ before the second step.
    tol
        The tolerance on the returned iterate's distance from the solution (V, A).
    """
    if step <= tol:
        return True
    if not math.isfinite(previous):
        return False
    rate = step / previous
    return rate < 1 and rate / (1 - rate) * step <= SAFETY * tol


class PhaseTimes(NamedTuple):
    """Wall times (s) of one solve split as acados splits the real-time iteration.

    Attributes
    ----------
    prepare
        The preparation phase: linearising and condensing at the shifted iterate, which needs
        no measurement (it could run before the measurement arrives).
    feedback
        Everything after the measurement: the QP's initial-state terms, the QP, the
        expansion, and, for the converged SQP, its further steps.
    """

    prepare: float
    feedback: float


class CondensedSQP:
    """Gauss–Newton SQP on the condensed QP: prepare (condense), feed back (QP, expand).

    The real-time iteration (``max_iter`` = 1) is split: prepared at the shifted iterate's
    own initial state, fed back with the measured one. The converged SQP condenses at the
    measured state at every step (its preparation needs no derivatives in x̂, and its later
    steps need the measurement anyway).

    Each feedback first tries the bounds-only QP (:func:`~.feedback.bounds_feedback_function`)
    while the last answer had no binding row, and takes its answer where it is certified;
    else qpOASES solves the full QP (:func:`~.feedback.full_feedback_function`). The first QP
    is the full one.

    Parameters
    ----------
    ocp
        The problem.
    preparation
        Its preparation phase (:class:`~.rti.SymbolicCondensing` or
        :class:`~shipgrid.controllers.structured.StructuredCondensing`), split (derivatives
        in x̂) for the real-time iteration and only then.
    qp_options
        Options of the qpOASES ``conic``; ``error_on_fail`` must stay False: a failed QP then
        gives a non-zero return code, which fails the solve.
    codegen
        Compile the preparation's CasADi function and the objective, and in a library of its
        own the bounds-only feedback, to C (each falls back to CasADi's virtual machine
        without a compiler: :attr:`compiled` says whether the preparation runs compiled,
        :attr:`fallback` why not, :attr:`bounds_fallback` why the bounds-only feedback does
        not).
    max_iter
        SQP steps per solve: 1 is the real-time iteration (no convergence test).
    tol
        With ``max_iter`` > 1: converged when the iterate is within tol (V, A) of the fixed
        point by the contraction estimate, or a step has ‖Δw‖∞ ≤ tol (:func:`converged`); not
        converged after ``max_iter`` steps is a failure.
    cached_only
        With ``codegen``: load the compiled functions only if their build is cached, never
        compile (:attr:`fallback` then says that none is cached yet).
    bounds_first
        Try the certified bounds-only QP before qpOASES; False: qpOASES on every QP.
    recipe
        With ``codegen``: what the preparation and the objective were built from
        (:func:`~.rti.symbolic_recipe`), under which the compiled build found is recorded.
    compiled
        The compiled objective and bounds-only feedback, loaded with the preparation's
        compiled build by their recipes (:func:`bounds_recipe`; the preparation already
        evaluates its compiled function): nothing is built or compiled.
    budget
        With ``codegen``: the largest generated source of the condensing compiled (bytes,
        :func:`~.codegen.compiled_library`); beyond, it runs in CasADi's virtual machine
        and :attr:`fallback` says why.

    Attributes
    ----------
    last_phases
        The :class:`PhaseTimes` of the last solve of the real-time iteration; None for the
        converged SQP.
    qp_counts
        How many QPs so far were answered by the certified bounds-only QP (``"bounds"``) and
        by qpOASES on the full QP (``"full"``).
    """

    def __init__(self, ocp: OCP, preparation: Preparation, qp_options: dict[str, Any],
                 codegen: bool, max_iter: int = 1, tol: float = 1e-6,
                 cached_only: bool = False, bounds_first: bool = True,
                 recipe: str | None = None,
                 compiled: tuple[ca.Function, ca.Function] | None = None,
                 budget: float = MAX_SOURCE_BYTES) -> None:
        self.split = max_iter == 1
        if preparation.split != self.split:
            raise ValueError("the real-time iteration needs a split preparation, the converged "
                             "SQP an unsplit one")
        self.max_iter, self.tol = max_iter, tol
        self._nx = ocp.model.nx
        # the feedback evaluates the cost at the parameters the preparation had, whose x̂ is
        # the iterate's own x_0 where the step is split: exact only for a cost free of x̂
        if self.split and ca.depends_on(ocp.nlp["f"], ocp.nlp["p"][:self._nx]):
            raise ValueError("the cost depends on the measured state: the RTI cannot split "
                             "this OCP")
        self.compiled = compiled is not None
        self.fallback: str | None = None
        self.bounds_fallback: str | None = None
        if compiled is None:
            objective = objective_function(ocp)
            bounds = bounds_feedback_function(ocp, preparation.sparsities, objective)
            if codegen:
                (function, c_objective), self.fallback = compiled_functions(
                    (preparation.function, objective), cached_only, recipe,
                    label="the controller's condensing", budget=budget)
                if self.fallback is None:
                    self.compiled = True
                    preparation.bind(function)
                elif not cached_only:
                    log.warning("rti: %s; condensing in CasADi's virtual machine",
                                self.fallback)
                # its own library: it links DAQP, which the condensing does not need
                (bounds,), self.bounds_fallback = compiled_functions(
                    (bounds,), cached_only, None if recipe is None else bounds_recipe(recipe),
                    BOUNDS_OPTIMIZATION, label="the controller's feedback phase")
                if self.bounds_fallback is not None and not cached_only:
                    log.warning("rti: %s; the bounds-only feedback in CasADi's virtual "
                                "machine", self.bounds_fallback)
                objective = c_objective
        else:
            objective, bounds = compiled
        self._prepare = preparation
        # the feedback reads the iterate and the parameters the preparation was evaluated at
        # (checked above), the preparation's outputs and Δx̂ in place
        self._dx = np.zeros(self._nx if self.split else 0)
        shared = {**preparation.outputs, "w0": preparation.inputs["w"],
                  "p": preparation.inputs["p"], "dx": self._dx}
        self._bounds = BufferedFunction(bounds, shared=shared)
        self._full = BufferedFunction(
            full_feedback_function(ocp, preparation.sparsities, objective, qp_options),
            shared=shared)
        self._x0 = ocp.x_index(0)
        self._evaluated = False
        self._bounds_first = bounds_first
        self._try_bounds = False  # the first QP is the full one
        self.qp_counts = {"bounds": 0, "full": 0}
        self.last_phases: PhaseTimes | None = None

    @cached_property
    def flops(self) -> dict[str, int]:
        """Estimated flops of one step: the preparation's and the feedback's.

        Counted when asked: the count walks every instruction of the preparation.
        """
        return {"prepare": self._prepare.flops,
                "feedback": feedback_flops(self._prepare.sparsities)}

    def solve(self, w0: FloatArray, p: FloatArray) -> Solution:
        """SQP steps w⁺ = w + Δw* from ``w0`` (the equations are in :mod:`~.rti`).

        One for the real-time iteration, else until :func:`converged`. The real-time
        iteration's step is prepared at ``w0``'s own initial state and fed back with the
        measured one (``p``'s); :attr:`last_phases` holds the times of both phases.
        """
        tic = time.perf_counter()
        w, w_in, p_in = w0, self._prepare.inputs["w"], self._prepare.inputs["p"]
        w_in[:] = w0
        p_in[:] = p
        if self.split:  # prepared at the iterate's own x_0; Δx̂ = x̂ − x_0
            nx = self._nx
            p_in[:nx] = w_in[self._x0]
            np.subtract(p[:nx], p_in[:nx], out=self._dx)
        self._prepare.evaluate()
        prepared = time.perf_counter()
        previous, objective = math.inf, math.nan
        try:
            for k in range(1, self.max_iter + 1):
                if k > 1:
                    w_in[:] = w
                    self._prepare.evaluate()
                answer = self._feed_back()
                step = math.nan if answer is None else float(answer["step"][0])
                if answer is None or not math.isfinite(step):
                    return Solution(w=np.array(w, float), objective=math.nan, success=False,
                                    status="qp_failed", iterations=k)
                w, objective = answer["w"].copy(), float(answer["f"][0])
                if self.max_iter == 1 or converged(step, previous, self.tol):
                    return Solution(w=w, objective=objective, success=True,
                                    status="qp_solved" if self.max_iter == 1
                                    else "converged", iterations=k)
                previous = step
            return Solution(w=w, objective=objective, success=False, status="max_iter",
                            iterations=self.max_iter)
        finally:
            if self.split:
                self.last_phases = PhaseTimes(prepared - tic, time.perf_counter() - prepared)

    def _feed_back(self) -> dict[str, FloatArray] | None:
        """One feedback from the prepared iterate, its parameters and Δx̂ (read in place).

        Its outputs (w, step, f), or None if the QP failed.
        """
        if self._try_bounds and self._bounds() and self._bounds.outputs["certified"][0]:
            self.qp_counts["bounds"] += 1
            return self._bounds.outputs
        if self._evaluated:
            ok = self._full()
        else:  # the first evaluation creates another qpOASES instance, which prints
            with quiet_stdout():
                ok = self._full()
            self._evaluated = True
        self.qp_counts["full"] += 1
        self._try_bounds = self._bounds_first and bool(self._full.outputs["free"][0])
        return self._full.outputs if ok else None
