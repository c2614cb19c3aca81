"""Safety checks: the force limit (in the acquisition path) and lock-up detection.

`ForceLimit.check` runs in the DAQ reader thread on every decoded batch, so the
feed hold goes out within one read of the offending sample's arrival (the
requirement: 10 ms). `LockupDetector` watches force against injected length:
lock-up is the force rising faster than `slope_n_per_m` per metre injected over
the last `window_m` of injection (the rod has stopped advancing and the
injector is compressing it), above `min_force_n`. Its alarm is not urgent: the
protocol polls it.
"""

from __future__ import annotations

import collections
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trip:
    """The sample that crossed the force limit and when the hold went out."""

    t_ns: int
    seq: int
    force_n: float
    arrival_ns: int
    hold_sent_ns: int


class ForceLimit:
    """Feed hold at once when |raw force| exceeds `limit_n` (trips once until `rearm`)."""

    def __init__(self, limit_n: float, hold: Callable[[], None], now_ns: Callable[[], int]) -> None:
        self.limit_n = limit_n
        self.hold = hold
        self.now_ns = now_ns
        self.trip: Trip | None = None

    def check(
        self, t_ns: np.ndarray, seq: np.ndarray, raw_force_n: np.ndarray, arrival_ns: int
    ) -> bool:
        """True if this batch tripped the limit (the hold has then been sent)."""
        if self.trip is not None:
            return False
        over = np.flatnonzero(np.abs(raw_force_n) > self.limit_n)
        if len(over) == 0:
            return False
        i = int(over[0])
        try:
            self.hold()
        finally:
            self.trip = Trip(
                int(t_ns[i]), int(seq[i]), float(raw_force_n[i]), arrival_ns, self.now_ns()
            )
        return True

    def rearm(self) -> None:
        self.trip = None


class LockupDetector:
    """Lock-up: dP/dl above `slope_n_per_m` over the last `window_m`, with P > `min_force_n`."""

    def __init__(self, slope_n_per_m: float, window_m: float, min_force_n: float) -> None:
        self.slope_n_per_m = slope_n_per_m
        self.window_m = window_m
        self.min_force_n = min_force_n
        self._points: collections.deque[tuple[float, float]] = collections.deque(maxlen=10_000)
        self.detected_at_m: float | None = None
        self.slope_at_detection: float | None = None

    def reset(self) -> None:
        self._points.clear()
        self.detected_at_m = None
        self.slope_at_detection = None

    def add(self, injected_length_m: float, force_n: float) -> bool:
        """Add a (length, smoothed force) point; True once lock-up is detected."""
        if self.detected_at_m is not None:
            return True
        pts = self._points
        if pts and injected_length_m <= pts[-1][0]:
            return False  # only points of advancing injection count
        pts.append((injected_length_m, force_n))
        while len(pts) > 2 and pts[1][0] <= injected_length_m - self.window_m:
            pts.popleft()
        l0, f0 = pts[0]
        span = injected_length_m - l0
        if span < self.window_m or force_n < self.min_force_n:
            return False
        slope = (force_n - f0) / span
        if slope > self.slope_n_per_m:
            self.detected_at_m = injected_length_m
            self.slope_at_detection = slope
            return True
        return False
