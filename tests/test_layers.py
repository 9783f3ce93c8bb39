"""The package's layers: every import, at module level or inside a function, points down.

The layers, lowest first, as in README "What is where". A module may import modules of its
own layer or of the layers below; no import cycle exists among the package's modules. The
imports are read from the source (AST), so that one made inside a function counts too, and
so does one under ``if TYPE_CHECKING:``: an annotation names what a module depends on as
surely as a call does, and a circle of type-only imports is a circle all the same.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "src" / "shipgrid"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("version", "errors", "markup", "fielddoc", "schema", "units", "config_check", "console",
     "arrays"),
    ("settings",),
    ("plant",),
    ("controllers",),
    ("excursions", "envelope", "results"),
    ("integration",),
    ("loop",),
    ("estimation",),
    ("simulate",),
    ("metrics", "status", "compliance"),
    ("scenario",),
    ("fmi",),
    ("output", "record"),
    ("plots",),
    ("report",),
    ("studies",),
    ("service",),
    ("bench", "docs_reference"),
    ("commands",),
    ("cli", "__main__"),
)
"""Module or package names (relative to ``shipgrid``), lowest layer first. The package's own
``__init__`` (the public API) may import anything."""

MAX_LINES = 600
"""No module longer than this (lines)."""


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """The package's modules that ``name`` imports, anywhere in its source."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".") if package else []
                base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                module = ".".join([*base, *([node.module] if node.module else [])])
            elif node.module and node.module.startswith("shipgrid"):
                module = node.module.removeprefix("shipgrid").lstrip(".")
            else:
                continue
            targets = [f"{module}.{a.name}".lstrip(".") for a in node.names] + [module]
        elif isinstance(node, ast.Import):
            targets = [a.name.removeprefix("shipgrid").lstrip(".") for a in node.names
                       if a.name.startswith("shipgrid")]
        for target in targets:
            if target in MODULES and target != name:
                found.add(target)
                break
    return found


IMPORTS = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(name: str) -> int:
    """The index of the layer of module ``name``: the most specific entry that contains it."""
    best, depth = -1, -1
    for i, layer in enumerate(LAYERS):
        for entry in layer:
            if (name == entry or name.startswith(entry + ".")) and entry.count(".") > depth:
                best, depth = i, entry.count(".")
    return best


def test_every_module_has_a_layer() -> None:
    unplaced = [m for m in MODULES if m and _layer(m) < 0]
    assert not unplaced, f"modules in no layer of LAYERS: {unplaced}"


@pytest.mark.parametrize("name", sorted(m for m in MODULES if m))
def test_imports_point_down(name: str) -> None:
    upward = sorted(t for t in IMPORTS[name] if t and _layer(t) > _layer(name))
    assert not upward, (f"shipgrid.{name} (layer {_layer(name)}) imports from a higher layer: "
                        + ", ".join(f"shipgrid.{t} ({_layer(t)})" for t in upward))


def test_no_import_cycle() -> None:
    """Tarjan's strongly connected components of the import graph: all of size one."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in IMPORTS[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in IMPORTS:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_the_checker_sees_what_it_must() -> None:
    """The reader of imports finds a relative import, one inside a function and an absolute
    one (so the tests above cannot pass by seeing nothing)."""
    assert "plant.grid" in IMPORTS["scenario"]  # from .plant.grid import ... (module level)
    assert "studies.run" in IMPORTS["commands.run"]  # from ..studies.run import ... (in a function)
    assert _layer("plant.grid") < _layer("scenario") < _layer("commands.run") < _layer("cli")
    # an import under ``if TYPE_CHECKING:`` counts: the solvers name the OCP's type only
    assert "controllers.ocp" in IMPORTS["controllers.solvers"]
    assert "from .ocp import OCP" in MODULES["controllers.solvers"].read_text(encoding="utf-8")


def test_no_module_is_too_long() -> None:
    long = {m: n for m, p in MODULES.items()
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_at_least_four_subpackages() -> None:
    packages = {p.parent.name for p in ROOT.rglob("__init__.py") if p.parent != ROOT}
    assert {"plant", "controllers", "studies", "plots", "report"} <= packages


def test_readme_what_is_where_matches_the_tree() -> None:
    """Every module of the package is named in README's "What is where", in the row of its
    subpackage (a top-level module or subpackage in a row of its own), and every file named
    there exists."""
    readme = (ROOT.parents[1] / "README.md").read_text(encoding="utf-8")
    section = readme.split("## What is where", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    first = {row: row.split("|")[1] for row in rows}
    missing = []
    for name, path in MODULES.items():
        if not name or path.name == "__init__.py" and "." not in name:
            continue
        top = name.split(".")[0]
        entry = f"`{top}/`" if (ROOT / top).is_dir() else f"`{top}.py`"
        holder = [row for row in rows if entry in first[row]]
        if not holder:
            missing.append(entry)
            continue
        if "." in name and path.name != "__init__.py":
            leaf = name.rsplit(".", 1)[1]
            if f"`{leaf}.py`" not in holder[0] and f"`{leaf}`" not in holder[0]:
                missing.append(f"{top}/{leaf}.py")
    assert not missing, f"not in README's What is where: {sorted(set(missing))}"
    named = {w.strip().strip("`") for row in rows for w in first[row].split(",")}
    for entry in named:
        assert (ROOT / entry).exists(), f"README names {entry}, which does not exist"


MAX_COMPLEXITY = 25
"""No function of the package with a cyclomatic complexity above this (pyproject.toml's
``tool.ruff.lint.mccabe``, the same number)."""


def test_no_function_branches_too_much() -> None:
    """McCabe's cyclomatic complexity of every function in src/ is at most
    :data:`MAX_COMPLEXITY`, as ruff's C901 counts it (the rule and the number are the
    project's, so that the check cannot drift from the linter's)."""
    import subprocess
    import sys

    pyproject = (ROOT.parents[1] / "pyproject.toml").read_text(encoding="utf-8")
    assert f"max-complexity = {MAX_COMPLEXITY}" in pyproject
    done = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache", "--select", "C901",
         "--output-format", "concise", str(ROOT)],
        capture_output=True, text=True, cwd=ROOT.parents[1], check=False)
    assert done.returncode == 0, f"functions over {MAX_COMPLEXITY}:\n{done.stdout}"
