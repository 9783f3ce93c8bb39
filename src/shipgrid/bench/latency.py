"""The round trip of a control step over OPC UA, loopback (``shipgrid bench --parts latency``).

A ``shipgrid serve`` process holds CS-I (``nmpc-central``) on the ``paper`` scenario, secured
as by default (Basic256Sha256 SignAndEncrypt, certificates made for the run); this process
runs the plant against it, once in lock-step over the whole scenario and once in real time
at t_s = 50 ms. The round trip is what the plant sees: from sending the measurement to
holding the set-point, the service's solve included.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..scenario import paper_scenario
from ..service.certs import init_certs
from ..service.failsafe import LOCKSTEP_DEADLINE_S, FailSafeSettings
from ..service.launch import free_port, start_service
from ..service.plant import run_plant
from ..service.security import Endpoint

REALTIME_S = 10.0
"""Simulated (and wall-clock) length of the real-time run (s)."""


def bench_latency(progress: Callable[[str], None]) -> list[dict[str, Any]]:
    """One row per mode: steps, late steps, round trip median / p99 / max, solve median."""
    scenario = paper_scenario().with_controller("nmpc-central")
    t_s = scenario.simulation.t_s
    with tempfile.TemporaryDirectory() as tmp:
        certs = init_certs(Path(tmp) / "certs")
        path = Path(tmp) / "paper.toml"
        path.write_text(scenario.to_toml(), encoding="utf-8")
        endpoint = Endpoint.parse(f"opc.tcp://127.0.0.1:{free_port()}", "endpoint")
        proc = start_service([str(path), "--endpoint", endpoint.url, "--certs",
                              str(certs.root)])
        rows = []
        try:
            for mode, run_of, realtime, deadline in (
                    ("lock-step", scenario, False, LOCKSTEP_DEADLINE_S),
                    ("realtime", replace(scenario, simulation=replace(
                        scenario.simulation, t_final=REALTIME_S)), True, 0.5 * t_s)):
                progress(f"OPC UA round trip, {mode}")
                run = run_plant(run_of, endpoint, certs, realtime=realtime,
                                failsafe=FailSafeSettings(deadline=deadline)).run
                net, solve = run.metrics["network"], run.metrics["solve_time_ms"]
                rows.append({"mode": mode, "t_s_ms": t_s * 1e3, "deadline_ms": deadline * 1e3,
                             "steps": net["steps"], "late": net["late"],
                             "median_ms": net["latency_ms"]["median"],
                             "p99_ms": net["latency_ms"]["p99"],
                             "max_ms": net["latency_ms"]["max"],
                             "solve_median_ms": solve["median"],
                             "voltage_mape_pct": run.metrics["voltage_mape_pct"]})
        finally:
            proc.kill()
            proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
    return rows


def latency_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The table of :func:`bench_latency`'s rows."""
    out = ["### CS-I over OPC UA, loopback (Basic256Sha256 SignAndEncrypt)", "",
           "| mode | t_s ms | deadline ms | steps | late | round trip median ms | p99 ms | "
           "max ms | solve median ms | MAPE % |", "|---|---|---|---|---|---|---|---|---|---|"]
    out += [f"| {r['mode']} | {r['t_s_ms']:g} | {r['deadline_ms']:g} | {r['steps']} | "
            f"{r['late']} | {r['median_ms']:.2f} | {r['p99_ms']:.2f} | {r['max_ms']:.2f} | "
            f"{r['solve_median_ms']:.3f} | {r['voltage_mape_pct']:.5f} |" for r in rows]
    return [*out, ""]
