"""Tolerance envelopes and their verdicts (docs/compliance.md).

The references: the continuous figures of the same run (the excursions beyond ±1 % add up to
``time_outside_1pct_s``, the farthest reaches ``Vo_min``), and the plant integrator's dense
output of the same run at 0.05 ms, thresholded sample by sample: the longest excursion
beyond ±1 % it shows agrees with the interpolant's within two dense steps.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import shipgrid as sg
from shipgrid.cli import main
from shipgrid.compliance import (
    BUILTIN_ENVELOPES,
    Limit,
    Recovery,
    ToleranceEnvelope,
    excursion_record,
    judge,
    load_envelope,
)
from shipgrid.errors import ConfigError

DENSE_DT = 5e-5


@pytest.fixture(scope="module")
def cs1():
    sc = sg.load_scenario("paper").with_controller("nmpc-central")
    return sg.run_scenario(replace(sc, simulation=replace(sc.simulation, dense_dt=DENSE_DT)))


def _envelope(*limits: Limit) -> ToleranceEnvelope:
    return ToleranceEnvelope("test", "this test", True, limits)


@pytest.mark.slow  # the 20 s CS-I run with dense output at 0.05 ms
def test_the_excursions_are_the_continuous_figures(cs1):
    m, v_ref = cs1.metrics, cs1.scenario.grid.V_ref
    one = [e for e in cs1.result.excursions[0] if e.band == 0.01]
    assert sum(e.duration.sum() for e in one) == pytest.approx(m["time_outside_1pct_s"],
                                                               abs=1e-9)
    farthest = max(v_ref - m["Vo_min"], m["Vo_max"] - v_ref)
    assert max(e.peak.max() for e in one) == pytest.approx(farthest, rel=1e-12)


@pytest.mark.slow  # the 20 s CS-I run with dense output at 0.05 ms
def test_the_longest_excursion_agrees_with_the_dense_output(cs1):
    d = cs1.result.dense
    outside = np.abs(d.x[:, 0] - cs1.scenario.grid.V_ref) > 0.01 * cs1.scenario.grid.V_ref
    edges = np.diff(np.r_[0, outside.astype(int), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    longest_dense = float(np.max(ends - starts)) * DENSE_DT
    res = judge(excursion_record(cs1.result), _envelope(Limit(0.01, 0.01, 0.002)))
    worst = res["buses"]["Vo"][0]["worst_s"]
    assert worst == pytest.approx(longest_dense, abs=2 * DENSE_DT)


@pytest.mark.slow  # the 20 s CS-I run with dense output at 0.05 ms
def test_paper_cs1_against_the_bands(cs1):
    record = json.loads(json.dumps(excursion_record(cs1.result)))  # as a folder holds it
    assert judge(record, load_envelope("paper-band"))["verdict"] == "compliant"
    five = judge(record, _envelope(Limit(0.01, 0.01, 0.005)))
    assert five["verdict"] == "compliant"
    two = judge(record, _envelope(Limit(0.01, 0.01, 0.002)))
    assert two["verdict"] == "non-compliant"
    row = two["buses"]["Vo"][0]
    assert row["worst_s"] > 0.002
    assert row["margin_s"] == pytest.approx(0.002 - row["worst_s"])
    assert "±1 % for at most 0.002 s broken" in two["why"][0]
    # a band the run did not record cannot be judged from its folder
    odd = judge(record, _envelope(Limit(0.027, 0.027, 0.0)))
    assert odd["verdict"] == "not-evaluable"
    assert "2.7 %" in odd["why"][0]


def test_check_and_run_envelope_from_the_command_line(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text('name = "x"\nsource = "y"\nverified = true\n'
                    '[[limits]]\nband_pct = 2.7\nmax_s = 0.0\n', encoding="utf-8")
    out = tmp_path / "run"
    assert main(["run", "paper", "--quiet", "--out", str(out),
                 "--set", "simulation.t_final=2"]) in (0, 3)
    assert main(["check", str(out), "--envelope", str(spec)]) == 1  # 2.7 % not recorded
    assert main(["check", str(out), "--envelope", "paper-band"]) == 0
    assert json.loads((out / "compliance.json").read_text())["verdict"] == "compliant"
    # asked at the run, the envelope's own band is recorded and judged
    code = main(["run", "paper", "--quiet", "--out", str(out), "--set", "simulation.t_final=2",
                 "--envelope", str(spec)])
    verdict = json.loads((out / "compliance.json").read_text())
    assert verdict["verdict"] in ("compliant", "non-compliant")
    assert code == (3 if verdict["verdict"] == "non-compliant" else 0)
    capsys.readouterr()
    spec.write_text('name = "x"\nsource = "y"\nverified = true\n'
                    '[[limits]]\nband_pc = 2.7\nmax_s = 0.0\n', encoding="utf-8")
    assert main(["check", str(out), "--envelope", str(spec)]) == 2
    err = capsys.readouterr().err
    assert "limits[0]: unknown key 'band_pc'; did you mean 'band_pct'?" in err
    assert len(err.strip().splitlines()) == 1
    assert main(["check", str(tmp_path / "nowhere"), "--envelope", "paper-band"]) == 2


@pytest.mark.slow  # the 20 s CS-I run with dense output at 0.05 ms
def test_a_run_that_stopped_early_is_not_evaluable(cs1):
    record = {**excursion_record(cs1.result), "complete": False, "message": "interrupted"}
    res = judge(record, load_envelope("paper-band"))
    assert res["verdict"] == "not-evaluable"
    assert "stopped early" in res["why"][0]


@pytest.mark.slow  # the 20 s CS-I run with dense output at 0.05 ms
def test_the_builtin_envelopes_load_and_a_placeholder_says_so(cs1, capsys):
    for name in BUILTIN_ENVELOPES:
        assert load_envelope(name).limits
    res = judge(excursion_record(cs1.result), load_envelope("template"))
    assert any("placeholder" in w for w in res["why"])
    assert main(["envelope", "show", "template"]) == 0
    assert "verified = false" in capsys.readouterr().out


@pytest.mark.parametrize(("raw", "words"), [
    ({"name": "x", "source": "y", "verified": True, "limits": []}, "non-empty list"),
    ({"name": "x", "source": "y", "verified": "yes", "limits": [{}]}, "verified must be"),
    ({"name": "x", "source": "y", "verified": True,
      "limits": [{"band_pct": 4, "upper_pct": 2, "max_s": 0}]}, "not both"),
    ({"name": "x", "source": "y", "verified": True,
      "limits": [{"band_pct": -4, "max_s": 0}]}, "limits[0].band_pct"),
    ({"name": "x", "source": "y", "verified": True, "limits": [{"band_pct": 4}]},
     "max_s is missing"),
])
def test_bad_envelopes_are_refused_naming_the_field(raw, words):
    with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace("]", r"\]")):
        ToleranceEnvelope.from_dict(raw, "spec.toml")


@pytest.mark.slow  # two 20 s runs of paper
def test_compare_carries_the_verdict_as_a_column():
    """`compare --envelope`: each controller's verdict, the same as judging its run alone."""
    from shipgrid.studies.compare import compare

    sc = sg.load_scenario("paper")
    comp = compare(sc, "primary,nmpc-central", envelope=load_envelope("paper-band"))
    for row in comp.rows:
        run = comp.runs[row["controller"]]
        alone = judge(excursion_record(run.result), load_envelope("paper-band"))["verdict"]
        assert row["compliance"] == alone
    assert "| compliance |" in comp.markdown()
    # droop's ringing after a pulse edge takes the bus below −4 % for 6 ms; CS-I's does not
    assert {r["controller"]: r["compliance"] for r in comp.rows} == {
        "primary": "non-compliant", "nmpc-central": "compliant"}


def _record(events, above):
    """A record of one bus whose excursions beyond ±1 % are ``above`` (start, end)."""
    from shipgrid.excursions import Excursions

    up = Excursions(0.01, 1, np.array([a for a, _ in above], float),
                    np.array([b for _, b in above], float), np.full(len(above), 90.0))
    return {"complete": True, "V_ref": 6000.0, "t_final_s": 10.0, "resolution_s": 1e-4,
            "bands_pct": [1.0], "events_s": events,
            "buses": {"Vo": [up.to_dict(), Excursions.none(0.01, -1).to_dict()]}}


@pytest.mark.parametrize(("above", "within", "worst", "at", "verdict"), [
    ([(2.0, 2.1), (2.3, 2.45)], 0.5, 0.45, 2.0, "compliant"),  # back at 2.45 s
    ([(2.0, 2.1), (2.3, 2.45)], 0.4, 0.45, 2.0, "non-compliant"),
    ([(4.9, 5.2)], 0.5, 3.0, 2.0, "non-compliant"),  # still out at the next event (5 s): 3 s
    ([], 0.001, 0.0, 2.0, "compliant"),
])
def test_recovery_is_the_last_exit_from_the_band_after_each_event(above, within, worst, at,
                                                                  verdict):
    env = ToleranceEnvelope.from_dict(
        {"name": "r", "source": "this test", "verified": True,
         "limits": [{"band_pct": 1.0, "max_s": 10.0}],
         "recovery": [{"band_pct": 1.0, "within_s": within}]}, "r")
    assert ToleranceEnvelope.from_dict(env.to_dict(), "again") == env
    row = judge(_record([2.0, 5.0], above), env)["buses"]["Vo"][1]
    assert row["worst_s"] == pytest.approx(worst)
    assert row["worst_at_s"] == at
    assert row["verdict"] == verdict


def test_a_record_without_its_load_events_cannot_judge_recovery():
    env = ToleranceEnvelope("r", "t", True, (Limit(0.01, 0.01, 10.0),),
                            (Recovery(0.01, 0.5),))
    record = _record([2.0], [])
    del record["events_s"]
    assert judge(record, env)["verdict"] == "not-evaluable"
