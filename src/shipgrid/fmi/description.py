"""The exported FMU's variables, value references and ``modelDescription.xml`` (FMI 2.0, 3.0).

The Real value references follow the C layout of ``csource/core.h``: the states, the unit
powers, the δV inputs, the load inputs, the parameters, then ``integrator.rtol`` and
``integrator.atol``; the Booleans are the breakers, one per line, then the units'
connections, one per unit (FMI 2 counts them from 0 apart from the Reals; FMI 3's value
references are unique, so there they follow the Reals). The droop gains (each unit's R, each
supercapacitor's C) are tunable parameters, the other parameters fixed.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from datetime import UTC, datetime

from ..version import __version__
from .equations import Parameter
from .variables import Role, Signal

RTOL = 1e-6
"""The embedded integrator's relative tolerance by default (``integrator.rtol``; a tolerance
given to ``fmi2SetupExperiment`` replaces it). At 1e-6 the ``paper`` FMU stays within 2 mV
and 10 mA of shipgrid's plant (rtol 1e-10) at every sample, and a 50 ms step through a 4 MW
load step takes ≈ 0.5 ms (≈ 260 internal steps); at 1e-8, 2·10⁻⁵ V and 1.1 ms."""

ATOL = 1e-6
"""Its absolute tolerance by default (``integrator.atol``; V, A, and 1 for a SOC)."""

UNITS = {"V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "A": {"A": 1},
         "W": {"kg": 1, "m": 2, "s": -3}, "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
         "H": {"kg": 1, "m": 2, "s": -2, "A": -2}, "F": {"kg": -1, "m": -2, "s": 4, "A": 2},
         "W/s": {"kg": 1, "m": 2, "s": -4}, "J": {"kg": 1, "m": 2, "s": -2},
         "s": {"s": 1}, "1": {}}
"""The SI units of the variables, by their base units' exponents."""


@dataclass(frozen=True)
class Variable:
    """One ScalarVariable of the FMU.

    Attributes
    ----------
    name, unit, description
        As in modelDescription.xml (unit ``""``: a Boolean, no unit).
    vr
        Its value reference (Reals and Booleans counted apart).
    causality, variability, initial
        FMI 2.0's attributes (``initial`` None: the default of the combination).
    start
        Its start value (None: computed, for a ``calculated`` output).
    minimum, maximum
        Its ``min`` and ``max`` attributes (None: none; a parameter's bounds, which the FMU
        checks at initialisation).
    """

    name: str
    unit: str
    description: str
    vr: int
    causality: str
    variability: str
    initial: str | None
    start: float | bool | None
    minimum: float | None = None
    maximum: float | None = None

    @property
    def bounds(self) -> dict[str, str]:
        """Its ``min`` and ``max`` attributes, those it has."""
        return {k: _number(v) for k, v in (("min", self.minimum), ("max", self.maximum))
                if v is not None}

    @property
    def boolean(self) -> bool:
        """Whether the variable is a Boolean (a breaker)."""
        return isinstance(self.start, bool)


def variables(interface: tuple[Signal, ...], x0: list[float], w0: list[float],
              parameters: tuple[Parameter, ...], closed: list[bool]) -> list[Variable]:
    """The FMU's variables in value-reference order: Reals, then Booleans.

    ``x0`` are the states' start values, ``w0`` the load inputs', ``closed`` the breakers';
    every unit starts connected.
    """
    out: list[Variable] = []
    starts = {Role.STATE: iter(x0), Role.LOAD: iter(w0), Role.BREAKER: iter(closed)}
    for role in (Role.STATE, Role.POWER, Role.INPUT, Role.LOAD):
        for s in (s for s in interface if s.role is role):
            kind = {Role.STATE: ("output", "continuous", "exact"),
                    Role.POWER: ("output", "continuous", "calculated"),
                    Role.INPUT: ("input", "continuous", None),
                    Role.LOAD: ("input", "continuous", None)}[role]
            start = (None if role is Role.POWER else 0.0 if role is Role.INPUT
                     else float(next(starts[role])))
            out.append(Variable(s.name, s.unit, s.description, len(out), *kind, start))
    for prm in parameters:
        out.append(Variable(prm.name, prm.unit, f"{prm.description}; {prm.rule}", len(out),
                            "parameter", "tunable" if prm.tunable else "fixed", "exact",
                            prm.value, prm.minimum,
                            prm.maximum if prm.maximum != math.inf else None))
    out.append(Variable("integrator.rtol", "1", "relative tolerance of the embedded RODAS4 "
                        "integrator (a tolerance the importer gives replaces it)", len(out),
                        "parameter", "fixed", "exact", RTOL))
    out.append(Variable("integrator.atol", "", "absolute tolerance of the embedded integrator "
                        "on every state (V, A; 1 for a SOC)", len(out), "parameter", "fixed",
                        "exact", ATOL))
    switches = [s for s in interface if s.role in (Role.BREAKER, Role.CONNECTION)]
    out += [Variable(s.name, "", s.description, i, "input", "discrete", None,
                     bool(next(starts[Role.BREAKER])) if s.role is Role.BREAKER else True)
            for i, s in enumerate(switches)]
    return out


def _number(v: float) -> str:
    return repr(float(v)) if math.isfinite(v) else "0.0"


def model_description(variables: list[Variable], *, model_name: str, identifier: str,
                      guid: str, description: str, t_final: float, step: float,
                      sources: tuple[str, ...]) -> bytes:
    """``modelDescription.xml`` for the co-simulation FMU ``identifier``.

    Every output is in ModelStructure/Outputs; the outputs computed at initialisation (the
    unit powers) are the InitialUnknowns (the states are ``initial="exact"``: their start
    values, which an importer may set before initialisation).
    """
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": model_name, "guid": guid,
        "description": description, "generationTool": f"shipgrid {__version__}",
        "generationDateAndTime": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "variableNamingConvention": "structured", "numberOfEventIndicators": "0"})
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": identifier, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "true",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "false", "canGetAndSetFMUstate": "false",
        "canSerializeFMUstate": "false", "providesDirectionalDerivative": "false"})
    files = ET.SubElement(cs, "SourceFiles")
    for name in sources:
        ET.SubElement(files, "File", {"name": name})
    _units(root, variables)
    _tail(root, t_final, step)
    mv = ET.SubElement(root, "ModelVariables")
    for v in variables:
        attrs = {"name": v.name, "valueReference": str(v.vr), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.initial is not None:
            attrs["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        if v.boolean:
            ET.SubElement(sv, "Boolean", {"start": "true" if v.start else "false"})
            continue
        real = {"unit": v.unit} if v.unit else {}
        if v.start is not None:
            real["start"] = _number(float(v.start))
        ET.SubElement(sv, "Real", {**real, **v.bounds})
    structure = ET.SubElement(root, "ModelStructure")
    outputs = ET.SubElement(structure, "Outputs")
    initial = ET.SubElement(structure, "InitialUnknowns")
    for i, v in enumerate(variables, start=1):
        if v.causality == "output":
            ET.SubElement(outputs, "Unknown", {"index": str(i)})
            if v.initial == "calculated":
                ET.SubElement(initial, "Unknown", {"index": str(i)})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _units(root: ET.Element, variables: list[Variable], *extra: str) -> None:
    """UnitDefinitions: the SI units the variables (and ``extra``) use, by their base units."""
    units = ET.SubElement(root, "UnitDefinitions")
    used = {v.unit for v in variables if v.unit} | set(extra)
    for name, base in UNITS.items():
        if name in used:
            ET.SubElement(ET.SubElement(units, "Unit", {"name": name}), "BaseUnit",
                          {k: str(e) for k, e in base.items()})


def _tail(root: ET.Element, t_final: float, step: float) -> None:
    """LogCategories and DefaultExperiment (the same in FMI 2 and 3)."""
    cats = ET.SubElement(root, "LogCategories")
    for name, what in (("logStatusError", "errors: why a call failed"),
                       ("logAll", "everything else")):
        ET.SubElement(cats, "Category", {"name": name, "description": what})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": _number(t_final),
                                              "tolerance": _number(RTOL),
                                              "stepSize": _number(step)})


def model_description3(variables: list[Variable], *, model_name: str, identifier: str,
                       token: str, description: str, t_final: float,
                       step: float) -> bytes:
    """FMI 3.0's ``modelDescription.xml`` for the co-simulation FMU ``identifier``.

    The same variables as FMI 2's as Float64 and Boolean, the Booleans' value references
    after the Reals' (FMI 3's are unique across types), and the independent variable
    ``time`` after them (FMI 3 asks for one); every output is an Output of
    ModelStructure, and the computed ones (the unit powers) InitialUnknowns.
    """
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": model_name, "instantiationToken": token,
        "description": description, "generationTool": f"shipgrid {__version__}",
        "generationDateAndTime": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "variableNamingConvention": "structured"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": identifier, "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "false",
        "canSerializeFMUState": "false", "providesDirectionalDerivatives": "false",
        "providesAdjointDerivatives": "false", "canHandleVariableCommunicationStepSize": "true",
        "maxOutputDerivativeOrder": "0", "providesIntermediateUpdate": "false",
        "mightReturnEarlyFromDoStep": "false", "hasEventMode": "false"})
    _units(root, variables, "s")
    _tail(root, t_final, step)
    mv = ET.SubElement(root, "ModelVariables")
    n_real = sum(not v.boolean for v in variables)
    ET.SubElement(mv, "Float64", {"name": "time", "valueReference": str(len(variables)),
                                  "description": "simulation time", "causality": "independent",
                                  "variability": "continuous", "unit": "s"})
    refs = []
    for v in variables:
        vr = v.vr + n_real if v.boolean else v.vr
        refs.append(vr)
        attrs = {"name": v.name, "valueReference": str(vr), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.initial is not None:
            attrs["initial"] = v.initial
        if v.boolean:
            ET.SubElement(mv, "Boolean", {**attrs, "start": "true" if v.start else "false"})
            continue
        if v.unit:
            attrs["unit"] = v.unit
        if v.start is not None:
            attrs["start"] = _number(float(v.start))
        ET.SubElement(mv, "Float64", {**attrs, **v.bounds})
    structure = ET.SubElement(root, "ModelStructure")
    outputs = [(v, vr) for v, vr in zip(variables, refs, strict=True) if v.causality == "output"]
    for _, vr in outputs:
        ET.SubElement(structure, "Output", {"valueReference": str(vr)})
    for v, vr in outputs:
        if v.initial == "calculated":
            ET.SubElement(structure, "InitialUnknown", {"valueReference": str(vr)})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def build_description(identifier: str, sources: tuple[str, ...]) -> bytes:
    """FMI 3.0's ``sources/buildDescription.xml``: the C sources that build ``identifier``."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": identifier})
    files = ET.SubElement(config, "SourceFileSet", {"language": "C99"})
    for name in sources:
        ET.SubElement(files, "SourceFile", {"name": name})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
