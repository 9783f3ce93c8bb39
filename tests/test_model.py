"""The MVDC model (docs/model.md §3) against hand-written references.

References used here: the docs/model.md §3 equations in NumPy (tests/conftest.py, ``spec.plant``),
a finite-difference Jacobian of that NumPy right-hand side, bus equilibria found with
scipy.optimize.brentq on the unreduced sum Σ_i (V_ref + δV_i − Vo)·Vo/R_i = P, and the
numbers docs/model.md §7 quotes. Nothing here is derived from shipgrid.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq, linear_sum_assignment

from shipgrid.errors import ConfigError, ShipgridError, VoltageCollapseError
from shipgrid.plant.grid import Grid, Unit, UnitKind
from shipgrid.plant.model import GridModel
from shipgrid.plant.paper import paper_grid

V_REF = 6000.0
R_RES = np.array([0.05, 0.10, 0.225, 0.45])  # SGa, SGb, Ba, Bb (docs/model.md §6.1)
R_TH = 1.0 / np.sum(1.0 / R_RES)


@pytest.fixture(scope="module")
def model():
    return GridModel(paper_grid())


def bus_voltage_by_brentq(load, dv=0.0):
    """Upper root of Σ_i (V_ref + δV_i − Vo)·Vo/R_i = P, bracketed on [A/(2G), V_ref + max δV].

    The left side is a downward parabola in Vo whose vertex is at Vo* = A/(2G); the stable
    (upper) root lies between Vo* and the open-circuit voltage.
    """
    dv = np.broadcast_to(np.asarray(dv, float), (4,))

    def residual(vo):
        return float(np.sum((V_REF + dv - vo) * vo / R_RES)) - load

    g = 1.0 / R_RES
    vertex = np.sum(g * (V_REF + dv)) / (2 * np.sum(g))
    return brentq(residual, vertex, V_REF + dv.max() + 1.0, xtol=1e-10, rtol=1e-15,
                  maxiter=500)


# ---- steady state --------------------------------------------------------------------------
@pytest.mark.parametrize("load", [10e6, 20e6, 30e6])
def test_equilibrium_matches_hand_solution(model, load):
    vo = bus_voltage_by_brentq(load)
    x = model.equilibrium(load)
    assert x.shape == (9,)
    # Requirement from docs/model.md: Vo to 1e-9 relative (brentq is converged to 1e-10 V).
    assert x[0] == pytest.approx(vo, rel=1e-9)
    # Currents I_i = (V_ref − Vo)/R_i. A Vo error of 1e-9·V_ref = 6e-6 V moves I_SGa by
    # 6e-6/0.05 = 1.2e-4 A, so that is the tolerance implied by the Vo bound.
    np.testing.assert_allclose(x[1:5], (V_REF - vo) / R_RES, rtol=0, atol=1.2e-4)
    # SC currents are zero and V_Cj = V_ref − Vo (docs/model.md §7 steady state).
    assert np.all(x[5:7] == 0.0)
    np.testing.assert_allclose(x[7:9], V_REF - vo, rtol=0, atol=1e-9 * V_REF)


@pytest.mark.parametrize("load", [10e6, 20e6, 30e6])
def test_sharing_in_proportion_to_conductance(model, load):
    x = model.equilibrium(load)
    i = x[1:5]
    # R ratios are exactly 2 (0.1 = 2·0.05, 0.45 = 2·0.225 in binary too); 1e-12 covers the
    # rounding of two divisions.
    assert i[0] / i[1] == pytest.approx(2.0, rel=1e-12)
    assert i[2] / i[3] == pytest.approx(2.0, rel=1e-12)
    shares = i / i.sum()
    # Hand fractions: g = (20, 10, 40/9, 20/9) S, Σg = 110/3 S -> 6/11, 3/11, 4/33, 2/33.
    np.testing.assert_allclose(shares, [6 / 11, 3 / 11, 4 / 33, 2 / 33], rtol=1e-12)
    # The rounded percentages docs/model.md §7 quotes.
    assert list(np.round(100 * shares, 1)) == [54.5, 27.3, 12.1, 6.1]
    # Power balance of the steady state: Vo·ΣI = P (1e-12 relative: rounding only).
    assert x[0] * i.sum() == pytest.approx(load, rel=1e-12)


def test_spec_fact_20mw_bus_sag(model):
    sag = V_REF - model.equilibrium(20e6)[0]
    # docs/model.md §7: "92.3 V (1.54 %) below" — compared at the precision it quotes.
    assert round(sag) == 92
    assert round(100 * sag / V_REF, 2) == 1.54


def test_spec_fact_thevenin_resistance(model):
    assert round(model.grid.thevenin_resistance, 4) == 0.0273
    # Exact value 3/110 Ω by hand; 1e-12 for summation rounding.
    assert model.grid.thevenin_resistance == pytest.approx(3 / 110, rel=1e-12)


@pytest.mark.parametrize("load", [10e6, 20e6, 30e6])
def test_equilibrium_is_a_zero_of_the_spec_rhs(model, spec, load):
    x = model.equilibrium(load)
    u, d = np.zeros(4), np.array([load, 0.0])
    for f in (spec.plant.rhs(x, 0.0, load), model.evaluate(x, u, d)):
        # Residuals in natural units: L·dI/dt in V, C·dV/dt in A. The terms are ~6000 V and
        # ~3000 A; 1e-9 of those is ~1e5 times the rounding error of the sums.
        np.testing.assert_allclose(f[1:7] * np.r_[spec.plant.L_r, spec.plant.L_s], 0,
                                   atol=1e-9 * V_REF)
        assert abs(f[0] * spec.C_eq) <= 1e-9 * (load / x[0])
        np.testing.assert_allclose(f[7:9] * spec.plant.C_s, 0, atol=1e-9)


def test_common_dv_restores_v_ref(model):
    load = 20e6
    dv = load * R_TH / V_REF  # 90.909 V: each unit then drops R_i·I_i = δV
    x = model.equilibrium(load, dv)
    # With this δV the bus quadratic has roots V_ref and δV exactly; 1e-12 is rounding.
    assert x[0] == pytest.approx(V_REF, rel=1e-12)
    # R_i·I_i = V_ref + δV − Vo = δV up to the 1e-12 error of Vo (6e-9 V on 91 V): 1e-9.
    np.testing.assert_allclose(R_RES * x[1:5], dv, rtol=1e-9)
    assert x[0] == pytest.approx(bus_voltage_by_brentq(load, dv), rel=1e-9)


def test_spec_fact_restoration_limit_33mw(model):
    # docs/model.md §7: a common δV ≤ 150 V restores V_ref up to ≈ 33 MW: P = 150·V_ref/R_th.
    p_lim = 150.0 * V_REF / R_TH
    assert p_lim == pytest.approx(33e6, rel=0.01)  # "≈ 33 MW" is quoted to 2 digits
    x = model.equilibrium(p_lim, 150.0)
    assert x[0] == pytest.approx(V_REF, rel=1e-12)  # rounding only (see above)
    assert np.max(R_RES * x[1:5]) == pytest.approx(150.0, rel=1e-9)  # as in the test above


def test_per_unit_dv_equilibrium(model):
    dv = np.array([10.0, -20.0, 150.0, 75.0])
    vo = bus_voltage_by_brentq(15e6, dv)
    x = model.equilibrium(15e6, dv)
    assert x[0] == pytest.approx(vo, rel=1e-9)  # same bound as without δV
    np.testing.assert_allclose(x[1:5], (V_REF + dv - vo) / R_RES, rtol=0, atol=1.2e-4)


@pytest.mark.parametrize("dv", [0.0, 100.0, -150.0])
def test_collapse_threshold(model, dv):
    p_max = (V_REF + dv) ** 2 / (4 * R_TH)  # docs/model.md §7
    assert model.max_transferable_power(dv) == pytest.approx(p_max, rel=1e-12)
    # Just below the nose (1e-9 relative margin, far above the 1e-16 rounding of the
    # discriminant) an equilibrium exists, at Vo ≈ (V_ref + δV)/2: the nose of the
    # P–V curve. With disc/A² = 1e-9, Vo exceeds (V_ref+δV)/2 by a factor 1 + √1e-9.
    x = model.equilibrium(p_max * (1 - 1e-9), dv)
    assert x[0] == pytest.approx((V_REF + dv) / 2, rel=1e-4)
    with pytest.raises(VoltageCollapseError, match="collapse"):
        model.equilibrium(p_max * (1 + 1e-9), dv)


def test_collapse_error_is_a_shipgrid_error(model):
    with pytest.raises(ShipgridError):
        model.equilibrium(400e6)
    assert issubclass(VoltageCollapseError, ValueError)


def test_spec_fact_max_transferable_power_330mw(model):
    # V_ref²/(4 R_th) = 36e6·110/12 W = 330 MW, by hand.
    assert model.max_transferable_power() == pytest.approx(330e6, rel=1e-12)


def test_max_transferable_power_per_unit_dv(model):
    dv = np.array([10.0, -20.0, 150.0, 75.0])
    g = 1.0 / R_RES
    # Discriminant of G Vo² − A Vo + P = 0 vanishes at P = A²/(4G) (derived by hand).
    p_max = np.sum(g * (V_REF + dv)) ** 2 / (4 * np.sum(g))
    assert model.max_transferable_power(dv) == pytest.approx(p_max, rel=1e-12)
    model.equilibrium(p_max * (1 - 1e-9), dv)
    with pytest.raises(VoltageCollapseError):
        model.equilibrium(p_max * (1 + 1e-9), dv)


@pytest.mark.parametrize("bad", [{"load": float("nan")}, {"load": 1e6, "dv": float("nan")},
                                 {"load": 1e6, "dv": [0.0, 0.0, float("inf"), 0.0]}])
def test_equilibrium_rejects_non_finite(model, bad):
    with pytest.raises(ConfigError):
        model.equilibrium(**bad)


# ---- right-hand side -----------------------------------------------------------------------
def _term_scale(plant, x, u, load):
    """Σ |terms| of each docs/model.md §3 equation at (x, u, load): bounds its rounding error."""
    vo, i_r, i_s, vc = plant.split(x)
    s_vo = (np.sum(np.abs(i_r)) + np.sum(np.abs(i_s)) + abs(load / vo)) / plant.C_eq
    s_ir = (V_REF + np.abs(plant.R_r * i_r) + abs(vo) + np.abs(u)) / plant.L_r
    s_is = (V_REF + np.abs(plant.R_s * i_s) + np.abs(vc) + abs(vo)) / plant.L_s
    s_vc = np.abs(i_s) / plant.C_s
    return np.concatenate([[s_vo], s_ir, s_is, s_vc])


def _random_points(seed, n):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        x = np.concatenate([rng.uniform(3000, 7000, 1), rng.uniform(-3000, 3000, 6),
                            rng.uniform(-300, 300, 2)])
        yield x, rng.uniform(-150, 150, 4), rng.uniform(0, 30e6, 2)


def test_evaluate_matches_spec_rhs_at_random_states(model, spec):
    for x, u, d in _random_points(20240611, 25):
        mine = spec.plant.rhs(x, u, d.sum())
        theirs = model.evaluate(x, u, d)
        # Rounding of a sum of a few terms: 1e-12 of the sum of |terms|, ~100 eps.
        assert np.all(np.abs(theirs - mine) <= 1e-12 * _term_scale(spec.plant, x, u, d.sum()))


def test_reference_fast_rhs_equals_reference_rhs(spec):
    """Self-check of the test reference: its affine form is the same function."""
    plant = spec.plant
    for x, u, d in _random_points(7, 10):
        a = plant.rhs(x, u, d.sum())
        b = plant.fast_rhs(x, plant.affine_parts(u), d.sum())
        assert np.all(np.abs(a - b) <= 1e-12 * _term_scale(plant, x, u, d.sum()))


def test_evaluate_on_a_mixed_order_grid(spec):
    G, B, S = UnitKind.GENERATOR, UnitKind.BATTERY, UnitKind.SUPERCAPACITOR
    table = {"SC1": ("supercapacitor", 0.05, 0.0004, 5.0, 0.0),
             "G1": ("generator", 0.05, 0.001, None, 0.0),
             "B1": ("battery", 0.3, 0.0008, None, 0.0),
             "G2": ("generator", 0.1, 0.0012, None, 0.0),
             "SC2": ("supercapacitor", 0.07, 0.0005, 8.0, 0.0),
             "G3": ("generator", 0.2, 0.001, None, 0.0),
             "B2": ("battery", 0.6, 0.0009, None, 0.0),
             "SC3": ("supercapacitor", 0.04, 0.0003, 10.0, 0.0)}
    kinds = {"generator": G, "battery": B, "supercapacitor": S}
    grid = Grid(units=tuple(Unit(name=n, kind=kinds[k], R=r, L=lh, C=c)
                            for n, (k, r, lh, c, _) in table.items()),
                C_eq=0.02, V_ref=5000.0)
    model = GridModel(grid)
    plant = spec.make_plant(table, 0.02, 5000.0)
    rng = np.random.default_rng(3)
    for _ in range(10):
        x = np.concatenate([rng.uniform(3000, 6000, 1), rng.uniform(-2000, 2000, 8),
                            rng.uniform(-300, 300, 3)])
        u = rng.uniform(-150, 150, 5)
        d = rng.uniform(0, 10e6, 2)
        f = model.evaluate(x, u, d)
        ref = plant.rhs(x, u, d.sum())
        # Same rounding bound as above, with this grid's scale (V_ref 5000 V, 1/L ≤ 3333).
        np.testing.assert_allclose(f, ref, rtol=1e-11, atol=1e-6)
    x_eq = model.equilibrium(12e6)
    # Closed form vs np.roots: Vo to 1e-9 relative as above; atol 1e-7 for the zero SC
    # currents and the ~100 V V_C entries (1e-9·5000 V ≈ 5e-6 V enters I via R ≥ 0.05).
    np.testing.assert_allclose(x_eq, plant.equilibrium(12e6), rtol=1e-9, atol=1e-7)


# ---- linearisation and eigenvalues ---------------------------------------------------------
def fd_jacobian(plant, x, load, h=1e-2):
    """Central differences of the NumPy reference rhs. The rhs is linear in every entry except
    Vo (via P/Vo), so the truncation error is (h/Vo)² ≈ 3e-12 relative; rounding is
    ~eps·1.5e7/h ≈ 3e-7 absolute on entries of order 1..2500."""
    n = len(x)
    jac = np.zeros((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        jac[:, j] = (plant.rhs(x + e, 0.0, load) - plant.rhs(x - e, 0.0, load)) / (2 * h)
    return jac


@pytest.fixture(scope="module")
def at_20mw(spec):
    x = spec.plant.equilibrium(20e6)
    jac = fd_jacobian(spec.plant, x, 20e6)
    return x, jac, np.linalg.eigvals(jac)


def test_linearize_matches_finite_differences(model, at_20mw, spec):
    x, jac, _ = at_20mw
    a, b, e = model.linearize(x, np.zeros(4), [20e6, 0.0])
    # FD rounding bound from fd_jacobian's docstring, with a factor ~3 margin.
    np.testing.assert_allclose(a, jac, rtol=0, atol=1e-6)
    # ∂f/∂u: 1/L_i on the resistive current rows (docs/model.md §3, eq. 3.2).
    b_ref = np.zeros((9, 4))
    b_ref[1:5, :] = np.diag(1.0 / spec.plant.L_r)
    np.testing.assert_allclose(b, b_ref, rtol=1e-15)  # one division: exact to an ulp
    # ∂f/∂d: −1/(C_eq Vo) on the Vo row, for both load channels.
    e_ref = np.zeros((9, 2))
    e_ref[0, :] = -1.0 / (spec.C_eq * x[0])
    np.testing.assert_allclose(e, e_ref, rtol=1e-14)  # two roundings


def test_eigenvalues_match_finite_difference_jacobian(model, at_20mw):
    x, _, lam_ref = at_20mw
    lam = model.eigenvalues(x, np.zeros(4), [20e6, 0.0])
    assert lam.shape == (9,)
    dist = np.abs(lam[:, None] - lam_ref[None, :])
    rows, cols = linear_sum_assignment(dist)
    # 1e-7 relative: the FD Jacobian's entry error ~3e-7 against a spectrum of magnitude
    # 1..1000, with eigenvalue condition numbers of order 1..10 (measured ~1e-9 in practice).
    assert np.all(dist[rows, cols] <= 1e-7 * np.abs(lam_ref[cols]) + 1e-7)
    # Documented order: slowest (largest real part) first.
    assert np.all(np.diff(lam.real) <= 0)


@pytest.mark.parametrize("which", ["reference", "shipgrid"])
def test_spec_fact_eigenvalues_at_20mw(model, at_20mw, which):
    x, _, lam_ref = at_20mw
    lam = lam_ref if which == "reference" else model.eigenvalues(x, np.zeros(4), [20e6, 0.0])
    assert np.all(lam.real < 0)  # the droop equilibrium is stable
    slowest = lam[np.argmax(lam.real)]
    fastest = lam[np.argmin(lam.real)]
    pair = lam[np.argmax(np.abs(lam.imag))]
    # The quoted "−1.2 s⁻¹" (two significant digits: ±0.05) and τ ≈ 0.85 s.
    assert abs(slowest.imag) < 1e-9
    assert slowest.real == pytest.approx(-1.2, abs=0.05)
    assert round(-1.0 / slowest.real, 2) == 0.85
    # "−62 ± 956j" and "−518 s⁻¹": to 1 % (quoted to 2–3 digits).
    assert pair.real == pytest.approx(-62, rel=0.01)
    assert abs(pair.imag) == pytest.approx(956, rel=0.01)
    assert np.sum(np.abs(lam.imag) > 1.0) == 2  # exactly one complex pair
    assert fastest.real == pytest.approx(-518, rel=0.01)


def test_spec_fact_explicit_stability_limits(at_20mw):
    _, _, lam = at_20mw
    # Explicit Euler is stable while |1 + hλ| ≤ 1, i.e. h ≤ −2 Re λ / |λ|² for every λ.
    h_euler = min(-2 * mu.real / abs(mu) ** 2 for mu in lam)
    # docs/model.md §7: "≈ 0.14 ms" (2 digits). The exact value 0.1350 ms sits on the rounding edge,
    # hence 5 %.
    assert h_euler == pytest.approx(0.14e-3, rel=0.05)

    def rk4_limit(mu):
        # Smallest h with |R(hμ)| > 1, R(z) = 1 + z + z²/2 + z³/6 + z⁴/24, by a 1 µs scan.
        hs = np.arange(1, 20001) * 1e-6
        z = hs * mu
        bad = np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) > 1.0
        return hs[np.argmax(bad)] if bad.any() else np.inf

    h_rk4 = min(rk4_limit(mu) for mu in lam)
    # docs/model.md §7: "RK4 below ≈ 3 ms" (one digit: [2.5, 3.5) ms).
    assert 2.5e-3 <= h_rk4 < 3.5e-3
