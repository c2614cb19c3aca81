"""Linear stability of the injected rod as a finite column: the sinusoidal onset
with the load falling to zero at the free tip.

Eqs. 1 and 7 treat the rod as infinitely long under a uniform load. In the pipe
the load is P(s) = mu w s (Eq. 6, s from the free tip) and the injector holds the
other end, so near l_h the buckled region is only a few wavelengths long. Small
lateral deflections y(s) of a rod resting on the pipe bottom obey

    EI y'''' + (P(s) y')' + (w / dr) y = 0,

gravity acting as an elastic foundation of stiffness w / dr (lifting the rod by
y^2 / (2 dr) up the wall); the infinite uniform rod buckles at
P_s = 2 sqrt(EI w / dr), Eq. 1. Scaled with L = (EI dr / w)^(1/4) = lambda / 2 pi
and P with sqrt(EI w / dr), the load is beta sigma with

    beta = mu dr / L = 2 pi mu xi_dr,

and the critical injected length Lambda_c = l_s / L depends on beta (and on the
injector: clamped, Eq. 14, or pinned) alone. The infinite-rod value is 2 / beta.

The energy E = 1/2 int (y''^2 - p y'^2 + f y^2) is discretised with finite
differences (free tip: natural conditions; injector: y = 0, and y' = 0 if
clamped) and the onset found where its smallest eigenvalue crosses zero. With
f = 0 this is Greenhill's heavy column, beta Lambda^3 = 7.837 (clamped).
"""

from __future__ import annotations

import math

import numba
import numpy as np

GREENHILL = 7.8373
"""Critical q l^3 / EI of a column clamped at its base, free at the top, under its weight."""


@numba.njit(cache=True)
def _is_stable(Lam: float, beta: float, clamped: bool, foundation: float, n: int) -> bool:
    """Whether the discrete energy's stiffness matrix is positive definite.

    The matrix is pentadiagonal (d0, d1, d2: diagonal and the two upper bands);
    by Sylvester's criterion it is positive definite iff every pivot of its
    LDL^T factorisation is positive, which costs O(n).
    """
    h = Lam / n
    d0 = np.zeros(n)
    d1 = np.zeros(n)
    d2 = np.zeros(n)
    g = np.empty(3)
    idx = np.empty(3, dtype=np.int64)
    # bending: curvature at nodes 1..n, (y_{i-1} - 2 y_i + y_{i+1}) / h^2, y_n = 0;
    # clamped: the ghost y_{n+1} = y_{n-1} and half weight at the injector; pinned: y'' = 0 there
    for i in range(1, n + 1):
        wgt = h
        g[0], g[1], g[2] = 1 / h**2, -2 / h**2, 1 / h**2
        idx[0], idx[1], idx[2] = i - 1, i, i + 1
        if i == n:
            if not clamped:
                continue
            wgt = h / 2
            g[0] = 2 / h**2  # y_{n-1} + y_{n+1} = 2 y_{n-1}
        for a in range(3):
            ia = idx[a]
            if ia >= n or (i == n and a > 0):
                continue
            for b in range(3):
                ib = idx[b]
                if ib < ia or ib >= n or (i == n and b > 0):
                    continue
                v = wgt * g[a] * g[b]
                if ib == ia:
                    d0[ia] += v
                elif ib == ia + 1:
                    d1[ia] += v
                else:
                    d2[ia] += v
    # axial load p = beta sigma on segment k (midpoint), slope (y_{k+1} - y_k) / h
    for k in range(n):
        c = beta * (k + 0.5) * h / h  # h p_k / h^2
        d0[k] -= c
        if k + 1 < n:
            d0[k + 1] -= c
            d1[k] += c
    # foundation (gravity): f y^2 with trapezoid weights
    for i in range(n):
        d0[i] += foundation * (h / 2 if i == 0 else h)
    # LDL^T pivots
    D_prev2, D_prev1, l1_prev, l2_prev2, l2_prev1 = 0.0, 0.0, 0.0, 0.0, 0.0
    for i in range(n):
        D = d0[i] - l1_prev * l1_prev * D_prev1 - l2_prev2 * l2_prev2 * D_prev2
        if D <= 0:
            return False
        l1 = (d1[i] - l2_prev1 * l1_prev * D_prev1) / D
        l2 = d2[i] / D
        D_prev2, D_prev1 = D_prev1, D
        l2_prev2, l2_prev1 = l2_prev1, l2
        l1_prev = l1
    return True


def critical_length(
    beta: float, *, injector: str = "clamped", foundation: float = 1.0, h_max: float = 0.02
) -> float:
    """Lambda_c = l_s / L: the shortest injected length that buckles, in units of L.

    `h_max` is the largest grid step in units of L (the wavelength is 2 pi L).
    """
    if injector not in ("clamped", "pinned"):
        raise ValueError(f"injector = {injector!r}: allowed values 'clamped', 'pinned'")
    if not beta > 0:
        raise ValueError(f"beta = {beta!r}: allowed range (0, inf)")
    clamped = injector == "clamped"

    def stable(Lam: float) -> bool:
        return bool(_is_stable(Lam, beta, clamped, foundation, max(200, math.ceil(Lam / h_max))))

    hi = 2.0 / beta if foundation > 0 else (GREENHILL / beta) ** (1 / 3)
    lo = hi / 2
    while not stable(lo):
        lo /= 1.5
    while stable(hi):
        hi *= 1.3
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return hi


def sinusoidal_onset_length(
    EI: float, w: float, dr: float, mu: float, *, injector: str = "clamped"
) -> float:
    """l_s of the finite column (m); Eqs. 1 and 6 give P_s / (mu w) for an infinite rod."""
    L = (EI * dr / w) ** 0.25
    return critical_length(mu * dr / L, injector=injector) * L


def onset_delay(xi_dr: float, mu: float, *, injector: str = "clamped") -> float:
    """l_s (finite column) / l_s (Eqs. 1, 6): the delay of the onset by the finite length."""
    beta = 2 * math.pi * mu * xi_dr
    return critical_length(beta, injector=injector) * beta / 2
