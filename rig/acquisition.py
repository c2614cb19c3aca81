"""Acquisition: every device's stream into the recording, with the safety checks inline.

Threads: the DAQ reader (force batches: force limit first, then the tare
buffer, the smoothed force, the recording), the injector poller (status
reports at `injector.status_rate_hz`, recorded with the commanded speed), the
camera (JPEG frames with their own stamps). A failure in any of them (lost
link, alarm, exception) sends a feed hold at once and is kept in `fault`; the
protocol raises it at its next check.

Unmonitored motion: while the injector moves, each status report checks how
far it has gone since the newest force sample was taken; beyond
`loadcell.stall_distance_m` (less one status period of travel, so the check
itself cannot overshoot) the stream counts as stalled and the injection is
held: at 0.2 m/s, 5 mm is 25 ms of silence, where the time-based stall
(`loadcell.stall_timeout_s`) would allow 0.5 s.

Faults go into the recording as timestamped "fault" events when they happen
(garbage bytes, CRC errors, dropped or duplicated samples, gaps in the force
stream, dropped frames, lost links, alarms), not only as counters at the end.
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
UNMONITORED_CHECK_S = 0.002
"""Real seconds between checks of the motion since the newest force sample."""
HOST_LATENCY_S = 0.005
"""Lateness of a check allowed for (real s): the hold goes out this much travel early."""
CATCH_UP_S = 0.02
"""After the host itself stalled (real s), its reader gets this long to read what the DAQ
sent meanwhile before the motion counts as unmonitored."""
STREAM_GAP_NS = 50_000_000
"""A gap this long (in rig and in real ns) between two force batches' arrivals is recorded
as a fault (50 rig-ms at 1 kHz; the 1 ms samples normally arrive in batches of a few)."""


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
        stall_distance_m: float | None = 0.005,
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
        self.stall_distance_m = stall_distance_m
        self.run_index = 0  # the protocol's run, for the fault events
        self.fault_events = 0
        self._fault_counts: dict[str, int] = {}
        self._positions: collections.deque[tuple[int, float]] = collections.deque(maxlen=256)
        self.check_gaps_s: collections.deque[float] = collections.deque(maxlen=1000)
        self.stall_trip: tuple[float, float] | None = None  # (unmonitored m, check gap s)
        self._watch = threading.Thread(target=self._watch_loop, name="unmonitored", daemon=True)
        self._last_sample_ns: int | None = None
        self._deferred = 0
        self._host_late_real = -1e9
        self._last_arrival_ns: int | None = None
        self._last_arrival_real: float | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._poller = threading.Thread(target=self._poll_loop, name="grbl-poller", daemon=True)
        self.camera: CameraThread | None = None
        if devices.camera is not None:
            self.camera = CameraThread(
                devices.camera,
                camera_fps,
                self._on_frame,
                jpeg_quality=jpeg_quality,
                on_drop=self._on_drop,
            )
        self.top_camera: CameraThread | None = None
        if devices.top_camera is not None:  # a two-camera rig's top camera
            self.top_camera = CameraThread(
                devices.top_camera,
                camera_fps,
                self._on_top_frame,
                jpeg_quality=jpeg_quality,
                on_drop=self._on_top_drop,
            )
        drv = self.injector.driver
        drv.on_alarm = self._on_alarm
        drv.on_link_lost = self._on_fault

    # -- lifecycle ---------------------------------------------------------------------
    def start(self) -> None:
        self.loadcell.start(self._on_batch, self._on_fault)
        self._poller.start()
        self._watch.start()
        for cam in (self.camera, self.top_camera):
            if cam is not None:
                cam.start()

    def stop(self) -> None:
        self._stop.set()
        for device in (self.devices.camera, self.devices.top_camera):
            if device is not None:
                device.close()
        for cam in (self.camera, self.top_camera):
            if cam is not None:
                cam.stop()
        self._poller.join(2.0)
        self._watch.join(2.0)
        self.loadcell.stop()

    # -- safety --------------------------------------------------------------------------
    def _hold(self) -> None:
        with contextlib.suppress(RigError):
            self.injector.hold()

    def _on_fault(self, exc: RigError) -> None:
        first = self.fault is None
        if first:
            self.fault = exc
        self._hold()
        if first:
            self.record_fault(str(exc))

    def record_fault(self, text: str, value: float = float("nan"), t_ns: int | None = None) -> None:
        """A "fault" event now (or at `t_ns`), in the current run."""
        self.fault_events += 1
        with contextlib.suppress(Exception):  # a closed recording must not hide the fault
            self.writer.event(
                self.clock.now_ns() if t_ns is None else t_ns, "fault", text, value, self.run_index
            )

    def _count_faults(self, arrival_ns: int) -> None:
        """Record what the DAQ's decoder and sequence tracker counted since the last batch."""
        lc = self.loadcell
        counts = {
            "garbage bytes": lc.decoder.stats.garbage_bytes,
            "CRC errors": lc.decoder.stats.crc_errors,
            "dropped samples": lc.sequence.stats.dropped,
            "duplicated samples": lc.sequence.stats.duplicates,
        }
        for what, n in counts.items():
            new = n - self._fault_counts.get(what, 0)
            if new > 0:
                self.record_fault(f"load cell: {new} {what}", new, arrival_ns)
        self._fault_counts = counts

    def _on_alarm(self, alarm: GrblAlarm) -> None:
        self._on_fault(alarm)

    # -- force -----------------------------------------------------------------------------
    def _on_batch(self, batch: ForceBatch) -> None:
        raw = batch.raw_n
        batch = batch.retared(self.loadcell.tare_n)  # a tare set after it was decoded
        self.limit.check(batch.t_ns, batch.seq, raw, batch.arrival_ns)
        real = time.monotonic()
        gap_ns = batch.arrival_ns - (self._last_arrival_ns or batch.arrival_ns)
        gap_real_s = real - (self._last_arrival_real or real)
        self._last_arrival_ns, self._last_arrival_real = batch.arrival_ns, real
        self._last_sample_ns = int(batch.t_ns[-1])
        if gap_ns > STREAM_GAP_NS and gap_real_s > STREAM_GAP_NS * 1e-9:
            self.record_fault(
                f"load cell: no sample arrived for {gap_ns * 1e-6:.1f} ms", gap_ns * 1e-6,
                batch.arrival_ns,
            )  # fmt: skip
        self._count_faults(batch.arrival_ns)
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
            self._positions.append((st.t_ns, self.injector.injected_length_m(st)))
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

    def _watch_loop(self) -> None:
        """The unmonitored-motion check every `UNMONITORED_CHECK_S`, apart from the poller (a
        status query that waits must not stop the check)."""
        last = time.monotonic()
        while not self._stop.wait(UNMONITORED_CHECK_S):
            now = time.monotonic()
            self.check_gaps_s.append(now - last)
            if now - last > 3 * UNMONITORED_CHECK_S:
                self._host_late_real = now  # the whole host stalled, this thread too
            last = now
            st = self.status
            if st is not None and self.stall_distance_m is not None:
                self._check_unmonitored(st)

    def _check_unmonitored(self, st: GrblStatus) -> None:
        """Hold when the injector has moved `stall_distance_m` past the newest force sample.

        Runs every `UNMONITORED_CHECK_S` in its own thread: the position now is the
        last report's moved on at the commanded speed (an upper bound while the motors
        follow the command), less the check's period and `HOST_LATENCY_S` of travel so
        that the hold goes out before the limit.
        """
        sample_ns = self._last_sample_ns
        if sample_ns is None or self.fault is not None or not st.state.startswith(("Run", "Jog")):
            return
        assert self.stall_distance_m is not None  # (the loop checks only with a limit)
        v = abs(self.commanded_speed_m_s)
        now = self.clock.now_ns()
        positions = self._positions
        if not positions:
            return
        t_last, x_last = positions[-1]
        if sample_ns >= t_last:  # the sample is newer than the last report: at v since then
            moved = v * max(now - sample_ns, 0) * 1e-9
        else:  # the report before the sample, and what the rod did since (newest first)
            at_sample = positions[0][1]
            for t, x in reversed(positions):
                if t <= sample_ns:
                    at_sample = x
                    break
            moved = abs(x_last - at_sample) + v * max(now - t_last, 0) * 1e-9
        speedup = self.clock.speedup
        # At a clock speed-up (emulated devices only) a host's scheduling hiccup covers that
        # many more millimetres: the budget grows by 10x the speed-up (a watchdog, not a limit).
        budget = self.stall_distance_m * (10 * speedup if speedup > 1 else 1.0)
        margin = v * (UNMONITORED_CHECK_S + HOST_LATENCY_S) * speedup
        limit = max(budget - margin, 0.5 * budget)
        # Samples waiting unread, or this check itself woke late: the host stalled, not the
        # stream; its reader gets a few more checks (at most CATCH_UP_S) to catch up.
        host_stalled = time.monotonic() - self._host_late_real < CATCH_UP_S
        catching_up = self._deferred * UNMONITORED_CHECK_S < CATCH_UP_S
        if moved > limit and catching_up and (host_stalled or self._unread_force()):
            self._deferred += 1
            return
        self._deferred = 0
        if moved > limit:
            self.stall_trip = (moved, self.check_gaps_s[-1] if self.check_gaps_s else 0.0)
            self._on_fault(
                LinkLost(
                    f"load cell DAQ stream stalled: no force sample over the last "
                    f"{moved * 1e3:.1f} mm of injection (loadcell.stall_distance_m = "
                    f"{self.stall_distance_m:g})"
                )
            )

    def _unread_force(self) -> bool:
        """Bytes from the DAQ wait in the port (the reader thread has not run yet)."""
        try:
            return bool(self.loadcell.port.in_waiting)
        except (OSError, ValueError, TypeError, AttributeError):
            return False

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

    def _on_drop(self, frame: Frame, missing: int) -> None:
        self.record_fault(f"camera: {missing} frames dropped before this one", missing, frame.t_ns)

    def _on_top_frame(self, frame: Frame, jpeg: bytes) -> None:
        self.writer.frame(frame.t_ns, jpeg, frame.sequence, frame.device_t_ns, "top_frames")

    def _on_top_drop(self, frame: Frame, missing: int) -> None:
        text = f"top camera: {missing} frames dropped before this one"
        self.record_fault(text, missing, frame.t_ns)

    # -- checks ----------------------------------------------------------------------------
    def raise_fault(self) -> None:
        if self.fault is not None:
            raise self.fault
        for name, cam in (("camera", self.camera), ("top camera", self.top_camera)):
            if cam is not None and cam.error is not None:
                err = cam.error
                self._hold()
                raise RigError(f"{name} failed: {err}") from err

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
            lag = np.asarray(self.camera.grab_lag_ns, dtype=np.float64)
            if len(lag):  # how late the host grabbed frames (their stamps are the device's)
                out["camera_grab_lag_p50_ms"] = f"{np.percentile(lag, 50) * 1e-6:.4g}"
                out["camera_grab_lag_p99_ms"] = f"{np.percentile(lag, 99) * 1e-6:.4g}"
        if self.top_camera is not None:
            out["top_camera_frames"] = str(self.top_camera.drops.frames)
            out["top_camera_dropped"] = str(self.top_camera.drops.dropped)
        out["fault_events"] = str(self.fault_events)
        out |= {
            f"daq_{k}": str(v)
            for k, v in self.loadcell.stats().items()
            if k in ("frames", "crc_errors", "garbage_bytes", "dropped", "duplicates")
        }
        return out
