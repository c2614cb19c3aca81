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

Time stepping is symplectic Euler: forces at (x, Q), velocities updated, then
friction as a velocity projection (see `_friction`), then positions and
directors (``Q <- exp(-dt [om]x) Q``). One call runs many steps; no Python runs
per step.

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

import numba
import numpy as np

_FAST = {"contract", "arcp", "nsz", "afn"}
"""LLVM fast-math flags that keep NaN and inf semantics (the blow-up test needs them)."""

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
N_WORK = 11  # rows of the scratch array of `_friction`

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
def _rot_log(q: np.ndarray, a: int, b: int) -> tuple[float, float, float]:
    """theta with Q_b Q_a^T = exp(-[theta]x), in the (shared) material coordinates."""
    # R_ij = sum_c Q[i, c, b] Q[j, c, a]; only the trace and the skew part are needed
    a00, a01, a02 = q[0, 0, a], q[0, 1, a], q[0, 2, a]
    a10, a11, a12 = q[1, 0, a], q[1, 1, a], q[1, 2, a]
    a20, a21, a22 = q[2, 0, a], q[2, 1, a], q[2, 2, a]
    b00, b01, b02 = q[0, 0, b], q[0, 1, b], q[0, 2, b]
    b10, b11, b12 = q[1, 0, b], q[1, 1, b], q[1, 2, b]
    b20, b21, b22 = q[2, 0, b], q[2, 1, b], q[2, 2, b]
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
    if s < 0.25 and c > 0.0:
        # angle / (2 sin angle) = asin(s) / (2 s), series (error < 3e-8 at s = 0.25)
        s2 = s * s
        f = 0.5 + s2 * (1.0 / 12.0 + s2 * (3.0 / 80.0 + s2 * (5.0 / 224.0 + s2 * 35.0 / 2304.0)))
    else:
        f = 0.5 * math.atan2(s, c) / s
    return -f * vx, -f * vy, -f * vz


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _rotate(q: np.ndarray, e: int, wx: float, wy: float, wz: float) -> None:
    """Q_e <- exp(-[w]x) Q_e for a rotation vector w in material coordinates."""
    a2 = wx * wx + wy * wy + wz * wz
    if a2 == 0.0:
        return
    if a2 < 1e-4:
        sa = 1.0 - a2 / 6.0 + a2 * a2 / 120.0  # sin(a) / a
        ca = 0.5 - a2 / 24.0 + a2 * a2 / 720.0  # (1 - cos a) / a^2
    else:
        a = math.sqrt(a2)
        sa = math.sin(a) / a
        ca = (1.0 - math.cos(a)) / a2
    # R = I - sa [w]x + ca [w]x^2
    r00 = 1.0 - ca * (wy * wy + wz * wz)
    r11 = 1.0 - ca * (wx * wx + wz * wz)
    r22 = 1.0 - ca * (wx * wx + wy * wy)
    r01 = sa * wz + ca * wx * wy
    r10 = -sa * wz + ca * wx * wy
    r02 = -sa * wy + ca * wx * wz
    r20 = sa * wy + ca * wx * wz
    r12 = sa * wx + ca * wy * wz
    r21 = -sa * wx + ca * wy * wz
    for col in range(3):
        q0 = q[0, col, e]
        q1 = q[1, col, e]
        q2 = q[2, col, e]
        q[0, col, e] = r00 * q0 + r01 * q1 + r02 * q2
        q[1, col, e] = r10 * q0 + r11 * q1 + r12 * q2
        q[2, col, e] = r20 * q0 + r21 * q1 + r22 * q2


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)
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
    bend_k (EI, EI, GJ); force, torque, normal, work (8, n+1) are scratch. The force output
    (1 / p[P_FORCE_RATE] bins, mean of the per-step injection force) goes to
    out_p, out_l (injected length) and out_tip (tip x) at the end of each bin.
    """
    n = l0.shape[0]
    dt = p[P_DT]
    gx, gy, gz = p[P_GX], p[P_GY], p[P_GZ]
    dr = p[P_DR]
    kc = p[P_K]
    cc = p[P_C]
    line_b = p[P_LINE_B]
    r = p[P_RADIUS]
    tau = p[P_TAU]
    lab_damp = p[P_LAB_DAMP]
    max_strain = p[P_MAX_STRAIN]
    contact_on = p[P_CONTACT_ON] > 0.5
    el_len = p[P_EL_LEN]
    mode = ip[IP_MODE]
    clamp = ip[IP_CLAMP]
    ga1, ga2, ea = shear_k[0], shear_k[1], shear_k[2]
    ei1, ei2, gj = bend_k[0], bend_k[1], bend_k[2]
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
            nfn = 1
            nfe = 1 if clamp == 1 else 0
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
            nfn = ip[IP_NFIX_NODES]
            nfe = ip[IP_NFIX_ELEMS]

        for i in range(i0, n + 1):
            force[0, i] = 0.0
            force[1, i] = 0.0
            force[2, i] = 0.0
            normal[i] = 0.0
        for e in range(i0, n):
            torque[0, e] = 0.0
            torque[1, e] = 0.0
            torque[2, e] = 0.0

        # --- stretch and shear: f = B gamma (Eq. 11), couple (gamma + d3) x f (Eq. 12)
        p_now = 0.0
        e_drive = i0 + nfn - 1
        for e in range(i0, n):
            t0 = x[0, e + 1] - x[0, e]
            t1 = x[1, e + 1] - x[1, e]
            t2 = x[2, e + 1] - x[2, e]
            m0 = q[0, 0, e] * t0 + q[0, 1, e] * t1 + q[0, 2, e] * t2
            m1 = q[1, 0, e] * t0 + q[1, 1, e] * t1 + q[1, 2, e] * t2
            m2 = q[2, 0, e] * t0 + q[2, 1, e] * t1 + q[2, 2, e] * t2
            il = inv[INV_L0, e]
            s0 = m0 * il
            s1 = m1 * il
            s2 = m2 * il - 1.0
            big = max(abs(s0), abs(s1), abs(s2))
            if not big < max_strain:  # also catches NaN
                ist[IS_IT] = it
                ist[IS_BAD] = e
                ist[IS_I0] = i0
                acc[A_BAD_STRAIN] = big
                return NON_FINITE if not math.isfinite(big) else STRAIN
            n0 = ga1 * s0
            n1 = ga2 * s1
            n2 = ea * s2
            if tau > 0.0:  # Kelvin-Voigt: f += tau B d(gamma)/dt
                n0 += tau * ga1 * (s0 - sig_prev[0, e]) / dt
                n1 += tau * ga2 * (s1 - sig_prev[1, e]) / dt
                n2 += tau * ea * (s2 - sig_prev[2, e]) / dt
                sig_prev[0, e] = s0
                sig_prev[1, e] = s1
                sig_prev[2, e] = s2
            f0 = q[0, 0, e] * n0 + q[1, 0, e] * n1 + q[2, 0, e] * n2
            f1 = q[0, 1, e] * n0 + q[1, 1, e] * n1 + q[2, 1, e] * n2
            f2 = q[0, 2, e] * n0 + q[1, 2, e] * n1 + q[2, 2, e] * n2
            force[0, e] += f0
            force[1, e] += f1
            force[2, e] += f2
            force[0, e + 1] -= f0
            force[1, e + 1] -= f1
            force[2, e + 1] -= f2
            torque[0, e] += m1 * n2 - m2 * n1
            torque[1, e] += m2 * n0 - m0 * n2
            torque[2, e] += m0 * n1 - m1 * n0
            if e == e_drive:
                p_now = -f0  # compressive force carried across the injector

        # --- bending and twist: q = G (kappa - kappa0), q' + kappa x q (Eq. 12)
        for k in range(i0, n - 1):
            th0, th1, th2 = _rot_log(q, k, k + 1)
            idl = inv[INV_D0, k]
            k0 = th0 * idl
            k1 = th1 * idl
            k2 = th2 * idl
            b0 = ei1 * (k0 - kappa0[0, k])
            b1 = ei2 * (k1 - kappa0[1, k])
            b2 = gj * (k2 - kappa0[2, k])
            if tau > 0.0:
                b0 += tau * ei1 * (k0 - kap_prev[0, k]) / dt
                b1 += tau * ei2 * (k1 - kap_prev[1, k]) / dt
                b2 += tau * gj * (k2 - kap_prev[2, k]) / dt
                kap_prev[0, k] = k0
                kap_prev[1, k] = k1
                kap_prev[2, k] = k2
            c0 = 0.5 * (th1 * b2 - th2 * b1)
            c1 = 0.5 * (th2 * b0 - th0 * b2)
            c2 = 0.5 * (th0 * b1 - th1 * b0)
            torque[0, k] += b0 + c0
            torque[1, k] += b1 + c1
            torque[2, k] += b2 + c2
            torque[0, k + 1] += -b0 + c0
            torque[1, k + 1] += -b1 + c1
            torque[2, k + 1] += -b2 + c2

        # --- external forces on free nodes, trial velocities ---------------
        # imperfection (section 4.2): a lateral force on one random free node per
        # step, +-imp sqrt(free nodes), so that each node gets on average the
        # impulse variance of +-imp every step; decays as exp(-t / tau)
        imp = p[P_IMP_FORCE]
        i_imp = -1
        f_imp = 0.0
        if imp > 0.0:
            span = n + 1 - (i0 + nfn)
            if span > 0:
                i_imp = i0 + nfn + min(int(_rand(rng) * span), span - 1)
                f_imp = imp * math.sqrt(span) * math.exp(-t / p[P_IMP_DECAY])
                f_imp *= 2.0 * _rand(rng) - 1.0
        max_pen = acc[A_MAX_PEN]
        for i in range(i0 + nfn, n + 1):
            mi = mass[i]
            fx = force[0, i] + mi * gx
            fy = force[1, i] + mi * gy
            fz = force[2, i] + mi * gz
            if contact_on:
                y = x[1, i]
                z = x[2, i]
                rr2 = y * y + z * z
                if rr2 > dr2:
                    rr = math.sqrt(rr2)
                    delta = rr - dr  # radial penetration (Eq. 20: R - dr)
                    irr = 1.0 / rr
                    ny = y * irr
                    nz = z * irr
                    # Eq. 16 (line contact) or Eq. 20 (linear)
                    n_el = line_contact_force(delta, dr, line_b, kc) if line_b > 0.0 else kc * delta
                    vn = v[1, i] * ny + v[2, i] * nz
                    nn = (n_el + cc * vn) * node_len[i]  # Eqs. 15, 17
                    if nn < 0.0:
                        nn = 0.0
                    fy -= nn * ny
                    fz -= nn * nz
                    normal[i] = nn
                    work[0, i] = ny
                    work[1, i] = nz
                    if delta > max_pen * dr:
                        max_pen = delta / dr
                if ist[IS_IT_TOP] < 0 and z > p[P_Z_TOP] and i > i0 + 1:
                    ist[IS_IT_TOP] = it
                    ist[IS_TOP_NODE] = i
            if i == i_imp:
                fy += f_imp
            if i == n:
                fx += p[P_TIP_FX]
                fy += p[P_TIP_FY]
                fz += p[P_TIP_FZ]
            if lab_damp > 0.0:
                fx -= lab_damp * mi * v[0, i]
                fy -= lab_damp * mi * v[1, i]
                fz -= lab_damp * mi * v[2, i]
            h = dt * inv[INV_MASS, i]
            v[0, i] += h * fx
            v[1, i] += h * fy
            v[2, i] += h * fz
        acc[A_MAX_PEN] = max_pen

        # --- angular momentum (Eq. 12) in the material frame ---------------
        for e in range(i0 + nfe, n):
            w0, w1, w2 = om[0, e], om[1, e], om[2, e]
            j0, j1, j2 = inertia[0, e], inertia[1, e], inertia[2, e]
            # - om x (I om)
            g0 = -(w1 * j2 * w2 - w2 * j1 * w1)
            g1 = -(w2 * j0 * w0 - w0 * j2 * w2)
            g2 = -(w0 * j1 * w1 - w1 * j0 * w0)
            tq0 = torque[0, e] + g0
            tq1 = torque[1, e] + g1
            tq2 = torque[2, e] + g2
            if lab_damp > 0.0:
                tq0 -= lab_damp * j0 * w0
                tq1 -= lab_damp * j1 * w1
                tq2 -= lab_damp * j2 * w2
            om[0, e] = w0 + dt * tq0 * inv[INV_I0, e]
            om[1, e] = w1 + dt * tq1 * inv[INV_I1, e]
            om[2, e] = w2 + dt * tq2 * inv[INV_I2, e]
            if contact_on:  # lab-frame angular velocity, for the friction pass
                w0, w1, w2 = om[0, e], om[1, e], om[2, e]
                work[8, e] = q[0, 0, e] * w0 + q[1, 0, e] * w1 + q[2, 0, e] * w2
                work[9, e] = q[0, 1, e] * w0 + q[1, 1, e] * w1 + q[2, 1, e] * w2
                work[10, e] = q[0, 2, e] * w0 + q[1, 2, e] * w1 + q[2, 2, e] * w2

        # --- Coulomb friction (Eqs. 18-19) as a velocity projection --------
        if contact_on:
            _friction(v, q, om, inv, normal, work, p, i0, nfn, nfe, n, r, dt)

        # --- positions and directors ----------------------------------------
        if mode == MODE_FIXED and ip[IP_TIP_GUIDED] == 1:
            v[1, n] = 0.0
            v[2, n] = 0.0
        for i in range(i0 + nfn, n + 1):
            x[0, i] += dt * v[0, i]
            x[1, i] += dt * v[1, i]
            x[2, i] += dt * v[2, i]
        if mode == MODE_FIXED:
            for i in range(0, nfn):
                v[0, i] = p[P_VD_X]
                v[1, i] = p[P_VD_Y]
                v[2, i] = p[P_VD_Z]
                x[0, i] += dt * v[0, i]
                x[1, i] += dt * v[1, i]
                x[2, i] += dt * v[2, i]
        for e in range(i0 + nfe, n):
            _rotate(q, e, dt * om[0, e], dt * om[1, e], dt * om[2, e])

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
def _friction(
    v: np.ndarray,
    q: np.ndarray,
    om: np.ndarray,
    inv: np.ndarray,
    normal: np.ndarray,
    work: np.ndarray,
    p: np.ndarray,
    i0: int,
    nfn: int,
    nfe: int,
    n: int,
    r: float,
    dt: float,
) -> None:
    """Coulomb friction on the rod's surface, implicit per node (Eqs. 18-19).

    At each node in contact, the slip ``u`` of the contact point on the rod's
    surface (``v + om x r n``, tangential part) is taken from the trial
    velocities, after all other forces. A friction impulse ``J`` applied there
    changes the slip by ``J / m_eff``, where ``m_eff`` combines the node's mass
    and the rotational inertia of its elements (the smallest moment of inertia,
    counted twice because each element also takes its other node's impulse, so
    that ``m_eff`` never overestimates the true effective mass).

    Stick: if the impulse that cancels the slip, ``m_eff |u|``, is within the
    static bound ``mu_s N dt``, it is applied and the contact point stops.
    Slide: otherwise the dynamic impulse ``mu_d N dt`` is applied against the
    trial slip. Either way the impulse opposes the slip and never exceeds what
    stops it, so friction never reverses the slip and always dissipates; there
    is no regularisation speed and no extra time-step limit. Axial (along the
    pipe) and lateral (around it) components use their own coefficients. The
    impulse's moment about the centreline, ``r n x J`` (Eq. 19), is shared by
    the free elements on either side of the node.

    All impulses are computed from the trial state first and applied after
    (Jacobi, not Gauss-Seidel): nodes are independent, which lets the CPU
    overlap them. work rows: 0-1 the wall normal (ny, nz) from the contact
    pass; 2-4 the impulse; 5-7 the moment impulse given to each adjacent element;
    8-10 the elements' lab-frame angular velocity from the angular-momentum pass.
    """
    mu_sa = p[P_MU_SA]
    mu_da = p[P_MU_DA]
    mu_sl = p[P_MU_SL]
    mu_dl = p[P_MU_DL]
    e_first = i0 + nfe
    for i in range(i0 + nfn, n + 1):
        work[2, i] = 0.0
        work[3, i] = 0.0
        work[4, i] = 0.0
        work[5, i] = 0.0
        work[6, i] = 0.0
        work[7, i] = 0.0
        nn = normal[i]
        if nn <= 0.0:
            continue
        ny = work[0, i]
        nz = work[1, i]
        # angular velocity of the cross-section at the node (lab frame)
        ea = i - 1
        eb = i
        has_a = ea >= e_first
        has_b = eb < n and eb >= e_first
        wx = 0.0
        wy = 0.0
        wz = 0.0
        c_rot = 0.0
        if has_a:  # work rows 8-10: lab-frame angular velocity of each element
            wx += work[8, ea]
            wy += work[9, ea]
            wz += work[10, ea]
            c_rot += inv[INV_IMIN, ea]
        if has_b:
            wx += work[8, eb]
            wy += work[9, eb]
            wz += work[10, eb]
            c_rot += inv[INV_IMIN, eb]
        share = 1.0
        if has_a and has_b:
            share = 0.5
            wx *= 0.5
            wy *= 0.5
            wz *= 0.5
            c_rot *= 0.25
        elif not (has_a or has_b):
            share = 0.0
        c_rot *= 2.0  # each element also takes the impulse of its other node
        # contact point velocity: v + om x (r n), n = (0, ny, nz)
        ux = v[0, i] + r * (wy * nz - wz * ny)
        uy = v[1, i] + r * (-wx * nz)
        uz = v[2, i] + r * (wx * ny)
        # tangential slip: axial component ux, lateral (circumferential) ul along (0, -nz, ny)
        ul = -uy * nz + uz * ny
        speed2 = ux * ux + ul * ul
        if speed2 == 0.0:
            continue
        speed = math.sqrt(speed2)
        m_eff = 1.0 / (inv[INV_MASS, i] + r * r * c_rot)
        cancel = m_eff * speed
        bound = nn * dt
        slide = bound / speed
        ja = m_eff * ux if cancel <= mu_sa * bound else mu_da * slide * ux
        jl = m_eff * ul if cancel <= mu_sl * bound else mu_dl * slide * ul
        # impulse on the rod, opposing the slip, and its moment r n x J (Eq. 19)
        jx = -ja
        jy = jl * nz
        jz = -jl * ny
        work[2, i] = jx
        work[3, i] = jy
        work[4, i] = jz
        rs = r * share
        work[5, i] = rs * (ny * jz - nz * jy)
        work[6, i] = rs * (nz * jx)
        work[7, i] = rs * (-ny * jx)
    for i in range(i0 + nfn, n + 1):
        inv_m = inv[INV_MASS, i]
        v[0, i] += work[2, i] * inv_m
        v[1, i] += work[3, i] * inv_m
        v[2, i] += work[4, i] * inv_m
    for e in range(e_first, n):
        tx = work[5, e] + work[5, e + 1]
        ty = work[6, e] + work[6, e + 1]
        tz = work[7, e] + work[7, e + 1]
        if e < i0 + nfn:  # a driven node gives no impulse
            tx = work[5, e + 1]
            ty = work[6, e + 1]
            tz = work[7, e + 1]
        om[0, e] += (q[0, 0, e] * tx + q[0, 1, e] * ty + q[0, 2, e] * tz) * inv[INV_I0, e]
        om[1, e] += (q[1, 0, e] * tx + q[1, 1, e] * ty + q[1, 2, e] * tz) * inv[INV_I1, e]
        om[2, e] += (q[2, 0, e] * tx + q[2, 1, e] * ty + q[2, 2, e] * tz) * inv[INV_I2, e]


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
    for k in range(n - 1):
        th0, th1, th2 = _rot_log(q, k, k + 1)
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
