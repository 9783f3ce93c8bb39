"""The OPC UA service's parts without a network: namespace, checks, session, fail-safe, certs,
the command line's refusals, the status rule and the documentation of the new outputs.

The loopback runs are in test_service_loopback.py (slow).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from shipgrid.cli import main
from shipgrid.controllers.base import StepStatus
from shipgrid.controllers.factory import make_controller
from shipgrid.errors import ConfigError
from shipgrid.plant.grid import Unit
from shipgrid.plant.model import GridModel
from shipgrid.plant.paper import paper_grid, paper_limits_grid
from shipgrid.scenario import paper_scenario
from shipgrid.service.certs import CLIENT_URI, SERVER_URI, CertPaths, init_certs
from shipgrid.service.core import ServiceCore
from shipgrid.service.failsafe import Applied
from shipgrid.service.namespace import Namespace, Rejected
from shipgrid.service.records import StepRecord, network_summary
from shipgrid.service.remote import FailSafe, FailSafeSettings
from shipgrid.settings import SimulationSettings
from shipgrid.status import RunStatus, assess
from shipgrid.studies.run import run_scenario

DOCS = Path(__file__).parents[1] / "docs"


# ---- the namespace follows the model ------------------------------------------------------
def test_namespace_is_the_models_states_and_inputs():
    for grid in (paper_grid(), paper_limits_grid()):
        model = GridModel(grid)
        ns = Namespace.of(model, 150.0)
        assert ns.measurements == (*model.state_names, "P_CPL", "P_PPL")
        assert ns.setpoints == model.input_names
        assert ns.n_states == model.nx
    limits = Namespace.of(GridModel(paper_limits_grid()), 150.0)
    assert any(n.startswith("SOC_") for n in limits.measurements)
    # a grid with other units gets other variables, nothing is named by hand
    three = replace(paper_grid(), units=(*paper_grid().units,
                                         Unit(name="SGc", kind="generator", R=0.1, L=1e-3)))
    ns3 = Namespace.of(GridModel(three), 150.0)
    assert "I_SGc" in ns3.measurements
    assert "dV_SGc" in ns3.setpoints


def test_bounds_by_kind_of_quantity():
    ns = Namespace.of(GridModel(paper_limits_grid()), 150.0)
    b = dict(zip(ns.measurements, zip(ns.lower, ns.upper, strict=True), strict=True))
    assert b["Vo"] == (0.0, 12000.0)  # open at 0: a bus voltage is positive
    assert b["Vc_SCa"] == (-12000.0, 12000.0)
    i_max = 2 * 6000.0 / 0.05  # twice the short-circuit current of the stiffest branch
    assert b["I_SGa"] == (-i_max, i_max)
    assert b["P_CPL"][0] == 0.0
    assert b["P_CPL"][1] > 50e6
    soc = next(n for n in ns.measurements if n.startswith("SOC_"))
    assert b[soc] == (-0.01, 1.01)


GOOD = [6000.0, 2000.0, 1000.0, 400.0, 200.0, 0.0, 0.0, 0.0, 0.0, 18e6, 0.0]


@pytest.mark.parametrize(("seq", "t", "values", "code", "words"), [
    (3, 0.1, [*GOOD[:3], math.nan, *GOOD[4:]], "BadOutOfRange", "I_Ba is not finite"),
    (3, 0.1, [*GOOD[:1], math.inf, *GOOD[2:]], "BadOutOfRange", "I_SGa is not finite"),
    (3, 0.1, [-5.0, *GOOD[1:]], "BadOutOfRange",
     "Vo = -5 is out of its physical range (0, 12000]"),
    (3, 0.1, [0.0, *GOOD[1:]], "BadOutOfRange", "Vo = 0 is out of its physical range (0, "),
    (3, 0.1, [*GOOD[:-2], -1e6, 0.0], "BadOutOfRange", "P_CPL"),
    (3, 0.1, GOOD[:-1], "BadInvalidArgument", "must have 11 entries"),
    (3, 0.1, [*GOOD, 0.0], "BadInvalidArgument", "must have 11 entries"),
    (3, 0.1, "6000,2000", "BadTypeMismatch", "must be an array"),
    (3, 0.1, [*GOOD[:2], "1000", *GOOD[3:]], "BadTypeMismatch", "I_SGb must be a number"),
    (3, 0.1, [True, *GOOD[1:]], "BadTypeMismatch", "Vo must be a number"),
    (2, 0.1, GOOD, "BadSequenceNumberInvalid", "does not follow 2"),
    (1, 0.1, GOOD, "BadSequenceNumberInvalid", "does not follow 2"),
    (-4, 0.1, GOOD, "BadOutOfRange", "integer >= 0"),
    (3.0, 0.1, GOOD, "BadTypeMismatch", "integer >= 0"),
    ("3", 0.1, GOOD, "BadTypeMismatch", "integer >= 0"),
    (3, "0.1", GOOD, "BadTypeMismatch", "time must be a number"),
    (3, math.nan, GOOD, "BadOutOfRange", "time must be in [0, 1e+09] s"),
    (3, -0.05, GOOD, "BadOutOfRange", "time must be in"),
    # t + t_s would round to t: the schedule's intervals would have no length
    (3, 1e16, GOOD, "BadOutOfRange", "time must be in [0, 1e+09] s, got float 1e+16"),
])
def test_a_bad_measurement_is_rejected_with_its_reason(seq, t, values, code, words):
    ns = Namespace.of(GridModel(paper_grid()), 150.0)
    with pytest.raises(Rejected, match=re.escape(words)) as err:
        ns.check(seq, t, values, last_seq=2)
    assert err.value.code == code
    k, tk, y = ns.check(3, 0.1, GOOD, last_seq=2)  # the good one passes unchanged
    assert (k, tk) == (3, 0.1)
    assert y.tolist() == GOOD


# ---- the service's session ----------------------------------------------------------------
class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _core(clock: Clock) -> tuple[ServiceCore, np.ndarray]:
    scenario = paper_scenario().with_controller("pi-central")
    controller = make_controller(scenario.controller, GridModel(scenario.grid), scenario.nmpc,
                                 scenario.simulation.t_s)
    x0 = GridModel(scenario.grid).equilibrium(18e6)
    return ServiceCore(scenario, controller, stale_after=0.5, clock=clock), x0


def test_rejected_measurements_do_not_touch_the_session():
    """The same good measurements, with and without bad ones between them, give the same
    answers (the PI's integrator state is the memory a bad one could have corrupted)."""
    def answers(with_bad: bool) -> list[list[float]]:
        core, x0 = _core(Clock())
        core.start(0.0, list(x0))
        out = []
        for k in range(4):
            meas = [5999.0 - k, *x0[1:], 18e6, 0.0]
            if with_bad:
                for bad in ([math.nan, *meas[1:]], meas[:-1], [1e9, *meas[1:]]):
                    with pytest.raises(Rejected):
                        core.step(k, 0.05 * k, bad)
                if k:
                    with pytest.raises(Rejected):
                        core.step(k - 1, 0.05 * k, meas)
            out.append(core.step(k, 0.05 * k, meas).u.tolist())
        assert core.rejected == (15 if with_bad else 0)
        return out

    clean, noisy = answers(False), answers(True)
    assert clean == noisy
    assert clean[3] != clean[1]  # the answers do depend on the memory


def test_a_time_going_back_is_rejected_and_the_session_goes_on():
    """Within a session the sample times must not go back: a step at 0.05 s after one at
    0.10 s is refused (BadOutOfRange, naming both times) and changes nothing; the same time
    again is taken (a rig may resend a sample), and Start begins anew at any time."""
    def run(with_back: bool) -> list[list[float]]:
        core, x0 = _core(Clock())
        meas = [5990.0, *x0[1:], 18e6, 0.0]
        core.start(0.0, meas[:-2])
        out = [core.step(0, 0.0, meas).u.tolist(), core.step(1, 0.1, meas).u.tolist()]
        if with_back:
            with pytest.raises(Rejected, match=r"time 0.05 s is before the session's last "
                                               r"step at 0.1 s") as err:
                core.step(2, 0.05, meas)
            assert err.value.code == "BadOutOfRange"
            assert core.rejected == 1
        out.append(core.step(3, 0.15, meas).u.tolist())
        core.step(4, 0.15, meas)  # the same time again
        core.start(0.0, meas[:-2])
        out.append(core.step(0, 0.0, meas).u.tolist())
        return out

    clean, back = run(False), run(True)
    assert clean == back
    assert back[-1] == back[0]


def test_a_start_state_of_the_wrong_length_is_named_a_state():
    core, x0 = _core(Clock())
    with pytest.raises(Rejected, match=rf"^state must have {len(x0)} entries"):
        core.start(0.0, list(x0[:-1]))


def test_a_plant_refuses_the_service_of_another_scenario():
    from shipgrid.service.link import ServiceInfo
    from shipgrid.service.plant import check_service

    sc = paper_scenario()
    ns = Namespace.of(GridModel(sc.grid), sc.nmpc.dv_max)
    info = ServiceInfo(controller="nmpc-central", scenario="paper-sg-trip", t_s=0.05,
                       measurements=ns.measurements, setpoints=ns.setpoints, solver="")
    with pytest.raises(ConfigError, match="the service runs scenario 'paper-sg-trip', this "
                                          "plant 'paper'"):
        check_service(info, sc, "--connect")
    check_service(replace(info, scenario="paper"), sc, "--connect")


def test_stale_outputs_then_a_fresh_start():
    clock = Clock()
    core, x0 = _core(clock)
    meas = [5990.0, *x0[1:], 18e6, 0.0]
    core.start(0.0, meas[:-2])
    first = core.step(0, 0.0, meas).u
    second = core.step(1, 0.05, meas).u
    assert not np.allclose(first, second)  # the PI integrates
    clock.now = 0.4
    assert not core.watch()
    clock.now = 1.2  # 1.2 − 0.0 > 0.5 s without a measurement
    assert core.watch()
    assert core.stale_episodes == 1
    assert core.memory is None
    again = core.step(2, 0.1, meas).u  # a fresh session from the measured state
    assert np.allclose(again, first)
    assert not core.stale
    # a rig that restarts its count after a pause (stale outputs) is served from 0 again
    clock.now = 3.0
    assert core.watch()
    assert np.allclose(core.step(0, 0.15, meas).u, first)
    assert core.last_seq == 0


# ---- the plant's fail-safe ----------------------------------------------------------------
def test_failsafe_holds_then_ramps_to_zero_then_droop():
    settings = FailSafeSettings(deadline=0.025, hold=3, ramp=4)
    state = FailSafe(np.zeros(2)).answered(np.array([80.0, -40.0]))
    seen = []
    for _ in range(9):
        state, u, applied = state.miss(settings)
        seen.append((u.tolist(), applied))
    assert [a for _, a in seen] == [Applied.HOLD] * 3 + [Applied.RAMP] * 3 + [Applied.DROOP] * 3
    assert [u[0] for u, _ in seen] == [80.0, 80.0, 80.0, 60.0, 40.0, 20.0, 0.0, 0.0, 0.0]
    assert seen[4][0][1] == -20.0
    assert state.answered(np.array([5.0, 5.0])).missed == 0


def _records(applied: list[Applied]) -> list[StepRecord]:
    return [StepRecord(t=0.05 * k, seq=k, sent_s=0.05 * k,
                       answered_s=0.05 * k + 0.002 if a is Applied.ANSWER else math.nan,
                       late=a is not Applied.ANSWER, applied=a,
                       cause="" if a is Applied.ANSWER else "link down: ConnectionError")
            for k, a in enumerate(applied)]


def test_network_summary_counts_episodes():
    A, H, R, D = Applied.ANSWER, Applied.HOLD, Applied.RAMP, Applied.DROOP
    recs = _records([A, A, H, H, R, D, D, A, H, A])
    net = network_summary(recs, endpoint="opc.tcp://127.0.0.1:4840", security="none",
                          realtime=True, failsafe=FailSafeSettings(0.025, 2, 1), t_s=0.05,
                          reconnects=1)
    assert (net["steps"], net["answered"], net["late"]) == (10, 4, 6)
    assert net["failsafe"] == {"episodes": 2, "hold": 3, "ramp": 1, "droop": 2,
                               "longest_s": pytest.approx(0.25)}
    assert [(e["start_s"], e["samples"], e["deepest"]) for e in net["episodes"]] == [
        (pytest.approx(0.1), 5, "droop"), (pytest.approx(0.4), 1, "hold")]
    assert net["latency_ms"]["median"] == pytest.approx(2.0)


def test_a_run_with_failsafe_episodes_is_degraded_with_numbers():
    run = run_scenario(replace(paper_scenario(), simulation=SimulationSettings(t_final=0.5))
                       .with_controller("nmpc-central"))
    assert run.status is RunStatus.COMPLETE
    net = network_summary(_records([Applied.ANSWER] * 4 + [Applied.HOLD] * 3
                                   + [Applied.ANSWER] * 3),
                          endpoint="e", security="none", realtime=False,
                          failsafe=FailSafeSettings(1.0), t_s=0.05, reconnects=0)
    status, reasons = assess(run.result, run.metrics.with_items(network=net))
    assert status is RunStatus.DEGRADED
    assert reasons == ["3 of 10 set-points came late or not at all over the network (1 "
                       "fail-safe episode(s), the longest 0.15 s; held 3, ramped 0, droop "
                       "alone 0 samples; episodes begun by link down: ConnectionError (1)): "
                       "the plant's fail-safe, not the controller, set δV there"]
    # the samples the network lost are not counted again as the controller's fallbacks
    lost = tuple(replace(st, status=StepStatus.FALLBACK_SHIFT,
                         solver_status="network: link down: ConnectionError")
                 if 4 <= k < 7 else st for k, st in enumerate(run.result.stats))
    _, reasons = assess(replace(run.result, stats=lost), run.metrics.with_items(network=net))
    assert len(reasons) == 1
    assert "fell back" not in reasons[0]
    own = tuple(replace(st, status=StepStatus.FALLBACK_DROOP) if k == 8 else st
                for k, st in enumerate(lost))
    _, reasons = assess(replace(run.result, stats=own), run.metrics.with_items(network=net))
    assert reasons[0].startswith("1 of 10 controller steps fell back (fallback_droop 1)")


def test_network_keys_are_documented():
    """Every key of ``network`` is named in its row of docs/outputs.md §2, every column of
    network.csv in §6 (the loopback runs write them; the keys come from the same code)."""
    from shipgrid.service.records import NETWORK_COLUMNS

    page = (DOCS / "outputs.md").read_text(encoding="utf-8")
    row = next(line for line in page.splitlines() if line.startswith("| `network` |"))
    net = network_summary(_records([Applied.ANSWER, Applied.HOLD]), endpoint="e",
                          security="none", realtime=False, failsafe=FailSafeSettings(1.0),
                          t_s=0.05, reconnects=0)
    keys = set(net) | set(net["latency_ms"]) | set(net["failsafe"]) | set(net["episodes"][0])
    missing = [k for k in keys if f"`{k}`" not in row]
    assert not missing, f"network keys not in docs/outputs.md: {missing}"
    section = page.split("## 6. `network.csv`", 1)[1]
    assert all(f"| `{c}` |" in section for c in NETWORK_COLUMNS)


# ---- certificates -------------------------------------------------------------------------
def test_init_certs_makes_a_pair_opc_ua_accepts(tmp_path):
    import asyncio

    from asyncua import ua
    from asyncua.common.utils import ServiceError
    from asyncua.crypto.truststore import TrustStore
    from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions
    from cryptography import x509

    paths = init_certs(tmp_path / "certs")
    assert paths.checked("server") == paths
    assert paths.checked("client") == paths
    for cert, uri in ((paths.server_cert, SERVER_URI), (paths.client_cert, CLIENT_URI)):
        c = x509.load_der_x509_certificate(cert.read_bytes())
        san = c.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert uri in san.get_values_for_type(x509.UniformResourceIdentifier)
    for key in (paths.server_key, paths.client_key):
        assert os.stat(key).st_mode & 0o077 == 0  # the owner's only

    async def validate(cert_path: Path, trusted: Path) -> None:
        store = TrustStore([trusted], [])
        await store.load()
        validator = CertificateValidator(CertificateValidatorOptions.TRUSTED_VALIDATION
                                         | CertificateValidatorOptions.PEER_CLIENT, store)
        app = ua.ApplicationDescription()
        app.ApplicationUri = CLIENT_URI
        app.ApplicationType = ua.ApplicationType.Client
        await validator.validate(x509.load_der_x509_certificate(cert_path.read_bytes()), app)

    asyncio.run(validate(paths.client_cert, paths.trusted))  # trusted: no exception
    other = init_certs(tmp_path / "other")
    with pytest.raises(ServiceError) as err:
        asyncio.run(validate(other.client_cert, paths.trusted))
    assert err.value.code == ua.StatusCodes.BadCertificateUntrusted


def test_certs_folder_checks(tmp_path):
    with pytest.raises(Exception, match="no such folder"):
        CertPaths(tmp_path / "none").checked("server")
    paths = init_certs(tmp_path / "c")
    paths.client_key.unlink()
    assert paths.checked("server") == paths
    with pytest.raises(Exception, match="client_key.pem is missing"):
        paths.checked("client")


@pytest.fixture(scope="module")
def two_pairs(tmp_path_factory) -> tuple[CertPaths, CertPaths]:
    """Two folders made by init_certs (copied, not changed, by the tests below)."""
    root = tmp_path_factory.mktemp("pairs")
    return init_certs(root / "a"), init_certs(root / "b")


def _refused(argv: list[str], capsys) -> str:
    """The one error line of ``main(argv)``, which must exit 2 without a traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("shipgrid: error: ")
    assert not any("Traceback" in line or "internal error" in line for line in err)
    return err[-1]


@pytest.mark.parametrize(("side", "name", "content", "words"), [
    ("server", "server.der", b"garbage\n", "server.der is not a DER certificate ("),
    ("server", "server.der", b"", "server.der is not a DER certificate (the file is empty)"),
    ("server", "trusted/client.der", b"garbage\n",
     "trusted/client.der is not a DER certificate ("),
    ("server", "trusted/extra.pem", b"garbage\n", "trusted/extra.pem is not a PEM certificate"),
    ("server", "server_key.pem", b"garbage\n", "server_key.pem is not a PEM private key ("),
    ("server", "server_key.pem", "b/server_key.pem",
     "server_key.pem is not the private key of server.der"),
    ("client", "client.der", b"garbage\n", "client.der is not a DER certificate ("),
    ("client", "client_key.pem", b"garbage\n", "client_key.pem is not a PEM private key ("),
    ("client", "server.der", b"garbage\n", "server.der is not a DER certificate ("),
    ("client", "client_key.pem", "b/client_key.pem",
     "client_key.pem is not the private key of client.der"),
])
def test_a_bad_certificate_or_key_is_refused_at_start_up(side, name, content, words, two_pairs,
                                                         tmp_path, capsys, monkeypatch):
    """Exit 2 naming the file, before the service listens or the plant connects."""
    import shutil

    import shipgrid.service.plant
    import shipgrid.service.server

    def reached(*args, **kwargs):
        raise AssertionError("started before the certificates were checked")

    monkeypatch.setattr(shipgrid.service.server, "build_service", reached)
    monkeypatch.setattr(shipgrid.service.plant, "run_plant", reached)
    a, b = two_pairs
    folder = tmp_path / "c"
    shutil.copytree(a.root, folder)
    (folder / name).write_bytes(content if isinstance(content, bytes)
                                else (b.root.parent / content).read_bytes())
    url = "opc.tcp://127.0.0.1:48556"
    argv = (["serve", "paper", "--endpoint", url] if side == "server"
            else ["plant", "paper", "--connect", url, "--out", str(tmp_path / "o")])
    line = _refused([*argv, "--certs", str(folder)], capsys)
    assert f"--certs {folder}: {words}" in line
    if "private key of" in words:  # a key from another pair: both files named
        assert name in line
        assert name.replace("_key.pem", ".der") in line
    assert not (tmp_path / "o").exists()


def test_keys_and_certificates_of_the_wrong_kind_are_refused(two_pairs, tmp_path):
    import shutil

    from cryptography import x509
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import ec

    a, _ = two_pairs
    pem = serialization.Encoding.PEM
    ec_key = ec.generate_private_key(ec.SECP256R1()).private_bytes(
        pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    locked = serialization.load_pem_private_key(a.client_key.read_bytes(), None).private_bytes(
        pem, serialization.PrivateFormat.PKCS8, serialization.BestAvailableEncryption(b"pw"))
    pem_cert = x509.load_der_x509_certificate(a.client_cert.read_bytes()).public_bytes(pem)
    for name, content, words in (("client_key.pem", ec_key, "client_key.pem is not an RSA"),
                                 ("client_key.pem", locked, "client_key.pem is an encrypted"),
                                 ("client.der", pem_cert, "client.der is not a DER "
                                                          "certificate (it is PEM text")):
        folder = tmp_path / f"{name}-{len(content)}"
        shutil.copytree(a.root, folder)
        (folder / name).write_bytes(content)
        with pytest.raises(ConfigError, match=re.escape(f"--certs {folder}: {words}")):
            CertPaths(folder).checked("client")
    assert a.checked("server") == a
    assert a.checked("client") == a


def test_init_certs_never_overwrites(tmp_path, capsys):
    folder = tmp_path / "c"
    assert main(["serve", "--init-certs", str(folder)]) == 0
    capsys.readouterr()
    paths = CertPaths(folder)
    files = (paths.server_cert, paths.server_key, paths.client_cert, paths.client_key,
             paths.trusted / "client.der")
    before = {p: p.read_bytes() for p in files}
    line = _refused(["serve", "--init-certs", str(folder)], capsys)
    assert (f"--init-certs {folder}: server.der, server_key.pem, client.der, client_key.pem, "
            f"trusted/client.der already exist; not overwritten") in line
    assert {p: p.read_bytes() for p in files} == before  # the old pair is intact
    for p in files:
        if p != paths.server_key:
            p.unlink()
    line = _refused(["serve", "--init-certs", str(folder)], capsys)
    assert f"--init-certs {folder}: server_key.pem already exists" in line
    assert not paths.server_cert.exists()  # nothing written beside it
    paths.server_key.unlink()
    (folder / "notes.txt").write_text("other files may stay\n")
    assert main(["serve", "--init-certs", str(folder)]) == 0  # emptied: a new pair
    assert paths.checked("server") == paths
    assert paths.server_cert.read_bytes() != before[
        paths.server_cert]


# ---- the command line refuses bad input in one line, exit 2 --------------------------------
@pytest.mark.parametrize(("argv", "words"), [
    (["serve", "paper", "--endpoint", "http://127.0.0.1:4840", "--insecure"],
     "--endpoint 'http://127.0.0.1:4840': expected opc.tcp://HOST:PORT"),
    (["serve", "paper", "--endpoint", "opc.tcp://127.0.0.1", "--insecure"],
     "expected a port 1–65535"),
    (["serve", "paper", "--endpoint", "opc.tcp://127.0.0.1:99999", "--insecure"],
     "--endpoint"),
    (["serve", "paper", "--endpoint", "opc.tcp://127.0.0.1:4840"], "--certs DIR is required"),
    (["serve", "paper", "--endpoint", "opc.tcp://127.0.0.1:4840", "--certs", "{tmp}/nope"],
     "no such folder"),
    (["serve", "--endpoint", "opc.tcp://127.0.0.1:4840", "--insecure"], "needs a SCENARIO"),
    (["serve", "paper", "--endpoint", "opc.tcp://127.0.0.1:4840", "--insecure",
      "--stale-after", "0"], "--stale-after"),
    (["plant", "paper", "--connect", "opc.tcp://127.0.0.1:4840", "--out", "{tmp}/o",
      "--insecure", "--hold", "-1"], "--hold"),
    (["plant", "paper", "--connect", "opc.tcp://127.0.0.1:4840", "--out", "{tmp}/o",
      "--insecure", "--deadline", "nan"], "--deadline"),
    (["plant", "paper", "--connect", "opc.tcp://127.0.0.1:{port}", "--out", "{tmp}/o",
      "--insecure"], "no service answers"),
    (["plant", "paper", "--connect", "opc.tcp://127.0.0.1:4840", "--out", "{tmp}/o",
      "--insecure", "--certs", "{tmp}"], "--certs and --insecure"),
])
def test_cli_refuses_bad_input(argv, words, tmp_path, capsys):
    from shipgrid.service.launch import free_port

    argv = [a.format(tmp=tmp_path, port=free_port()) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert words in err[-1]
    assert err[-1].startswith("shipgrid: error: ")
    assert not any("Traceback" in line for line in err)


# ---- a reduced measurement: the estimator on the service's side ----------------------------
REDUCED = ("Vo*", "I_SG*", "I_B*", "I_SC*")


def _reduced(estimator: str = "ekf"):
    from shipgrid.estimation.settings import EstimationSettings
    from shipgrid.loop.measurement import MeasurementSettings

    return replace(paper_scenario().with_controller("pi-central"),
                   measurement=MeasurementSettings(signals=REDUCED),
                   estimation=EstimationSettings(estimator=estimator))


def test_a_reduced_measurement_without_an_estimator_is_refused(tmp_path, capsys):
    sc = _reduced("none")
    controller = make_controller(sc.controller, GridModel(sc.grid), sc.nmpc, sc.simulation.t_s)
    with pytest.raises(ConfigError, match=r"Vc_SCa, Vc_SCb not measured.*estimation.estimator"):
        ServiceCore(sc, controller)
    path = tmp_path / "reduced.toml"
    path.write_text(sc.to_toml(), encoding="utf-8")
    line = _refused(["serve", str(path), "--endpoint", "opc.tcp://127.0.0.1:4840",
                     "--insecure"], capsys)
    assert "Vc_SCa, Vc_SCb not measured" in line


def test_a_reduced_measurement_lists_checks_and_estimates_only_the_measured_states():
    """MeasurementNames are the measured states then the loads; a measurement (and a Start's
    state) of any other length is refused; the EKF runs before every step, and a Start resets
    its prior: a session at t = 0 answers as the first did, from the scenario's x_0 where
    unmeasured; a later one starts the unmeasured states at the last estimate."""
    sc = _reduced()
    model = GridModel(sc.grid)
    controller = make_controller(sc.controller, model, sc.nmpc, sc.simulation.t_s)
    core = ServiceCore(sc, controller, clock=Clock())
    measured = [n for n in model.state_names if not n.startswith("Vc_")]
    assert core.namespace.measurements == (*measured, "P_CPL", "P_PPL")
    assert core.namespace.n_states == len(measured) == 7
    x0 = core.plan.x0
    y = [float(v) for v in x0[:7]]
    with pytest.raises(Rejected, match=r"^state must have 7 entries"):
        core.start(0.0, [float(v) for v in x0])
    with pytest.raises(Rejected, match=r"^measurement must have 9 entries"):
        core.step(0, 0.0, [*map(float, x0), 18e6, 0.0])

    def session(t0: float) -> list[list[float]]:
        core.start(t0, [y[0] - 5.0, *y[1:]])
        return [core.step(k, t0 + 0.05 * k, [y[0] - 5.0, *y[1:], 18e6, 0.0]).u.tolist()
                for k in range(3)]

    first = session(0.0)
    assert core.observer is not None and len(core.observer.states) == 3
    assert core.estimate is not None and core.estimate.shape == (model.nx,)
    assert session(0.0) == first
    last = core.estimate.copy()
    core.start(0.5, y)
    assert np.allclose(core.observer._z[7:9], last[7:9])  # Vc_SC* from the last estimate
    assert np.allclose(core.observer._z[:7], y)


def test_a_plant_refuses_a_service_that_measures_other_signals():
    from shipgrid.service.link import ServiceInfo
    from shipgrid.service.plant import check_service

    sc = _reduced()
    model = GridModel(sc.grid)
    ns = Namespace.of(model, sc.nmpc.dv_max, sc.measurement.rows(model.state_names))
    info = ServiceInfo(controller="pi-central", scenario="paper", t_s=0.05,
                       measurements=ns.measurements, setpoints=ns.setpoints, solver="")
    check_service(info, sc, "--connect")
    with pytest.raises(ConfigError, match=r"serve the same grid and \[measurement\] signals"):
        check_service(info, paper_scenario(), "--connect")
