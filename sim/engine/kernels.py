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

Time stepping is symplectic Euler: forces at (x, Q) (`_elastic_forces`),
velocities updated (`_push`, `_spin`), then friction as a velocity projection
(`_friction_and_move`, `_friction_impulse`), then positions and directors
(``Q <- exp(-dt [om]x) Q``, `_turn`). One call runs many steps; no Python runs
per step.

Speed: LLVM vectorises a numba loop only if it runs from 0 over 1-D views
(``x[0, i0:]``; a start that may be negative keeps numba's wrap-around check
on every index) and has no branch it cannot turn into a select and no call.
So each phase is a few such loops over views from its first index; the rare
cases (an angle beyond the series' range, the line-contact law, Kelvin-Voigt
damping, a blow-up, the ends of the rod) take a separate scalar path. Loop
order and arithmetic are those of the plain formulas: results agree with a
scalar implementation to rounding.

Boundary modes (``ip[IP_MODE]``):

* ``MODE_INJECT``: the injector at x = 0 feeds the rod at speed v (Eq. 14).
  Nodes farther than the injected length l(t) from the tip are upstream of the
  injector; only the most downstream of them (index ``j``) is computed, driven
  kinematically on the injector line at the strain of the first free element
  (releasing nodes at unstrained spacing kicks the rod every l0 / v). With
  ``IP_CLAMP = 1`` the element straddling the injector keeps the straight
  orientation with zero angular velocity (Eq. 14, clamped); with 0 it tilts
  freely (no bending moment crosses the injector) but does not spin (pinned).
  Elements and nodes upstream of ``j`` are not computed: the cost is
  proportional to the injected length.
* ``MODE_FIXED``: nodes ``0..IP_NFIX_NODES-1`` move at the constant velocity
  ``P_VD*``; elements ``0..IP_NFIX_ELEMS-1`` keep their orientation. Used by the
  closed-form validations (cantilever, column, dragged rod, free rod).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

_FAST = {"contract", "arcp", "nsz", "afn"}
"""LLVM fast-math flags that keep NaN and inf semantics (the blow-up test needs them)."""
_NO_NRT: dict[str, Any] = {"_nrt": False}
"""The stepping kernels allocate nothing and are called with arrays Python keeps
alive: they run without numba's reference counting (a private numba flag),
which otherwise costs two runtime calls per array view, ~0.5 us a step."""

# --- float parameters p[...] ------------------------------------------------
P_DT = 0
P_GX, P_GY, P_GZ = 1, 2, 3  # gravity, m/s^2
P_DR = 4  # radial clearance dr, m
P_K = 5  # contact stiffness k of Eq. 20, N/m^2
P_C = 6  # contact damping C of Eq. 17, N s/m^2
P_LINE_B = 7  # compliance B of Eq. 16, m^2/N (0: the linear law of Eq. 20)
P_MU_SA, P_MU_DA, P_MU_SL, P_MU_DL = 8, 9, 10, 11  # static/dynamic, axial/lateral
P_RADIUS = 12  # rod radius r, m
P_V_INJ = 13  # injection speed v, m/s
P_L_START = 14  # injected length at t = 0, m
P_Z_INJ = 15  # height of the injector line, m
P_IMP_FORCE = 16  # peak lateral perturbation per node, N
P_IMP_DECAY = 17  # e-folding time of the perturbation, s
P_TAU = 18  # Kelvin-Voigt retardation time, s
P_LAB_DAMP = 19  # viscous damping against the lab, 1/s (validation only)
P_TIP_FX, P_TIP_FY, P_TIP_FZ = 20, 21, 22  # dead load on the tip node, N
P_VD_X, P_VD_Y, P_VD_Z = 23, 24, 25  # velocity of the fixed nodes (MODE_FIXED)
P_Z_TOP = 26  # height that counts as "reached the top of the pipe", m
P_MAX_STRAIN = 27  # blow-up bound on |sigma|
P_FORCE_RATE = 28  # rate of the force output, Hz
P_CONTACT_ON = 29  # 1: pipe wall present
P_EL_LEN = 30  # reference element length l0 (uniform), m
N_P = 31

# --- rows of the reciprocal array inv (8, n+1): divisions are slow ------------
INV_L0 = 0  # 1 / l0 (elements)
INV_D0 = 1  # 1 / D0 (Voronoi points)
INV_MASS = 2  # 1 / m (nodes)
INV_I0, INV_I1, INV_I2 = 3, 4, 5  # 1 / inertia (elements)
INV_IMIN = 6  # 1 / min(inertia) (elements)
INV_NODE_LEN = 7  # unused spare row, kept 1
N_INV = 8
SMALL_ANGLE2 = 1e-4  # squared rotation per step below which `_small_angle` holds
N_WORK = 11
"""Rows of the scratch array work of `advance`: 0-1 the wall normal (ny, nz) at the
nodes, 2-4 their friction moment, 5-7 the elements' lab-frame angular velocity,
8-10 theta at the Voronoi points."""

# --- integer parameters ip[...] ---------------------------------------------
IP_MODE = 0
IP_CLAMP = 1
IP_NFIX_NODES = 2
IP_NFIX_ELEMS = 3
IP_TIP_GUIDED = 4  # 1: the tip node slides along x only (a guided end, MODE_FIXED)
N_IP = 5
MODE_INJECT = 0
MODE_FIXED = 1

# --- integer state ist[...] ---------------------------------------------------
IS_IT = 0  # step counter; t = it * dt
IS_IT_TOP = 1  # first step at which a free node reached the top (-1: not yet)
IS_BAD = 2  # element index of a blow-up
IS_NOUT = 3  # force samples written
IS_NACC = 4  # steps accumulated in the current force bin
IS_I0 = 5  # first computed node at the end of the call
IS_TOP_NODE = 6  # node that reached the top first
N_IS = 7

# --- float accumulators acc[...] ---------------------------------------------
A_PSUM = 0  # sum of P over the current bin
A_MAX_PEN = 1  # largest penetration / dr so far
A_BAD_STRAIN = 2  # strain found at a blow-up
A_P_NOW = 3  # injection force at the last step
N_ACC = 4

# --- status returned by advance ----------------------------------------------
OK = 0
NON_FINITE = 1
STRAIN = 2
OUTPUT_FULL = 3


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


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def advance(
    x: np.ndarray,
    v: np.ndarray,
    q: np.ndarray,
    om: np.ndarray,
    l0: np.ndarray,
    node_len: np.ndarray,
    d0: np.ndarray,
    kappa0: np.ndarray,
    mass: np.ndarray,
    inertia: np.ndarray,
    inv: np.ndarray,
    shear_k: np.ndarray,
    bend_k: np.ndarray,
    p: np.ndarray,
    ip: np.ndarray,
    rng: np.ndarray,
    ist: np.ndarray,
    acc: np.ndarray,
    sig_prev: np.ndarray,
    kap_prev: np.ndarray,
    force: np.ndarray,
    torque: np.ndarray,
    normal: np.ndarray,
    work: np.ndarray,
    out_p: np.ndarray,
    out_l: np.ndarray,
    out_tip: np.ndarray,
    it_end: int,
) -> int:
    """Run steps until ``ist[IS_IT] == it_end``; return a status code (OK, ...).

    Shapes: x, v (3, n+1); q (3, 3, n); om (3, n); l0 (n,); node_len, mass
    (n+1,); d0 (n-1,); kappa0 (3, n-1); inertia (3, n) (rho I1 l0, rho I2 l0,
    rho J l0); inv (8, n+1) reciprocals (see `INV_*`); shear_k (GA, GA, EA);
    bend_k (EI, EI, GJ); force (3, n+1), torque (3, n), work (N_WORK, n+1) are
    scratch; normal (n+1,) gets the wall's normal force on each node. The force
    output (1 / p[P_FORCE_RATE] bins, mean of the per-step injection force) goes
    to out_p, out_l (injected length) and out_tip (tip x) at the end of each bin.
    """
    n = l0.shape[0]
    dt = p[P_DT]
    dr = p[P_DR]
    r = p[P_RADIUS]
    tau = p[P_TAU]
    lab_damp = p[P_LAB_DAMP]
    max_strain = p[P_MAX_STRAIN]
    contact_on = p[P_CONTACT_ON] > 0.5
    el_len = p[P_EL_LEN]
    mode = ip[IP_MODE]
    clamp = ip[IP_CLAMP]
    steps_per_s = p[P_FORCE_RATE]
    n_out = out_p.shape[0]
    dr2 = dr * dr

    it = ist[IS_IT]
    i0 = 0
    while it < it_end:
        t = it * dt
        # --- the injector (Eq. 14) or the fixed end ------------------------
        if mode == MODE_INJECT:
            length = p[P_L_START] + p[P_V_INJ] * t
            j = int(math.floor(n - length / el_len))
            if j < 0:
                j = 0
            if j > n - 1:
                j = n - 1
            i0 = j
            nf = 1  # free nodes and elements from nf, ef on (counted from i0)
            ef = 1 if clamp == 1 else 0
            eps = 0.0
            if j + 2 <= n:
                dx0 = x[0, j + 2] - x[0, j + 1]
                dx1 = x[1, j + 2] - x[1, j + 1]
                dx2 = x[2, j + 2] - x[2, j + 1]
                eps = math.sqrt(dx0 * dx0 + dx1 * dx1 + dx2 * dx2) / l0[j + 1] - 1.0
            x[0, j] = (length - (n - j) * el_len) * (1.0 + eps)
            x[1, j] = 0.0
            x[2, j] = p[P_Z_INJ]
            v[0, j] = p[P_V_INJ] * (1.0 + eps)
            v[1, j] = 0.0
            v[2, j] = 0.0
            if clamp == 1:  # Eq. 14: straight, no angular velocity
                for a in range(3):
                    for b in range(3):
                        q[a, b, j] = 0.0
                    om[a, j] = 0.0
                q[0, 1, j] = 1.0  # d1 = e_y
                q[1, 2, j] = 1.0  # d2 = e_z
                q[2, 0, j] = 1.0  # d3 = e_x, along the pipe
            else:  # pinned: the straddling element tilts freely but does not spin
                om[2, j] = 0.0
        else:
            length = 0.0
            i0 = 0
            nf = ip[IP_NFIX_NODES]
            ef = ip[IP_NFIX_ELEMS]

        # Views from the first computed node on: the indices below count from i0,
        # which lets LLVM drop numba's negative-index checks.
        m = n - i0  # computed elements; node m is the tip
        xs = (x[0, i0:], x[1, i0:], x[2, i0:])
        vs = (v[0, i0:], v[1, i0:], v[2, i0:])
        fs = (force[0, i0:], force[1, i0:], force[2, i0:])
        nrm = normal[i0:]

        # --- elastic forces (Eqs. 11-12) ---------------------------------------
        bad, big, p_now = _elastic_forces(
            i0, m, nf, x, q, inv, kappa0, shear_k, bend_k, tau, dt, max_strain,
            sig_prev, kap_prev, force, torque, work,
        )  # fmt: skip
        if bad >= 0:
            ist[IS_IT] = it
            ist[IS_BAD] = bad
            ist[IS_I0] = i0
            acc[A_BAD_STRAIN] = big
            return NON_FINITE if not math.isfinite(big) else STRAIN

        # --- external forces on free nodes, trial velocities ---------------
        # imperfection (section 4.2): a lateral force on one random free node per
        # step, +-imp sqrt(free nodes), so that each node gets on average the
        # impulse variance of +-imp every step; decays as exp(-t / tau)
        imp = p[P_IMP_FORCE]
        i_imp = -1
        f_imp = 0.0
        if imp > 0.0:
            span = m + 1 - nf
            if span > 0:
                i_imp = nf + min(int(_rand(rng) * span), span - 1)
                f_imp = imp * math.sqrt(span) * math.exp(-t / p[P_IMP_DECAY])
                f_imp *= 2.0 * _rand(rng) - 1.0
        if i_imp >= 0:
            fs[1][i_imp] += f_imp
        fs[0][m] += p[P_TIP_FX]
        fs[1][m] += p[P_TIP_FY]
        fs[2][m] += p[P_TIP_FZ]
        for i in range(nf):
            nrm[i] = 0.0
        _push(i0 + nf, n, contact_on, x, v, force, mass, inv, node_len, normal, work, p)
        if contact_on:  # the deepest penetration, and the first node at the top
            rr2_max = 0.0
            for i in range(nf, m + 1):
                rr2_max = max(rr2_max, xs[1][i] ** 2 + xs[2][i] ** 2)
            if rr2_max > dr2 and math.sqrt(rr2_max) - dr > acc[A_MAX_PEN] * dr:
                acc[A_MAX_PEN] = (math.sqrt(rr2_max) - dr) / dr
            if ist[IS_IT_TOP] < 0:
                for i in range(max(nf, 2), m + 1):
                    if xs[2][i] > p[P_Z_TOP]:
                        ist[IS_IT_TOP] = it
                        ist[IS_TOP_NODE] = i0 + i
                        break

        # --- angular momentum (Eq. 12) in the material frame ---------------
        _spin(i0, ef, m, contact_on, lab_damp, dt, om, torque, inertia, inv, q, work)

        # --- Coulomb friction (Eqs. 18-19) as a velocity projection, then the
        # positions and directors
        guided = mode == MODE_FIXED and ip[IP_TIP_GUIDED] == 1
        _friction_and_move(i0, nf, ef, m, contact_on, guided, normal, work, x, v, inv, r, dt, p)
        if mode == MODE_FIXED:
            for i in range(nf):
                vs[0][i] = p[P_VD_X]
                vs[1][i] = p[P_VD_Y]
                vs[2][i] = p[P_VD_Z]
                xs[0][i] += dt * vs[0][i]
                xs[1][i] += dt * vs[1][i]
                xs[2][i] += dt * vs[2][i]
        _turn(i0, ef, m, contact_on, work, om, q, inv, dt)

        # --- force output: mean of P over each bin ---------------------------
        it += 1
        acc[A_PSUM] += p_now
        acc[A_P_NOW] = p_now
        ist[IS_NACC] += 1
        if int(it * dt * steps_per_s) > ist[IS_NOUT]:
            k_out = ist[IS_NOUT]
            if k_out >= n_out:
                ist[IS_IT] = it
                ist[IS_I0] = i0
                return OUTPUT_FULL
            out_p[k_out] = acc[A_PSUM] / ist[IS_NACC]
            out_l[k_out] = p[P_L_START] + p[P_V_INJ] * it * dt if mode == MODE_INJECT else 0.0
            out_tip[k_out] = x[0, n]
            ist[IS_NOUT] = k_out + 1
            acc[A_PSUM] = 0.0
            ist[IS_NACC] = 0
    ist[IS_IT] = it
    ist[IS_I0] = i0
    return OK


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _stretch(
    e: int,
    xs: tuple[np.ndarray, np.ndarray, np.ndarray],
    qs: tuple[np.ndarray, ...],
    inv_l0: np.ndarray,
    fs: tuple[np.ndarray, np.ndarray, np.ndarray],
    ts: tuple[np.ndarray, np.ndarray, np.ndarray],
    sp: tuple[np.ndarray, np.ndarray, np.ndarray],
    stiff: tuple[float, float, float],
    kv: float,
    fp: tuple[float, float, float],
) -> tuple[float, float, float, float]:
    """Stretch and shear of element e: f = B gamma (Eq. 11; plus kv B d(gamma)
    with kv = tau / dt, Kelvin-Voigt, strains of the last step in sp), its couple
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
    if kv > 0.0:
        n0 += kv * stiff[0] * (s0 - sp[0][e])
        n1 += kv * stiff[1] * (s1 - sp[1][e])
        n2 += kv * stiff[2] * (s2 - sp[2][e])
        sp[0][e] = s0
        sp[1][e] = s1
        sp[2][e] = s2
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
    kp: tuple[np.ndarray, np.ndarray, np.ndarray],
    bk: tuple[float, float, float],
    kv: float,
    ts: tuple[np.ndarray, np.ndarray, np.ndarray],
    cp: tuple[float, float, float],
) -> tuple[float, float, float]:
    """Bending and twist at Voronoi point k from theta (th): kappa = theta / D0,
    q = G (kappa - kappa0) (plus kv G d(kappa), Kelvin-Voigt, curvatures of the
    last step in kp) and q' + kappa x q (Eq. 12) on elements k and k+1; cp: what
    element k got from point k-1. Returns what element k+1 gets."""
    th0, th1, th2 = th[0][k], th[1][k], th[2][k]
    idl = inv_d0[k]
    k0 = th0 * idl
    k1 = th1 * idl
    k2 = th2 * idl
    b0 = bk[0] * (k0 - kap0[0][k])
    b1 = bk[1] * (k1 - kap0[1][k])
    b2 = bk[2] * (k2 - kap0[2][k])
    if kv > 0.0:
        b0 += kv * bk[0] * (k0 - kp[0][k])
        b1 += kv * bk[1] * (k1 - kp[1][k])
        b2 += kv * bk[2] * (k2 - kp[2][k])
        kp[0][k] = k0
        kp[1][k] = k1
        kp[2][k] = k2
    c0 = 0.5 * (th1 * b2 - th2 * b1)
    c1 = 0.5 * (th2 * b0 - th0 * b2)
    c2 = 0.5 * (th0 * b1 - th1 * b0)
    ts[0][k] = (ts[0][k] + cp[0]) + (b0 + c0)
    ts[1][k] = (ts[1][k] + cp[1]) + (b1 + c1)
    ts[2][k] = (ts[2][k] + cp[2]) + (b2 + c2)
    return -b0 + c0, -b1 + c1, -b2 + c2


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _elastic_forces(
    i0: int,
    m: int,
    nf: int,
    x: np.ndarray,
    q: np.ndarray,
    inv: np.ndarray,
    kappa0: np.ndarray,
    shear_k: np.ndarray,
    bend_k: np.ndarray,
    tau: float,
    dt: float,
    max_strain: float,
    sig_prev: np.ndarray,
    kap_prev: np.ndarray,
    force: np.ndarray,
    torque: np.ndarray,
    work: np.ndarray,
) -> tuple[int, float, float]:
    """Elastic forces on nodes i0.. and torques on elements i0.. (Eqs. 11-12).

    Returns (the first element whose strain is beyond max_strain or not finite,
    -1 if none; that strain; the compressive force P that the rod exerts on
    its nf driven nodes, i.e. the one across the injector). Every loop runs
    over views from i0, from 0, branch-free: LLVM vectorises them.
    """
    stiff = (shear_k[0], shear_k[1], shear_k[2])
    kv = tau / dt
    xs = (x[0, i0:], x[1, i0:], x[2, i0:])
    qs = _director_rows(q, i0)
    inv_l0 = inv[INV_L0, i0:]
    fs = (force[0, i0:], force[1, i0:], force[2, i0:])
    ts = (torque[0, i0:], torque[1, i0:], torque[2, i0:])
    fp = (0.0, 0.0, 0.0)
    n_bad = 0
    if kv > 0.0:
        sp = (sig_prev[0, i0:], sig_prev[1, i0:], sig_prev[2, i0:])
        for e in range(m):
            f0, f1, f2, big = _stretch(e, xs, qs, inv_l0, fs, ts, sp, stiff, kv, fp)
            fp = (f0, f1, f2)
            n_bad += not big < max_strain  # also catches NaN
    else:  # the same with the damping compiled out (sp unused: fs stands in)
        for e in range(m):
            f0, f1, f2, big = _stretch(e, xs, qs, inv_l0, fs, ts, fs, stiff, 0.0, fp)
            fp = (f0, f1, f2)
            n_bad += not big < max_strain
    fs[0][m] = -fp[0]
    fs[1][m] = -fp[1]
    fs[2][m] = -fp[2]
    if n_bad > 0:  # find the first one (the step is abandoned)
        for e in range(m):
            _, _, _, big = _stretch(e, xs, qs, inv_l0, fs, ts, fs, stiff, 0.0, fp)
            if not big < max_strain:
                return i0 + e, big, 0.0
    p_now = 0.0
    for i in range(min(nf, m)):
        p_now -= fs[0][i]

    # bending and twist at the Voronoi points k (elements k, k+1): theta from
    # Q_{k+1} Q_k^T, kappa = theta / D0, q = G (kappa - kappa0) (plus kv G
    # d(kappa), Kelvin-Voigt) with q' + kappa x q (Eq. 12); theta in work rows 8-10
    th = (work[8, i0:], work[9, i0:], work[10, i0:])
    nv = m - 1
    n_large = 0
    for k in range(nv):
        th[0][k], th[1][k], th[2][k], small = _rot_log(qs, k, k + 1, False)
        n_large += not small
    if n_large > 0:
        for k in range(nv):
            th[0][k], th[1][k], th[2][k], _ = _rot_log(qs, k, k + 1, True)
    kap0 = (kappa0[0, i0:], kappa0[1, i0:], kappa0[2, i0:])
    inv_d0 = inv[INV_D0, i0:]
    bk = (bend_k[0], bend_k[1], bend_k[2])
    cp = (0.0, 0.0, 0.0)  # torque on element k from the Voronoi point k-1
    if kv > 0.0:
        kp = (kap_prev[0, i0:], kap_prev[1, i0:], kap_prev[2, i0:])
        for k in range(nv):
            cp = _bend(k, th, inv_d0, kap0, kp, bk, kv, ts, cp)
    else:  # the same with the damping compiled out (kp unused: th stands in)
        for k in range(nv):
            cp = _bend(k, th, inv_d0, kap0, th, bk, 0.0, ts, cp)
    ts[0][nv] += cp[0]
    ts[1][nv] += cp[1]
    ts[2][nv] += cp[2]
    return -1, 0.0, p_now


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _push(
    f: int,
    n: int,
    contact_on: bool,
    x: np.ndarray,
    v: np.ndarray,
    force: np.ndarray,
    mass: np.ndarray,
    inv: np.ndarray,
    node_len: np.ndarray,
    normal: np.ndarray,
    work: np.ndarray,
    p: np.ndarray,
) -> None:
    """Trial velocities of the free nodes f .. n under the force array, gravity,
    lab damping and the wall (Eqs. 15-17 with Eq. 20, or Eq. 16 where
    p[P_LINE_B] > 0); the wall's normal force to normal, its normal (ny, nz) to
    work rows 0-1. Branch-free over views from f: LLVM vectorises the linear law."""
    xs = (x[1, f:], x[2, f:])
    vs = (v[0, f:], v[1, f:], v[2, f:])
    fs = (force[0, f:], force[1, f:], force[2, f:])
    mass_v = mass[f:]
    inv_m = inv[INV_MASS, f:]
    len_v = node_len[f:]
    nrm = normal[f:]
    wall = (work[0, f:], work[1, f:])
    g = (p[P_GX], p[P_GY], p[P_GZ])
    c = (p[P_DT], p[P_DR], p[P_K], p[P_C], p[P_LAB_DAMP], p[P_LINE_B])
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
    c: tuple[float, float, float, float, float, float],
    contact_on: bool,
    line: bool,
) -> None:
    """`_push` for node i; c = (dt, dr, k, C, lab damping, B); line: Eq. 16."""
    dt, dr, kc, cc, lab_damp, line_b = c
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


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _spin(
    i0: int,
    ef: int,
    m: int,
    contact_on: bool,
    lab_damp: float,
    dt: float,
    om: np.ndarray,
    torque: np.ndarray,
    inertia: np.ndarray,
    inv: np.ndarray,
    q: np.ndarray,
    work: np.ndarray,
) -> None:
    """Trial angular velocities of the free elements from i0 + ef on (Eq. 12,
    material frame), and with a wall their lab-frame values (work rows 5-7) for
    the friction pass; over views from the first free element (vectorised)."""
    f = i0 + ef
    oms = (om[0, f:], om[1, f:], om[2, f:])
    ts = (torque[0, f:], torque[1, f:], torque[2, f:])
    iner = (inertia[0, f:], inertia[1, f:], inertia[2, f:])
    inv_is = (inv[INV_I0, f:], inv[INV_I1, f:], inv[INV_I2, f:])
    qs = _director_rows(q, f)
    was = (work[5, f:], work[6, f:], work[7, f:])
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


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _friction_and_move(
    i0: int,
    nf: int,
    ef: int,
    m: int,
    contact_on: bool,
    guided: bool,
    normal: np.ndarray,
    work: np.ndarray,
    x: np.ndarray,
    v: np.ndarray,
    inv: np.ndarray,
    r: float,
    dt: float,
    p: np.ndarray,
) -> None:
    """The free nodes i0 + nf .. i0 + m: friction impulse (`_friction_impulse`,
    every node's from the trial state: Jacobi), new velocity and position. The
    impulse's moment r n x J (Eq. 19), shared by the node's free elements, goes
    to work rows 2-4 for `_turn`; driven nodes give none."""
    mus = (p[P_MU_SA], p[P_MU_DA], p[P_MU_SL], p[P_MU_DL])
    n = i0 + m
    for i in range(i0, i0 + nf):
        work[2, i] = 0.0
        work[3, i] = 0.0
        work[4, i] = 0.0
    if contact_on:
        # nodes i0 + lo .. n - 1 have free elements on both sides
        lo = min(max(nf, ef + 1), m)
        for i in range(i0 + nf, i0 + lo):
            _friction_node(i, i0 + ef, n, normal, work, v, inv, r, dt, mus)
        _friction_interior(i0 + lo, n, normal, work, v, inv, r, dt, mus)
        _friction_node(n, i0 + ef, n, normal, work, v, inv, r, dt, mus)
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
    normal: np.ndarray,
    work: np.ndarray,
    v: np.ndarray,
    inv: np.ndarray,
    r: float,
    dt: float,
    mus: tuple[float, float, float, float],
) -> None:
    """Friction at node i with or without free elements on either side (the
    ends of the computed rod); elements e_first .. n-1 are free."""
    has_a = i - 1 >= e_first
    has_b = i >= e_first and i < n
    share = 1.0
    c_rot = 0.0  # rotational compliance of the free elements beside the node
    wx = wy = wz = 0.0  # the cross-section's angular velocity
    if has_a and has_b:
        share = 0.5
        wx = 0.5 * (work[5, i - 1] + work[5, i])
        wy = 0.5 * (work[6, i - 1] + work[6, i])
        wz = 0.5 * (work[7, i - 1] + work[7, i])
        c_rot = 0.25 * (inv[INV_IMIN, i - 1] + inv[INV_IMIN, i])
    elif has_a:
        wx, wy, wz = work[5, i - 1], work[6, i - 1], work[7, i - 1]
        c_rot = inv[INV_IMIN, i - 1]
    elif has_b:
        wx, wy, wz = work[5, i], work[6, i], work[7, i]
        c_rot = inv[INV_IMIN, i]
    else:
        share = 0.0
    ny, nz = work[0, i], work[1, i]
    jx, jy, jz = _friction_impulse(
        v[0, i], v[1, i], v[2, i], ny, nz, wx, wy, wz, normal[i] * dt, inv[INV_MASS, i],
        2.0 * c_rot, r, mus[0], mus[1], mus[2], mus[3],
    )  # fmt: skip
    rs = r * share
    work[2, i] = rs * (ny * jz - nz * jy)
    work[3, i] = rs * (nz * jx)
    work[4, i] = rs * (-ny * jx)
    h = inv[INV_MASS, i]
    v[0, i] += jx * h
    v[1, i] += jy * h
    v[2, i] += jz * h


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _friction_interior(
    f: int,
    end: int,
    normal: np.ndarray,
    work: np.ndarray,
    v: np.ndarray,
    inv: np.ndarray,
    r: float,
    dt: float,
    mus: tuple[float, float, float, float],
) -> None:
    """`_friction_node` for the nodes f .. end-1 (free elements on both sides),
    branch-free over views from f, so that LLVM vectorises it."""
    nrm = normal[f:]
    wall = (work[0, f:], work[1, f:])
    fmom = (work[2, f:], work[3, f:], work[4, f:])
    was = (work[5, f - 1 :], work[6, f - 1 :], work[7, f - 1 :])  # element i-1 at [i]
    vs = (v[0, f:], v[1, f:], v[2, f:])
    inv_m = inv[INV_MASS, f:]
    imin = inv[INV_IMIN, f - 1 :]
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


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, **_NO_NRT)
def _turn(
    i0: int,
    ef: int,
    m: int,
    contact_on: bool,
    work: np.ndarray,
    om: np.ndarray,
    q: np.ndarray,
    inv: np.ndarray,
    dt: float,
) -> None:
    """The free elements from i0 + ef on take their nodes' friction moments (work
    rows 2-4) and rotate, Q <- exp(-dt [om]x) Q. Every loop runs over views
    from its first index, from 0: that lets LLVM vectorise it."""
    f = i0 + ef  # first free element
    ne = i0 + m - f  # free elements
    fmom = (work[2, f:], work[3, f:], work[4, f:])
    oms = (om[0, f:], om[1, f:], om[2, f:])
    qs = _director_rows(q, f)
    inv_is = (inv[INV_I0, f:], inv[INV_I1, f:], inv[INV_I2, f:])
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
