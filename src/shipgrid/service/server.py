"""``shipgrid serve``: the controller as an OPC UA server (namespace: docs/opcua.md).

A control step is a call of the ``Step`` method with the measurement as its arguments, and
its answer is the call's result: one request and one response per sample, the measurement
atomic (never half written), the answer tied to the measurement it answers, and a call
allowed to an authenticated session only. After each step the measurement, the set-points,
the step's status and solve time are also written to read-only variables, for a monitor
or an HMI to read or subscribe to. Steps are served one at a time, in the order they come.
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from asyncua import Node, Server, ua

from ..controllers.solvers import solver_summary
from ..scenario import Scenario
from ..studies.run import scenario_controller
from .certs import CertPaths
from .core import LOG, Answer, ServiceCore
from .namespace import OBJECT, URI, Rejected, node_id
from .security import POLICY, Endpoint, secure_server

WATCH_PERIOD_S = 0.05
"""How often the service looks for stale measurements (s)."""

D, I64, S, B = (ua.VariantType.Double, ua.VariantType.Int64, ua.VariantType.String,
                ua.VariantType.Boolean)


def _argument(name: str, vtype: ua.VariantType, array: bool = False) -> ua.Argument:
    arg = ua.Argument()
    arg.Name = name
    arg.DataType = ua.NodeId(ua.Int32(vtype.value))
    arg.ValueRank = 1 if array else -1
    arg.ArrayDimensions = [0] if array else []
    return arg


STEP_INPUTS = (("Sequence", I64, False), ("Time", D, False), ("Measurement", D, True))
STEP_OUTPUTS = (("Sequence", I64, False), ("Setpoint", D, True), ("Status", S, False),
                ("SolverStatus", S, False), ("Iterations", I64, False),
                ("SolveTime", D, False), ("Objective", D, False), ("Slack", D, False),
                ("LimitSlack", D, False))
START_INPUTS = (("Time", D, False), ("State", D, True))


class ControllerService:
    """The OPC UA server around a :class:`~shipgrid.service.core.ServiceCore`.

    Parameters
    ----------
    core
        The controller and its session.
    endpoint
        Where to listen.
    certs
        The certificate folder, or None for the insecure mode.
    """

    def __init__(self, core: ServiceCore, endpoint: Endpoint, certs: CertPaths | None) -> None:
        self.core = core
        self.endpoint = endpoint
        self.certs = certs
        self.server = Server()
        self.server.set_endpoint(endpoint.url)
        self.server.set_server_name("shipgrid controller service")
        self._vars: dict[str, Node] = {}
        self._trusted = 0

    async def setup(self) -> None:
        """Security, then the namespace's nodes (docs/opcua.md)."""
        await self.server.init()
        self._trusted = await secure_server(self.server, self.certs)
        idx = await self.server.register_namespace(URI)
        self.idx = idx
        def name_of(text: str) -> ua.QualifiedName:  # browse names in the service's namespace
            return ua.QualifiedName(text, idx)

        obj = await self.server.nodes.objects.add_object(node_id(OBJECT, idx), name_of(OBJECT))
        ns = self.core.namespace
        record = solver_summary(self.core.controller)
        sim = self.core.scenario.simulation
        folders: dict[str, Sequence[tuple[str, ua.VariantType, Any]]] = {
            "Measurement": [*[(n, D, np.nan) for n in ns.measurements], ("Time", D, np.nan),
                            ("Sequence", I64, -1)],
            "Setpoint": [*[(n, D, 0.0) for n in ns.setpoints], ("Sequence", I64, -1),
                         ("Status", S, "stale"), ("SolveTime", D, np.nan), ("Stale", B, True)],
            "Service": [("Controller", S, self.core.controller.name),
                        ("Scenario", S, self.core.scenario.name),
                        ("SampleTime", D, sim.t_s),
                        ("MeasurementNames", S, list(ns.measurements)),
                        ("SetpointNames", S, list(ns.setpoints)),
                        ("Solver", S, json.dumps(record) if record else ""),
                        ("Steps", I64, 0), ("Rejected", I64, 0), ("LastRejection", S, ""),
                        ("StaleEpisodes", I64, 0)],
        }
        for folder, variables in folders.items():
            node = await obj.add_folder(node_id(folder, idx), name_of(folder))
            for name, vtype, value in variables:
                key = f"{folder}.{name}"
                self._vars[key] = await node.add_variable(node_id(key, idx), name_of(name),
                                                          ua.Variant(value, vtype))
        await obj.add_method(node_id("Step", idx), name_of("Step"), self._step,
                             [_argument(*a) for a in STEP_INPUTS],
                             [_argument(*a) for a in STEP_OUTPUTS])
        await obj.add_method(node_id("Start", idx), name_of("Start"), self._start,
                             [_argument(*a) for a in START_INPUTS], [])

    async def _write(self, values: dict[str, tuple[Any, ua.VariantType]]) -> None:
        for key, (value, vtype) in values.items():
            await self.server.write_attribute_value(
                self._vars[key].nodeid, ua.DataValue(ua.Variant(value, vtype)))

    async def _rejected(self, err: Rejected) -> ua.StatusCode:
        await self._write({"Service.Rejected": (self.core.rejected, I64),
                           "Service.LastRejection": (self.core.last_rejection, S)})
        return ua.StatusCode(getattr(ua.StatusCodes, err.code))

    async def _start(self, parent: ua.NodeId, *args: ua.Variant) -> Any:
        if len(args) != len(START_INPUTS):
            return await self._rejected(self._wrong_count("Start", args, START_INPUTS))
        try:
            self.core.start(args[0].Value, args[1].Value)
        except Rejected as err:
            return await self._rejected(err)
        # a new session: no set-point of it yet (those shown are the old session's)
        await self._write({"Setpoint.Stale": (True, B), "Setpoint.Status": ("stale", S),
                           "Setpoint.Sequence": (-1, I64)})
        return []

    def _wrong_count(self, where: str, args: Sequence[object], expected: Sequence[Any]
                     ) -> Rejected:
        err = Rejected(f"{where} takes {len(expected)} arguments, got {len(args)}")
        return self.core.reject(where, err)

    async def _step(self, parent: ua.NodeId, *args: ua.Variant) -> Any:
        if len(args) != len(STEP_INPUTS):
            return await self._rejected(self._wrong_count("Step", args, STEP_INPUTS))
        try:
            answer = self.core.step(*(a.Value for a in args))
        except Rejected as err:
            return await self._rejected(err)
        await self._publish(answer, args[1].Value, args[2].Value)
        st = answer.stats
        return [ua.Variant(answer.seq, I64), ua.Variant([float(v) for v in answer.u], D),
                ua.Variant(answer.status, S),
                ua.Variant(st.solver_status if st else "", S),
                ua.Variant(st.iterations if st else 0, I64),
                ua.Variant(st.solve_time if st else 0.0, D),
                ua.Variant(st.objective if st else np.nan, D),
                ua.Variant(st.slack if st else 0.0, D),
                ua.Variant(st.limit_slack if st else 0.0, D)]

    async def _publish(self, answer: Answer, t: float, measurement: Sequence[float]) -> None:
        ns = self.core.namespace
        await self._write({
            **{f"Measurement.{n}": (float(v), D)
               for n, v in zip(ns.measurements, measurement, strict=True)},
            "Measurement.Time": (float(t), D), "Measurement.Sequence": (answer.seq, I64),
            **{f"Setpoint.{n}": (float(v), D) for n, v in zip(ns.setpoints, answer.u,
                                                              strict=True)},
            "Setpoint.Sequence": (answer.seq, I64), "Setpoint.Status": (answer.status, S),
            "Setpoint.SolveTime": (answer.stats.solve_time if answer.stats else 0.0, D),
            "Setpoint.Stale": (False, B), "Service.Steps": (self.core.steps, I64)})

    async def _watch(self) -> None:
        written = True
        while True:
            await asyncio.sleep(WATCH_PERIOD_S)
            stale = self.core.watch()
            if stale and not written:
                await self._write({"Setpoint.Stale": (True, B), "Setpoint.Status": ("stale", S),
                                   "Service.StaleEpisodes": (self.core.stale_episodes, I64)})
            written = stale

    def banner(self) -> str:
        """The line printed once the service listens."""
        security = (f"{POLICY}, certificate clients only ({self._trusted} trusted)"
                    if self.certs else "INSECURE: no security")
        return (f"shipgrid serve: {self.core.controller.name} for {self.core.scenario.name} "
                f"listening on {self.endpoint.url} ({security})")

    async def run(self, ready: Callable[[str], None], stop: asyncio.Event | None = None
                  ) -> None:
        """Serve until ``stop`` is set (or forever); ``ready(banner)`` once listening."""
        await self.setup()
        async with self.server:
            watch = asyncio.create_task(self._watch())
            ready(self.banner())
            try:
                await (stop.wait() if stop is not None else asyncio.Event().wait())
            finally:
                watch.cancel()


def build_service(scenario: Scenario, endpoint: Endpoint, certs: CertPaths | None, *,
                  stale_after: float = 1.0) -> ControllerService:
    """The service of ``scenario``'s controller, its solver built and warmed up.

    The controller is started once at the droop equilibrium of the load at t = 0, so that a
    solver's one-off set-up happens here, before the first plant connects.
    """
    controller = scenario_controller(scenario)
    core = ServiceCore(scenario, controller, stale_after)
    core.controller.start(scenario.grid, core.plan.x0, 0.0)
    return ControllerService(core, endpoint, certs)


def log_to(path: Path | None) -> None:
    """Log the service's episodes and rejections on stderr and, if given, into ``path``."""
    LOG.setLevel(logging.INFO)
    handlers: list[logging.Handler] = [logging.StreamHandler()]
    if path is not None:
        handlers.append(logging.FileHandler(path, encoding="utf-8"))
    for h in handlers:
        h.setFormatter(logging.Formatter("%(asctime)s shipgrid serve: %(message)s"))
        LOG.addHandler(h)
