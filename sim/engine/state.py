"""Allocation of the flat arrays the kernels work on, and a thin stepper.

`RodProps` holds what does not change during a run (reference lengths,
masses, stiffnesses, natural curvature); `RodState` the dynamic arrays.
`Stepper` owns both plus the scalar parameters and scratch arrays, and runs
`kernels.advance` for many steps per call. Shapes are dimension first: nodes
(3, n+1), elements (3, n) or (3, 3, n), Voronoi points (3, n-1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.engine import kernels as K
from sim.model import Rod

Q_STRAIGHT = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""Directors of a rod along +x: d1 = e_y, d2 = e_z, d3 = e_x (rows)."""


@dataclass(frozen=True)
class RodProps:
    """Reference geometry and material of a discretised rod of n elements."""

    l0: np.ndarray  # (n,) reference element lengths, m
    node_len: np.ndarray  # (n+1,) length of rod each node stands for, m
    d0: np.ndarray  # (n-1,) reference Voronoi lengths, m
    kappa0: np.ndarray  # (3, n-1) natural curvature in the material frame, 1/m
    mass: np.ndarray  # (n+1,) node masses, kg
    inertia: np.ndarray  # (3, n) element moments of inertia (rho I, rho I, rho J) l0, kg m^2
    shear_k: np.ndarray  # (3,) GA, GA, EA, N
    bend_k: np.ndarray  # (3,) EI, EI, GJ, N m^2
    radius_m: float
    inv: np.ndarray = field(init=False)  # (N_INV, n+1) reciprocals for the kernel

    def __post_init__(self) -> None:
        n = self.n_elements
        inv = np.ones((K.N_INV, n + 1))
        inv[K.INV_L0, :n] = 1 / self.l0
        inv[K.INV_D0, : n - 1] = 1 / self.d0
        inv[K.INV_MASS] = 1 / self.mass
        inv[K.INV_I0 : K.INV_I2 + 1, :n] = 1 / self.inertia
        inv[K.INV_IMIN, :n] = 1 / self.inertia.min(axis=0)
        object.__setattr__(self, "inv", inv)

    @property
    def n_elements(self) -> int:
        return int(self.l0.shape[0])


def rod_props(
    rod: Rod, n_elements: int, element_length_m: float, rotary_inertia_scale: float = 1.0
) -> RodProps:
    """A uniform rod of `n_elements` elements of `element_length_m` each.

    `rotary_inertia_scale` multiplies the cross-sections' moments of inertia
    (``numerics.rotary_inertia_scale``; 1 is the physical rod)."""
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
    rho = rod.density_kg_m3 * rotary_inertia_scale
    inertia = np.empty((3, n))
    inertia[0] = rho * rod.second_moment_m4 * l0
    inertia[1] = rho * rod.second_moment_m4 * l0
    inertia[2] = rho * rod.polar_moment_m4 * l0
    ga = rod.shear_modulus * rod.area_m2
    return RodProps(
        l0=l0,
        node_len=node_len,
        d0=d0,
        kappa0=kappa0,
        mass=rod.mass_per_length * node_len,
        inertia=inertia,
        shear_k=np.array([ga, ga, rod.youngs_modulus_pa * rod.area_m2]),
        bend_k=np.array([rod.bending_stiffness, rod.bending_stiffness, rod.torsional_stiffness]),
        radius_m=rod.radius_m,
    )


@dataclass
class RodState:
    """Dynamic state: x, v (3, n+1) lab frame; q (3, 3, n); om (3, n) material frame."""

    x: np.ndarray
    v: np.ndarray
    q: np.ndarray
    om: np.ndarray

    def copy(self) -> RodState:
        return RodState(self.x.copy(), self.v.copy(), self.q.copy(), self.om.copy())


def straight_state(props: RodProps, start_m: tuple[float, float, float]) -> RodState:
    """The rod at rest, straight along +x, node 0 at `start_m`."""
    n = props.n_elements
    x = np.zeros((3, n + 1))
    x[0] = start_m[0] + np.concatenate(([0.0], np.cumsum(props.l0)))
    x[1] = start_m[1]
    x[2] = start_m[2]
    q = np.repeat(Q_STRAIGHT[:, :, None], n, axis=2).copy()
    return RodState(x=x, v=np.zeros((3, n + 1)), q=q, om=np.zeros((3, n)))


def default_params() -> np.ndarray:
    """A parameter vector with everything off (no gravity, no wall, no drive)."""
    p = np.zeros(K.N_P)
    p[K.P_MAX_STRAIN] = 0.5
    p[K.P_FORCE_RATE] = 1000.0
    p[K.P_IMP_DECAY] = 1.0
    p[K.P_Z_TOP] = math.inf
    return p


@dataclass
class Stepper:
    """Runs `kernels.advance` on one rod; `p`, `ip` as in `sim.engine.kernels`."""

    props: RodProps
    state: RodState
    p: np.ndarray
    ip: np.ndarray
    seed: int = 0
    n_out: int = 1
    ist: np.ndarray = field(init=False)
    acc: np.ndarray = field(init=False)
    rng: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        n = self.props.n_elements
        self.ist = np.zeros(K.N_IS, dtype=np.int64)
        self.ist[K.IS_IT_TOP] = -1
        self.acc = np.zeros(K.N_ACC)
        self.rng = np.array([np.uint64(self.seed) * np.uint64(0x2545F4914F6CDD1D)], dtype=np.uint64)
        self._sig_prev = np.zeros((3, n))
        self._kap_prev = np.zeros((3, n - 1))  # strains of the straight start
        self._force = np.zeros((3, n + 1))
        self._torque = np.zeros((3, n))
        self.normal = np.zeros(n + 1)
        self._work = np.zeros((K.N_WORK, n + 1))
        self.out_p = np.zeros(self.n_out)
        self.out_l = np.zeros(self.n_out)
        self.out_tip = np.zeros(self.n_out)

    @property
    def dt(self) -> float:
        return float(self.p[K.P_DT])

    @property
    def it(self) -> int:
        return int(self.ist[K.IS_IT])

    @property
    def t_s(self) -> float:
        return self.it * self.dt

    def advance(self, it_end: int) -> int:
        """Run until step `it_end`; returns the kernel's status code."""
        s, pr = self.state, self.props
        return int(
            K.advance(
                s.x,
                s.v,
                s.q,
                s.om,
                pr.l0,
                pr.node_len,
                pr.d0,
                pr.kappa0,
                pr.mass,
                pr.inertia,
                pr.inv,
                pr.shear_k,
                pr.bend_k,
                self.p,
                self.ip,
                self.rng,
                self.ist,
                self.acc,
                self._sig_prev,
                self._kap_prev,
                self._force,
                self._torque,
                self.normal,
                self._work,
                self.out_p,
                self.out_l,
                self.out_tip,
                int(it_end),
            )
        )

    def run_for(self, seconds: float) -> int:
        return self.advance(self.it + int(round(seconds / self.dt)))

    def energies(self) -> np.ndarray:
        """(kinetic, rotational, stretch+shear, bend+twist, gravity) energies, J."""
        s, pr = self.state, self.props
        g = self.p[[K.P_GX, K.P_GY, K.P_GZ]].copy()
        return K.energies(
            s.x, s.v, s.q, s.om, pr.l0, pr.d0, pr.kappa0, pr.mass, pr.inertia, pr.shear_k,
            pr.bend_k, g,
        )  # fmt: skip

    @property
    def injection_force_n(self) -> float:
        """P at the last step (compressive > 0)."""
        return float(self.acc[K.A_P_NOW])
