"""The README's Python quick start, on a short horizon (T_f = 2 s) so that it runs in seconds.

Build the paper's grid and load profile, pick a controller, simulate, compute the metrics,
plot, get a DataFrame, and run a whole scenario as the CLI does, with its HTML report.

    python examples/quickstart.py [OUTPUT_DIR]

Without OUTPUT_DIR the files go into a new temporary folder, printed at the end.
"""

import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import shipgrid as sg
from shipgrid.report import write_run_report

T_FINAL = 2.0  # the paper's run is 20 s; 2 s keeps this example fast

out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="shipgrid-"))
out.mkdir(parents=True, exist_ok=True)

# 1. the grid, the loads and a controller
grid = sg.paper_grid()                       # or sg.Grid(units=(sg.Unit(...), ...))
profile = sg.paper_profile()                 # or sg.LoadProfile(cpl=(...), ppl=(...))
model = sg.GridModel(grid)
controller = sg.NMPC(model, sg.NMPCSettings(), t_s=0.05, mode=sg.Mode.CENTRAL)

# 2. the closed loop
result = sg.simulate(grid, controller, profile, t_final=T_FINAL, t_s=0.05)

# 3. results: a DataFrame, the metrics (docs/model.md §10), a figure
df = result.to_pandas()                      # t, Vo, I_*, P_*, Vc_*, dV_*, P_CPL, P_PPL
print(df[["t", "Vo", "P_SGa", "dV_SGa"]].head())
metrics = sg.compute_metrics(result, profile.breakpoints(0, T_FINAL))
print(f"voltage MAPE {metrics['voltage_mape_pct']:.4f} %, "
      f"solve time median {metrics['solve_time_ms']['median']:.2f} ms")
sg.plot_run(result).savefig(out / "run.png")

# 4. or run a whole scenario, as `shipgrid run` does, and write its folder and report
scenario = sg.paper_scenario().with_controller("nmpc-local")
scenario = replace(scenario, simulation=replace(scenario.simulation, t_final=T_FINAL))
run = sg.run_scenario(scenario)
run.write(out / "nmpc-local")                # summary.json, timeseries.csv, solver.csv
write_run_report(run, out / "nmpc-local" / "report.html")
print(f"CS-II: voltage MAPE {run.metrics['voltage_mape_pct']:.4f} %; files in {out}")
