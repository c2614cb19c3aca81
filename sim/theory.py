"""Closed-form theory of the paper (Miller et al. 2015): Eqs. 1-10 and 21-23.

One function per equation, in SI units, taking plain floats so that the
functions can be checked by hand: EI in N m^2, w in N/m, dr (radial clearance)
in m, forces in N, lengths in m. `predict(case)` evaluates them all for a case.

The helical-buckling load's prefactor is disputed in the literature. The paper
uses Chen et al. (1990), P_h = sqrt(2) P_s = 2 sqrt(2) sqrt(EI w / dr) (Eq. 3);
Wu and Juvkam-Wold (1993) give 2 (2 sqrt(2) - 1) sqrt(EI w / dr). Functions that
depend on P_h take `helical="chen"` (the default, the paper's) or `"wu"`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from sim.model import Case

Helical = Literal["chen", "wu"]

HELICAL_PREFACTOR: dict[str, float] = {
    "chen": 2 * math.sqrt(2),  # Chen et al. 1990, the paper's Eq. 3
    "wu": 2 * (2 * math.sqrt(2) - 1),  # Wu & Juvkam-Wold 1993
}


def _prefactor(helical: str) -> float:
    try:
        return HELICAL_PREFACTOR[helical]
    except KeyError:
        raise ValueError(
            f"helical = {helical!r}: allowed values {', '.join(map(repr, HELICAL_PREFACTOR))}"
        ) from None


def sinusoidal_load(EI: float, w: float, dr: float) -> float:
    """Eq. 1: P_s = 2 sqrt(EI w / dr), onset of sinusoidal buckling (Paslay & Bogy)."""
    return 2 * math.sqrt(EI * w / dr)


def sinusoidal_wavelength(EI: float, w: float, dr: float) -> float:
    """Eq. 2: lambda_s = 2 pi (EI dr / w)^(1/4), the wavelength at sinusoidal onset."""
    return 2 * math.pi * (EI * dr / w) ** 0.25


def helical_load(EI: float, w: float, dr: float, helical: Helical = "chen") -> float:
    """Eq. 3: P_h = sqrt(2) P_s (Chen 1990; `helical="wu"`: 2 (2 sqrt 2 - 1) sqrt(EI w/dr))."""
    return _prefactor(helical) * math.sqrt(EI * w / dr)


def helical_pitch_at_onset(EI: float, w: float, dr: float) -> float:
    """b_h = lambda_s / 2^(1/4), the helix pitch at onset (after Eq. 3)."""
    return sinusoidal_wavelength(EI, w, dr) / 2**0.25


def helical_load_from_pitch(EI: float, pitch: float) -> float:
    """Eq. 4: P_h+ = 8 pi^2 EI / b^2 (Lubinski & Althouse), load of a helix of pitch b."""
    return 8 * math.pi**2 * EI / pitch**2


def helical_pitch_from_load(EI: float, load: float) -> float:
    """Eq. 4 inverted: b = pi sqrt(8 EI / P_h+)."""
    return math.pi * math.sqrt(8 * EI / load)


def helical_contact_force(EI: float, dr: float, load: float) -> float:
    """Eq. 5: W_n = dr P^2 / (4 EI), wall force per length of a helix (Mitchell 1986)."""
    return dr * load**2 / (4 * EI)


def friction_force(mu: float, w: float, length: float) -> float:
    """Eq. 6: P = mu w l, injection force of a rod lying straight (or sinusoidal)."""
    return mu * w * length


def helical_initiation_length(
    EI: float, w: float, dr: float, mu: float, helical: Helical = "chen"
) -> float:
    """Eq. 7: l_h = P_h / (mu w) = (2 sqrt 2 / mu) sqrt(EI / (w dr)) with the paper's P_h.

    Frictionless (mu = 0): no axial load builds up (Eq. 6), so l_h = inf."""
    if mu == 0:
        return math.inf
    return helical_load(EI, w, dr, helical) / (mu * w)


def force_after_helix(
    length: float,
    EI: float,
    w: float,
    dr: float,
    mu: float,
    helical: Helical = "chen",
    self_weight: bool = False,
) -> float:
    """Eq. 8 integrated: the injection force P at injected length l.

    dP/ds = mu W_n(s) with W_n = w below l_h (Eq. 6) and, above it, the helical
    contact force of Eq. 5 (`self_weight=False`, which yields Eq. 9) or
    w + dr P^2 / (4 EI) (`self_weight=True`). Returns inf at and beyond lock-up.
    """
    l_h = helical_initiation_length(EI, w, dr, mu, helical)
    if length <= l_h:
        return friction_force(mu, w, length)
    p_h = helical_load(EI, w, dr, helical)
    a = dr / (4 * EI)
    s = length - l_h
    if not self_weight:
        # 1/P_h - 1/P = mu a s
        denom = 1 / p_h - mu * a * s
        return math.inf if denom <= 0 else 1 / denom
    # P = sqrt(w/a) tan(mu sqrt(a w) s + atan(P_h sqrt(a/w)))
    arg = mu * math.sqrt(a * w) * s + math.atan(p_h * math.sqrt(a / w))
    return math.inf if arg >= math.pi / 2 else math.sqrt(w / a) * math.tan(arg)


def lockup_length(
    EI: float, w: float, dr: float, mu: float, helical: Helical = "chen", self_weight: bool = False
) -> float:
    """Eq. 9: the injected length at which Eq. 8's force diverges.

    With the paper's assumptions (`self_weight=False`, Chen's P_h) this is
    l_l = (3 sqrt 2 / mu) sqrt(EI / (w dr)) = 1.5 l_h. With `self_weight=True`
    (W_n = w + dr P^2 / (4 EI)) the divergence comes earlier, at about 1.44 l_h.
    """
    l_h = helical_initiation_length(EI, w, dr, mu, helical)
    if mu == 0:
        return math.inf  # frictionless: no lock-up
    p_h = helical_load(EI, w, dr, helical)
    a = dr / (4 * EI)
    if not self_weight:
        return l_h + 1 / (mu * a * p_h)
    return l_h + (math.pi / 2 - math.atan(p_h * math.sqrt(a / w))) / (mu * math.sqrt(a * w))


def lockup_length_curved(
    EI: float, w: float, dr: float, mu: float, kappa_n: float, helical: Helical = "chen"
) -> float:
    """Eq. 10 (Zheng & Sarmad 2005): lock-up length of a rod of natural curvature kappa_n.

    l_l = P_h / (mu w) + 2 / (mu kappa_n) ln(1 + 2 EI kappa_n / (dr P_h)); kappa_n = 0
    recovers Eq. 9.
    """
    p_h = helical_load(EI, w, dr, helical)
    if mu == 0:
        return math.inf  # frictionless: no lock-up
    if kappa_n == 0:
        return p_h / (mu * w) + 4 * EI / (mu * dr * p_h)
    return p_h / (mu * w) + 2 / (mu * kappa_n) * math.log1p(2 * EI * kappa_n / (dr * p_h))


def helical_initiation_length_dimensionless(mu: float, xi_dr: float) -> float:
    """Eq. 21: l_h / lambda = sqrt(2) / (2 pi^2) / (mu xi_dr), for Chen's P_h."""
    if mu == 0:
        return math.inf
    return math.sqrt(2) / (2 * math.pi**2) / (mu * xi_dr)


def helical_load_dimensionless(P_h: float, EI: float, w: float, dr: float) -> float:
    """Eq. 22: P_h_bar = P_h sqrt(dr / (EI w)); the theory gives 2 sqrt 2."""
    return P_h * math.sqrt(dr / (EI * w))


def outer_fibre_stress(
    load: float, area: float, outer_diameter: float, dr: float, I: float
) -> float:
    """Eq. 23: sigma_0 = P / A + OD dr P / (4 I), outer-fibre stress of a helix (Lubinski)."""
    return load / area + outer_diameter * dr * load / (4 * I)


def predict(case: Case, helical: Helical = "chen") -> dict[str, float]:
    """All predictions for a case, keyed by the paper's symbols, in SI units."""
    rod = case.rod
    EI, w, dr, mu = rod.bending_stiffness, rod.weight_per_length, case.dr_m, case.friction.mu
    groups = case.groups()
    P_h = helical_load(EI, w, dr, helical)
    l_h = helical_initiation_length(EI, w, dr, mu, helical)
    sigma_0 = outer_fibre_stress(P_h, rod.area_m2, rod.diameter_m, dr, rod.second_moment_m4)
    out = {
        "EI": EI,
        "w": w,
        "dr": dr,
        "P_s": sinusoidal_load(EI, w, dr),
        "lambda_s": sinusoidal_wavelength(EI, w, dr),
        "P_h": P_h,
        "b_h": helical_pitch_at_onset(EI, w, dr),
        "l_h": l_h,
        "l_l": lockup_length(EI, w, dr, mu, helical),
        "l_l_self_weight": lockup_length(EI, w, dr, mu, helical, self_weight=True),
        "l_l_curved": lockup_length_curved(EI, w, dr, mu, rod.natural_curvature_1_m, helical),
        "l_h_bar": l_h / groups["lambda"],
        "l_h_bar_eq21": helical_initiation_length_dimensionless(mu, groups["xi_dr"]),
        "P_h_bar": helical_load_dimensionless(P_h, EI, w, dr),
        "W_n_at_P_h": helical_contact_force(EI, dr, P_h),
        "sigma_0": sigma_0,
        "epsilon_0": sigma_0 / rod.youngs_modulus_pa,
        "v_sound": rod.bar_sound_speed,
    }
    out.update(groups)
    return out
