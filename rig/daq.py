"""The load-cell DAQ: the wire protocol's frame codec, the sample-clock fit, and the driver.

The protocol is specified in docs/daq-protocol.md (version 1): text commands
from the host (`V`, `S`, `X` + newline), a one-line version reply, then 11-byte
binary sample frames::

    A5 5A | type=01 | seq uint32 LE | counts int24 LE | CRC-8 (poly 0x07) over bytes 2..9

`FrameDecoder` turns arbitrary byte chunks into samples, resynchronising after
garbage and rejecting bad checksums; `SequenceTracker` finds dropped and
duplicated samples; `SampleClockFit` maps sequence numbers (the DAQ's sample
clock) to host time so that samples keep their true 1 ms spacing even when the
serial line delivers them in bursts; `DaqLoadCell` runs all of it in a reader
thread and hands each decoded batch to a callback (where the safety check runs).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import serial

from rig.clock import Clock
from rig.config import LoadCellCalibration
from rig.errors import DeviceError, LinkLost, RigError

PROTOCOL_VERSION = 1
COMMAND_MAX_BYTES = 15
"""A command line longer than this (before its newline) is ignored (docs/daq-protocol.md)."""
SYNC = b"\xa5\x5a"
FRAME_LEN = 11
TYPE_SAMPLE = 0x01
CRC8_POLY = 0x07
SMALL_READ_FRAMES = 8
"""Reads of fewer frames are decoded frame by frame (faster than numpy's set-up)."""


def _crc8_table() -> np.ndarray:
    table = np.zeros(256, dtype=np.uint8)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ CRC8_POLY) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table[i] = c
    return table


CRC8_TABLE = _crc8_table()


def crc8(data: bytes) -> int:
    """CRC-8/SMBUS: poly 0x07, init 0, no reflection, no final xor."""
    c = 0
    for b in data:
        c = int(CRC8_TABLE[c ^ b])
    return c


def encode_sample(seq: int, counts: int, *, frame_type: int = TYPE_SAMPLE) -> bytes:
    """One 11-byte sample frame (what a DAQ firmware sends)."""
    if not -(1 << 23) <= counts < (1 << 23):
        raise ValueError(f"counts = {counts}: allowed range [-8388608, 8388607] (int24)")
    body = bytes([frame_type]) + (seq & 0xFFFFFFFF).to_bytes(4, "little")
    body += (counts & 0xFFFFFF).to_bytes(3, "little")
    return SYNC + body + bytes([crc8(body)])


def _crc8_rows(rows: np.ndarray) -> np.ndarray:
    """CRC-8 of each row of an (n, m) uint8 array, vectorised over rows."""
    c = np.zeros(rows.shape[0], dtype=np.uint8)
    for j in range(rows.shape[1]):
        c = CRC8_TABLE[c ^ rows[:, j]]
    return c


@dataclass
class DecoderStats:
    frames: int = 0
    crc_errors: int = 0
    garbage_bytes: int = 0
    foreign_frames: int = 0


class FrameDecoder:
    """Bytes in, (seq, counts) out; skips garbage and frames whose CRC fails."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = DecoderStats()

    def feed(self, data: bytes) -> tuple[np.ndarray, np.ndarray]:
        """Decode what `data` completes. Returns seq (int64) and counts (int32) arrays."""
        self._buf += data
        buf = self._buf
        seqs: list[np.ndarray] = []
        counts: list[np.ndarray] = []
        while True:
            i = buf.find(SYNC)
            if i < 0:
                keep = 1 if buf[-1:] == SYNC[:1] else 0
                self.stats.garbage_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if i:
                self.stats.garbage_bytes += i
                del buf[:i]
            n = len(buf) // FRAME_LEN
            if n == 0:
                break
            if n < SMALL_READ_FRAMES:  # numpy's fixed cost dominates: one frame in Python
                if buf[10] != crc8(bytes(buf[2:10])):
                    self.stats.crc_errors += 1
                    del buf[:1]
                    continue
                if buf[2] == TYPE_SAMPLE:
                    seqs.append(np.array([int.from_bytes(buf[3:7], "little")], np.int64))
                    counts.append(
                        np.array([int.from_bytes(buf[7:10], "little", signed=True)], np.int32)
                    )
                    self.stats.frames += 1
                else:
                    self.stats.foreign_frames += 1
                del buf[:FRAME_LEN]
                continue
            rows = np.frombuffer(bytes(buf[: n * FRAME_LEN]), dtype=np.uint8).reshape(n, FRAME_LEN)
            ok = (rows[:, 0] == 0xA5) & (rows[:, 1] == 0x5A)
            ok &= _crc8_rows(rows[:, 2:10]) == rows[:, 10]
            k = n if ok.all() else int(np.argmin(ok))
            if k:
                good = rows[:k]
                sample = good[:, 2] == TYPE_SAMPLE
                self.stats.foreign_frames += int(k - sample.sum())
                good = good[sample]
                s = good[:, 3:7].astype(np.int64)
                seqs.append(s[:, 0] | s[:, 1] << 8 | s[:, 2] << 16 | s[:, 3] << 24)
                c = good[:, 7:10].astype(np.int32)
                c = c[:, 0] | c[:, 1] << 8 | c[:, 2] << 16
                counts.append(np.where(c & 0x800000, c - 0x1000000, c).astype(np.int32))
                self.stats.frames += len(good)
                del buf[: k * FRAME_LEN]
            if k < n:
                # A sync pattern heads a frame that fails: count it, step past the sync.
                self.stats.crc_errors += 1
                del buf[:1]
        if not seqs:
            return np.zeros(0, np.int64), np.zeros(0, np.int32)
        return np.concatenate(seqs), np.concatenate(counts)


@dataclass
class SequenceStats:
    dropped: int = 0
    duplicates: int = 0
    gaps: list[tuple[int, int]] = field(default_factory=list)  # (first missing seq, count)


class SequenceTracker:
    """Finds dropped (gaps in seq) and duplicated (seq not increasing) samples."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.stats = SequenceStats()

    def accept(self, seq: np.ndarray) -> np.ndarray:
        """Mask of the samples to keep (new, increasing sequence numbers)."""
        keep = np.zeros(len(seq), dtype=bool)
        started = self.last is not None
        last = -1 if self.last is None else self.last
        for i, s in enumerate(seq.tolist()):
            if started and s <= last:
                self.stats.duplicates += 1
                continue
            if started and s > last + 1:
                self.stats.dropped += s - last - 1
                if len(self.stats.gaps) < 1000:
                    self.stats.gaps.append((last + 1, s - last - 1))
            keep[i] = True
            last, started = s, True
        if keep.any():
            self.last = last
        return keep


class SampleClockFit:
    """Maps the DAQ's sample clock (sequence numbers) to host time, running.

    Each read gives one point (last sequence number, arrival time). Arrival is
    the true sample time plus a latency >= 0 that bursts make large, so the
    period comes from a line through the window's lower envelope (the
    least-delayed point of each of 16 slices) and the offset from the window's lower envelope (the
    least-delayed arrival): t(seq) = offset + period * seq. Until the window
    spans `min_span_s`, the nominal period is used. The window keeps one point
    per `bucket` samples (the least delayed), so 4096 points span 41 s at 1 kHz.
    """

    def __init__(
        self, nominal_rate_hz: float, window: int = 4096, min_span_s: float = 1.0, bucket: int = 10
    ) -> None:
        self.nominal_period_ns = 1e9 / nominal_rate_hz
        self.period_ns = self.nominal_period_ns
        self.min_span = min_span_s * nominal_rate_hz
        self._seq: collections.deque[int] = collections.deque(maxlen=window)
        self._t: collections.deque[int] = collections.deque(maxlen=window)
        self._seq0: int | None = None
        self._t0 = 0
        self.offset_ns = 0.0  # relative to _t0, at seq = _seq0
        self._last_stamp = -(1 << 62)
        self.latency_ns: collections.deque[float] = collections.deque(maxlen=100_000)
        self._updates = 0
        self.bucket = bucket
        self._offset_window = np.inf

    def update(self, last_seq: int, arrival_ns: int) -> None:
        if self._seq0 is None:
            self._seq0, self._t0 = last_seq, arrival_ns
        s_new, t_new = last_seq - self._seq0, arrival_ns - self._t0
        # Keep one point per `bucket` samples: the least delayed (a long window, cheaply).
        if self._seq and s_new - self._seq[-1] < self.bucket and len(self._seq) > 1:
            if t_new - self.nominal_period_ns * s_new < (
                self._t[-1] - self.nominal_period_ns * self._seq[-1]
            ):
                self._seq[-1], self._t[-1] = s_new, t_new
        else:
            self._seq.append(s_new)
            self._t.append(t_new)
            self._updates += 1
            s = np.fromiter(self._seq, dtype=np.float64, count=len(self._seq))
            t = np.fromiter(self._t, dtype=np.float64, count=len(self._t))
            span = s[-1] - s[0]
            if span >= self.min_span and (self._updates % 8 == 0 or span < 2 * self.min_span):
                self._fit_period(s, t)
            self._offset_window = float((t[:-1] - self.period_ns * s[:-1]).min(initial=np.inf))
        self.offset_ns = min(self._offset_window, t_new - self.period_ns * s_new)
        self.latency_ns.append(t_new - self.offset_ns - self.period_ns * s_new)

    def _fit_period(self, s: np.ndarray, t: np.ndarray, bins: int = 16) -> None:
        """Slope of the lower envelope: the least-delayed point of each of `bins` slices."""
        n = len(s) // bins * bins
        if n < 2 * bins:
            return
        s_b, t_b = s[-n:].reshape(bins, -1), t[-n:].reshape(bins, -1)
        pick = np.argmin(t_b - self.nominal_period_ns * s_b, axis=1)
        rows = np.arange(bins)
        sm, tm = s_b[rows, pick], t_b[rows, pick]
        slope = float(np.polyfit(sm, tm, 1)[0])
        # A crystal is within a few hundred ppm: reject a slope a stall has bent.
        if abs(slope / self.nominal_period_ns - 1) < 0.01:
            self.period_ns = slope

    def stamp(self, seq: np.ndarray) -> np.ndarray:
        """Host time (int64 ns) of each sample; monotonic increasing."""
        assert self._seq0 is not None, "update() before stamp()"
        rel = (seq - self._seq0).astype(np.float64)
        t = (self._t0 + self.offset_ns + self.period_ns * rel).astype(np.int64)
        # Keep stamps increasing even when the envelope moves back a little.
        floor = self._last_stamp + 1 + np.arange(len(t), dtype=np.int64)
        t = np.maximum(t, floor)
        if len(t):
            self._last_stamp = int(t[-1])
        return t

    def report(self) -> dict[str, float]:
        """The achieved synchronisation: rate error and arrival latency beyond the fit."""
        lat = np.asarray(self.latency_ns, dtype=np.float64)
        out = {
            "period_ns": self.period_ns,
            "rate_error_ppm": (self.nominal_period_ns / self.period_ns - 1) * 1e6,
        }
        if len(lat):
            out |= {
                "latency_p50_ms": float(np.percentile(lat, 50)) * 1e-6,
                "latency_p99_ms": float(np.percentile(lat, 99)) * 1e-6,
                "latency_max_ms": float(lat.max()) * 1e-6,
            }
        return out


@dataclass(frozen=True)
class DaqInfo:
    """What the DAQ said in the version handshake."""

    protocol: int
    firmware: str
    rate_hz: float
    bits: int
    device_id: str
    line: str
    build: str = "?"  # `build=`: the firmware's build (e.g. its git commit), when it says


@dataclass(frozen=True)
class ForceBatch:
    """Samples decoded from one read: host-time stamps, sequence numbers, counts, newtons.

    `force_n` is calibrated and tared (the injection force P, compressive > 0) by
    `tare_n`, the tare in force when the batch was decoded. `arrival_ns` is when the
    bytes that completed the batch reached the host.
    """

    t_ns: np.ndarray
    seq: np.ndarray
    counts: np.ndarray
    force_n: np.ndarray
    arrival_ns: int
    tare_n: float = 0.0

    @property
    def raw_n(self) -> np.ndarray:
        """Calibrated force before the tare (the slack loop's tension included)."""
        return self.force_n + self.tare_n

    def retared(self, tare_n: float) -> ForceBatch:
        """The same samples tared by `tare_n`: a batch decoded on the reader thread just
        before a new tare was set is recorded with the new one, like every later batch."""
        if tare_n == self.tare_n:
            return self
        return dataclasses.replace(self, force_n=self.raw_n - tare_n, tare_n=tare_n)


def parse_version_line(line: str) -> DaqInfo:
    """`LCDAQ <protocol> fw=<firmware> rate_hz=<rate> bits=<bits> id=<id>`."""
    parts = line.strip().split()
    if len(parts) < 2 or parts[0] != "LCDAQ":
        raise DeviceError(f"load cell DAQ: unexpected handshake reply {line.strip()!r}")
    try:
        protocol = int(parts[1])
    except ValueError:
        raise DeviceError(f"load cell DAQ: bad protocol version in {line.strip()!r}") from None
    if protocol != PROTOCOL_VERSION:
        raise DeviceError(
            f"load cell DAQ speaks protocol {protocol}; this software speaks {PROTOCOL_VERSION}"
        )
    kv = dict(p.split("=", 1) for p in parts[2:] if "=" in p)
    try:
        return DaqInfo(
            protocol=protocol,
            firmware=kv.get("fw", "?"),
            rate_hz=float(kv["rate_hz"]),
            bits=int(kv.get("bits", "24")),
            device_id=kv.get("id", "?"),
            line=line.strip(),
            build=kv.get("build", "?"),
        )
    except (KeyError, ValueError):
        raise DeviceError(f"load cell DAQ: handshake lacks rate_hz: {line.strip()!r}") from None


class DaqLoadCell:
    """Driver of the load-cell DAQ over an open serial port (pymeasure-style transport).

    `start(on_batch, on_error)` starts a reader thread; `on_batch(ForceBatch)` runs
    in that thread for every decoded read, so checks placed there (the force
    limit) act within one read of a sample's arrival. Any link failure (EOF,
    an unplugged port, a stream silent for `stall_timeout_s`) calls
    `on_error(LinkLost)` once and ends the thread.
    """

    def __init__(
        self,
        port: serial.SerialBase,
        clock: Clock,
        calibration: LoadCellCalibration,
        *,
        rate_hz: float = 1000.0,
        stall_timeout_s: float = 0.5,
    ) -> None:
        self.port = port
        self.clock = clock
        self.calibration = calibration
        self.rate_hz = rate_hz
        self.stall_timeout_s = stall_timeout_s
        self.tare_n = 0.0
        self.info: DaqInfo | None = None
        self.decoder = FrameDecoder()
        self.sequence = SequenceTracker()
        self.fit = SampleClockFit(rate_hz)
        self.error: RigError | None = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()

    # -- commands ------------------------------------------------------------------
    def _command(self, letter: str) -> None:
        try:
            self.port.write(letter.encode("ascii") + b"\n")
            self.port.flush()
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"load cell DAQ link lost while sending {letter!r}: {exc}") from None

    def handshake(self, timeout_s: float = 1.0, attempts: int = 3) -> DaqInfo:
        """Stop any stream, ask for the version line, check protocol and rate."""
        for _ in range(attempts):
            self._command("X")
            time.sleep(0.02)
            self.port.reset_input_buffer()
            self._command("V")
            line = self._readline(timeout_s)
            if line.startswith("LCDAQ"):
                info = parse_version_line(line)
                if abs(info.rate_hz - self.rate_hz) > 1e-6 * self.rate_hz:
                    raise DeviceError(
                        f"load cell DAQ streams at {info.rate_hz:g} Hz; "
                        f"loadcell.rate_hz = {self.rate_hz:g}"
                    )
                self.info = info
                return info
        raise DeviceError(
            f"load cell DAQ on {getattr(self.port, 'port', '?')}: no handshake reply "
            f"(expected 'LCDAQ {PROTOCOL_VERSION} ...'; is it the DAQ, at the right baud?)"
        )

    def _readline(self, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        buf = bytearray()
        while time.monotonic() < deadline:
            try:
                chunk = self.port.read(self.port.in_waiting or 1)
            except (serial.SerialException, OSError) as exc:
                raise LinkLost(f"load cell DAQ link lost during handshake: {exc}") from None
            buf += chunk
            if b"\n" in buf:
                return buf.split(b"\n", 1)[0].decode("ascii", "replace").strip()
        return buf.decode("ascii", "replace").strip()

    # -- streaming -----------------------------------------------------------------
    def start(
        self,
        on_batch: Callable[[ForceBatch], None],
        on_error: Callable[[RigError], None] | None = None,
    ) -> None:
        """Start streaming; the device restarts its sequence at 0."""
        if self.info is None:
            self.handshake()
        self.decoder = FrameDecoder()
        self.sequence = SequenceTracker()
        self.fit = SampleClockFit(self.rate_hz)
        self.port.timeout = 0.02
        self._running.set()
        self._command("S")
        self._thread = threading.Thread(
            target=self._read_loop, args=(on_batch, on_error), name="daq-reader", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        """Stop the reader thread and ask the device to stop streaming."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self.error is None:
            with contextlib.suppress(LinkLost):
                self._command("X")

    def close(self) -> None:
        self.stop()
        with contextlib.suppress(serial.SerialException, OSError):
            self.port.close()

    def _fail(self, exc: RigError, on_error: Callable[[RigError], None] | None) -> None:
        self.error = exc
        self._running.clear()
        if on_error is not None:
            on_error(exc)

    def _read_loop(
        self, on_batch: Callable[[ForceBatch], None], on_error: Callable[[RigError], None] | None
    ) -> None:
        last_frame_ns, last_frame_real = self.clock.now_ns(), time.monotonic()
        stall_ns = int(self.stall_timeout_s * 1e9)
        while self._running.is_set():
            try:
                data = self.port.read(max(1, self.port.in_waiting))
            except (serial.SerialException, OSError, TypeError) as exc:
                # pyserial raises SerialException on EOF (the other end closed).
                if self._running.is_set():
                    self._fail(LinkLost(f"load cell DAQ link lost: {exc}"), on_error)
                return
            now = self.clock.now_ns()
            seq, counts = self.decoder.feed(data) if data else (None, None)
            if seq is None or len(seq) == 0:
                # Silence (or only garbage) for the stall timeout, in rig time and in
                # real time (a fast test clock must not turn a scheduling hiccup into
                # a lost link).
                silent_ns = now - last_frame_ns
                if (
                    silent_ns > stall_ns
                    and time.monotonic() - last_frame_real > self.stall_timeout_s
                ):
                    what = "no data" if not data else "no valid frame"
                    self._fail(
                        LinkLost(
                            f"load cell DAQ stream stalled: {what} for {silent_ns * 1e-9:.3f} s "
                            f"(loadcell.stall_timeout_s = {self.stall_timeout_s:g})"
                        ),
                        on_error,
                    )
                    return
                continue
            assert counts is not None
            last_frame_ns, last_frame_real = now, time.monotonic()
            keep = self.sequence.accept(seq)
            if not keep.all():
                seq, counts = seq[keep], counts[keep]
                if len(seq) == 0:
                    continue
            self.fit.update(int(seq[-1]), now)
            tare_n = self.tare_n
            batch = ForceBatch(
                t_ns=self.fit.stamp(seq),
                seq=seq,
                counts=counts,
                force_n=self.calibration.to_newtons(counts) - tare_n,
                arrival_ns=now,
                tare_n=tare_n,
            )
            try:
                on_batch(batch)
            except RigError as exc:
                self._fail(exc, on_error)
                return

    def stats(self) -> dict[str, float]:
        d, s = self.decoder.stats, self.sequence.stats
        return {
            "frames": d.frames,
            "crc_errors": d.crc_errors,
            "garbage_bytes": d.garbage_bytes,
            "dropped": s.dropped,
            "duplicates": s.duplicates,
            **self.fit.report(),
        }
