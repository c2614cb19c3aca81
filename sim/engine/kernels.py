"""numba kernels of the Cosserat rod in a pipe (paper section 4.1, Eqs. 11-20).

Discretisation (dimension first, flat float64 arrays):

* nodes ``i = 0..n``: positions ``x`` and velocities ``v`` (3, n+1), lab frame;
  node 0 is the upstream end, node n the free tip;
* elements ``e = 0..n-1`` between nodes e and e+1: directors ``Q`` (3, 3, n)
  whose rows are d1, d2, d3 in lab coordinates (``Q @ a_lab`` = material
  coordinates), angular velocities ``om`` (3, n) in the material frame;
* Voronoi points ``k = 0..n-2`` between elements k and k+1: curvature.

The elastic energy is ``U = sum_e l0/2 sigma.S sigma + sum_k D0/2 (kappa -
kappa0).Bm (kappa - kappa0)`` with the strain ``sigma = Q t / l0 - d3`` (the
paper's gamma, with ``f = B gamma``, B = diag(GA, GA, EA)) and the curvature
``kappa = theta / D0`` from the rotation ``Q_{k+1} Q_k^T = exp(-[theta]x)``
(``q = G kappa``, G = diag(EI, EI, GJ)). Forces and couples are the exact
gradient of the stretch/shear term and the gradient of the bending term to
second order in theta (the ``kappa x q`` term of Eq. 12).

Time stepping is symplectic Euler: forces at (x, Q) (`_elastic_forces`, and
the rod's contact with itself, `_self_contact_forces`), velocities updated
(`_push`, `_spin`), Kelvin-Voigt damping as an implicit solve on them
(`_kelvin_voigt`), then friction as velocity projections (rod on rod,
`_self_friction`; rod on wall, `_friction_and_move`, `_friction_impulse`), then
positions and directors (``Q <- exp(-dt [om]x) Q``, `_turn`). One call runs
many steps; no Python runs per step.

Speed: LLVM vectorises a numba loop only if it runs from 0 over 1-D views
(``x[0, i0:]``; a start that may be negative keeps numba's wrap-around check
on every index) and has no branch it cannot turn into a select and no call.
So each phase is a few such loops over views from its first index; the rare
cases (an angle beyond the series' range, the line-contact law, a blow-up, the
ends of the rod) take a separate scalar path, and so do the sweeps that cannot
vectorise (the damping's tridiagonal solve, the self-contact pairs). Loop
order and arithmetic are those of the plain formulas: results agree with a
scalar implementation to rounding.

The kernel's arguments are named tuples (`RodState`, `RodProps`, `Params`,
`Counters`, `Scratch`, `Output`): numba types them field by field, so a field
is addressed by name and a wrong name fails to compile.

Boundary modes (``Params.mode``):

* ``MODE_INJECT``: the injector at x = 0 feeds the rod at speed v (Eq. 14).
  Nodes farther than the injected length l(t) from the tip are upstream of the
  injector; only the most downstream of them (index ``j``) is computed, driven
  kinematically on the injector line at the strain of the first free element
  (releasing nodes at unstrained spacing kicks the rod every l0 / v). With
  ``Params.clamp`` the element straddling the injector keeps the straight
  orientation with zero angular velocity (Eq. 14, clamped); without, it is a
  guide pivoting about the mouth (0, 0, z_inj): the element tilts freely (no
  bending moment crosses the injector) but does not spin, the driven node sits
  on its line and its transverse force turns it, and elements enter along it
  (pinned).
  Elements and nodes upstream of ``j`` are not computed: the cost is
  proportional to the injected length.
* ``MODE_FIXED``: nodes ``0..nfix_nodes-1`` move at the constant velocity
  ``(vd_x, vd_y, vd_z)``; elements ``0..nfix_elems-1`` keep their orientation. Used by the
  closed-form validations (cantilever, column, dragged rod, free rod).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numba
import numpy as np

_FAST = {"contract", "arcp", "nsz", "afn"}
"""LLVM fast-math flags that keep NaN and inf semantics (the blow-up test needs them)."""
_NO_NRT: dict[str, Any] = {"_nrt": False}
"""The stepping kernels allocate nothing and are called with arrays Python keeps
alive: they run without numba's reference counting (a private numba flag),
which otherwise costs two runtime calls per array view, ~0.5 us a step."""

SMALL_ANGLE2 = 1e-4  # squared rotation per step below which `_small_angle` holds

MODE_INJECT = 0
MODE_FIXED = 1

# --- status returned by advance ----------------------------------------------
OK = 0
NON_FINITE = 1
STRAIN = 2
OUTPUT_FULL = 3
SELF_LIST_FULL = 4

# --- what `advance` works on: named tuples (numba types them by field) --------


class Params(NamedTuple):
    """Scalar parameters of `advance`, SI units. Make them with `sim.engine.state.
    make_params` or `Params()._replace(...)` through `typed_params`: every field
    must have its declared type (an int in a float field would make numba compile
    another specialisation of the kernel)."""

    dt: float = 0.0
    gx: float = 0.0  # gravity, m/s^2
    gy: float = 0.0
    gz: float = 0.0
    wall_on: bool = False  # the pipe wall is present
    dr: float = 0.0  # radial clearance dr, m
    k_wall: float = 0.0  # contact stiffness k of Eq. 20, N/m^2
    c_wall: float = 0.0  # contact damping C of Eq. 17, N s/m^2
    line_b: float = 0.0  # compliance B of Eq. 16, m^2/N (0: the linear law of Eq. 20)
    wall_knee: float = math.inf  # penetration beyond which the wall stiffens, m
    k_wall2: float = 0.0  # the stiffness added beyond it, N/m^2
    mu_sa: float = 0.0  # friction: static / dynamic, axial / lateral
    mu_da: float = 0.0
    mu_sl: float = 0.0
    mu_dl: float = 0.0
    radius: float = 0.0  # rod radius r, m
    el_len: float = 0.0  # reference element length l0 (uniform), m
    v_inj: float = 0.0  # injection speed v, m/s (MODE_INJECT; < 0 withdraws)
    z_inj: float = 0.0  # height of the injector line, m
    imp_force: float = 0.0  # peak lateral perturbation per node, N
    imp_decay: float = 1.0  # e-folding time of the perturbation, s
    tau: float = 0.0  # Kelvin-Voigt retardation time, s
    lab_damp: float = 0.0  # viscous damping against the lab, 1/s (validation only)
    tip_fx: float = 0.0  # dead load on the tip node, N
    tip_fy: float = 0.0
    tip_fz: float = 0.0
    vd_x: float = 0.0  # velocity of the fixed nodes (MODE_FIXED), m/s
    vd_y: float = 0.0
    vd_z: float = 0.0
    z_top: float = math.inf  # height that counts as "reached the top of the pipe", m
    max_strain: float = 0.5  # blow-up bound on |sigma|
    force_rate: float = 1000.0  # rate of the force output, Hz
    mode: int = MODE_INJECT
    clamp: bool = True  # MODE_INJECT: Eq. 14 clamp (else pinned)
    nfix_nodes: int = 0  # MODE_FIXED: nodes 0.. moving at (vd_x, vd_y, vd_z)
    nfix_elems: int = 0  # MODE_FIXED: elements 0.. keeping their orientation
    tip_guided: bool = False  # the tip node slides along x only (MODE_FIXED)
    self_on: bool = False  # contact of the rod with itself
    k_self: float = 0.0  # its penalty stiffness per length of element, N/m^2
    c_self: float = 0.0  # its damping per length, N s/m^2
    mu_self: float = 0.0  # Coulomb coefficient of the rod on itself
    self_gap: int = 2  # elements a, b interact only if b - a >= self_gap
    skin: float = 0.0  # Verlet skin of the candidate pair list, m


class RodProps(NamedTuple):
    """Reference geometry and material of a discretised rod of n elements
    (`sim.engine.state.rod_props`), with the reciprocals the kernel needs."""

    l0: np.ndarray  # (n,) reference element lengths, m
    node_len: np.ndarray  # (n+1,) length of rod each node stands for, m
    d0: np.ndarray  # (n-1,) reference Voronoi lengths, m
    kappa0: np.ndarray  # (3, n-1) natural curvature in the material frame, 1/m
    mass: np.ndarray  # (n+1,) node masses, kg
    inertia: np.ndarray  # (3, n) (rho I, rho I, rho J) l0, kg m^2
    shear_k: np.ndarray  # (3,) GA, GA, EA, N
    bend_k: np.ndarray  # (3,) EI, EI, GJ, N m^2
    inv_l0: np.ndarray  # (n,) 1 / l0
    inv_d0: np.ndarray  # (n-1,) 1 / D0
    inv_mass: np.ndarray  # (n+1,) 1 / m
    inv_inertia: np.ndarray  # (3, n) 1 / inertia
    inv_imin: np.ndarray  # (n,) 1 / min(inertia)

    @property
    def n_elements(self) -> int:
        return int(self.l0.shape[0])


class RodState(NamedTuple):
    """Dynamic state: x, v (3, n+1) lab frame; q (3, 3, n); om (3, n) material frame."""

    x: np.ndarray
    v: np.ndarray
    q: np.ndarray
    om: np.ndarray

    def copy(self) -> RodState:
        return RodState(self.x.copy(), self.v.copy(), self.q.copy(), self.om.copy())


class Counters(NamedTuple):
    """What `advance` carries from one call to the next, each a 1-element array."""

    it: np.ndarray  # int64: step counter; t = it * dt
    length: np.ndarray  # float64: injected length l (MODE_INJECT), m
    length0: np.ndarray  # float64: l when the present speed par.v_inj was set
    it0: np.ndarray  # int64: the step at which it was set
    it_top: np.ndarray  # int64: first step with a free node at the top (-1: not yet)
    top_node: np.ndarray  # int64: the node that reached the top first
    top_length: np.ndarray  # float64: the injected length then, m
    bad: np.ndarray  # int64: element index of a blow-up
    bad_strain: np.ndarray  # float64: the strain found there
    i0: np.ndarray  # int64: first computed node at the end of the call
    n_out: np.ndarray  # int64: force samples written
    n_acc: np.ndarray  # int64: steps accumulated in the current force bin
    p_sum: np.ndarray  # float64: sum of P over the current bin
    p_now: np.ndarray  # float64: injection force at the last step
    max_pen: np.ndarray  # float64: largest wall penetration / dr so far
    n_pairs: np.ndarray  # int64: candidate pairs of the self-contact list (-1: none built)
    n_active: np.ndarray  # int64: pairs in contact at the last step
    n_builds: np.ndarray  # int64: rebuilds of the candidate list
    built_i0: np.ndarray  # int64: first computed node when it was built
    self_it: np.ndarray  # int64: first step with a self-contact (-1: not yet)
    self_length: np.ndarray  # float64: injected length then, m
    self_pair: np.ndarray  # int64 (2,): the first pair in contact
    max_self_pen: np.ndarray  # float64: largest rod-rod penetration / d so far
    kv_first: np.ndarray  # int64: first free element of the damping's factorisation
    inj_j: np.ndarray  # int64: the pinned injector's straddling element at the last step
    kv_h_tau: np.ndarray  # float64: dt tau it was made for
    rng: np.ndarray  # uint64: splitmix64 stream of the imperfection


class Scratch(NamedTuple):
    """Per-step work arrays of `advance` (their contents do not carry over)."""

    force: np.ndarray  # (3, n+1) nodal force
    torque: np.ndarray  # (3, n) element couple, material frame
    normal: np.ndarray  # (n+1,) the wall's normal force on each node, N
    wall_n: np.ndarray  # (2, n+1) the wall normal (ny, nz) at the nodes
    fmom: np.ndarray  # (3, n+1) moment of each node's wall-friction impulse, lab frame
    om_lab: np.ndarray  # (3, n+1) the elements' angular velocity, lab frame
    theta: np.ndarray  # (3, n+1) rotation vector at the Voronoi points
    tri_c: np.ndarray  # (3, n) the implicit damping's factorisation: upper factors
    tri_inv: np.ndarray  # (3, n) and reciprocal pivots (kept while valid)
    tri_d: np.ndarray  # (3, n) its forward sweep


class SelfContact(NamedTuple):
    """Work arrays of the rod's contact with itself (`_self_contact_forces`):
    a Verlet list of candidate element pairs, rebuilt by an x-sorted cell
    list when a node has moved more than half the skin since the last build
    (or the first computed node changed)."""

    pairs: np.ndarray  # (2, cap) int64: candidate pairs a < b
    x_ref: np.ndarray  # (3, n+1) node positions at the last build
    cell: np.ndarray  # (n,) int64: cell of each element at the build
    start: np.ndarray  # (n+2,) int64: first entry of each cell in `order`
    fill: np.ndarray  # (n+2,) int64: the counting sort's cursor per cell
    order: np.ndarray  # (n,) int64: elements sorted by cell
    active: np.ndarray  # (cap,) int64: pairs in contact this step
    geo: np.ndarray  # (6, cap) float64: their N (N), normal (3) and s, t


class Output(NamedTuple):
    """The force-rate output: per bin of 1 / force_rate the mean injection force
    P (compressive > 0), and at the bin's end the injected length and tip x."""

    force: np.ndarray
    length: np.ndarray
    tip: np.ndarray


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _rand(rng: np.ndarray) -> float:
    """A uniform number in [0, 1) from a splitmix64 stream kept in rng[0]."""
    rng[0] += np.uint64(0x9E3779B97F4A7C15)
    z = rng[0]
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)
def line_contact_force(delta: float, dr: float, b: float, k: float) -> float:
    """Eq. 16 solved for N (per length) from the penetration delta by Newton.

    delta = B N (2/3 + ln(dr / (B N))) + N / k. The residual is concave and
    increasing in N, so Newton started from the linear bound N = k delta steps
    once below the root and then climbs to it monotonically.
    """
    if delta <= 0.0:
        return 0.0
    n = k * delta
    for _ in range(30):
        bn = b * n
        f = bn * (2.0 / 3.0 + math.log(dr / bn)) + n / k - delta
        fp = b * (math.log(dr / bn) - 1.0 / 3.0) + 1.0 / k
        step = f / fp
        n_new = n - step
        if n_new <= 1e-3 * n:
            n_new = 1e-3 * n
        if abs(n_new - n) <= 1e-12 * n:
            n = n_new
            break
        n = n_new
    return n


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _director_rows(q: np.ndarray, i0: int) -> tuple[np.ndarray, ...]:
    """The nine components Q[a, b, i0:] as 1-D views, in the order 3 a + b."""
    return (
        q[0, 0, i0:], q[0, 1, i0:], q[0, 2, i0:],
        q[1, 0, i0:], q[1, 1, i0:], q[1, 2, i0:],
        q[2, 0, i0:], q[2, 1, i0:], q[2, 2, i0:],
    )  # fmt: skip


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _rot_log(
    qs: tuple[np.ndarray, ...], a: int, b: int, exact: bool
) -> tuple[float, float, float, bool]:
    """theta with Q_b Q_a^T = exp(-[theta]x), in the (shared) material coordinates,
    and whether the angle is small (below 14 degrees, by series); qs from
    `_director_rows`. With exact False a large angle gives 0 (no atan2 call: a
    loop over small angles vectorises)."""
    # R_ij = sum_c Q[i, c, b] Q[j, c, a]; only the trace and the skew part are needed
    a00, a01, a02 = qs[0][a], qs[1][a], qs[2][a]
    a10, a11, a12 = qs[3][a], qs[4][a], qs[5][a]
    a20, a21, a22 = qs[6][a], qs[7][a], qs[8][a]
    b00, b01, b02 = qs[0][b], qs[1][b], qs[2][b]
    b10, b11, b12 = qs[3][b], qs[4][b], qs[5][b]
    b20, b21, b22 = qs[6][b], qs[7][b], qs[8][b]
    r00 = b00 * a00 + b01 * a01 + b02 * a02
    r11 = b10 * a10 + b11 * a11 + b12 * a12
    r22 = b20 * a20 + b21 * a21 + b22 * a22
    r01 = b00 * a10 + b01 * a11 + b02 * a12
    r10 = b10 * a00 + b11 * a01 + b12 * a02
    r02 = b00 * a20 + b01 * a21 + b02 * a22
    r20 = b20 * a00 + b21 * a01 + b22 * a02
    r12 = b10 * a20 + b11 * a21 + b12 * a22
    r21 = b20 * a10 + b21 * a11 + b22 * a12
    vx = r21 - r12
    vy = r02 - r20
    vz = r10 - r01
    s = 0.5 * math.sqrt(vx * vx + vy * vy + vz * vz)  # sin(angle)
    c = 0.5 * (r00 + r11 + r22 - 1.0)  # cos(angle)
    small = s < 0.25 and c > 0.0
    if small:
        # angle / (2 sin angle) = asin(s) / (2 s), series (error < 3e-8 at s = 0.25)
        s2 = s * s
        f = 0.5 + s2 * (1.0 / 12.0 + s2 * (3.0 / 80.0 + s2 * (5.0 / 224.0 + s2 * 35.0 / 2304.0)))
    elif exact:
        f = 0.5 * math.atan2(s, c) / s
    else:
        f = 0.0
    return -f * vx, -f * vy, -f * vz, small


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _rotate(qs: tuple[np.ndarray, ...], e: int, wx: float, wy: float, wz: float) -> None:
    """Q_e <- exp(-[w]x) Q_e for a rotation vector w in material coordinates;
    qs from `_director_rows`."""
    a2 = wx * wx + wy * wy + wz * wz
    if a2 == 0.0:
        return
    if a2 < SMALL_ANGLE2:
        sa, ca = _small_angle(a2)
    else:
        a = math.sqrt(a2)
        sa = math.sin(a) / a
        ca = (1.0 - math.cos(a)) / a2
    _rotate_by(qs, e, wx, wy, wz, sa, ca)


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _small_angle(a2: float) -> tuple[float, float]:
    """sin(a) / a and (1 - cos a) / a^2 from a^2 < SMALL_ANGLE2, by series."""
    return 1.0 - a2 / 6.0 + a2 * a2 / 120.0, 0.5 - a2 / 24.0 + a2 * a2 / 720.0


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _rotate_by(
    qs: tuple[np.ndarray, ...], e: int, wx: float, wy: float, wz: float, sa: float, ca: float
) -> None:
    """Q_e <- R Q_e with R = I - sa [w]x + ca [w]x^2 (exp(-[w]x) for the sa, ca of |w|)."""
    r00 = 1.0 - ca * (wy * wy + wz * wz)
    r11 = 1.0 - ca * (wx * wx + wz * wz)
    r22 = 1.0 - ca * (wx * wx + wy * wy)
    r01 = sa * wz + ca * wx * wy
    r10 = -sa * wz + ca * wx * wy
    r02 = -sa * wy + ca * wx * wz
    r20 = sa * wy + ca * wx * wz
    r12 = sa * wx + ca * wy * wz
    r21 = -sa * wx + ca * wy * wz
    # Q <- R Q, one column (lab component) at a time
    q0, q1, q2 = qs[0][e], qs[3][e], qs[6][e]
    qs[0][e] = r00 * q0 + r01 * q1 + r02 * q2
    qs[3][e] = r10 * q0 + r11 * q1 + r12 * q2
    qs[6][e] = r20 * q0 + r21 * q1 + r22 * q2
    q0, q1, q2 = qs[1][e], qs[4][e], qs[7][e]
    qs[1][e] = r00 * q0 + r01 * q1 + r02 * q2
    qs[4][e] = r10 * q0 + r11 * q1 + r12 * q2
    qs[7][e] = r20 * q0 + r21 * q1 + r22 * q2
    q0, q1, q2 = qs[2][e], qs[5][e], qs[8][e]
    qs[2][e] = r00 * q0 + r01 * q1 + r02 * q2
    qs[5][e] = r10 * q0 + r11 * q1 + r12 * q2
    qs[8][e] = r20 * q0 + r21 * q1 + r22 * q2


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def advance(
    st: RodState,
    rod: RodProps,
    par: Params,
    cnt: Counters,
    scr: Scratch,
    sc: SelfContact,
    out: Output,
    it_end: int,
) -> int:
    """Run steps until ``cnt.it[0] == it_end``; return a status code (OK, ...).

    Shapes in `RodState`, `RodProps`, `Scratch`. In MODE_INJECT the injected
    length ``cnt.length`` grows by ``par.v_inj * dt`` each step (shrinks when
    it is negative). The force output (1 / par.force_rate bins, mean of the
    per-step injection force) goes to `out` at the end of each bin.
    """
    x, v, q, om = st.x, st.v, st.q, st.om
    force, normal = scr.force, scr.normal
    n = rod.l0.shape[0]
    dt = par.dt
    dr = par.dr
    lab_damp = par.lab_damp
    contact_on = par.wall_on
    el_len = par.el_len
    mode = par.mode
    clamp = par.clamp
    steps_per_s = par.force_rate
    n_out = out.force.shape[0]
    dr2 = dr * dr

    it = cnt.it[0]
    length = cnt.length[0]
    i0 = 0
    while it < it_end:
        t = it * dt
        # --- the injector (Eq. 14) or the fixed end ------------------------
        if mode == MODE_INJECT:
            # l = l(start of this speed) + v (t - its start): exact for a constant v
            length = cnt.length0[0] + par.v_inj * ((it - cnt.it0[0]) * dt)
            j = int(math.floor(n - length / el_len))
            if j < 0:
                j = 0
            if j > n - 1:
                j = n - 1
            i0 = j
            nf = 1  # free nodes and elements from nf, ef on (counted from i0)
            ef = 1 if clamp else 0
            eps = 0.0
            if j + 2 <= n:
                dx0 = x[0, j + 2] - x[0, j + 1]
                dx1 = x[1, j + 2] - x[1, j + 1]
                dx2 = x[2, j + 2] - x[2, j + 1]
                eps = math.sqrt(dx0 * dx0 + dx1 * dx1 + dx2 * dx2) / rod.l0[j + 1] - 1.0
            s_j = (length - (n - j) * el_len) * (1.0 + eps)  # <= 0: inside the injector
            if clamp:  # Eq. 14: straight, no angular velocity
                x[0, j] = s_j
                x[1, j] = 0.0
                x[2, j] = par.z_inj
                v[0, j] = par.v_inj * (1.0 + eps)
                v[1, j] = 0.0
                v[2, j] = 0.0
                for a in range(3):
                    for b in range(3):
                        q[a, b, j] = 0.0
                    om[a, j] = 0.0
                q[0, 1, j] = 1.0  # d1 = e_y
                q[1, 2, j] = 1.0  # d2 = e_z
                q[2, 0, j] = 1.0  # d3 = e_x, along the pipe
            else:
                # pinned: a guide pivoting freely about the mouth (0, 0, z_inj) holds
                # the rod straight along the straddling element, which tilts freely
                # but does not spin; node j sits on that line. An element taken in
                # (j fell) enters along the guide: no kink at the new Voronoi point.
                j_prev = min(cnt.inj_j[0], n - 1)
                for e in range(j, j_prev):
                    for a in range(3):
                        for b in range(3):
                            q[a, b, e] = q[a, b, j_prev]
                    om[0, e] = om[0, j_prev]
                    om[1, e] = om[1, j_prev]
                cnt.inj_j[0] = j
                g0, g1, g2 = q[2, 0, j], q[2, 1, j], q[2, 2, j]
                x[0, j] = s_j * g0
                x[1, j] = s_j * g1
                x[2, j] = par.z_inj + s_j * g2
                u = par.v_inj * (1.0 + eps)
                v[0, j] = u * g0
                v[1, j] = u * g1
                v[2, j] = u * g2
                om[2, j] = 0.0
        else:
            i0 = 0
            nf = par.nfix_nodes
            ef = par.nfix_elems

        # Views from the first computed node on: the indices below count from i0,
        # which lets LLVM drop numba's negative-index checks.
        m = n - i0  # computed elements; node m is the tip
        xs = (x[0, i0:], x[1, i0:], x[2, i0:])
        vs = (v[0, i0:], v[1, i0:], v[2, i0:])
        fs = (force[0, i0:], force[1, i0:], force[2, i0:])
        nrm = normal[i0:]

        # --- elastic forces (Eqs. 11-12) ---------------------------------------
        bad, big, p_now = _elastic_forces(i0, m, nf, st, rod, par, scr)
        if bad >= 0:
            cnt.it[0] = it
            cnt.length[0] = length
            cnt.bad[0] = bad
            cnt.i0[0] = i0
            cnt.bad_strain[0] = big
            return NON_FINITE if not math.isfinite(big) else STRAIN

        if mode == MODE_INJECT and not clamp:
            # the guide turns with element j: node j's transverse force acts on it
            # about the pivot (the lever x_j - pivot), its axial part is P
            r0, r1, r2 = x[0, i0], x[1, i0], x[2, i0] - par.z_inj
            f0, f1, f2 = force[0, i0], force[1, i0], force[2, i0]
            t0 = r1 * f2 - r2 * f1
            t1 = r2 * f0 - r0 * f2
            t2 = r0 * f1 - r1 * f0
            for a in range(2):  # to the material frame; no spin (om[2] held)
                scr.torque[a, i0] += q[a, 0, i0] * t0 + q[a, 1, i0] * t1 + q[a, 2, i0] * t2
            p_now = -(f0 * q[2, 0, i0] + f1 * q[2, 1, i0] + f2 * q[2, 2, i0])
            if i0 >= 1:
                # the rod upstream in the guide is held straight (its elements enter
                # along it): at the guide's upstream Voronoi point theta = 0, so the
                # naturally curved rod's couple there, G kappa0 (the one `_bend` would
                # give element j), balances the one at its exit; without it a curved
                # rod spins the free guide
                for a in range(2):
                    scr.torque[a, i0] += rod.bend_k[a] * rod.kappa0[a, i0 - 1]

        # --- external forces on free nodes, trial velocities ---------------
        # imperfection (section 4.2): a lateral force on one random free node per
        # step, +-imp sqrt(free nodes), so that each node gets on average the
        # impulse variance of +-imp every step; decays as exp(-t / tau)
        imp = par.imp_force
        i_imp = -1
        f_imp = 0.0
        if imp > 0.0:
            span = m + 1 - nf
            if span > 0:
                i_imp = nf + min(int(_rand(cnt.rng) * span), span - 1)
                f_imp = imp * math.sqrt(span) * math.exp(-t / par.imp_decay)
                f_imp *= 2.0 * _rand(cnt.rng) - 1.0
        if i_imp >= 0:
            fs[1][i_imp] += f_imp
        fs[0][m] += par.tip_fx
        fs[1][m] += par.tip_fy
        fs[2][m] += par.tip_fz
        for i in range(nf):
            nrm[i] = 0.0
        if par.self_on and not _self_contact_forces(i0, n, it, length, st, par, sc, cnt, force):
            cnt.it[0] = it
            cnt.length[0] = length
            cnt.i0[0] = i0
            return SELF_LIST_FULL
        _push(i0 + nf, n, st, rod, par, scr)
        if contact_on:  # the deepest penetration, and the first node at the top
            rr2_max = 0.0
            for i in range(nf, m + 1):
                rr2_max = max(rr2_max, xs[1][i] ** 2 + xs[2][i] ** 2)
            if rr2_max > dr2 and math.sqrt(rr2_max) - dr > cnt.max_pen[0] * dr:
                cnt.max_pen[0] = (math.sqrt(rr2_max) - dr) / dr
            if cnt.it_top[0] < 0:
                for i in range(max(nf, 2), m + 1):
                    if xs[2][i] > par.z_top:
                        cnt.it_top[0] = it
                        cnt.top_node[0] = i0 + i
                        cnt.top_length[0] = length
                        break

        # --- angular momentum (Eq. 12) in the material frame ---------------
        _spin(i0, ef, m, contact_on, lab_damp, dt, st, rod, scr)
        if par.tau > 0.0:  # Kelvin-Voigt, implicit (no step limit)
            _kelvin_voigt(i0, ef, m, st, rod, par, scr, cnt)
            if contact_on:
                _lab_spin(i0 + ef, n, st, scr)
        if par.self_on and cnt.n_active[0] > 0:
            _self_friction(st, rod, par, sc, cnt)

        # --- Coulomb friction (Eqs. 18-19) as a velocity projection, then the
        # positions and directors
        guided = mode == MODE_FIXED and par.tip_guided
        _friction_and_move(i0, nf, ef, m, contact_on, guided, st, rod, par, scr)
        if mode == MODE_FIXED:
            for i in range(nf):
                vs[0][i] = par.vd_x
                vs[1][i] = par.vd_y
                vs[2][i] = par.vd_z
                xs[0][i] += dt * vs[0][i]
                xs[1][i] += dt * vs[1][i]
                xs[2][i] += dt * vs[2][i]
        _turn(i0, ef, m, contact_on, dt, st, rod, scr)

        # --- force output: mean of P over each bin ---------------------------
        it += 1
        if mode == MODE_INJECT:
            length = cnt.length0[0] + par.v_inj * ((it - cnt.it0[0]) * dt)
        cnt.p_sum[0] += p_now
        cnt.p_now[0] = p_now
        cnt.n_acc[0] += 1
        if int(it * dt * steps_per_s) > cnt.n_out[0]:
            k_out = cnt.n_out[0]
            if k_out >= n_out:
                cnt.it[0] = it
                cnt.length[0] = length
                cnt.i0[0] = i0
                return OUTPUT_FULL
            out.force[k_out] = cnt.p_sum[0] / cnt.n_acc[0]
            out.length[k_out] = length if mode == MODE_INJECT else 0.0
            out.tip[k_out] = x[0, n]
            cnt.n_out[0] = k_out + 1
            cnt.p_sum[0] = 0.0
            cnt.n_acc[0] = 0
    cnt.it[0] = it
    cnt.length[0] = length
    cnt.i0[0] = i0
    return OK


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _stretch(
    e: int,
    xs: tuple[np.ndarray, np.ndarray, np.ndarray],
    qs: tuple[np.ndarray, ...],
    inv_l0: np.ndarray,
    fs: tuple[np.ndarray, np.ndarray, np.ndarray],
    ts: tuple[np.ndarray, np.ndarray, np.ndarray],
    stiff: tuple[float, float, float],
    fp: tuple[float, float, float],
) -> tuple[float, float, float, float]:
    """Stretch and shear of element e: f = B gamma (Eq. 11), its couple
    (gamma + d3) x f (Eq. 12) to ts[e]; node e gets f - fp (fp: the lab force of
    element e-1). Returns the lab force and max |gamma|."""
    t0 = xs[0][e + 1] - xs[0][e]
    t1 = xs[1][e + 1] - xs[1][e]
    t2 = xs[2][e + 1] - xs[2][e]
    m0 = qs[0][e] * t0 + qs[1][e] * t1 + qs[2][e] * t2
    m1 = qs[3][e] * t0 + qs[4][e] * t1 + qs[5][e] * t2
    m2 = qs[6][e] * t0 + qs[7][e] * t1 + qs[8][e] * t2
    il = inv_l0[e]
    s0 = m0 * il
    s1 = m1 * il
    s2 = m2 * il - 1.0
    n0 = stiff[0] * s0
    n1 = stiff[1] * s1
    n2 = stiff[2] * s2
    f0 = qs[0][e] * n0 + qs[3][e] * n1 + qs[6][e] * n2
    f1 = qs[1][e] * n0 + qs[4][e] * n1 + qs[7][e] * n2
    f2 = qs[2][e] * n0 + qs[5][e] * n1 + qs[8][e] * n2
    fs[0][e] = f0 - fp[0]
    fs[1][e] = f1 - fp[1]
    fs[2][e] = f2 - fp[2]
    ts[0][e] = m1 * n2 - m2 * n1
    ts[1][e] = m2 * n0 - m0 * n2
    ts[2][e] = m0 * n1 - m1 * n0
    return f0, f1, f2, max(abs(s0), abs(s1), abs(s2))


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _bend(
    k: int,
    th: tuple[np.ndarray, np.ndarray, np.ndarray],
    inv_d0: np.ndarray,
    kap0: tuple[np.ndarray, np.ndarray, np.ndarray],
    bk: tuple[float, float, float],
    ts: tuple[np.ndarray, np.ndarray, np.ndarray],
    cp: tuple[float, float, float],
) -> tuple[float, float, float]:
    """Bending and twist at Voronoi point k from theta (th): kappa = theta / D0,
    q = G (kappa - kappa0) and q' + kappa x q (Eq. 12) on elements k and k+1; cp: what
    element k got from point k-1. Returns what element k+1 gets."""
    th0, th1, th2 = th[0][k], th[1][k], th[2][k]
    idl = inv_d0[k]
    k0 = th0 * idl
    k1 = th1 * idl
    k2 = th2 * idl
    b0 = bk[0] * (k0 - kap0[0][k])
    b1 = bk[1] * (k1 - kap0[1][k])
    b2 = bk[2] * (k2 - kap0[2][k])
    c0 = 0.5 * (th1 * b2 - th2 * b1)
    c1 = 0.5 * (th2 * b0 - th0 * b2)
    c2 = 0.5 * (th0 * b1 - th1 * b0)
    ts[0][k] = (ts[0][k] + cp[0]) + (b0 + c0)
    ts[1][k] = (ts[1][k] + cp[1]) + (b1 + c1)
    ts[2][k] = (ts[2][k] + cp[2]) + (b2 + c2)
    return -b0 + c0, -b1 + c1, -b2 + c2


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _elastic_forces(
    i0: int, m: int, nf: int, st: RodState, rod: RodProps, par: Params, scr: Scratch
) -> tuple[int, float, float]:
    """Elastic forces on nodes i0.. and torques on elements i0.. (Eqs. 11-12).

    Returns (the first element whose strain is beyond max_strain or not finite,
    -1 if none; that strain; the compressive force P that the rod exerts on
    its nf driven nodes, i.e. the one across the injector). Every loop runs
    over views from i0, from 0, branch-free: LLVM vectorises them.
    """
    x, q, inv_l0_all = st.x, st.q, rod.inv_l0
    force, torque = scr.force, scr.torque
    shear_k, bend_k, kappa0 = rod.shear_k, rod.bend_k, rod.kappa0
    max_strain = par.max_strain
    stiff = (shear_k[0], shear_k[1], shear_k[2])
    xs = (x[0, i0:], x[1, i0:], x[2, i0:])
    qs = _director_rows(q, i0)
    inv_l0 = inv_l0_all[i0:]
    fs = (force[0, i0:], force[1, i0:], force[2, i0:])
    ts = (torque[0, i0:], torque[1, i0:], torque[2, i0:])
    fp = (0.0, 0.0, 0.0)
    n_bad = 0
    for e in range(m):
        f0, f1, f2, big = _stretch(e, xs, qs, inv_l0, fs, ts, stiff, fp)
        fp = (f0, f1, f2)
        n_bad += not big < max_strain  # also catches NaN
    fs[0][m] = -fp[0]
    fs[1][m] = -fp[1]
    fs[2][m] = -fp[2]
    if n_bad > 0:  # find the first one (the step is abandoned)
        for e in range(m):
            _, _, _, big = _stretch(e, xs, qs, inv_l0, fs, ts, stiff, fp)
            if not big < max_strain:
                return i0 + e, big, 0.0
    p_now = 0.0
    for i in range(min(nf, m)):
        p_now -= fs[0][i]

    # bending and twist at the Voronoi points k (elements k, k+1): theta from
    # Q_{k+1} Q_k^T, kappa = theta / D0, q = G (kappa - kappa0) with
    # q' + kappa x q (Eq. 12); theta in scr.theta
    th = (scr.theta[0, i0:], scr.theta[1, i0:], scr.theta[2, i0:])
    nv = m - 1
    n_large = 0
    for k in range(nv):
        th[0][k], th[1][k], th[2][k], small = _rot_log(qs, k, k + 1, False)
        n_large += not small
    if n_large > 0:
        for k in range(nv):
            th[0][k], th[1][k], th[2][k], _ = _rot_log(qs, k, k + 1, True)
    kap0 = (kappa0[0, i0:], kappa0[1, i0:], kappa0[2, i0:])
    inv_d0 = rod.inv_d0[i0:]
    bk = (bend_k[0], bend_k[1], bend_k[2])
    cp = (0.0, 0.0, 0.0)  # torque on element k from the Voronoi point k-1
    for k in range(nv):
        cp = _bend(k, th, inv_d0, kap0, bk, ts, cp)
    ts[0][nv] += cp[0]
    ts[1][nv] += cp[1]
    ts[2][nv] += cp[2]
    return -1, 0.0, p_now


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _push(f: int, n: int, st: RodState, rod: RodProps, par: Params, scr: Scratch) -> None:
    """Trial velocities of the free nodes f .. n under the force array, gravity,
    lab damping and the wall (Eqs. 15-17 with Eq. 20, or Eq. 16 where
    par.line_b > 0); the wall's normal force to scr.normal, its normal (ny, nz)
    to scr.wall_n. Branch-free over views from f: LLVM vectorises the linear law."""
    x, v, force = st.x, st.v, scr.force
    xs = (x[1, f:], x[2, f:])
    vs = (v[0, f:], v[1, f:], v[2, f:])
    fs = (force[0, f:], force[1, f:], force[2, f:])
    mass_v = rod.mass[f:]
    inv_m = rod.inv_mass[f:]
    len_v = rod.node_len[f:]
    nrm = scr.normal[f:]
    wall = (scr.wall_n[0, f:], scr.wall_n[1, f:])
    g = (par.gx, par.gy, par.gz)
    c = (par.dt, par.dr, par.k_wall, par.c_wall, par.lab_damp, par.line_b, par.wall_knee,
         par.k_wall2)  # fmt: skip
    contact_on = par.wall_on
    if c[5] > 0.0:
        for i in range(n + 1 - f):
            _push_node(i, xs, vs, fs, mass_v, inv_m, len_v, nrm, wall, g, c, contact_on, True)
    else:
        for i in range(n + 1 - f):
            _push_node(i, xs, vs, fs, mass_v, inv_m, len_v, nrm, wall, g, c, contact_on, False)


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _push_node(
    i: int,
    xs: tuple[np.ndarray, np.ndarray],
    vs: tuple[np.ndarray, np.ndarray, np.ndarray],
    fs: tuple[np.ndarray, np.ndarray, np.ndarray],
    mass_v: np.ndarray,
    inv_m: np.ndarray,
    len_v: np.ndarray,
    nrm: np.ndarray,
    wall: tuple[np.ndarray, np.ndarray],
    g: tuple[float, float, float],
    c: tuple[float, float, float, float, float, float, float, float],
    contact_on: bool,
    line: bool,
) -> None:
    """`_push` for node i; c = (dt, dr, k, C, lab damping, B, knee, k2); line: Eq. 16.
    Beyond the knee penetration the wall stiffens by k2 (a barrier for the loads
    past lock-up; Eq. 20 below it)."""
    dt, dr, kc, cc, lab_damp, line_b, knee, k2 = c
    y = xs[0][i]
    z = xs[1][i]
    rr2 = y * y + z * z
    inside = contact_on and rr2 > dr * dr
    rr = math.sqrt(rr2)
    delta = rr - dr  # radial penetration (Eq. 20: R - dr)
    irr = 1.0 / rr
    ny = y * irr if inside else 0.0
    nz = z * irr if inside else 0.0
    n_el = line_contact_force(delta, dr, line_b, kc) if line else kc * delta
    n_el += k2 * max(delta - knee, 0.0)
    nn = (n_el + cc * (vs[1][i] * ny + vs[2][i] * nz)) * len_v[i]  # Eqs. 15, 17
    nn = nn if inside and nn > 0.0 else 0.0
    wall[0][i] = ny
    wall[1][i] = nz
    nrm[i] = nn
    mi = mass_v[i]
    fx = fs[0][i] + mi * g[0] - lab_damp * mi * vs[0][i]
    fy = fs[1][i] + mi * g[1] - nn * ny - lab_damp * mi * vs[1][i]
    fz = fs[2][i] + mi * g[2] - nn * nz - lab_damp * mi * vs[2][i]
    h = dt * inv_m[i]
    vs[0][i] += h * fx
    vs[1][i] += h * fy
    vs[2][i] += h * fz


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _spin(
    i0: int,
    ef: int,
    m: int,
    contact_on: bool,
    lab_damp: float,
    dt: float,
    st: RodState,
    rod: RodProps,
    scr: Scratch,
) -> None:
    """Trial angular velocities of the free elements from i0 + ef on (Eq. 12,
    material frame), and with a wall their lab-frame values (scr.om_lab) for
    the friction pass; over views from the first free element (vectorised)."""
    f = i0 + ef
    om, torque, inertia, inv_i = st.om, scr.torque, rod.inertia, rod.inv_inertia
    oms = (om[0, f:], om[1, f:], om[2, f:])
    ts = (torque[0, f:], torque[1, f:], torque[2, f:])
    iner = (inertia[0, f:], inertia[1, f:], inertia[2, f:])
    inv_is = (inv_i[0, f:], inv_i[1, f:], inv_i[2, f:])
    qs = _director_rows(st.q, f)
    was = (scr.om_lab[0, f:], scr.om_lab[1, f:], scr.om_lab[2, f:])
    for e in range(i0 + m - f):
        w0, w1, w2 = oms[0][e], oms[1][e], oms[2][e]
        j0, j1, j2 = iner[0][e], iner[1][e], iner[2][e]
        # - om x (I om)
        g0 = -(w1 * j2 * w2 - w2 * j1 * w1)
        g1 = -(w2 * j0 * w0 - w0 * j2 * w2)
        g2 = -(w0 * j1 * w1 - w1 * j0 * w0)
        tq0 = ts[0][e] + g0
        tq1 = ts[1][e] + g1
        tq2 = ts[2][e] + g2
        if lab_damp > 0.0:
            tq0 -= lab_damp * j0 * w0
            tq1 -= lab_damp * j1 * w1
            tq2 -= lab_damp * j2 * w2
        w0 += dt * tq0 * inv_is[0][e]
        w1 += dt * tq1 * inv_is[1][e]
        w2 += dt * tq2 * inv_is[2][e]
        oms[0][e] = w0
        oms[1][e] = w1
        oms[2][e] = w2
        if contact_on:
            was[0][e] = qs[0][e] * w0 + qs[3][e] * w1 + qs[6][e] * w2
            was[1][e] = qs[1][e] * w0 + qs[4][e] * w1 + qs[7][e] * w2
            was[2][e] = qs[2][e] * w0 + qs[5][e] * w1 + qs[8][e] * w2


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _friction_and_move(
    i0: int,
    nf: int,
    ef: int,
    m: int,
    contact_on: bool,
    guided: bool,
    st: RodState,
    rod: RodProps,
    par: Params,
    scr: Scratch,
) -> None:
    """The free nodes i0 + nf .. i0 + m: friction impulse (`_friction_impulse`,
    every node's from the trial state: Jacobi), new velocity and position. The
    impulse's moment r n x J (Eq. 19), shared by the node's free elements, goes
    to scr.fmom for `_turn`; driven nodes give none."""
    x, v, fmom = st.x, st.v, scr.fmom
    r, dt = par.radius, par.dt
    mus = (par.mu_sa, par.mu_da, par.mu_sl, par.mu_dl)
    n = i0 + m
    for i in range(i0, i0 + nf):
        fmom[0, i] = 0.0
        fmom[1, i] = 0.0
        fmom[2, i] = 0.0
    if contact_on:
        # nodes i0 + lo .. n - 1 have free elements on both sides
        lo = min(max(nf, ef + 1), m)
        for i in range(i0 + nf, i0 + lo):
            _friction_node(i, i0 + ef, n, st, rod, scr, r, dt, mus)
        _friction_interior(i0 + lo, n, st, rod, scr, r, dt, mus)
        _friction_node(n, i0 + ef, n, st, rod, scr, r, dt, mus)
    if guided:
        v[1, n] = 0.0
        v[2, n] = 0.0
    f = i0 + nf
    xs = (x[0, f:], x[1, f:], x[2, f:])
    vs = (v[0, f:], v[1, f:], v[2, f:])
    for i in range(n + 1 - f):
        xs[0][i] += dt * vs[0][i]
        xs[1][i] += dt * vs[1][i]
        xs[2][i] += dt * vs[2][i]


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _friction_node(
    i: int,
    e_first: int,
    n: int,
    st: RodState,
    rod: RodProps,
    scr: Scratch,
    r: float,
    dt: float,
    mus: tuple[float, float, float, float],
) -> None:
    """Friction at node i with or without free elements on either side (the
    ends of the computed rod); elements e_first .. n-1 are free."""
    v, wl, imin, normal = st.v, scr.om_lab, rod.inv_imin, scr.normal
    has_a = i - 1 >= e_first
    has_b = i >= e_first and i < n
    share = 1.0
    c_rot = 0.0  # rotational compliance of the free elements beside the node
    wx = wy = wz = 0.0  # the cross-section's angular velocity
    if has_a and has_b:
        share = 0.5
        wx = 0.5 * (wl[0, i - 1] + wl[0, i])
        wy = 0.5 * (wl[1, i - 1] + wl[1, i])
        wz = 0.5 * (wl[2, i - 1] + wl[2, i])
        c_rot = 0.25 * (imin[i - 1] + imin[i])
    elif has_a:
        wx, wy, wz = wl[0, i - 1], wl[1, i - 1], wl[2, i - 1]
        c_rot = imin[i - 1]
    elif has_b:
        wx, wy, wz = wl[0, i], wl[1, i], wl[2, i]
        c_rot = imin[i]
    else:
        share = 0.0
    ny, nz = scr.wall_n[0, i], scr.wall_n[1, i]
    jx, jy, jz = _friction_impulse(
        v[0, i], v[1, i], v[2, i], ny, nz, wx, wy, wz, normal[i] * dt, rod.inv_mass[i],
        2.0 * c_rot, r, mus[0], mus[1], mus[2], mus[3],
    )  # fmt: skip
    rs = r * share
    scr.fmom[0, i] = rs * (ny * jz - nz * jy)
    scr.fmom[1, i] = rs * (nz * jx)
    scr.fmom[2, i] = rs * (-ny * jx)
    h = rod.inv_mass[i]
    v[0, i] += jx * h
    v[1, i] += jy * h
    v[2, i] += jz * h


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _friction_interior(
    f: int,
    end: int,
    st: RodState,
    rod: RodProps,
    scr: Scratch,
    r: float,
    dt: float,
    mus: tuple[float, float, float, float],
) -> None:
    """`_friction_node` for the nodes f .. end-1 (free elements on both sides),
    branch-free over views from f, so that LLVM vectorises it."""
    v, w = st.v, scr.om_lab
    nrm = scr.normal[f:]
    wall = (scr.wall_n[0, f:], scr.wall_n[1, f:])
    fmom = (scr.fmom[0, f:], scr.fmom[1, f:], scr.fmom[2, f:])
    was = (w[0, f - 1 :], w[1, f - 1 :], w[2, f - 1 :])  # element i-1 at [i]
    vs = (v[0, f:], v[1, f:], v[2, f:])
    inv_m = rod.inv_mass[f:]
    imin = rod.inv_imin[f - 1 :]
    for i in range(end - f):
        ny = wall[0][i]
        nz = wall[1][i]
        jx, jy, jz = _friction_impulse(
            vs[0][i], vs[1][i], vs[2][i], ny, nz,
            0.5 * (was[0][i] + was[0][i + 1]),
            0.5 * (was[1][i] + was[1][i + 1]),
            0.5 * (was[2][i] + was[2][i + 1]),
            nrm[i] * dt, inv_m[i], 2.0 * (0.25 * (imin[i] + imin[i + 1])), r,
            mus[0], mus[1], mus[2], mus[3],
        )  # fmt: skip
        rs = r * 0.5
        fmom[0][i] = rs * (ny * jz - nz * jy)
        fmom[1][i] = rs * (nz * jx)
        fmom[2][i] = rs * (-ny * jx)
        h = inv_m[i]
        vs[0][i] += jx * h
        vs[1][i] += jy * h
        vs[2][i] += jz * h


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _turn(
    i0: int, ef: int, m: int, contact_on: bool, dt: float, st: RodState, rod: RodProps, scr: Scratch
) -> None:
    """The free elements from i0 + ef on take their nodes' friction moments
    (scr.fmom) and rotate, Q <- exp(-dt [om]x) Q. Every loop runs over views
    from its first index, from 0: that lets LLVM vectorise it."""
    f = i0 + ef  # first free element
    ne = i0 + m - f  # free elements
    om, inv_i = st.om, rod.inv_inertia
    fmom = (scr.fmom[0, f:], scr.fmom[1, f:], scr.fmom[2, f:])
    oms = (om[0, f:], om[1, f:], om[2, f:])
    qs = _director_rows(st.q, f)
    inv_is = (inv_i[0, f:], inv_i[1, f:], inv_i[2, f:])
    if contact_on:
        for e in range(ne):
            tx = fmom[0][e] + fmom[0][e + 1]
            ty = fmom[1][e] + fmom[1][e + 1]
            tz = fmom[2][e] + fmom[2][e + 1]
            oms[0][e] += (qs[0][e] * tx + qs[1][e] * ty + qs[2][e] * tz) * inv_is[0][e]
            oms[1][e] += (qs[3][e] * tx + qs[4][e] * ty + qs[5][e] * tz) * inv_is[1][e]
            oms[2][e] += (qs[6][e] * tx + qs[7][e] * ty + qs[8][e] * tz) * inv_is[2][e]
    # branch-free series rotations unless some element turns by more than
    # sqrt(SMALL_ANGLE2) this step
    n_large = 0
    for e in range(ne):
        a2 = (dt * oms[0][e]) ** 2 + (dt * oms[1][e]) ** 2 + (dt * oms[2][e]) ** 2
        n_large += a2 >= SMALL_ANGLE2
    if n_large == 0:
        for e in range(ne):
            wx, wy, wz = dt * oms[0][e], dt * oms[1][e], dt * oms[2][e]
            sa, ca = _small_angle(wx * wx + wy * wy + wz * wz)
            _rotate_by(qs, e, wx, wy, wz, sa, ca)
    else:
        for e in range(ne):
            _rotate(qs, e, dt * oms[0][e], dt * oms[1][e], dt * oms[2][e])


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _friction_impulse(
    vx: float,
    vy: float,
    vz: float,
    ny: float,
    nz: float,
    wx: float,
    wy: float,
    wz: float,
    bound: float,
    inv_m: float,
    c_rot: float,
    r: float,
    mu_sa: float,
    mu_da: float,
    mu_sl: float,
    mu_dl: float,
) -> tuple[float, float, float]:
    """Coulomb friction impulse J on a node in contact, implicit (Eqs. 18-19).

    The slip ``u`` of the contact point on the rod's surface (``v + om x r n``,
    tangential part, n = (0, ny, nz) the wall normal) is taken from the trial
    velocities v and lab-frame angular velocity om, after all other forces. An
    impulse ``J`` applied there changes the slip by ``J / m_eff``, with ``1 /
    m_eff = inv_m + r^2 c_rot``: c_rot is the rotational compliance of the
    node's free elements (the smallest moment of inertia, counted twice because
    each element also takes its other node's impulse, so that ``m_eff`` never
    overestimates the true effective mass).

    Stick: if the impulse that cancels the slip, ``m_eff |u|``, is within the
    static bound ``mu_s N dt`` (``bound = N dt``), it is applied and the contact
    point stops. Slide: otherwise the dynamic impulse ``mu_d N dt`` is applied
    against the trial slip. Either way the impulse opposes the slip and never
    exceeds what stops it, so friction never reverses the slip and always
    dissipates; there is no regularisation speed and no extra time-step limit.
    Axial (along the pipe) and lateral (around it) components use their own
    coefficients. Every node's impulse comes from the trial state (Jacobi, not
    Gauss-Seidel): nodes are independent. With bound = 0 (no contact) J = 0.
    """
    ux = vx + r * (wy * nz - wz * ny)
    uy = vy + r * (-wx * nz)
    uz = vz + r * (wx * ny)
    # tangential slip: axial component ux, lateral (circumferential) ul along (0, -nz, ny)
    ul = -uy * nz + uz * ny
    speed = math.sqrt(ux * ux + ul * ul)
    m_eff = 1.0 / (inv_m + r * r * c_rot)
    cancel = m_eff * speed
    slide = bound / speed  # not finite at zero slip, then unused: branch-free
    ja = m_eff * ux if cancel <= mu_sa * bound else mu_da * slide * ux
    jl = m_eff * ul if cancel <= mu_sl * bound else mu_dl * slide * ul
    # the impulse on the rod opposes the slip
    return -ja, jl * nz, -jl * ny


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _kelvin_voigt(
    i0: int, ef: int, m: int, st: RodState, rod: RodProps, par: Params, scr: Scratch,
    cnt: Counters,
) -> None:  # fmt: skip
    """Kelvin-Voigt damping of bending and twist (retardation time tau), implicit:
    the couple tau G d(kappa)/dt at each Voronoi point, with d(kappa)/dt =
    (om_k+1 - om_k) / D0 per material component, taken at the new angular
    velocities: (I + dt C) om' = I om* for the trial om*, C the damping matrix.
    It is tridiagonal along the rod for each component and solved exactly (Thomas
    algorithm), which keeps the scheme stable at the undamped step whatever tau
    (a per-point split would not be: it drives the shear-rotation coupling
    unstable). The matrix changes only with the first free element: its
    factorisation (scr.tri_c, scr.tri_inv) is kept until then, and each step
    only runs the two sweeps, the three components side by side. Driven
    elements keep their angular velocity (they enter the right side). Stretch
    and shear are not damped."""
    om, iner, bk = st.om, rod.inertia, rod.bend_k
    cp, inv = scr.tri_c, scr.tri_inv
    f = i0 + ef  # first free element
    n = i0 + m
    if n - f < 1:
        return
    h_tau = par.dt * par.tau
    # alpha_k = dt tau G_a / D0 couples elements k and k+1 (Voronoi point k);
    # row e: (I_e + alpha_{e-1} + alpha_e) w_e - alpha_{e-1} w_{e-1} - alpha_e w_{e+1}
    link = f >= 1 and f - 1 >= i0  # a driven element before the first free one
    if cnt.kv_first[0] != f or cnt.kv_h_tau[0] != h_tau:
        for a in range(3):
            ka = h_tau * bk[a]
            al_prev = ka * rod.inv_d0[f - 1] if link else 0.0
            c_prev = 0.0
            for e in range(f, n):
                al = ka * rod.inv_d0[e] if e < n - 1 else 0.0
                sub = -al_prev if e > f else 0.0
                den = iner[a, e] + al_prev + al - sub * c_prev
                inv[a, e] = 1.0 / den
                cp[a, e] = -al / den
                c_prev = cp[a, e]
                al_prev = al
        cnt.kv_first[0] = f
        cnt.kv_h_tau[0] = h_tau
    # forward sweep: d_e = (I_e w*_e + alpha_{e-1} d_{e-1}) / den_e (the sub-diagonal is
    # -alpha_{e-1}); the driven element's known w enters row f
    k0, k1, k2 = h_tau * bk[0], h_tau * bk[1], h_tau * bk[2]
    if link:
        idl = rod.inv_d0[f - 1]
        d0 = k0 * idl * om[0, f - 1]
        d1 = k1 * idl * om[1, f - 1]
        d2 = k2 * idl * om[2, f - 1]
    else:
        d0 = d1 = d2 = 0.0
    dps = scr.tri_d
    for e in range(f, n):
        # the term from row e-1 (or the known driven element for e = f)
        d0 = (iner[0, e] * om[0, e] + d0) * inv[0, e]
        d1 = (iner[1, e] * om[1, e] + d1) * inv[1, e]
        d2 = (iner[2, e] * om[2, e] + d2) * inv[2, e]
        dps[0, e] = d0
        dps[1, e] = d1
        dps[2, e] = d2
        if e < n - 1:
            al_e = rod.inv_d0[e]
            d0 *= k0 * al_e
            d1 *= k1 * al_e
            d2 *= k2 * al_e
    w0, w1, w2 = dps[0, n - 1], dps[1, n - 1], dps[2, n - 1]
    om[0, n - 1] = w0
    om[1, n - 1] = w1
    om[2, n - 1] = w2
    for e in range(n - 2, f - 1, -1):
        w0 = dps[0, e] - cp[0, e] * w0
        w1 = dps[1, e] - cp[1, e] * w1
        w2 = dps[2, e] - cp[2, e] * w2
        om[0, e] = w0
        om[1, e] = w1
        om[2, e] = w2


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _lab_spin(f: int, n: int, st: RodState, scr: Scratch) -> None:
    """The lab-frame angular velocities of elements f .. n-1 into scr.om_lab."""
    q, om, w = st.q, st.om, scr.om_lab
    for e in range(f, n):
        w[0, e] = q[0, 0, e] * om[0, e] + q[1, 0, e] * om[1, e] + q[2, 0, e] * om[2, e]
        w[1, e] = q[0, 1, e] * om[0, e] + q[1, 1, e] * om[1, e] + q[2, 1, e] * om[2, e]
        w[2, e] = q[0, 2, e] * om[0, e] + q[1, 2, e] * om[1, e] + q[2, 2, e] * om[2, e]


# --- contact of the rod with itself -------------------------------------------


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _closest(x: np.ndarray, a: int, b: int) -> tuple[float, float, float, float, float]:
    """Closest points of the centreline segments of elements a and b:
    (c, s, t) with c = p_a(s) - p_b(t) (3 components), s, t in [0, 1]."""
    pa0, pa1, pa2 = x[0, a], x[1, a], x[2, a]
    pb0, pb1, pb2 = x[0, b], x[1, b], x[2, b]
    da0, da1, da2 = x[0, a + 1] - pa0, x[1, a + 1] - pa1, x[2, a + 1] - pa2
    db0, db1, db2 = x[0, b + 1] - pb0, x[1, b + 1] - pb1, x[2, b + 1] - pb2
    r0, r1, r2 = pa0 - pb0, pa1 - pb1, pa2 - pb2
    la = da0 * da0 + da1 * da1 + da2 * da2
    lb = db0 * db0 + db1 * db1 + db2 * db2
    ab = da0 * db0 + da1 * db1 + da2 * db2
    ar = da0 * r0 + da1 * r1 + da2 * r2
    br = db0 * r0 + db1 * r1 + db2 * r2
    den = la * lb - ab * ab
    s = 0.0
    if den > 1e-12 * la * lb:  # not parallel
        s = min(max((ab * br - ar * lb) / den, 0.0), 1.0)
    t = (ab * s + br) / lb
    if t < 0.0:
        t = 0.0
        s = min(max(-ar / la, 0.0), 1.0)
    elif t > 1.0:
        t = 1.0
        s = min(max((ab - ar) / la, 0.0), 1.0)
    c0 = r0 + s * da0 - t * db0
    c1 = r1 + s * da1 - t * db1
    c2 = r2 + s * da2 - t * db2
    return c0, c1, c2, s, t


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _self_build(
    i0: int, n: int, x: np.ndarray, par: Params, sc: SelfContact, cnt: Counters
) -> bool:
    """The candidate pairs: elements a < b of i0..n-1 with b - a >= par.self_gap
    whose centreline segments are closer than d + skin. Broad phase: elements
    binned along x by their midpoints in cells of 1.25 l0 + d + skin (a pair
    closer than d + skin lies in one cell or in two neighbouring ones), by a
    counting sort. Returns False if the list is full."""
    reach = 2.0 * par.radius + par.skin
    h = 1.25 * par.el_len + reach
    ncell = sc.start.shape[0] - 1
    xmin = math.inf
    for e in range(i0, n):
        xmin = min(xmin, 0.5 * (x[0, e] + x[0, e + 1]))
    for c in range(ncell + 1):
        sc.start[c] = 0
    for e in range(i0, n):
        c = int((0.5 * (x[0, e] + x[0, e + 1]) - xmin) / h)
        c = min(max(c, 0), ncell - 1)
        sc.cell[e] = c
        sc.start[c + 1] += 1
    for c in range(ncell):
        sc.start[c + 1] += sc.start[c]
    for c in range(ncell):  # cursor: the next free entry of cell c
        sc.fill[c] = sc.start[c]
    for e in range(i0, n):  # within a cell, by element index
        c = sc.cell[e]
        sc.order[sc.fill[c]] = e
        sc.fill[c] += 1
    cap = sc.pairs.shape[1]
    gap = par.self_gap
    reach2 = reach * reach
    k = 0
    full = False
    for ia in range(n - i0):
        a = sc.order[ia]
        c = sc.cell[a]
        hi = sc.start[min(c + 2, ncell)]
        for ib in range(ia + 1, hi):  # the rest of a's cell, and the next cell
            b = sc.order[ib]
            lo_e = min(a, b)
            hi_e = max(a, b)
            if hi_e - lo_e < gap:
                continue
            c0, c1, c2, _, _ = _closest(x, lo_e, hi_e)
            if c0 * c0 + c1 * c1 + c2 * c2 < reach2:
                if k < cap:
                    sc.pairs[0, k] = lo_e
                    sc.pairs[1, k] = hi_e
                    k += 1
                else:
                    full = True
    cnt.n_pairs[0] = k
    cnt.n_builds[0] += 1
    cnt.built_i0[0] = i0
    for a in range(3):
        for i in range(i0, n + 1):
            sc.x_ref[a, i] = x[a, i]
    return not full


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _self_contact_forces(
    i0: int, n: int, it: int, length: float, st: RodState, par: Params, sc: SelfContact,
    cnt: Counters, force: np.ndarray,
) -> bool:  # fmt: skip
    """Normal forces between elements in contact (capsules of radius r closer
    than d = 2 r): a penalty k_self l0 delta plus damping c_self l0 d(delta)/dt
    on the penetration delta = d - |c| (the wall's law, Eqs. 17 and 20, per
    element pair), never pulling; applied at the closest points and shared by
    each element's nodes as (1 - s, s). The pairs in contact and their N,
    normal, s, t go to sc.active / sc.geo for `_self_friction`. The candidate
    list is rebuilt first when needed. Returns False if it is full."""
    x, v = st.x, st.v
    ok = True
    rebuild = cnt.n_pairs[0] < 0 or cnt.built_i0[0] != i0
    if not rebuild:
        half2 = 0.25 * par.skin * par.skin
        big = 0
        xr = (sc.x_ref[0, i0:], sc.x_ref[1, i0:], sc.x_ref[2, i0:])
        xs = (x[0, i0:], x[1, i0:], x[2, i0:])
        for i in range(n + 1 - i0):
            d0 = xs[0][i] - xr[0][i]
            d1 = xs[1][i] - xr[1][i]
            d2 = xs[2][i] - xr[2][i]
            big += d0 * d0 + d1 * d1 + d2 * d2 > half2
        rebuild = big > 0
    if rebuild:
        ok = _self_build(i0, n, x, par, sc, cnt)
    d = 2.0 * par.radius
    d2 = d * d
    kl = par.k_self * par.el_len
    cl = par.c_self * par.el_len
    n_act = 0
    for k in range(cnt.n_pairs[0]):
        a = sc.pairs[0, k]
        b = sc.pairs[1, k]
        c0, c1, c2, s, t = _closest(x, a, b)
        dist2 = c0 * c0 + c1 * c1 + c2 * c2
        if dist2 >= d2:
            continue
        dist = math.sqrt(dist2)
        if dist < 1e-9 * d:  # centrelines cross: push along the pipe's radius
            c0, c1, c2, dist = 0.0, 0.0, 1e-9 * d, 1e-9 * d
        inv = 1.0 / dist
        n0, n1, n2 = c0 * inv, c1 * inv, c2 * inv  # from b towards a
        delta = d - dist
        u0 = (1 - s) * v[0, a] + s * v[0, a + 1] - (1 - t) * v[0, b] - t * v[0, b + 1]
        u1 = (1 - s) * v[1, a] + s * v[1, a + 1] - (1 - t) * v[1, b] - t * v[1, b + 1]
        u2 = (1 - s) * v[2, a] + s * v[2, a + 1] - (1 - t) * v[2, b] - t * v[2, b + 1]
        closing = -(u0 * n0 + u1 * n1 + u2 * n2)  # d(delta)/dt
        nn = kl * delta + cl * closing
        if nn <= 0.0:
            continue
        f0, f1, f2 = nn * n0, nn * n1, nn * n2
        force[0, a] += (1 - s) * f0
        force[1, a] += (1 - s) * f1
        force[2, a] += (1 - s) * f2
        force[0, a + 1] += s * f0
        force[1, a + 1] += s * f1
        force[2, a + 1] += s * f2
        force[0, b] -= (1 - t) * f0
        force[1, b] -= (1 - t) * f1
        force[2, b] -= (1 - t) * f2
        force[0, b + 1] -= t * f0
        force[1, b + 1] -= t * f1
        force[2, b + 1] -= t * f2
        sc.active[n_act] = k
        sc.geo[0, n_act] = nn
        sc.geo[1, n_act] = n0
        sc.geo[2, n_act] = n1
        sc.geo[3, n_act] = n2
        sc.geo[4, n_act] = s
        sc.geo[5, n_act] = t
        n_act += 1
        if delta > cnt.max_self_pen[0] * d:
            cnt.max_self_pen[0] = delta / d
        if cnt.self_it[0] < 0:
            cnt.self_it[0] = it
            cnt.self_length[0] = length
            cnt.self_pair[0] = a
            cnt.self_pair[1] = b
    cnt.n_active[0] = n_act
    return ok


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _self_friction(
    st: RodState, rod: RodProps, par: Params, sc: SelfContact, cnt: Counters
) -> None:
    """Coulomb friction between the rod's surfaces at the pairs in contact, as
    an implicit velocity projection like the wall's (`_friction_impulse`): the
    slip of the two surface points (centreline velocities at s, t plus om x
    (-+ r n)) is cancelled if that takes at most mu N dt, else mu N dt is
    applied against it. Pairs one after the other (Gauss-Seidel: each sees the
    velocities its predecessors left), so an impulse never reverses its slip.
    The impulse J on element a (-J on b) acts on the nodes as (1 - s, s) and
    turns both elements by the moment -r n x J."""
    v, q, om = st.v, st.q, st.om
    r = par.radius
    bound_f = par.mu_self * par.dt
    for k in range(cnt.n_active[0]):
        pk = sc.active[k]
        a = sc.pairs[0, pk]
        b = sc.pairs[1, pk]
        nn = sc.geo[0, k]
        n0, n1, n2 = sc.geo[1, k], sc.geo[2, k], sc.geo[3, k]
        s, t = sc.geo[4, k], sc.geo[5, k]
        # the elements' lab-frame angular velocities (rows of q are the directors)
        wa0 = q[0, 0, a] * om[0, a] + q[1, 0, a] * om[1, a] + q[2, 0, a] * om[2, a]
        wa1 = q[0, 1, a] * om[0, a] + q[1, 1, a] * om[1, a] + q[2, 1, a] * om[2, a]
        wa2 = q[0, 2, a] * om[0, a] + q[1, 2, a] * om[1, a] + q[2, 2, a] * om[2, a]
        wb0 = q[0, 0, b] * om[0, b] + q[1, 0, b] * om[1, b] + q[2, 0, b] * om[2, b]
        wb1 = q[0, 1, b] * om[0, b] + q[1, 1, b] * om[1, b] + q[2, 1, b] * om[2, b]
        wb2 = q[0, 2, b] * om[0, b] + q[1, 2, b] * om[1, b] + q[2, 2, b] * om[2, b]
        # slip of a's surface point (at -r n) against b's (at +r n):
        # u = va - vb - r (wa + wb) x n
        ws0, ws1, ws2 = wa0 + wb0, wa1 + wb1, wa2 + wb2
        u0 = (1 - s) * v[0, a] + s * v[0, a + 1] - (1 - t) * v[0, b] - t * v[0, b + 1]
        u1 = (1 - s) * v[1, a] + s * v[1, a + 1] - (1 - t) * v[1, b] - t * v[1, b + 1]
        u2 = (1 - s) * v[2, a] + s * v[2, a + 1] - (1 - t) * v[2, b] - t * v[2, b + 1]
        u0 -= r * (ws1 * n2 - ws2 * n1)
        u1 -= r * (ws2 * n0 - ws0 * n2)
        u2 -= r * (ws0 * n1 - ws1 * n0)
        un = u0 * n0 + u1 * n1 + u2 * n2
        u0 -= un * n0
        u1 -= un * n1
        u2 -= un * n2
        speed = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        if speed == 0.0:
            continue
        im = rod.inv_mass
        inv_meff = (
            (1 - s) ** 2 * im[a] + s * s * im[a + 1] + (1 - t) ** 2 * im[b] + t * t * im[b + 1]
            + r * r * (rod.inv_imin[a] + rod.inv_imin[b])
        )  # fmt: skip
        m_eff = 1.0 / inv_meff
        bound = bound_f * nn
        g = -m_eff if m_eff * speed <= bound else -bound / speed  # J = g u
        j0, j1, j2 = g * u0, g * u1, g * u2
        v[0, a] += (1 - s) * j0 * im[a]
        v[1, a] += (1 - s) * j1 * im[a]
        v[2, a] += (1 - s) * j2 * im[a]
        v[0, a + 1] += s * j0 * im[a + 1]
        v[1, a + 1] += s * j1 * im[a + 1]
        v[2, a + 1] += s * j2 * im[a + 1]
        v[0, b] -= (1 - t) * j0 * im[b]
        v[1, b] -= (1 - t) * j1 * im[b]
        v[2, b] -= (1 - t) * j2 * im[b]
        v[0, b + 1] -= t * j0 * im[b + 1]
        v[1, b + 1] -= t * j1 * im[b + 1]
        v[2, b + 1] -= t * j2 * im[b + 1]
        # moment -r n x J on both elements, to their material frames
        m0 = -r * (n1 * j2 - n2 * j1)
        m1 = -r * (n2 * j0 - n0 * j2)
        m2 = -r * (n0 * j1 - n1 * j0)
        ii = rod.inv_inertia
        for e in (a, b):
            om[0, e] += (q[0, 0, e] * m0 + q[0, 1, e] * m1 + q[0, 2, e] * m2) * ii[0, e]
            om[1, e] += (q[1, 0, e] * m0 + q[1, 1, e] * m1 + q[1, 2, e] * m2) * ii[1, e]
            om[2, e] += (q[2, 0, e] * m0 + q[2, 1, e] * m1 + q[2, 2, e] * m2) * ii[2, e]


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)
def energies(
    x: np.ndarray,
    v: np.ndarray,
    q: np.ndarray,
    om: np.ndarray,
    l0: np.ndarray,
    d0: np.ndarray,
    kappa0: np.ndarray,
    mass: np.ndarray,
    inertia: np.ndarray,
    shear_k: np.ndarray,
    bend_k: np.ndarray,
    gravity: np.ndarray,
) -> np.ndarray:
    """(kinetic, rotational, stretch+shear, bend+twist, gravity) energies, J."""
    n = l0.shape[0]
    out = np.zeros(5)
    for i in range(n + 1):
        out[0] += 0.5 * mass[i] * (v[0, i] ** 2 + v[1, i] ** 2 + v[2, i] ** 2)
        out[4] -= mass[i] * (gravity[0] * x[0, i] + gravity[1] * x[1, i] + gravity[2] * x[2, i])
    for e in range(n):
        for a in range(3):
            out[1] += 0.5 * inertia[a, e] * om[a, e] ** 2
        t0 = x[0, e + 1] - x[0, e]
        t1 = x[1, e + 1] - x[1, e]
        t2 = x[2, e + 1] - x[2, e]
        s = np.empty(3)
        for a in range(3):
            s[a] = (q[a, 0, e] * t0 + q[a, 1, e] * t1 + q[a, 2, e] * t2) / l0[e]
        s[2] -= 1.0
        for a in range(3):
            out[2] += 0.5 * l0[e] * shear_k[a] * s[a] ** 2
    qs = _director_rows(q, 0)
    for k in range(n - 1):
        th0, th1, th2, _ = _rot_log(qs, k, k + 1, True)
        th = (th0, th1, th2)
        for a in range(3):
            dk = th[a] / d0[k] - kappa0[a, k]
            out[3] += 0.5 * d0[k] * bend_k[a] * dk * dk
    return out


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)
def min_self_distance(
    x: np.ndarray, i0: int, min_gap: int, cutoff: float
) -> tuple[float, int, int]:
    """Smallest distance between centreline segments at least `min_gap` apart.

    Segments are elements i0..n-1; pairs whose first nodes are more than
    `cutoff` apart are skipped. Returns (distance, element a, element b), or
    (inf, -1, -1). Used for lock-up by self-contact (distance below d).
    """
    n = x.shape[1] - 1
    best = np.inf
    ba = -1
    bb = -1
    c2max = cutoff * cutoff
    for a in range(i0, n):
        pa0 = x[0, a]
        pa1 = x[1, a]
        pa2 = x[2, a]
        da0 = x[0, a + 1] - pa0
        da1 = x[1, a + 1] - pa1
        da2 = x[2, a + 1] - pa2
        la = da0 * da0 + da1 * da1 + da2 * da2
        for b in range(a + min_gap, n):
            pb0 = x[0, b]
            pb1 = x[1, b]
            pb2 = x[2, b]
            r0 = pa0 - pb0
            r1 = pa1 - pb1
            r2 = pa2 - pb2
            if r0 * r0 + r1 * r1 + r2 * r2 > c2max:
                continue
            db0 = x[0, b + 1] - pb0
            db1 = x[1, b + 1] - pb1
            db2 = x[2, b + 1] - pb2
            lb = db0 * db0 + db1 * db1 + db2 * db2
            ab = da0 * db0 + da1 * db1 + da2 * db2
            ar = da0 * r0 + da1 * r1 + da2 * r2
            br = db0 * r0 + db1 * r1 + db2 * r2
            den = la * lb - ab * ab
            s = 0.0
            if den > 1e-30:
                s = min(max((ab * br - ar * lb) / den, 0.0), 1.0)
            tt = (ab * s + br) / lb
            if tt < 0.0:
                tt = 0.0
                s = min(max(-ar / la, 0.0), 1.0)
            elif tt > 1.0:
                tt = 1.0
                s = min(max((ab - ar) / la, 0.0), 1.0)
            c0 = r0 + s * da0 - tt * db0
            c1 = r1 + s * da1 - tt * db1
            c2 = r2 + s * da2 - tt * db2
            dist = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            if dist < best:
                best = dist
                ba = a
                bb = b
    return best, ba, bb
