"""A grid of your own: three generators, one battery and one supercapacitor.

Under a ramp of the propulsion load and a radar pulse; droop against the centralised NMPC
(CS-I).

    python examples/custom_grid.py [OUTPUT_DIR]
"""

import sys
import tempfile
from pathlib import Path

import shipgrid as sg

out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="shipgrid-"))

# Droop resistances R (Ω), branch inductances L (H), SC droop capacitance C (F),
# economic weights ψ and current ratings I_max (A). In steady state each resistive unit
# carries I_i = (V_ref + δV_i − Vo)/R_i, so the three generators share 2 : 1 : 1.
grid = sg.Grid(units=(
    sg.Unit(name="GT1", kind="generator", R=0.05, L=0.001, psi=0.002, I_max=4000),
    sg.Unit(name="GT2", kind="generator", R=0.10, L=0.001, psi=0.002, I_max=4000),
    sg.Unit(name="DG", kind="generator", R=0.10, L=0.0012, psi=0.003, I_max=3000),
    sg.Unit(name="BESS", kind="battery", R=0.225, L=0.0008, psi=0.005, I_max=1500),
    sg.Unit(name="SC", kind="supercapacitor", R=0.05, L=0.0004, C=5.0, psi=0.005,
            I_max=3000),
), V_ref=6000.0, C_eq=0.01)

# P_CPL: 12 MW, ramping by +10 MW over 1.0–2.0 s; P_PPL: a 5 MW radar pulse at 2.5–2.8 s
profile = sg.LoadProfile(
    cpl=(sg.Constant(value_W=12e6), sg.Ramp(start=1.0, end=2.0, value_W=10e6)),
    ppl=(sg.Pulse(start=2.5, duration=0.3, value_W=5e6),),
)
scenario = sg.Scenario(name="custom", description="3 generators, 1 battery, 1 SC; a ramp",
                       grid=grid, profile=profile,
                       simulation=sg.SimulationSettings(t_final=3.5, t_s=0.05))

runs = {kind: sg.run_scenario(scenario.with_controller(kind))
        for kind in ("primary", "nmpc-central")}

print(f"{'':26s}" + "".join(f"{k:>14s}" for k in runs))
for key, what in (("voltage_mape_pct", "voltage MAPE (%)"), ("Vo_min", "Vo min (V)"),
                  ("time_outside_1pct_s", "outside ±1 % (s)"),
                  ("operating_cost", "operating cost")):
    print(f"{what:26s}" + "".join(f"{r.metrics[key]:14.4g}" for r in runs.values()))
ratios = runs["nmpc-central"].metrics["sharing_ratio"]
print("CS-I sharing ratios:", ", ".join(f"{k} {v:.3f}" for k, v in ratios.items()))

for kind, run in runs.items():
    run.write(out / kind)
    sg.plot_run(run.result).savefig(out / kind / "overview.png", dpi=100)
print(f"files in {out}")
