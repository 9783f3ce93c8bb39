"""The estimator's model: the controller's Radau interval map, its loads augmented.

**Interval map.** The map the NMPC predicts with (:mod:`shipgrid.controllers.collocation`):
Radau IIA collocation over one t_s, in its condensed form. The electrical states at the
collocation points are affine in the load currents w there, Z = Z_x x + Z_u u + Z_w w + z_0,
and w solves the n_points·n_b equations w ⊙ V(x, u, w) = P (V the bus voltages among Z, P
each bus's load power at every point). Here w is found by :data:`FIXED_POINT_STEPS` steps
of the fixed-point iteration from w⁰ = P / V_b(x),

    w ← P ⊘ V(x, u, w),

a contraction of rate ρ(diag(w ⊘ V²) ∂V/∂w) (0.015 on the paper's ship, 0.011 on the
two-zone one at their t = 0 loads: each step gains nearly two digits), written out
symbolically, so that the map, x⁺ = F(x, u, d) (the element's end state; a
state of charge by the Radau quadrature of its rate, SOC⁺ = SOC + h Σ_r b_r ṠOC_r), and its
Jacobians are explicit CasADi expressions, differentiated exactly and compiled.

**Augmented model** (offset-free MPC, Pannocchia & Rawlings 2003). The state z = [x; p; b]
adds one disturbance per bus, p_b, a load power (W) added to the bus's constant-power load,
and one output disturbance b_j on every measured signal j that is not a bus voltage (a
bias of its measurement, in its unit), all random walks::

    x_{k+1} = F(x_k, u_k, d_k + E p_k),   p_{k+1} = p_k,   b_{k+1} = b_k,
    y_k = H x_k + G b_k,

d_k the forecast load of the interval, E the columns of the buses' P_CPL, H the measured
rows of the state, G the measured signals with a bias. With every bus voltage measured the
disturbances are as many as the measured signals, n_d = n_y, the condition of Pannocchia
and Rawlings under which a filter in steady state leaves no innovation: the model then
reproduces the measured Vo, and a controller that brings its model's Vo to V_ref brings
the plant's there, whatever the model's R, L and C. The load disturbance alone (n_d = n_b)
does not suffice once currents are measured too: a model error in R moves every unit's
current, which one load per bus cannot fit, and the filter trades a Vo error against the
current errors (5–6 V on the paper's ship with a 10 % model error). The biases take the
currents' mismatch; the dynamics, and so the NMPC, need no disturbance but the loads.

**Noise** (:func:`covariances`, :func:`prior_variances`): z_{k+1} = f(z_k, u_k, d_k) + w_k,
y_k = H_z z_k + v_k, w ~ N(0, Q), v ~ N(0, R), both diagonal, from ``[estimation]``; the
prior z_0 = [x_0; 0; 0], P_0 = diag(Q_x, (s_d/10)²) (s_d the disturbances' scales).

**What the topology holds** (:attr:`AugmentedModel.known`). After a trip or a breaker the
model holds some states at zero, as the plant does from the event on
(:meth:`~shipgrid.plant.model.GridModel.dead_state`): a dead bus's voltage, an open or dead
line's current, a disconnected unit's current; and a dead bus's load disturbance acts on
nothing (its loads are shed). These are known: their estimate is 0, their variance 0, their
process noise :data:`KNOWN_FRACTION` of their own (not 0, so that the MHE's states scaled
by √q stay finite), and the detectability test leaves them out. A disconnected storage
unit's own state — a supercapacitor's V_C, a battery's SOC — is *frozen*
(:attr:`AugmentedModel.frozen`): constant from the event on, at a value the estimator had
before it, and acting on nothing. It keeps its estimate and variance, gets the known states'
process noise (it does not wander), and the detectability test leaves it out too: no signal
sees it, and nothing it could get wrong reaches the controller, whose model has the unit
disconnected as well.

**Detectability** (PBH test): (A, H_z) of the linearisation at the operating point is
detectable iff rank [λI − A; H_z] = n_z at every eigenvalue λ of A with |λ| ≥ 1 (in
states scaled to their magnitudes: V_ref, the currents of the buses' load at V_ref, the
loads), the known and frozen states left out. The disturbances' λ = 1 make the test bite: a
disturbance whose effect no measured signal sees is undetectable; so is an island whose
signals are none of those measured (a ship split where only one side is measured).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ..arrays import FloatArray
from ..controllers.collocation import RadauCollocation
from ..plant.model import GridModel
from .settings import EstimationSettings

FIXED_POINT_STEPS = 6
"""Fixed-point steps on the load currents: from w⁰ = P/V_b(x), ~1e-2 off (the change of V
over t_s), six steps of rate ≤ 0.03 (twice the paper's load) reach round-off."""

MARGINAL = 1.0 - 1e-6
"""Eigenvalues of A with a modulus at least this are not asymptotically stable (the
disturbances' random walk has λ = 1 exactly)."""

RANK_TOLERANCE = 1e-9
"""A singular value of the scaled PBH matrix below this fraction of its largest is zero."""

SOC_PROCESS_STD = 1e-6
"""Process noise per sample on a state of charge (fraction): its model is exact but for the
converters' losses."""

PRIOR_FRACTION = 0.1
"""The prior standard deviation of every disturbance: this fraction of its scale (the load
at t = 0, the current it draws at V_ref, V_ref; :meth:`AugmentedModel.scales`): a model
error of 10 % shows as about that much."""

KNOWN_FRACTION = 1e-6
"""The process noise (standard deviation) of a state the topology holds at zero
(:attr:`AugmentedModel.known`), as a fraction of what its kind has otherwise."""


def interval_map(model: GridModel, t_s: float, elements: int, degree: int) -> ca.Function:
    """F(x, u, d) → x⁺: the Radau interval map of the module, explicit in x, u, d.

    Parameters
    ----------
    model
        The controller's model.
    t_s
        The sampling interval (s).
    elements, degree
        Radau elements per interval and collocation points per element (the NMPC's
        ``nmpc.elements``, ``nmpc.degree``).
    """
    col = RadauCollocation(model, t_s, elements, degree)
    maps, n_e = col.condensed, model.n_electrical
    x, u, d = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("d", model.nd)
    xe = x[:n_e]
    power = ca.repmat(model.bus_power(d), col.n_points, 1)
    w = power / ca.repmat(model.bus_voltages(x), col.n_points, 1)
    for _ in range(FIXED_POINT_STEPS):
        w = power / maps.vo(xe, u, w)
    parts = [maps.end(xe, u, w)]
    if model.soc_units:
        points = maps.points(xe, u, w)
        h = t_s / elements
        rate = sum(col.weights[r] * model.soc_rate(points[:, e * degree + r])
                   for e in range(elements) for r in range(degree))
        parts.append(x[n_e:] + h * rate)
    return ca.Function("F", [x, u, d], [ca.vertcat(*parts)], ["x", "u", "d"], ["x_next"])


@dataclass(frozen=True)
class AugmentedModel:
    """The controller's model with one load disturbance per bus, measured at ``rows``.

    Parameters
    ----------
    model
        The controller's model (its own R, L, C: a model error included).
    t_s
        The sampling interval (s).
    rows
        The measured states' indices.
    elements, degree
        The Radau discretisation (the NMPC's).
    """

    model: GridModel
    t_s: float
    rows: tuple[int, ...]
    elements: int = 2
    degree: int = 3

    @property
    def nx(self) -> int:
        """States of the plant model."""
        return self.model.nx

    @cached_property
    def biased(self) -> tuple[int, ...]:
        """The positions in y of the measured signals with a bias: all but the bus voltages."""
        buses = range(self.model.nx)[self.model.bus_slice]
        return tuple(j for j, r in enumerate(self.rows) if r not in buses)

    @property
    def nz(self) -> int:
        """Augmented states: nx + n_b + the biases."""
        return self.model.nx + self.model.n_buses + len(self.biased)

    @property
    def ny(self) -> int:
        """Measured signals."""
        return len(self.rows)

    @cached_property
    def names(self) -> tuple[str, ...]:
        """The augmented state's names: the model's, ``P_<bus>``, ``bias of <signal>``.

        ``P_load`` is the disturbance of the single bus.
        """
        names = self.model.state_names
        buses = (("P_load",) if not self.model.grid.is_network
                 else tuple(f"P_{b}" for b in self.model.grid.bus_names))
        return (*names, *buses, *(f"bias of {names[self.rows[j]]}" for j in self.biased))

    @cached_property
    def known(self) -> tuple[int, ...]:
        """The augmented states the topology holds at zero (module docstring), in order.

        The states :meth:`~shipgrid.plant.model.GridModel.dead_state` zeroes (a dead bus's
        voltage, an open or dead line's current, a disconnected unit's current) and the
        load disturbance of every dead bus.
        """
        m = self.model
        held = np.flatnonzero(m.dead_state(np.ones(m.nx)) == 0.0)
        dead = self.nx + np.flatnonzero(m.bus_live == 0.0)
        return tuple(int(i) for i in np.r_[held, dead])

    @cached_property
    def frozen(self) -> tuple[int, ...]:
        """The states a unit's disconnection freezes (module docstring), in order.

        The V_C of a supercapacitor and the SOC of a battery whose current the topology
        holds at zero (a tripped unit, or one on a dead bus): dV_C/dt = 0, dSOC/dt = 0, and
        they act on no other state and no signal.
        """
        m = self.model
        names = m.state_names
        out = []
        for unit, on in zip(m.grid.ordered_units, m.unit_live, strict=True):
            if on:
                continue
            for name in (f"Vc_{unit.name}", f"SOC_{unit.name}"):
                if name in names:
                    out.append(names.index(name))
        return tuple(sorted(out))

    @cached_property
    def disturbance_map(self) -> FloatArray:
        """E (nd × n_b): p_b adds to the P_CPL column of bus b."""
        e = np.zeros((self.model.nd, self.model.n_buses))
        e[2 * np.arange(self.model.n_buses), np.arange(self.model.n_buses)] = 1.0
        return e

    @cached_property
    def output_map(self) -> FloatArray:
        """H_z = [H, 0, G] (ny × nz): the measured rows of x, plus their biases."""
        h = np.zeros((self.ny, self.nz))
        h[np.arange(self.ny), list(self.rows)] = 1.0
        first = self.nx + self.model.n_buses
        h[list(self.biased), first + np.arange(len(self.biased))] = 1.0
        return h

    @cached_property
    def interval(self) -> ca.Function:
        """F(x, u, d) → x⁺ (:func:`interval_map`)."""
        return interval_map(self.model, self.t_s, self.elements, self.degree)

    @cached_property
    def transition(self) -> ca.Function:
        """f(z, u, d) → (z⁺, A = ∂z⁺/∂z) of the augmented model, d the forecast load."""
        z, u, d = ca.SX.sym("z", self.nz), ca.SX.sym("u", self.model.nu), \
            ca.SX.sym("d", self.model.nd)
        nb = self.model.n_buses
        x, p = z[:self.nx], z[self.nx:self.nx + nb]
        z_next = ca.vertcat(self.interval(x, u, d + ca.DM(self.disturbance_map) @ p),
                            z[self.nx:])
        return ca.Function("f", [z, u, d], [z_next, ca.jacobian(z_next, z)],
                           ["z", "u", "d"], ["z_next", "A"])

    def scales(self, d: FloatArray) -> FloatArray:
        """Each augmented state's magnitude: V_ref, the current the load draws at V_ref, P.

        A state of charge counts as 1; ``d`` the loads at the operating point (the current
        and power scales are at least 1 A and 1 kW).
        """
        m = self.model
        power = max(float(np.sum(d)), 1e3)
        s = np.full(self.nz, max(power / m.grid.V_ref, 1.0))
        s[m.bus_slice] = m.grid.V_ref
        s[m.vc_slice] = m.grid.V_ref
        s[m.soc_slice] = 1.0
        s[self.nx:self.nx + m.n_buses] = power
        s[self.nx + m.n_buses:] = s[[self.rows[j] for j in self.biased]]
        return s

    def undetectable(self, x: FloatArray, u: FloatArray, d: FloatArray) -> str | None:
        """The name of the state or disturbance that makes the augmented system undetectable.

        At the operating point (x, u, d), with the disturbances at zero, the :attr:`known`
        and :attr:`frozen` states left out: for every eigenvalue λ of A with
        |λ| ≥ :data:`MARGINAL`, the PBH matrix [λI − A; H_z] in scaled states; if one loses
        rank, the augmented state with the largest entry of its null vector (the mode no
        measured signal sees). None if the system is detectable.
        """
        z = np.concatenate([x, np.zeros(self.nz - self.nx)])
        keep = np.setdiff1d(np.arange(self.nz), (*self.known, *self.frozen))
        s = self.scales(d)[keep]
        a = np.asarray(self.transition(z, u, d)[1])[np.ix_(keep, keep)]
        a_s = a * s[None, :] / s[:, None]
        h = self.output_map[:, keep]
        for lam, _ in zip(*np.linalg.eig(a_s), strict=True):
            if abs(lam) < MARGINAL:
                continue
            pbh = np.vstack([lam * np.eye(keep.size) - a_s, h.astype(complex)])
            _, sv, vh = np.linalg.svd(pbh)
            if sv[-1] < RANK_TOLERANCE * sv[0]:
                return self.names[int(keep[np.argmax(np.abs(vh[-1]))])]
        return None


def covariances(aug: AugmentedModel, settings: EstimationSettings
                ) -> tuple[FloatArray, FloatArray]:
    """(diag Q, diag R): the process noise of z and the measurement noise of y.

    Q: ``q_V``², ``q_A``² on the voltage and current states, :data:`SOC_PROCESS_STD`² on a
    state of charge, ``q_load``² on a load disturbance, ``q_bias_V``², ``q_bias_A``² on a
    bias (by its signal's kind); a :attr:`~AugmentedModel.known` or
    :attr:`~AugmentedModel.frozen` state's times :data:`KNOWN_FRACTION`². R: ``std_V``²,
    ``std_A``², ``std_soc``² by the signal's kind.
    """
    m = aug.model
    q = np.full(aug.nz, settings.q_A ** 2)
    q[m.bus_slice] = q[m.vc_slice] = settings.q_V ** 2
    q[m.soc_slice] = SOC_PROCESS_STD ** 2
    q[aug.nx:aug.nx + m.n_buses] = settings.q_load ** 2
    q_bias = np.full(aug.nx, settings.q_bias_A ** 2)
    q_bias[m.bus_slice] = q_bias[m.vc_slice] = settings.q_bias_V ** 2
    q_bias[m.soc_slice] = SOC_PROCESS_STD ** 2
    q[aug.nx + m.n_buses:] = q_bias[[aug.rows[j] for j in aug.biased]]
    q[[*aug.known, *aug.frozen]] *= KNOWN_FRACTION ** 2
    r_all = np.full(aug.nx, settings.std_A ** 2)
    r_all[m.bus_slice] = r_all[m.vc_slice] = settings.std_V ** 2
    r_all[m.soc_slice] = settings.std_soc ** 2
    return q, r_all[list(aug.rows)]


def prior_variances(aug: AugmentedModel, settings: EstimationSettings, d0: FloatArray
                    ) -> FloatArray:
    """The prior variances diag P_0 of the filter, the disturbances' from the loads ``d0``.

    The states': their process noise per sample; the disturbances': (:data:`PRIOR_FRACTION`
    × their scale)² (:meth:`~AugmentedModel.scales` at ``d0``); the
    :attr:`~AugmentedModel.known` ones': their process noise.
    """
    prior, _ = covariances(aug, settings)
    free = np.setdiff1d(np.arange(aug.nx, aug.nz), aug.known)
    prior[free] = (PRIOR_FRACTION * aug.scales(d0)[free]) ** 2
    return prior
