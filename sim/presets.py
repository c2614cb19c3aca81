"""Named cases: the paper's rod in each of its named pipes, and the field example.

`DEFAULT` is the paper's Fig. 3 case (D = 12.0 mm, v = 0.1 m/s), used wherever a
case is needed and none is given.
"""

from __future__ import annotations

import math

from sim.errors import ConfigError
from sim.model import G_STANDARD, Case, Friction, Injection, Pipe, Rod

PAPER_ROD = Rod(
    diameter_m=3.16e-3, youngs_modulus_pa=1.29e6, poisson_ratio=0.5, density_kg_m3=1210.0
)
"""The VPS rod of section 3.2 (mu = 0.54 +- 0.11 against the glass, section 3.2)."""

PAPER_MU = 0.54
PAPER_MU_UNCERTAINTY = 0.11

PAPER_PIPE_DIAMETERS_M: tuple[float, ...] = (6.6e-3, 12.0e-3, 14.0e-3, 18.5e-3, 21.7e-3, 33.6e-3)
"""The inner diameters the paper names (of its 8 in 6.6 to 33.6 mm, section 3.1)."""


def paper_case(pipe_diameter_m: float = 12.0e-3, speed_m_s: float = 0.1) -> Case:
    """The paper's rod in a glass pipe of the given inner diameter."""
    return Case(
        name=f"paper-D{pipe_diameter_m * 1e3:.1f}",
        rod=PAPER_ROD,
        pipe=Pipe(inner_diameter_m=pipe_diameter_m, length_m=2.46),
        friction=Friction(dynamic=PAPER_MU),
        injection=Injection(speed_m_s=speed_m_s, target_length_m=2.4),
    )


def field_case() -> Case:
    """The coiled-tubing example of section 5.4 (after Wicks et al. 2008).

    OD = 0.14 m tubing (I = 9.97e-6 m^4, E = 207 GPa, w = 315 N/m) in a 0.222 m
    hole (dr = 0.041 m). The bore is chosen to give the paper's I; the density is
    the effective (buoyed) one that gives the paper's w. mu = 0.3 is a typical
    field value (an assumption: the paper gives no field friction).
    """
    od, second_moment, weight = 0.14, 9.97e-6, 315.0
    bore = (od**4 - 64 * second_moment / math.pi) ** 0.25
    area = math.pi / 4 * (od**2 - bore**2)
    return Case(
        name="field-ct",
        rod=Rod(
            diameter_m=od,
            inner_diameter_m=bore,
            youngs_modulus_pa=207e9,
            poisson_ratio=0.3,
            density_kg_m3=weight / (G_STANDARD * area),
            spool_length_m=9000.0,
        ),
        pipe=Pipe(inner_diameter_m=0.222, length_m=8000.0),
        friction=Friction(dynamic=0.3),
        injection=Injection(speed_m_s=0.1, target_length_m=6000.0),
    )


PRESETS: dict[str, Case] = {c.name: c for c in (paper_case(d) for d in PAPER_PIPE_DIAMETERS_M)}
PRESETS["field-ct"] = field_case()

DEFAULT = PRESETS["paper-D12.0"]


def preset(name: str) -> Case:
    """The named preset, or a one-line error listing the names."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"preset {name!r}: unknown (allowed: {', '.join(PRESETS)})") from None
