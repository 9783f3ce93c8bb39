"""The plant's integration over one segment of constant input and affine load.

Two integrators of the same ODE (docs/model.md §3, §5) and its quadratures, held to the same
tolerances (docs/tolerances.md, "The two integrators"):

- **CVODES** (SUNDIALS' BDF, adaptive in step and order), for any stiffness: the reference,
  and the integrator of every segment the other one does not certify.
- **Compiled Dormand–Prince 8(5,3) steps** (the coefficients of SciPy's ``DOP853``, kept in
  ``data/dop853.json`` so that a run does not import SciPy):
  :data:`SUBSTEPS` explicit steps per interval of the segment's output grid, whose spacing
  already follows the plant's fastest mode (:func:`~shipgrid.envelope.envelope_step`), so
  that |λ|·h stays far inside the method's stability region. Every step's embedded error
  estimate, weighted by the same ``rtol`` and ``atol``, must be ≤ 1: the test by which
  SciPy's adaptive DOP853 accepts a step (:func:`_dop853_interval`). A segment with one step
  that fails it (a unit's limit switching inside it, a collapsing bus, a mode faster than the
  grid) is finished by CVODES from that step's interval on, so no answer rests on an
  unchecked step.

On a segment [a, a + h] the ODE is written in normalised time τ ∈ [0, 1]::

    dx/dτ = h · f(x, u, d0 + ḋ · h τ)

with the quadratures h·Σψ_k I_k² (operating cost), h·(Σ_k P_k − P_load) (net power) and
h·P_k (the energy each unit delivers), so that one integrator serves every segment length.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import casadi as ca
import numpy as np

from .arrays import FloatArray
from .controllers.codegen import compiled_functions, recorded_functions
from .controllers.evaluation import BufferedFunction
from .errors import SolverError
from .plant.model import GridModel
from .settings import PlantMethod, SimulationSettings

SUBSTEPS = 3
"""DOP853 steps per output-grid interval: |λ|·h ≈ 0.26 on the fastest mode, where the
paper's closed loop passes the error test on every step (with 2, some fail it)."""

EXPLICIT_MAX_STATES = 46
"""``auto`` compiles the explicit steps for plants of at most this many states; beyond,
CVODES throughout. The explicit steps march on the envelope grid, whose step the fastest
mode sets (|λ|max ≈ 6000 1/s on every zonal ship from 4 buses), so their cost per sample
grows with the states times the grid whether the plant rings or rests; CVODES' adaptive
steps are few where it rests and many where it rings. Measured side by side on the zonal
ships (benchmarks/plant_crossover.py, docs/tolerances.md): under droop CVODES (Adams–Moulton)
is the faster from about 20 states, under CS-II, whose set-points move every sample, the
explicit steps up to about 90; the limit lies between, and spares larger plants the compile
of their steps."""

CHUNK = 64
"""Output-grid intervals per call of the compiled steps (a paper sample has 62; longer
grids take several calls, the last one padded with steps of zero length)."""


TABLEAU = Path(__file__).parent / "data" / "dop853.json"
"""The Butcher tableau of DOP853 (A, B, C) and its two error estimators (E3, E5)."""


@dataclass(frozen=True)
class Tableau:
    """An explicit Runge–Kutta pair with two embedded error estimators, as SciPy's DOP853."""

    a: np.ndarray
    """The stages' coefficients a_ij (s × s, lower triangular)."""
    b: np.ndarray
    """The weights b_j of the step (s)."""
    c: np.ndarray
    """The nodes c_i (s)."""
    e3: np.ndarray
    """The 3rd-order estimator's weights over the s stages and the next step's first (s + 1)."""
    e5: np.ndarray
    """The 5th-order estimator's weights, likewise (s + 1)."""

    @property
    def stages(self) -> int:
        """The number of stages of one step (the first stage of the next one not counted)."""
        return len(self.b)


@cache
def dop853() -> Tableau:
    """The tableau in :data:`TABLEAU`."""
    d = json.loads(TABLEAU.read_text(encoding="utf-8"))
    return Tableau(*(np.asarray(d[k], dtype=float) for k in ("A", "B", "C", "E3", "E5")))


@dataclass
class SegmentCounts:
    """Which integrator answered each segment, and why the explicit steps are not used."""

    explicit: int = 0
    """Segments the compiled steps answered whole."""
    cvodes: int = 0
    """Segments CVODES integrated, whole or from a step that failed its error test on."""
    reason: str | None = None
    """Why the compiled steps are not in use (no C compiler, a failed compilation)."""


def _dop853_interval(f: ca.Function, nx: int, nz: int, rtol: float, atol: float
                     ) -> ca.Function:
    """:data:`SUBSTEPS` DOP853 steps over one output interval [τ0, τ0 + Δτ].

    Each step of length h = Δτ/SUBSTEPS is z₊ = z + h Σ_i b_i k_i with stages
    k_i = f(z + h Σ_j a_ij k_j, τ + c_i h). Its error estimate is the one by which SciPy's
    DOP853 accepts a step (``DOP853._estimate_error_norm``)::

        ε = h ‖e₅‖² / √((‖e₅‖² + 0.01 ‖e₃‖²) · n),   e₅ = Σ_j E5_j k_j / s,  e₃ = Σ_j E3_j k_j / s

    with s = atol + rtol·max(|z|, |z₊|), over the n = nx states (not the quadratures, which
    CVODES leaves out of its error test too), and ε = 0 where both sums vanish; a NaN or an
    infinity in them gives NaN or ∞, which the test ε ≤ 1 refuses.
    """
    rk = dop853()
    a, b, c, e3, e5, ns = rk.a, rk.b, rk.c, rk.e3, rk.e5, rk.stages
    z = ca.SX.sym("z", nz)
    p = ca.SX.sym("p", f.size1_in(1))
    tau0, dtau = ca.SX.sym("tau0"), ca.SX.sym("dtau")
    dt = dtau / SUBSTEPS
    errors = []
    k0 = f(z, p, tau0)
    zk = z
    for s in range(SUBSTEPS):
        t = tau0 + s * dt
        ks = [k0]
        for i in range(1, ns):
            ks.append(f(zk + dt * sum((a[i, j] * ks[j] for j in range(i) if a[i, j]),
                                      ca.SX.zeros(nz)), p, t + c[i] * dt))
        znew = zk + dt * sum((b[j] * ks[j] for j in range(ns) if b[j]), ca.SX.zeros(nz))
        k0 = f(znew, p, t + dt)  # the first stage of the next step (FSAL)
        ks.append(k0)
        scale = atol + rtol * ca.fmax(ca.fabs(zk[:nx]), ca.fabs(znew[:nx]))
        n5 = ca.sumsqr(sum((e5[j] * ks[j][:nx] for j in range(ns + 1) if e5[j]),
                           ca.SX.zeros(nx)) / scale)
        n3 = ca.sumsqr(sum((e3[j] * ks[j][:nx] for j in range(ns + 1) if e3[j]),
                           ca.SX.zeros(nx)) / scale)
        errors.append(ca.if_else(n5 + n3 == 0, 0.0,
                                 ca.fabs(dt) * n5 / ca.sqrt((n5 + 0.01 * n3) * nx)))
        zk = znew
    return ca.Function("dop853_interval", [z, p, tau0, dtau], [zk, ca.vertcat(*errors)])


class PlantIntegrator:
    """Integration of the plant over one segment with constant input and affine load.

    The plant's right-hand side is :meth:`~shipgrid.plant.model.GridModel.plant_rhs`, with
    the units' limits. CVODES instances are cached by their normalised output grid (dense
    output points inside the segment); the compiled steps serve every grid.

    Attributes
    ----------
    counts
        How many segments each integrator answered, and why the explicit steps are off.
    """

    def __init__(self, model: GridModel, settings: SimulationSettings) -> None:
        self.model = model
        self.settings = settings
        nu, nd = model.nu, model.nd
        x = ca.SX.sym("x", model.nx)
        p = ca.SX.sym("p", nu + 2 * nd + 1)
        tau = ca.SX.sym("tau")
        u, d0, d1, h = p[:nu], p[nu:nu + nd], p[nu + nd:nu + 2 * nd], p[-1]
        d = d0 + d1 * h * tau
        currents = x[model.current_slice]
        powers = model.unit_powers(x)
        if model.grid.is_network:  # the loads served (not those of dead buses), line losses
            served = ca.dot(ca.DM(np.repeat(model.bus_live, 2)), d) + model.line_losses(x)
        else:
            served = ca.sum1(d)
        quad = ca.vertcat(ca.dot(ca.DM(model.psi), currents**2),
                          ca.sum1(powers) - served, powers)
        self._dae = {"x": x, "p": p, "t": tau, "ode": h * model.plant_rhs(x, u, d),
                     "quad": h * quad}
        xr, ur, dr = ca.SX.sym("x", model.nx), ca.SX.sym("u", nu), ca.SX.sym("d", nd)
        self._vo_rate = ca.Function("vo_rate", [xr, ur, dr],
                                    [model.plant_rhs(xr, ur, dr)[model.bus_slice]])
        self._cache: dict[tuple[float, tuple[float, ...]], BufferedFunction] = {}
        self._rates: dict[int, BufferedFunction] = {}  # vo_rate mapped over columns
        self._grids: dict[tuple[float, ...], list[tuple[int, int, FloatArray, FloatArray]]] = {}
        self.counts = SegmentCounts()
        self._steps: BufferedFunction | None = None
        if settings.integrator is PlantMethod.AUTO and model.nx > EXPLICIT_MAX_STATES:
            self.counts.reason = (f"CVODES throughout: {model.nx} states, beyond the "
                                  f"{EXPLICIT_MAX_STATES} up to which the compiled explicit "
                                  f"steps are the faster")
        elif settings.integrator is PlantMethod.AUTO:
            self._steps = self._compiled_steps()

    @property
    def method(self) -> str:
        """``dop853-codegen`` if the compiled steps are in use, else ``cvodes``."""
        return "cvodes" if self._steps is None else "dop853-codegen"

    def _compiled_steps(self) -> BufferedFunction | None:
        """The compiled DOP853 steps over :data:`CHUNK` intervals, or None and the reason.

        Loaded by their recipe (the model's repr and the tolerances) where an earlier build
        recorded one, else built and compiled (:func:`~shipgrid.controllers.codegen.
        recorded_functions`).
        """
        recipe = (f"plant_steps | {self.model!r} | rtol={self.settings.rtol!r} "
                  f"atol={self.settings.atol!r}")
        loaded = recorded_functions(recipe, ("plant_steps",))
        if loaded is not None:
            return BufferedFunction(loaded[0])
        nx = self.model.nx
        nz = nx + self._dae["quad"].numel()
        z = ca.SX.sym("z", nz)
        x, p, tau = self._dae["x"], self._dae["p"], self._dae["t"]
        rhs = ca.substitute(ca.vertcat(self._dae["ode"], self._dae["quad"]), x, z[:nx])
        f = ca.Function("plant_rhs", [z, p, tau], [rhs])
        interval = _dop853_interval(f, nx, nz, self.settings.rtol, self.settings.atol)
        acc = interval.mapaccum("dop853_chunk", CHUNK, [0], [0])
        z0, pm = ca.MX.sym("z0", nz), ca.MX.sym("p", p.numel())
        tau0, dtau = ca.MX.sym("tau0", 1, CHUNK), ca.MX.sym("dtau", 1, CHUNK)
        zs, errs = acc(z0, pm, tau0, dtau)
        chunk = ca.Function("plant_steps", [z0, pm, tau0, dtau], [zs, errs],
                            ["z0", "p", "tau0", "dtau"], ["z", "err"])
        buses = self.model.n_buses
        (built,), why = compiled_functions(
            (chunk,), recipe=recipe,
            label=f"the plant for this grid ({self.model.nx} states"
                  f"{f', {buses} buses' if self.model.grid.is_network else ''})")
        if why is not None:
            self.counts.reason = f"CVODES throughout: {why}"
            return None
        return BufferedFunction(built)

    def _cvodes(self, t0: float, grid: tuple[float, ...]) -> BufferedFunction:
        f = self._cache.get((t0, grid))
        if f is None:
            opts = {"abstol": self.settings.atol, "reltol": self.settings.rtol,
                    "linear_multistep_method": self.settings.multistep.value,
                    "max_num_steps": 100000}
            f = BufferedFunction(ca.integrator(f"plant{len(self._cache)}", "cvodes", self._dae,
                                               t0, list(grid), opts))
            self._cache[(t0, grid)] = f
        return f

    def segment(self, x0: FloatArray, u: FloatArray, d0: FloatArray, slope: FloatArray,
                h: float, taus: tuple[float, ...] = (1.0,)) -> tuple[FloatArray, FloatArray]:
        """Integrate from ``x0`` over a segment of length ``h``.

        The compiled steps (if in use) go as far as their error test passes, interval by
        interval of ``taus``; CVODES integrates the rest, from the start of the first
        interval with a step that failed it.

        Returns
        -------
        xs
            States at the normalised times ``taus`` (last one 1.0), shape ``(len(taus), nx)``.
        q
            [∫ Σψ I² dt, ∫ (ΣP − P_load − line losses) dt, ∫ P_k dt for every unit] over the
            whole segment.
        """
        nx, n = self.model.nx, len(taus)
        p = np.concatenate([u, d0, slope, [h]])
        z = np.concatenate([x0, np.zeros(self._dae["quad"].numel())])
        out = np.empty((n, z.size))
        done = 0
        if self._steps is not None:
            done, z = self._explicit(z, p, taus, out)
        if done == n:
            self.counts.explicit += 1
            return out[:, :nx].copy(), z[nx:].copy()
        f = self._cvodes(taus[done - 1] if done else 0.0, taus[done:])
        f.inputs["p"][:] = p
        try:
            ok = f(x0=z[:nx])
        except RuntimeError as err:
            raise SolverError(f"plant integrator failed: {err}") from err
        if not ok:
            raise SolverError("plant integrator failed (CVODES returned an error)")
        self.counts.cvodes += 1
        out[done:, :nx] = f.outputs["xf"].reshape(n - done, nx)
        q = z[nx:] + f.outputs["qf"][-f.function.size1_out("qf"):]  # at the segment's end
        return out[:, :nx].copy(), q

    def _explicit(self, z: FloatArray, p: FloatArray, taus: tuple[float, ...],
                  out: FloatArray) -> tuple[int, FloatArray]:
        """The compiled steps from ``z`` ([x, quadratures]) over the intervals of ``taus``.

        Writes the states at the ends of the certified intervals into ``out``'s rows; returns
        how many intervals passed (up to the first with a step that failed its error test or
        a state that is not finite) and the state at the end of the last one.
        """
        assert self._steps is not None
        steps = self._steps
        n, nz = len(taus), z.size
        steps.inputs["z0"][:] = z
        steps.inputs["p"][:] = p
        for start, m, tau0, dtau in self._chunks(taus):
            steps.inputs["tau0"][:] = tau0
            steps.inputs["dtau"][:] = dtau
            steps()
            zs = steps.outputs["z"].reshape(CHUNK, nz)[:m]
            passed = (np.all(steps.outputs["err"].reshape(CHUNK, SUBSTEPS)[:m] <= 1.0, axis=1)
                      & np.all(np.isfinite(zs), axis=1))  # a NaN fails both
            good = m if passed.all() else int(np.argmin(passed))
            out[start:start + good] = zs[:good]
            if good < m:
                return start + good, (out[start + good - 1] if start + good else z).copy()
            steps.inputs["z0"][:] = zs[m - 1]
        return n, out[n - 1].copy()

    def _chunks(self, taus: tuple[float, ...]
                ) -> list[tuple[int, int, FloatArray, FloatArray]]:
        """The calls of the compiled steps over ``taus``: (first interval, intervals, τ0, Δτ).

        Each call's τ0 and Δτ have :data:`CHUNK` entries, the last call's padded with steps
        of zero length at τ = 1; kept per output grid.
        """
        out = self._grids.get(taus)
        if out is None:
            edges = np.concatenate([[0.0], taus])
            out = []
            for start in range(0, len(taus), CHUNK):
                m = min(CHUNK, len(taus) - start)
                tau0 = np.full(CHUNK, edges[start + m])
                dtau = np.zeros(CHUNK)
                tau0[:m] = edges[start:start + m]
                dtau[:m] = np.diff(edges[start:start + m + 1])
                out.append((start, m, tau0, dtau))
            self._grids[taus] = out
        return out

    def vo_rate(self, x: FloatArray, u: FloatArray, d: FloatArray) -> FloatArray:
        """The plant's dV_b/dt at states ``x`` (nx × m), inputs ``u`` and loads ``d``.

        ``u`` is nu × m, ``d`` nd × m, one column a point; the result has shape (n_b, m), or
        (m,) for one bus.
        """
        m = x.shape[1]
        capacity = max(64, 1 << (m - 1).bit_length())  # one mapped function per power of two
        f = self._rates.get(capacity)
        if f is None:
            f = self._rates[capacity] = BufferedFunction(self._vo_rate.map(capacity))
            f.inputs["i0"][:] = 1.0  # the columns beyond m: any state with Vo ≠ 0
        f.inputs["i0"][:x.size] = x.reshape(-1, order="F")
        f.inputs["i1"][:u.size] = u.reshape(-1, order="F")
        f.inputs["i2"][:d.size] = d.reshape(-1, order="F")
        f()
        nb = self._vo_rate.size1_out(0)
        out = f.outputs["o0"][:nb * m].reshape(m, nb).T.copy()
        return out.reshape(-1) if nb == 1 else out
