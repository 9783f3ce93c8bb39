"""The immutable result of a closed-loop simulation, with named signals and units."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np

from .arrays import FloatArray
from .controllers.base import StepStats, StepStatus
from .envelope import IntervalEnvelope
from .errors import ConfigError
from .excursions import Excursions
from .markup import HtmlView
from .plant.grid import Grid
from .plant.model import GridModel

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

UNIT_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
               "#7f7f7f", "#bcbd22", "#17becf")
"""The colours of the units, in the grid's order (matplotlib's tab10), cycled."""



@dataclass
class WallClock:
    """Where a run's wall-clock time went (s).

    Attributes
    ----------
    build
        The start before t = 0: the controller's (building its problems, warming its
        solver), and the plant's where it is not its integrators' (an FMU's loading and
        initialisation).
    plant
        The plant's integration, and its integrators' build.
    controller
        The controller's steps, its rebuilds after a fault included.
    loop
        The closed loop after the build, ``plant``, ``controller`` and ``envelope``
        included, the checkpoints not.
    output
        Checkpoints, metrics and writing the run's files.
    envelope
        Reducing the trajectory to its continuous figures, every bus's envelope and
        excursions (:mod:`shipgrid.envelope`): part of ``loop``.
    compile
        Writing and compiling generated C (the plant's or a controller's), never booked under
        the part it was compiled for.
    """

    build: float = 0.0
    plant: float = 0.0
    controller: float = 0.0
    loop: float = 0.0
    output: float = 0.0
    compile: float = 0.0
    envelope: float = 0.0

    def book(self, part: str, seconds: float) -> None:
        """Add ``seconds`` to ``part``."""
        setattr(self, part, getattr(self, part) + seconds)

    def as_dict(self) -> dict[str, float]:
        """The parts by name (s), as ``summary.json``'s ``wall_time_s`` holds them."""
        return asdict(self)


def sc_voltage(soc: FloatArray, v_rated: float) -> FloatArray:
    """Physical voltage of a supercapacitor bank at state of charge ``soc``.

    With usable energy E between V_rated/2 and V_rated, ½C(V² − V_rated²/4) = SOC·E and
    E = ½C·¾V_rated², so V = V_rated·√(1/4 + 3/4·SOC).
    """
    return v_rated * np.sqrt(0.25 + 0.75 * np.asarray(soc, float))


@dataclass(frozen=True, kw_only=True)
class DenseOutput:
    """Plant trajectory at a finer step than t_s, for plots of fast transients.

    Attributes
    ----------
    t
        Times (s).
    x
        States, shape ``(len(t), nx)``.
    u
        Input held at each time, shape ``(len(t), nu)`` (the one applied on the interval that
        contains it).
    loads
        [P_CPL, P_PPL] (W) at each time (right-hand limit).
    """

    t: FloatArray
    x: FloatArray
    u: FloatArray
    loads: FloatArray


def require_result(result: object, where: str) -> None:
    """A :class:`ConfigError` unless ``result`` is a :class:`SimulationResult`."""
    if not isinstance(result, SimulationResult):
        hint = " (a Run: pass its .result)" if hasattr(result, "result") else ""
        raise ConfigError(f"{where} takes a SimulationResult, got "
                          f"{type(result).__name__}{hint}")


@dataclass(frozen=True, kw_only=True)
class SimulationResult(HtmlView):
    """One closed-loop run, sampled at t_k = k·t_s, k = 0..N.

    Attributes
    ----------
    grid
        The plant's grid.
    controller
        Name of the controller.
    t_s
        Sampling interval (s).
    t
        Sample instants, shape ``(N+1,)``.
    x
        Plant state at each sample, shape ``(N+1, nx)``.
    u
        Input δV (V) applied on [t_k, t_k+1), shape ``(N, nu)``.
    loads
        [P_CPL, P_PPL] (W) holding just after t_k, shape ``(N+1, 2)``; on a network those of
        every bus, [P_CPL,b, P_PPL,b, ...], shape ``(N+1, 2 n_b)`` (a dead bus's are 0).
    cost
        ∫ Σ_k ψ_k I_k² dt over each interval (exact quadrature of the plant), shape ``(N,)``.
    balance
        Energy-balance residual of each interval,
        [Δ(½ C_eq Vo²) − ∫ (Σ_k P_k − P_load) dt] / t_s (W), shape ``(N,)``.
    energy
        Energy ∫ P_k dt (J) each unit delivered to the bus over each interval (exact
        quadrature of the plant), shape ``(N, n_units)`` in ``grid.ordered_units`` order;
        empty when not recorded.
    envelope
        Continuous-time figures of Vo(t) on every interval (extremes, band times, mean
        deviation; :mod:`shipgrid.envelope`); empty when not recorded. On a network, those of
        its live buses together (:func:`~shipgrid.envelope.worst_bus`).
    bus_envelopes
        On a network, the figures of every bus (``grid.bus_names`` order); empty otherwise.
    bus_live
        On every interval, 1 for each bus that is live (in an island with a source), 0 for a
        dead one, shape ``(N, n_b)``; empty when not recorded.
    excursions
        Per bus (``grid.bus_names`` order; one for a grid without buses), its excursions
        beyond each recorded band on the continuous trajectory, above then below
        (:mod:`shipgrid.excursions`); empty when not recorded.
    stats
        Solver statistics per step (empty for controllers without a solver).
    dense
        Finer-step trajectory, if requested.
    complete
        False if the run ended early (collapse, interruption); the arrays then hold what was
        computed.
    message
        Why the run ended.
    info
        The events applied (``events``), the faults and when the controller was told of
        each (``faults``), and which integrator answered how many segments
        (``plant_integrator``).
    wall_time
        Where the run's wall-clock time went.
    """

    grid: Grid
    controller: str
    t_s: float
    t: FloatArray
    x: FloatArray
    u: FloatArray
    loads: FloatArray
    cost: FloatArray
    balance: FloatArray
    energy: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    envelope: IntervalEnvelope = field(default_factory=IntervalEnvelope.empty)
    bus_envelopes: tuple[IntervalEnvelope, ...] = ()
    bus_live: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    excursions: tuple[tuple[Excursions, ...], ...] = ()
    stats: tuple[StepStats, ...] = ()
    dense: DenseOutput | None = None
    complete: bool = True
    message: str = "completed"
    info: dict[str, Any] = field(default_factory=dict, compare=False)
    wall_time: WallClock = field(default_factory=WallClock, compare=False)

    @cached_property
    def model(self) -> GridModel:
        """The model of the plant's grid."""
        return GridModel(self.grid)

    @property
    def n_steps(self) -> int:
        """Number of control intervals simulated."""
        return len(self.t) - 1

    @cached_property
    def Vo(self) -> FloatArray:  # noqa: N802 - the paper's symbol
        """Bus voltage Vo (V) at each sample.

        On a network, that of the live bus farthest from V_ref at each sample (so that
        |Vo − V_ref| is the largest deviation of any bus).
        """
        if not self.grid.is_network:
            return self.x[:, 0]
        v = self.bus_voltages
        dev = np.where(np.isnan(v), -1.0, np.abs(v - self.grid.V_ref))
        return v[np.arange(len(v)), np.argmax(dev, axis=1)]

    @cached_property
    def sample_live(self) -> FloatArray:
        """1 where a bus is live at a sample, shape ``(N+1, n_b)``.

        A sample takes its interval's state, t_N the last interval's.
        """
        n_b = self.model.n_buses
        live = self.bus_live if self.bus_live.shape[1:] == (n_b,) else np.ones((0, n_b))
        if len(live) == 0:
            return np.ones((len(self.t), n_b))
        return np.vstack([live, live[-1:]])[: len(self.t)]

    @cached_property
    def bus_voltages(self) -> FloatArray:
        """Bus voltages V_b (V), shape ``(N+1, n_b)``; NaN where a bus is dead."""
        v = self.x[:, self.model.bus_slice]
        return np.where(self.sample_live > 0, v, np.nan)

    @cached_property
    def bus_loads(self) -> FloatArray:
        """The load of every bus, P_CPL,b + P_PPL,b (W), holding just after each t_k.

        Shape ``(N+1, n_b)`` (``grid.bus_names`` order; one column for a grid without buses);
        0 where a bus is dead.
        """
        return self.loads[:, 0::2] + self.loads[:, 1::2]

    @cached_property
    def currents(self) -> FloatArray:
        """Unit currents (A), shape ``(N+1, n_units)``, in ``grid.ordered_units`` order."""
        return self.x[:, self.model.current_slice]

    @cached_property
    def powers(self) -> FloatArray:
        """Unit powers P_k = V_b(k)·I_k (W), shape ``(N+1, n_units)``."""
        v = self.x[:, self.model.bus_slice][:, list(self.model.unit_bus)]
        return self.currents * v

    @property
    def unit_names(self) -> list[str]:
        """Unit names in the column order of :attr:`currents` and :attr:`powers`."""
        return [u.name for u in self.grid.ordered_units]

    @cached_property
    def signal_units(self) -> dict[str, str]:
        """Column name → physical unit, for every column of :meth:`to_pandas`."""
        return {name: unit for name, unit, _ in self._columns_meta()}

    def _columns_meta(self) -> list[tuple[str, str, str]]:
        g = self.grid
        cols = [("t", "s", "time")]
        if g.is_network:
            cols += [(f"Vo_{b}", "V", f"voltage of bus {b}") for b in g.bus_names]
            cols += [(f"I_{ln.name}", "A", f"current of line {ln.name} ({ln.src} to {ln.dst})")
                     for ln in g.lines]
        else:
            cols += [("Vo", "V", "bus voltage")]
        cols += [(f"I_{u.name}", "A", f"current of {u.name}") for u in g.ordered_units]
        cols += [(f"P_{u.name}", "W", f"power of {u.name}") for u in g.ordered_units]
        cols += [(f"Vc_{u.name}", "V", f"droop-capacitor voltage of {u.name}")
                 for u in g.supercaps]
        cols += [(f"SOC_{u.name}", "1", f"state of charge of {u.name}")
                 for u in self.model.soc_units]
        cols += [(f"Vsc_{u.name}", "V", f"physical bank voltage of {u.name}")
                 for u in self.model.soc_units if u.V_rated is not None]
        cols += [(f"dV_{u.name}", "V", f"restoration signal δV of {u.name}")
                 for u in g.resistive]
        cols += [("P_CPL", "W", "constant-power load"), ("P_PPL", "W", "pulsed-power load")]
        if g.is_network:
            cols += [(f"P_load_{b}", "W", f"load served at bus {b}") for b in g.bus_names]
        return cols

    def signal(self, name: str) -> FloatArray:
        """One named signal (a column of :meth:`to_pandas`) as an array of length N+1."""
        if not isinstance(name, str):
            raise ConfigError(f"a signal is named by a string (one of {list(self.signal_units)}"
                              f"), got {name!r}")
        m = self.model
        if name == "t":
            return self.t
        if name in m.state_names:
            return self.x[:, m.state_names.index(name)]
        if name.startswith("P_") and name[2:] in self.unit_names:
            return self.powers[:, self.unit_names.index(name[2:])]
        if name.startswith("Vsc_") and f"SOC_{name[4:]}" in m.state_names:
            unit = self.grid.unit(name[4:])
            if unit.V_rated is not None:
                return sc_voltage(self.signal(f"SOC_{unit.name}"), unit.V_rated)
        if name in m.input_names:
            col = np.full(len(self.t), np.nan)
            col[:-1] = self.u[:, m.input_names.index(name)]
            return col
        if name in ("P_CPL", "P_PPL"):
            return self.loads[:, (0 if name == "P_CPL" else 1)::2].sum(axis=1)
        if name.startswith("P_load_") and name[7:] in self.grid.bus_names:
            return self.bus_loads[:, self.grid.bus_names.index(name[7:])]
        raise ConfigError(f"unknown signal {name!r}; known: {list(self.signal_units)}")

    def columns(self) -> dict[str, FloatArray]:
        """The sampled trajectory by column, the columns of docs/outputs.md §3 in their order.

        ``dV_<unit>`` is the input applied on [t_k, t_k+1) and is NaN on the last row.
        """
        return {name: self.signal(name) for name, _, _ in self._columns_meta()}

    def dense_columns(self) -> dict[str, FloatArray]:
        """The dense output by column, the columns of :meth:`columns`.

        δV in a row is the input that holds from that time on; every column is empty
        without dense output.
        """
        d = self.dense
        if d is None or len(d.t) == 0:
            return {name: np.zeros(0) for name, _, _ in self._columns_meta()}
        cols = replace(self, t=d.t, x=d.x, u=d.u[:-1], loads=d.loads).columns()
        for i, name in enumerate(self.model.input_names):
            cols[name] = np.append(cols[name][:-1], d.u[-1, i])
        return cols

    def to_pandas(self) -> pd.DataFrame:
        """The sampled trajectory as a DataFrame with the columns of docs/outputs.md §3.

        ``dV_<unit>`` is the input applied on [t_k, t_k+1) and is NaN on the last row.
        """
        import pandas as pd

        return pd.DataFrame(self.columns())

    def dense_frame(self) -> pd.DataFrame:
        """The dense output as a DataFrame with the columns of :meth:`to_pandas`.

        δV in a row is the input that holds from that time on; empty without dense output.
        """
        import pandas as pd

        d = self.dense
        if d is None or len(d.t) == 0:
            return pd.DataFrame(columns=[name for name, _, _ in self._columns_meta()])
        return pd.DataFrame(self.dense_columns())

    @cached_property
    def unit_colors(self) -> dict[str, str]:
        """One colour per unit, in the grid's order: the same in every figure of the run."""
        return {u.name: UNIT_COLORS[i % len(UNIT_COLORS)]
                for i, u in enumerate(self.grid.units)}

    def color(self, signal: str) -> str | None:
        """The colour of a signal of one unit (``P_SGa``, ``dV_Ba``), None for the others."""
        return self.unit_colors.get(signal.partition("_")[2])

    def plot(self, signals: Sequence[str] | None = None, *,
             figsize: tuple[float, float] | None = None) -> Figure:
        """The named signals (columns of :meth:`to_pandas`) against time.

        One panel per physical unit, its axis in engineering units (kV, MW, kA); each unit's
        signals in its colour (:attr:`unit_colors`). Default: the bus voltage (every bus's,
        ``Vo_<bus>``, on a network) and the unit powers.

        Raises
        ------
        ConfigError
            For a name that is not a signal of the run.
        """
        from matplotlib.figure import Figure

        from .units import display

        if isinstance(signals, str):
            raise ConfigError(f"plot takes a list of signal names, got the string {signals!r} "
                              f"(write [{signals!r}])")
        names = list(signals) if signals is not None else [
            *self.model.bus_state_names, *(f"P_{n}" for n in self.unit_names)]
        data = {name: self.signal(name) for name in names}
        groups: dict[str, list[str]] = {}
        for name in names:
            groups.setdefault(self.signal_units[name], []).append(name)
        fig = Figure(figsize=figsize or (7, 1.2 + 1.8 * len(groups)), layout="constrained")
        axes = np.atleast_1d(fig.subplots(len(groups), 1, sharex=True, squeeze=False)[:, 0])
        for ax, (unit, members) in zip(axes, groups.items(), strict=True):
            top = max((float(np.nanmax(np.abs(data[n]))) for n in members), default=0.0)
            scale, shown = display(top, unit)
            factor = scale / top if top else 1.0
            for n in members:
                ax.plot(self.t, data[n] * factor, lw=1, label=n, color=self.color(n))
            ax.set_ylabel(shown if unit != "1" else "fraction")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, ncol=4)
        axes[-1].set_xlabel("time (s)")
        return fig

    def status_counts(self) -> dict[str, int]:
        """How many steps ended in each :class:`StepStatus`."""
        return {s.value: sum(1 for st in self.stats if st.status is s) for s in StepStatus}
