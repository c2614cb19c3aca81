"""The explicit time step's stability limit (facts file, "Numerics").

Three modes bound the step of the symplectic-Euler integrator (dt < 2 / omega):

* the axial wave across one element, omega_ax = 2 c / dx with c = sqrt(E / rho);
* the shear-rotation mode of one element, omega_sh = 2 c_shear / r with
  c_shear = sqrt(G / rho), independent of dx (it is what blows up first for a
  rod of 100 elements per metre at dt = 0.5 dx / c); it falls as
  1 / sqrt(numerics.rotary_inertia_scale);
* the wall's penalty spring on a node, omega_c = sqrt(k / (rho A)), at the
  stiffness of its stiff branch beyond the knee (numerics.wall_stiffening x k).

`numerics.mass_scale` s multiplies all the inertia (not the weight): each omega
falls as 1 / sqrt(s).

They are combined as dt_crit = 2 / sqrt(omega_ax^2 + omega_sh^2 + omega_c^2),
then reduced for viscous terms (Kelvin-Voigt damping tau and the contact
damping C): a damped explicit oscillator is stable for dt < 2 (sqrt(1 + z^2) -
z) / omega where z = omega tau / 2 is its damping ratio.

That stated limit is not the true one: the wall's friction moment on the
cross-sections (whose rotary inertia is small) adds a mode it does not count,
and results go wrong, without blowing up, well below it. Measured with
benchmarks/measure_dt_bound.py (l_h, P_h, l_l against dt / dt_crit, seeds 0-2;
README, "Validation"): at D = 12 mm (5 mm elements) results agree up to 0.65
of dt_crit and drift from 0.70 (l_l 1.09-1.13 m against 1.00-1.07 m), are
wrong at 0.76 (l_h 1.16-1.22 m against 0.84-0.87 m) and at 0.99 (l_h 1.4-1.6 m,
no lock-up); at D = 6.6 mm they drift from 0.60-0.65; at D = 21.7 mm from
0.85; with 2.5 mm elements at D = 12 mm from 0.76; with a 10x stiffer wall
(contact_phi = 1e-5) not up to 0.76. `TRUE_FRACTION` = 0.55 is
below every measured onset: a step above it (numerics.dt_s, or dt_safety) is
refused. The run-time monitor (`sim.engine.symptoms`) watches for the
symptoms besides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.errors import ConfigError
from sim.model import MAX_DT_SAFETY, Case

TRUE_FRACTION = MAX_DT_SAFETY
"""The fraction of the stated limit up to which results were measured to be
right in every case tried (0.55; the model's numerics.dt_safety allows no more)."""


@dataclass(frozen=True)
class StepLimit:
    """The limits behind the automatic step, all in seconds or rad/s."""

    omega_axial: float
    omega_shear: float
    omega_contact: float
    damping_ratio: float
    dt_crit_s: float

    def describe(self) -> str:
        return (
            f"stability limit {self.dt_crit_s:.3g} s (axial wave {2 / self.omega_axial:.3g} s, "
            f"shear-rotation {2 / self.omega_shear:.3g} s, contact "
            f"{2 / self.omega_contact if self.omega_contact > 0 else math.inf:.3g} s, "
            f"damping ratio {self.damping_ratio:.2g})"
        )


def contact_damping_ratio(restitution: float) -> float:
    """zeta of a spring-dashpot impact with coefficient of restitution e (Eq. 17)."""
    if restitution <= 0.0:
        return 1.0
    ln_e = math.log(restitution)
    return -ln_e / math.sqrt(math.pi**2 + ln_e**2)


def step_limit(case: Case, element_length_m: float | None = None) -> StepLimit:
    """The stability limit of `case` at its element length (or the one given)."""
    rod = case.rod
    dx = case.numerics.element_length_m if element_length_m is None else element_length_m
    c = rod.bar_sound_speed
    c_shear = math.sqrt(rod.shear_modulus / rod.density_kg_m3)
    num = case.numerics
    omega_ax = 2 * c / dx * math.sqrt(num.axial_stiffness_scale)
    omega_sh = (
        2 * c_shear / rod.radius_m * math.sqrt(num.shear_stiffness_scale / num.rotary_inertia_scale)
    )
    # the wall's stiffest branch (beyond the knee, numerics.wall_stiffening x k); its
    # damping C is the one made for k, so the viscous rate C / 2m = zeta_c omega(k)
    omega_c0 = math.sqrt(case.contact_stiffness_n_m2 / rod.mass_per_length)
    omega_c = omega_c0 * math.sqrt(num.wall_stiffening)
    omega2 = omega_ax**2 + omega_sh**2 + omega_c**2
    # The shear wave (GA on the nodes' mass) and the torsional wave (GJ on the
    # sections' polar inertia) across one element, 2 c_shear / dx, are slower than
    # the axial wave 2 c / dx (c_shear < c): the measured rule above does not count
    # them. Stiffened (numerics.shear_stiffness_scale, twist_stiffness_scale > 1)
    # they can be the fastest modes, and are added.
    if num.shear_stiffness_scale > 1.0:
        omega2 += (2 * c_shear / dx) ** 2 * num.shear_stiffness_scale
    if num.twist_stiffness_scale > 1.0:
        omega2 += (2 * c_shear / dx) ** 2 * num.twist_stiffness_scale / num.rotary_inertia_scale
    # mass scaling (numerics.mass_scale: all the inertia, not the weight) slows every mode
    slow = 1 / math.sqrt(num.mass_scale)
    omega_ax, omega_sh, omega_c, omega_c0 = (
        w * slow for w in (omega_ax, omega_sh, omega_c, omega_c0)
    )
    omega = math.sqrt(omega2) * slow
    zeta = omega * num.material_damping_s / 2
    zeta += contact_damping_ratio(num.restitution) * omega_c0 / omega
    dt_crit = 2 / omega * (math.sqrt(1 + zeta**2) - zeta)
    return StepLimit(omega_ax, omega_sh, omega_c, zeta, dt_crit)


def choose_dt(case: Case, element_length_m: float | None = None) -> float:
    """The time step: `numerics.dt_s` if set (refused beyond TRUE_FRACTION of the
    stated limit, where results were measured to go wrong), else the limit times
    `numerics.dt_safety`."""
    lim = step_limit(case, element_length_m)
    dt = case.numerics.dt_s
    if dt is None:
        return lim.dt_crit_s * min(case.numerics.dt_safety, TRUE_FRACTION)
    bound = TRUE_FRACTION * lim.dt_crit_s
    if dt > bound:
        raise ConfigError(
            f"numerics.dt_s = {dt!r}: allowed range (0, {bound:.4g}] ({TRUE_FRACTION:g} of the "
            f"{lim.describe()}: above it results go silently wrong; leave it unset for the "
            "automatic step)"
        )
    return dt


def zigzag_load_n(case: Case, element_length_m: float | None = None) -> float:
    """The compressive force at which the discretised rod buckles element by
    element (nodes alternating sideways, a mode the smooth rod does not have):
    the bending of the Voronoi points, 4 EI / l0^2, in series with the shear of
    the elements, GA. 0.78 N at 5 mm elements, 1.84 N at 2.5 mm, 2.79 N at 1.25 mm
    for the paper's rod; past lock-up in the narrowest pipe P reaches 1.3-1.5 N."""
    rod = case.rod
    el = case.numerics.element_length_m if element_length_m is None else element_length_m
    bend = 4 * rod.bending_stiffness / el**2
    shear = rod.shear_modulus * math.pi * rod.radius_m**2
    return bend * shear / (bend + shear)


def element_for_load(case: Case, force_n: float, margin: float = 1.5) -> float | None:
    """The longest element whose zig-zag load is `margin` x `force_n`, or None when
    no element length gets there (the load is beyond GA / margin)."""
    rod = case.rod
    shear = rod.shear_modulus * math.pi * rod.radius_m**2
    need = margin * force_n
    if need >= shear:
        return None
    bend = need * shear / (shear - need)  # 4 EI / l0^2
    return math.sqrt(4 * rod.bending_stiffness / bend)
