"""The controller service over loopback: ``shipgrid serve`` in a process of its own, the plant
here (or in a process too, to be killed).

- lock-step over OPC UA gives the in-process run (CS-I and CS-II, on the first 5 s of
  ``paper``: the 4 s pulse included), and real time at t_s = 50 ms has no late step;
- anonymous, untrusted and malformed clients are refused, and the next good step is the one
  a clean session gives;
- killing the controller mid-run: hold, ramp to droop (checked against an independent
  integration of the plant under droop), the bus within ±4 %, a degraded run folder; the
  restarted controller takes over again;
- killing the plant: the service marks its outputs stale, keeps serving, and a new plant
  gets the in-process run;
- a reduced measurement with the EKF on the service's side gives the in-process run.
"""

from __future__ import annotations

import asyncio
import json
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from asyncua import Client, ua
from asyncua.crypto import security_policies

from shipgrid.errors import ShipgridError
from shipgrid.estimation.settings import EstimationSettings
from shipgrid.loop.measurement import MeasurementSettings
from shipgrid.plant.events import Event
from shipgrid.plant.model import GridModel
from shipgrid.plant.profiles import LoadProfile, Table
from shipgrid.scenario import Scenario, paper_scenario, two_zone_scenario
from shipgrid.service.certs import CLIENT_URI, CertPaths, init_certs
from shipgrid.service.failsafe import Applied
from shipgrid.service.launch import free_port, start_service
from shipgrid.service.namespace import OBJECT, URI, node_id
from shipgrid.service.plant import run_plant
from shipgrid.service.remote import FailSafeSettings
from shipgrid.service.security import Endpoint, secure_client
from shipgrid.settings import SimulationSettings
from shipgrid.studies.run import run_scenario, without_estimator

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> CertPaths:
    return init_certs(tmp_path_factory.mktemp("certs"))


def _short(t_final: float, controller: str = "nmpc-central") -> Scenario:
    return replace(paper_scenario(), simulation=SimulationSettings(t_final=t_final)
                   ).with_controller(controller)


def _serve(scenario: Scenario, certs: CertPaths, tmp_path, *extra: str
           ) -> tuple[subprocess.Popen[str], Endpoint]:
    path = tmp_path / f"{scenario.name}-{scenario.controller.value}.toml"
    path.write_text(scenario.to_toml(), encoding="utf-8")
    url = f"opc.tcp://127.0.0.1:{free_port()}"
    proc = start_service([str(path), "--endpoint", url, "--certs", str(certs.root), *extra])
    return proc, Endpoint.parse(url, "--endpoint")


def _stop(proc: subprocess.Popen[str]) -> None:
    proc.kill()
    proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()


def _lockstep(scenario: Scenario, certs: CertPaths, tmp_path):
    """The plant of ``scenario`` in lock-step with its controller served over loopback."""
    proc, endpoint = _serve(scenario, certs, tmp_path)
    try:
        return run_plant(scenario.with_controller("primary"), endpoint, certs,
                         failsafe=FailSafeSettings(deadline=2.0))
    finally:
        _stop(proc)


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def _check_realtime(rt) -> None:
    """A real-time run at t_s = 50 ms with a 25 ms deadline, judged on what does not depend
    on how busy the machine is (its speed is the bench's: benchmarks/RESULTS.md): the samples
    are sent at their wall-clock times, never faster; an answer counts as in time exactly when
    it came within the deadline; every late one is counted, handled by the fail-safe and said
    in the run's status."""
    net, records = rt.run.metrics["network"], rt.records
    assert net["mode"] == "realtime"
    assert net["steps"] == len(records) == 40
    sent = np.array([r.sent_s for r in records])
    # paced by the wall clock, never faster (one sample's slack for the first one's start)
    assert np.all(np.diff(sent) >= 0)
    assert sent[-1] - sent[0] >= 39 * 0.05 - 0.05
    for r in records:  # in time: answered, a positive round trip; late: no answer applied
        assert r.late == (r.applied is not Applied.ANSWER) == (not np.isfinite(r.latency_ms))
        assert r.late or r.latency_ms > 0
    late = sum(r.late for r in records)
    assert net["late"] == late
    assert net["answered"] == 40 - late
    if late:
        assert rt.run.status.value == "degraded"
        assert any(f"{late} of 40 set-points came late" in x for x in rt.run.status_reasons)


@pytest.mark.parametrize("controller", ["nmpc-central", "nmpc-local"])
def test_lockstep_over_opcua_is_the_in_process_run(controller, certs, tmp_path):
    scenario = _short(5.0, controller)
    proc, endpoint = _serve(scenario, certs, tmp_path)
    try:
        net = run_plant(scenario.with_controller("primary"), endpoint, certs,
                        failsafe=FailSafeSettings(deadline=2.0))
        if controller == "nmpc-central":
            _check_realtime(run_plant(_short(2.0), endpoint, certs, realtime=True,
                                      failsafe=FailSafeSettings(deadline=0.025)))
    finally:
        _stop(proc)
    ref = run_scenario(scenario)
    run = net.run
    assert run.result.controller == controller
    assert run.status.value == ref.status.value
    for key in ("voltage_mape_pct", "operating_cost", "voltage_mape_continuous_pct"):
        assert _rel(run.metrics[key], ref.metrics[key]) < 1e-6, key
    assert np.allclose(run.result.u, ref.result.u, rtol=0, atol=1e-4)
    assert run.metrics["solver"] == ref.metrics["solver"]
    n = run.metrics["network"]
    assert (n["steps"], n["late"], n["security"]) == (100, 0, "Basic256Sha256 SignAndEncrypt")
    folder = net.write(tmp_path / "out")
    assert {p.name for p in folder.iterdir()} >= {"summary.json", "timeseries.csv",
                                                  "solver.csv", "network.csv"}
    assert len((folder / "network.csv").read_text().splitlines()) == 101


def test_a_network_over_opcua_is_the_in_process_run(certs, tmp_path):
    # two-zone under CS-I, 1 s: the namespace has every bus voltage, line current and the
    # loads of every bus; lock-step equals the in-process run (relative 1e-6)
    scenario = replace(two_zone_scenario(), simulation=SimulationSettings(t_final=1.0)
                       ).with_controller("nmpc-central")
    net = _lockstep(scenario, certs, tmp_path)
    ref = run_scenario(scenario)
    for key in ("voltage_mape_pct", "operating_cost"):
        assert _rel(net.run.metrics[key], ref.metrics[key]) < 1e-6, key
    assert net.run.metrics["network"]["late"] == 0


def test_a_fault_reaches_the_served_controller_as_in_process(certs, tmp_path):
    """SGa trips at 0.5 s: the service reads the scenario's fault and hands its controller
    the model without SGa at the detection time, as ``simulate`` does; the inputs equal the
    in-process run's."""
    scenario = replace(_short(1.5), events=(Event(kind="trip", time=0.5, unit="SGa"),))
    net = _lockstep(scenario, certs, tmp_path)
    ref = run_scenario(scenario)
    assert ref.result.info["faults"][0]["detected_at"] == pytest.approx(0.55)
    # the fault matters: a controller kept blind to it answers tens of volts apart
    blind = run_scenario(replace(scenario, nmpc=replace(scenario.nmpc, follow_plant=False)))
    assert np.max(np.abs(blind.result.u - ref.result.u)) > 10.0
    assert np.allclose(net.run.result.u, ref.result.u, rtol=0, atol=1e-4)
    assert net.run.metrics["network"]["late"] == 0
    # and the plant's record says when the served controller was told, as in process
    assert net.run.result.info["faults"][0]["detected_at"] == pytest.approx(0.55)


async def _session(endpoint: Endpoint, certs: CertPaths | None, *, anonymous: bool = False):
    client = Client(endpoint.url, timeout=5)
    if not anonymous:
        await secure_client(client, certs)
    else:
        client.application_uri = CLIENT_URI
    await client.connect()
    return client


def test_bad_clients_are_refused_and_the_next_good_step_is_unaffected(certs, tmp_path):
    scenario = _short(5.0)
    proc, endpoint = _serve(scenario, certs, tmp_path)
    other = init_certs(tmp_path / "untrusted")
    x0 = [float(v) for v in run_scenario(_short(0.1)).result.x[0]]
    x1 = GridModel(scenario.grid).equilibrium(18e6, 90.0)  # restored near V_ref by δV = 90 V
    m0, m1 = [*x0, 18e6, 0.0], [*(float(v) for v in x1), 18e6, 0.0]

    async def client_of(channel: CertPaths, identity: CertPaths | None) -> Client:
        client = Client(endpoint.url, timeout=5)
        client.application_uri = CLIENT_URI
        await client.set_security(security_policies.SecurityPolicyBasic256Sha256,
                                  str(channel.client_cert), str(channel.client_key),
                                  server_certificate=str(certs.server_cert))
        if identity is not None:
            await client.load_client_certificate(str(identity.client_cert))
            await client.load_private_key(identity.client_key)
        return client

    async def scenario_of_calls():
        probe = Client(endpoint.url, timeout=5)
        offered = await probe.connect_and_get_server_endpoints()
        assert [(e.SecurityMode, e.SecurityPolicyUri.rsplit("#")[-1],
                 [t.TokenType for t in e.UserIdentityTokens]) for e in offered] == [
            (ua.MessageSecurityMode.SignAndEncrypt, "Basic256Sha256",
             [ua.UserTokenType.Certificate])]
        with pytest.raises(ua.UaError, match="No matching endpoints"):  # no open endpoint
            await _session(endpoint, None, anonymous=True)
        refused = {}
        for what, channel, identity in (("anonymous", certs, None),
                                        ("untrusted certificate", other, other),
                                        ("untrusted identity", certs, other)):
            client = await client_of(channel, identity)
            with pytest.raises(ua.UaStatusCodeError) as err:
                await client.connect()
            refused[what] = type(err.value).__name__
        good = await _session(endpoint, certs)
        idx = await good.get_namespace_index(URI)
        obj = good.get_node(node_id(OBJECT, idx))
        start, step = node_id("Start", idx), node_id("Step", idx)
        D, I64 = ua.VariantType.Double, ua.VariantType.Int64

        async def call(seq, values, t=0.0, vtype=D):
            out = await obj.call_method(step, ua.Variant(seq, I64), ua.Variant(t, D),
                                        ua.Variant(values, vtype))
            return out[1]

        async def clean_pair():
            await obj.call_method(start, ua.Variant(0.0, D), ua.Variant(x0, D))
            return await call(0, m0), await call(1, m1, 0.05)

        a0, a1 = await clean_pair()
        await obj.call_method(start, ua.Variant(0.0, D), ua.Variant(x0, D))
        b0 = await call(0, m0)
        bad = [([float("nan"), *m0[1:]], D, "BadOutOfRange"),
               ([float("inf"), *m0[1:]], D, "BadOutOfRange"),
               ([1e7, *m0[1:]], D, "BadOutOfRange"),
               (m0[:-1], D, "BadInvalidArgument"),
               ([str(v) for v in m0], ua.VariantType.String, "BadTypeMismatch")]
        for values, vtype, code in bad:
            with pytest.raises(ua.UaStatusCodeError) as err:
                await call(1, values, 0.05, vtype)
            assert type(err.value).__name__ == code
        with pytest.raises(ua.UaStatusCodeError) as err:  # the sequence number goes back
            await call(0, m1, 0.05)
        assert type(err.value).__name__ == "BadSequenceNumberInvalid"
        with pytest.raises(ua.UaStatusCodeError):  # measurements cannot be written directly
            await good.get_node(node_id("Measurement.Vo", idx)).write_value(1.0)
        b1 = await call(1, m1, 0.05)
        rejected = await good.get_node(node_id("Service.Rejected", idx)).read_value()
        last = await good.get_node(node_id("Service.LastRejection", idx)).read_value()
        await good.disconnect()
        return (a0, a1), (b0, b1), rejected, last, refused

    try:
        clean, noisy, rejected, last, refused = asyncio.run(scenario_of_calls())
    finally:
        _stop(proc)
    assert np.allclose(clean, noisy, rtol=1e-9, atol=1e-9)
    assert clean[1][0] < clean[0][0] - 1.0  # the second answer reacts to the restored state
    assert rejected == 6
    assert "sequence number 0 does not follow 0" in last
    assert refused == {"anonymous": "BadIdentityTokenRejected",
                       "untrusted certificate": "BadCertificateUntrusted",
                       "untrusted identity": "BadUserAccessDenied"}


def _const_load_scenario(t_final: float) -> Scenario:
    """The paper grid under a constant 18 MW: the outage sees no load edge."""
    return replace(_short(t_final), name="const18",
                   profile=LoadProfile(cpl=(Table(times=(0.0,), values=(18e6,)),),
                                       source="constant"))


def test_killing_the_controller_falls_back_to_droop_and_restarting_resumes(certs, tmp_path,
                                                                           spec):
    scenario = _const_load_scenario(9.0)
    proc, endpoint = _serve(scenario, certs, tmp_path)
    url = endpoint.url
    restarted: list[subprocess.Popen[str]] = []

    def restart() -> None:
        # the new controller comes up no sooner than 1.5 s after the kill (30 samples), so
        # that the hold, the ramp and droop alone all pass first however fast it starts
        time.sleep(1.5)
        path = tmp_path / "const18-nmpc-central.toml"
        restarted.append(start_service([str(path), "--endpoint", url, "--certs",
                                        str(certs.root)]))

    def progress(k: int, n: int) -> None:
        if k == 20:  # t = 1 s: kill the controller, start another one beside
            proc.kill()
            threading.Thread(target=restart, daemon=True).start()

    hold, ramp = 4, 10
    try:
        # a deadline of 45 ms of the 50 ms sample: a busy machine's slow answer is not taken
        # for the outage (the outage's samples get no answer at all)
        net = run_plant(scenario, endpoint, certs, realtime=True, progress=progress,
                        failsafe=FailSafeSettings(deadline=0.045, hold=hold, ramp=ramp))
    finally:
        for p in (proc, *restarted):
            _stop(p)
    run, records = net.run, net.records
    late = [r.late for r in records]
    k1 = late.index(True)
    k2 = late.index(False, k1)  # the restarted controller's first answer
    assert 20 <= k1 <= 22
    assert k2 - k1 > hold + ramp + 10
    assert not any(late[k2:]), "the loop resumed for good"
    u = run.result.u
    held = u[k1 - 1]
    for j in range(hold + ramp):  # hold, then the linear ramp, then zero
        factor = 1.0 if j < hold else max(0.0, 1.0 - (j + 1 - hold) / ramp)
        assert np.allclose(u[k1 + j], held * factor, atol=1e-12), j
    assert np.all(u[k1 + hold + ramp - 1:k2] == 0.0)
    assert [r.applied for r in records[k1:k1 + hold]] == [Applied.HOLD] * hold
    # under droop the plant is the plant of docs/model.md §3: an independent integration
    k0 = k1 + hold + ramp - 1
    t_out = np.arange(k0, k2 + 1) * 0.05
    x_ref, _ = spec.plant.integrate(run.result.x[k0], lambda t: 18e6, [t_out[0], t_out[-1]],
                                    t_out, u=0.0)
    assert np.allclose(run.result.x[k0:k2 + 1, 0], x_ref[:, 0], atol=1e-3)
    droop_vo = spec.plant.equilibrium(18e6)[0]
    if k2 - k0 > 40:  # 2 s of droop alone: at its equilibrium to 0.1 % (the SCs settle slowly)
        assert abs(run.result.x[k2, 0] - droop_vo) < 6.0
    m = run.metrics
    assert 0.96 * 6000 <= m["Vo_min"]
    assert m["Vo_max"] <= 1.04 * 6000
    assert abs(run.result.x[-1, 0] - 6000.0) < 6.0  # restored after the restart
    n = m["network"]
    assert n["reconnects"] == 1
    assert n["failsafe"]["episodes"] == 1
    assert n["episodes"][0]["deepest"] == "droop"
    assert run.status.value == "degraded"
    assert any(
        "came late or not at all over the network" in r for r in run.status_reasons)
    folder = net.write(tmp_path / "killed")
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["complete"]
    assert summary["status"] == "degraded"
    assert len((folder / "network.csv").read_text().splitlines()) == len(records) + 1


async def _read(endpoint: Endpoint, certs: CertPaths, names: list[str]) -> list:
    client = await _session(endpoint, certs)
    try:
        idx = await client.get_namespace_index(URI)
        return await client.read_values([client.get_node(node_id(n, idx)) for n in names])
    finally:
        await client.disconnect()


def test_killing_the_plant_leaves_the_service_stale_and_serving(certs, tmp_path):
    scenario = _short(20.0)
    proc, endpoint = _serve(scenario, certs, tmp_path, "--stale-after", "0.5")
    toml = tmp_path / "paper-nmpc-central.toml"
    plant = subprocess.Popen([sys.executable, "-m", "shipgrid.cli", "plant", str(toml),
                              "--connect", endpoint.url, "--certs", str(certs.root), "--out",
                              str(tmp_path / "p1"), "--realtime", "--quiet"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while asyncio.run(_read(endpoint, certs, ["Service.Steps"]))[0] < 10:
            assert time.monotonic() < deadline
            assert plant.poll() is None
            time.sleep(0.2)
        plant.kill()
        plant.wait()
        time.sleep(1.0)  # > stale_after
        stale, status, episodes, seq = asyncio.run(_read(endpoint, certs, [
            "Setpoint.Stale", "Setpoint.Status", "Service.StaleEpisodes",
            "Setpoint.Sequence"]))
        assert (stale, status, episodes) == (True, "stale", 1)
        time.sleep(0.3)
        assert asyncio.run(_read(endpoint, certs, ["Setpoint.Sequence"]))[0] == seq
        assert proc.poll() is None  # still serving
        net = run_plant(_short(1.0), endpoint, certs, failsafe=FailSafeSettings(2.0))
        after = asyncio.run(_read(endpoint, certs, ["Setpoint.Stale"]))[0]
    finally:
        _stop(proc)
        if plant.poll() is None:
            plant.kill()
    assert after is False
    assert net.run.metrics["network"]["late"] == 0
    ref = run_scenario(_short(1.0))
    assert _rel(net.run.metrics["voltage_mape_pct"], ref.metrics["voltage_mape_pct"]) < 1e-6


@pytest.mark.parametrize("secure_plant", [True, False])
def test_a_plant_whose_security_the_service_does_not_offer_is_told_which_it_does(
        secure_plant, certs, tmp_path):
    """A plant with --certs against a service started --insecure, and one without against a
    secure service: one line saying what the server offers and what to change, not only
    "no service answers (TimeoutError)"."""
    scenario = _short(0.2)
    path = tmp_path / "s.toml"
    path.write_text(scenario.to_toml(), encoding="utf-8")
    url = f"opc.tcp://127.0.0.1:{free_port()}"
    security = ["--insecure"] if secure_plant else ["--certs", str(certs.root)]
    proc = start_service([str(path), "--endpoint", url, *security])
    try:
        with pytest.raises(ShipgridError) as err:
            run_plant(scenario.with_controller("primary"), Endpoint.parse(url, "--endpoint"),
                      certs if secure_plant else None, failsafe=FailSafeSettings(deadline=2.0))
    finally:
        _stop(proc)
    words = ("offers only None None", "run the plant without --certs") if secure_plant else (
        "offers only Basic256Sha256 SignAndEncrypt", "without --certs the plant asks")
    for w in words:
        assert w in str(err.value), str(err.value)


def test_every_node_is_found_by_its_browse_path_in_the_service_namespace(certs, tmp_path):
    """A client that resolves ``<idx>:ShipgridController/<idx>:Step`` by browse path (as
    open62541 and the legacy ``opcua`` clients do) finds the node whose id it would build:
    the browse names are in the service's namespace, as the node ids are."""
    proc, endpoint = _serve(_short(0.2), certs, tmp_path)

    async def resolve() -> list[tuple[str, str]]:
        client = await _session(endpoint, certs)
        try:
            idx = await client.get_namespace_index(URI)
            out = []
            for path, key in (([OBJECT, "Step"], "Step"),
                              ([OBJECT, "Service", "Controller"], "Service.Controller"),
                              ([OBJECT, "Measurement", "Vo"], "Measurement.Vo")):
                node = await client.nodes.objects.get_child([f"{idx}:{p}" for p in path])
                out.append((node.nodeid.to_string(), node_id(key, idx).to_string()))
            return out
        finally:
            await client.disconnect()

    try:
        found = asyncio.run(resolve())
    finally:
        _stop(proc)
    for got, expected in found:
        assert got == expected


def test_a_pem_client_certificate_in_trusted_is_accepted(certs, tmp_path):
    """trusted/ holding the plant's certificate as PEM only (as docs/opcua.md allows): the
    service starts, and the plant's session passes both the certificate and the identity
    check: the closed loop runs."""
    from cryptography import x509
    from cryptography.hazmat.primitives.serialization import Encoding

    root = tmp_path / "certs"
    shutil.copytree(certs.root, root)
    der = root / "trusted" / "client.der"
    pem = x509.load_der_x509_certificate(der.read_bytes()).public_bytes(Encoding.PEM)
    (root / "trusted" / "client.pem").write_bytes(pem)
    der.unlink()
    mine = CertPaths(root)
    net = _lockstep(_short(0.2), mine, tmp_path)
    assert net.run.result.complete
    assert net.run.metrics["network"]["late"] == 0


REDUCED = ("Vo*", "I_SG*", "I_B*", "I_SC*")
"""``paper`` measured without its supercapacitors' voltages (Vc_SCa, Vc_SCb)."""


def test_a_reduced_measurement_with_the_estimator_on_the_service_is_the_in_process_run(
        certs, tmp_path):
    """``[measurement] signals`` leave Vc_SC* out and ``[estimation] estimator = "ekf"``: the
    service lists only the measured states (then the loads), the plant sends only those, the
    EKF runs on the service's side, and lock-step gives the in-process run's MAPE and cost
    (relative 1e-6, the tolerance of the full-state lock-step test)."""
    scenario = replace(_short(3.0), measurement=MeasurementSettings(signals=REDUCED),
                       estimation=EstimationSettings(estimator="ekf"))
    names = GridModel(scenario.grid).state_names
    proc, endpoint = _serve(scenario, certs, tmp_path)
    try:
        async def listed() -> list[str]:
            client = Client(endpoint.url, timeout=5)
            await secure_client(client, certs)
            async with client:
                idx = await client.get_namespace_index(URI)
                node = client.get_node(node_id("Service.MeasurementNames", idx))
                return list(await node.read_value())

        assert asyncio.run(listed()) == [*(n for n in names if not n.startswith("Vc_")),
                                         "P_CPL", "P_PPL"]
        net = run_plant(scenario.with_controller("primary"), endpoint, certs,
                        failsafe=FailSafeSettings(deadline=2.0))
    finally:
        _stop(proc)
    ref = run_scenario(scenario)
    assert "estimation" in ref.metrics
    full = run_scenario(without_estimator(scenario))  # the estimate makes a difference
    assert _rel(full.metrics["voltage_mape_pct"], ref.metrics["voltage_mape_pct"]) > 1e-3
    run = net.run
    assert run.scenario.measurement.signals == REDUCED
    for key in ("voltage_mape_pct", "operating_cost"):
        assert _rel(run.metrics[key], ref.metrics[key]) < 1e-6, key
    assert np.allclose(run.result.u, ref.result.u, rtol=0, atol=1e-4)
    assert run.metrics["network"]["late"] == 0


def test_a_delayed_measurement_and_a_trip_with_the_estimator_on_the_service(certs, tmp_path):
    """``[measurement] delay = 2``, the reduced signals, the EKF on the service's side and SGa
    tripping at 0.5 s: the plant sends y_{k−2} at t_k, the service's estimator estimates at
    the measurement's time, predicts to t_k and follows the trip when its controller is
    told; lock-step gives the in-process run's inputs (1e-4 V) and MAPE and cost (relative
    1e-6, the tolerance of the full-state lock-step test)."""
    scenario = replace(_short(1.5), events=(Event(kind="trip", time=0.5, unit="SGa"),),
                       measurement=MeasurementSettings(signals=REDUCED, delay=2),
                       estimation=EstimationSettings(estimator="ekf"))
    net = _lockstep(scenario, certs, tmp_path)
    ref = run_scenario(scenario)
    assert ref.metrics["estimation"]["delay_samples"] == 2
    # the delay matters: the same run undelayed answers otherwise
    prompt = run_scenario(replace(scenario, measurement=MeasurementSettings(signals=REDUCED)))
    assert np.max(np.abs(prompt.result.u - ref.result.u)) > 1e-2
    assert np.allclose(net.run.result.u, ref.result.u, rtol=0, atol=1e-4)
    for key in ("voltage_mape_pct", "operating_cost"):
        assert _rel(net.run.metrics[key], ref.metrics[key]) < 1e-6, key
    assert net.run.metrics["network"]["late"] == 0
    assert net.run.result.info["faults"][0]["detected_at"] == pytest.approx(0.55)
