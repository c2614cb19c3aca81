"""Allocation of the arrays the kernels work on, and a thin stepper.

`RodProps` (`kernels.RodProps`) holds what does not change during a run
(reference lengths, masses, stiffnesses, natural curvature, reciprocals);
`RodState` the dynamic arrays; `Params` the scalar parameters. `Stepper` owns
them plus the counters, scratch and output arrays, and runs `kernels.advance`
for many steps per call. Shapes are dimension first: nodes (3, n+1), elements
(3, n) or (3, 3, n), Voronoi points (3, n-1).
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.engine import kernels as K
from sim.engine.kernels import (
    Counters,
    Output,
    Params,
    RodProps,
    RodState,
    Scratch,
    SelfContact,
)
from sim.model import Rod

__all__ = [
    "Params",
    "RodProps",
    "RodState",
    "Stepper",
    "make_params",
    "rod_props",
    "straight_state",
]

Q_STRAIGHT = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""Directors of a rod along +x: d1 = e_y, d2 = e_z, d3 = e_x (rows)."""

_PARAM_TYPES: dict[str, type] = typing.get_type_hints(Params)
"""Each `Params` field's declared type (float, int or bool)."""


def make_params(base: Params | None = None, **changes: Any) -> Params:
    """`Params` with `changes` applied, every field converted to its declared
    type (numba compiles one specialisation per set of field types); an unknown
    name raises TypeError."""
    p = Params() if base is None else base
    unknown = set(changes) - set(_PARAM_TYPES)
    if unknown:
        raise TypeError(f"unknown kernel parameter(s): {', '.join(sorted(unknown))}")
    merged = p._replace(**changes)
    return Params(*(_PARAM_TYPES[f](getattr(merged, f)) for f in Params._fields))


IMPERFECTION_STREAM = 0x1A9E_C0DE
"""Mixed with the seed for the imperfection's curvature field (a stream apart from
the kernel's lateral kicks)."""


IMPERFECTION_GRID_M = 1e-3
"""Spacing of the grid the imperfection's curvature field is drawn on (arc length
from the tip), whatever the element length: the same seed gives the same rod at
every discretisation. Correlation lengths of a few mm and below are not resolved."""


def imperfection_curvature(
    n_points: int, spacing_m: float, rms_1_m: float, correlation_m: float, seed: int
) -> np.ndarray:
    """A seeded random natural curvature (2, n_points) in the two bending directions
    (d1, d2) at Voronoi points `spacing_m` apart, point n_points - 1 one spacing
    from the tip (point j at arc length (n_points - j) spacing_m from it).

    Each component is stationary Gaussian noise of standard deviation
    rms_1_m / sqrt(2) (so the curvature magnitude has rms `rms_1_m`) with the
    correlation exp(-s^2 / (2 correlation_m^2)): white noise on a grid of
    `IMPERFECTION_GRID_M` from the tip back, padded by 4 correlation lengths each
    side, convolved with a Gaussian of standard deviation correlation_m / sqrt(2)
    normalised to unit energy, and interpolated linearly at the points. So a longer
    rod, or one cut in other elements, has the same curvature at the same distance
    from its tip; the same seed gives the same field."""
    out = np.zeros((2, n_points))
    if rms_1_m == 0.0 or n_points == 0:
        return out
    g = IMPERFECTION_GRID_M
    s_pts = spacing_m * (n_points - np.arange(n_points))
    n_grid = math.ceil(s_pts[0] / g) + 2
    half = max(1, math.ceil(4 * correlation_m / g))
    lag = g * np.arange(-half, half + 1)
    kernel = np.exp(-(lag**2) / correlation_m**2)  # Gaussian of sd correlation_m / sqrt(2)
    kernel /= math.sqrt(float(np.sum(kernel**2)))
    sigma = rms_1_m / math.sqrt(2)
    s_grid = g * np.arange(n_grid)
    for c in range(2):
        noise = np.random.default_rng([int(seed), IMPERFECTION_STREAM, c]).standard_normal(
            n_grid + 2 * half
        )
        field_c = np.convolve(noise, kernel, mode="valid")  # field_c[k] at s = k g
        out[c] = sigma * np.interp(s_pts, s_grid, field_c)
    return out


def rod_props(
    rod: Rod,
    n_elements: int,
    element_length_m: float,
    rotary_inertia_scale: float = 1.0,
    *,
    imperfection_rms_1_m: float = 0.0,
    imperfection_correlation_m: float = 0.05,
    seed: int = 0,
    mass_scale: float = 1.0,
) -> RodProps:
    """A uniform rod of `n_elements` elements of `element_length_m` each.

    `rotary_inertia_scale` multiplies the cross-sections' moments of inertia
    (``numerics.rotary_inertia_scale``; 1 is the physical rod). A non-zero
    `imperfection_rms_1_m` adds `imperfection_curvature` (seeded with `seed`) to
    the natural curvature: the rod's stress-free shape is randomly wavy
    (``numerics.imperfection_curvature_1_m``, ``imperfection_correlation_m``).
    `mass_scale` (``numerics.mass_scale``) multiplies the inertia, translational
    (`inv_mass`) and rotary (`inertia`), but not `mass`, which the kernel uses for
    the weight: statics and the weight stay those of the physical rod."""
    if n_elements < 2:
        raise ValueError(f"n_elements = {n_elements}: allowed range [2, inf)")
    n = n_elements
    l0 = np.full(n, element_length_m)
    node_len = np.zeros(n + 1)
    node_len[:-1] += 0.5 * l0
    node_len[1:] += 0.5 * l0
    d0 = 0.5 * (l0[:-1] + l0[1:])
    # Natural curvature towards cos(phi) d1 + sin(phi) d2: kappa x d3 points there.
    kn, phi = rod.natural_curvature_1_m, rod.curvature_plane_rad
    kappa0 = np.zeros((3, n - 1))
    kappa0[0] = -kn * math.sin(phi)
    kappa0[1] = kn * math.cos(phi)
    if imperfection_rms_1_m != 0.0:
        kappa0[:2] += imperfection_curvature(
            n - 1, element_length_m, imperfection_rms_1_m, imperfection_correlation_m, seed
        )
    rho = rod.density_kg_m3 * rotary_inertia_scale * mass_scale
    inertia = np.empty((3, n))
    inertia[0] = rho * rod.second_moment_m4 * l0
    inertia[1] = rho * rod.second_moment_m4 * l0
    inertia[2] = rho * rod.polar_moment_m4 * l0
    ga = rod.shear_modulus * rod.area_m2
    mass = rod.mass_per_length * node_len
    return RodProps(
        l0=l0,
        node_len=node_len,
        d0=d0,
        kappa0=kappa0,
        mass=mass,
        inertia=inertia,
        shear_k=np.array([ga, ga, rod.youngs_modulus_pa * rod.area_m2]),
        bend_k=np.array([rod.bending_stiffness, rod.bending_stiffness, rod.torsional_stiffness]),
        inv_l0=1 / l0,
        inv_d0=1 / d0,
        inv_mass=1 / (mass * mass_scale),
        inv_inertia=1 / inertia,
        inv_imin=1 / inertia.min(axis=0),
    )


def straight_state(props: RodProps, start_m: tuple[float, float, float]) -> RodState:
    """The rod at rest, straight along +x, node 0 at `start_m`."""
    n = props.n_elements
    x = np.zeros((3, n + 1))
    x[0] = start_m[0] + np.concatenate(([0.0], np.cumsum(props.l0)))
    x[1] = start_m[1]
    x[2] = start_m[2]
    q = np.repeat(Q_STRAIGHT[:, :, None], n, axis=2).copy()
    return RodState(x=x, v=np.zeros((3, n + 1)), q=q, om=np.zeros((3, n)))


SELF_PAIRS_PER_NODE = 48
"""Capacity of the self-contact candidate list per node (a full list stops the
run with kernels.SELF_LIST_FULL)."""


def _one(dtype: Any, value: Any = 0) -> np.ndarray:
    return np.full(1, value, dtype=dtype)


@dataclass
class Stepper:
    """Runs `kernels.advance` on one rod; `params` as in `kernels.Params`
    (change them with `set`, which keeps the field types)."""

    props: RodProps
    state: RodState
    params: Params
    seed: int = 0
    n_out: int = 1
    length_m: float = 0.0
    counters: Counters = field(init=False)
    scratch: Scratch = field(init=False)
    self_contact: SelfContact = field(init=False)
    out: Output = field(init=False)

    def __post_init__(self) -> None:
        n = self.props.n_elements
        self.params = make_params(self.params)
        i8, f8 = np.int64, np.float64
        rng0 = np.uint64(self.seed) * np.uint64(0x2545F4914F6CDD1D)
        self.counters = Counters(
            it=_one(i8),
            length=_one(f8, self.length_m),
            length0=_one(f8, self.length_m),
            it0=_one(i8),
            it_top=_one(i8, -1),
            top_node=_one(i8),
            top_length=_one(f8, math.nan),
            bad=_one(i8),
            bad_strain=_one(f8),
            i0=_one(i8),
            n_out=_one(i8),
            n_acc=_one(i8),
            p_sum=_one(f8),
            p_now=_one(f8),
            max_pen=_one(f8),
            n_pairs=_one(i8, -1),
            n_active=_one(i8),
            n_builds=_one(i8),
            built_i0=_one(i8, -1),
            self_it=_one(i8, -1),
            self_length=_one(f8, math.nan),
            self_pair=np.full(2, -1, dtype=i8),
            max_self_pen=_one(f8),
            kv_first=_one(i8, -1),
            inj_j=_one(i8, 1 << 62),
            kv_h_tau=_one(f8, -1.0),
            rng=_one(np.uint64, rng0),
        )
        self.scratch = Scratch(
            force=np.zeros((3, n + 1)),
            torque=np.zeros((3, n)),
            normal=np.zeros(n + 1),
            wall_n=np.zeros((2, n + 1)),
            fmom=np.zeros((3, n + 1)),
            om_lab=np.zeros((3, n + 1)),
            theta=np.zeros((3, n + 1)),
            tri_c=np.zeros((3, n)),
            tri_inv=np.zeros((3, n)),
            tri_d=np.zeros((3, n)),
        )
        cap = SELF_PAIRS_PER_NODE * (n + 1) if self.params.self_on else 1
        m = n if self.params.self_on else 1
        self.self_contact = SelfContact(
            pairs=np.zeros((2, cap), dtype=i8),
            x_ref=np.zeros((3, m + 1)),
            cell=np.zeros(m, dtype=i8),
            start=np.zeros(m + 2, dtype=i8),
            fill=np.zeros(m + 2, dtype=i8),
            order=np.zeros(m, dtype=i8),
            active=np.zeros(cap, dtype=i8),
            geo=np.zeros((6, cap)),
        )
        self.out = Output(np.zeros(self.n_out), np.zeros(self.n_out), np.zeros(self.n_out))

    def set(self, **changes: Any) -> None:
        """Change parameters between calls, e.g. ``stepper.set(tip_fx=-1e-3)``
        (self-contact can be switched on only if the stepper was made with it)."""
        new = make_params(self.params, **changes)
        if new.self_on and self.self_contact.cell.shape[0] < self.props.n_elements:
            raise ValueError("self_on: make the Stepper with self_on to allocate its lists")
        self.params = new

    def set_speed(self, speed_m_s: float) -> None:
        """The injection speed from the next step on (MODE_INJECT; < 0 withdraws,
        0 holds): the injected length goes on from where it is."""
        c = self.counters
        c.length0[0] = c.length[0]
        c.it0[0] = c.it[0]
        self.set(v_inj=speed_m_s)

    @property
    def dt(self) -> float:
        return self.params.dt

    @property
    def it(self) -> int:
        return int(self.counters.it[0])

    @property
    def t_s(self) -> float:
        return self.it * self.dt

    @property
    def length(self) -> float:
        """The injected length l (MODE_INJECT), m."""
        return float(self.counters.length[0])

    @property
    def i0(self) -> int:
        """First node computed in the last call."""
        return int(self.counters.i0[0])

    @property
    def n_samples(self) -> int:
        """Force-rate samples written so far."""
        return int(self.counters.n_out[0])

    def advance(self, it_end: int) -> int:
        """Run until step `it_end`; returns the kernel's status code."""
        return int(
            K.advance(
                self.state,
                self.props,
                self.params,
                self.counters,
                self.scratch,
                self.self_contact,
                self.out,
                int(it_end),
            )
        )

    def run_for(self, seconds: float) -> int:
        return self.advance(self.it + int(round(seconds / self.dt)))

    def energies(self) -> np.ndarray:
        """(kinetic, rotational, stretch+shear, bend+twist, gravity) energies, J."""
        s, pr, p = self.state, self.props, self.params
        g = np.array([p.gx, p.gy, p.gz])
        return K.energies(
            s.x, s.v, s.q, s.om, pr.l0, pr.d0, pr.kappa0, pr.mass, pr.inertia, pr.shear_k,
            pr.bend_k, g,
        )  # fmt: skip

    @property
    def injection_force_n(self) -> float:
        """P at the last step (compressive > 0)."""
        return float(self.counters.p_now[0])
