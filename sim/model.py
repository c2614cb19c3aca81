"""The shared data model: rod, pipe, friction, injection, numerics, and the case.

Frozen dataclasses in SI units, validated on construction, loadable from and
savable to TOML. Every field's allowed range is declared once, beside the field,
and one validator enforces it with a one-line `ConfigError` naming the field,
the value and the range:

    >>> Rod(youngs_modulus_pa=-1.0)
    Traceback (most recent call last):
    sim.errors.ConfigError: rod.youngs_modulus_pa = -1.0: allowed range (0, 1e+13]

A TOML case file has one table per section (all optional, defaults from the
paper's Fig. 3 case)::

    name = "my case"
    [rod]
    diameter_m = 3.16e-3
    [pipe]
    inner_diameter_m = 12.0e-3
    [friction]
    dynamic = 0.54
    [injection]
    speed_m_s = 0.1
    [numerics]
    element_length_m = 5e-3
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import tomli_w
from pydantic import ConfigDict, TypeAdapter, ValidationError

from sim import theory
from sim.errors import ConfigError

G_STANDARD = 9.80665
"""Standard gravity, m/s^2."""

FRAME_RATE_HZ = 60000 / 1001
"""The camera's nominal NTSC rate, 59.94 fps (never write 59.94 by hand)."""

MAX_DT_SAFETY = 0.55
"""The largest fraction of the stated stability limit at which the engine's results
were measured to be right in every case tried (sim/engine/stability.py)."""

RIG_MAX_SPEED_M_S = 0.20
"""Fastest injection the rig's injectors can drive (paper section 3.1)."""


def _range(
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    optional: bool = False,
) -> dict[str, Any]:
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "optional": optional}


def num(default: float | None, doc: str, **rng: Any) -> Any:
    """A numeric field with its allowed range and a one-line description."""
    return field(default=default, metadata={"doc": doc, **_range(**rng)})


def choice(default: str, doc: str, options: tuple[str, ...]) -> Any:
    """A string field restricted to `options`."""
    return field(default=default, metadata={"doc": doc, "options": options})


def _fmt_range(m: Mapping[str, Any]) -> str:
    def f(x: float) -> str:
        if isinstance(x, int):
            return str(x)
        return "inf" if x == math.inf else "-inf" if x == -math.inf else f"{x:g}"

    left = "(" if m["lo_open"] or m["lo"] == -math.inf else "["
    right = ")" if m["hi_open"] or m["hi"] == math.inf else "]"
    return f"{left}{f(m['lo'])}, {f(m['hi'])}{right}"


_STRICT = ConfigDict(strict=True)
_KINDS = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}


@functools.cache
def _adapters(cls: type) -> dict[str, tuple[TypeAdapter[Any], str]]:
    """Per field: a strict pydantic validator of its declared type, and that type in words.

    Strict: no coercion, so "no" is not a bool, 2.5 not an int, "5" not a number,
    True not a number; an int is a number (and becomes a float)."""
    hints = typing.get_type_hints(cls)
    out: dict[str, tuple[TypeAdapter[Any], str]] = {}
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        args = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
        kind = " or ".join(_KINDS.get(a, getattr(a, "__name__", str(a))) for a in args)
        if type(None) in typing.get_args(hint):
            kind += " (or unset)"
        out[f.name] = (TypeAdapter(hint, config=_STRICT), kind)
    return out


def short_repr(value: Any, limit: int = 40) -> str:
    """repr(value), cut to `limit` characters (a 401-digit integer is one line)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[: limit - 12]}... ({len(text)} chars)"


def check_type(name: str, value: Any, adapter: TypeAdapter[Any], kind: str, rng: str = "") -> Any:
    """`value` validated (strictly) against a field's type; ConfigError naming the
    field, the value and what is allowed otherwise."""
    if type(value).__module__ == "numpy" and hasattr(value, "item"):
        value = value.item()  # numpy scalars from a study's grid are plain numbers
    try:
        return adapter.validate_python(value)
    except ValidationError:
        where = f" in {rng}" if rng else ""
        raise ConfigError(f"{name} = {short_repr(value)}: must be {kind}{where}") from None


def _validate(obj: Any) -> None:
    """Check every field of a model dataclass: its type, then its declared range."""
    section = obj.SECTION
    adapters = _adapters(type(obj))  # type: ignore[arg-type]
    for f in dataclasses.fields(obj):
        m = f.metadata
        name = f"{section}.{f.name}"
        adapter, kind = adapters[f.name]
        rng = _fmt_range(m) if "lo" in m else ""
        if "options" in m:
            rng = ", ".join(map(repr, m["options"]))
        value = check_type(name, getattr(obj, f.name), adapter, kind, rng)
        object.__setattr__(obj, f.name, value)
        if "options" in m:
            if value not in m["options"]:
                raise ConfigError(
                    f"{name} = {short_repr(value)}: allowed values "
                    f"{', '.join(map(repr, m['options']))}"
                )
            continue
        if "lo" not in m:
            continue
        if value is None:
            if m["optional"]:
                continue
            raise ConfigError(f"{name} is required: allowed range {_fmt_range(m)}")
        try:
            v = float(value)
        except OverflowError:  # an integer of hundreds of digits
            v = math.inf if value > 0 else -math.inf
        too_low = v < m["lo"] or (m["lo_open"] and v == m["lo"])
        too_high = v > m["hi"] or (m["hi_open"] and v == m["hi"])
        if not math.isfinite(v) or too_low or too_high:
            raise ConfigError(f"{name} = {short_repr(value)}: allowed range {_fmt_range(m)}")


class Section:
    """Mixin: validation on construction and dict round trip for one TOML table."""

    SECTION: ClassVar[str]

    def __post_init__(self) -> None:
        _validate(self)

    def to_dict(self) -> dict[str, Any]:
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
            if getattr(self, f.name) is not None
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Any:
        known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        if not isinstance(data, Mapping):
            raise ConfigError(
                f"{cls.SECTION} = {short_repr(data)}: must be a table [{cls.SECTION}] "
                f"of fields ({', '.join(sorted(known))})"
            )
        for key in data:
            if key not in known:
                raise ConfigError(
                    f"{cls.SECTION}.{key}: unknown key (allowed: {', '.join(sorted(known))})"
                )
        return cls(**dict(data))


@dataclass(frozen=True)
class Rod(Section):
    """The injected rod: a solid cylinder, or a tube when `inner_diameter_m` > 0.

    Defaults are the paper's VPS rod (section 3.2).
    """

    SECTION: ClassVar[str] = "rod"

    diameter_m: float = num(3.16e-3, "outer diameter d", lo=0, hi=1, lo_open=True)
    youngs_modulus_pa: float = num(1.29e6, "Young's modulus E", lo=0, hi=1e13, lo_open=True)
    poisson_ratio: float = num(0.5, "Poisson ratio nu", lo=-1, hi=0.5, lo_open=True)
    shear_modulus_pa: float | None = num(
        None,
        "shear modulus G (overrides the Poisson ratio when set)",
        lo=0,
        hi=1e13,
        lo_open=True,
        optional=True,
    )
    density_kg_m3: float = num(
        1210.0, "volumetric mass rho (effective, i.e. buoyed)", lo=0, hi=1e5, lo_open=True
    )
    natural_curvature_1_m: float = num(0.0, "natural curvature kappa_n", lo=0, hi=1e4)
    curvature_plane_rad: float = num(
        0.0,
        "angle of the natural curvature's plane about the rod axis, from d1",
        lo=-math.pi,
        hi=math.pi,
    )
    inner_diameter_m: float = num(0.0, "bore of a tubular rod (0: solid)", lo=0)
    spool_length_m: float = num(
        3.0, "rod length available on the spool", lo=0, hi=1e5, lo_open=True
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.inner_diameter_m >= self.diameter_m:
            raise ConfigError(
                f"rod.inner_diameter_m = {self.inner_diameter_m!r}: allowed range "
                f"[0, rod.diameter_m = {self.diameter_m!r})"
            )
        if self.shear_modulus_pa is not None:
            nu = self.youngs_modulus_pa / (2 * self.shear_modulus_pa) - 1
            if not -1 < nu <= 0.5:
                raise ConfigError(
                    f"rod.shear_modulus_pa = {self.shear_modulus_pa!r}: implies a Poisson ratio "
                    f"{nu:.3g}; allowed range [E/3, inf) = [{self.youngs_modulus_pa / 3:g}, inf)"
                )

    # Derived quantities (SI).
    @property
    def radius_m(self) -> float:
        return self.diameter_m / 2

    @property
    def area_m2(self) -> float:
        return math.pi / 4 * (self.diameter_m**2 - self.inner_diameter_m**2)

    @property
    def second_moment_m4(self) -> float:
        """I, the second moment of area about a diameter."""
        return math.pi / 64 * (self.diameter_m**4 - self.inner_diameter_m**4)

    @property
    def polar_moment_m4(self) -> float:
        """J = 2 I for a circular section."""
        return 2 * self.second_moment_m4

    @property
    def shear_modulus(self) -> float:
        """G, given or from E / (2 (1 + nu))."""
        if self.shear_modulus_pa is not None:
            return self.shear_modulus_pa
        return self.youngs_modulus_pa / (2 * (1 + self.poisson_ratio))

    @property
    def nu(self) -> float:
        """The Poisson ratio of Table 1, nu = E / (2 G) - 1."""
        return self.youngs_modulus_pa / (2 * self.shear_modulus) - 1

    @property
    def bending_stiffness(self) -> float:
        """EI, N m^2."""
        return self.youngs_modulus_pa * self.second_moment_m4

    @property
    def torsional_stiffness(self) -> float:
        """GJ, N m^2."""
        return self.shear_modulus * self.polar_moment_m4

    @property
    def mass_per_length(self) -> float:
        """m = rho A, kg/m."""
        return self.density_kg_m3 * self.area_m2

    @property
    def weight_per_length(self) -> float:
        """w = rho g A, N/m."""
        return self.mass_per_length * G_STANDARD

    @property
    def bar_sound_speed(self) -> float:
        """sqrt(E / rho), m/s: the velocity scale of Table 1."""
        return math.sqrt(self.youngs_modulus_pa / self.density_kg_m3)


@dataclass(frozen=True)
class Pipe(Section):
    """The constraining pipe. Defaults: the paper's D = 12.0 mm glass pipe."""

    SECTION: ClassVar[str] = "pipe"

    inner_diameter_m: float = num(12.0e-3, "inner diameter D", lo=0, hi=2, lo_open=True)
    length_m: float = num(2.46, "pipe length L", lo=0, hi=1e5, lo_open=True)
    inclination_rad: float = num(
        0.0,
        "inclination of the axis above horizontal (the paper: 0)",
        lo=-math.pi / 2,
        hi=math.pi / 2,
    )

    def radial_clearance_m(self, rod: Rod) -> float:
        """dr = (D - d) / 2."""
        return (self.inner_diameter_m - rod.diameter_m) / 2


@dataclass(frozen=True)
class Friction(Section):
    """Coulomb friction between rod surface and pipe wall (paper Eq. 18).

    `static` defaults to `dynamic`; the lateral coefficients default to the axial
    ones (isotropic friction, as in all of the paper's runs).
    """

    SECTION: ClassVar[str] = "friction"

    dynamic: float = num(0.54, "dynamic (sliding) coefficient mu", lo=0, hi=5)
    static: float | None = num(
        None, "static coefficient (default: dynamic)", lo=0, hi=5, optional=True
    )
    lateral_dynamic: float | None = num(
        None,
        "dynamic coefficient across the pipe axis (default: dynamic)",
        lo=0,
        hi=5,
        optional=True,
    )
    lateral_static: float | None = num(
        None,
        "static coefficient across the pipe axis (default: static)",
        lo=0,
        hi=5,
        optional=True,
    )
    rod_on_rod: float | None = num(
        None,
        "coefficient of the rod sliding on itself (default: dynamic)",
        lo=0,
        hi=5,
        optional=True,
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mu_static_axial < self.dynamic:
            raise ConfigError(
                f"friction.static = {self.static!r}: allowed range "
                f"[friction.dynamic = {self.dynamic!r}, 5]"
            )
        if self.mu_static_lateral < self.mu_dynamic_lateral:
            raise ConfigError(
                f"friction.lateral_static = {self.lateral_static!r}: allowed range "
                f"[lateral dynamic = {self.mu_dynamic_lateral!r}, 5]"
            )

    @property
    def mu(self) -> float:
        """The single coefficient of the scaling analysis (Table 1): the dynamic one."""
        return self.dynamic

    @property
    def mu_dynamic_axial(self) -> float:
        return self.dynamic

    @property
    def mu_static_axial(self) -> float:
        return self.dynamic if self.static is None else self.static

    @property
    def mu_dynamic_lateral(self) -> float:
        return self.dynamic if self.lateral_dynamic is None else self.lateral_dynamic

    @property
    def mu_rod_on_rod(self) -> float:
        return self.dynamic if self.rod_on_rod is None else self.rod_on_rod

    @property
    def mu_static_lateral(self) -> float:
        if self.lateral_static is not None:
            return self.lateral_static
        return max(self.mu_static_axial, self.mu_dynamic_lateral)


@dataclass(frozen=True)
class Injection(Section):
    """The injector's command: a constant speed until a target length (or
    lock-up), then optionally a feed hold and a withdrawal."""

    SECTION: ClassVar[str] = "injection"

    speed_m_s: float = num(0.1, "injection speed v", lo=0, hi=RIG_MAX_SPEED_M_S, lo_open=True)
    target_length_m: float = num(
        2.4, "stop injecting at this injected length", lo=0, hi=1e5, lo_open=True
    )
    hold_s: float = num(0.0, "then hold the feed this long (the rod relaxes at rest)", lo=0, hi=1e4)
    withdraw_speed_m_s: float = num(
        0.0,
        "then pull the rod back out at this speed (0: no withdrawal)",
        lo=0,
        hi=RIG_MAX_SPEED_M_S,
    )
    withdraw_to_m: float = num(0.0, "withdraw until this injected length is left", lo=0, hi=1e5)


@dataclass(frozen=True)
class Numerics(Section):
    """Settings of the simulator (discretisation, contact, imperfection, output)."""

    SECTION: ClassVar[str] = "numerics"

    element_length_m: float = num(5e-3, "reference length of one rod element", lo=0, lo_open=True)
    dt_s: float | None = num(
        None,
        "time step (default: automatic from the stability limits)",
        lo=0,
        lo_open=True,
        optional=True,
    )
    dt_safety: float = num(
        0.5,
        "fraction of the stability limit used by the automatic step",
        lo=0,
        hi=MAX_DT_SAFETY,
        lo_open=True,
    )
    contact_law: str = choice(
        "linear", "wall contact: Eq. 20 (linear) or Eq. 16 (line)", ("linear", "line")
    )
    contact_phi: float = num(
        1e-4, "phi: sink under self-weight relative to dr (Table 1)", lo=0, hi=0.1, lo_open=True
    )
    wall_stiffening: float = num(
        1.0,
        "factor on the wall's k beyond the knee penetration (a barrier for the loads past "
        "lock-up; 1, the default: Eq. 20 throughout)",
        lo=1,
        hi=100,
    )
    wall_knee_fraction: float = num(
        0.02, "penetration, relative to d, beyond which the wall stiffens", lo=0, hi=1
    )
    restitution: float = num(0.1, "coefficient of restitution of wall impacts (Eq. 17)", lo=0, hi=1)
    injector: str = choice(
        "clamped", "injector condition: Eq. 14 clamp, or pinned", ("clamped", "pinned")
    )
    material_damping_s: float = num(0.0, "Kelvin-Voigt retardation time (0: off)", lo=0, hi=1)
    rotary_inertia_scale: float = num(
        1.0,
        "factor on the cross-sections' rotary inertia (> 1 lifts the shear-rotation step limit)",
        lo=1,
        hi=1e4,
    )
    mass_scale: float = num(
        1.0,
        "factor on the rod's inertia, translational and rotary, with its weight unchanged "
        "(mass scaling: > 1 lifts every step limit by its square root; statics unchanged, "
        "the dynamics slowed as by a faster injection); a measurement knob, not a safe "
        "speed-up: at 2-6.25 it moved Fig. 8's l_h by -12 to +8 % (README, speed of the studies)",
        lo=1,
        hi=100,
    )
    axial_stiffness_scale: float = num(
        1.0,
        "factor on the rod's axial stiffness EA alone (> 1 towards an inextensible rod, "
        "the step shrinks as 1 / sqrt of it; softening it to lift the step moved Fig. 8's "
        "l_h by +12 to +27 %, so it is not allowed: README, speed of the studies)",
        lo=1,
        hi=1e4,
    )
    shear_stiffness_scale: float = num(
        1.0,
        "factor on the shear stiffness GA alone (large: towards the unshearable Kirchhoff rod; "
        "the step shrinks as 1 / sqrt of it, unless numerics.rotary_inertia_scale grows with it)",
        lo=1,
        hi=1e6,
    )
    twist_stiffness_scale: float = num(
        1.0,
        "factor on the torsional stiffness GJ alone (large: twist suppressed; small: twist "
        "free; above E / G the torsional wave shortens the step)",
        lo=1e-3,
        hi=1e4,
    )
    max_strain: float = num(
        0.5, "blow-up bound on any stretch or shear strain", lo=0, hi=10, lo_open=True
    )
    top_height_fraction: float = num(
        0.95,
        "z / dr above which a node has reached the top (helical initiation)",
        lo=0,
        hi=1,
        lo_open=True,
    )
    max_time_s: float | None = num(
        None,
        "end the run at this simulated time (default: 1.5 target length / speed)",
        lo=0,
        lo_open=True,
        optional=True,
    )
    seed: int = num(0, "seed of the random imperfection", lo=0, hi=2**64 - 1)
    imperfection: float = num(0.05, "peak lateral perturbation force relative to w", lo=0, hi=10)
    imperfection_decay_s: float = num(
        1.0, "e-folding time of the perturbation", lo=0, hi=1e6, lo_open=True
    )
    imperfection_curvature_1_m: float = num(
        0.0,
        "rms of a seeded, stress-free random natural curvature (manufacturing imperfection; "
        "0: none)",
        lo=0,
        hi=1e3,
    )
    imperfection_correlation_m: float = num(
        0.05,
        "correlation length of that curvature (Gaussian correlation exp(-s^2 / 2 l^2))",
        lo=0,
        hi=1e3,
        lo_open=True,
    )
    snapshot_rate_hz: float = num(
        FRAME_RATE_HZ, "rate of centreline snapshots", lo=0, hi=1e4, lo_open=True
    )
    force_rate_hz: float = num(
        1000.0, "rate of the injection force output", lo=0, hi=1e5, lo_open=True
    )
    stop_at_lockup: bool = field(default=True, metadata={"doc": "stop when lock-up is found"})
    self_contact: bool = field(
        default=True,
        metadata={
            "doc": "contact of the rod with itself (off: the run ends at the first "
            "self-contact, as the paper's simulation did)"
        },
    )
    self_contact_stiffness: float = num(
        10.0,
        "rod-on-rod penalty stiffness per length over the wall's k (Eq. 20)",
        lo=0,
        hi=100,
        lo_open=True,
    )
    lockup_overrun_m: float = num(
        0.2,
        "with self-contact and stop_at_lockup: inject this far past lock-up (tip stop)",
        lo=0,
        hi=1e5,
    )


SECTIONS: dict[str, type[Section]] = {
    c.SECTION: c for c in (Rod, Pipe, Friction, Injection, Numerics)
}


_NAME: TypeAdapter[str] = TypeAdapter(str, config=_STRICT)


@dataclass(frozen=True)
class Case:
    """One experiment or simulation: everything needed to run it."""

    name: str = "paper-D12.0"
    rod: Rod = field(default_factory=Rod)
    pipe: Pipe = field(default_factory=Pipe)
    friction: Friction = field(default_factory=Friction)
    injection: Injection = field(default_factory=Injection)
    numerics: Numerics = field(default_factory=Numerics)

    def __post_init__(self) -> None:
        name = check_type("name", self.name, _NAME, "a string")
        object.__setattr__(self, "name", name)
        for section, cls in SECTIONS.items():
            if not isinstance(getattr(self, section), cls):
                raise ConfigError(
                    f"{section} = {short_repr(getattr(self, section))}: must be a "
                    f"sim.model.{cls.__name__}"
                )
        if self.pipe.inner_diameter_m <= self.rod.diameter_m:
            raise ConfigError(
                f"pipe.inner_diameter_m = {self.pipe.inner_diameter_m!r}: allowed range "
                f"(rod.diameter_m = {self.rod.diameter_m!r}, inf) (the rod must fit the pipe)"
            )
        reach = min(self.pipe.length_m, self.rod.spool_length_m)
        if self.injection.target_length_m > reach:
            raise ConfigError(
                f"injection.target_length_m = {self.injection.target_length_m!r}: allowed range "
                f"(0, {reach!r}] (the pipe's length and the spool's, whichever is shorter)"
            )
        self._check_resolution()

    def _check_resolution(self) -> None:
        """The element length must resolve the buckling wavelength lambda (Eq. 2):
        at most lambda / 4 (studies ask elements_per_lambda >= 4 likewise)."""
        el = self.numerics.element_length_m
        top = self.wavelength_m / 4
        if not math.isfinite(top) or el > top:
            raise ConfigError(
                f"numerics.element_length_m = {short_repr(el)}: allowed range (0, {top:.4g}] "
                f"(a quarter of the buckling wavelength lambda = {self.wavelength_m:.4g} m, "
                "Eq. 2)"
            )

    # -- derived scales ----------------------------------------------------------
    @property
    def dr_m(self) -> float:
        """Radial clearance dr = (D - d) / 2."""
        return self.pipe.radial_clearance_m(self.rod)

    @property
    def wavelength_m(self) -> float:
        """lambda, the sinusoidal buckling wavelength of Eq. 2: the length scale."""
        return theory.sinusoidal_wavelength(
            self.rod.bending_stiffness, self.rod.weight_per_length, self.dr_m
        )

    @property
    def contact_stiffness_n_m2(self) -> float:
        """k of Eq. 20 (force per rod length per penetration) from phi = w / (k dr)."""
        return self.rod.weight_per_length / (self.numerics.contact_phi * self.dr_m)

    def groups(self) -> dict[str, float]:
        """The dimensionless groups of Table 1 (and lambda of Eq. 2, in m).

        phi is defined as w / (k dr): the wall's sink under the rod's own weight
        relative to the clearance (the paper writes rho g / (k dr) with k per area).
        """
        lam = self.wavelength_m
        return {
            "mu": self.friction.mu,
            "nu": self.rod.nu,
            "phi": self.numerics.contact_phi,
            "eta": self.injection.speed_m_s / self.rod.bar_sound_speed,
            "xi_r": self.rod.radius_m / lam,
            "xi_dr": self.dr_m / lam,
            "kappa_n_bar": self.rod.natural_curvature_1_m * lam,
            "lambda": lam,
        }

    # -- overrides and TOML ---------------------------------------------------------
    def with_overrides(self, overrides: Mapping[str, Any]) -> Case:
        """A copy with dotted fields replaced, e.g. {"pipe.inner_diameter_m": 18.5e-3}."""
        data = self.to_dict()
        for key, value in overrides.items():
            if key == "name":
                data["name"] = value
                continue
            section, _, fname = key.partition(".")
            if section not in SECTIONS or not fname:
                raise ConfigError(
                    f"{key}: unknown field (use section.field, sections: {', '.join(SECTIONS)})"
                )
            data.setdefault(section, {})[fname] = value
        return Case.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name}
        for section in SECTIONS:
            out[section] = getattr(self, section).to_dict()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Case:
        if not isinstance(data, Mapping):
            raise ConfigError(f"case = {short_repr(data)}: must be a table of sections")
        for key in data:
            if key != "name" and key not in SECTIONS:
                raise ConfigError(f"{key}: unknown section (allowed: name, {', '.join(SECTIONS)})")
        kwargs: dict[str, Any] = {s: c.from_dict(data.get(s, {})) for s, c in SECTIONS.items()}
        return cls(name=data.get("name", cls.name), **kwargs)

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())

    def save(self, path: str | Path) -> None:
        from sim.recording.files import atomic_output  # (lazy: sim.recording needs sim.model)

        with atomic_output(path) as (_, fh):  # NAME.part, published whole, never over a file
            fh.write(self.to_toml().encode())

    @classmethod
    def from_toml(cls, text: str, source: str = "<string>") -> Case:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{source}: not valid TOML ({exc})") from None
        return cls.from_dict(data)

    @classmethod
    def load(cls, path: str | Path) -> Case:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"{p}: cannot read case file ({exc.strerror})") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(
                f"{p}: not a UTF-8 text file (byte {exc.start}); not a case"
            ) from None
        return cls.from_toml(text, source=str(p))


def field_docs() -> dict[str, str]:
    """`section.field` -> one-line description, for help texts and the README."""
    return {
        f"{s}.{f.name}": f.metadata.get("doc", "")
        for s, c in SECTIONS.items()
        for f in dataclasses.fields(c)  # type: ignore[arg-type]
    }
