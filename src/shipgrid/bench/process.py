"""``shipgrid run paper --controller nmpc-central`` as a whole process (``--parts process``).

What a user waits for: the interpreter's start, the package's import, the run and the
writing of its folder and ``report.html``. Each command runs as a child process of this
Python (the same interpreter, the same package, as the ``shipgrid`` script starts it), into
a fresh temporary folder; ``python -c "import shipgrid.cli"`` alone is timed the same way.
The breakdown of the run comes from its own ``summary.json`` (``wall_time_s``); what the
process spends outside it (the import, parsing, the report page, the exit) is the rest.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

COMMAND = ("run", "paper", "--controller", "nmpc-central")
"""The command timed (``--out`` a temporary folder, ``--quiet``)."""

CLOCKS = ("build", "plant", "controller", "envelope", "loop", "output")
"""The fields of ``summary.json``'s ``wall_time_s`` that the breakdown reports (s)."""

GOAL_S = 1.5
"""The goal: the whole process within this many seconds."""

_MAIN = "import sys; from shipgrid.cli import main; sys.exit(main())"
"""What the ``shipgrid`` script runs."""


def _timed(args: Sequence[str]) -> float:
    """Wall time (s) of a child process running ``args``; it must succeed."""
    tic = time.perf_counter()
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - tic


def _spread(values: Sequence[float]) -> dict[str, float]:
    return {"best_s": min(values), "median_s": statistics.median(values)}


def bench_process(repeats: int, progress: Callable[[str], None]) -> dict[str, Any]:
    """The import alone and the whole run, ``repeats`` times each, alternating.

    Returns the best and median wall time of each, and of the run the median of each
    clock of :data:`CLOCKS` over the repeats.
    """
    imports, runs = [], []
    for i in range(repeats):
        progress(f"process: import shipgrid.cli ({i + 1}/{repeats})")
        imports.append(_timed([sys.executable, "-c", "import shipgrid.cli"]))
        progress(f"process: shipgrid {' '.join(COMMAND)} ({i + 1}/{repeats})")
        with tempfile.TemporaryDirectory(prefix="shipgrid-bench-") as tmp:
            wall = _timed([sys.executable, "-c", _MAIN, *COMMAND, "--out", tmp, "--quiet"])
            clock = json.loads((Path(tmp) / "summary.json").read_text())["wall_time_s"]
        runs.append({"wall_s": wall, **{k: float(clock[k]) for k in CLOCKS}})
    run = _spread([r["wall_s"] for r in runs])
    breakdown = {k: statistics.median(r[k] for r in runs) for k in CLOCKS}
    return {"command": f"shipgrid {' '.join(COMMAND)} --out DIR", "repeats": repeats,
            "import": _spread(imports), "run": run, "breakdown_s": breakdown,
            "runs": runs, "import_s": imports}


def process_markdown(res: dict[str, Any]) -> list[str]:
    """The table of :func:`bench_process`."""
    imp, run, b = res["import"], res["run"], res["breakdown_s"]
    rest = run["median_s"] - imp["median_s"] - b["build"] - b["loop"] - b["output"]
    return [f"### `{res['command']}` as a process (best and median of {res['repeats']})", "",
            "| what | best s | median s |", "|---|---|---|",
            f"| the whole process | {run['best_s']:.2f} | {run['median_s']:.2f} |",
            f"| `python -c \"import shipgrid.cli\"` | {imp['best_s']:.2f} | "
            f"{imp['median_s']:.2f} |", "",
            f"The run's own clocks (`summary.json` `wall_time_s`, medians): build "
            f"{b['build']:.2f} s, loop {b['loop']:.2f} s (plant {b['plant']:.2f} s, controller "
            f"{b['controller']:.2f} s), output {b['output']:.2f} s (metrics, checkpoints, the "
            f"run folder); the rest of the process (its start, the import, the report page, "
            f"the exit) ≈ {rest + imp['median_s']:.2f} s, of which the import "
            f"{imp['median_s']:.2f} s.", ""]


def process_goal(res: dict[str, Any]) -> tuple[str, str, bool]:
    """The goal of the whole process, judged on the median."""
    run, imp = res["run"], res["import"]
    return (f"`shipgrid {' '.join(COMMAND)}` as a process ≤ {GOAL_S:g} s",
            f"{run['median_s']:.2f} s median of {res['repeats']} (best {run['best_s']:.2f} s; "
            f"the import {imp['median_s']:.2f} s)", run["median_s"] <= GOAL_S)
