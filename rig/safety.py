"""Safety checks: the force limit (in the acquisition path) and lock-up detection.

`ForceLimit.check` runs in the DAQ reader thread on every decoded batch, so the
feed hold goes out within one read of the offending sample's arrival (the
requirement: 10 ms). `LockupDetector` watches force against injected length with
the rule the analysis applies to the recording (`sim.events.lockup_onset`): the
force rising faster than `slope_n_per_m` per metre injected over `window_m` of
injection and staying up (the rod has stopped advancing and the injector is
compressing it), above `min_force_n`. Its alarm is not urgent: the protocol polls it.
"""

from __future__ import annotations

import collections
import threading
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
    """Lock-up, live: the shared rule `sim.events.lockup_onset` (P rising faster than
    `slope_n_per_m` over `window_m` of injection and staying up, above `min_force_n`)
    on the same data the analysis of the recording uses.

    Every force sample is placed at the injected length of its own time stamp,
    interpolated between the injector's status reports (`sim.events.length_at`;
    force stamps and status stamps share the rig's clock), and binned by length
    (`sim.events.LockupWatch`). So the rule sees 1 mm bins of 1 kHz force whatever
    the status polling rate, the DAQ's batching or the clock's speed-up; pairing
    the latest status with the latest force instead mixes two streams delivered
    with different, jittery latencies (at 10x: status reports 10 mm apart and the
    two streams up to 20 ms of rig time apart). The acquisition threads call
    `add_force` and `add_position`; the protocol polls `poll`.
    """

    def __init__(self, slope_n_per_m: float, window_m: float, min_force_n: float) -> None:
        from sim.events import LockupWatch

        self.slope_n_per_m = slope_n_per_m
        self.window_m = window_m
        self.min_force_n = min_force_n
        self._watch = LockupWatch(slope_n_per_m, span_m=window_m, min_force_n=min_force_n)
        self._lock = threading.Lock()
        self._force: collections.deque[tuple[np.ndarray, np.ndarray]] = collections.deque()
        self._state_t: list[int] = []
        self._state_l: list[float] = []
        self.detected_at_m: float | None = None
        self.slope_at_detection: float | None = None

    def reset(self) -> None:
        with self._lock:
            self._watch.reset()
            self._force.clear()
            self._state_t.clear()
            self._state_l.clear()
        self.detected_at_m = None
        self.slope_at_detection = None

    def add_force(self, t_ns: np.ndarray, force_n: np.ndarray) -> None:
        """Tared force samples with their stamps (the DAQ thread)."""
        with self._lock:
            self._force.append((np.asarray(t_ns), np.asarray(force_n)))

    def add_position(self, t_ns: int, injected_length_m: float) -> None:
        """An injector status report (the poller thread)."""
        with self._lock:
            self._state_t.append(int(t_ns))
            self._state_l.append(float(injected_length_m))

    def poll(self) -> bool:
        """Place the samples that have a status report after them and run the rule;
        True once lock-up is detected (`detected_at_m`: where the rise began)."""
        from sim.events import length_at

        if self.detected_at_m is not None:
            return True
        with self._lock:
            if len(self._state_t) < 2:
                return False
            last = self._state_t[-1]
            ready: list[tuple[np.ndarray, np.ndarray]] = []
            while self._force and int(self._force[0][0][-1]) <= last:
                ready.append(self._force.popleft())
            if self._force and int(self._force[0][0][0]) <= last:
                t, f = self._force[0]  # a batch straddling the last report: split it
                k = int(np.searchsorted(t, last, side="right"))
                ready.append((t[:k], f[:k]))
                self._force[0] = (t[k:], f[k:])
            times = np.array(self._state_t, dtype=np.int64)
            lengths = np.array(self._state_l)
            if not ready:
                return False
            t_all = np.concatenate([t for t, _ in ready])
            # Later samples come after these (stamps increase): keep the reports from
            # the last one before the newest sample placed, however late a batch arrives.
            keep = max(0, int(np.searchsorted(times, t_all[-1], side="right")) - 1)
            del self._state_t[:keep], self._state_l[:keep]
        f_all = np.concatenate([f for _, f in ready])
        onset = self._watch.add(length_at(t_all, times, lengths), f_all)
        if onset is None:
            return False
        self.detected_at_m = onset
        self.slope_at_detection = self._watch.slope_at_onset
        return True
