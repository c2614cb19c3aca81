"""Cases chosen by their dimensionless groups (Table 1 of the paper).

A study may ask for xi_r = r / lambda and xi_dr = dr / lambda instead of sizes.
The length scale lambda is kept (`lambda_m`, default the base case's: the lab
scale, so that the engine's absolute tolerances and the paper's 2 cm window for
P_h keep their meaning), and the rod's Young's modulus is solved from Eq. 2 with
EI / w = E r^2 / (4 rho g) for a solid rod:

    r = xi_r lambda,  dr = xi_dr lambda,  E = 4 rho g (lambda / 2 pi)^4 / (r^2 dr).

`eta` sets the injection speed v = eta sqrt(E / rho); where that exceeds the
rig's 0.20 m/s and lambda_m was not given, lambda shrinks until it fits (the
wave speed scales as sqrt(lambda) at fixed xi_r, xi_dr). The cost of a run to l_h
does not depend on lambda: its number of steps scales as 1 / (eta xi_r) times
(l_h / lambda) (section 4.3).
"""

from __future__ import annotations

import math
from typing import Any

from sim.errors import ConfigError
from sim.model import G_STANDARD, RIG_MAX_SPEED_M_S, Case
from sim.theory import lockup_length

DIMENSIONLESS_KEYS = ("xi_r", "xi_dr", "eta", "lambda_m", "kappa_n_bar", "elements_per_lambda")


def modulus_for(rho: float, lam: float, r: float, dr: float) -> float:
    """Young's modulus giving wavelength `lam` (Eq. 2) for a solid rod of radius r."""
    return 4 * rho * G_STANDARD * (lam / (2 * math.pi)) ** 4 / (r**2 * dr)


def _check(key: str, value: Any, lo: float, hi: float) -> float:
    v = float(value)
    if not lo < v < hi:
        raise ConfigError(f"{key} = {value!r}: allowed range ({lo:g}, {hi:g})")
    return v


def _sized(case: Case, targets: dict[str, Any], lam: float) -> dict[str, Any]:
    """Overrides giving (xi_r, xi_dr) at wavelength `lam`, or none."""
    if "xi_r" not in targets:
        return {}
    xi_r = _check("xi_r", targets["xi_r"], 0, 1)
    xi_dr = _check("xi_dr", targets["xi_dr"], 0, 1)
    lam = _check("lambda_m", lam, 0, math.inf)
    r, dr = xi_r * lam, xi_dr * lam
    over: dict[str, Any] = {
        "rod.diameter_m": 2 * r,
        "rod.inner_diameter_m": 0.0,
        "rod.shear_modulus_pa": None,
        "rod.youngs_modulus_pa": modulus_for(case.rod.density_kg_m3, lam, r, dr),
        "pipe.inner_diameter_m": 2 * (r + dr),
        "injection.target_length_m": 1e-3,
        # provisional, so that the sized case resolves lambda; the caller's element
        # length (or elements_per_lambda) decides in the end
        "numerics.element_length_m": min(case.numerics.element_length_m, lam / 4),
    }
    sized = case.with_overrides(over)
    reach = 2 * lockup_length(
        sized.rod.bending_stiffness, sized.rod.weight_per_length, sized.dr_m, sized.friction.mu
    )
    over.update({"pipe.length_m": reach, "rod.spool_length_m": reach,
                 "injection.target_length_m": reach})  # fmt: skip
    return over


def apply_dimensionless(case: Case, targets: dict[str, Any]) -> Case:
    """Resolve the dimensionless keys of a study case into fields of the data model.

    xi_r and xi_dr (both or neither), at lambda_m: rod and pipe diameters, Young's
    modulus, a pipe and spool long enough for 2 x Eq. 9; eta: the speed;
    kappa_n_bar = kappa_n lambda: the natural curvature; elements_per_lambda: the
    element length.
    """
    unknown = set(targets) - set(DIMENSIONLESS_KEYS)
    if unknown:
        raise ConfigError(
            f"{sorted(unknown)[0]}: unknown dimensionless key "
            f"(allowed: {', '.join(DIMENSIONLESS_KEYS)})"
        )
    if ("xi_r" in targets) != ("xi_dr" in targets):
        raise ConfigError("xi_r and xi_dr: give both or neither")
    if "lambda_m" in targets and "xi_r" not in targets:
        raise ConfigError("lambda_m: only with xi_r and xi_dr")
    lam = float(targets.get("lambda_m", case.wavelength_m))
    over = _sized(case, targets, lam)
    sized = case.with_overrides(over) if over else case
    if "eta" in targets:
        eta = _check("eta", targets["eta"], 0, 1)
        v = eta * sized.rod.bar_sound_speed
        if v > RIG_MAX_SPEED_M_S and "xi_r" in targets and "lambda_m" not in targets:
            # c scales as sqrt(lambda) at fixed xi_r, xi_dr: shrink lambda to fit the speed range
            lam *= (RIG_MAX_SPEED_M_S / v) ** 2
            over = _sized(case, targets, lam)
            sized = case.with_overrides(over)
            v = eta * sized.rod.bar_sound_speed
        if v > RIG_MAX_SPEED_M_S * (1 + 1e-9):
            raise ConfigError(
                f"eta = {eta!r}: needs v = {v:.3g} m/s, allowed range (0, {RIG_MAX_SPEED_M_S}]; "
                "lower eta or lambda_m"
            )
        over["injection.speed_m_s"] = min(v, RIG_MAX_SPEED_M_S)
    lam = sized.wavelength_m
    if "kappa_n_bar" in targets:
        over["rod.natural_curvature_1_m"] = float(targets["kappa_n_bar"]) / lam
    if "elements_per_lambda" in targets:
        n = float(targets["elements_per_lambda"])
        if n < 4:
            raise ConfigError(f"elements_per_lambda = {n!r}: allowed range [4, inf)")
        over["numerics.element_length_m"] = lam / n
    elif "numerics.element_length_m" in over:
        # no elements_per_lambda: the case's own element length (refused if too coarse)
        over["numerics.element_length_m"] = case.numerics.element_length_m
    return case.with_overrides(over) if over else case
