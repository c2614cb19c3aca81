"""The event rules, defined once: the engine, the rig's live stops and the analysis of
recordings all import them from here.

Pure numpy on arrays in SI units (lengths m, forces N, times integer ns):

- helical initiation (paper section 5.1): the first sample of `HELICAL_HOLD_CHECKS`
  consecutive samples at the top of the pipe, the crossing interpolated linearly
  between that sample and the one before (`helical_initiation`). The engine's
  checks, the rod shapes and the video's frames are such samples (59.94 Hz), so
  a hop across a small gap is not a helix anywhere;
- the P_h window (section 5.2): the mean force over |l - l_h| < `P_H_HALF_WINDOW_M`
  (`force_window`);
- the tip stop (the experiment's lock-up): the tip advanced less than
  `TIP_STOP_FRACTION` of the last `TIP_STOP_WINDOW_M` injected (`tip_stop_length`);
- lock-up from the force: P(l) rising over `LOCKUP_SPAN_M` of injection faster than
  a slope (`LOCKUP_SLOPE_FACTOR` mu w, Eq. 6's slope, for the analysis; the rig's
  configured slope for its live stop) and staying up (`lockup_onset`; `LockupWatch`
  applies the same rule while the samples arrive);
- time to injected length and back (`length_at`, `time_at_length`), the binning of
  force samples by injected length (`BIN_M`);
- the status words of an event search (`Status`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class Status(StrEnum):
    """Whether an event was found, and why not."""

    FOUND = "found"
    NOT_REACHED = "not_reached"
    """The data end before the event (the rod never reached the top, ...)."""
    UNDETERMINABLE = "undeterminable"
    """The data cannot show the event (a top view cannot see the rod at the top)."""
    UNTRACKED = "untracked"
    """The frames could not be tracked (no empty-pipe background, walls not found)."""
    NO_FRAMES = "no_frames"


# ---------------------------------------------------------------------------------------
# Helical initiation
# ---------------------------------------------------------------------------------------

HELICAL_HOLD_CHECKS = 3
"""Helical initiation counts once the rod stays at the top over this many consecutive
samples (3 frames at 59.94 Hz): a hop across a small gap is not a helix."""


def top_height_m(dr_m: float, top_height_fraction: float) -> float:
    """The centre height above the axis at which the rod is at the top of the pipe:
    `top_height_fraction` (the case's `numerics.top_height_fraction`) of dr."""
    return top_height_fraction * dr_m


def first_held(above: np.ndarray, hold: int = HELICAL_HOLD_CHECKS) -> int | None:
    """Index of the first of `hold` consecutive True values of `above`, or None."""
    flags = np.asarray(above, dtype=bool)
    n = flags.size
    if hold < 1:
        raise ValueError(f"hold = {hold!r}: allowed range [1, inf)")
    run = np.ones(n, dtype=bool)
    for k in range(hold):
        shifted = np.zeros(n, dtype=bool)
        shifted[: n - k] = flags[k:]
        run &= shifted
    hit = np.flatnonzero(run)
    return int(hit[0]) if hit.size else None


@dataclass(frozen=True)
class Crossing:
    """Where a signal first reached a threshold and stayed there."""

    index: int
    """The first sample at or above the threshold (of the held run)."""
    t_ns: int
    """The crossing, interpolated linearly between sample index - 1 and index."""
    fraction: float
    """The crossing lies this fraction of the way from sample index - 1 to index
    (1.0: at the sample itself, when the one before is missing)."""


def helical_initiation(
    t_ns: np.ndarray, height: np.ndarray, threshold: float, hold: int = HELICAL_HOLD_CHECKS
) -> Crossing | None:
    """Helical initiation from sampled heights: the first sample of `hold` consecutive
    samples with height >= threshold, the crossing interpolated in time from the
    sample before (non-finite heights count as below). None if never held."""
    t = np.asarray(t_ns, dtype=np.int64)
    h = np.asarray(height, dtype=np.float64)
    above = np.isfinite(h) & (h >= threshold)
    i = first_held(above, hold)
    if i is None:
        return None
    if i > 0 and np.isfinite(h[i - 1]) and h[i] != h[i - 1]:
        fraction = float(np.clip((threshold - h[i - 1]) / (h[i] - h[i - 1]), 0.0, 1.0))
        return Crossing(i, int(round(t[i - 1] + fraction * (t[i] - t[i - 1]))), fraction)
    return Crossing(i, int(t[i]), 1.0)


# ---------------------------------------------------------------------------------------
# P_h
# ---------------------------------------------------------------------------------------

P_H_HALF_WINDOW_M = 0.02
"""P_h is the mean force over |l - l_h| < 2 cm (section 5.2)."""


def force_window(
    length_m: np.ndarray, force_n: np.ndarray, centre_m: float, half_m: float = P_H_HALF_WINDOW_M
) -> tuple[float | None, float | None, float]:
    """Mean and standard deviation of the force over |l - centre| < half, and the
    fraction of the window the data cover (1.0 when the data go past it); (None,
    None, 0.0) when no sample lies in the window."""
    length = np.asarray(length_m, dtype=np.float64)
    force = np.asarray(force_n, dtype=np.float64)
    sel = np.abs(length - centre_m) < half_m
    if not sel.any():
        return None, None, 0.0
    covered = (
        min(float(length[sel].max()), centre_m + half_m)
        - max(float(length[sel].min()), centre_m - half_m)
    ) / (2 * half_m)
    return float(force[sel].mean()), float(force[sel].std()), min(1.0, covered)


# ---------------------------------------------------------------------------------------
# The tip stop
# ---------------------------------------------------------------------------------------

TIP_STOP_WINDOW_M = 0.03
TIP_STOP_FRACTION = 0.25
"""Tip stop: the tip advanced less than a quarter of the last 3 cm injected (section
5.1: "injection ceases, the tip of the rod stops moving"). Measured on the engine
(README, *Through lock-up*): once the rod packs at the injector the tip's advance
per length injected falls within 1-2 cm from 50-100 % to under 20 % and then creeps
at 0-20 %, more with coarse elements; 5 % caught that creep's end, up to 14 cm after
the first self-contact with 5 mm elements, and moved 7 % with the resolution, while
20-30 % catch the fall itself and agree within 0.5 % between 5, 2.5 and 1.25 mm
elements at D = 18.5 mm. A quarter of 3 cm (7.5 mm) is also well above a tracked
tip's noise."""
TIP_STOP_CRITERION = (
    f"tip advanced < {TIP_STOP_FRACTION:.0%} of the last {TIP_STOP_WINDOW_M * 100:g} cm injected"
)


def tip_stop_length(
    length_m: np.ndarray,
    tip_x_m: np.ndarray,
    after_m: float = 0.0,
    window_m: float = TIP_STOP_WINDOW_M,
    fraction: float = TIP_STOP_FRACTION,
) -> float | None:
    """The experiment's lock-up: the first injected length l > `after_m` at which the
    tip advanced less than `fraction` * `window_m` while the last `window_m` were
    injected. Returned is the moment the tip stopped: the start of that window plus
    the tip's advance in it (exact for a tip that moves with the injection and then
    stops). Samples need not be in order of length. None if the tip never stopped."""
    length = np.asarray(length_m, dtype=np.float64)
    tip = np.asarray(tip_x_m, dtype=np.float64)
    if length.size < 2:
        return None
    if np.any(np.diff(length) < 0):
        order = np.argsort(length, kind="stable")
        length, tip = length[order], tip[order]
    start = np.searchsorted(length, length - window_m)
    ok = (length - window_m >= length[0]) & (length - window_m > after_m)
    advance = tip - tip[start]
    hit = np.flatnonzero(ok & (advance < fraction * window_m))
    if hit.size == 0:
        return None
    i = hit[0]
    return float(length[i] - window_m + min(max(float(advance[i]), 0.0), window_m))


# ---------------------------------------------------------------------------------------
# Time and injected length; force against injected length
# ---------------------------------------------------------------------------------------

BIN_M = 1e-3
"""Force is averaged in 1 mm bins of injection: sliding friction does not damp axial
waves, so P is only meaningful averaged (facts file)."""


def length_at(
    t_ns: np.ndarray | int, state_t_ns: np.ndarray, state_length_m: np.ndarray
) -> np.ndarray:
    """The injected length at times `t_ns`, linear between the injector's logged states
    (times `state_t_ns`, increasing) and held constant outside them; NaN without states."""
    times = np.asarray(t_ns, dtype=np.float64)
    if len(state_t_ns) == 0:
        return np.full(times.shape, np.nan)
    return np.interp(
        times,
        np.asarray(state_t_ns, dtype=np.float64),
        np.asarray(state_length_m, dtype=np.float64),
    )


def time_at_length(
    length_m: np.ndarray | float, t: np.ndarray, lengths_m: np.ndarray
) -> np.ndarray:
    """The first time each injected length in `length_m` was reached, linear between
    the samples (`t`, `lengths_m`) in time order; a withdrawal is cut off by the
    running maximum (the injected length never shrinks while injecting)."""
    grow = np.maximum.accumulate(np.asarray(lengths_m, dtype=np.float64))
    keep = np.concatenate([[True], np.diff(grow) > 0])
    return np.interp(
        np.asarray(length_m, dtype=np.float64), grow[keep], np.asarray(t, dtype=np.float64)[keep]
    )


# ---------------------------------------------------------------------------------------
# Lock-up from the force
# ---------------------------------------------------------------------------------------

LOCKUP_SLOPE_FACTOR = 40.0
"""Lock-up: P rising faster than 40 mu w per metre injected. By Eq. 8 the slope on a
helix is mu dr P^2 / (4 EI): twice mu w at P_h, 40 mu w at about 4.5 P_h, infinite at
lock-up (Eq. 9)."""
LOCKUP_SPAN_M = 0.02
"""The rise is measured over 2 cm of injection."""
RUNAWAY_HOLD = 0.9
"""A rise is a lock-up only if P never falls back below 90 % of its value at the onset
(the snap to the top at helical initiation falls back, a lock-up does not)."""


def lockup_slope_n_per_m(mu: float, w_n_m: float) -> float:
    """The lock-up slope for friction coefficient `mu` and weight per length `w`."""
    return LOCKUP_SLOPE_FACTOR * mu * w_n_m


def _lockup_scan(
    l_m: np.ndarray,
    p_n: np.ndarray,
    slope_n_per_m: float,
    after_m: float,
    span_m: float,
    hold: float,
    min_force_n: float,
    start: int,
) -> tuple[int | None, float, int]:
    """The rule from index `start` on: (index of the onset or None, the rise's slope,
    the first index whose window the data do not cover yet)."""
    n = len(l_m)
    if start >= n:
        return None, 0.0, start
    ends = np.searchsorted(l_m, l_m[start:] + span_m)
    for k, j in enumerate(ends):
        i = start + k
        if j >= n:
            return None, 0.0, i
        if l_m[i] < after_m:
            continue
        q = max(1, (int(j) - i) // 4)
        tail = float(np.min(p_n[j - q + 1 : j + 1]))
        rise = tail - float(np.mean(p_n[i : i + q]))
        run = 0.75 * float(l_m[j] - l_m[i])  # between the centres of the two quarters
        if (
            run > 0
            and rise > slope_n_per_m * run
            and tail >= min_force_n
            and p_n[i] > 0
            and float(np.min(p_n[i:])) >= hold * float(p_n[i])
        ):
            return i, rise / run, i + 1
    return None, 0.0, n


def lockup_onset(
    l_m: np.ndarray,
    p_n: np.ndarray,
    slope_n_per_m: float,
    *,
    after_m: float = 0.0,
    span_m: float = LOCKUP_SPAN_M,
    hold: float = RUNAWAY_HOLD,
    min_force_n: float = 0.0,
) -> float | None:
    """Lock-up from P(l) (binned, in order of l): the first l >= `after_m` from which P
    rises over `span_m` of injection faster than `slope_n_per_m` and stays up.

    The rise is taken from the mean of the window's first quarter to the minimum of its
    last quarter, so a spike (the snap to the top at helical initiation, a new helical
    pitch) does not count; "stays up": P never falls below `hold` of its value at the
    onset in the data that follow; the window's end must be above `min_force_n`.
    None if the force never runs away.
    """
    l_arr = np.asarray(l_m, dtype=np.float64)
    p_arr = np.asarray(p_n, dtype=np.float64)
    i, _, _ = _lockup_scan(l_arr, p_arr, slope_n_per_m, after_m, span_m, hold, min_force_n, start=0)
    return None if i is None else float(l_arr[i])


class LockupWatch:
    """`lockup_onset` applied while the force samples arrive (the rig's live stop).

    `add` takes force samples already placed at their injected length, in time
    order; only samples of advancing injection count, averaged in `bin_m` bins as
    the analysis bins them. A bin is complete once a sample lands beyond it; the
    rule runs on complete bins, each onset candidate once its window is covered.
    With the same data the live stop and `lockup_onset` find the same onset.
    """

    def __init__(
        self,
        slope_n_per_m: float,
        *,
        after_m: float = 0.0,
        span_m: float = LOCKUP_SPAN_M,
        hold: float = RUNAWAY_HOLD,
        min_force_n: float = 0.0,
        bin_m: float = BIN_M,
    ) -> None:
        if not bin_m > 0:
            raise ValueError(f"bin_m = {bin_m!r}: allowed range (0, inf)")
        self.slope_n_per_m = slope_n_per_m
        self.after_m = after_m
        self.span_m = span_m
        self.hold = hold
        self.min_force_n = min_force_n
        self.bin_m = bin_m
        self.reset()

    def reset(self) -> None:
        self._l: list[float] = []
        self._p: list[float] = []
        self._bin: int | None = None
        self._sums = [0.0, 0.0, 0]  # length, force, count of the open bin
        self._last_l = -np.inf
        self._next = 0
        self.onset_m: float | None = None
        self.slope_at_onset: float | None = None

    def curve(self) -> tuple[np.ndarray, np.ndarray]:
        """The complete bins so far: (l, P)."""
        return np.array(self._l), np.array(self._p)

    def add(self, length_m: np.ndarray, force_n: np.ndarray) -> float | None:
        """Add samples; the onset's injected length once lock-up is found (else None)."""
        if self.onset_m is not None:
            return self.onset_m
        lengths = np.asarray(length_m, dtype=np.float64).reshape(-1)
        forces = np.asarray(force_n, dtype=np.float64).reshape(-1)
        closed = False
        sums = self._sums
        for length, force in zip(lengths.tolist(), forces.tolist()):
            if not length > self._last_l:
                continue  # a pause or the withdrawal
            self._last_l = length
            b = int(np.floor(length / self.bin_m))
            if self._bin is not None and b != self._bin:
                self._l.append(sums[0] / sums[2])
                self._p.append(sums[1] / sums[2])
                sums[:] = [0.0, 0.0, 0]
                closed = True
            self._bin = b
            sums[0] += length
            sums[1] += force
            sums[2] += 1
        if not closed:
            return None
        l_arr, p_arr = self.curve()
        i, slope, self._next = _lockup_scan(
            l_arr,
            p_arr,
            self.slope_n_per_m,
            self.after_m,
            self.span_m,
            self.hold,
            self.min_force_n,
            self._next,
        )
        if i is not None:
            self.onset_m = float(l_arr[i])
            self.slope_at_onset = slope
        return self.onset_m
