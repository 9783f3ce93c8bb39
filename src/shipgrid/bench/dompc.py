"""Reference controller: shipgrid's OCP built and solved by do-mpc.

:class:`DoMPCController` states the optimal control problem of docs/nmpc.md §2–§3 (the one
:class:`shipgrid.controllers.ocp.OCP` transcribes) through do-mpc's public API and lets do-mpc
discretise it (orthogonal collocation on finite elements, Radau points) and solve it (CasADi +
IPOPT). It implements the :class:`shipgrid.controllers.base.Controller` protocol, so ::

    import shipgrid as sg
    from shipgrid.bench.dompc import DoMPCController

    grid, profile = sg.paper_grid(), sg.paper_profile()
    ctrl = DoMPCController(sg.GridModel(grid), sg.NMPCSettings(), 0.05, sg.Mode.CENTRAL)
    result = sg.simulate(grid, ctrl, profile, t_final=20.0, t_s=0.05)

runs the closed loop with do-mpc in the loop. It is an independent cross-check of shipgrid's
own transcription and solver paths, and the timing baseline of ``shipgrid bench``; it needs
the optional extra ``pip install 'shipgrid[bench]'``.

How do-mpc states the problem, compared with :mod:`shipgrid.controllers.ocp`:

- **Cost.** do-mpc sums ``lterm`` over the stages k = 0..N−1 (at the first point of each
  interval, i.e. at x_k, with u_k), adds ``mterm`` at x_N, and adds the ``rterm``
  R‖u_k − u_{k−1}‖² for k = 0..N−1, where u_{−1} is its parameter ``_u_prev``. With
  lterm = Q (Vo − V_ref)² [+ Σ ψ_k I_k²] and mterm = 0 this is our cost term by term (its
  docstring writes Σ_{k=0}^{N}, the code sums to N−1, as ours does).
- **u_{−1}.** :meth:`do_mpc.controller.MPC.make_step` sets ``_u_prev`` to its attribute
  ``u0``, which it overwrites with its own optimal u_0 after each solve. This adapter sets
  ``u0`` to the input actually applied after every step (identical after a successful solve
  up to the clipping of an interior-point overshoot of ±δV_max, δV = 0 after a failed one),
  and to 0 at :meth:`DoMPCController.start` (the grid starts under droop), as shipgrid does.
- **Soft constraints.** ``set_nl_cons(..., soft_constraint=True, penalty_term_cons=W)``
  introduces, for every row of the constraint expression and every stage k = 0..N−1, a slack
  ε ≥ 0 with m(x_k) − ε ≤ ub, and adds W·Σε to the cost: a *linear* (exact, L1) penalty, as
  ours, with our weights (``slack_weight`` on the voltage band, ``limit_weight`` on the
  current ratings). The rows differ in one respect: shipgrid uses one voltage slack per
  stage for both sides of the band (do-mpc: one per side; only one side can be violated, so
  the penalty is the same) and **one** current slack per stage shared by every current
  rating, which is penalised by the *largest* violation (an ∞-norm), whereas do-mpc
  penalises the *sum* of the violations of all rows (an L1 norm). The two differ only when
  two or more current ratings are violated in the same stage; on the paper profile no soft
  constraint is active, so the optimum is the same. Ratings that are infinite are left out.
  do-mpc thus carries 2 + 2·6 = 14 slacks per stage on the paper grid (shipgrid 2); as IPOPT
  relaxes every bound by its ``bound_relax_factor`` (1e-8), each inactive slack settles at
  about −1e-8 and is worth about −W·1e-8 in the objective (−1e-3 for the band's two a
  stage at W = 1e5, −1e-7 for a rating's at W = 10), so the optimal objectives of the two
  differ by a constant ≈ −0.02 (N = 10) while the optimisers agree.
- **Discretisation.** Radau collocation with ``collocation_deg = settings.degree`` (3) and
  ``collocation_ni = settings.elements`` (2) per sampling interval, input and loads held
  over the interval: the same Radau IIA map as shipgrid's, with every collocation state a
  decision variable (shipgrid's ``transcription="collocation"``; its default ``condensed``
  eliminates them). do-mpc writes the collocation residuals as h·f − Σ C X instead of
  Σ C X / h − f: the same solution, a different row scaling for IPOPT.
- **Solver.** IPOPT with :data:`DEFAULT_NLPSOL_OPTS` (tolerance 1e-8 and at most 200
  iterations, as shipgrid's IPOPT path). On the paper scenario at this tolerance the
  applied inputs agree with shipgrid's to 4e-3 V in central mode (where the cost is flat
  near Vo = V_ref) and 3e-6 V in local mode; at ``ipopt.tol`` 1e-10 to 5e-5 V and 1.5e-8 V.
- **Warm start.** do-mpc starts every solve from the previous solution *unshifted* (and
  passes the previous multipliers, which IPOPT ignores without ``warm_start_init_point``);
  shipgrid shifts its previous solution by one stage. The optimum is the same, the
  iteration counts may differ.

do-mpc keeps state between :meth:`DoMPCController.step` calls inside its MPC object: the
previous solution (warm start), ``u0`` (the previous input), ``t0`` and its data history.
The adapter therefore breaks the "immutable controller, explicit memory" convention of
:mod:`shipgrid.controllers.base`: its ``memory`` is always None, :meth:`start` resets the
hidden state, and one instance must not drive two simulations at the same time.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..controllers.allocation import Mode
from ..controllers.base import Action, SettingsForecast, StepStats, StepStatus
from ..controllers.settings import NMPCSettings
from ..plant.grid import Grid
from ..plant.model import GridModel

with warnings.catch_warnings():
    # do-mpc warns at import about its optional features (ONNX, opcua, approximateMPC)
    warnings.simplefilter("ignore")
    import do_mpc

__all__ = ["DoMPCController", "declare", "load_names"]

DEFAULT_NLPSOL_OPTS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "print_time": False,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-8,
    "ipopt.max_iter": 200,
}
"""IPOPT options: silent, and the tolerance and iteration limit of shipgrid's IPOPT path."""


def load_names(model: GridModel) -> tuple[str, ...]:
    """do-mpc's names of the loads d: [P_CPL, P_PPL] on one bus, ``d<i>`` on a network."""
    return (("P_CPL", "P_PPL") if not model.grid.is_network
            else tuple(f"d{i}" for i in range(model.nd)))


def declare(dm: Any, model: GridModel, u_names: tuple[str, ...], d_names: tuple[str, ...]
            ) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Declare ``model``'s named states, the inputs ``u_names`` and the loads (tvp) on ``dm``.

    Returns the symbols (x, u, d) of the do-mpc model ``dm`` (not yet set up).
    """
    x = ca.vertcat(*[dm.set_variable("_x", name) for name in model.state_names])
    u = ca.vertcat(*[dm.set_variable("_u", name) for name in u_names])
    d = ca.vertcat(*[dm.set_variable("_tvp", name) for name in d_names])
    return x, u, d


class DoMPCController(SettingsForecast):
    """The same OCP as shipgrid's NMPC, built and solved by do-mpc.

    do-mpc discretises it by orthogonal collocation and solves it with IPOPT.

    Parameters
    ----------
    model
        Grid model used for prediction.
    settings
        Weights, bounds, horizon, discretisation and preview; ``settings.solver`` and
        ``settings.transcription`` are not used (do-mpc always uses IPOPT and full
        collocation).
    t_s
        Sampling interval (s), do-mpc's ``t_step``.
    mode
        ``Mode.CENTRAL`` (one δV broadcast to every resistive unit) or ``Mode.LOCAL`` (one δV
        per resistive unit).
    solver_options
        Options for ``nlpsol`` that override :data:`DEFAULT_NLPSOL_OPTS`.

    Notes
    -----
    The do-mpc objects are built once, here. The MPC object holds the warm start and the
    previous input between steps (see the module docstring); :meth:`start` resets them.
    A step whose solve fails applies δV = 0 (droop only) and is recorded as
    ``StepStatus.FALLBACK_DROOP``; do-mpc's failed iterate stays its next initial guess
    unless it is not finite, in which case the guess is reset to the measured state.
    """

    def __init__(self, model: GridModel, settings: NMPCSettings, t_s: float, mode: Mode,
                 solver_options: dict[str, Any] | None = None) -> None:
        self.model = model
        self.settings = settings
        self.t_s = float(t_s)
        self.mode = Mode(mode)
        self.nlpsol_opts = {**DEFAULT_NLPSOL_OPTS, **(solver_options or {})}
        self._u_names = (("dV",) if self.mode is Mode.CENTRAL
                         else tuple(model.input_names))
        self._d_names = load_names(model)
        with warnings.catch_warnings():
            # do-mpc 5.1 calls NumPy functions on CasADi values while it sets up the NLP,
            # which CasADi ≥ 3.8 answers with a FutureWarning (legacy behaviour kept)
            warnings.filterwarnings("ignore", message=r"\s*casadi: a numpy function",
                                    category=FutureWarning)
            self.dompc_model = self._build_model()
            self.mpc = self._build_mpc()
            self._tvp = self.mpc.get_tvp_template()
            self.mpc.set_tvp_fun(lambda t_now: self._tvp)
            self.mpc.setup()
        self._objective = ca.Function("objective", [self.mpc.opt_x, self.mpc.opt_p],
                                      [self.mpc.nlp_obj])

    # ---- the Controller protocol ----------------------------------------------------------
    @property
    def name(self) -> str:
        """``do-mpc-central`` or ``do-mpc-local``."""
        return f"do-mpc-{self.mode.value}"

    @property
    def nu(self) -> int:
        """Decision inputs: 1 (central) or one per resistive unit (local)."""
        return len(self._u_names)

    @property
    def economic(self) -> bool:
        """Whether the economic term Σ ψ_k I_k² is in the cost (as ``OCP.economic``)."""
        return self.settings.economic.used(self.mode is Mode.LOCAL)

    def start(self, grid: Grid, x0: FloatArray, t0: float) -> None:
        """Reset do-mpc's hidden state for a run from ``x0`` at ``t0``.

        The previous input is δV = 0 (the grid is under droop control before t0) and the
        initial guess is ``x0`` at every collocation point with δV = 0 (do-mpc's
        :meth:`~do_mpc.controller.MPC.set_initial_guess`).

        Parameters
        ----------
        grid
            The plant (not used: the prediction model is ``self.model``).
        x0
            Initial plant state.
        t0
            Initial time (s).

        Returns
        -------
        None
            do-mpc keeps what it carries between steps itself.
        """
        mpc = self.mpc
        mpc.reset_history()
        mpc.t0 = float(t0)
        mpc.x0 = np.asarray(x0, float).reshape(-1, 1)
        mpc.u0 = np.zeros((self.nu, 1))
        mpc.set_initial_guess()
        mpc.opt_x_num["_eps"] = 0.0
        return None

    def step(self, t: float, x: FloatArray, forecast: FloatArray, memory: Any) -> Action:
        """Solve the OCP with do-mpc at (t, x) and return its first input.

        Parameters
        ----------
        t
            Sample time t_k (s).
        x
            Measured plant state at t_k.
        forecast
            Loads d (W), [P_CPL, P_PPL] on one bus, that pair per bus on a network, shape
            ``(horizon, nd)``: row j holds over interval j.
        memory
            Ignored (None); do-mpc keeps its own state.

        Returns
        -------
        Action
            δV per resistive unit, ``memory=None`` and the step's statistics; the solve time
            is the wall time of :meth:`~do_mpc.controller.MPC.make_step`.
        """
        mpc, n = self.mpc, self.horizon
        x = np.asarray(x, float).reshape(-1)
        loads = np.asarray(forecast, float).reshape(n, len(self._d_names))
        for j in range(n + 1):  # do-mpc's tvp has N + 1 entries; entry N only feeds mterm
            row = loads[min(j, n - 1)]
            for name, value in zip(self._d_names, row, strict=True):
                self._tvp["_tvp", j, name] = value
        mpc.t0 = float(t)
        tic = time.perf_counter()
        u_opt = mpc.make_step(x.reshape(-1, 1))
        elapsed = time.perf_counter() - tic
        st = mpc.solver_stats
        solver_status = str(st.get("return_status", ""))
        iterations = int(st.get("iter_count", 0))
        w = np.asarray(mpc.opt_x_num.cat).ravel()
        finite = bool(np.all(np.isfinite(w)))
        if bool(st.get("success", False)) and finite:
            dv = self.settings.dv_max
            u = np.clip(np.asarray(u_opt, float).ravel(), -dv, dv)
            eps = np.asarray(mpc.opt_x_num["_eps"], float).ravel()
            objective = float(self._objective(mpc.opt_x_num, mpc.opt_p_num))
            stats = StepStats(status=StepStatus.OK, solver_status=solver_status,
                              iterations=iterations, solve_time=elapsed, objective=objective,
                              slack=float(max(0.0, eps.max(initial=0.0))))
        else:
            u = np.zeros(self.nu)
            stats = StepStats(status=StepStatus.FALLBACK_DROOP, solver_status=solver_status,
                              iterations=iterations, solve_time=elapsed)
        # Δu of the next step is measured from the input actually applied
        mpc.u0 = u.reshape(-1, 1)
        if not finite:
            mpc.x0 = x.reshape(-1, 1)
            mpc.set_initial_guess()
            mpc.opt_x_num["_eps"] = 0.0
        u_units = np.repeat(u[:1], self.model.nu) if self.mode is Mode.CENTRAL else u
        return Action(u=np.asarray(u_units, float), memory=None, stats=stats)

    # ---- building the do-mpc objects ------------------------------------------------------
    def _build_model(self) -> Any:
        """The continuous-time do-mpc model: the named states, δV inputs, loads as tvp.

        The loads are [P_CPL, P_PPL] on one bus, the pair of every bus on a network
        (``d<i>``, in the model's order of d).
        """
        m = self.model
        dm = do_mpc.model.Model("continuous", "SX")
        x, u, d = declare(dm, m, self._u_names, self._d_names)
        u_units = ca.repmat(u, m.nu, 1) if self.mode is Mode.CENTRAL else u
        rhs = m.rhs(x, u_units, d)
        for i, name in enumerate(m.state_names):
            dm.set_rhs(name, rhs[i])
        dm.setup()
        return dm

    def _build_mpc(self) -> Any:
        """The do-mpc MPC: settings, objective, input bounds and soft constraints."""
        m, s, dm = self.model, self.settings, self.dompc_model
        v_ref = m.grid.V_ref
        mpc = do_mpc.controller.MPC(dm)
        cfg = mpc.settings
        cfg.n_horizon = s.horizon
        cfg.t_step = self.t_s
        cfg.state_discretization = "collocation"
        cfg.collocation_type = "radau"
        cfg.collocation_deg = s.degree
        cfg.collocation_ni = s.elements
        cfg.store_full_solution = False
        cfg.store_lagr_multiplier = False
        cfg.nlpsol_opts = dict(self.nlpsol_opts)

        x = dm.x.cat
        vo = x[m.bus_slice]
        weights = ca.DM([b.weight for b in m.grid.buses] if m.grid.is_network else [1.0])
        currents = x[m.current_slice]
        lterm = s.Q * ca.dot(weights, (vo - v_ref) ** 2)
        if self.economic:
            lterm = lterm + ca.dot(ca.DM(m.psi * s.psi_scale), currents**2)
        mpc.set_objective(mterm=ca.SX(0.0), lterm=lterm)
        mpc.set_rterm(**{name: s.R for name in self._u_names})

        for name in self._u_names:
            mpc.bounds["lower", "_u", name] = -s.dv_max
            mpc.bounds["upper", "_u", name] = s.dv_max

        band = s.v_band * v_ref
        mpc.set_nl_cons("v_band", ca.vertcat(vo - v_ref, v_ref - vo), ub=float(band),
                        soft_constraint=True, penalty_term_cons=s.slack_weight)
        lo, hi = m.current_limits
        rows = [currents[i] - hi[i] for i in range(len(hi)) if math.isfinite(hi[i])]
        rows += [lo[i] - currents[i] for i in range(len(lo)) if math.isfinite(lo[i])]
        if rows:
            mpc.set_nl_cons("i_rating", ca.vertcat(*rows), ub=0.0,
                            soft_constraint=True, penalty_term_cons=s.limit_weight)
        return mpc
