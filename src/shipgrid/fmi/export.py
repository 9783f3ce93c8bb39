"""Export a scenario's plant as a self-contained FMI 2.0 or 3.0 co-simulation FMU (docs/fmi.md).

The FMU holds ``modelDescription.xml`` (:mod:`~shipgrid.fmi.description`), its C sources
(``sources/``: ``fmu2.c`` or ``fmu3.c``, the FMI API; ``core.c`` and ``core.h``, the
variables and the embedded RODAS4 integrator both APIs share; ``model.c``, the
CasADi-generated equations of :mod:`~shipgrid.fmi.equations`; ``config.h``, the sizes, value
references, start values, the parameters' ranges and the topology; for FMI 3
``buildDescription.xml``) and the shared
library compiled from them for this platform, ``binaries/linux64/<modelIdentifier>.so``
(FMI 3: ``binaries/x86_64-linux/``), which links the C library and libm only. The FMI
headers are FMPy's (its ``c-code`` folder), read at build time.

The start values are the scenario's t = 0 operating point (``RunPlan.x0``: the power flow of
the loads at t = 0, docs/model.md §8), loads and parameters (its grid's values and limits,
:data:`~shipgrid.fmi.equations.NO_RATING` for a rating it does not give). The FMU is written
to a temporary file and moved into place once complete, so a failed export leaves no FMU
behind.
"""

from __future__ import annotations

import hashlib
import math
import os
import platform
import re
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path

import casadi as ca

from ..controllers.codegen import compiler
from ..errors import ConfigError
from ..plant.grid import SOC_TAPER
from ..scenario import Scenario
from .description import (
    Variable,
    build_description,
    model_description,
    model_description3,
    variables,
)
from .equations import PlantEquations, plant_equations
from .variables import load_inputs, signals

CSOURCE = Path(__file__).parent / "csource"
"""The C sources: ``core.c``/``core.h`` (variables, integrator) and one API per version."""

CORE = ("core.c", "core.h")
"""The sources both FMI versions share."""

API = {2: "fmu2.c", 3: "fmu3.c"}
"""The FMI API around the core, by version."""

PLATFORMS = {2: "linux64", 3: "x86_64-linux"}
"""The only platform this export compiles for, as each version names Linux on x86-64."""

CFLAGS = ("-O2", "-fPIC", "-shared", "-fvisibility=default")
"""How the shared library is compiled (-O2: a step of the paper FMU in microseconds)."""

FMI_VERSIONS = (2, 3)
"""The FMI versions this export writes."""


def fmi_headers(fmi_version: int = 2) -> Path:
    """FMPy's folder of the FMI headers (``fmi2Functions.h``, ``fmi3Functions.h``, ...).

    Raises
    ------
    ConfigError
        If that FMPy has no header of ``fmi_version``.
    """
    import fmpy  # imported where it is used: `import shipgrid` does not load it

    folder = Path(fmpy.__file__).parent / "c-code"
    header = f"fmi{fmi_version}Functions.h"
    if not (folder / header).is_file():
        raise ConfigError(f"fmu export: FMPy at {folder.parent} has no c-code/{header}")
    return folder


def model_identifier(scenario: Scenario) -> str:
    """The FMU's modelIdentifier: ``shipgrid_`` and the scenario's name as a C identifier."""
    return "shipgrid_" + re.sub(r"\W", "_", scenario.name, flags=re.ASCII)


def _refuse(scenario: Scenario, fmi_version: int) -> None:
    """A :class:`ConfigError` naming what this export cannot write, if anything."""
    if fmi_version not in FMI_VERSIONS:
        raise ConfigError(f"fmu export: FMI {fmi_version} is not supported; this export "
                          f"writes FMI {', '.join(map(str, FMI_VERSIONS))} co-simulation FMUs")
    system, machine = platform.system(), platform.machine().lower()
    if system != "Linux" or machine not in ("x86_64", "amd64"):
        raise ConfigError(f"fmu export: builds for {PLATFORMS[fmi_version]} (Linux on x86-64) "
                          f"only, this is "
                          f"{system} on {machine}")


def _c_array(kind: str, name: str, values: list[str]) -> str:
    return f"static const {kind} {name}[{max(len(values), 1)}] = {{{', '.join(values) or '0'}}};"


def _c_double(value: float | None) -> str:
    """``value`` as a C double: ``HUGE_VAL`` for inf, ``DBL_MAX`` for None (any finite)."""
    if value is None:
        return "DBL_MAX"
    return "HUGE_VAL" if value == math.inf else repr(float(value))


def _config(eqs: PlantEquations, table: list[Variable], guid: str) -> str:
    """``config.h``: sizes, work sizes, start values, names, parameter rules and topology."""
    model = eqs.model
    grid = model.grid
    reals = [v for v in table if not v.boolean]
    bools = [v for v in table if v.boolean]
    fns = eqs.functions
    sizes = {"ARG_SIZE": max(f.sz_arg() for f in fns), "RES_SIZE": max(f.sz_res() for f in fns),
             "IW_SIZE": max(max(f.sz_iw() for f in fns), 1),
             "W_SIZE": max(max(f.sz_w() for f in fns), 1)}
    nk = len(grid.ordered_units)
    defines = {"NX": model.nx, "NK": nk, "NU": model.nu,
               "NW": eqs.rhs.size1_in(2), "NP": len(eqs.parameters), "NL": model.n_lines,
               "NB": model.n_buses, "NB_BOOL": model.n_lines + nk, "NU_1": max(model.nu, 1),
               "NW_1": max(eqs.rhs.size1_in(2), 1), "NA": eqs.rhs.size1_in(3), **sizes}
    names = grid.bus_names
    lines = [
        "/* written by shipgrid.fmi.export: do not edit */",
        "#include <float.h>",
        "#include <math.h>",
        f'#define MODEL_GUID "{guid}"',
        *(f"#define {k} {v}" for k, v in defines.items()),
        _c_array("double", "START_REAL",
                 [repr(float(v.start)) if isinstance(v.start, float) else "0.0"
                  for v in reals]),
        _c_array("int", "START_BOOL", ["1" if v.start else "0" for v in bools]),
        _c_array("int", "LINE_SRC", [str(names.index(ln.src)) for ln in grid.lines]),
        _c_array("int", "LINE_DST", [str(names.index(ln.dst)) for ln in grid.lines]),
        _c_array("int", "UNIT_BUS", [str(b) for b in model.unit_bus]),
        _c_array("char *const", "BUS_NAMES", [f'"{b}"' for b in names]),
        _c_array("char *const", "PARAM_NAMES", [f'"{p.name}"' for p in eqs.parameters]),
        _c_array("double", "PARAM_MIN", [_c_double(p.minimum) for p in eqs.parameters]),
        _c_array("int", "PARAM_STRICT", ["1" if p.strict else "0" for p in eqs.parameters]),
        _c_array("double", "PARAM_MAX", [_c_double(p.maximum) for p in eqs.parameters]),
        _c_array("int", "PARAM_TUNABLE", ["1" if p.tunable else "0" for p in eqs.parameters]),
        _c_array("char *const", "PARAM_RULE", [f'"{p.rule}"' for p in eqs.parameters]),
        f"#define NSOC {len(eqs.soc_windows)}",
        f"#define SOC_GAP {2 * SOC_TAPER!r}",
        _c_array("int", "SOC_STATE", [str(w.state) for w in eqs.soc_windows]),
        _c_array("int", "SOC_LOW", [str(w.low) for w in eqs.soc_windows]),
        _c_array("int", "SOC_HIGH", [str(w.high) for w in eqs.soc_windows]),
        _c_array("char *const", "STATE_NAMES", [f'"{n}"' for n in model.state_names]),
    ]
    return "\n".join(lines) + "\n"


def _generate(eqs: PlantEquations, folder: Path) -> None:
    """Write ``model.c`` and ``model.h`` (CasADi's code generation) into ``folder``."""
    gen = ca.CodeGenerator("model.c", {"with_header": True})
    for fn in eqs.functions:
        gen.add(fn)
    cwd = os.getcwd()
    try:
        os.chdir(folder)  # CasADi writes relative to the working directory
        gen.generate()
    finally:
        os.chdir(cwd)


def _compile(folder: Path, library: Path, fmi_version: int) -> None:
    """Compile the API, ``core.c`` and ``model.c`` of ``folder`` into ``library``."""
    cc = compiler()
    if cc is None:
        raise ConfigError("fmu export needs a C compiler (set CC, or install gcc)")
    library.parent.mkdir(parents=True, exist_ok=True)
    sources = [str(folder / n) for n in (API[fmi_version], "core.c", "model.c")]
    proc = subprocess.run([cc, *CFLAGS, f"-I{fmi_headers(fmi_version)}", f"-I{folder}",
                           *sources, "-o", str(library), "-lm"],
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise ConfigError(f"fmu export: compiling the FMU failed: "
                          f"{proc.stderr.strip().splitlines()[-1][:300]}")


def export_fmu(scenario: Scenario, out_path: str | Path, fmi_version: int = 2) -> Path:
    """Write the plant of ``scenario`` as a co-simulation FMU at ``out_path``.

    Parameters
    ----------
    scenario
        Its grid, its t = 0 operating point and loads (the start values), its breakers'
        states at t = 0, its length and sampling (the default experiment).
    out_path
        The FMU file to write (replaced if it exists, only once the new one is complete).
    fmi_version
        2 (FMI 2.0) or 3 (FMI 3.0); other versions are refused.

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    ConfigError
        One line naming what cannot be exported: another FMI version, another platform than
        linux64, no C compiler, no FMPy, or no operating point at t = 0.
    """
    _refuse(scenario, fmi_version)
    out = Path(out_path)
    if not out.parent.is_dir():
        raise ConfigError(f"fmu export: {out.parent} is not a folder")
    plan = scenario.plan()
    x0 = plan.x0
    d0 = plan.profile.loads(0.0, scenario.grid)
    eqs = plant_equations(scenario.grid, x0, d0)
    interface = signals(eqs.model)
    table = variables(interface, [float(v) for v in x0],
                      [float(v) for v in load_inputs(eqs.model, d0)], eqs.parameters,
                      [ln.closed for ln in scenario.grid.lines])
    identifier = model_identifier(scenario)
    api, platform_name = API[fmi_version], PLATFORMS[fmi_version]
    names = (api, *CORE)
    with tempfile.TemporaryDirectory(prefix="shipgrid-fmu-") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        _generate(eqs, src)
        code = b"".join((CSOURCE / n).read_bytes() for n in names)
        for name in names:
            (src / name).write_bytes((CSOURCE / name).read_bytes())
        digest = hashlib.sha256((src / "model.c").read_bytes() + code
                                + repr(table).encode()).digest()
        guid = "{" + str(uuid.UUID(bytes=digest[:16])) + "}"
        (src / "config.h").write_text(_config(eqs, table, guid), encoding="utf-8")
        library = Path(tmp) / "binaries" / platform_name / f"{identifier}.so"
        _compile(src, library, fmi_version)
        text = f"shipgrid plant of scenario {scenario.name}: {scenario.description}"
        text = text.strip().rstrip(":")
        t_final, step = scenario.simulation.t_final, scenario.simulation.t_s
        c_files = (api, "core.c", "model.c")
        files = {}
        if fmi_version == 3:
            xml = model_description3(table, model_name=scenario.name, identifier=identifier,
                                     token=guid, description=text, t_final=t_final, step=step)
            files["sources/buildDescription.xml"] = build_description(identifier, c_files)
        else:
            xml = model_description(table, model_name=scenario.name, identifier=identifier,
                                    guid=guid, description=text, t_final=t_final, step=step,
                                    sources=c_files)
        fd, part = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".part")
        os.close(fd)
        try:
            with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as zf:
                zf.writestr("modelDescription.xml", xml)
                zf.write(library, f"binaries/{platform_name}/{library.name}")
                for name in (*names, "model.c", "model.h", "config.h"):
                    zf.write(src / name, f"sources/{name}")
                for name, data in files.items():
                    zf.writestr(name, data)
            os.replace(part, out)
        except BaseException:
            Path(part).unlink(missing_ok=True)
            raise
    return out


__all__ = ["export_fmu", "fmi_headers", "model_identifier"]
