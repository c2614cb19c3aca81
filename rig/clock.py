"""The rig's one clock: monotonic integer nanoseconds, optionally running faster than real time.

Every channel (force samples, injector states, frames, events) is stamped with
`Clock.now_ns()`. Emulated devices share the rig's clock object, so a test can
run a whole protocol at `speedup=20` without a single change in the rig logic:
rig time then advances 20 ns per real nanosecond, and `sleep(s)` waits s/20 real
seconds. Real hardware must run at `speedup=1` (the default).
"""

from __future__ import annotations

import threading
import time

from sim.errors import ConfigError


class Clock:
    """Monotonic rig time in ns: `t0_ns + (time.monotonic_ns() - origin) * speedup`."""

    def __init__(self, speedup: float = 1.0, t0_ns: int | None = None) -> None:
        if not 0.01 <= speedup <= 1000:
            raise ConfigError(f"clock speedup = {speedup!r}: allowed range [0.01, 1000]")
        self.speedup = float(speedup)
        self._origin_real_ns = time.monotonic_ns()
        self._t0_ns = self._origin_real_ns if t0_ns is None else int(t0_ns)

    def now_ns(self) -> int:
        """Rig time now, integer ns."""
        elapsed = time.monotonic_ns() - self._origin_real_ns
        if self.speedup == 1.0:
            return self._t0_ns + elapsed
        return self._t0_ns + int(elapsed * self.speedup)

    def now_s(self) -> float:
        return self.now_ns() * 1e-9

    def real_s(self, rig_s: float) -> float:
        """Real seconds that `rig_s` seconds of rig time take."""
        return rig_s / self.speedup

    def sleep(self, rig_s: float) -> None:
        """Sleep `rig_s` seconds of rig time."""
        if rig_s > 0:
            time.sleep(rig_s / self.speedup)

    def sleep_until(self, t_ns: int) -> None:
        """Sleep until rig time `t_ns` (returns at once if it has passed)."""
        self.sleep((t_ns - self.now_ns()) * 1e-9)

    def wait(self, event: threading.Event, rig_s: float | None) -> bool:
        """`event.wait` with a timeout in rig seconds."""
        return event.wait(None if rig_s is None else max(0.0, rig_s / self.speedup))
