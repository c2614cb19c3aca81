"""A load-cell DAQ emulator speaking docs/daq-protocol.md on a pty.

It samples `physics.force_n(t, injected_length)` on its own sample clock (the
rate, optionally off by `rate_error_ppm`), adds the slack-loop tension and
noise, converts to int24 ADC counts and streams 11-byte frames, paced by the
rig's clock. Faults for tests: `garbage`, `corrupt`, `drop`, `duplicate`,
`stall`, `bursts`, `unplug`. It keeps the rig time at which each sequence
number was written (`sent_ns`) and was sampled (`sample_time_ns`).
"""

from __future__ import annotations

import array
import math
import threading
from collections.abc import Callable

import numpy as np

from rig.clock import Clock
from rig.daq import COMMAND_MAX_BYTES, PROTOCOL_VERSION, encode_sample
from rig.emulators.physics import ForcePhysics
from rig.emulators.pty import PtyPort


class DaqEmulator:
    """An emulated DAQ board on `port`."""

    def __init__(
        self,
        port: PtyPort,
        clock: Clock,
        physics: ForcePhysics,
        length_source: Callable[[int], float] = lambda t_ns: 0.0,
        *,
        rate_hz: float = 1000.0,
        rate_error_ppm: float = 0.0,
        counts_per_n: float = 10000.0,
        zero_counts: int = 0,
        slack_tension_n: float = 0.0,
        noise_n: float = 0.003,
        resolution_n: float = 0.0,
        seed: int = 0,
        protocol_version: int = PROTOCOL_VERSION,
        firmware: str = "emu-1.0",
        device_id: str = "EMU-DAQ-0001",
        build: str = "emulator",
    ) -> None:
        self.port = port
        self.clock = clock
        self.physics = physics
        self.length_source = length_source
        self.rate_hz = rate_hz
        self.period_ns = 1e9 / (rate_hz * (1 + rate_error_ppm * 1e-6))
        self.counts_per_n = counts_per_n
        self.zero_counts = zero_counts
        self.slack_tension_n = slack_tension_n
        self.noise_n = noise_n
        self.resolution_n = resolution_n
        self.rng = np.random.default_rng(seed)
        self.version_line = (
            f"LCDAQ {protocol_version} fw={firmware} rate_hz={rate_hz:g} bits=24 id={device_id} "
            f"build={build}\n"
        )
        self.streaming = False
        self.t_start_ns = 0
        self.next_seq = 0
        self.sent_ns = array.array("q")
        self.commands: list[tuple[int, str]] = []
        self._lock = threading.Lock()
        self._garbage = bytearray()
        self._drop = self._corrupt = self._duplicate = 0
        self._stall_until_ns = 0
        self.burst = 1
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="daq-emulator", daemon=True)
        self._thread.start()

    # -- faults --------------------------------------------------------------------
    def garbage(self, data: bytes) -> None:
        """Send these bytes before the next frame."""
        with self._lock:
            self._garbage += data

    def corrupt(self, n: int = 1) -> None:
        """Give the next n frames a wrong checksum."""
        with self._lock:
            self._corrupt += n

    def drop(self, n: int = 1) -> None:
        """Skip the next n samples (their sequence numbers are never sent)."""
        with self._lock:
            self._drop += n

    def duplicate(self, n: int = 1) -> None:
        """Send each of the next n frames twice."""
        with self._lock:
            self._duplicate += n

    def stall(self, rig_s: float) -> None:
        """Send nothing for `rig_s` (the backlog follows afterwards)."""
        with self._lock:
            self._stall_until_ns = self.clock.now_ns() + int(rig_s * 1e9)

    def bursts(self, n: int) -> None:
        """Deliver frames n at a time (a USB adapter's latency timer does this)."""
        self.burst = max(1, n)

    def unplug(self) -> None:
        self._stop.set()
        self.port.unplug()

    def close(self) -> None:
        self._stop.set()
        self.port.close()
        self._thread.join(1.0)

    # -- the device ----------------------------------------------------------------
    def sample_time_ns(self, seq: np.ndarray) -> np.ndarray:
        """Rig time at which each sequence number was sampled."""
        return (self.t_start_ns + np.asarray(seq, dtype=np.float64) * self.period_ns).astype(
            np.int64
        )

    def counts_for(self, force_n: float) -> int:
        # Half-way rounds up, as the firmware's ADC model does (round() would go to even).
        c = math.floor(self.zero_counts + force_n * self.counts_per_n + 0.5)
        return max(-(1 << 23), min((1 << 23) - 1, c))

    def _handle(self, line: str) -> None:
        self.commands.append((self.clock.now_ns(), line))
        if line == "V":
            self.port.write(self.version_line.encode("ascii"))
        elif line == "S":
            self.streaming = True
            self.t_start_ns = self.clock.now_ns()
            self.next_seq = 0
            self.sent_ns = array.array("q")
        elif line == "X":
            self.streaming = False

    def _loop(self) -> None:
        pending = bytearray()
        while not self._stop.is_set():
            data = self.port.read(0.0005 if self.streaming else 0.01)
            if self.port.unplugged:
                return
            if data:
                pending += data
                while b"\n" in pending:
                    raw, _, rest = pending.partition(b"\n")
                    pending = bytearray(rest)
                    if len(raw) <= COMMAND_MAX_BYTES:  # as the firmware: longer lines ignored
                        self._handle(raw.decode("ascii", "replace").strip(" \t\r"))
            if self.streaming:
                self._emit()

    def _emit(self) -> None:
        now = self.clock.now_ns()
        if now < self._stall_until_ns:
            return
        due = int((now - self.t_start_ns) / self.period_ns) + 1
        ready = getattr(self.physics, "ready_until_ns", None)
        if ready is not None:  # a live physics (the live twin) has computed up to here
            due = min(due, int((ready() - self.t_start_ns) / self.period_ns) + 1)
        if due - self.next_seq < self.burst:
            return
        out = bytearray()
        seqs = range(self.next_seq, due)
        t_samples = self.sample_time_ns(np.fromiter(seqs, dtype=np.int64, count=len(seqs)))
        noise = self.rng.normal(0.0, self.noise_n, len(seqs)) if self.noise_n else None
        sent: list[int] = []
        with self._lock:
            if self._garbage:
                out += self._garbage
                self._garbage.clear()
            for i, seq in enumerate(seqs):
                if self._drop:
                    self._drop -= 1
                    sent.append(-1)
                    continue
                t = int(t_samples[i])
                f = self.physics.force_n(t, self.length_source(t)) + self.slack_tension_n
                if noise is not None:
                    f += float(noise[i])
                if self.resolution_n:  # the sensor's resolution, before the ADC
                    f = round(f / self.resolution_n) * self.resolution_n
                frame = encode_sample(seq, self.counts_for(f))
                if self._corrupt:
                    self._corrupt -= 1
                    frame = frame[:-1] + bytes([frame[-1] ^ 0x5A])
                out += frame
                if self._duplicate:
                    self._duplicate -= 1
                    out += frame
                sent.append(0)
        self.next_seq = due
        if self.port.write(bytes(out)):
            t_write = self.clock.now_ns()
            self.sent_ns.extend(t_write if s == 0 else -1 for s in sent)
