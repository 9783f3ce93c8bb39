"""The HTML reports: self-contained pages of a run, of the reproduction and of a
sweep, checked as text and in a real headless browser (Debian's chromium driven by
Playwright).

The browser tests load each page from a file:// URL with every request that is not file://
or data: aborted and recorded, and assert: no console error and no page error, no network
request, the metrics table visible, every embedded image decoded (naturalWidth > 0) and
visible, every plotly figure drawn (an svg with its traces) and zoomable. A full-page
screenshot of each page is kept in tests/artifacts/.

They need /usr/bin/chromium (``apt-get install chromium``; .ci/run installs it) and the
``playwright`` package (the ``test`` extra). Without them they fail, naming what is
missing, unless SHIPGRID_SKIP_BROWSER=1 is set.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from matplotlib.figure import Figure

import shipgrid as sg
import shipgrid.studies.reproduce as reproduce_mod
from shipgrid.cli import main
from shipgrid.metrics import metric
from shipgrid.plots.interactive import decimate, event_mask
from shipgrid.report.html import markdown_table_html, metrics_rows
from shipgrid.report.pages import write_run_report, write_sweep_report
from shipgrid.studies.compare import compare

ARTIFACTS = Path(__file__).parent / "artifacts"
T_FINAL = 5.0  # long enough for the 4 s pulse, short enough for a fast test
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
NETWORK = re.compile(r"(?i)\b(?:https?|ftp|wss?)://|\bwww\.|//cdn|@import")
ATTR = re.compile(r"""(?i)\b(?:src|href|action|poster|srcset)\s*=\s*["']?([^"'\s>]*)""")


def short(scenario: sg.Scenario, dense: bool = True) -> sg.Scenario:
    """``scenario`` cut to T_FINAL, with a 1 ms dense output."""
    return replace(scenario, simulation=replace(scenario.simulation, t_final=T_FINAL,
                                                dense_dt=1e-3 if dense else 0.0))


@pytest.fixture(scope="module")
def runs() -> dict[str, sg.Run]:
    base = short(sg.paper_scenario())
    return {k: sg.run_scenario(base.with_controller(k))
            for k in ("primary", "nmpc-central", "nmpc-local")}


@pytest.fixture(scope="module")
def pages(runs, tmp_path_factory) -> dict[str, Path]:
    """The three kinds of page: a run, a (shortened) reproduction, a sweep."""
    root = tmp_path_factory.mktemp("reports")
    out = {"run": write_run_report(runs["nmpc-local"], root / "run" / "report.html")}

    # the real reproduce(), on the shortened scenario, one extra trade-off point and only the
    # paper's three controllers in the comparison (all reused, none run again)
    mp = pytest.MonkeyPatch()
    mp.setattr(reproduce_mod, "paper_scenario", lambda: short(sg.paper_scenario(), False))
    mp.setattr(reproduce_mod, "TRADEOFF_Q", (1.0, 100.0))
    mp.setattr(reproduce_mod, "BASELINES", ("primary", "nmpc-central", "nmpc-local"))
    try:
        res = reproduce_mod.reproduce(root / "reproduce", fmt="svg")
    finally:
        mp.undo()
    out["reproduce"] = root / "reproduce" / "report.html"
    # the real compare(), on the runs above (reused, none run again), PNG files embedded
    compare(short(sg.paper_scenario()), list(runs), root / "compare", reuse=runs)
    out["compare"] = root / "compare" / "report.html"
    out["reproduce_res"] = res  # type: ignore[assignment]

    sweep = root / "sweep"
    (sweep / "figures").mkdir(parents=True)
    with (sweep / "results.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["profile.ppl.0.value", "controller", "voltage_mape_pct", "Vo_min",
                    "status", "error", "key"])
        for i, p in enumerate((4e6, 8e6, 12e6)):
            for c in ("primary", "nmpc-central"):
                w.writerow([p, c, 1.5 + i / 10 if c == "primary" else 0.01, 5880 - 10 * i,
                            "ok", "", f"cell-{i}-{c}"])
        w.writerow([16e6, "<script>alert('x')</script>", "", "", "error",
                    "VoltageCollapseError: <b>collapse</b>", "cell-bad"])
    (sweep / "sweep.json").write_text(json.dumps({"name": "ppl & <duty>",
                                                  "description": "PPL magnitude"}))
    for stem, fmt in (("heatmap_voltage_mape_pct", "png"), ("pareto", "svg"),
                      ("heatmap_Vo_min", "pdf")):
        fig = Figure(figsize=(4, 3))
        fig.add_subplot().plot([0, 1, 2], [1, 0, 2])
        fig.savefig(sweep / "figures" / f"{stem}.{fmt}")
    out["sweep"] = write_sweep_report(sweep / "results.csv",
                                      sorted((sweep / "figures").iterdir()),
                                      sweep / "report.html")

    # a real (tiny) sweep through the command line, PDF figures: redrawn into the page
    toml = root / "tiny.toml"
    toml.write_text(tomli_w.dumps(tiny_sweep()))
    assert main(["sweep", str(toml), "--out", str(root / "cli-sweep"), "--workers", "1",
                 "--format", "pdf", "--quiet"]) == 0
    out["sweep_cli"] = root / "cli-sweep" / "report.html"
    return out


def tiny_sweep() -> dict:
    """Droop, two pulse magnitudes × two durations on a 2 s run: four cells, a heatmap."""
    base = sg.paper_scenario().to_dict()
    base.update(name="tiny", controller="primary",
                profile={"cpl": [{"kind": "constant", "value": 20e6}],
                         "ppl": [{"kind": "pulse", "start": 1.0, "duration": 0.25,
                                  "value": 8e6}]})
    base["simulation"]["t_final"] = 2.0
    return {"name": "tiny", "description": "a test sweep", "base": base, "mode": "grid",
            "vary": [{"field": "profile.ppl[0].value", "values": [2e6, 8e6]},
                     {"field": "profile.ppl[0].duration", "values": [0.1, 0.25]}],
            "plots": {"heatmap": {"x": "profile.ppl[0].duration", "y": "profile.ppl[0].value",
                                  "metrics": ["voltage_mape_pct", "Vo_min"]}}}


# ---- the page as text -----------------------------------------------------------------------
def _outside_plotlyjs(text: str) -> str:
    """The page without the embedded plotly.js library (which names URLs in code that only
    geographic plots use; the browser test shows it fetches nothing)."""
    return re.sub(r'<script id="plotlyjs">.*?</script>', "", text, flags=re.S)


KINDS = ["run", "reproduce", "compare", "sweep", "sweep_cli"]


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_page_names_nothing_outside_itself(pages, kind):
    text = pages[kind].read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert text.count('<script id="plotlyjs">') == (0 if kind.startswith("sweep") else 1)
    rest = _outside_plotlyjs(text)
    assert not NETWORK.search(rest), NETWORK.search(rest)
    for value in ATTR.findall(rest):
        assert value.startswith(("data:", "#")), value
    assert "<link rel=\"stylesheet\"" not in rest
    assert "<script src" not in rest
    assert "<iframe" not in rest


@pytest.mark.slow
def test_page_sizes(pages):
    plotly_js = 5.5e6  # plotly.js, once per page
    assert pages["run"].stat().st_size < plotly_js + 1.5e6
    assert pages["reproduce"].stat().st_size < plotly_js + 3.5e6
    assert pages["sweep"].stat().st_size < 0.5e6


@pytest.mark.slow
def test_run_page_content(pages, runs):
    text = pages["run"].read_text(encoding="utf-8")
    m = runs["nmpc-local"].metrics
    spec = metric("voltage_mape_pct")  # label, unit and format from the registry
    assert (f'<td>{spec.label}</td><td>{spec.unit}</td>'
            f'<td class="num">{spec.format(m["voltage_mape_pct"])}</td>') in text
    for section in ("summary", "scenario", "metrics", "timeseries", "solver"):
        assert f'<section id="{section}">' in text
    for div in ("plot-voltage", "plot-powers", "plot-loads", "plot-ratings", "plot-excursions",
                "plot-solver"):
        assert f'id="{div}"' in text
    # what a reader looks for leads: the headline figures and the bus voltage, then the
    # grouped metrics, the scenario last
    order = [text.index(f'id="{k}"') for k in ("headline", "plot-voltage", "metrics-voltage",
                                                 "metrics-solver", "plot-powers", "scenario")]
    assert order == sorted(order)
    # the page draws nothing with matplotlib unless it is handed figures
    assert '<section id="figures">' not in text
    assert '<figure class="static"' not in text
    assert "Full scenario (TOML)" in text


@pytest.mark.slow
def test_compare_page_content(pages, runs):
    text = pages["compare"].read_text(encoding="utf-8")
    for section in ("metrics", "figures", "timeseries", "runs", "solver", "scenario"):
        assert f'<section id="{section}">' in text
    assert text.count('<figure class="static"') == 3  # the overlays, embedded from the PNGs
    table = text.split('<table id="metrics"', 1)[1].split("</table>", 1)[0]
    assert table.count("<tr>") == 1 + len(runs)
    for name in runs:
        assert f"<td>{name}</td>" in table


@pytest.mark.slow
def test_reproduce_writes_report_and_format(pages):
    root = pages["reproduce"].parent
    figs = sorted(p.name for p in (root / "figures").iterdir())
    assert figs
    assert all(f.endswith(".svg") for f in figs)
    text = pages["reproduce"].read_text(encoding="utf-8")
    assert text.count('<figure class="static"') == len(figs) + 3  # + comparison overlays
    assert 'class="agrees"' in text
    assert "Baseline controllers" in text
    res = pages["reproduce_res"]
    for row in res["rows"]:
        assert f"<td>{row.quantity.replace('&', '&amp;')}</td>" in text


@pytest.mark.slow
def test_user_strings_are_escaped(runs, tmp_path, pages):
    run = runs["primary"]
    evil = "<script>alert('x')</script> & <b>bold</b>"
    bad = sg.Run(replace(run.scenario, description=evil), run.result, run.metrics)
    text = write_run_report(bad, tmp_path / "r.html").read_text(encoding="utf-8")
    assert evil not in text
    assert "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt; &amp; &lt;b&gt;bold" in text
    sweep = pages["sweep"].read_text(encoding="utf-8")
    assert "<script>alert" not in sweep
    assert "<b>collapse</b>" not in sweep
    assert "ppl &amp; &lt;duty&gt;" in sweep


@pytest.mark.slow
def test_primary_run_has_no_solver_plot(runs, tmp_path):
    text = write_run_report(runs["primary"], tmp_path / "p.html").read_text(encoding="utf-8")
    assert 'id="plot-solver"' not in text
    assert 'id="solver"' in text


@pytest.mark.slow
@pytest.mark.parametrize("steps", [0, 1])
def test_report_of_a_run_cut_short(runs, tmp_path, steps):
    """An interrupted run (no step, or one) still gets its page, marked incomplete."""
    run = runs["nmpc-central"]
    r = run.result
    cut = replace(r, t=r.t[:steps + 1], x=r.x[:steps + 1], u=r.u[:steps],
                  loads=r.loads[:steps + 1], cost=r.cost[:steps], balance=r.balance[:steps],
                  stats=r.stats[:steps], dense=None, complete=False, message="interrupted")
    page = write_run_report(sg.Run(run.scenario, cut, sg.compute_metrics(cut, ())),
                            tmp_path / "cut.html")
    text = page.read_text(encoding="utf-8")
    assert '<span class="status bad">incomplete</span> interrupted' in text


@pytest.mark.slow
def test_sweep_page(pages):
    text = pages["sweep"].read_text(encoding="utf-8")
    assert text.count("<tr>") == 1 + 7  # header + every row of results.csv
    assert text.count('<figure class="static"') == 2  # the PNG and the SVG
    assert "heatmap_Vo_min.pdf: a .pdf file, not embedded" in text
    assert "7 cells (6 ok, 1 error)" in text
    cli = pages["sweep_cli"].read_text(encoding="utf-8")
    assert (pages["sweep_cli"].parent / "figures" / "heatmap_Vo_min.pdf").exists()
    assert cli.count('<figure class="static"') == 2
    assert "a test sweep" in cli
    assert "4 cells (4 ok)" in cli
    assert text.count('<td class="agrees">ok</td>') == 6
    assert text.count('<td class="differs">error</td>') == 1


@pytest.mark.slow
def test_every_metric_has_a_row(runs):
    m = dict(runs["nmpc-central"].metrics, degradation={"voltage_mape_pct": {"change": 0.1}},
             new_metric=3.5)
    names = [q for q, _, _ in metrics_rows({"x": m})]
    # a metric the registry does not know is shown under its key; the others by their label
    assert "new_metric" in names
    assert metric("degradation.voltage_mape_pct.change").label in names
    assert metric("sharing_ratio.SGa/SGb").label in names
    assert metric("rating.SGa.max_current_pct").label in names


def test_markdown_tables_become_html():
    md = "# title\n\nSome `text`.\n\n| a | b |\n|---|---|\n| 1 | <x> |\n"
    out = markdown_table_html(md)
    assert "<th>a</th>" in out
    assert "<td>&lt;x&gt;</td>" in out
    assert "<p>Some text.</p>" in out


def test_decimate_keeps_extremes_and_events():
    rng = np.random.default_rng(1)
    t = np.linspace(0, 20, 20001)
    y = np.sin(t) + 0.01 * rng.standard_normal(t.size)
    y[12345] = 9.0
    y[777] = -9.0
    keep = event_mask(t, [4.0], (0.02, 0.25))
    idx = decimate(y, buckets=500, keep=keep)
    assert idx.size <= 2 * 500 + 2 + keep.sum()
    assert {0, 777, 12345, t.size - 1} <= set(idx.tolist())
    assert set(np.flatnonzero(keep)) <= set(idx.tolist())
    assert np.all(np.diff(idx) > 0)
    for a, b in ((0, 40), (4000, 4040)):  # every bucket's max survives
        assert y[idx].max() >= y[a:b].max()
    np.testing.assert_array_equal(decimate(y[:50], buckets=500), np.arange(50))


@pytest.mark.slow
def test_cli_run_writes_report_figures_and_summary(tmp_path, capsys):
    toml = tmp_path / "short.toml"
    toml.write_text(replace(sg.paper_scenario(), simulation=replace(
        sg.paper_scenario().simulation, t_final=1.0)).to_toml())
    out = tmp_path / "out"
    assert main(["run", str(toml), "--controller", "nmpc-central", "--out", str(out),
                 "--format", "svg", "--quiet"]) == 0
    assert (out / "report.html").stat().st_size > 1e6
    assert (out / "overview.svg").read_text().lstrip().startswith("<?xml")
    page = (out / "report.html").read_text(encoding="utf-8")
    assert page.count('<figure class="static"') == 1  # the overview drawn, embedded
    assert 'src="data:image/svg+xml;base64,' in page
    printed = capsys.readouterr().out
    assert "report.html" in printed
    for line in ("voltage MAPE", "Vo min / max", "operating cost", "solve time (ms)"):
        assert line in printed


def test_cli_version(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"shipgrid {sg.__version__}"


# ---- the page in a browser ------------------------------------------------------------------
@pytest.fixture(scope="module")
def browser():
    if os.environ.get("SHIPGRID_SKIP_BROWSER") == "1":
        pytest.skip("SHIPGRID_SKIP_BROWSER=1")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("the browser tests need the playwright package: "
                    "python -m pip install '.[test]' (or set SHIPGRID_SKIP_BROWSER=1)")
    exe = os.environ.get("SHIPGRID_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(exe).exists():
        pytest.fail("the browser tests need Debian's chromium at /usr/bin/chromium: "
                    "apt-get install chromium (.ci/run does), or set SHIPGRID_SKIP_BROWSER=1")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


def open_page(browser, path: Path):
    """Load ``path`` with every request that is not file:// or data: aborted; return the
    page, the console and page errors, and the aborted URLs."""
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    errors: list[str] = []
    requests: list[str] = []
    page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
    page.on("pageerror", lambda err: errors.append(str(err)))

    def route(r):
        url = r.request.url
        if url.startswith(("file:", "data:")):
            r.continue_()
        else:
            requests.append(url)
            r.abort()

    page.route("**/*", route)
    page.goto(path.as_uri(), wait_until="load")
    return page, errors, requests


@pytest.mark.slow
def test_browser_check_sees_requests_and_errors(browser, tmp_path):
    """The harness itself: a page that fetches and fails is caught (nothing leaves the
    machine: the request is aborted)."""
    bad = tmp_path / "bad.html"
    bad.write_text('<!DOCTYPE html><html><head><meta charset="utf-8"><link rel="icon" '
                   'href="data:,"></head><body><img src="https://example.invalid/x.png">'
                   "<script>console.error('boom'); undefinedFunction();</script></body></html>")
    page, errors, requests = open_page(browser, bad)
    page.wait_for_timeout(200)
    page.close()
    assert requests == ["https://example.invalid/x.png"]
    assert any("boom" in e for e in errors)
    assert any("undefinedFunction" in e for e in errors)


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_page_in_browser(browser, pages, kind):
    page, errors, requests = open_page(browser, pages[kind])

    table = page.locator("table#metrics-voltage" if kind == "run" else "table#metrics")
    assert table.is_visible()
    assert table.locator("tbody tr").count() >= 3

    imgs = page.locator("figure.static img")
    n_img = imgs.count()
    assert n_img == {"run": 0, "reproduce": 16, "compare": 3, "sweep": 2, "sweep_cli": 2}[kind]
    for i in range(n_img):
        img = imgs.nth(i)
        img.scroll_into_view_if_needed()
        assert img.is_visible()
        assert img.evaluate("e => e.complete && e.naturalWidth > 0 && e.naturalHeight > 0")

    plots = page.locator(".plotly-graph-div")
    n_plot = plots.count()
    assert n_plot == {"run": 6, "reproduce": 3, "compare": 3}.get(kind, 0)
    for i in range(n_plot):
        div = plots.nth(i)
        assert div.is_visible()
        assert div.locator("svg.main-svg").count() >= 1
        # the excursions of the one bus of paper: one trace; every other figure two or more
        lines = 1 if div.get_attribute("id") == "plot-excursions" else 2
        assert div.locator(".scatterlayer .trace").count() >= lines
    if n_plot:  # zoom: drag across the first plot, its x range narrows
        div = plots.first
        div.scroll_into_view_if_needed()
        before = div.evaluate("d => d._fullLayout.xaxis.range.slice()")
        box = div.locator(".nsewdrag").first.bounding_box()
        y = box["y"] + box["height"] / 2
        page.mouse.move(box["x"] + 0.4 * box["width"], y)
        page.mouse.down()
        page.mouse.move(box["x"] + 0.6 * box["width"], y, steps=5)
        page.mouse.up()
        page.wait_for_timeout(200)
        after = div.evaluate("d => d._fullLayout.xaxis.range.slice()")
        assert after[1] - after[0] < 0.5 * (before[1] - before[0])

    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / f"report_{kind}.png"
    page.screenshot(path=str(shot), full_page=True)
    page.close()
    assert shot.stat().st_size > 10_000
    assert not errors, errors
    assert not requests, requests

