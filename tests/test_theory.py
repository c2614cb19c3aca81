"""The closed forms against values worked by hand from the paper's definitions."""

import math

import pytest

from sim import theory
from sim.presets import PAPER_PIPE_DIAMETERS_M, field_case, paper_case

# The paper's rod (section 3.2), worked by hand:
# I = pi d^4 / 64 = 4.8947e-12 m^4, EI = 1.29e6 * I = 6.3142e-6 N m^2,
# w = rho g pi d^2 / 4 = 1210 * 9.80665 * 7.8427e-6 = 0.093063 N/m.
EI = 6.3142e-6
W = 0.093063
MU = 0.54

# The facts file's table (Eq. 2, 1, 3, 7, 9), D in mm -> (dr, lambda, P_s, P_h, l_h, l_l)
TABLE = {
    6.6: (1.72e-3, 116.1e-3, 36.97e-3, 52.29e-3, 1.040, 1.560),
    12.0: (4.42e-3, 147.0e-3, 23.06e-3, 32.62e-3, 0.649, 0.973),
    14.0: (5.42e-3, 154.7e-3, 20.83e-3, 29.45e-3, 0.586, 0.879),
    18.5: (7.67e-3, 168.7e-3, 17.51e-3, 24.76e-3, 0.493, 0.739),
    21.7: (9.27e-3, 176.9e-3, 15.93e-3, 22.52e-3, 0.448, 0.672),
    33.6: (15.22e-3, 200.3e-3, 12.43e-3, 17.58e-3, 0.350, 0.524),
}


def test_rod_properties_by_hand():
    rod = paper_case().rod
    assert rod.bending_stiffness == pytest.approx(EI, rel=1e-4)
    assert rod.weight_per_length == pytest.approx(W, rel=1e-4)
    assert rod.bar_sound_speed == pytest.approx(math.sqrt(1.29e6 / 1210), rel=1e-12)
    assert rod.shear_modulus == pytest.approx(1.29e6 / 3)
    assert rod.torsional_stiffness == pytest.approx(2 * EI / 3, rel=1e-4)


@pytest.mark.parametrize("D_mm", sorted(TABLE))
def test_paper_pipes_against_table(D_mm):
    dr, lam, P_s, P_h, l_h, l_l = TABLE[D_mm]
    case = paper_case(D_mm * 1e-3)
    p = theory.predict(case)
    assert p["dr"] == pytest.approx(dr, abs=5e-6)
    assert p["lambda"] == pytest.approx(lam, rel=2e-3)
    assert p["P_s"] == pytest.approx(P_s, rel=2e-3)
    assert p["P_h"] == pytest.approx(P_h, rel=2e-3)
    assert p["l_h"] == pytest.approx(l_h, rel=2e-3)
    assert p["l_l"] == pytest.approx(l_l, rel=2e-3)


def test_each_formula_by_hand():
    dr = 4.42e-3
    assert theory.sinusoidal_load(EI, W, dr) == pytest.approx(2 * math.sqrt(EI * W / dr))
    assert theory.helical_load(EI, W, dr) == pytest.approx(
        math.sqrt(2) * theory.sinusoidal_load(EI, W, dr)
    )
    assert theory.helical_load(EI, W, dr, "wu") == pytest.approx(
        3.6569 * math.sqrt(EI * W / dr), rel=1e-4
    )
    b_h = theory.helical_pitch_at_onset(EI, W, dr)
    assert b_h == pytest.approx(theory.sinusoidal_wavelength(EI, W, dr) / 2**0.25)
    # Eq. 4 round trip
    assert theory.helical_pitch_from_load(EI, theory.helical_load_from_pitch(EI, 0.1)) == (
        pytest.approx(0.1)
    )
    # Eq. 5 at P_h: dr P_h^2 / (4 EI) = dr 8 EI w / dr / (4 EI) = 2 w
    assert theory.helical_contact_force(EI, dr, theory.helical_load(EI, W, dr)) == (
        pytest.approx(2 * W)
    )
    assert theory.friction_force(MU, W, 0.5) == pytest.approx(MU * W * 0.5)
    l_h = theory.helical_initiation_length(EI, W, dr, MU)
    assert l_h == pytest.approx(2 * math.sqrt(2) / MU * math.sqrt(EI / (W * dr)))
    # Eq. 9 = 1.5 l_h; with self-weight ~ 1.435 l_h (facts file)
    assert theory.lockup_length(EI, W, dr, MU) == pytest.approx(1.5 * l_h)
    ratio = theory.lockup_length(EI, W, dr, MU, self_weight=True) / l_h
    assert ratio == pytest.approx(
        1 + (math.pi / 2 - math.atan(math.sqrt(2))) / math.sqrt(2) * 2 / 2, rel=1e-9
    )
    assert 1.43 < ratio < 1.44


def test_force_after_helix_is_continuous_and_diverges_at_lockup():
    dr = 4.42e-3
    l_h = theory.helical_initiation_length(EI, W, dr, MU)
    l_l = theory.lockup_length(EI, W, dr, MU)
    P_h = theory.helical_load(EI, W, dr)
    for sw in (False, True):
        assert theory.force_after_helix(l_h, EI, W, dr, MU, self_weight=sw) == pytest.approx(P_h)
        assert theory.force_after_helix(l_h * 1.0001, EI, W, dr, MU, self_weight=sw) == (
            pytest.approx(P_h, rel=1e-3)
        )
    assert theory.force_after_helix(0.999 * l_l, EI, W, dr, MU) > 100 * P_h
    assert theory.force_after_helix(l_l * (1 + 1e-9), EI, W, dr, MU) == math.inf
    # Eq. 8 checked numerically: dP/ds = mu dr P^2 / (4 EI) above l_h
    l, h = 0.8, 1e-6
    dPds = (
        theory.force_after_helix(l + h, EI, W, dr, MU)
        - theory.force_after_helix(l - h, EI, W, dr, MU)
    ) / (2 * h)
    P = theory.force_after_helix(l, EI, W, dr, MU)
    assert dPds == pytest.approx(MU * theory.helical_contact_force(EI, dr, P), rel=1e-5)


def test_zheng_sarmad_recovers_eq9_and_decreases_with_curvature():
    dr = 7.67e-3
    l9 = theory.lockup_length(EI, W, dr, MU)
    assert theory.lockup_length_curved(EI, W, dr, MU, 0.0) == pytest.approx(l9)
    assert theory.lockup_length_curved(EI, W, dr, MU, 1e-6) == pytest.approx(l9, rel=1e-5)
    vals = [theory.lockup_length_curved(EI, W, dr, MU, k) for k in (1, 10, 30, 65)]
    assert vals == sorted(vals, reverse=True)


@pytest.mark.parametrize("D", PAPER_PIPE_DIAMETERS_M)
def test_eq21_is_eq7_over_lambda_and_eq22_at_l_h(D):
    p = theory.predict(paper_case(D))
    assert p["l_h_bar_eq21"] == pytest.approx(p["l_h"] / p["lambda"], rel=1e-12)
    assert theory.helical_load_dimensionless(p["P_h"], p["EI"], p["w"], p["dr"]) == (
        pytest.approx(2 * math.sqrt(2))
    )
    # Eq. 22 at l_h: P = mu w l_h (Eq. 6) made dimensionless gives 2 sqrt 2
    P_at_l_h = theory.friction_force(p["mu"], p["w"], p["l_h"])
    assert theory.helical_load_dimensionless(P_at_l_h, p["EI"], p["w"], p["dr"]) == (
        pytest.approx(2 * math.sqrt(2))
    )


def test_field_example_of_section_5_4():
    """OD 0.14 m, dr 0.041 m, I 9.97e-6 m^4, A 0.0048 m^2, E 207 GPa, w 315 N/m:
    the paper gives P_h = 356.2 kN and sigma_0 = 125 MPa (0.06 % strain)."""
    # with the paper's numbers directly
    EI_f, w_f, dr_f = 207e9 * 9.97e-6, 315.0, 0.041
    P_h = theory.helical_load(EI_f, w_f, dr_f)
    assert P_h == pytest.approx(356.2e3, rel=1e-3)
    sigma = theory.outer_fibre_stress(P_h, 0.0048, 0.14, dr_f, 9.97e-6)
    assert sigma == pytest.approx(125e6, rel=5e-3)
    assert sigma / 207e9 == pytest.approx(0.0006, rel=0.02)
    # the preset reproduces them (its A is 0.00471 m^2, from OD and I)
    p = theory.predict(field_case())
    assert p["P_h"] == pytest.approx(356.2e3, rel=1e-3)
    assert p["sigma_0"] == pytest.approx(125e6, rel=0.02)
    assert p["w"] == pytest.approx(315.0)
    assert 0.001 < p["xi_dr"] < 0.003


def test_bad_helical_choice():
    with pytest.raises(ValueError, match="helical = 'x'"):
        theory.helical_load(EI, W, 1e-3, "x")  # type: ignore[arg-type]
