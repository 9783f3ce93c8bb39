"""Controllers side by side on one scenario: ``shipgrid compare``.

Every controller runs the same scenario through :func:`shipgrid.studies.run.run_scenario`; each run
is written to ``DIR/<controller>/`` (the run folder of docs/outputs.md), and ``DIR/comparison.csv``
holds one row per controller with every scalar metric of docs/model.md §10 (nested metrics flattened
as in a sweep's ``results.csv``: ``solve_time_ms.median``, ``sharing_ratio.SGa/SGb``…;
per-event lists left to the run folders), plus two columns those metrics lack and a fair
comparison needs:

- ``rating_excess_max_A``: the largest excess of a unit current over its rating
  (max_k max_i (I_i − I_hi,i, I_lo,i − I_i)⁺ at the samples): the MPCs respect the ratings
  (soft), droop and PI control do not know them;
- ``time_over_rating_s``: samples with any unit over its current or power rating × t_s
  (:func:`~shipgrid.metrics.compute.over_rating`, as the status and the per-unit
  ``rating.<unit>.exceeded_s``);

and ``saving_vs_<reference>_pct`` = (1 − cost/cost_ref) × 100 against the first controller
of the list. ``DIR/comparison.md`` is the same table, abridged, in Markdown, and three
overlay figures show the bus voltage, the restoration signals and the unit powers.

With ``predictions=True``, ``DIR/prediction_errors.csv`` (and a second table in
``comparison.md``) gives the open-loop prediction error of the three prediction models —
linear at the current point, linear at the nominal point, and the NMPC's Radau collocation
— along one recorded closed loop (:func:`prediction_errors`): what the nonlinear model buys
over the linear ones, separated from the closed loop.

Controller names are those of :class:`~shipgrid.settings.ControllerKind`, plus the
variants of :data:`VARIANTS` (``linear-mpc-nominal``: linear MPC linearised once at the
initial operating point, whatever the scenario's ``nmpc.linearization``).
"""

from __future__ import annotations

import csv
import io
import math
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..arrays import FloatArray
from ..compliance import ToleranceEnvelope, excursion_record, judge
from ..errors import ConfigError
from ..markup import esc
from ..metrics import flatten_metrics, metric, saving_key, saving_pct
from ..metrics.compute import over_rating
from ..output import atomic_write
from ..record import Run
from ..report.html import markdown_table_html
from ..results import SimulationResult
from ..scenario import Scenario, event_times
from ..settings import ControllerKind
from .runner import STORE_DIR, run_many

VARIANTS: dict[str, tuple[ControllerKind, dict[str, Any]]] = {
    "linear-mpc-nominal": (ControllerKind.LINEAR_MPC, {"linearization": "nominal"}),
    "linear-mpc-current": (ControllerKind.LINEAR_MPC, {"linearization": "current"}),
}
"""Controller names beyond :class:`ControllerKind`: (kind, changes to ``nmpc``)."""


DEFAULT_CONTROLLERS = ("primary", "pi-central", "linear-mpc", "nmpc-central")
"""The default comparison: droop, secondary PI, linear MPC, NMPC."""


def accepted_controllers() -> list[str]:
    """Every controller name :func:`compare` accepts."""
    return [k.value for k in ControllerKind] + list(VARIANTS)


def parse_controllers(spec: str | Sequence[str]) -> list[str]:
    """Controller names from ``"a,b,c"`` or a sequence, checked.

    Raises
    ------
    ConfigError
        For an empty list, an unknown name (the message lists the accepted ones) or a name
        given twice.
    """
    names = [s.strip() for s in (spec.split(",") if isinstance(spec, str) else spec)]
    names = [s for s in names if s]
    if not names:
        raise ConfigError(f"--controllers: give at least one of {accepted_controllers()}")
    unknown = [n for n in names if n not in accepted_controllers()]
    if unknown:
        raise ConfigError(f"--controllers: unknown controller(s) {unknown}; accepted: "
                          f"{accepted_controllers()}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"--controllers: {dup} given more than once")
    return names


def scenario_for(base: Scenario, name: str) -> Scenario:
    """``base`` under the controller ``name`` (a kind or a variant)."""
    if name in VARIANTS:
        kind, changes = VARIANTS[name]
        return replace(base.with_controller(kind), nmpc=replace(base.nmpc, **changes))
    return base.with_controller(ControllerKind.parse(name, "--controllers"))


def rating_metrics(result: SimulationResult) -> dict[str, float]:
    """Largest current excess over the unit ratings (A) and time over them (s)."""
    lo, hi = result.model.current_limits
    cur = result.currents[1:] if result.n_steps else result.currents
    excess = np.maximum(cur - hi, lo - cur).max(axis=1).clip(min=0.0)
    return {"rating_excess_max_A": float(excess.max()) if excess.size else 0.0,
            "time_over_rating_s": float(np.count_nonzero(over_rating(result).any(axis=1))
                                        * result.t_s)}


@dataclass(frozen=True)
class Comparison:
    """The runs of one comparison and their table.

    Attributes
    ----------
    scenario
        The scenario compared (its own controller is ignored).
    runs
        Run per controller name, in the order given.
    rows
        One dict per controller: ``controller``, ``complete`` and the flattened metrics.
    predictions
        The rows of :func:`prediction_errors`, if computed.
    """

    scenario: Scenario
    runs: dict[str, Run]
    rows: list[dict[str, Any]]
    predictions: list[dict[str, Any]] | None = None

    @property
    def reference(self) -> str:
        """The controller the savings are measured against (the first)."""
        return next(iter(self.runs))

    def columns(self) -> list[str]:
        """The CSV columns: the union of the rows' keys, in first-seen order."""
        cols: dict[str, None] = {}
        for row in self.rows:
            cols.update(dict.fromkeys(row))
        return list(cols)

    def csv_text(self) -> str:
        """``comparison.csv``."""
        buf = io.StringIO()
        w = csv.writer(buf)
        cols = self.columns()
        w.writerow(cols)
        for row in self.rows:
            w.writerow([_csv_cell(row.get(c)) for c in cols])
        return buf.getvalue()

    def markdown(self) -> str:
        """An abridged table of the key numbers, in Markdown.

        Headers, units and formats from the registry (:func:`shipgrid.metrics.metric`).
        """
        solve = [f"solve_time_ms.{q}" for q in ("median", "p95", "max")]
        keys = ["voltage_mape_continuous_pct", "voltage_mape_pct", "Vo_min", "Vo_max",
                "time_outside_1pct_s",
                "recovery_time_mean_s", "operating_cost", saving_key(self.reference),
                "rating_excess_max_A"]
        verdicts = any("compliance" in r for r in self.rows)
        head = ["controller", "status", *(["compliance"] if verdicts else []),
                *(metric(k).brief_title for k in keys),
                f"solve {' / '.join(q.rsplit('.', 1)[1] for q in solve)} "
                f"({metric(solve[0]).unit})", metric("solver_failures").brief_title]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for row in self.rows:
            cells = [
                row.get("controller"), str(row.get("status", "")),
                *([str(row.get("compliance", ""))] if verdicts else []),
                *(metric(k).format(row.get(k), missing="n/a") for k in keys),
                " / ".join(metric(k).format(row.get(k), missing="n/a") for k in solve),
                metric("solver_failures").format(row.get("solver_failures"), missing="n/a"),
            ]
            lines.append("| " + " | ".join(str(c) for c in cells) + " |")
        return "\n".join(lines) + "\n"

    def _repr_html_(self) -> str:
        """The comparison in a notebook: its table and every run's status."""
        statuses = "".join(f"<li>{esc(name)}: {esc(run.status.value)}</li>"
                           for name, run in self.runs.items())
        return markdown_table_html(self.markdown()) + f"<ul>{statuses}</ul>"

    def predictions_markdown(self) -> str:
        """The prediction-error table in Markdown ('' if not computed)."""
        if not self.predictions:
            return ""
        p0 = self.predictions[0]
        lines = [f"Open-loop prediction error of Vo (V) along the `{p0['trajectory']}` closed "
                 f"loop ({p0['samples']} samples, horizon {p0['horizon']}):\n",
                 "| model | 1 step mean | 1 step max | N steps mean | N steps max |",
                 "|---|---|---|---|---|"]
        for r in self.predictions:
            lines.append(f"| {r['model']} | {r['err_1_mean_V']:.3f} | {r['err_1_max_V']:.3f} "
                         f"| {r['err_N_mean_V']:.3f} | {r['err_N_max_V']:.3f} |")
        return "\n".join(lines) + "\n"


def _csv_cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


def comparison_rows(runs: Mapping[str, Run], envelope: ToleranceEnvelope | None = None
                    ) -> list[dict[str, Any]]:
    """One row per run.

    Each row holds the controller, completion, every scalar metric, rating columns and the
    saving against the first run; with ``envelope``, its ``compliance`` verdict
    (:func:`~shipgrid.compliance.judge` on the bands every run records).
    """
    ref_name = next(iter(runs))
    ref = runs[ref_name]
    ref_cost = ref.metrics["operating_cost"] if ref.result.complete else math.nan
    rows = []
    for name, run in runs.items():
        row: dict[str, Any] = {"controller": name, "status": run.status.value,
                               "complete": run.result.complete}
        row.update(flatten_metrics(run.metrics))
        row.update(rating_metrics(run.result))
        # a run that stopped early has the cost of the part it ran: no saving
        row[saving_key(ref_name)] = (saving_pct(run.metrics["operating_cost"], ref_cost)
                                     if run.result.complete else math.nan)
        if envelope is not None:
            record = excursion_record(run.result, event_times(run.scenario))
            row["compliance"] = judge(record, envelope)["verdict"]
        rows.append(row)
    return rows


def compare(scenario: Scenario, controllers: str | Sequence[str] = DEFAULT_CONTROLLERS,
            out: str | Path | None = None, *, fmt: str = "png",
            progress: Callable[[str, int, int], None] | None = None,
            reuse: Mapping[str, Run] | None = None,
            solver_options: dict[str, Any] | None = None,
            predictions: bool = False, workers: int | None = None,
            scheduler: str | None = None,
            envelope: ToleranceEnvelope | None = None) -> Comparison:
    """Run ``scenario`` under each controller and, if ``out`` is given, write the results.

    Parameters
    ----------
    scenario
        The scenario (its ``controller`` field is ignored).
    controllers
        Names (``"a,b"`` or a sequence), see :func:`accepted_controllers`.
    out
        Output folder: ``out/<controller>/`` run folders, ``out/comparison.csv``,
        ``out/comparison.md`` and the overlay figures ``out/compare_*.{fmt}``.
    fmt
        Figure format (png, svg or pdf).
    progress
        Called as ``progress(controller, k, N)`` after each step (after each run on a
        pool).
    reuse
        Runs already made of this scenario, by controller name (not re-run).
    solver_options
        Extra options for the NMPCs' solver.
    predictions
        Also evaluate the prediction models along one of the runs
        (:func:`prediction_errors`, on the run of :func:`prediction_trajectory`).
    workers, scheduler
        Where the runs go (:func:`~shipgrid.studies.runner.make_backend`). With ``out``,
        every finished run is kept in ``out/.runs/`` until the comparison is written, so
        that an interrupted comparison, started again, resumes.
    envelope
        A tolerance envelope to judge every run by: its verdict in the ``compliance``
        column (docs/compliance.md; a band outside the recorded ones makes it
        ``not-evaluable``).

    Raises
    ------
    ConfigError
        For an unknown controller name.
    """
    names = parse_controllers(controllers)
    reuse = dict(reuse or {})
    store = None if out is None else Path(out) / STORE_DIR
    made = run_many({name: scenario_for(scenario, name) for name in names
                     if name not in reuse}, workers=workers, scheduler=scheduler,
                    progress=progress, store=store, solver_options=solver_options)
    runs = {name: reuse[name] if name in reuse else made[name] for name in names}
    preds = None
    if predictions:
        preds = prediction_errors(runs[prediction_trajectory(runs)])
    comp = Comparison(scenario, runs, comparison_rows(runs, envelope), preds)
    if out is not None:
        write_comparison(comp, out, fmt=fmt)
    if store is not None:
        shutil.rmtree(store, ignore_errors=True)
    return comp


def write_comparison(comp: Comparison, out: str | Path, *, fmt: str = "png") -> Path:
    """Write the run folders, the tables, the overlay figures and report.html into ``out``.

    The run folders leave out ``dense.csv``: a dense output a comparison holds is one made
    for figures (``reproduce``'s), not one asked of the comparison.
    """
    path = Path(out)
    for name, run in comp.runs.items():
        run.write(path / name, dense=False)
    atomic_write(path / "comparison.csv", lambda fh: fh.write(comp.csv_text()))
    text = (f"# Controller comparison: scenario `{comp.scenario.name}`\n\n"
            f"{comp.scenario.description}\n\n{comp.markdown()}")
    if comp.predictions:
        text += "\n" + comp.predictions_markdown()
        predictions = comp.predictions
        atomic_write(path / "prediction_errors.csv",
                     lambda fh: fh.write(_rows_csv(predictions)))
    atomic_write(path / "comparison.md", lambda fh: fh.write(text))
    from ..plots.compare import overlay_figures  # matplotlib, plotly: only to draw
    from ..report.pages import write_compare_report

    results = {name: run.result for name, run in comp.runs.items()}
    figures: dict[str, Any] = overlay_figures(results)
    for stem, fig in figures.items():
        fig.savefig(path / f"{stem}.{fmt}", dpi=130)
        if fmt != "pdf":  # the page embeds the files just written rather than drawing again
            figures[stem] = path / f"{stem}.{fmt}"
    write_compare_report(comp.scenario, comp.runs, text, path / "report.html", figures)
    return path


def _rows_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    cols = list(rows[0])
    w.writerow(cols)
    for row in rows:
        w.writerow([_csv_cell(row.get(c)) for c in cols])
    return buf.getvalue()


# ---- prediction models along a recorded closed loop -----------------------------------------
def prediction_trajectory(runs: Mapping[str, Run]) -> str:
    """The run the prediction models are evaluated along.

    ``nmpc-central`` if present, else the first MPC, else the first run.
    """
    if "nmpc-central" in runs:
        return "nmpc-central"
    return next((n for n in runs if "mpc" in n), next(iter(runs)))


def prediction_errors(run: Run, horizon: int | None = None) -> list[dict[str, Any]]:
    """Open-loop prediction error of Vo for three prediction models along a recorded run.

    (On a network: of its first bus's voltage, ``Vo_<first bus>``.)

    From every recorded sample x_k (k + N ≤ n), each model predicts x_{k+1..k+N} with the
    inputs the run applied and the mean loads over the intervals (the schedule forecast);
    the error is |Vo_pred − Vo_plant| against the recorded plant samples. The models:

    - ``linear, current point``: linearised at (x_k, u_{k−1}, d_k), exact ZOH (the
      ``linear-mpc`` prediction);
    - ``linear, nominal point``: linearised once at (x_0, δV = 0, the load at x_0)
      (``linear-mpc-nominal``);
    - ``nonlinear, Radau e×d``: the NMPC's interval map, Radau IIA collocation with the
      scenario's ``nmpc.elements`` × ``nmpc.degree``, solved by Newton's method.

    Meant for runs without events or uncertainty (the recorded plant is then the model).

    Returns
    -------
    list of dict
        Per model: ``model``, ``trajectory``, ``samples``, ``horizon`` and the mean and max
        error after 1 step and after N steps, and the max over all j (V).
    """
    from ..controllers.collocation import RadauCollocation
    from ..controllers.linear_mpc import discrete_linear_model

    sc, r = run.scenario, run.result
    n_p = int(horizon or sc.nmpc.horizon)
    model = r.model
    t_s = r.t_s
    n = r.n_steps
    means = sc.profile.means(np.arange(n + 1) * t_s, sc.grid)
    radau = RadauCollocation(model, t_s, sc.nmpc.elements, sc.nmpc.degree).step_function()
    x0 = r.x[0]
    nominal = discrete_linear_model(model, x0, np.zeros(model.nu), model.served_loads(x0), t_s)
    names = ("linear, current point", "linear, nominal point",
             f"nonlinear, Radau {sc.nmpc.elements}x{sc.nmpc.degree}")
    errs: dict[str, list[FloatArray]] = {k: [] for k in names}
    for k in range(max(n - n_p + 1, 0)):
        u_prev = r.u[k - 1] if k > 0 else np.zeros(model.nu)
        current = discrete_linear_model(model, r.x[k], u_prev, means[k], t_s)
        steps: dict[str, Callable[[FloatArray, FloatArray, FloatArray], FloatArray]] = {
            names[0]: current, names[1]: nominal,
            names[2]: lambda x, u, d: np.asarray(radau(x, u, d)).ravel()}
        for name, f in steps.items():
            x = r.x[k]
            e = np.empty(n_p)
            for j in range(n_p):
                x = f(x, r.u[k + j], means[k + j])
                e[j] = abs(x[0] - r.x[k + j + 1, 0])
            errs[name].append(e)
    out = []
    for name in names:
        e = np.array(errs[name]) if errs[name] else np.full((1, n_p), np.nan)
        out.append({"model": name, "trajectory": r.controller, "samples": len(errs[name]),
                    "horizon": n_p, "err_1_mean_V": float(e[:, 0].mean()),
                    "err_1_max_V": float(e[:, 0].max()), "err_N_mean_V": float(e[:, -1].mean()),
                    "err_N_max_V": float(e[:, -1].max()), "err_max_V": float(e.max())})
    return out
