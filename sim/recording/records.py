"""What a reader returns: time series as numpy arrays, and one record per frame,
rod snapshot and event. All times are integer nanoseconds (`t_ns`), SI units."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ForceSeries:
    """Load-cell samples, in time order. All arrays have shape (n,)."""

    t_ns: np.ndarray
    """int64 sample times."""
    seq: np.ndarray
    """uint32 sample counter of the load cell (a jump > 1 is a dropped sample)."""
    counts: np.ndarray
    """int32 raw ADC counts."""
    force_n: np.ndarray
    """float64 injection force P, N (compressive > 0)."""

    def __len__(self) -> int:
        return int(self.t_ns.size)

    @property
    def t_s(self) -> np.ndarray:
        """Sample times in seconds (float64), for plotting."""
        return self.t_ns.astype(np.float64) * 1e-9

    def dropped_samples(self) -> int:
        """How many samples the sequence numbers say are missing (uint32 wrap-safe)."""
        if self.seq.size < 2:
            return 0
        step = np.mod(np.diff(self.seq.astype(np.int64)), 1 << 32)
        return int(np.sum(np.maximum(step - 1, 0)))


@dataclass(frozen=True)
class InjectorSeries:
    """Injector status reports, in time order. All arrays have shape (n,)."""

    t_ns: np.ndarray
    commanded_speed_m_s: np.ndarray
    slave_position_m: np.ndarray
    master_position_m: np.ndarray
    state: np.ndarray
    """The controller's state strings ("Idle", "Run", "Hold:0", ...)."""
    injected_length_m: np.ndarray
    """Rod length pushed past the injector since the start of injection."""

    def __len__(self) -> int:
        return int(self.t_ns.size)

    def injected_length_at(self, t_ns: np.ndarray) -> np.ndarray:
        """Injected length linearly interpolated at `t_ns` (held constant outside;
        `sim.events.length_at`)."""
        from sim.events import length_at

        return length_at(t_ns, self.t_ns, self.injected_length_m)


@dataclass(frozen=True)
class Frame:
    """One camera frame."""

    t_ns: int
    """When the frame reached the host (the recording's clock)."""
    sequence: int
    """The camera's frame counter."""
    device_t_ns: int | None
    """The camera's own timestamp, if it gave one."""
    jpeg: bytes
    image: np.ndarray | None
    """Decoded pixels (uint8, (H, W) or (H, W, 3)); None when read with decode=False."""


@dataclass(frozen=True)
class RodSnapshot:
    """The rod's shape at one instant."""

    t_ns: int
    centreline_m: np.ndarray
    """(3, k) node positions in the pipe frame (nodes with x <= 0 are upstream)."""
    contact: np.ndarray
    """(k,) bool, node touches the pipe wall."""
    injected_length_m: float


@dataclass(frozen=True)
class Event:
    """Something that happened during the recording (see channels.EVENT_KINDS)."""

    t_ns: int
    kind: str
    text: str
    value: float
    run: int
