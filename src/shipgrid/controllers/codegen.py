"""C code generation of CasADi functions, compiled once and cached by content hash.

CasADi writes the C code of an NLP's oracle functions (objective, constraints, their
derivatives, the Hessian of the Lagrangian), or of any plain functions (the SQP's symbolic
condensing, or the stage function of its structured one); the machine's C compiler turns it
into a shared library, which the solver then loads instead of evaluating CasADi's
expression graphs. The
library is cached under ``$SHIPGRID_CACHE`` (default ``$XDG_CACHE_HOME/shipgrid`` or
``~/.cache/shipgrid``), outside any working tree, named by the SHA-256 of the C source, the
compiler and its flags — so an NLP is compiled once per machine, and a changed NLP can never
load a stale library (plain functions are named by their serialization instead, which
determines their C and is quicker to write).
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import ShipgridError
from .evaluation import called_functions

FLAGS = ("-fPIC", "-shared")
"""The compiler's flags besides the optimisation level."""

OPTIMIZATION = "-O1"
"""The default optimisation level: several times faster evaluations than CasADi's virtual
machine, where -O2, -O3 and -Os take several times longer to compile the large straight-line
functions for no speed measured beyond the machine's noise (benchmarks/RESULTS.md). A caller
may ask for another level where it measured one better (the SQP's bounds-only feedback)."""


@cache
def casadi_libraries() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The compiler's arguments before and after the source for code that calls DAQP.

    CasADi generates a DAQP ``conic`` as calls into DAQP; its wheel ships DAQP's headers
    (``include/``) and a static, position-independent DAQP library (``libdaqpstat.a``), so
    the library built needs nothing at run time. They are passed only where the source
    includes DAQP's header, and are not part of a library's name: they are CasADi's, whose
    version is. Without them: no arguments (compiling code that calls DAQP then fails, and
    the caller falls back to CasADi's virtual machine for that code alone).
    """
    root = Path(ca.__file__).resolve().parent
    archive = root / "libdaqpstat.a"
    if not (archive.is_file() and (root / "include" / "daqp").is_dir()):
        return (), ()
    return (f"-I{root / 'include'}",), (str(archive), "-lm")


MAX_SOURCE_BYTES = 5_000_000
"""Larger generated sources are not compiled: the compile time grows faster than the source
(seconds for the paper's CS-I condensing, tens of seconds for its CS-II one, minutes beyond
this size; benchmarks/RESULTS.md), for a gain that shrinks as the solver's own work grows."""


FIRST_RUN_BYTES = 800_000
"""The largest generated source a default (``auto``) path compiles on a first run, for a
build within 10 s. The compile time grows at least in proportion to the source, 5–9 s a MB
(benchmarks/RESULTS.md: the structured condensing of two-zone, 0.27 MB, of four-zone,
1.16 MB, and of the 16-bus ship as one problem, 3.95 MB), so this much compiles in at most
≈ 7 s and leaves the rest of the 10 s to the build and the feedback's compile. A larger
source is compiled by the ``-codegen`` paths only, which the user asks for (and then found
cached by ``auto``); the default runs it in CasADi's virtual machine and says so."""


BYTES_PER_INSTRUCTION = 25.0
"""Generated C per SX instruction (:func:`_instructions`), about 25 bytes (24.6–26.5 on the
paper and two-zone condensing functions): a source clearly beyond :data:`MAX_SOURCE_BYTES` is
refused from its instruction count, without the seconds it takes to write it."""


class CodegenError(ShipgridError):
    """No C compiler, or the generated code did not compile."""


announcements = logging.getLogger("shipgrid.compile")
"""Where every compilation is announced, before it starts and when it ends (INFO): the
command line prints them (``compiling the plant for this grid, once: …``)."""

_compile_time = threading.local()


def _booked() -> list[float]:
    stack: list[float] | None = getattr(_compile_time, "stack", None)
    if stack is None:
        stack = _compile_time.stack = []
    return stack


@contextmanager
def compile_clock() -> Iterator[list[float]]:
    """Collect the seconds spent compiling (writing the C, running the compiler) inside.

    Yields a one-element list that holds, once the block ends, the compile time of this
    thread inside it, so that a caller books it under its own key and never as the time of
    what it was compiled for. Clocks nest: an inner one's time counts in the outer one too.
    """
    stack = _booked()
    stack.append(0.0)
    box = [0.0]
    try:
        yield box
    finally:
        box[0] = stack.pop()
        if stack:
            stack[-1] += box[0]


def _book(seconds: float) -> None:
    stack = _booked()
    if stack:
        stack[-1] += seconds


def cache_dir() -> Path:
    """Where compiled libraries are kept."""
    root = os.environ.get("SHIPGRID_CACHE")
    if root:
        return Path(root) / "codegen"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "shipgrid" / "codegen"


def compiler() -> str | None:
    """The C compiler: ``$CC``, else ``gcc`` or ``cc`` on the PATH, else None."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    return shutil.which("gcc") or shutil.which("cc")


def _write_source(functions: tuple[ca.Function, ...], src: Path) -> None:
    """Write the C source of ``functions`` into the file ``src``.

    The source holds an NLP solver's oracle functions, or the given plain functions (each
    callable by its name). CasADi writes the file named by the generator into the folder its
    prefix names (the process's working directory is left alone: other threads may run); an
    NLP solver's functions are those its ``generate_dependencies`` writes, in its order: the
    oracle, then every function the solver holds, by name.
    """
    if len(functions) == 1 and functions[0].is_a("Nlpsol", True):
        (solver,) = functions
        functions = (solver.oracle(), *(solver.get_function(n) for n in solver.get_function()))
    gen = ca.CodeGenerator(src.name)
    for fn in functions:
        gen.add(fn)
    gen.generate(f"{src.parent}{os.sep}")


def _instructions(function: ca.Function) -> int:
    """The instructions the C of ``function`` holds, about one line each.

    An SX function's own, where each call to another function also copies that function's
    arguments and results (one line per nonzero), and each function it calls once; any
    other function's own (an MX function's nodes, none for a map) and each function it
    holds once (a map's code is its function's, called in a loop).
    """
    if not function.is_a("SXFunction"):
        own = function.n_instructions() if function.is_a("MXFunction") else 0
        return own + sum(_instructions(function.get_function(name))
                         for name in function.get_function())
    calls = called_functions(function)
    distinct = {fn.name(): fn for fn in calls}
    return (function.n_instructions() + sum(fn.nnz_in() + fn.nnz_out() for fn in calls)
            + sum(_instructions(fn) for fn in distinct.values()))


def _estimated_bytes(functions: tuple[ca.Function, ...]) -> float:
    """The generated C of the plain ``functions`` (not NLP solvers), from their instructions."""
    return BYTES_PER_INSTRUCTION * sum(_instructions(fn) for fn in functions
                                       if not fn.is_a("Nlpsol", True))


def _checked_compiler(functions: tuple[ca.Function, ...]) -> tuple[str, float]:
    """The compiler, if there is one and the source of ``functions`` is not too large.

    Returns the compiler and the source's estimated size (bytes, :func:`_estimated_bytes`).

    Raises
    ------
    CodegenError
        If there is no compiler or the source would be clearly larger than
        :data:`MAX_SOURCE_BYTES` (estimated from the instruction count).
    """
    cc = compiler()
    if cc is None:
        raise CodegenError("no C compiler found (set CC, or install gcc)")
    estimate = _estimated_bytes(functions)
    if estimate > 1.5 * MAX_SOURCE_BYTES:
        raise CodegenError(f"the generated code would be about {estimate / 1e6:.0f} MB (more "
                           f"than {MAX_SOURCE_BYTES / 1e6:.0f} MB)")
    return cc, estimate


def _write(functions: tuple[ca.Function, ...], tmp: Path) -> bytes:
    """Write the C source of ``functions`` as ``tmp/nlp.c``; return it.

    Raises
    ------
    CodegenError
        If the source is larger than :data:`MAX_SOURCE_BYTES`.
    """
    src = tmp / "nlp.c"
    _write_source(functions, src)
    code = src.read_bytes()
    if len(code) > MAX_SOURCE_BYTES:
        raise CodegenError(f"the generated code is {len(code) / 1e6:.1f} MB (more than "
                           f"{MAX_SOURCE_BYTES / 1e6:.0f} MB)")
    return code


def _digest(content: bytes, cc: str, optimization: str = OPTIMIZATION) -> str:
    """The name of what ``content`` builds with compiler ``cc`` at ``optimization``.

    The SHA-256 of it, the compiler, its flags and CasADi's version (24 hex digits).
    """
    version: str = ca.__version__  # type: ignore[attr-defined]  # not in casadi's stubs
    return hashlib.sha256(content + cc.encode() + " ".join((optimization, *FLAGS)).encode()
                          + version.encode()).hexdigest()[:24]


def _library(functions: tuple[ca.Function, ...], tmp: Path,
             optimization: str = OPTIMIZATION) -> tuple[Path, float]:
    """The cached library's path for ``functions`` (which may not exist yet).

    Named by the SHA-256 of what determines the generated C, the compiler, its flags and
    CasADi's version: for plain functions their serialization (every operation, sparsity and
    name; several times faster than writing the C), for an NLP solver the C of its oracle
    functions (written into ``tmp``). Returned with the source's estimated size (bytes).
    """
    cc, estimate = _checked_compiler(functions)
    if any(fn.is_a("Nlpsol", True) for fn in functions):
        content = b"c:" + _write(functions, tmp)
    else:
        content = b"s:" + "".join(fn.serialize() for fn in functions).encode()
    return cache_dir() / f"nlp_{_digest(content, cc, optimization)}.so", estimate


def cached_library(*functions: ca.Function, optimization: str = OPTIMIZATION) -> Path | None:
    """The library :func:`compiled_library` would return, if it is cached; else None.

    Nothing is compiled.

    Raises
    ------
    CodegenError
        If there is no compiler or the source is too large to be compiled.
    """
    with tempfile.TemporaryDirectory(prefix="shipgrid-cg-") as tmp:
        out, _ = _library(functions, Path(tmp), optimization)
    return out if out.is_file() else None


def compiled_library(*functions: ca.Function, optimization: str = OPTIMIZATION,
                     label: str | None = None, budget: float = MAX_SOURCE_BYTES) -> Path:
    """The shared library of one NLP solver's functions, or of plain ``functions``.

    It is compiled (at ``optimization``, e.g. ``"-O1"``) if not yet cached and its source
    is estimated within ``budget`` bytes (:data:`FIRST_RUN_BYTES` for the default paths):
    announced on :data:`announcements` as ``label`` (default: the functions' names) before
    and after, and its seconds booked on every open :func:`compile_clock`.

    Raises
    ------
    CodegenError
        If there is no compiler, the source is beyond the budget or compilation fails.
    """
    with tempfile.TemporaryDirectory(prefix="shipgrid-cg-") as tmp:
        out, estimate = _library(functions, Path(tmp), optimization)
        if out.is_file():
            return out
        if estimate > budget:
            raise CodegenError(f"its generated code would be about {estimate / 1e6:.1f} MB, "
                               f"more than the {budget / 1e6:.1f} MB a first run compiles "
                               "(the -codegen path compiles it once)")
        what = label or ", ".join(fn.name() for fn in functions)
        announcements.info("compiling %s, once (cached for later runs) ...", what)
        tic = time.perf_counter()
        try:
            _compile(functions, Path(tmp), out, optimization)
        finally:
            seconds = time.perf_counter() - tic
            _book(seconds)
        announcements.info("compiled %s in %.1f s", what, seconds)
        return out


def _compile(functions: tuple[ca.Function, ...], tmp: Path, out: Path,
             optimization: str) -> None:
    """Write (if not yet written into ``tmp``) and compile the C of ``functions`` to ``out``.

    Raises
    ------
    CodegenError
        If the source is too large or compilation fails.
    """
    src = tmp / "nlp.c"
    if not src.is_file():
        _write(functions, tmp)
    out.parent.mkdir(parents=True, exist_ok=True)
    lib = tmp / "nlp.so"
    before, after = (casadi_libraries() if b"#include <daqp/api.h>" in src.read_bytes()
                     else ((), ()))
    proc = subprocess.run([str(compiler()), optimization, *FLAGS, *before, str(src), "-o",
                           str(lib), *after], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise CodegenError(f"compiling the NLP failed: {proc.stderr.strip()[:500]}")
    fd, part = tempfile.mkstemp(dir=out.parent, suffix=".so.part")
    os.close(fd)
    shutil.copyfile(lib, part)
    os.replace(part, out)  # atomic: concurrent builders race harmlessly


def compiled_functions(functions: tuple[ca.Function, ...], cached_only: bool = False,
                       recipe: str | None = None, optimization: str = OPTIMIZATION,
                       label: str | None = None, budget: float = MAX_SOURCE_BYTES
                       ) -> tuple[tuple[ca.Function, ...], str | None]:
    """Plain ``functions`` loaded from their compiled library, or themselves and why not.

    With ``cached_only`` the library is loaded only if it is cached (nothing is compiled). A
    missing compiler, a source too large, a failed compilation or (``cached_only``) no cached
    build gives the functions unchanged and the reason. With a ``recipe`` (what the functions
    were built from, see :func:`recorded_functions`) the library found is recorded under it.
    ``optimization`` is the compiler's optimisation level (:data:`OPTIMIZATION`); ``label``
    what a compilation announces and ``budget`` the largest source compiled
    (:func:`compiled_library`).
    """
    try:
        lib = (cached_library(*functions, optimization=optimization) if cached_only
               else compiled_library(*functions, optimization=optimization, label=label,
                                     budget=budget))
    except CodegenError as err:
        return functions, str(err)
    if lib is None:
        return functions, "no compiled build cached yet (the -codegen path compiles it once)"
    if recipe is not None:
        _record(recipe, lib)
    return tuple(ca.external(fn.name(), str(lib)) for fn in functions), None


# ---- recipes: a cached build found without building its functions --------------------------
# Building the symbolic functions of a controller (and serializing them, to name their
# library) takes longer than the rest of its start. A recipe is the exact text of what they
# are built from (e.g. the repr of the frozen dataclasses of an OCP); recorded with every file
# of the package (its modules and data), CasADi's and NumPy's versions, the compiler's path
# and the flags, it names the library an earlier build of the same recipe found or compiled.
# Any change to any file of the package, or to the recipe, misses the record, and the
# functions are built and named by their serialization again. (A compiler upgraded in place
# is not seen; nor is it by the libraries' own names.)

@cache
def _package_source() -> bytes:
    """The SHA-256 of every file of the package, its modules and its data (paths and bytes).

    Python's own bytecode caches (``__pycache__``) are left out: they appear as the package
    is imported.
    """
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*")
                       if p.is_file() and "__pycache__" not in p.parts):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return digest.digest()


def _recipe_file(recipe: str) -> Path | None:
    """Where ``recipe``'s record is kept; None without a compiler."""
    cc = compiler()
    if cc is None:
        return None
    key = _digest(recipe.encode() + _package_source() + np.__version__.encode(), cc)
    return cache_dir() / f"recipe_{key}.txt"


def _record(recipe: str, lib: Path) -> None:
    """Record that ``recipe`` builds the functions of ``lib`` (atomically)."""
    path = _recipe_file(recipe)
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, part = tempfile.mkstemp(dir=path.parent, suffix=".part")
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(lib.name)
    os.replace(part, path)


def recorded_functions(recipe: str, names: tuple[str, ...]) -> tuple[ca.Function, ...] | None:
    """The compiled functions ``names`` of the library recorded for ``recipe``, if any.

    None if no build of ``recipe`` was recorded (by :func:`compiled_functions`) with this
    package, compiler and CasADi, or its library is gone: then build the functions.
    """
    path = _recipe_file(recipe)
    if path is None:
        return None
    try:
        lib = path.parent / path.read_text(encoding="utf-8").strip()
    except OSError:
        return None
    if not lib.is_file():
        return None
    return tuple(ca.external(name, str(lib)) for name in names)
