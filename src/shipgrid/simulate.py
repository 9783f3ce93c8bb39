"""The closed loop, in one place: plant integration, sample-and-hold, load breakpoints.

The plant of SPEC §1 is integrated by SUNDIALS CVODES (BDF, for the stiff model) at tight
tolerance. The controller is called at every t_k = k·t_s; its input is held on
[t_k, t_k+1). The integration is restarted exactly at every load breakpoint, including one
inside a sampling interval, so that no step of the integrator straddles a discontinuity.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .config_check import number
from .controllers.base import Controller, FloatArray, Preview, StepStats
from .errors import ConfigError, SolverError
from .grid import Grid
from .model import GridModel
from .profiles import LoadProfile
from .results import DenseOutput, SimulationResult

_SNAP = 1e-9
"""Breakpoints closer than this fraction of t_s to a sample instant are taken to be on it."""

COLLAPSE_FRACTION = 0.5
"""The run ends as a voltage collapse if Vo falls below this fraction of V_ref."""


@dataclass(frozen=True, kw_only=True)
class IntegratorSettings:
    """Tolerances of the plant integrator (CVODES BDF).

    Parameters
    ----------
    rtol
        Relative tolerance.
    atol
        Absolute tolerance (V, A): 1e-8 is far below anything the metrics resolve.
    """

    rtol: float = 1e-10
    atol: float = 1e-8


class PlantIntegrator:
    """Exact integration of the plant over one segment with constant input and affine load.

    On a segment [a, a + h] the ODE is written in normalised time τ ∈ [0, 1]::

        dx/dτ = h · f(x, u, d0 + ḋ · h τ)

    with quadratures h·Σψ_k I_k² (operating cost) and h·(Σ_k P_k − P_load) (net power),
    so that one CVODES instance serves every segment length. Instances are cached by their
    normalised output grid (dense output points inside the segment).
    """

    def __init__(self, model: GridModel, settings: IntegratorSettings) -> None:
        self.model = model
        self.settings = settings
        x = ca.SX.sym("x", model.nx)
        p = ca.SX.sym("p", model.nu + 5)
        tau = ca.SX.sym("tau")
        u, d0, d1, h = p[: model.nu], p[model.nu:model.nu + 2], p[model.nu + 2:model.nu + 4], p[-1]
        d = d0 + d1 * h * tau
        currents = x[model.current_slice]
        quad = ca.vertcat(ca.dot(ca.DM(model.psi), currents**2),
                          ca.sum1(model.unit_powers(x)) - ca.sum1(d))
        self._dae = {"x": x, "p": p, "t": tau, "ode": h * model.rhs(x, u, d), "quad": h * quad}
        self._cache: dict[tuple[float, ...], ca.Function] = {}

    def _integrator(self, grid: tuple[float, ...]) -> ca.Function:
        f = self._cache.get(grid)
        if f is None:
            opts = {"abstol": self.settings.atol, "reltol": self.settings.rtol,
                    "max_num_steps": 100000}
            f = ca.integrator(f"plant{len(self._cache)}", "cvodes", self._dae, 0.0,
                              list(grid), opts)
            self._cache[grid] = f
        return f

    def segment(self, x0: FloatArray, u: FloatArray, d0: FloatArray, slope: FloatArray,
                h: float, taus: tuple[float, ...] = (1.0,)) -> tuple[FloatArray, FloatArray]:
        """Integrate from ``x0`` over a segment of length ``h``.

        Returns
        -------
        xs
            States at the normalised times ``taus`` (last one 1.0), shape ``(len(taus), nx)``.
        q
            [∫ Σψ I² dt, ∫ (ΣP − P_load) dt] over the whole segment.
        """
        p = np.concatenate([u, d0, slope, [h]])
        try:
            out = self._integrator(taus)(x0=x0, p=p)
        except RuntimeError as err:
            raise SolverError(f"plant integrator failed: {err}") from err
        xs = np.asarray(out["xf"]).T
        q = np.asarray(out["qf"])[:, -1]
        return xs, q


def _sample_count(t_final: float, t_s: float) -> int:
    n = t_final / t_s
    k = round(n)
    if k < 1 or abs(n - k) > 1e-9 * max(1.0, n):
        raise ConfigError(f"simulation.t_final must be a positive whole multiple of "
                          f"simulation.t_s = {t_s:g} s, got t_final = {t_final:g} s")
    return k


def simulate(grid: Grid, controller: Controller, profile: LoadProfile, *, t_final: float,
             t_s: float, x0: FloatArray | None = None, dense_dt: float | None = None,
             integrator: IntegratorSettings | None = None,
             progress: Callable[[int, int], None] | None = None) -> SimulationResult:
    """Simulate the closed loop of ``grid`` under ``controller`` and the loads of ``profile``.

    Parameters
    ----------
    grid
        The plant.
    controller
        Called at every t_k; see :class:`~shipgrid.controllers.base.Controller`.
    profile
        The loads d(t) = [P_CPL(t), P_PPL(t)].
    t_final, t_s
        Final time and sampling interval (s); t_final must be a whole multiple of t_s.
    x0
        Initial plant state; default the droop equilibrium for the load at t = 0
        (SPEC §3), which raises :class:`~shipgrid.errors.VoltageCollapseError` if none exists.
    dense_dt
        If given, also record the trajectory every ``dense_dt`` seconds.
    integrator
        Plant integrator tolerances.
    progress
        Called as ``progress(k, N)`` after each step.

    Returns
    -------
    SimulationResult
        With ``complete=False`` and the part computed so far if the bus voltage collapsed,
        the integrator failed, or the run was interrupted (KeyboardInterrupt).
    """
    t_s = number(t_s, "simulation.t_s", minimum=0.0, strict=True, unit="s")
    t_final = number(t_final, "simulation.t_final", minimum=0.0, strict=True, unit="s")
    n = _sample_count(t_final, t_s)
    model = GridModel(grid)
    plant = PlantIntegrator(model, integrator or IntegratorSettings())
    if x0 is None:
        x0 = model.equilibrium(float(profile.total(0.0)))
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (model.nx,) or not np.all(np.isfinite(x0)) or x0[0] <= 0:
        raise ConfigError(f"x0 must be {model.nx} finite numbers with Vo > 0, got {x0}")

    t = np.arange(n + 1) * t_s
    horizon = max(1, int(controller.horizon))
    means = np.array([profile.mean(k * t_s, (k + 1) * t_s) for k in range(n + horizon)])
    loads = profile.loads(t)

    inner = _inner_breakpoints(profile, t_s, n)
    dense_times = _dense_times(dense_dt, t_final) if dense_dt is not None else None

    xs = np.full((n + 1, model.nx), np.nan)
    us = np.full((n, model.nu), np.nan)
    cost = np.full(n, np.nan)
    balance = np.full(n, np.nan)
    stats: list[StepStats] = []
    dense_t: list[float] = [0.0] if dense_times is not None else []
    dense_x: list[FloatArray] = [x0] if dense_times is not None else []
    dense_u: list[FloatArray] = []
    xs[0] = x0
    memory = controller.start(grid, x0, 0.0)
    done, message = 0, "completed"
    c_half = 0.5 * grid.C_eq
    try:
        for k in range(n):
            if controller.preview is Preview.SCHEDULE:
                forecast = means[k:k + horizon]
            else:
                forecast = np.repeat(loads[k][None, :], horizon, axis=0)
            action = controller.step(float(t[k]), xs[k].copy(), forecast, memory)
            u = _checked_input(action.u, model.nu, controller.name, t[k])
            memory = action.memory
            if action.stats is not None:
                stats.append(action.stats)
            us[k] = u
            edges = [t[k], *inner.get(k, ()), t[k + 1]]
            x = xs[k]
            q = np.zeros(2)
            for a, b in zip(edges[:-1], edges[1:], strict=True):
                d0, slope = profile.affine(a, b)
                taus, inside = _segment_grid(dense_times, a, b)
                traj, qs = plant.segment(x, u, d0, slope, b - a, taus)
                if dense_times is not None:
                    dense_t.extend(inside)
                    dense_x.extend(traj[: len(inside)])
                    dense_t.append(b)
                    dense_x.append(traj[-1])
                x = traj[-1]
                q += qs
            if dense_times is not None:
                dense_u.extend([u] * (len(dense_t) - len(dense_u) - 1))
            xs[k + 1] = x
            cost[k] = q[0]
            balance[k] = (c_half * (x[0] ** 2 - xs[k, 0] ** 2) - q[1]) / t_s
            done = k + 1
            if progress is not None:
                progress(done, n)
            if x[0] < COLLAPSE_FRACTION * grid.V_ref:
                message = (f"voltage collapse at t = {t[k + 1]:.3f} s: Vo = {x[0]:.1f} V fell "
                           f"below {COLLAPSE_FRACTION:.0%} of V_ref")
                break
    except SolverError as err:
        message = _failure_message(model, profile, us, t, done, err)
    except KeyboardInterrupt:
        message = f"interrupted at t = {t[done]:.3f} s"

    dense = None
    if dense_times is not None:
        dense_u.append(dense_u[-1] if dense_u else np.zeros(model.nu))
        td = np.asarray(dense_t)
        dense = DenseOutput(t=td, x=np.asarray(dense_x), u=np.asarray(dense_u),
                            loads=profile.loads(td))
    complete = done == n and message == "completed"
    return SimulationResult(
        grid=grid, controller=controller.name, t_s=t_s, t=t[: done + 1], x=xs[: done + 1],
        u=us[:done], loads=loads[: done + 1], cost=cost[:done], balance=balance[:done],
        stats=tuple(stats), dense=dense, complete=complete, message=message,
    )


def _failure_message(model: GridModel, profile: LoadProfile, us: FloatArray, t: FloatArray,
                     done: int, err: SolverError) -> str:
    """Why the run stopped in interval ``done``: a voltage collapse if the load there exceeds
    what the grid can transfer, or the bus voltage was already falling away; else ``err``."""
    if done < len(us) and np.all(np.isfinite(us[done])):
        t0, t1 = t[done], t[done] + (t[1] - t[0])
        peak = max(float(profile.total(b)) for b in (t0, *profile.breakpoints(t0, t1)))
        p_max = model.max_transferable_power(us[done])
        if peak > p_max:
            return (f"voltage collapse at t = {t0:.3f} s: a load of {peak / 1e6:.3f} MW "
                    f"exceeds the maximum transferable power {p_max / 1e6:.3f} MW")
    return f"stopped at t = {t[done]:.3f} s: {err}"


def _checked_input(u: FloatArray, nu: int, name: str, t: float) -> FloatArray:
    u = np.asarray(u, dtype=float).reshape(-1)
    if u.shape != (nu,) or not np.all(np.isfinite(u)):
        raise SolverError(f"controller {name} returned an invalid input at t = {t:.3f} s: "
                          f"expected {nu} finite values, got {u}")
    return u


def _inner_breakpoints(profile: LoadProfile, t_s: float, n: int) -> dict[int, tuple[float, ...]]:
    """Breakpoints strictly inside sampling intervals, keyed by interval index k."""
    out: dict[int, list[float]] = {}
    for b in profile.breakpoints(0.0, n * t_s):
        k = math.floor(b / t_s)
        frac = b / t_s - k
        if frac < _SNAP or frac > 1.0 - _SNAP:
            continue  # on a sample instant: the interval edges already restart there
        out.setdefault(k, []).append(b)
    return {k: tuple(v) for k, v in out.items()}


def _dense_times(dense_dt: float, t_final: float) -> FloatArray:
    dt = number(dense_dt, "simulation.dense_dt", minimum=0.0, strict=True, unit="s")
    return np.arange(1, math.floor(t_final / dt + 1e-9) + 1) * dt


def _segment_grid(dense_times: FloatArray | None, a: float, b: float
                  ) -> tuple[tuple[float, ...], list[float]]:
    """Normalised output grid for [a, b]: dense points strictly inside, then 1.0."""
    if dense_times is None:
        return (1.0,), []
    h = b - a
    tol = _SNAP * h
    lo = np.searchsorted(dense_times, a + tol, side="right")
    hi = np.searchsorted(dense_times, b - tol, side="left")
    inside = [float(v) for v in dense_times[lo:hi]]
    taus = tuple(round((v - a) / h, 12) for v in inside) + (1.0,)
    return taus, inside
