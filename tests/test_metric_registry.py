"""The metric registry (shipgrid.metrics.registry) against real runs, and the places that
take their words from it: the run report, the summary of ``shipgrid run``, the comparison
table, the sweep figures and the check of a sweep's ``metrics = [...]``.

A metric a run records that the registry does not know (a new one, or a typo in its key)
fails here, and so does a registry entry that no run records."""

from __future__ import annotations

import json
import math
import pickle
from dataclasses import replace

import pytest

import shipgrid as sg
from shipgrid.errors import ConfigError
from shipgrid.metrics import (
    METRICS,
    Metrics,
    UnknownMetricError,
    find_metric,
    flatten_metrics,
    metric,
    metric_keys,
)
from shipgrid.metrics.lines import summary_lines
from shipgrid.output import write_json
from shipgrid.report.pages import run_report_html
from shipgrid.studies.compare import Comparison, comparison_rows
from shipgrid.studies.sweep import Sweep
from shipgrid.studies.sweep.figures import plot_heatmap, plot_pareto

LISTS = {"events", "sharing_ratio_windows", "faults", "sharing_by_topology"}
"""The metrics that are lists (per event, per window, per fault): left to summary.json (and a
network's ``islands``)."""


def short(name: str, t_final: float = 1.0) -> sg.Scenario:
    sc = sg.load_scenario(name)
    return replace(sc, simulation=replace(sc.simulation, t_final=t_final))


@pytest.fixture(scope="module")
def runs() -> dict[str, sg.Run]:
    """Droop and the central NMPC on a 1 s paper run, droop on the paper-limits grid (its
    ramp limits and states of charge) and on the two-zone network (its buses)."""
    return {"primary": sg.run_scenario(short("paper").with_controller("primary")),
            "nmpc-central": sg.run_scenario(short("paper").with_controller("nmpc-central")),
            "limits": sg.run_scenario(short("paper-limits").with_controller("primary")),
            "network": sg.run_scenario(short("two-zone", 0.5).with_controller("primary"))}


# ---- the registry against real runs ----------------------------------------------------------
def test_every_scalar_of_a_run_is_registered(runs):
    for name, run in runs.items():
        for key, value in flatten_metrics(run.metrics).items():
            spec = find_metric(key)
            assert spec is not None, f"{name}: metric {key!r} has no registry entry"
            if spec.source == "solver":
                assert value is None or isinstance(value, str | bool), key
            elif spec.source == "integrator":
                assert value is None or isinstance(value, str | int), key
            else:
                assert spec.source == "run", key
                assert value is None or isinstance(value, int | float), key
        lists = LISTS | ({"islands"} if name == "network" else set())
        assert set(run.metrics) - {k.split(".", 1)[0] for k in metric_keys()} == lists


def test_every_registry_entry_occurs_in_a_run(runs):
    """Each entry of a run's metrics (not a pattern, not a study's column, not one of a run
    with uncertainty) is in the metrics of droop and of the NMPC alike."""
    flat = {name: flatten_metrics(run.metrics) for name, run in runs.items()}
    for spec in METRICS:
        if spec.source == "run" and not spec.is_pattern:
            for name in ("primary", "nmpc-central"):
                assert spec.key in flat[name], f"{spec.key!r} is in no {name} run's metrics"
        if spec.source == "solver":  # the solver record: a controller with a solver
            assert spec.key in flat["nmpc-central"], spec.key
    patterns = [s for s in METRICS if s.source == "run" and s.is_pattern]
    for spec in patterns:  # every pattern matches something on the limited grid or a network
        assert any(spec.match(k) for k in (*flat["limits"], *flat["network"])), spec.key


def test_the_schema_is_the_same_for_every_controller(runs):
    """The same keys for droop and the NMPC; only the solver record is null for droop."""
    keys = {name: [k for k in flatten_metrics(run.metrics) if k.split(".")[0] != "solver"]
            for name, run in runs.items()}
    assert keys["primary"] == keys["nmpc-central"]
    assert list(runs["primary"].metrics) == list(runs["nmpc-central"].metrics)
    assert runs["primary"].metrics["solver"] is None
    m = runs["primary"].metrics
    assert m["fallbacks"] == {"fallback_shift": 0, "fallback_droop": 0}
    assert m["overruns"]["count"] == 0
    assert m["max_slack_V"] == 0.0


def test_uncertainty_adds_the_registered_degradation():
    sc = short("paper", 0.5)
    sc = sg.Scenario.from_dict({**sc.to_dict(), "uncertainty": {"noise_V": 5.0, "seed": 1}})
    run = sg.run_scenario(sc)
    for key in flatten_metrics(run.metrics):
        if key != "solver":
            spec = metric(key)
            expected = ("uncertainty" if key.startswith("degradation.") else
                        "integrator" if key.startswith("plant_integrator.") else "run")
            assert spec.source == expected
    uncertain = {s.key for s in METRICS if s.source == "uncertainty"}
    assert uncertain <= set(flatten_metrics(run.metrics))


# ---- the registry itself ---------------------------------------------------------------------
def test_labels_say_where_the_voltage_figures_are_taken():
    for spec in METRICS:
        if spec.where == "continuous":
            assert "continuous" in spec.label, spec.key
            assert "at the samples" not in spec.label, spec.key
        elif spec.where == "samples":
            assert "at the samples" in spec.label, spec.key
            assert "continuous" not in spec.label, spec.key
        if spec.key.startswith(("Vo_", "voltage_", "time_outside_", "recovery_")):
            assert spec.where is not None, f"{spec.key}: a voltage figure says where"
        assert spec.better in (None, "lower", "higher")
        assert spec.format(1.0)
        assert spec.format(None) == "–"  # a valid format


def test_lookup_names_the_nearest_key():
    with pytest.raises(UnknownMetricError, match=r"did you mean 'voltage_mape_pct'\?"):
        metric("voltage_mape")
    with pytest.raises(KeyError):
        metric("Vo_mni")
    with pytest.raises(ConfigError, match="unknown metric 'solve_time_ms.mean'"):
        metric("solve_time_ms.mean")
    assert metric("solve_time_ms.median").unit == "ms"
    ratio = metric("sharing_ratio.SGa/SGb")
    assert ratio.key == "sharing_ratio.SGa/SGb"
    assert "SGa/SGb" in ratio.label
    assert metric("ramp.SGa.limit_MW_per_s").label == "ramp limit of SGa"
    assert find_metric("saving_vs_linear-mpc_pct").brief == "saving vs linear-mpc"
    assert find_metric("rating_excess_max_A", sources=("run",)) is None


def test_metrics_keep_the_dict_interface(runs, tmp_path):
    m = runs["nmpc-central"].metrics
    assert isinstance(m, Metrics)
    assert m.voltage_mape_pct == m["voltage_mape_pct"]
    assert m.Vo_min == m["Vo_min"]
    assert m.sharing_ratio is m["sharing_ratio"]
    assert dict(m.items()) == dict(m)
    assert len(m) == len(dict(m))
    assert m.value("solve_time_ms.median") == m["solve_time_ms"]["median"]
    assert m.value("sharing_ratio.SGa/SGb") == m["sharing_ratio"]["SGa/SGb"]
    with pytest.raises(UnknownMetricError, match="did you mean"):
        m.value("solve_time_ms.medain")
    with pytest.raises(KeyError):
        m.value("ramp.SGa.limit_MW_per_s")  # registered, but the paper grid has no limit
    assert m.value("ramp.SGa.limit_MW_per_s", None) is None
    with pytest.raises(AttributeError):
        m.Vo_min = 0.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        m["Vo_min"] = 0.0  # type: ignore[index]
    again = pickle.loads(pickle.dumps(m))
    assert isinstance(again, Metrics)
    assert list(again) == list(m)
    assert again.flat() == pytest.approx(m.flat(), nan_ok=True)
    write_json(tmp_path / "m.json", m)
    back = json.loads((tmp_path / "m.json").read_text())
    assert list(back) == list(m)
    assert back["voltage_mape_pct"] == m["voltage_mape_pct"]
    more = m.with_items(degradation={})
    assert list(more)[-1] == "degradation"
    assert "degradation" not in m
    for name, attr in vars(Metrics).items():  # every typed attribute is a registered key
        if type(attr).__name__ == "_Key":
            assert name in m, name
            assert name in LISTS or metric_keys().count(name) or any(
                k.startswith(name + ".") for k in metric_keys()), name


# ---- the words of the report, the summary, the comparison and the sweeps -------------------
def test_report_and_summary_take_their_labels_from_the_registry(runs):
    run = runs["nmpc-central"]
    page = run_report_html(run, figures={})
    for key in ("voltage_mape_pct", "Vo_min", "Vo_min_sampled", "time_outside_4pct_s_sampled",
                "overruns.count", "energy_delivered_MJ.SGa", "sharing_ratio.Ba/Bb"):
        assert f"<td>{metric(key).label}</td>" in page, key
    assert f"<td>{metric('solve_time_ms.p95').title}</td>" in page  # the solver table
    lines = "\n".join(summary_lines(run.metrics, "nmpc-central"))
    spec = metric("voltage_mape_pct")
    assert f"{spec.format(run.metrics['voltage_mape_pct'])} % at the samples" in lines
    assert f"{metric('Vo_max').format(run.metrics['Vo_max'])} V continuous" in lines


def test_comparison_headers_come_from_the_registry(runs):
    pair = {k: runs[k] for k in ("primary", "nmpc-central")}
    md = Comparison(pair["primary"].scenario, pair, comparison_rows(pair)).markdown()
    head = md.splitlines()[0]
    for key in ("voltage_mape_pct", "Vo_min", "time_outside_1pct_s", "saving_vs_primary_pct",
                "rating_excess_max_A"):
        assert f" {metric(key).brief_title} |" in head, key
    assert "voltage MAPE at the samples (%)" in head
    assert "Vo min, continuous (V)" in head


def _sweep(plots: dict) -> Sweep:
    return Sweep.from_dict({
        "name": "labels", "base": short("paper").to_dict(), "mode": "grid",
        "vary": [{"field": "nmpc.Q", "values": [1.0, 10.0]},
                 {"field": "nmpc.horizon", "values": [5, 10]}], "plots": plots})


def test_sweep_figures_take_their_labels_and_colours_from_the_registry():
    sweep = _sweep({"heatmap": {"x": "nmpc.Q", "y": "nmpc.horizon",
                                "metrics": ["Vo_min", "recovery_time_mean_s"]},
                    "pareto": {"x": "voltage_mape_pct", "y": "Vo_min", "label": "nmpc.Q"}})
    rows = [{"role": "cell", "status": "ok", "nmpc.Q": q, "nmpc.horizon": h,
             "voltage_mape_pct": 0.01 * q * h, "Vo_min": 5900.0 + q + h,
             "recovery_time_mean_s": None if q == 1.0 else 0.1 * h}
            for q in (1.0, 10.0) for h in (5, 10)]
    assert sweep.heatmap is not None
    assert sweep.pareto is not None
    fig = plot_heatmap(rows, sweep, sweep.heatmap, "Vo_min")
    assert fig.get_suptitle().replace("\n", " ") == f"labels: {metric('Vo_min').title}"
    bar = fig.axes[-1]
    assert bar.get_ylabel() == metric("Vo_min").brief_title
    assert fig.axes[0].get_images()[0].get_cmap().name == "viridis_r"  # higher is better
    fig = plot_heatmap(rows, sweep, sweep.heatmap, "recovery_time_mean_s")
    assert fig.axes[0].get_images()[0].get_cmap().name == "viridis"
    assert metric("recovery_time_mean_s").missing in fig.get_supxlabel().replace("\n", " ")
    fig = plot_pareto(rows, sweep, sweep.pareto)
    ax = fig.axes[0]
    assert ax.get_xlabel() == metric("voltage_mape_pct").title
    assert ax.get_ylabel() == metric("Vo_min").title
    assert metric("Vo_min").title in ax.get_title().replace("\n", " ")


@pytest.mark.parametrize(("name", "words"), [
    ("voltage_mape", "did you mean 'voltage_mape_pct'"),
    ("solve_time_ms.medain", "did you mean 'solve_time_ms.median'"),
    ("rating_excess_max_A", "unknown metric 'rating_excess_max_A'"),  # a comparison column
])
def test_sweep_metric_names_are_checked_against_the_registry(name, words):
    with pytest.raises(ConfigError, match=words.replace(".", r"\.")):
        _sweep({"heatmap": {"x": "nmpc.Q", "y": "nmpc.horizon", "metrics": [name]}})
    for ok in ("sharing_ratio.SGa/SGb", "Vo_min_sampled", "ramp.SGa.max_MW_per_s",
               "fallbacks.fallback_droop", "overruns.count"):
        _sweep({"heatmap": {"x": "nmpc.Q", "y": "nmpc.horizon", "metrics": [ok]}})


def test_missing_values_are_formatted_alike():
    spec = metric("recovery_time_mean_s")
    assert spec.format(None) == spec.format(math.nan) == "–"
    assert spec.format(None, missing="n/a") == "n/a"
    assert metric("events_not_recovered").format(3) == "3"
    assert metric("voltage_mape_pct").format(1.23456) == "1.2346"
