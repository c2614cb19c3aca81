"""Events from the injection force: P(l), P_h, the friction coefficient, lock-up.

Pure functions on arrays (integer-nanosecond times, SI values), so that a filmed
and a simulated recording go through the same code:

- `force_curve`: the tare-corrected force against injected length, averaged in
  bins of injection (sliding friction does not damp axial waves, so P is only
  meaningful averaged, facts file), from the 1 kHz force and the injector's
  logged position;
- `force_at`: P_h as the mean (and spread) over |l - l_h| < 2 cm (paper section 5.2);
- `friction_coefficient`: mu from the slope of the straight regime, P = mu w l (Eq. 6).

The event rules themselves (the P_h window, lock-up from the force, the tip stop,
time to injected length) are `sim.events`, shared with the engine and the rig.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.errors import AnalysisError
from sim import events as ev


@dataclass(frozen=True)
class ForceCurve:
    """P against injected length l, binned. Arrays of equal length, NaN-free."""

    l_m: np.ndarray
    P_n: np.ndarray
    P_std_n: np.ndarray
    tare_n: float

    def __len__(self) -> int:
        return len(self.l_m)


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
    bin_m: float = ev.BIN_M,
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
    if len(inj_t_ns) < 2:
        raise AnalysisError("injector channel: fewer than 2 states, cannot map time to length")
    length = ev.length_at(t, inj_t_ns, inj_length_m)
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


def force_at(
    curve: ForceCurve, l_m: float, half_window_m: float = ev.P_H_HALF_WINDOW_M
) -> tuple[float, float]:
    """Mean and standard deviation of P over |l - l_m| < half_window (`sim.events.force_window`)."""
    mean, std, _ = ev.force_window(curve.l_m, curve.P_n, l_m, half_window_m)
    if mean is None or std is None:
        raise AnalysisError(
            f"no force within {half_window_m * 100:g} cm of l = {l_m:.3f} m "
            f"(the curve covers {curve.l_m[0]:.3f} to {curve.l_m[-1]:.3f} m)"
        )
    return mean, std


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
