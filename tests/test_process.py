"""``shipgrid run`` as a process: what it imports.

The command line imports the plotting, network and SciPy libraries only where a command
uses them (a check of the import graph in a fresh interpreter, not of any timing).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import shipgrid
import shipgrid as sg

HEAVY = ("asyncua", "matplotlib", "plotly", "scipy", "pandas")
"""Libraries that ``import shipgrid`` and the command line's parser must not load."""


def _loaded_after(*stages: str) -> list[set[str]]:
    """The packages of :data:`HEAVY` loaded after each of ``stages`` (code run one after the
    other in one fresh Python)."""
    show = f"print(' '.join(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r})))"
    probe = "\n".join(["import sys", *(f"{code}\n{show}" for code in stages)])
    src = str(Path(shipgrid.__file__).resolve().parents[1])
    path = [src, *filter(None, [os.environ.get("PYTHONPATH")])]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         env=env, check=True)
    return [set(line.split()) for line in out.stdout.splitlines()]


def test_import_and_parser_load_no_plotting_network_or_scipy_library():
    """``import shipgrid, shipgrid.cli`` and building the parser (every command's options)
    load none of asyncua (only serve and plant need it), matplotlib, plotly (the figures),
    SciPy (the linear MPC's discretisation) or pandas (``to_pandas``); the lazy public
    ``plot_run`` loads matplotlib when it is used."""
    parser, plot = _loaded_after("import shipgrid, shipgrid.cli\nshipgrid.cli.build_parser()",
                                 "shipgrid.plot_run")
    assert parser == set()
    assert plot == {"matplotlib"}


def test_the_public_api_is_whole():
    """Every name of ``__all__`` resolves (the lazy ones too) and ``dir`` lists them."""
    from shipgrid.controllers.linear_mpc import LinearMPC
    from shipgrid.plots.run import plot_run
    from shipgrid.report.pages import write_run_report

    assert all(hasattr(sg, name) for name in sg.__all__)
    assert sg.plot_run is plot_run and sg.LinearMPC is LinearMPC
    assert {"plot_run", "LinearMPC"} <= set(dir(sg))
    assert shipgrid.report.write_run_report is write_run_report
    with pytest.raises(AttributeError, match="no_such_name"):
        _ = sg.no_such_name
