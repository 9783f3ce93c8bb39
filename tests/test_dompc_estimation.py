"""do-mpc's estimators on shipgrid's augmented model (shipgrid.bench.dompc_estimation): the
model do-mpc receives against the augmented model written out here, and do-mpc's MHE and EKF
against the truth and shipgrid's MHE on the same noisy measurements."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from shipgrid.estimation.mhe import MovingHorizonEstimator
from shipgrid.estimation.model import AugmentedModel
from shipgrid.estimation.settings import EstimationSettings
from shipgrid.loop.measurement import MeasurementSettings
from shipgrid.plant.model import GridModel
from shipgrid.plant.paper import paper_grid

# every test here imports do-mpc, which takes seconds (in the test, not at collection):
# the slow lane's
pytestmark = pytest.mark.slow

T_S = 0.05
D0 = np.array([18e6, 0.0])
UNITS = ("Vo*", "I_SG*", "I_B*", "I_SC*")


def _aug() -> tuple[GridModel, AugmentedModel, np.ndarray]:
    model = GridModel(paper_grid())
    rows = MeasurementSettings(signals=UNITS).rows(model.state_names)
    return model, AugmentedModel(model, T_S, rows), model.operating_point(D0)


def test_dompc_receives_the_augmented_model() -> None:
    """At a point off the operating point, disturbances non-zero: do-mpc's right-hand side
    is ẋ = f(x, u, d + E p), ṗ = ḃ = 0 and its measurement [H x + G b; u] (the MHE's
    inputs measured), to round-off."""
    pytest.importorskip("do_mpc")
    from shipgrid.bench.dompc_estimation import augmented_model

    model, aug, x0 = _aug()
    rng = np.random.default_rng(0)
    z = np.r_[x0 * (1 + 0.01 * rng.standard_normal(model.nx)),
              rng.normal(0.0, 1e5, model.n_buses), rng.normal(0.0, 5.0, len(aug.biased))]
    u, d = rng.normal(0.0, 30.0, model.nu), D0 * 1.1
    dm = augmented_model(aug, "mhe")
    rhs = np.asarray(dm._rhs_fun(z, u, [], d, [], np.zeros(aug.nz))).ravel()
    load = d + aug.disturbance_map @ z[aug.nx:aug.nx + model.n_buses]
    expected = np.r_[np.asarray(model.rhs(ca.DM(z[:aug.nx]), ca.DM(u), ca.DM(load))).ravel(),
                     np.zeros(aug.nz - aug.nx)]
    np.testing.assert_allclose(rhs, expected, rtol=1e-12, atol=1e-9)
    y = np.asarray(dm._meas_fun(z, u, [], d, [], np.zeros(aug.ny))).ravel()
    np.testing.assert_allclose(y, np.r_[aug.output_map @ z, u], rtol=1e-12)


@pytest.mark.parametrize("kind", ["mhe", "ekf"])
def test_dompcs_estimators_track_the_truth_beside_ours(kind: str) -> None:
    """The paper's ship held at its operating point (the truth), noise 1 V / 1 A, 20
    samples: from the 5th sample on, do-mpc's estimate of Vo is within 1.5 V of the truth
    and of shipgrid's MHE (N = 5), of every unit current within 15 A (measured: ≤ 0.92 V,
    ≤ 10.8 A from the truth, ≤ 0.75 V, ≤ 4.8 A from ours; the formulations differ, module
    docstring of shipgrid.bench.dompc_estimation)."""
    pytest.importorskip("do_mpc")
    from shipgrid.bench.dompc_estimation import DoMPCEstimator

    model, aug, x0 = _aug()
    settings = EstimationSettings(estimator="mhe", horizon=5)
    theirs = DoMPCEstimator(aug, settings, x0, D0, kind)
    ours = MovingHorizonEstimator(aug, settings, x0, D0, compiled=False)
    rng = np.random.default_rng(1)
    for _ in range(20):
        y = x0[list(aug.rows)] + rng.normal(0.0, 1.0, aug.ny)
        for est in (theirs, ours):
            est.estimate(y, np.tile(D0, (5, 1)))
            est.applied(np.zeros(model.nu))
    tol = np.r_[1.5, np.full(model.n_electrical - 3, 15.0)]
    est, mine = np.array(theirs.states)[5:], np.array(ours.states)[5:]
    cols = slice(0, model.n_electrical - 2)  # Vo and the unit currents
    assert theirs.failures == 0 and theirs.name == f"do-mpc-{kind}"
    assert (np.abs(est[:, cols] - x0[cols]) <= tol).all()
    assert (np.abs(est[:, cols] - mine[:, cols]) <= tol).all()
