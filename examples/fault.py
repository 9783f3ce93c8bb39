"""A generator trip: SGb leaves the bus at t = 1 s under 16 MW.

Droop lets the voltage sag; the centralised NMPC (CS-I) restores it with the remaining
units.

    python examples/fault.py [OUTPUT_DIR]
"""

import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import shipgrid as sg
from shipgrid.plant.events import Event
from shipgrid.report import write_run_report

out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="shipgrid-"))

base = sg.paper_scenario()
scenario = replace(
    base, name="sgb-trip", description="SGb trips at 1 s under a 16 MW load",
    profile=sg.LoadProfile(cpl=(sg.Constant(value_W=16e6),)),
    events=(Event(kind="trip", time=1.0, unit="SGb"),),
    simulation=replace(base.simulation, t_final=3.0, dense_dt=1e-3),
)

for kind in ("primary", "nmpc-central"):
    run = sg.run_scenario(scenario.with_controller(kind))
    m = run.metrics
    p = run.result.to_pandas()
    after = p[p.t >= 2.5]
    print(f"{kind:13s} Vo min {m['Vo_min']:7.1f} V, Vo at the end {after.Vo.iloc[-1]:7.1f} V, "
          f"MAPE {m['voltage_mape_pct']:.3f} %, P_SGa at the end "
          f"{after.P_SGa.iloc[-1] / 1e6:.2f} MW")
    run.write(out / kind)
    write_run_report(run, out / kind / "report.html")
print(f"files in {out}")
