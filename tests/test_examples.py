"""Every script in examples/ runs to completion (so CI runs the documented Python API).

Each runs in its own interpreter, warnings as errors, writing into a temporary folder.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
FAST_EXAMPLE = ""
"""The example the fast lane (``-m "not slow"``) runs, if any; the others are marked slow
(every example starts a Python process and runs a closed loop: seconds each)."""


def test_there_are_examples():
    assert {p.stem for p in EXAMPLES} >= {"quickstart", "custom_grid", "fault"}


@pytest.mark.parametrize("script", [
    pytest.param(p, id=p.stem, marks=() if p.stem == FAST_EXAMPLE else pytest.mark.slow)
    for p in EXAMPLES])
def test_example_runs(script, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-W", "error", str(script), str(out)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, f"{script.name} failed:\n{proc.stdout}\n{proc.stderr}"
    assert proc.stdout.strip()
    assert out.is_dir(), "the example wrote no file"
    assert any(out.rglob("*")), "the example wrote no file"


@pytest.mark.slow
def test_readme_quick_start_runs_as_written(tmp_path):
    """The README's "Python quick start" block, verbatim (a 20 s run of CS-I and of CS-II)."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("## Python quick start"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    script = tmp_path / "quickstart_readme.py"
    script.write_text(code)
    proc = subprocess.run([sys.executable, "-W", "error", str(script)], cwd=tmp_path,
                          env=dict(os.environ, MPLBACKEND="Agg"), capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert float(proc.stdout.split()[0]) < 0.02  # CS-I restores the voltage (docs/nmpc.md §1)
    for f in ("run.png", "out/nmpc-local/summary.json", "out/nmpc-local/report.html"):
        assert (tmp_path / f).is_file(), f
