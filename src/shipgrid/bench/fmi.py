"""The exported FMU's speed: one 50 ms doStep of the ``paper`` FMU (not in the suite).

``fmu_step_times()`` exports the ``paper`` plant, loads it with FMPy and times, ``repeats``
times each, one ``doStep`` of 50 ms (one sample of the paper's loop) from the t = 0 operating
point: held there (the inputs of the equilibrium), and after a 4 MW step of the
constant-power load (the bus rings at ≈ 150 Hz through the step, the case that asks the
embedded integrator for the most steps), of the FMI 2 export or the FMI 3 one. Every repeat
starts from a reset (``fmi2Reset``, ``fmi3Reset``) and a fresh
initialisation, which are not timed; the figure is the median, in ms, with FMPy's ctypes call
included (what an importer pays). Goal: ≤ 0.5 ms.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from ..fmi.export import export_fmu
from ..fmi.plant import fmu_slave
from ..scenario import load_scenario

STEP = 0.05
"""The communication step timed (s): one sample of the paper's loop."""

LOAD_STEP = 4e6
"""The constant-power load step of the second case (W)."""


def fmu_step_times(repeats: int = 50, fmi_version: int = 2) -> dict[str, float]:
    """Median milliseconds of a 50 ms doStep of the ``paper`` FMU, held and after a load step.

    ``fmi_version`` 2 or 3: which export is timed (the same core behind either API).

    Returns ``{"held_ms": …, "load_step_ms": …}``.
    """
    import fmpy

    with tempfile.TemporaryDirectory(prefix="shipgrid-bench-fmu-") as tmp:
        fmu = export_fmu(load_scenario("paper"), Path(tmp) / "paper.fmu", fmi_version)
        md = fmpy.read_model_description(str(fmu))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        cpl = next(v for v in md.modelVariables if v.name == "P_CPL")
        slave = fmu_slave(md, fmpy.extract(str(fmu), Path(tmp) / "x"))
        slave.instantiate()
        out: dict[str, float] = {}
        try:
            for case, load in (("held_ms", 0.0), ("load_step_ms", LOAD_STEP)):
                times = []
                for _ in range(repeats):
                    slave.reset()
                    slave.setupExperiment(startTime=0.0)
                    slave.enterInitializationMode()
                    slave.exitInitializationMode()
                    slave.setReal([vr["P_CPL"]], [float(cpl.start) + load])
                    tic = time.perf_counter()
                    slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=STEP)
                    times.append(time.perf_counter() - tic)
                out[case] = 1e3 * statistics.median(times)
        finally:
            slave.terminate()
            slave.freeInstance()
    return out
