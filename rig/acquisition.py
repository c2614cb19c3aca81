"""Acquisition: every device's stream into the recording, with the safety checks inline.

Threads: the DAQ reader (force batches: force limit first, then the tare
buffer, the smoothed force, the recording), the injector poller (status
reports at `injector.status_rate_hz`, recorded with the commanded speed), the
camera (JPEG frames with their own stamps). A failure in any of them (lost
link, alarm, exception) sends a feed hold at once and is kept in `fault`; the
protocol raises it at its next check.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
from typing import Any

import numpy as np

from rig.camera import CameraThread, Frame
from rig.daq import ForceBatch
from rig.devices import RigDevices
from rig.errors import GrblAlarm, LinkLost, RigError
from rig.grbl import GrblStatus
from rig.safety import ForceLimit, LockupDetector

MAX_POLL_RATE_REAL_HZ = 200.0
"""Status polls per real second at most (a fast clock must not flood the serial line)."""


class Acquisition:
    def __init__(
        self,
        devices: RigDevices,
        writer: Any,
        *,
        force_limit_n: float,
        status_rate_hz: float,
        jpeg_quality: int = 90,
        camera_fps: float = 60000 / 1001,
    ) -> None:
        self.devices = devices
        self.clock = devices.clock
        self.writer = writer
        self.injector = devices.injector
        self.loadcell = devices.loadcell
        self.limit = ForceLimit(force_limit_n, self._hold, self.clock.now_ns)
        self.lockup: LockupDetector | None = None
        """While set (during an injection), fed with every force sample and status report."""
        self.status_rate_hz = status_rate_hz
        self.fault: RigError | None = None
        self.commanded_speed_m_s = 0.0
        self.status: GrblStatus | None = None
        self.status_count = 0
        self.round_trips_ns: collections.deque[int] = collections.deque(maxlen=100_000)
        self.samples = 0
        self.frames = 0
        self.force_recent: collections.deque[tuple[int, float]] = collections.deque(maxlen=64)
        self._tare: list[np.ndarray] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._poller = threading.Thread(target=self._poll_loop, name="grbl-poller", daemon=True)
        self.camera: CameraThread | None = None
        if devices.camera is not None:
            self.camera = CameraThread(
                devices.camera, camera_fps, self._on_frame, jpeg_quality=jpeg_quality
            )
        drv = self.injector.driver
        drv.on_alarm = self._on_alarm
        drv.on_link_lost = self._on_fault

    # -- lifecycle ---------------------------------------------------------------------
    def start(self) -> None:
        self.loadcell.start(self._on_batch, self._on_fault)
        self._poller.start()
        if self.camera is not None:
            self.camera.start()

    def stop(self) -> None:
        self._stop.set()
        if self.devices.camera is not None:
            self.devices.camera.close()
        if self.camera is not None:
            self.camera.stop()
        self._poller.join(2.0)
        self.loadcell.stop()

    # -- safety --------------------------------------------------------------------------
    def _hold(self) -> None:
        with contextlib.suppress(RigError):
            self.injector.hold()

    def _on_fault(self, exc: RigError) -> None:
        if self.fault is None:
            self.fault = exc
        self._hold()

    def _on_alarm(self, alarm: GrblAlarm) -> None:
        self._on_fault(alarm)

    # -- force -----------------------------------------------------------------------------
    def _on_batch(self, batch: ForceBatch) -> None:
        raw = batch.force_n + self.loadcell.tare_n
        self.limit.check(batch.t_ns, batch.seq, raw, batch.arrival_ns)
        with self._lock:
            if self._tare is not None:
                self._tare.append(raw.copy())
        self.force_recent.append((int(batch.t_ns[-1]), float(batch.force_n.mean())))
        lockup = self.lockup
        if lockup is not None:
            lockup.add_force(batch.t_ns, batch.force_n)
        self.samples += len(batch.seq)
        self.writer.force(batch.t_ns, batch.seq.astype(np.uint32), batch.counts, batch.force_n)

    def begin_tare(self) -> None:
        with self._lock:
            self._tare = []

    def end_tare(self) -> float:
        """Mean raw force since `begin_tare` (the slack-loop tension); becomes the tare."""
        with self._lock:
            chunks, self._tare = self._tare or [], None
        if not chunks:
            raise LinkLost("no load cell samples arrived during the tare")
        tare = float(np.concatenate(chunks).mean())
        self.loadcell.tare_n = tare
        return tare

    def force_n(self, span_ns: int = 20_000_000) -> float | None:
        """Mean tared force over the last `span_ns` of samples."""
        recent = list(self.force_recent)
        if not recent:
            return None
        t_last = recent[-1][0]
        vals = [f for t, f in recent if t >= t_last - span_ns]
        return float(np.mean(vals))

    # -- injector ------------------------------------------------------------------------
    def _poll_loop(self) -> None:
        interval_real = max(
            1.0 / self.status_rate_hz / self.clock.speedup, 1 / MAX_POLL_RATE_REAL_HZ
        )
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                st = self.injector.status()
            except RigError as exc:
                if not self._stop.is_set():
                    self._on_fault(exc)
                return
            self.status = st
            self.status_count += 1
            self.round_trips_ns.append(st.round_trip_ns)
            slave, master = self.injector.positions_m(st)
            speed = self.commanded_speed_m_s if st.state.startswith(("Run", "Jog")) else 0.0
            length = self.injector.injected_length_m(st)
            self.writer.injector(st.t_ns, speed, slave, master, st.state, length)
            lockup = self.lockup
            if lockup is not None:
                lockup.add_position(st.t_ns, length)
            next_t += interval_real
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_t = time.monotonic()

    def wait_status(self, after_count: int, timeout_s: float = 2.0) -> GrblStatus:
        """The first status report polled after `after_count` reports."""
        deadline = time.monotonic() + timeout_s
        while self.status_count <= after_count:
            self.raise_fault()
            if time.monotonic() > deadline:
                raise LinkLost(f"no injector status report for {timeout_s} s")
            time.sleep(0.001)
        assert self.status is not None
        return self.status

    # -- camera ----------------------------------------------------------------------------
    def _on_frame(self, frame: Frame, jpeg: bytes) -> None:
        self.frames += 1
        self.writer.frame(frame.t_ns, jpeg, frame.sequence, frame.device_t_ns)

    # -- checks ----------------------------------------------------------------------------
    def raise_fault(self) -> None:
        if self.fault is not None:
            raise self.fault
        if self.camera is not None and self.camera.error is not None:
            err = self.camera.error
            self._hold()
            raise RigError(f"camera failed: {err}") from err

    def sync_report(self) -> dict[str, str]:
        """The achieved synchronisation, for the recording's metadata and the console."""
        fit = self.loadcell.fit.report()
        rtt = np.asarray(self.round_trips_ns, dtype=np.float64)
        out = {k: f"{v:.4g}" for k, v in fit.items()}
        if len(rtt):
            out["injector_stamp_uncertainty_p50_ms"] = f"{np.percentile(rtt, 50) / 2e6:.4g}"
            out["injector_stamp_uncertainty_p99_ms"] = f"{np.percentile(rtt, 99) / 2e6:.4g}"
        if self.camera is not None:
            out["camera_frames"] = str(self.camera.drops.frames)
            out["camera_dropped"] = str(self.camera.drops.dropped)
        out |= {
            f"daq_{k}": str(v)
            for k, v in self.loadcell.stats().items()
            if k in ("frames", "crc_errors", "garbage_bytes", "dropped", "duplicates")
        }
        return out
