"""The moving-horizon estimator (shipgrid.estimation.mhe) against independent references: a
Kalman filter written out in NumPy on a linear model (which the MHE with the EKF's arrival
cost reproduces exactly), a bound the EKF violates (against the window's problem solved
by IPOPT), and the offset of a model error in the
closed loop beside the EKF's and the run without an estimator."""

from __future__ import annotations

from dataclasses import replace
from functools import cached_property

import casadi as ca
import numpy as np
import pytest
from test_estimation import model_error_case

from shipgrid.errors import ConfigError
from shipgrid.estimation.build import make_observer, steady_offsets
from shipgrid.estimation.ekf import ExtendedKalmanFilter
from shipgrid.estimation.mhe import MovingHorizonEstimator, state_bounds
from shipgrid.estimation.model import PRIOR_FRACTION, AugmentedModel, covariances
from shipgrid.estimation.settings import EstimationSettings
from shipgrid.loop.measurement import MeasurementSettings
from shipgrid.plant.model import GridModel
from shipgrid.plant.paper import paper_grid, paper_limits_grid

T_S = 0.05
UNITS = ("Vo*", "I_SG*", "I_B*", "I_SC*")
D0 = np.array([18e6, 0.0])


class LinearModel(AugmentedModel):
    """The augmented model with its map replaced by its affine linearisation at (z̄, 0, d0)."""

    @cached_property
    def transition(self) -> ca.Function:
        nonlinear = AugmentedModel(self.model, self.t_s, self.rows).transition
        z_bar = np.r_[self.model.operating_point(D0), np.zeros(self.nz - self.nx)]
        z, u, d = (ca.SX.sym(n, k) for n, k in (("z", self.nz), ("u", self.model.nu),
                                                ("d", self.model.nd)))
        full = nonlinear(z, u, d)[0]
        jac = [ca.Function("j", [z, u, d], [ca.jacobian(full, v)])(z_bar, 0.0, D0)
               for v in (z, u, d)]
        f0 = nonlinear(z_bar, np.zeros(self.model.nu), D0)[0]
        lin = f0 + ca.DM(jac[0]) @ (z - z_bar) + ca.DM(jac[1]) @ u + ca.DM(jac[2]) @ (d - D0)
        return ca.Function("f", [z, u, d], [lin, ca.jacobian(lin, z)], ["z", "u", "d"],
                           ["z_next", "A"])


def _kalman(aug: AugmentedModel, settings: EstimationSettings, z0, ys, us, d):
    """The textbook Kalman filter (batch gain by a matrix inverse): z_{k|k} of every sample."""
    q, r = covariances(aug, settings)
    p = np.diag(np.r_[q[:aug.nx], (PRIOR_FRACTION * aug.scales(D0)[aug.nx:]) ** 2])
    h, z, out = aug.output_map, np.array(z0, float), []
    for k, y in enumerate(ys):
        if k:
            f, a = (np.asarray(v) for v in aug.transition(z, us[k - 1], d))
            z, p = f.ravel(), a @ p @ a.T + np.diag(q)
        gain = p @ h.T @ np.linalg.inv(h @ p @ h.T + np.diag(r))
        z, p = z + gain @ (y - h @ z), (np.eye(aug.nz) - gain @ h) @ p
        out.append(z.copy())
    return np.array(out)


def _paper():
    model = GridModel(paper_grid())
    rows = MeasurementSettings(signals=UNITS).rows(model.state_names)
    return model, model.operating_point(D0), rows


def test_on_a_linear_model_the_mhe_is_the_kalman_filter() -> None:
    """On the affine linearisation of the paper's augmented model, inputs moving and the
    measurements noisy (no bound near), the MHE (N = 10) with the EKF's arrival cost returns
    the Kalman filter's z_{k|k} at every sample after the window fills: to 1e-6 of every
    state's process noise per sample (1e-7 V, 1e-5 A, 0.2 W), the filter written out here
    with its gain by a matrix inverse; before, it is the EKF's, also the filter's."""
    model, x0, rows = _paper()
    settings = EstimationSettings(estimator="mhe")
    aug = LinearModel(model, T_S, rows)
    mhe = MovingHorizonEstimator(aug, settings, x0, D0, compiled=False)
    rng = np.random.default_rng(3)
    z0 = np.r_[x0, np.zeros(aug.nz - aug.nx)]
    us = [np.full(model.nu, 20.0 * np.sin(k / 4.0)) for k in range(40)]
    ys = [x0[list(rows)] + rng.normal(0.0, 1.0, aug.ny) + (3.0 if k > 15 else 0.0)
          for k in range(40)]
    for y, u in zip(ys, us, strict=True):
        mhe.estimate(y, np.tile(D0, (5, 1)))
        mhe.applied(u)
    kf = _kalman(aug, settings, z0, ys, us, D0)[:, :aug.nx]
    sigma = np.sqrt(covariances(aug, settings)[0])[:aug.nx]
    err = np.abs(np.array(mhe.states) - kf) / sigma
    assert mhe.failures == 0
    assert err.max() < 1e-6, err.max()


def _window_nlp(aug: AugmentedModel, settings: EstimationSettings, prior, ys, us, ds, lo, hi):
    """The MHE's problem (module docstring of shipgrid.estimation.mhe) over one window, its
    nonlinear model exact, solved to convergence by IPOPT: z_{k−N} … z_k."""
    q, r = covariances(aug, settings)
    n, nz = len(ys), aug.nz
    z = ca.MX.sym("z", nz, n + 1)
    sigma = np.sqrt(q)
    p_inv = np.linalg.inv(prior[1] / np.outer(sigma, sigma))
    e0 = (z[:, 0] - prior[0]) / sigma
    cost = ca.bilin(ca.DM(p_inv), e0, e0)
    for i in range(n):
        w = (z[:, i + 1] - aug.transition(z[:, i], us[i], ds[i])[0]) / sigma
        v = ys[i] - ca.DM(aug.output_map) @ z[:, i + 1]
        cost += ca.sumsqr(w) + ca.sumsqr(v / np.sqrt(r))
    solver = ca.nlpsol("window", "ipopt", {"x": ca.vec(z), "f": cost},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.tol": 1e-12, "ipopt.bound_relax_factor": 0.0})
    guess = np.clip(np.tile(prior[0], (n + 1, 1)), lo, hi).ravel()
    out = solver(x0=guess, lbx=np.tile(lo, n + 1), ubx=np.tile(hi, n + 1))
    assert solver.stats()["success"]
    return np.asarray(out["x"]).reshape(n + 1, nz)


@pytest.mark.slow
def test_the_mhe_keeps_a_state_of_charge_the_ekf_drives_below_empty() -> None:
    """The limits grid, its battery Ba nearly empty (SOC 0.045 %, 1 MWh), discharging at
    its operating current (369 A, 3.0e-5 a sample by the model) by the current sensor, while
    the battery's own SOC reading stays at 0.045 % (a stale reading; the bus voltage and
    unit currents noisy, 1 V / 1 A). The EKF, which trusts its model's SOC (process noise
    1e-6 a sample) and puts the SOC reading's mismatch on its bias, integrates the current
    past empty: −5e-4 after 2 s. The MHE (N = 10) keeps every SOC ≥ 0, to 1e-9, at every
    sample; its last estimate is that of the same window's problem, the model nonlinear,
    solved to convergence by IPOPT (to 1e-2 of every state's process noise σ per sample
    after 30 samples of one Gauss–Newton step each: 1e-3 V, 0.1 A, 1e-8 in SOC; 3e-3
    measured)."""
    grid = paper_limits_grid()
    grid = replace(grid, units=tuple(replace(u, soc0=4.5e-4, soc_min=0.0)
                                     if u.name == "Ba" else u
                                     for u in grid.units))
    model = GridModel(grid)
    rows = MeasurementSettings(signals=(*UNITS, "SOC*")).rows(model.state_names)
    x0 = model.operating_point(D0)
    settings = EstimationSettings(estimator="mhe")
    aug = AugmentedModel(model, T_S, rows)
    mhe = MovingHorizonEstimator(aug, settings, x0, D0, compiled=False)
    ekf = ExtendedKalmanFilter(aug, settings, x0, D0, compiled=False)
    rng = np.random.default_rng(2)
    electrical = np.array(rows) < model.n_electrical
    ys, posteriors = [], []
    for _ in range(40):
        y = x0[list(rows)] + np.where(electrical, rng.normal(0.0, 1.0, aug.ny), 0.0)
        for est in (mhe, ekf):
            est.estimate(y, np.tile(D0, (5, 1)))
            est.applied(np.zeros(model.nu))
        ys.append(y)
        posteriors.append(ekf.posterior)
    soc = model.soc_slice
    assert np.array(ekf.states)[-1, soc][0] < -4e-4
    assert mhe.failures == 0
    assert np.array(mhe.states)[:, soc].min() >= -1e-9
    n = settings.horizon
    lo, hi = state_bounds(aug)
    window = _window_nlp(aug, settings, posteriors[-n - 1], ys[-n:],
                         [np.zeros(model.nu)] * n, [D0] * n, lo, hi)
    sigma = np.sqrt(covariances(aug, settings)[0])[:aug.nx]
    err = np.abs(mhe.states[-1] - window[-1, :aug.nx]) / sigma
    assert err.max() < 1e-2, err.max()


def test_the_mhe_keeps_a_bus_voltage_positive_where_its_sensor_reads_minus_8_kv() -> None:
    """A bus-voltage sensor that reads −8 kV from the 5th sample (its sign flipped and
    more), the filter trusting it (std_V = 0.01 V): the EKF's Vo follows it below 0; the
    MHE's, from the sample its window is full (the 11th; before, it is the EKF's), is at
    its bound 0.01 V_ref = 60 V exactly, its QP solved at every sample (by qrqp's
    active set where HPIPM stops)."""
    model, x0, rows = _paper()
    settings = EstimationSettings(estimator="mhe", std_V=0.01)
    aug = AugmentedModel(model, T_S, rows)
    mhe = MovingHorizonEstimator(aug, settings, x0, D0, compiled=False)
    ekf = ExtendedKalmanFilter(aug, settings, x0, D0, compiled=False)
    for k in range(20):
        y = x0[list(rows)].copy()
        if k >= 5:
            y[0] = -8000.0
        for est in (mhe, ekf):
            est.estimate(y, np.tile(D0, (5, 1)))
            est.applied(np.zeros(model.nu))
    vo_ekf, vo_mhe = np.array(ekf.states)[:, 0], np.array(mhe.states)[:, 0]
    n = settings.horizon
    assert vo_ekf[-1] < -7000.0, vo_ekf[-1]
    assert mhe.failures == 0
    np.testing.assert_array_equal(vo_mhe[:n], vo_ekf[:n])
    np.testing.assert_allclose(vo_mhe[n:], 0.01 * model.grid.V_ref, rtol=1e-12)


def test_make_observer_builds_the_mhe_and_refuses_bad_settings() -> None:
    model, x0, rows = _paper()
    obs = make_observer(EstimationSettings(estimator="mhe", horizon=4), model, T_S, rows, x0,
                        D0)
    assert isinstance(obs, MovingHorizonEstimator) and obs.name == "mhe"
    for bad in ({"horizon": 0}, {"horizon": 2.5}):
        with pytest.raises(ConfigError, match="estimation.horizon") as err:
            EstimationSettings(estimator="mhe", **bad)
        assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="estimation.q_V and estimation.q_A"):
        make_observer(EstimationSettings(estimator="mhe", q_V=0.0), model, T_S, rows, x0, D0)


@pytest.mark.slow
def test_the_mhe_removes_the_offset_of_a_model_error_like_the_ekf() -> None:
    """CS-I on a constant 18 MW load for 4 s, its model's R, L, C 10 % off, the bus voltage
    and unit currents measured without noise. Measured: without an estimator Vo settles
    4.10 V off V_ref (the mean of the run's second half); with the EKF 0.065 V, with the
    MHE 0.065 V (its window N = 10, its arrival cost the EKF's): both below 0.5 V, the MHE
    within 0.1 V of the EKF."""
    believed, plan, rows, run = model_error_case()
    grid = plan.grid
    estimators = [kind(AugmentedModel(believed, T_S, rows), EstimationSettings(estimator=name),
                       plan.x0, plan.profile.loads(0.0, grid), compiled=False)
                  for kind, name in ((ExtendedKalmanFilter, "ekf"),
                                     (MovingHorizonEstimator, "mhe"))]
    without = abs(steady_offsets(run(None), [])[0])
    ekf, mhe = (abs(steady_offsets(run(e), [])[0]) for e in estimators)
    print(f"offset without {without:.3f} V, EKF {ekf:.3f} V, MHE {mhe:.3f} V")
    assert without > 3.0
    assert ekf < 0.5 and mhe < 0.5
    assert abs(mhe - ekf) < 0.1
    assert estimators[1].failures == 0
    assert not estimators[1].innovation_test()["diverged"]
