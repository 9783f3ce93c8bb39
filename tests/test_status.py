"""A run's status and the cases where a run used to report results that look good and are
not: a ship beyond its ratings, a sample time longer than the pulses, a trip, overruns."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

import shipgrid as sg
from shipgrid.cli import main
from shipgrid.status import assess


def low_rated_scenario() -> sg.Scenario:
    """The paper ship with current ratings well below its load: 1500 A per generator, 500 A
    per battery (4000 A, 24 MW at 6 kV, against 18–32 MW of load), 1000 A per
    supercapacitor; its droop alone carries the load (330 MW transferable)."""
    base = sg.paper_scenario()
    rating = {"generator": 1500.0, "battery": 500.0, "supercapacitor": 1000.0}
    units = tuple(replace(u, I_max=rating[u.kind.value]) for u in base.grid.units)
    return replace(base, name="low-rated", grid=replace(base.grid, units=units))


def worst_deviation(m: dict) -> float:
    return max(6000.0 - m["Vo_min"], m["Vo_max"] - 6000.0)


@pytest.mark.slow
def test_beyond_its_ratings_the_nmpc_is_degraded_not_worse_than_droop(tmp_path, capsys):
    sc = low_rated_scenario()
    droop = sg.run_scenario(sc)
    code = main(["run", "--quiet", "--out", str(tmp_path / "cs1"), "--controller",
                 "nmpc-central", _toml(sc, tmp_path)])
    out = capsys.readouterr().out
    summary = json.loads((tmp_path / "cs1" / "summary.json").read_text())
    assert code == 3
    assert summary["status"] == "degraded"
    assert "status: DEGRADED" in out
    # the reasons name the ratings, with numbers
    assert any("above its rating" in r and "%" in r for r in summary["status_reasons"])
    # the plans' violation is of a limit, in amperes, apart from the band's in volts: the plan's
    # first stage is the measured state, so its limit slack is at least the largest measured
    # excess of a current over its rating at a sample (timeseries.csv, not the solver)
    ts = np.genfromtxt(tmp_path / "cs1" / "timeseries.csv", delimiter=",", names=True)
    excess = max(float(np.max(np.abs(ts[f"I_{u.name}"]) - u.I_max))
                 for u in sc.grid.ordered_units if np.isfinite(u.I_max))
    assert excess > 1.0
    assert summary["max_slack_A"] >= excess - 1e-6
    assert any("soft unit limit" in r and " A (tolerance" in r for r in summary["status_reasons"])
    assert summary["max_slack_V"] < summary["max_slack_A"]
    # every solve converged: no iteration-limit fallback
    assert summary["solver_failures"] == 0
    # and the NMPC's continuous envelope is no wider than droop's (measured: ±167 V against
    # droop's −276 V)
    assert worst_deviation(summary) <= worst_deviation(droop.metrics)
    assert droop.status is sg.RunStatus.DEGRADED


def _toml(sc: sg.Scenario, tmp_path) -> str:
    path = tmp_path / f"{sc.name}.toml"
    path.write_text(sc.to_toml())
    return str(path)


@pytest.mark.slow
def test_sample_time_longer_than_the_pulses(tmp_path, capsys):
    # t_s = 5 s: no sample falls inside a pulse train of 0.25 s pulses. The continuous Vo_min
    # must see the pulses: under droop the bus sits at the docs/model.md §7 equilibrium for 32 MW,
    # Vo = (V_ref + √(V_ref² − 4P/G))/2 with G = Σ 1/R_i = 36.67 S: 5853.4 V, lower still
    # at the edges' undershoot.
    sc = sg.paper_scenario()
    sc = replace(sc, simulation=replace(sc.simulation, t_s=5.0))
    code = main(["run", "--quiet", "--out", str(tmp_path / "slow"), _toml(sc, tmp_path)])
    err = capsys.readouterr().err
    assert "warning" in err
    assert "less than the sample time" in err
    summary = json.loads((tmp_path / "slow" / "summary.json").read_text())
    g = 1 / 0.05 + 1 / 0.1 + 1 / 0.225 + 1 / 0.45
    v32 = (6000 + np.sqrt(6000**2 - 4 * 32e6 / g)) / 2
    assert summary["Vo_min"] < v32
    # the samples at 5, 10, 15 and 20 s see at most 26 MW (equilibrium ≈ 5879 V): they miss
    # the pulse train at 12–14 s on 24 MW
    assert summary["Vo_min_sampled"] > v32 + 20
    assert summary["warnings"]
    assert code in (0, 3)


@dataclass(frozen=True)
class Spy:
    """Droop with a prediction model: records, in ``seen``, the sample times at which it was
    handed a new model (its ``adapted``), so the test reads when the controller was told."""

    seen: list
    told: bool = False
    name: str = "spy"
    horizon: int = 1
    preview: sg.Preview = sg.Preview.HOLD

    def start(self, grid, x0, t0):
        return None

    def adapted(self, model):
        return replace(self, told=True)

    def step(self, t, x, forecast, memory):
        if self.told:
            self.seen.append(t)
        return sg.Action(u=np.zeros(4), memory=memory)


@pytest.mark.parametrize("delay, expected", [(None, 10.05), (0.2, 10.2), (0.0, 10.0)])
def test_the_controller_is_told_of_a_trip_after_the_detection_delay(delay, expected):
    seen: list = []
    events = [sg.Event(kind="trip", time=10.0, unit="SGa")]
    r = sg.simulate(sg.paper_grid(), Spy(seen), sg.paper_profile(), t_final=10.5, t_s=0.05,
                    events=events, detection_delay=delay)
    assert seen[0] == pytest.approx(expected, abs=1e-9)
    assert r.info["faults"][0]["detected_at"] == pytest.approx(expected, abs=1e-9)


def test_an_event_detection_delay_overrides_the_scenario():
    seen: list = []
    events = [sg.Event(kind="trip", time=10.0, unit="SGa", detection_delay=0.3)]
    sg.simulate(sg.paper_grid(), Spy(seen), sg.paper_profile(), t_final=10.5, t_s=0.05,
                events=events, detection_delay=0.1)
    assert seen[0] == pytest.approx(10.3, abs=1e-9)


@dataclass(frozen=True)
class ModelSpy(Spy):
    """A :class:`Spy` with a prediction model of its own; records the models it is handed."""

    model: sg.GridModel | None = None
    handed: list = field(default_factory=list)

    def adapted(self, model):
        self.handed.append(model)
        return replace(self, told=True, model=model)


def test_a_model_error_survives_a_trip():
    # the controller's model has every R, L, C 10 % off the plant's: after the trip it must be
    # handed its own model with SGa tripped, not the plant's true one
    grid = sg.paper_grid()
    own = sg.GridModel(sg.UncertaintySettings(model_error_pct=10.0).controller_grid(grid))
    spy = ModelSpy([], model=own)
    sg.simulate(grid, spy, sg.paper_profile(), t_final=10.5, t_s=0.05,
                events=[sg.Event(kind="trip", time=10.0, unit="SGa")])
    assert spy.handed == [own.disconnected("SGa")]
    assert spy.handed[0] != sg.GridModel(grid).disconnected("SGa")
    assert spy.handed[0].grid.units[0].R == pytest.approx(grid.units[0].R * 1.1, rel=1e-12)


@pytest.mark.slow
def test_trip_is_read_right():
    run = sg.run_scenario(sg.load_scenario("paper-sg-trip").with_controller("nmpc-central"))
    m, r = run.metrics, run.result
    # CS-I applies one δV to every unit, so in steady state P_a/P_b = R_b/R_a = 0.1/0.05 = 2
    # (docs/model.md §7): the headline is that ratio over the windows where both SGs are connected,
    # not averaged with the zeros after SGa's trip. 1e-3: the windows' residual transients.
    assert m["sharing_ratio"]["SGa/SGb"] == pytest.approx(2.0, abs=1e-3)
    assert all("SGa/SGb" not in w for w in m["sharing_ratio_windows"] if w["before"] > 10.0)
    # the disconnection is not a ramp: SGa's largest rate is the one before the trip, by hand
    i = r.currents[:, 0]
    # the trip at t = 10 s opens the branch at once: the sample at 10 s already reads zero,
    # so the intervals ending before 10 s are those with SGa connected throughout
    before = r.t[1:] < 10.0 - 1e-9
    by_hand = np.max(np.abs(np.diff(i))[before]) * 6000 / 0.05 * 1e-6
    assert m["ramp"]["SGa"]["max_MW_per_s"] == pytest.approx(by_hand, rel=1e-9)
    drop = abs(i[np.searchsorted(r.t, 10.0) - 1]) * 6000 / 0.05 * 1e-6
    assert by_hand < drop  # the drop to zero would have dominated
    assert m["faults"] == [{"kind": "trip", "time": 10.0, "unit": "SGa",
                            "detected_at": pytest.approx(10.05)}]


@pytest.mark.slow
def test_overruns_are_counted_and_degrade_the_run(tmp_path):
    # t_s = 1 ms with IPOPT (several ms per solve): most solves overrun. The reference count
    # is read from solver.csv, not from the metrics.
    sc = sg.paper_scenario().with_controller("nmpc-central")
    sc = replace(sc, simulation=replace(sc.simulation, t_s=0.001, t_final=0.05),
                 nmpc=replace(sc.nmpc, solver="ipopt"))
    code = main(["run", "--quiet", "--out", str(tmp_path / "o"), _toml(sc, tmp_path)])
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    with open(tmp_path / "o" / "solver.csv") as fh:
        times = [float(row["solve_time_ms"]) for row in csv.DictReader(fh)]
    count = sum(1 for t in times if t > 1.0)
    assert count > 0
    assert summary["overruns"]["count"] == count
    assert summary["overruns"]["worst_ms"] == pytest.approx(max(times), rel=1e-5)
    assert summary["status"] == "degraded"
    assert code == 3
    assert any("longer than the sample time" in r for r in summary["status_reasons"])


def test_paper_primary_is_complete(paper_primary_run):
    m = sg.compute_metrics(paper_primary_run, [])
    status, reasons = assess(paper_primary_run, m)
    # droop on ``paper``: the edges' ringing takes the bus below −4 % for a few ms
    assert status is sg.RunStatus.DEGRADED
    assert len(reasons) == 1
    assert "±4 % band" in reasons[0]


def test_a_plan_slack_before_a_fault_is_detected_is_said_so(paper_primary_run):
    """Steps between a fault and its detection plan on the grid before it (a dead bus still
    in the model needs the band's slack from 0 V): the slack reason counts them and gives
    the largest slack inside and outside those windows. Stats and faults written by hand: a
    fault at 2.5 s detected at 2.55 s, slacks of 11520 V at 2.5 s and 3 V at 4.0 s."""
    run = paper_primary_run
    t = run.t[:len(run.u)]
    slack = np.where(np.isclose(t, 2.5), 11520.0, np.where(np.isclose(t, 4.0), 3.0, 0.0))
    stats = tuple(sg.StepStats(slack=float(v)) for v in slack)
    result = replace(run, stats=stats)
    m = sg.compute_metrics(result, []).with_items(
        faults=[{"kind": "breaker", "line": "X", "time": 2.5, "detected_at": 2.55}])
    reason = next(r for r in assess(result, m)[1] if "soft voltage band" in r)
    assert "by up to 1.15e+04 V" in reason
    assert "1 of 2 fall between a fault and its detection" in reason
    assert "up to 1.15e+04 V there, 3 V elsewhere" in reason
    # never detected within the run: stale to its end
    m = m.with_items(faults=[{"kind": "trip", "unit": "SGa", "time": 3.0, "detected_at": None}])
    reason = next(r for r in assess(result, m)[1] if "soft voltage band" in r)
    assert "1 of 2 fall between" in reason
    assert "up to 3 V there, 1.15e+04 V elsewhere" in reason
