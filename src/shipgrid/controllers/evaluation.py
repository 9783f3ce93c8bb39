"""Calling CasADi functions from the control loop without per-call conversions.

The module also holds what one solve of the OCP returns.

A CasADi function called from Python with NumPy arguments converts every argument to a
``DM`` and every result back, which costs more than the whole condensed QP of a real-time
iteration (benchmarks/RESULTS.md). :class:`BufferedFunction` evaluates through
``Function.buffer()`` instead: the inputs and outputs are NumPy arrays allocated once, that
CasADi reads and writes in place.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, NamedTuple, Protocol

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray


def called_functions(function: ca.Function) -> list[ca.Function]:
    """The function each call instruction of an SX ``function`` calls, one per call.

    A function called (never inlined) at several places appears once per place; none for a
    function with no calls, or one that is not an SX function.
    """
    if not function.is_a("SXFunction"):
        return []
    calls = [k for k in range(function.n_instructions())
             if function.instruction_id(k) == ca.OP_CALL]
    if not calls:
        return []
    sx = function.instructions_sx()
    return [sx[k].which_function() for k in calls]


@contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level writes to stdout.

    qpOASES prints a copyright banner whenever a solver instance is created, ignoring
    ``printLevel``.
    """
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # a captured or replaced stdout
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                os.dup2(saved, fd)
    finally:
        os.close(saved)


class BufferedFunction:
    """A CasADi function evaluated in place on NumPy buffers.

    Parameters
    ----------
    function
        The function; every input and output is read and written as its nonzeros (dense
        vectors for the solvers and functions of this package).
    constants
        Inputs that never change (e.g. a problem's bounds), written once.
    shared
        Inputs read in place from these arrays (e.g. another function's outputs), by name;
        each must have the input's number of nonzeros.
    results
        Outputs written in place into these arrays, by name (e.g. blocks that NumPy then
        works on); each must be contiguous with the output's number of nonzeros.

    Notes
    -----
    The outputs are views of buffers that the next call overwrites: copy what must be kept.
    """

    def __init__(self, function: ca.Function, constants: dict[str, ArrayLike] | None = None,
                 shared: dict[str, FloatArray] | None = None,
                 results: dict[str, FloatArray] | None = None) -> None:
        self.function = function
        self._buffer, self._trigger = function.buffer()
        shared, results = shared or {}, results or {}
        self.inputs = {name: shared[name] if name in shared else np.zeros(function.nnz_in(i))
                       for i, name in enumerate(function.name_in())}
        for i, name in enumerate(function.name_in()):
            if self.inputs[name].shape != (function.nnz_in(i),):
                raise ValueError(f"shared input {name!r} has {self.inputs[name].size} entries, "
                                 f"the function reads {function.nnz_in(i)}")
        for i, name in enumerate(function.name_out()):
            if name in results and (results[name].size != function.nnz_out(i)
                                    or not results[name].flags.c_contiguous):
                raise ValueError(f"result {name!r} has {results[name].size} entries or is not "
                                 f"contiguous, the function writes {function.nnz_out(i)}")
        self.outputs = {name: results[name].reshape(-1) if name in results
                        else np.zeros(function.nnz_out(i))
                        for i, name in enumerate(function.name_out())}
        for i, name in enumerate(function.name_in()):
            # casadi's stubs list the buffer's size, which SWIG takes from the buffer itself
            self._buffer.set_arg(i, self.inputs[name].data)  # type: ignore[call-arg]
        for i, name in enumerate(function.name_out()):
            self._buffer.set_res(i, self.outputs[name].data)  # type: ignore[call-arg]
        for name, value in (constants or {}).items():
            self.inputs[name][:] = np.asarray(value, float).reshape(-1)

    def __call__(self, **inputs: ArrayLike) -> bool:
        """Write ``inputs`` (the others keep their last value), evaluate; True on success.

        Success is CasADi's return code 0; a QP solver that fails returns non-zero, and so does a
        function that calls it.
        """
        for name, value in inputs.items():
            self.inputs[name][:] = value
        try:
            self._trigger()
        except SystemError as err:
            # an exception raised by Python code that CasADi calls back during the
            # evaluation (a signal handler's KeyboardInterrupt when IPOPT checks for
            # interrupts) reaches us wrapped in a SystemError: raise the original
            if err.__cause__ is None:
                raise
            raise err.__cause__ from None
        return self._buffer.ret() == 0

    def stats(self) -> dict[str, Any]:
        """The function's statistics of the last evaluation.

        For a solver: its return status, iterations...
        """
        return dict(self._buffer.stats())


class Solution(NamedTuple):
    """One solve of the OCP.

    A named tuple: one is made at every sample, and a named tuple is quicker to make than a
    frozen dataclass.

    Attributes
    ----------
    w
        The primal solution (a copy, safe to keep).
    objective
        The NLP's cost at ``w``.
    success
        Whether the solver reports success (for a real-time iteration: the QP was solved).
    status
        The solver's own return status.
    iterations
        Solver iterations (SQP steps for a real-time iteration).
    lam_g, lam_x
        Multipliers of the constraints and bounds, when the solver gives them.
    """

    w: FloatArray
    objective: float
    success: bool
    status: str
    iterations: int
    lam_g: FloatArray | None = None
    lam_x: FloatArray | None = None


class OCPSolver(Protocol):
    """What the NMPC needs of a solver.

    The OCP's solution from a guess and parameters (the bounds are the OCP's, held by the
    solver).
    """

    def solve(self, w0: FloatArray, p: FloatArray) -> Solution:
        """Solve from the initial guess ``w0`` with parameters ``p``."""
        ...
