"""From a desktop-scale simulation to the field (paper section 5.4).

A study with `field = "<preset>"` simulates a case with the field case's xi_dr
and mu (the groups that matter, section 4.3); the dimensionless results
l_h / lambda, l_l / lambda and P_h_bar (Eq. 22) are then scaled back with the
field case's lambda and sqrt(EI w / dr), and the outer-fibre stress at helical
onset follows from Eq. 23.
"""

from __future__ import annotations

import math
from typing import Any

from sim import theory
from sim.model import Case


def field_report(row: dict[str, Any], field: Case) -> dict[str, Any]:
    """Field-unit predictions from one results row (floats, NaN if absent)."""

    def num(key: str) -> float:
        value = row.get(key)
        return float(value) if value not in (None, "") else math.nan

    th = theory.predict(field)
    lam, EI, w, dr = th["lambda"], th["EI"], th["w"], th["dr"]
    # lock-up: self-contact (the simulation's definition), else the tip stop (the experiment's)
    l_l_sim, l_l_kind = num("l_l_self_contact_m"), "self-contact"
    if math.isnan(l_l_sim):
        l_l_sim, l_l_kind = num("l_l_tip_stop_m"), "tip stop"
    rod = field.rod
    P_h = num("P_h_bar") * math.sqrt(EI * w / dr)
    sigma = theory.outer_fibre_stress(P_h, rod.area_m2, rod.diameter_m, dr, rod.second_moment_m4)
    return {
        "xi_dr_field": th["xi_dr"],
        "xi_dr_sim": num("xi_dr"),
        "l_h_m": num("l_h_bar") * lam,
        "l_h_theory_m": th["l_h"],
        "l_l_m": l_l_sim / num("lambda_m") * lam,
        "l_l_kind": l_l_kind,
        "l_l_theory_m": th["l_l"],
        "P_h_n": P_h,
        "P_h_theory_n": th["P_h"],
        "sigma_0_pa": sigma,
        "sigma_0_theory_pa": th["sigma_0"],
        "epsilon_0": sigma / rod.youngs_modulus_pa,
    }
