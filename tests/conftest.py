"""Shared, package-independent references for the shipgrid tests.

Everything in this file is written from docs/model.md (§3, §6, §9.1) by hand:
the Table I numbers, the right-hand side of the §1 equations in plain NumPy, its Jacobian,
the analytic droop equilibrium, the §3 ``paper`` load profile, and a reference integrator
(SciPy Radau, rtol 1e-10, atol 1e-8) that restarts at every load breakpoint. None of it
calls shipgrid, so a test that compares shipgrid against it compares two independent
implementations of the same specification.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

# ---- docs/model.md §6.1, Table I, typed in by hand -----------------------------------------
PAPER_TABLE = {
    # name: (kind, R [Ω], L [H], C [F] or None, psi)
    "SGa": ("generator", 0.05, 0.001, None, 0.002),
    "SGb": ("generator", 0.10, 0.001, None, 0.002),
    "Ba": ("battery", 0.225, 0.0008, None, 0.005),
    "Bb": ("battery", 0.45, 0.0008, None, 0.005),
    "SCa": ("supercapacitor", 0.05, 0.0004, 5.0, 0.005),
    "SCb": ("supercapacitor", 0.05, 0.0004, 10.0, 0.005),
}
PAPER_C_EQ = 0.01
PAPER_V_REF = 6000.0

# ---- docs/model.md §9.1, the ``paper`` profile, typed in by hand ---------------------------
PAPER_BREAKPOINTS = (4.0, 6.0, 8.0, 12.0, 12.25, 12.5, 12.75, 13.0, 13.25, 13.5, 13.75, 16.0)
PAPER_TRAIN_STARTS = (12.0, 12.5, 13.0, 13.5)


def paper_cpl(t: float) -> float:
    """P_CPL of docs/model.md §9.1 (W), right-continuous."""
    if t < 8.0:
        return 18e6
    if t < 16.0:
        return 24e6
    return 20e6


def paper_ppl(t: float) -> float:
    """P_PPL of docs/model.md §9.1 (W), right-continuous."""
    if 4.0 <= t < 6.0:
        return 8e6
    if any(s <= t < s + 0.25 for s in PAPER_TRAIN_STARTS):
        return 8e6
    return 0.0


def paper_load(t: float) -> float:
    """P_CPL + P_PPL of docs/model.md §9.1 (W)."""
    return paper_cpl(t) + paper_ppl(t)


@dataclass
class SpecPlant:
    """The docs/model.md §3 equations in NumPy, for one set of unit parameters.

    State x = [Vo, I_r..., I_s..., Vc...]: resistive units first, then supercapacitor
    currents, then supercapacitor voltages (docs/model.md §4).
    """

    R_r: np.ndarray
    L_r: np.ndarray
    R_s: np.ndarray
    L_s: np.ndarray
    C_s: np.ndarray
    C_eq: float
    V_ref: float
    psi: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def nr(self) -> int:
        return len(self.R_r)

    @property
    def ns(self) -> int:
        return len(self.R_s)

    @property
    def nx(self) -> int:
        return 1 + self.nr + 2 * self.ns

    def split(self, x: np.ndarray):
        nr, ns = self.nr, self.ns
        return x[0], x[1:1 + nr], x[1 + nr:1 + nr + ns], x[1 + nr + ns:]

    def rhs(self, x: np.ndarray, u, load: float) -> np.ndarray:
        """dx/dt of docs/model.md §3 for inputs δV = u (V) and total load ``load`` (W)."""
        vo, i_r, i_s, vc = self.split(np.asarray(x, dtype=float))
        u = np.broadcast_to(np.asarray(u, dtype=float), (self.nr,))
        dvo = (np.sum(i_r) + np.sum(i_s) - load / vo) / self.C_eq
        di_r = (self.V_ref - self.R_r * i_r - vo + u) / self.L_r
        di_s = (self.V_ref - self.R_s * i_s - vc - vo) / self.L_s
        dvc = i_s / self.C_s
        return np.concatenate([[dvo], di_r, di_s, dvc])

    def jac(self, x: np.ndarray, load: float) -> np.ndarray:
        """Analytic ∂f/∂x of :meth:`rhs` (written from the same equations, for Radau)."""
        nr, ns = self.nr, self.ns
        vo = x[0]
        j = np.zeros((self.nx, self.nx))
        j[0, 0] = load / (self.C_eq * vo * vo)
        j[0, 1:1 + nr + ns] = 1.0 / self.C_eq
        for i in range(nr):
            j[1 + i, 0] = -1.0 / self.L_r[i]
            j[1 + i, 1 + i] = -self.R_r[i] / self.L_r[i]
        for k in range(ns):
            r = 1 + nr + k
            j[r, 0] = -1.0 / self.L_s[k]
            j[r, r] = -self.R_s[k] / self.L_s[k]
            j[r, 1 + nr + ns + k] = -1.0 / self.L_s[k]
            j[1 + nr + ns + k, r] = 1.0 / self.C_s[k]
        return j

    def affine_parts(self, u) -> tuple[np.ndarray, np.ndarray]:
        """(J0, b) with rhs(x, u, P) = J0·x + b − e_0·P/(C_eq Vo); J0 is :meth:`jac` at P = 0."""
        uu = np.broadcast_to(np.asarray(u, dtype=float), (self.nr,))
        b = np.zeros(self.nx)
        b[1:1 + self.nr] = (self.V_ref + uu) / self.L_r
        b[1 + self.nr:1 + self.nr + self.ns] = self.V_ref / self.L_s
        return self.jac(np.ones(self.nx), 0.0), b

    def fast_rhs(self, x: np.ndarray, parts: tuple[np.ndarray, np.ndarray],
                 load: float) -> np.ndarray:
        """:meth:`rhs` in the affine form of :meth:`affine_parts`, about ten times cheaper per
        call (which matters at rtol 1e-10); tests/test_model.py checks it equals :meth:`rhs`."""
        out = parts[0] @ x + parts[1]
        out[0] -= load / (self.C_eq * x[0])
        return out

    def equilibrium(self, load: float, dv=0.0) -> np.ndarray:
        """Droop steady state from the quadratic G Vo² − A Vo + P = 0 (upper root, np.roots)."""
        dv = np.broadcast_to(np.asarray(dv, dtype=float), (self.nr,))
        g = 1.0 / self.R_r
        big_g = g.sum()
        a = np.sum(g * (self.V_ref + dv))
        roots = np.roots([big_g, -a, load])
        real = roots[np.abs(roots.imag) < 1e-9 * abs(a / big_g)].real
        if real.size == 0:
            raise ValueError("no equilibrium")
        vo = real.max()
        x = np.zeros(self.nx)
        x[0] = vo
        x[1:1 + self.nr] = (self.V_ref + dv - vo) / self.R_r
        x[1 + self.nr + self.ns:] = self.V_ref - vo
        return x

    def integrate(self, x0: np.ndarray, load: Callable[[float], float],
                  edges: Sequence[float], t_out: Sequence[float], u=0.0,
                  method: str = "Radau",
                  ) -> tuple[np.ndarray, list[tuple[float, float, object]]]:
        """Radau (rtol 1e-10, atol 1e-8) from edges[0] to edges[-1], restarted at every edge.

        ``method="DOP853"`` uses SciPy's explicit 8th-order Runge–Kutta instead: the model's
        stiffness is mild (|λ| ≤ ~1000 s⁻¹), so it is stable at its own accuracy-limited steps
        and restarts much faster than Radau, which matters when replaying 400 held inputs.

        ``load(t)`` is right-continuous; inside a piece [a, b] it is evaluated at
        t clamped to [a, b − 1e-9 (b − a)], so the solver never sees the value that starts at
        b. Returns the states at ``t_out`` and the per-piece dense solutions.
        """
        edges = sorted(set(float(e) for e in edges))
        t_out = np.asarray(t_out, dtype=float)
        out = np.full((len(t_out), self.nx), np.nan)
        pieces = []
        x = np.asarray(x0, dtype=float)
        parts = self.affine_parts(u)
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            hi = b - 1e-9 * (b - a)

            def p_of(t, a=a, hi=hi):
                return load(min(max(t, a), hi))

            extra = {} if method == "DOP853" else {
                "jac": lambda t, y, p_of=p_of: self.jac(y, p_of(t))}
            sol = solve_ivp(lambda t, y, p_of=p_of: self.fast_rhs(y, parts, p_of(t)), (a, b), x,
                            method=method, rtol=1e-10, atol=1e-8, dense_output=True, **extra)
            assert sol.success, sol.message
            pieces.append((a, b, sol.sol))
            tol = 1e-9 * max(1.0, abs(b))
            for i, t in enumerate(t_out):
                if abs(t - a) <= tol:
                    out[i] = x
                elif abs(t - b) <= tol:
                    out[i] = sol.y[:, -1]
                elif a < t < b:
                    out[i] = sol.sol(t)
            x = sol.y[:, -1]
        return out, pieces


def evaluate_pieces(pieces, times) -> np.ndarray:
    """States at ``times`` from the dense per-piece solutions of :meth:`SpecPlant.integrate`
    (the state is continuous, so a time on a piece edge may use either piece)."""
    out = []
    for t in times:
        for a, b, sol in pieces:
            if a <= t <= b:
                out.append(sol(t))
                break
        else:
            raise ValueError(f"t = {t} outside the integrated span")
    return np.array(out)


def make_plant(table: dict, C_eq: float, V_ref: float) -> SpecPlant:
    """SpecPlant from a {name: (kind, R, L, C, psi)} table (any order of kinds)."""
    res = [v for v in table.values() if v[0] != "supercapacitor"]
    sc = [v for v in table.values() if v[0] == "supercapacitor"]
    return SpecPlant(
        R_r=np.array([v[1] for v in res]), L_r=np.array([v[2] for v in res]),
        R_s=np.array([v[1] for v in sc]), L_s=np.array([v[2] for v in sc]),
        C_s=np.array([v[3] for v in sc], dtype=float), C_eq=C_eq, V_ref=V_ref,
        psi=np.array([v[4] for v in res] + [v[4] for v in sc]),
    )


PAPER_PLANT = make_plant(PAPER_TABLE, PAPER_C_EQ, PAPER_V_REF)


@pytest.fixture(scope="session")
def spec():
    """The hand-written references of docs/model.md, as one namespace."""
    return SimpleNamespace(
        table=PAPER_TABLE, C_eq=PAPER_C_EQ, V_ref=PAPER_V_REF, plant=PAPER_PLANT,
        make_plant=make_plant, SpecPlant=SpecPlant, evaluate_pieces=evaluate_pieces,
        breakpoints=PAPER_BREAKPOINTS, cpl=paper_cpl, ppl=paper_ppl, load=paper_load,
    )


# ---- the paper run under primary control, shared by test_simulate and test_metrics --------
@pytest.fixture(scope="session")
def paper_primary_run():
    """shipgrid's primary-control run of the paper profile (T_f = 20 s, t_s = 0.05 s)."""
    from shipgrid.controllers import PrimaryControl
    from shipgrid.plant.paper import paper_grid
    from shipgrid.plant.profiles import paper_profile
    from shipgrid.simulate import simulate

    return simulate(paper_grid(), PrimaryControl(4), paper_profile(), t_final=20.0, t_s=0.05)


@pytest.fixture(scope="session")
def paper_reference():
    """Independent Radau integration of the paper profile under droop (δV = 0).

    Returns (t_samples, X_samples, pieces): the states at t_k = k·0.05 s, k = 0..400, and the
    per-piece dense solutions.
    """
    t = np.arange(401) * 0.05
    x0 = PAPER_PLANT.equilibrium(paper_load(0.0))
    edges = (0.0, *PAPER_BREAKPOINTS, 20.0)
    xs, pieces = PAPER_PLANT.integrate(x0, paper_load, edges, t)
    return t, xs, pieces
