"""Grid description (docs/model.md §2, §6): the paper's Table I, validation, other grid sizes."""

from __future__ import annotations

import math

import pytest

from shipgrid.errors import ConfigError
from shipgrid.plant.grid import Grid, Unit, UnitKind
from shipgrid.plant.model import GridModel
from shipgrid.plant.paper import paper_grid

G, B, S = UnitKind.GENERATOR, UnitKind.BATTERY, UnitKind.SUPERCAPACITOR


def test_paper_grid_matches_table_one(spec):
    grid = paper_grid()
    assert [u.name for u in grid.units] == list(spec.table)
    for u in grid.units:
        kind, r, l_h, c_f, psi = spec.table[u.name]
        assert u.kind.value == kind
        # Exact: these are decimal constants typed into both places, no arithmetic involved.
        assert u.R == r
        assert u.L == l_h
        assert u.C == c_f
        assert u.psi == psi
    assert grid.C_eq == spec.C_eq
    assert grid.V_ref == spec.V_ref


def test_paper_grid_views_and_thevenin():
    grid = paper_grid()
    assert [u.name for u in grid.resistive] == ["SGa", "SGb", "Ba", "Bb"]
    assert [u.name for u in grid.supercaps] == ["SCa", "SCb"]
    # docs/model.md §7: R_th = 1/Σ(1/R_i) = 1/(20 + 10 + 4.444 + 2.222) = 0.02727 Ω ("0.0273").
    # 1e-12 relative: the only error is floating-point summation of four terms.
    assert grid.thevenin_resistance == pytest.approx(3.0 / 110.0, rel=1e-12)
    assert round(grid.thevenin_resistance, 4) == 0.0273


def _unit_kwargs(**over):
    kw = {"name": "SGb", "kind": G, "R": 0.1, "L": 0.001, "psi": 0.002}
    kw.update(over)
    return kw


BAD_NUMBERS = [0.0, -0.1, math.nan, math.inf, True, "0.1", None]


@pytest.mark.parametrize("field_name", ["R", "L"])
@pytest.mark.parametrize("value", BAD_NUMBERS, ids=repr)
def test_bad_r_or_l_names_unit_and_field(field_name, value):
    with pytest.raises(ConfigError, match=f"{field_name} of unit SGb"):
        Unit(**_unit_kwargs(**{field_name: value}))


@pytest.mark.parametrize("value", BAD_NUMBERS, ids=repr)
def test_bad_supercap_c_names_unit_and_field(value):
    with pytest.raises(ConfigError, match="C of unit SCa"):
        Unit(name="SCa", kind=S, R=0.05, L=0.0004, C=value)


def test_negative_psi_rejected():
    with pytest.raises(ConfigError, match="psi of unit SGb"):
        Unit(**_unit_kwargs(psi=-1.0))


@pytest.mark.parametrize("field_name", ["C_eq", "V_ref"])
@pytest.mark.parametrize("value", BAD_NUMBERS, ids=repr)
def test_bad_bus_numbers(field_name, value):
    units = paper_grid().units
    with pytest.raises(ConfigError, match=f"grid.{field_name}"):
        Grid(units=units, **{field_name: value})


def test_c_on_a_generator_rejected():
    with pytest.raises(ConfigError, match="C of unit SGb"):
        Unit(**_unit_kwargs(C=1.0))


def test_missing_c_on_a_supercapacitor_rejected():
    with pytest.raises(ConfigError, match=r"C of unit SCa .*required"):
        Unit(name="SCa", kind=S, R=0.05, L=0.0004)


@pytest.mark.parametrize("kind", ["turbine", "", 3, True])
def test_bad_kind_rejected(kind):
    with pytest.raises(ConfigError, match="unit SGb: kind must be one of"):
        Unit(**_unit_kwargs(kind=kind))


def test_kind_given_as_string_is_parsed():
    assert Unit(**_unit_kwargs(kind="Battery")).kind is B


def test_duplicate_names_rejected():
    u = Unit(**_unit_kwargs())
    with pytest.raises(ConfigError, match=r"unique.*'SGb'"):
        Grid(units=(u, Unit(**_unit_kwargs(R=0.2))))


@pytest.mark.parametrize("name", ["1SG", "S G", "", "SG-a", 7])
def test_non_identifier_name_rejected(name):
    with pytest.raises(ConfigError, match="unit name") as err:
        Unit(**_unit_kwargs(name=name))
    assert repr(name) in str(err.value)


def test_no_resistive_unit_rejected():
    sc = Unit(name="SCa", kind=S, R=0.05, L=0.0004, C=5.0)
    with pytest.raises(ConfigError, match="generator or battery"):
        Grid(units=(sc,))


def test_empty_grid_rejected():
    with pytest.raises(ConfigError, match="at least one unit"):
        Grid(units=())


def test_from_dict_round_trip():
    grid = paper_grid()
    assert Grid.from_dict(grid.to_dict()) == grid


def test_from_dict_unknown_grid_key_hint():
    d = paper_grid().to_dict()
    d["V_rfe"] = 6000.0
    with pytest.raises(ConfigError, match=r"unknown key 'V_rfe'; did you mean 'V_ref'\?"):
        Grid.from_dict(d)


def test_from_dict_unknown_unit_key_hint():
    d = paper_grid().to_dict()
    d["units"][1]["Rr"] = 0.1
    with pytest.raises(ConfigError, match=r"grid.units\[1\]: unknown key 'Rr'; did you mean"):
        Grid.from_dict(d)


def test_from_dict_missing_required_field():
    d = paper_grid().to_dict()
    del d["units"][2]["L"]
    with pytest.raises(ConfigError, match=r"grid.units\[2\]: missing required field 'L'"):
        Grid.from_dict(d)


def test_from_dict_bad_value_names_unit():
    d = paper_grid().to_dict()
    d["units"][1]["R"] = -0.1
    with pytest.raises(ConfigError, match="R of unit SGb"):
        Grid.from_dict(d)


def test_single_generator_grid():
    grid = Grid(units=(Unit(name="G1", kind=G, R=0.2, L=0.002),))
    model = GridModel(grid)
    assert (model.n_resistive, model.n_supercaps) == (1, 0)
    assert model.nx == 1 + 1 + 0
    assert model.state_names == ("Vo", "I_G1")
    assert grid.thevenin_resistance == 0.2


def test_three_gen_two_batt_three_sc_grid_in_mixed_order():
    units = (
        Unit(name="SC1", kind=S, R=0.05, L=0.0004, C=5.0),
        Unit(name="G1", kind=G, R=0.05, L=0.001),
        Unit(name="B1", kind=B, R=0.3, L=0.0008),
        Unit(name="G2", kind=G, R=0.1, L=0.001),
        Unit(name="SC2", kind=S, R=0.05, L=0.0004, C=8.0),
        Unit(name="G3", kind=G, R=0.2, L=0.001),
        Unit(name="B2", kind=B, R=0.6, L=0.0008),
        Unit(name="SC3", kind=S, R=0.04, L=0.0004, C=10.0),
    )
    model = GridModel(Grid(units=units))
    n_r, n_sc = 5, 3
    assert model.nx == 1 + n_r + 2 * n_sc == 12
    assert model.nu == n_r
    # docs/model.md §4: resistive currents first, then SC currents, then SC voltages,
    # whatever order the units are given in.
    assert model.state_names == (
        "Vo", "I_G1", "I_B1", "I_G2", "I_G3", "I_B2", "I_SC1", "I_SC2", "I_SC3",
        "Vc_SC1", "Vc_SC2", "Vc_SC3")
    assert model.input_names == ("dV_G1", "dV_B1", "dV_G2", "dV_G3", "dV_B2")
