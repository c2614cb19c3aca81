"""Study specs: parsing, expansion, content keys, dimensionless targets, errors."""

import math

import pytest

from sim import ConfigError, theory
from sim.presets import DEFAULT
from sim.study.results import ResultsTable
from sim.study.scaling import apply_dimensionless
from sim.study.spec import builtin_specs, load_spec, spec_from_dict


def test_builtins_cover_the_papers_studies():
    assert {"fig4", "fig6", "fig7", "fig8", "field"} <= set(builtin_specs())
    fig4 = load_spec("fig4")
    assert len(fig4.expand()) == 6 * 3
    assert len(load_spec("fig4", seeds=(0,)).expand()) == 6


def test_grid_is_a_cartesian_product_with_seeds():
    spec = spec_from_dict(
        {
            "seeds": [0, 1],
            "set": {"numerics.element_length_m": 4e-3},
            "grid": {"pipe.inner_diameter_m": [0.012, 0.0185], "injection.speed_m_s": [0.05, 0.1]},
            "case": [{"pipe.inner_diameter_m": 0.0217}],
        }
    )
    cases = spec.expand()
    assert len(cases) == (4 + 1) * 2
    assert all(c.case.numerics.element_length_m == 4e-3 for c in cases)
    assert {c.case.numerics.seed for c in cases} == {0, 1}
    assert len({c.key for c in cases}) == len(cases)


def test_keys_depend_on_content_only():
    a = spec_from_dict({"grid": {"pipe.inner_diameter_m": [0.012]}}).expand()[0]
    b = spec_from_dict({"case": [{"pipe.inner_diameter_m": 0.012}]}).expand()[0]
    c = spec_from_dict({"case": [{"pipe.inner_diameter_m": 0.012}], "stop": "lockup"}).expand()[0]
    assert a.key == b.key != c.key


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"grid": {"pipe.colour": [1]}}, "pipe.colour: unknown key"),
        (
            {"grid": {"pipe.inner_diameter_m": []}},
            "grid.pipe.inner_diameter_m: must be a non-empty list",
        ),
        ({"grid": {}}, "grid is empty"),
        ({"stop": "never"}, "stop = 'never': allowed values helical, lockup"),
        ({"seeds": []}, "seeds = []"),
        ({"base": "nowhere.toml"}, "base = 'nowhere.toml'"),
        ({"speed": 1}, "speed: unknown key"),
        ({"grid": {"xi_r": [0.01]}}, "xi_r and xi_dr: give both or neither"),
        ({"case": [{"xi_q": 1}]}, "xi_q: unknown"),
        ({"grid": {"injection.speed_m_s": [0.3]}}, "injection.speed_m_s = 0.3: allowed range"),
    ],
)
def test_bad_specs_are_one_line_errors(data, message):
    with pytest.raises(ConfigError, match=None) as info:
        spec_from_dict(data)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_spec_lists_builtins(tmp_path):
    with pytest.raises(ConfigError, match="built-in: field, fig4"):
        load_spec(tmp_path / "none.toml")


@pytest.mark.parametrize(("xi_r", "xi_dr"), [(0.005, 0.002), (0.0107, 0.03), (0.068, 0.076)])
def test_dimensionless_targets_are_hit(xi_r, xi_dr):
    case = apply_dimensionless(DEFAULT, {"xi_r": xi_r, "xi_dr": xi_dr, "elements_per_lambda": 25})
    g = case.groups()
    assert g["xi_r"] == pytest.approx(xi_r, rel=1e-9)
    assert g["xi_dr"] == pytest.approx(xi_dr, rel=1e-9)
    assert g["lambda"] == pytest.approx(DEFAULT.wavelength_m, rel=1e-9)
    assert case.numerics.element_length_m == pytest.approx(g["lambda"] / 25)
    l_l = theory.predict(case)["l_l"]
    assert case.injection.target_length_m == pytest.approx(2 * l_l)


def test_eta_shrinks_lambda_to_fit_the_speed_range():
    targets = {"xi_r": 0.01, "xi_dr": 0.002, "eta": 0.006}
    with pytest.raises(ConfigError, match="numerics.element_length_m = 0.005: allowed range"):
        apply_dimensionless(DEFAULT, targets)  # 5 mm elements cannot resolve lambda = 8.8 mm
    case = apply_dimensionless(DEFAULT, {**targets, "elements_per_lambda": 25})
    g = case.groups()
    assert g["eta"] == pytest.approx(0.006, rel=1e-6)
    assert case.injection.speed_m_s <= 0.2
    assert g["xi_dr"] == pytest.approx(0.002) and g["xi_r"] == pytest.approx(0.01)
    with pytest.raises(ConfigError, match="eta = 0.5: needs v"):
        apply_dimensionless(DEFAULT, {"xi_r": 0.01, "xi_dr": 0.03, "eta": 0.5, "lambda_m": 0.1})


def test_kappa_bar_sets_curvature():
    case = apply_dimensionless(DEFAULT, {"kappa_n_bar": 2.0})
    assert case.rod.natural_curvature_1_m * case.wavelength_m == pytest.approx(2.0)


def test_field_spec_matches_the_field_groups():
    spec = load_spec("field")
    (sc,) = spec.expand()
    field = spec_from_dict({"field": "field-ct"}).expand()[0]
    assert sc.case.groups()["xi_dr"] == pytest.approx(field.case.groups()["xi_dr"])
    assert sc.case.friction.mu == 0.3


def test_results_table_appends_and_keys(tmp_path):
    table = ResultsTable(tmp_path / "r.csv")
    assert table.keys() == set()
    table.append({"key": "a", "l_h_m": 0.7, "xi_dr": 0.03, "P_h_n": None, "seed": 0})
    table.append({"key": "b", "error": "blew up", "seed": 0})
    assert table.keys() == {"a"}
    rows = table.rows()
    assert rows[0]["l_h_m"] == "0.7" and rows[0]["P_h_n"] == ""
    assert math.isnan(table.column("P_h_n")[0])


def test_field_report_scales_dimensionless_results_back():
    from sim.presets import field_case
    from sim.study.field import field_report

    field = field_case()
    p = theory.predict(field)
    # a desktop result that is exactly the theory, at another lambda
    row = {"l_h_bar": p["l_h_bar"], "P_h_bar": 2 * math.sqrt(2), "lambda_m": 0.05,
           "l_l_self_contact_m": "", "l_l_tip_stop_m": 1.5 * p["l_h_bar"] * 0.05,
           "xi_dr": p["xi_dr"]}  # fmt: skip
    rep = field_report(row, field)
    assert rep["l_h_m"] == pytest.approx(p["l_h"])
    assert rep["l_l_m"] == pytest.approx(p["l_l"]) and rep["l_l_kind"] == "tip stop"
    assert rep["P_h_n"] == pytest.approx(356.2e3, rel=1e-3)
    assert rep["sigma_0_pa"] == pytest.approx(p["sigma_0"])
