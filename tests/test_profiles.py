"""Load profiles (docs/scenarios.md §8–§10): every signal kind, breakpoints, means, CSV, dict form.

Expected values are worked out by hand from each signal's definition; the paper profile is
compared with the docs/model.md §9.1 text typed into tests/conftest.py.
"""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from shipgrid.errors import ConfigError
from shipgrid.plant.profiles import LoadProfile, paper_profile
from shipgrid.plant.signals import (
    Constant,
    Pulse,
    PulseTrain,
    Ramp,
    Step,
    Table,
    signal_from_dict,
)


def values(sig, ts):
    return list(np.asarray(sig.value(np.asarray(ts, dtype=float))))


# ---- signal kinds --------------------------------------------------------------------------
# All comparisons in this section are exact: the inputs are dyadic or the operations are
# selections of stored constants, so there is no rounding to allow for unless stated.
def test_constant():
    s = Constant(value_W=5e6)
    assert values(s, [-1.0, 0.0, 3.0, 1e9]) == [5e6] * 4
    assert s.breakpoints() == ()
    assert list(s.slope(np.array([0.0, 2.0]))) == [0.0, 0.0]


def test_step_right_continuous():
    s = Step(time=2.0, value_W=7.0)
    assert values(s, [0.0, 1.999999, 2.0, 2.000001, 50.0]) == [0.0, 0.0, 7.0, 7.0, 7.0]
    assert s.breakpoints() == (2.0,)


def test_pulse_right_continuous_at_both_edges():
    s = Pulse(start=1.0, duration=0.5, value_W=3.0)
    # At the start the value after (3); at the end the value after (0).
    assert values(s, [0.99, 1.0, 1.25, 1.4999, 1.5, 2.0]) == [0.0, 3.0, 3.0, 3.0, 0.0, 0.0]
    assert s.breakpoints() == (1.0, 1.5)


def test_pulse_train():
    s = PulseTrain(start=1.0, on=0.25, off=0.25, count=3, value_W=4.0)
    # Pulses on [1, 1.25), [1.5, 1.75), [2, 2.25); no fourth one at 2.5.
    ts = [0.9, 1.0, 1.2, 1.25, 1.4, 1.5, 1.75, 2.0, 2.24, 2.25, 2.5, 2.6]
    assert values(s, ts) == [0, 4, 4, 0, 0, 4, 0, 4, 4, 0, 0, 0]
    assert s.breakpoints() == (1.0, 1.25, 1.5, 1.75, 2.0, 2.25)


def test_pulse_train_non_dyadic_period():
    s = PulseTrain(start=0.1, on=0.2, off=0.3, count=2, value_W=1.0)
    # Breakpoints start + n(on+off) (+on): 0.1, 0.3, 0.6, 0.8. 1e-12 covers the rounding
    # of start + n·period.
    assert s.breakpoints() == pytest.approx((0.1, 0.3, 0.6, 0.8), abs=1e-12)
    assert values(s, [0.2, 0.45, 0.7, 0.9]) == [1.0, 0.0, 1.0, 0.0]


def test_ramp_values_and_slope():
    s = Ramp(start=1.0, end=3.0, value_W=10.0)
    assert values(s, [0.0, 1.0, 1.5, 2.0, 3.0, 4.0]) == [0.0, 0.0, 2.5, 5.0, 10.0, 10.0]
    # Right derivative: 10/2 W/s on [1, 3), 0 elsewhere (at 3 the slope after is 0).
    slope = list(s.slope(np.array([0.5, 1.0, 2.0, 2.999, 3.0, 4.0])))
    assert slope == [0.0, 5.0, 5.0, 5.0, 0.0, 0.0]
    assert s.breakpoints() == (1.0, 3.0)


def test_negative_ramp():
    s = Ramp(start=0.0, end=4.0, value_W=-8.0)
    assert values(s, [1.0, 4.0, 5.0]) == [-2.0, -8.0, -8.0]
    assert list(s.slope(np.array([1.0]))) == [-2.0]


def test_table_hold():
    s = Table(times=(0.0, 1.0, 3.0), values=(5.0, 7.0, 2.0), interpolation="hold")
    ts = [-1.0, 0.0, 0.999, 1.0, 2.9, 3.0, 10.0]
    assert values(s, ts) == [5.0, 5.0, 5.0, 7.0, 7.0, 2.0, 2.0]
    assert list(s.slope(np.array(ts))) == [0.0] * len(ts)
    assert s.breakpoints() == (0.0, 1.0, 3.0)


def test_table_linear():
    s = Table(times=(0.0, 1.0, 3.0), values=(5.0, 7.0, 2.0), interpolation="linear")
    ts = [-1.0, 0.0, 0.5, 1.0, 2.0, 3.0, 10.0]
    assert values(s, ts) == [5.0, 5.0, 6.0, 7.0, 4.5, 2.0, 2.0]
    # Slopes 2 W/s on [0, 1), −2.5 W/s on [1, 3), 0 outside (right derivatives).
    assert list(s.slope(np.array(ts))) == [0.0, 2.0, 2.0, -2.5, -2.5, 0.0, 0.0]


def test_table_default_is_hold():
    assert Table(times=(0.0, 1.0), values=(1.0, 2.0)).value(0.5) == 1.0


# ---- the profile ---------------------------------------------------------------------------
@pytest.fixture
def mixed():
    return LoadProfile(cpl=(Ramp(start=1.0, end=3.0, value_W=10.0), Constant(value_W=2.0)),
                       ppl=(Pulse(start=1.5, duration=0.5, value_W=4.0),))


def test_loads_shape_and_sum(mixed):
    t = np.array([[0.0, 1.5], [2.0, 3.5]])
    d = mixed.loads(t)
    assert d.shape == (2, 2, 2)
    # Hand values: cpl = 2 + ramp, ramp(1.5) = 2.5, ramp(2) = 5, ramp(≥3) = 10.
    np.testing.assert_array_equal(d[..., 0], [[2.0, 4.5], [7.0, 12.0]])
    np.testing.assert_array_equal(d[..., 1], [[0.0, 4.0], [0.0, 0.0]])
    np.testing.assert_array_equal(mixed.total(t), d.sum(-1))
    np.testing.assert_array_equal(mixed.slopes(np.array([0.0, 2.0]))[:, 0], [0.0, 5.0])


def test_profile_breakpoints(mixed):
    assert mixed.breakpoints() == (1.0, 1.5, 2.0, 3.0)
    assert mixed.breakpoints(1.0, 3.0) == (1.5, 2.0)  # strictly inside


def test_mean_against_hand_integral(mixed):
    # cpl on [0.5, 2.5]: ∫2 dt = 4, ∫ramp = ½·1.5 s·7.5 W = 5.625 -> mean 9.625/2.
    # ppl: the pulse [1.5, 2) lies inside: 4 W·0.5 s = 2 -> mean 1.
    # Exact piecewise-affine integration; 1e-14 relative for the rounding of a few sums.
    np.testing.assert_allclose(mixed.mean(0.5, 2.5), [9.625 / 2, 1.0], rtol=1e-14)
    # An interval whose ends are breakpoints: ramp from 2.5 to 5 (mean 3.75) + 2; pulse 4.
    np.testing.assert_allclose(mixed.mean(1.5, 2.0), [5.75, 4.0], rtol=1e-14)
    # Entirely after the ramp: constant 12 and 0.
    np.testing.assert_allclose(mixed.mean(3.0, 7.0), [12.0, 0.0], rtol=1e-14)


def test_affine_gives_right_limit_and_slope(mixed):
    # On [1.5, 2.0]: d(1.5⁺) = [2 + 2.5, 4], slopes [5, 0]. 1e-12: d(a⁺) is evaluated at the
    # midpoint and extrapolated back, one rounding of slope·(mid − a).
    d0, slope = mixed.affine(1.5, 2.0)
    np.testing.assert_allclose(d0, [4.5, 4.0], rtol=1e-12)
    np.testing.assert_allclose(slope, [5.0, 0.0], rtol=1e-12)
    # On [2.0, 2.2]: the pulse has ended at 2.0 (right-continuous), ramp at 5 W.
    d0, slope = mixed.affine(2.0, 2.2)
    np.testing.assert_allclose(d0, [7.0, 0.0], rtol=1e-12, atol=1e-12)  # atol: the 0 entry
    np.testing.assert_allclose(slope, [5.0, 0.0], rtol=1e-12)
    d0, slope = mixed.affine(3.0, 4.0)
    np.testing.assert_array_equal(d0, [12.0, 0.0])
    np.testing.assert_array_equal(slope, [0.0, 0.0])


def test_paper_profile_matches_spec(spec):
    pp = paper_profile()
    ts = np.concatenate([np.arange(0, 20001) * 1e-3, spec.breakpoints,
                         np.array(spec.breakpoints) - 1e-9, np.array(spec.breakpoints) + 1e-9])
    d = pp.loads(ts)
    # docs/model.md §9.1 by hand (values are stored constants: exact).
    np.testing.assert_array_equal(d[:, 0], [spec.cpl(t) for t in ts])
    np.testing.assert_array_equal(d[:, 1], [spec.ppl(t) for t in ts])
    assert pp.breakpoints(0.0, 20.0) == spec.breakpoints
    assert [b for b in pp.breakpoints() if b > 0.0] == list(spec.breakpoints)
    # From docs/model.md §9.1: totals 18..32 MW; every breakpoint on a 0.05 s sample.
    assert d.sum(1).min() == 18e6
    assert d.sum(1).max() == 32e6
    for b in spec.breakpoints:
        assert abs(b / 0.05 - round(b / 0.05)) < 1e-9  # rounding of b/0.05 only


def test_paper_profile_means_on_samples(spec):
    pp = paper_profile()
    for k in range(400):
        a, b = k * 0.05, (k + 1) * 0.05
        mid = 0.5 * (a + b)
        # No breakpoint falls inside a sample interval, so the mean is the held value
        # (1e-12: rounding of sum·h/h).
        np.testing.assert_allclose(pp.mean(a, b), [spec.cpl(mid), spec.ppl(mid)], rtol=1e-12)


# ---- CSV -----------------------------------------------------------------------------------
CSV_TEXT = "t,P_CPL,P_PPL\n0,10e6,0\n1,12e6,1e6\n3,12e6,0\n"


def test_from_csv_hold(tmp_path):
    p = tmp_path / "load.csv"
    p.write_text(CSV_TEXT)
    prof = LoadProfile.from_csv(p)
    d = prof.loads(np.array([0.0, 0.5, 1.0, 2.0, 3.0, 5.0]))
    np.testing.assert_array_equal(d[:, 0], [10e6, 10e6, 12e6, 12e6, 12e6, 12e6])
    np.testing.assert_array_equal(d[:, 1], [0, 0, 1e6, 1e6, 0, 0])
    assert prof.breakpoints(0.0, 10.0) == (1.0, 3.0)
    assert prof.source == str(p)


def test_from_csv_linear(tmp_path):
    p = tmp_path / "load.csv"
    p.write_text(CSV_TEXT)
    prof = LoadProfile.from_csv(p, interpolation="linear")
    d = prof.loads(np.array([0.5, 1.0, 2.0, 5.0]))
    # Linear between rows: (10 -> 12) MW over [0, 1], (1 -> 0) MW over [1, 3].
    # 1e-12 relative: np.interp rounding on 1e7-sized numbers (a few ulp).
    np.testing.assert_allclose(d[:, 0], [11e6, 12e6, 12e6, 12e6], rtol=1e-12)
    # atol 1e-6 W only for the exact-zero entry (rtol is meaningless at 0).
    np.testing.assert_allclose(d[:, 1], [0.5e6, 1e6, 0.5e6, 0.0], rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(prof.slopes(np.array([0.5, 2.0]))[:, 1], [1e6, -0.5e6],
                               rtol=1e-12)
    # Mean of a linear table over [0, 3]: cpl (11 + 2·12)/3 MW, ppl (0.5 + 2·0.5)/3 MW.
    np.testing.assert_allclose(prof.mean(0.0, 3.0), [35e6 / 3, 0.5e6], rtol=1e-12)


@pytest.mark.parametrize("text, line, what", [
    ("time,P_CPL,P_PPL\n0,1,0\n", 1, "header"),
    ("t,P_CPL\n0,1\n", 1, "header"),
    ("t,P_CPL,P_PPL\n0,1,0\n1,abc,0\n", 3, "number"),
    ("t,P_CPL,P_PPL\n0,1,0\n1,,0\n", 3, "number"),
    ("t,P_CPL,P_PPL\n0,1,0\n1,nan,0\n", 3, "finite"),
    ("t,P_CPL,P_PPL\n0,1,0\n2,1,0\n2,1,0\n", 4, "increasing"),
    ("t,P_CPL,P_PPL\n0,1,0\n2,1,0\n1,1,0\n", 4, "increasing"),
    ("t,P_CPL,P_PPL\n0,1\n", 2, "3 columns"),
    ("t,P_CPL,P_PPL\n0,1,0\n1,2,0,4\n", 3, "3 columns"),
])
def test_csv_errors_name_file_and_line(tmp_path, text, line, what):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(f"{p}:{line}:") + f".*{what}"):
        LoadProfile.from_csv(p)


def test_csv_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        LoadProfile.from_csv(tmp_path / "nope.csv")


def test_csv_no_rows_and_bad_interpolation(tmp_path):
    p = tmp_path / "empty.csv"
    p.write_text("t,P_CPL,P_PPL\n")
    with pytest.raises(ConfigError, match="no data rows"):
        LoadProfile.from_csv(p)
    q = tmp_path / "ok.csv"
    q.write_text(CSV_TEXT)
    with pytest.raises(ConfigError, match="interpolation"):
        LoadProfile.from_csv(q, interpolation="cubic")


def test_from_dict_csv_relative_to_base_dir(tmp_path):
    (tmp_path / "load.csv").write_text(CSV_TEXT)
    prof = LoadProfile.from_dict({"csv": "load.csv", "interpolation": "linear"},
                                 base_dir=tmp_path)
    assert prof.loads(0.5)[0] == pytest.approx(11e6, rel=1e-12)  # linear, see above


# ---- dict form -----------------------------------------------------------------------------
def test_dict_round_trip_all_kinds():
    prof = LoadProfile(
        cpl=(Constant(value_W=1e6), Step(time=1.0, value_W=2e6),
             Ramp(start=2.0, end=3.5, value_W=-5e5),
             Table(times=(0.0, 4.0, 5.0), values=(0.0, 1e6, 0.0), interpolation="linear")),
        ppl=(Pulse(start=0.5, duration=0.2, value_W=3e6),
             PulseTrain(start=6.0, on=0.1, off=0.4, count=3, value_W=4e6)),
    )
    back = LoadProfile.from_dict(prof.to_dict())
    assert back == prof
    t = np.linspace(-1, 10, 1101)
    np.testing.assert_array_equal(back.loads(t), prof.loads(t))


def test_paper_profile_dict_round_trip():
    pp = paper_profile()
    assert LoadProfile.from_dict(pp.to_dict()) == pp


def test_dict_form_uses_value_key():
    d = LoadProfile(cpl=(Step(time=1.0, value_W=2.0),)).to_dict()
    assert d == {"cpl": [{"kind": "step", "time": 1.0, "value": 2.0}], "ppl": []}


def test_signal_to_dict_round_trip():
    s = Pulse(start=1.0, duration=2.0, value_W=3.0)
    assert signal_from_dict(s.to_dict(), "profile.ppl[0]") == s


@pytest.mark.parametrize("data, pattern", [
    ({"kind": "sine", "value": 1.0}, r"profile.cpl\[0\].kind must be one of"),
    ({"value": 1.0}, r"kind must be one of"),
    ({"kind": "step", "time": 1.0, "valeu": 1.0}, r"unknown key 'valeu'; did you mean 'value'"),
    ({"kind": "pulse", "start": 1.0, "value": 1.0}, r"pulse signal needs \['duration'\]"),
    ({"kind": "ramp", "start": 2.0, "end": 2.0, "value": 1.0}, r"ramp end must be > start"),
    ({"kind": "ramp", "start": 2.0, "end": 1.0, "value": 1.0}, r"ramp end must be > start"),
    ({"kind": "pulse", "start": 1.0, "duration": -0.1, "value": 1.0}, r"duration must be"),
    ({"kind": "pulse", "start": 1.0, "duration": 0.0, "value": 1.0}, r"duration must be"),
    ({"kind": "pulse_train", "start": 0.0, "on": 0.1, "off": 0.1, "count": 0, "value": 1.0},
     r"count must be an integer >= 1"),
    ({"kind": "pulse_train", "start": 0.0, "on": 0.1, "off": 0.1, "count": 2.5, "value": 1.0},
     r"count must be an integer"),
    ({"kind": "pulse_train", "start": 0.0, "on": 0.1, "off": -0.1, "count": 2, "value": 1.0},
     r"off must be"),
    ({"kind": "step", "time": "1", "value": 1.0}, r"time must be a number"),
    ({"kind": "step", "time": float("nan"), "value": 1.0}, r"time must be finite"),
    ({"kind": "constant", "value": True}, r"value must be a number"),
    ({"kind": "table", "times": [0.0, 1.0], "values": [1.0]}, r"same length"),
    ({"kind": "table", "times": [0.0, 0.0], "values": [1.0, 2.0]}, r"strictly increasing"),
    ({"kind": "table", "times": [], "values": []}, r"non-empty list"),
    ({"kind": "table", "times": [0.0], "values": [1.0], "interpolation": "spline"},
     r"interpolation must be one of \['hold', 'linear'\]"),
])
def test_bad_signal_dicts(data, pattern):
    with pytest.raises(ConfigError, match=pattern):
        LoadProfile.from_dict({"cpl": [data]})


def test_bad_profile_tables():
    with pytest.raises(ConfigError, match=r"unknown key 'ppll'; did you mean 'ppl'"):
        LoadProfile.from_dict({"ppll": []})
    with pytest.raises(ConfigError, match="either csv or cpl/ppl"):
        LoadProfile.from_dict({"csv": "x.csv", "cpl": []})
    with pytest.raises(ConfigError, match="must be a list"):
        LoadProfile.from_dict({"cpl": {"kind": "constant", "value": 1.0}})
    with pytest.raises(ConfigError, match="must be a table"):
        LoadProfile.from_dict({"cpl": [3.0]})


def test_a_pulse_train_is_evaluated_from_its_nearest_pulses_at_any_count():
    """value(t) and breakpoints(t0, t1) visit only the pulses near t or inside [t0, t1]: the
    same values as the sum over every pulse, and a count of 10⁹ costs no more than one of 4
    (summing or listing every pulse ran out of memory)."""
    few = PulseTrain(start=12.0, on=0.25, off=0.25, count=4, value_W=5e6)
    many = replace(few, count=10**9)
    t = np.r_[np.linspace(0.0, 14.0, 2801), 12.0, 12.25, 13.75, 14.0]
    ref = sum(5e6 * ((t >= 12.0 + 0.5 * n) & (t < 12.0 + 0.5 * n + 0.25)) for n in range(4))
    assert np.array_equal(few.value(t), ref)
    assert np.array_equal(many.value(t[t < 14.0]), ref[t < 14.0])
    assert many.value(np.array([14.0, 1e6 + 12.1]))[1] == 5e6  # pulse 2·10⁶ of the 10⁹
    assert few.breakpoints() == (12.0, 12.25, 12.5, 12.75, 13.0, 13.25, 13.5, 13.75)
    assert many.breakpoints(0.0, 13.0) == (12.0, 12.25, 12.5, 12.75, 13.0)
    assert len(many.breakpoints(0.0, 20.0)) == 33  # 16 pulses in [12, 20), and 20 s starts one


def test_a_notebooks_lists_arrays_and_numpy_scalars_are_taken():
    """What a notebook computes is accepted: a list or array of table points, NumPy scalars
    (np.int64, np.float32) as numbers; a NumPy boolean is still not a number."""
    import shipgrid as sg

    t = Table(times=[0.0, 1.0], values=np.array([1e6, 2e6]))
    assert t.times == (0.0, 1.0)
    assert t.values == (1e6, 2e6)
    assert Constant(value_W=np.int64(1_000_000)).value_W == 1e6
    assert sg.SimulationSettings(t_final=np.float64(1.0), t_s=np.int64(1)).t_s == 1.0
    with pytest.raises(ConfigError, match="must be a number"):
        Constant(value_W=np.bool_(True))
