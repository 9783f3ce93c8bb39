"""The run's wall clock: each part's seconds, compilations booked apart; one BLAS thread."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

from ..controllers.codegen import compile_clock
from ..results import WallClock


@contextmanager
def timed(clock: WallClock, part: str) -> Iterator[None]:
    """Book the seconds of the block under ``part`` of ``clock``, its compilations apart.

    A compilation inside (writing generated C, running the compiler) is booked under
    ``compile``, never as the time of what it was compiled for.
    """
    tic = time.perf_counter()
    with compile_clock() as compiled:
        yield
    clock.book(part, time.perf_counter() - tic - compiled[0])
    clock.book("compile", compiled[0])


@contextmanager
def building(clock: WallClock) -> Iterator[None]:
    """Book the block as the run's build (before t = 0), compilations and plant apart.

    What the block books as plant time itself (the plant integrators' build, with
    :func:`timed`) stays plant time; every compilation inside, nested clocks included,
    is booked once under ``compile``.
    """
    tic = time.perf_counter()
    plant, compiled_before = clock.plant, clock.compile
    with compile_clock() as compiled:
        yield
    clock.compile = compiled_before + compiled[0]
    clock.build += time.perf_counter() - tic - compiled[0] - (clock.plant - plant)


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with the BLAS libraries (NumPy's OpenBLAS) on one thread.

    The controllers' linear algebra works on blocks far too small for threads to pay: on a
    loaded machine, BLAS threads that compete with the plant's and the solver's own make a
    step several times slower and its worst case an overrun (benchmarks/RESULTS.md, "One BLAS
    thread"). The previous limits are restored after the block.
    """
    with threadpool_limits(limits=1, user_api="blas"):
        yield
