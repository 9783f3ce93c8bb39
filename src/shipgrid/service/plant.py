"""``shipgrid plant``: the shipgrid plant as the service's other side, a stand-in for a HIL rig.

The run is :func:`shipgrid.studies.run.run_scenario` with the controller replaced by a
:class:`~shipgrid.service.remote.RemoteController`: the same closed loop, metrics, status
and run folder as ``shipgrid run``, plus ``network.csv`` and ``summary.json``'s ``network``.

The estimator (``[estimation]``) runs on the service's side: the plant's loop runs without
one, measures every state (with the scenario's noise) and sends only the measured signals,
those of ``Service.MeasurementNames``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from ..errors import ConfigError, ShipgridError
from ..plant.model import GridModel
from ..record import Run
from ..scenario import Scenario
from ..studies.run import run_scenario, without_estimator
from .certs import CertPaths
from .failsafe import FailSafeSettings
from .link import CONNECT_TIMEOUT_S, Link, ServiceInfo
from .namespace import Namespace
from .records import StepRecord, network_summary, write_network
from .remote import RemoteController
from .security import POLICY, Endpoint


@dataclass(frozen=True)
class NetworkRun:
    """A run over the network: the run and its exchanges."""

    run: Run
    records: tuple[StepRecord, ...]

    def write(self, out: Path) -> Path:
        """The run folder (as ``shipgrid run``'s) and ``network.csv``."""
        self.run.write(out)
        write_network(out / "network.csv", self.records)
        return out


def check_service(info: ServiceInfo, scenario: Scenario, flag: str) -> None:
    """Refuse a service whose scenario, namespace or sample time is not this plant's.

    The served controller follows its own scenario's faults and load schedule, so a service
    of another scenario (by name) would control this plant blind to its events.

    Raises
    ------
    ConfigError
        Naming ``flag`` and what differs.
    """
    if info.scenario != scenario.name:
        raise ConfigError(f"{flag}: the service runs scenario {info.scenario!r}, this plant "
                          f"{scenario.name!r}: its controller follows the faults and the load "
                          f"schedule of its own scenario; serve the same one")
    model = GridModel(scenario.grid)
    rows = scenario.measurement.rows(model.state_names)
    ns = Namespace.of(model, scenario.nmpc.dv_max, None if len(rows) == model.nx else rows)
    for what, theirs, ours in (("measurements", info.measurements, ns.measurements),
                               ("set-points", info.setpoints, ns.setpoints)):
        if tuple(theirs) != ours:
            raise ConfigError(f"{flag}: the service's {what} {list(theirs)} are not this "
                              f"scenario's {list(ours)}: serve the same grid "
                              f"and [measurement] signals")
    if info.t_s != scenario.simulation.t_s:
        raise ConfigError(f"{flag}: the service's sample time {info.t_s:g} s is not this "
                          f"scenario's simulation.t_s = {scenario.simulation.t_s:g} s")


def run_plant(scenario: Scenario, endpoint: Endpoint, certs: CertPaths | None, *,
              failsafe: FailSafeSettings, realtime: bool = False,
              progress: Callable[[int, int], None] | None = None,
              checkpoint: Callable[[Run], None] | None = None,
              flag: str = "--connect") -> NetworkRun:
    """Run ``scenario``'s plant against the service at ``endpoint``.

    Parameters
    ----------
    scenario
        The plant; its controller is the one the service holds.
    endpoint, certs
        The service's address; the certificate folder (None: insecure).
    failsafe
        Deadline, hold and ramp of the fail-safe.
    realtime
        Pace the samples to the wall clock.
    progress, checkpoint
        As for :func:`~shipgrid.studies.run.run_scenario`.
    flag
        The option that named the endpoint, for error messages.

    Raises
    ------
    ShipgridError
        If no service answers at ``endpoint`` when the run begins.
    """
    link = Link(endpoint, certs, timeout=max(2 * failsafe.deadline, CONNECT_TIMEOUT_S))
    try:
        try:
            info = link.run(link.info()).result(timeout=2 * CONNECT_TIMEOUT_S)
        except Exception as err:  # whatever failed, the service is not there as asked
            said = (str(err).strip().splitlines() or [""])[0][:160]
            raise ShipgridError(f"{flag} {endpoint.url}: no service answers "
                                f"({type(err).__name__}{': ' + said if said else ''})"
                                f"{_security_hint(link, certs)}") from None
        check_service(info, scenario, flag)
        names = GridModel(scenario.grid).state_names
        rows = tuple(names.index(n) for n in info.measurements if n in names)
        remote = RemoteController(link, info, failsafe, realtime,
                                  None if len(rows) == len(names) else rows)
        # the estimator is the service's: this loop measures every state and sends the rows
        run = run_scenario(without_estimator(scenario).with_controller(info.controller),
                           progress=progress, checkpoint=checkpoint, controller=remote)
        run = replace(run, scenario=scenario.with_controller(info.controller))
        net = network_summary(remote.records, endpoint=endpoint.url,
                              security=POLICY if certs else "none", realtime=realtime,
                              failsafe=failsafe, t_s=scenario.simulation.t_s,
                              reconnects=link.connects - 1)
        return NetworkRun(replace(run, metrics=run.metrics.with_items(network=net)),
                          tuple(remote.records))
    finally:
        link.close()


def _security_hint(link: Link, certs: CertPaths | None) -> str:
    """Why a session failed where a server answers, by the security it offers (or '')."""
    try:
        offered = link.run(link.offered()).result(timeout=3 * CONNECT_TIMEOUT_S)
    except Exception:  # nothing answers there at all
        return ""
    wanted = POLICY if certs else "None None"
    if wanted in offered or not offered:
        return ""
    if certs:
        return (f"; a server there offers only {', '.join(offered)} (a service started with "
                f"--insecure): run the plant without --certs, or the service with them")
    return (f"; a server there offers only {', '.join(offered)}: without --certs the plant "
            f"asks for an endpoint without security, which a service started with "
            f"certificates does not offer")
