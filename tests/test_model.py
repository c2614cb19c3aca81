"""The data model: validation, derived quantities, TOML round trip."""

import math

import pytest

from sim import Case, ConfigError, Friction, Injection, Numerics, Pipe, Rod
from sim.presets import DEFAULT, PRESETS, preset


def test_default_is_the_papers_fig3_case():
    assert DEFAULT.pipe.inner_diameter_m == 12.0e-3
    assert DEFAULT.injection.speed_m_s == 0.1
    assert DEFAULT.rod.diameter_m == 3.16e-3
    assert DEFAULT.friction.mu == 0.54
    assert Case() == DEFAULT


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (
            lambda: Rod(youngs_modulus_pa=-1.0),
            r"rod.youngs_modulus_pa = -1.0: allowed range \(0, 1e\+13\]",
        ),
        (lambda: Rod(youngs_modulus_pa=0.0), r"rod.youngs_modulus_pa = 0.0"),
        (lambda: Rod(poisson_ratio=0.6), r"rod.poisson_ratio = 0.6: allowed range \(-1, 0.5\]"),
        (lambda: Rod(poisson_ratio=-1.0), r"rod.poisson_ratio = -1.0"),
        (lambda: Rod(shear_modulus_pa=1e5), r"rod.shear_modulus_pa = 100000.0: implies"),
        (
            lambda: Injection(speed_m_s=0.25),
            r"injection.speed_m_s = 0.25: allowed range \(0, 0.2\]",
        ),
        (lambda: Case(pipe=Pipe(inner_diameter_m=3e-3)), r"pipe.inner_diameter_m = 0.003"),
        (lambda: Friction(dynamic=0.5, static=0.4), r"friction.static = 0.4"),
        (lambda: Numerics(injector="welded"), r"numerics.injector = 'welded': allowed values"),
        (lambda: Numerics(seed=1.5), r"numerics.seed = 1.5"),
        (lambda: Rod(diameter_m="thick"), r"rod.diameter_m = 'thick': must be a number"),
        (lambda: Rod(diameter_m=math.nan), r"rod.diameter_m = nan"),
        (
            lambda: Case(injection=Injection(target_length_m=3.0)),
            r"injection.target_length_m = 3.0: allowed range \(0, 2.46\]",
        ),
    ],
)
def test_bad_input_is_one_line_naming_field_value_range(make, message):
    with pytest.raises(ConfigError, match=message) as info:
        make()
    assert "\n" not in str(info.value)


def test_shear_modulus_overrides_poisson():
    rod = Rod(youngs_modulus_pa=3e6, shear_modulus_pa=1.2e6)
    assert rod.nu == pytest.approx(0.25)
    assert rod.torsional_stiffness == pytest.approx(1.2e6 * rod.polar_moment_m4)


def test_tube_section():
    rod = Rod(diameter_m=0.04, inner_diameter_m=0.03)
    assert rod.area_m2 == pytest.approx(math.pi / 4 * (0.04**2 - 0.03**2))
    assert rod.second_moment_m4 == pytest.approx(math.pi / 64 * (0.04**4 - 0.03**4))
    with pytest.raises(ConfigError, match="rod.inner_diameter_m"):
        Rod(diameter_m=0.04, inner_diameter_m=0.04)


def test_friction_defaults_isotropic():
    f = Friction(dynamic=0.4)
    assert (f.mu_static_axial, f.mu_dynamic_lateral, f.mu_static_lateral) == (0.4, 0.4, 0.4)
    f = Friction(dynamic=0.4, static=0.6, lateral_dynamic=0.3)
    assert (f.mu_static_axial, f.mu_dynamic_lateral, f.mu_static_lateral) == (0.6, 0.3, 0.6)


def test_groups_of_table_1():
    g = DEFAULT.groups()
    assert g["xi_dr"] == pytest.approx(4.42e-3 / 0.1470, rel=2e-3)
    assert g["xi_r"] == pytest.approx(1.58e-3 / 0.1470, rel=2e-3)
    assert g["eta"] == pytest.approx(0.1 / math.sqrt(1.29e6 / 1210))
    assert g["nu"] == pytest.approx(0.5)
    assert g["phi"] == DEFAULT.numerics.contact_phi
    # phi = w / (k dr)
    assert DEFAULT.contact_stiffness_n_m2 * g["phi"] * DEFAULT.dr_m == pytest.approx(
        DEFAULT.rod.weight_per_length
    )


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_toml_round_trip(name, tmp_path):
    case = preset(name).with_overrides({"numerics.seed": 7, "friction.static": 0.7})
    path = tmp_path / "case.toml"
    case.save(path)
    assert Case.load(path) == case


def test_toml_unknown_key_and_section(tmp_path):
    with pytest.raises(ConfigError, match=r"^pipe.diameter: unknown key \(allowed: "):
        Case.from_toml("[pipe]\ndiameter = 0.01\n")
    with pytest.raises(ConfigError, match=r"^pipes: unknown section"):
        Case.from_toml("[pipes]\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        Case.from_toml("[pipe\n")
    with pytest.raises(ConfigError, match="cannot read case file"):
        Case.load(tmp_path / "missing.toml")


def test_overrides():
    case = DEFAULT.with_overrides({"pipe.inner_diameter_m": 18.5e-3, "name": "x"})
    assert case.pipe.inner_diameter_m == 18.5e-3 and case.name == "x"
    assert case.rod == DEFAULT.rod
    with pytest.raises(ConfigError, match="unknown field"):
        DEFAULT.with_overrides({"diameter": 1.0})


def test_presets_error_lists_names():
    with pytest.raises(ConfigError, match="allowed: paper-D6.6"):
        preset("nope")
