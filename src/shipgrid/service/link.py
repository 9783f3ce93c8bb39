"""The plant's end of the link: an OPC UA client on an event loop of its own.

The closed loop is synchronous; the client lives on an asyncio loop in a daemon thread, and
:meth:`Link.exchange` hands it one control step, returning a future the caller waits on up to
its deadline. At most one exchange is in flight (the caller sends no new measurement while
one is pending), so nothing queues up when the service is slow or gone. A failed exchange
drops the connection; the next one connects anew and starts a fresh session (``Start``).
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Coroutine
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from asyncua import Client, Node, ua

from ..arrays import FloatArray
from .certs import CertPaths
from .namespace import OBJECT, URI, node_id
from .security import LIMITS, Endpoint, secure_client

T = TypeVar("T")

CONNECT_TIMEOUT_S = 2.0
"""How long a connection attempt may take (s)."""


@dataclass(frozen=True)
class ServiceInfo:
    """What the service says of itself (its ``Service`` folder).

    Parameters
    ----------
    controller, scenario
        The controller's and the scenario's names.
    t_s
        Its sample time (s).
    measurements, setpoints
        The names of the measurement and set-point arrays.
    solver
        Its solver record (JSON), or empty.
    """

    controller: str
    scenario: str
    t_s: float
    measurements: tuple[str, ...]
    setpoints: tuple[str, ...]
    solver: str


@dataclass(frozen=True)
class Reply:
    """The ``Step`` method's outputs."""

    seq: int
    u: FloatArray
    status: str
    solver_status: str
    iterations: int
    solve_time: float
    objective: float
    slack: float
    limit_slack: float


class Link:
    """A client of the service at ``endpoint`` (see the module).

    Parameters
    ----------
    endpoint
        The service's address.
    certs
        The certificate folder, or None for the insecure mode.
    timeout
        The client's request timeout (s).
    """

    def __init__(self, endpoint: Endpoint, certs: CertPaths | None, timeout: float) -> None:
        self.endpoint = endpoint
        self.certs = certs
        self.timeout = timeout
        self.connects = 0
        self._client: Client | None = None
        self._object: Node | None = None
        self._idx = 0
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True,
                                        name="shipgrid-link")
        self._thread.start()

    def run(self, coro: Coroutine[Any, Any, T]) -> Future[T]:
        """Run ``coro`` on the link's loop."""
        return asyncio.run_coroutine_threadsafe(coro, self._loop)

    async def _connect(self) -> Node:
        if self._object is not None:
            return self._object
        client = Client(self.endpoint.url, timeout=self.timeout)
        client.max_messagesize = LIMITS.max_message_size
        client.max_chunkcount = LIMITS.max_chunk_count
        await secure_client(client, self.certs)
        try:
            await asyncio.wait_for(client.connect(), CONNECT_TIMEOUT_S)
        except BaseException:  # a session refused or timed out: its socket closed here
            client.disconnect_socket()
            raise
        self._client = client
        self._idx = await client.get_namespace_index(URI)
        self._object = client.get_node(node_id(OBJECT, self._idx))
        self.connects += 1
        return self._object

    async def _drop(self) -> None:
        client, self._client, self._object = self._client, None, None
        if client is not None:
            try:
                await asyncio.wait_for(client.disconnect(), 0.5)
            except Exception:  # a dead link cannot be closed politely
                client.uaclient.protocol = None

    async def offered(self) -> list[str]:
        """The security each endpoint of the server offers, asked without security.

        ``"Basic256Sha256 SignAndEncrypt"``, ``"None None"``: what to tell a client whose
        secure or insecure session it refused.
        """
        client = Client(self.endpoint.url, timeout=CONNECT_TIMEOUT_S)
        found = await asyncio.wait_for(client.connect_and_get_server_endpoints(),
                                       2 * CONNECT_TIMEOUT_S)
        return sorted({f"{ep.SecurityPolicyUri.rsplit('#', 1)[-1]} {ep.SecurityMode.name}"
                       for ep in found})

    async def info(self) -> ServiceInfo:
        """Connect and read the service's ``Service`` folder."""
        await self._connect()
        assert self._client is not None
        names = ("Controller", "Scenario", "SampleTime", "MeasurementNames",
                 "SetpointNames", "Solver")
        nodes = [self._client.get_node(node_id(f"Service.{n}", self._idx)) for n in names]
        v = await self._client.read_values(nodes)
        return ServiceInfo(str(v[0]), str(v[1]), float(v[2]), tuple(v[3]), tuple(v[4]),
                           str(v[5]))

    async def _exchange(self, seq: int, t: float, measurement: list[float], fresh: bool,
                        n_states: int) -> Reply:
        try:
            obj = await self._connect()
            start, step = (node_id(n, self._idx) for n in ("Start", "Step"))
            if fresh:
                await obj.call_method(start, ua.Variant(t, ua.VariantType.Double),
                                      ua.Variant(measurement[:n_states],
                                                 ua.VariantType.Double))
            out = await obj.call_method(step, ua.Variant(seq, ua.VariantType.Int64),
                                        ua.Variant(t, ua.VariantType.Double),
                                        ua.Variant(measurement, ua.VariantType.Double))
        except ua.UaStatusCodeError:
            raise  # refused by the service: the session goes on
        except BaseException:
            await self._drop()
            raise
        return Reply(int(out[0]), np.array(out[1], dtype=float), str(out[2]),
                     str(out[3]), int(out[4]), float(out[5]), float(out[6]), float(out[7]),
                     float(out[8]))

    def exchange(self, seq: int, t: float, measurement: FloatArray, fresh: bool,
                 n_states: int) -> Future[Reply]:
        """Send one measurement; the future of the reply.

        If ``fresh``, a ``Start`` with its first ``n_states`` entries (the state) goes first.
        """
        return self.run(self._exchange(seq, t, [float(v) for v in measurement], fresh,
                                       n_states))

    def close(self) -> None:
        """Disconnect and stop the loop."""
        try:
            self.run(self._drop()).result(timeout=2.0)
        finally:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=2.0)
            if not self._thread.is_alive():
                self._loop.close()
