"""Events from the injection force: P(l), P_h, the friction coefficient, lock-up.

Pure functions on arrays (integer-nanosecond times, SI values), so that a filmed
and a simulated recording go through the same code:

- `force_curve`: the tare-corrected force against injected length, averaged in
  bins of injection (sliding friction does not damp axial waves, so P is only
  meaningful averaged, facts file), from the 1 kHz force and the injector's
  logged position;
- `force_at`: P_h as the mean (and spread) over |l - l_h| < 2 cm (paper section 5.2);
- `friction_coefficient`: mu from the slope of the straight regime, P = mu w l (Eq. 6);
- `lockup_from_force`: where the force runs away and stays up (dP/dl far above
  the straight regime's mu w while injection goes on), and `lockup_from_tip`: where the rod's
  tip stops advancing while the injector pushes (the experiment's definition).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.errors import AnalysisError


@dataclass(frozen=True)
class ForceCurve:
    """P against injected length l, binned. Arrays of equal length, NaN-free."""

    l_m: np.ndarray
    P_n: np.ndarray
    P_std_n: np.ndarray
    tare_n: float

    def __len__(self) -> int:
        return len(self.l_m)


def injected_length_at(
    t_ns: np.ndarray, inj_t_ns: np.ndarray, inj_length_m: np.ndarray
) -> np.ndarray:
    """The injected length at times `t_ns`, linear between injector states."""
    if len(inj_t_ns) < 2:
        raise AnalysisError("injector channel: fewer than 2 states, cannot map time to length")
    return np.interp(t_ns.astype(np.float64), inj_t_ns.astype(np.float64), inj_length_m)


def tare(t_ns: np.ndarray, force_n: np.ndarray, t0_ns: int, t1_ns: int) -> float:
    """The slack-loop tension: the mean force over [t0, t1] before an injection."""
    sel = (t_ns >= t0_ns) & (t_ns <= t1_ns)
    if not sel.any():
        raise AnalysisError(f"tare window [{t0_ns}, {t1_ns}] ns holds no force sample")
    return float(np.mean(force_n[sel]))


def force_curve(
    t_ns: np.ndarray,
    force_n: np.ndarray,
    inj_t_ns: np.ndarray,
    inj_length_m: np.ndarray,
    *,
    tare_n: float = 0.0,
    bin_m: float = 1e-3,
    t0_ns: int | None = None,
    t1_ns: int | None = None,
) -> ForceCurve:
    """Tare-corrected P(l) over the injection between t0 and t1, in bins of `bin_m`.

    Only samples taken while the injected length grows are used (the withdrawal
    and the pauses would fold the curve back on itself).
    """
    if bin_m <= 0:
        raise AnalysisError(f"bin_m = {bin_m!r}: allowed range (0, inf)")
    sel = np.ones(len(t_ns), dtype=bool)
    if t0_ns is not None:
        sel &= t_ns >= t0_ns
    if t1_ns is not None:
        sel &= t_ns <= t1_ns
    t, p = t_ns[sel], force_n[sel] - tare_n
    length = injected_length_at(t, inj_t_ns, inj_length_m)
    growing = np.gradient(length) > 0 if len(length) > 1 else np.zeros(len(length), bool)
    length, p = length[growing], p[growing]
    if len(length) == 0:
        raise AnalysisError("no force sample was taken while the rod was being injected")
    idx = np.floor(length / bin_m).astype(np.int64)
    idx -= idx.min()
    counts = np.bincount(idx)
    ok = counts > 0
    sums = np.bincount(idx, weights=p)[ok]
    sq = np.bincount(idx, weights=p * p)[ok]
    n = counts[ok]
    mean = sums / n
    std = np.sqrt(np.maximum(sq / n - mean**2, 0.0))
    lsum = np.bincount(idx, weights=length)[ok] / n
    return ForceCurve(l_m=lsum, P_n=mean, P_std_n=std, tare_n=float(tare_n))


def force_at(curve: ForceCurve, l_m: float, half_window_m: float = 0.02) -> tuple[float, float]:
    """Mean and standard deviation of P over |l - l_m| < half_window (paper: 2 cm)."""
    sel = np.abs(curve.l_m - l_m) < half_window_m
    if not sel.any():
        raise AnalysisError(
            f"no force within {half_window_m * 100:g} cm of l = {l_m:.3f} m "
            f"(the curve covers {curve.l_m[0]:.3f} to {curve.l_m[-1]:.3f} m)"
        )
    return float(np.mean(curve.P_n[sel])), float(np.std(curve.P_n[sel]))


def friction_coefficient(curve: ForceCurve, w_n_m: float, l_min_m: float, l_max_m: float) -> float:
    """mu from a least-squares fit of P = mu w l (Eq. 6) over [l_min, l_max].

    The fit goes through the origin: P is tare-corrected and vanishes at l = 0.
    Choose l_max below helical initiation (e.g. 0.8 l_h): the straight and
    sinusoidal regimes follow Eq. 6.
    """
    sel = (curve.l_m >= l_min_m) & (curve.l_m <= l_max_m)
    if sel.sum() < 3:
        raise AnalysisError(
            f"friction fit: fewer than 3 points in [{l_min_m:.3f}, {l_max_m:.3f}] m"
        )
    l, p = curve.l_m[sel], curve.P_n[sel]
    return float(np.dot(l, p) / np.dot(l, l) / w_n_m)


def lockup_from_force(
    curve: ForceCurve,
    mu_w_n_m: float,
    *,
    after_m: float = 0.0,
    slope_factor: float = 40.0,
    span_m: float = 0.02,
) -> float | None:
    """The injected length where P runs away: the first l > after_m from which P
    rises, over `span_m` of injection, faster than slope_factor x mu w (Eq. 6's
    slope) and stays up.

    The rise is taken from the mean of the window's first quarter to the minimum
    of its last quarter, so a spike (the snap to the top at helical initiation, a
    new helical pitch) does not count (the rig's live stop, `rig.safety.LockupDetector`,
    uses the window's end points to stop at once). By Eq. 8 the slope on a helix is
    mu dr P^2 / (4 EI): twice mu w at P_h, 40 mu w at about 4.5 P_h, infinite at
    lock-up (Eq. 9). None if the force never runs away.
    """
    l, p = curve.l_m, curve.P_n
    if len(l) < 8:
        return None
    ends = np.searchsorted(l, l + span_m)
    for i in range(len(l)):
        j = int(ends[i])
        if j >= len(l):
            break
        if l[i] < after_m:
            continue
        q = max(1, (j - i) // 4)
        rise = float(np.min(p[j - q + 1 : j + 1]) - np.mean(p[i : i + q]))
        if rise > slope_factor * mu_w_n_m * (l[j] - l[i]) * 0.75:
            return float(l[i])
    return None


def lockup_from_tip(
    length_m: np.ndarray, tip_x_m: np.ndarray, *, span_m: float = 0.02, ratio: float = 0.1
) -> float | None:
    """The injected length from which the tip advances less than `ratio` of the
    injection over the next `span_m` of injection (the experiment's lock-up)."""
    if len(length_m) < 2:
        return None
    order = np.argsort(length_m)
    l, x = length_m[order], tip_x_m[order]
    j = np.searchsorted(l, l + span_m)
    for i in range(len(l)):
        if j[i] >= len(l):
            break
        if (x[j[i]] - x[i]) < ratio * (l[j[i]] - l[i]):
            return float(l[i])
    return None
