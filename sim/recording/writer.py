"""RecordingWriter: records a run without ever blocking the acquisition threads.

Callers enqueue raw values (copies of their arrays); one writer thread encodes
them as protobuf, re-batches load-cell samples (at most
channels.FORCE_BATCH_MAX_SAMPLES per message) and writes MCAP chunks. Every
`flush_interval_s` (0.1 s, at most 0.25 s) it closes the chunk in progress and
flushes (and fsyncs) the file, so a crash loses at most that much. The file is
`PATH.part` until `close()`, which writes the summary and renames it to PATH.

    with RecordingWriter("run.mcap", metadata={"run": {"source": "rig"}}) as w:
        w.force(t_ns, seq, counts, force_n)
        w.frame(t_ns, jpeg, sequence)
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from sim.errors import RecordingError
from sim.recording import channels as ch
from sim.recording.files import Overwrite, claim, part_path, publish
from sim.recording.proto import lockup_v1_pb2 as pb

MAX_FLUSH_INTERVAL_S = 0.25
POLL_INTERVAL_S = 0.01
"""The writer thread drains the queue this often."""
FORCE_BATCH_MAX_AGE_S = 0.05
"""Held force samples are written at the latest this long after the first arrived."""
GROUP_BYTES_LIMIT = 8 << 20
"""Held messages are written early once they exceed this many bytes."""


def _software_version() -> str:
    from sim import __version__

    return f"lockup-twin {__version__}"


class RecordingWriter:
    """Write one recording. Thread-safe; every recording method only enqueues.

    metadata: MCAP metadata records {name: {key: value}}; "run" gets defaults for
        format, software_version, wall_time_offset_ns (time.time_ns() -
        time.monotonic_ns(), right when t_ns comes from time.monotonic_ns) and source.
    attachments: {name: bytes}, e.g. {"case.toml": ...}.
    overwrite: "refuse" (RecordingError if PATH exists) or "rename" (PATH-1.mcap,
        ...; the name taken is `self.path`).
    max_backlog_bytes: if the queue holds more, new frames are dropped (and
        counted in `frames_dropped`) rather than growing memory without bound;
        force samples and everything else are never dropped.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        attachments: Mapping[str, bytes] | None = None,
        overwrite: Overwrite = "refuse",
        *,
        flush_interval_s: float = 0.1,
        fsync: bool = True,
        compression: str = "zstd",
        max_backlog_bytes: int = 512 << 20,
    ) -> None:
        if not 0 < flush_interval_s <= MAX_FLUSH_INTERVAL_S:
            raise RecordingError(
                f"flush_interval_s = {flush_interval_s!r}: allowed range (0, {MAX_FLUSH_INTERVAL_S}]"
            )
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }
        if compression not in comp:
            raise RecordingError(f"compression = {compression!r}: allowed values {', '.join(comp)}")
        self.path: Path
        self.path, self._file = claim(path, overwrite)
        self.part_path = part_path(self.path)
        self._flush_interval_s = flush_interval_s
        self._fsync = fsync
        self._max_backlog_bytes = max_backlog_bytes
        self._backlog_bytes = 0
        self._backlog_lock = threading.Lock()
        self.frames_dropped = 0
        # (kind, payload, bytes held): "force", "frame", ..., "flush", "close"
        self._queue: queue.SimpleQueue[tuple[str, Any, int]] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._closed = False
        self._lock = threading.Lock()
        self.message_counts: dict[str, int] = {c.key: 0 for c in ch.CHANNELS}
        self.samples_written = 0

        self._mcap = McapWriter(
            self._file, compression=comp[compression], enable_crcs=True, enable_data_crcs=True
        )
        self._mcap.start(profile=ch.PROFILE, library=_software_version())
        self._channel_ids: dict[str, int] = {}
        self._groups: dict[str, list[tuple[int, int, bytes, int, int]]] = {}
        self._grouped_bytes = 0
        for spec in ch.CHANNELS:
            schema_id = self._mcap.register_schema(
                spec.schema_name, spec.schema_encoding, spec.schema_data
            )
            self._channel_ids[spec.key] = self._mcap.register_channel(
                spec.topic, spec.message_encoding, schema_id
            )
        meta = {k: dict(v) for k, v in (metadata or {}).items()}
        run = meta.setdefault(ch.METADATA_RUN, {})
        run.setdefault("format", ch.FORMAT)
        run.setdefault("software_version", _software_version())
        run.setdefault("wall_time_offset_ns", str(time.time_ns() - time.monotonic_ns()))
        run.setdefault("clock", "monotonic, integer ns")
        run.setdefault("source", "unknown")
        for name, data in meta.items():
            self._add_metadata(name, data)
        for name, blob in (attachments or {}).items():
            self._add_attachment(name, blob, None)
        self._sync()

        self._pending: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._pending_n = 0
        self._pending_since = 0.0
        self._thread = threading.Thread(target=self._run, name="recording-writer", daemon=True)
        self._thread.start()

    # -- the acquisition side: validate, copy, enqueue ---------------------------------
    def force(self, t_ns: Any, seq: Any, counts: Any, force_n: Any) -> None:
        """A batch of load-cell samples (any length, also 1)."""
        try:
            arrays: tuple[np.ndarray, ...] = (
                np.array(t_ns, dtype=np.int64, ndmin=1),
                np.array(seq, dtype=np.uint32, ndmin=1),
                np.array(counts, dtype=np.int32, ndmin=1),
                np.array(force_n, dtype=np.float64, ndmin=1),
            )
        except (TypeError, ValueError, OverflowError) as exc:
            raise RecordingError(f"force: not arrays of numbers ({exc})") from None
        n = arrays[0].size
        for name, a in zip(("seq", "counts", "force_n"), arrays[1:]):
            if a.shape != (n,):
                raise RecordingError(f"force: {name} has shape {a.shape}, t_ns has ({n},)")
        self._put("force", arrays, 0)

    def injector(
        self,
        t_ns: int,
        commanded_speed_m_s: float,
        slave_position_m: float,
        master_position_m: float,
        state: str,
        injected_length_m: float | None = None,
    ) -> None:
        """An injector status report; injected length defaults to the master's position."""
        try:
            msg = self._injector_message(
                t_ns, commanded_speed_m_s, slave_position_m, master_position_m, state,
                injected_length_m,
            )  # fmt: skip
        except (TypeError, ValueError, OverflowError) as exc:
            raise RecordingError(f"injector: not a valid status report ({exc})") from None
        self._put("injector", msg, 0)

    @staticmethod
    def _injector_message(
        t_ns: int,
        commanded_speed_m_s: float,
        slave_position_m: float,
        master_position_m: float,
        state: str,
        injected_length_m: float | None,
    ) -> Any:
        return pb.InjectorState(
            t_ns=int(t_ns),
            commanded_speed_m_s=float(commanded_speed_m_s),
            slave_position_m=float(slave_position_m),
            master_position_m=float(master_position_m),
            state=str(state),
            injected_length_m=float(
                master_position_m if injected_length_m is None else injected_length_m
            ),
        )

    def frame(
        self,
        t_ns: int,
        jpeg: bytes,
        sequence: int,
        device_t_ns: int | None = None,
        channel: str = "frames",
    ) -> None:
        """A JPEG camera frame that reached the host at t_ns; `channel` is one of
        `channels.FRAME_CHANNELS` ("frames": the camera, "top_frames": the top camera)."""
        if channel not in ch.FRAME_CHANNELS:
            raise RecordingError(
                f"frame channel {channel!r}: allowed values {', '.join(ch.FRAME_CHANNELS)}"
            )
        data = bytes(jpeg)
        if self._backlog_bytes + len(data) > self._max_backlog_bytes:
            self.frames_dropped += 1
            return
        self._put("frame", (int(t_ns), data, int(sequence), device_t_ns, channel), len(data))

    def rod(self, t_ns: int, centreline_m: Any, contact: Any, injected_length_m: float) -> None:
        """The rod's centreline (3, k) and per-node wall contact (k,)."""
        xyz = np.array(centreline_m, dtype=np.float64)
        touch = np.array(contact, dtype=bool)
        if xyz.ndim != 2 or xyz.shape[0] != 3:
            raise RecordingError(f"rod: centreline_m has shape {xyz.shape}, expected (3, k)")
        if touch.shape != (xyz.shape[1],):
            raise RecordingError(
                f"rod: contact has shape {touch.shape}, expected ({xyz.shape[1]},)"
            )
        self._put("rod", (int(t_ns), xyz, touch, float(injected_length_m)), xyz.nbytes)

    def event(
        self, t_ns: int, kind: str, text: str = "", value: float = math.nan, run: int = 0
    ) -> None:
        """An event; kind is one of channels.EVENT_KINDS."""
        if kind not in ch.EVENT_KINDS:
            raise RecordingError(f"event kind {kind!r}: allowed values {', '.join(ch.EVENT_KINDS)}")
        try:
            msg = pb.Event(
                t_ns=int(t_ns), kind=kind, text=str(text), value=float(value), run=int(run)
            )
        except (TypeError, ValueError, OverflowError) as exc:
            raise RecordingError(f"event: not a valid event ({exc})") from None
        self._put("event", msg, 0)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Another metadata record (e.g. "calibration" after the tare)."""
        self._put("metadata", (str(name), {str(k): str(v) for k, v in data.items()}), 0)

    def attach(self, name: str, data: bytes, media_type: str | None = None) -> None:
        """Another attachment (a config file, a calibration report, ...)."""
        self._put("attachment", (str(name), bytes(data), media_type), len(data))

    def flush(self, timeout_s: float = 10.0) -> None:
        """Wait until everything enqueued so far is on disk (tests, checkpoints)."""
        done = threading.Event()
        self._put("flush", done, 0)
        if not done.wait(timeout_s):
            raise RecordingError(f"{self.part_path}: writer did not flush within {timeout_s} s")
        self._check()

    @property
    def backlog_bytes(self) -> int:
        """Bytes of frames and shapes waiting in the queue."""
        return self._backlog_bytes

    def close(self) -> Path:
        """Write everything queued, the summary and footer; rename PATH.part to PATH."""
        self._finish(None)
        return self.path

    def abort(self, reason: str) -> Path:
        """End a recording that did not finish (interrupted, or the run failed): write
        everything queued, an "interrupted" metadata record saying why, the summary
        and footer, and leave it as PATH.part (never published under PATH). The file
        is readable; `lockup recover PATH.part` gives it its final name."""
        self._finish(reason)
        return self.part_path

    def _finish(self, interrupted: str | None) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        if self.frames_dropped:
            dropped = {"frames_dropped": str(self.frames_dropped)}
            self._queue.put(("metadata", ("writer", dropped), 0))
        if interrupted is not None:
            record = {
                "reason": interrupted,
                "complete": "false",
                "wall_time_ns": str(time.time_ns()),
                "note": "the recording ends where it was interrupted; any run metadata "
                "describes what was planned or computed, not what was written",
            }
            self._queue.put(("metadata", (ch.METADATA_INTERRUPTED, record), 0))
        self._queue.put(("close", None, 0))
        self._thread.join()
        if self._error is not None:
            self._file.close()
            raise RecordingError(
                f"{self.part_path}: writing failed ({self._error}); "
                f"run `lockup recover {self.part_path}`"
            )
        self._mcap.finish()
        self._sync()
        self._file.close()
        if interrupted is None:
            publish(self.part_path, self.path)

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
            return
        what = "interrupted" if issubclass(exc_type, KeyboardInterrupt) else "failed"
        detail = str(exc).splitlines()[0] if str(exc) else exc_type.__name__
        with contextlib.suppress(Exception):  # the original error is what the caller sees
            self.abort(f"{what}: {detail}")

    # -- internals ----------------------------------------------------------------
    def _check(self) -> None:
        if self._error is not None:
            raise RecordingError(
                f"{self.part_path}: the writer thread failed ({self._error}); "
                f"run `lockup recover {self.part_path}`"
            )

    def _put(self, kind: str, payload: Any, nbytes: int) -> None:
        if self._closed:
            raise RecordingError(f"{self.path}: recording is closed")
        self._check()
        if nbytes:
            with self._backlog_lock:
                self._backlog_bytes += nbytes
        self._queue.put((kind, payload, nbytes))

    def _sync(self) -> None:
        self._write_groups()
        self._mcap.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    def _add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._mcap.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def _add_attachment(self, name: str, data: bytes, media: str | None) -> None:
        t = time.time_ns()
        self._mcap.add_attachment(t, t, name, media or ch.media_type(name), bytes(data))

    def _write(self, key: str, log_time: int, data: bytes, publish_time: int, seq: int) -> None:
        group = self._groups.setdefault(ch.BY_KEY[key].chunk_group, [])
        group.append((self._channel_ids[key], log_time, data, publish_time, seq))
        self._grouped_bytes += len(data)
        self.message_counts[key] += 1
        if self._grouped_bytes > GROUP_BYTES_LIMIT:
            self._write_groups()

    def _write_groups(self) -> None:
        """Write the held messages, each chunk group in chunks of its own, so that a
        reader of the force never decompresses frames."""
        for messages in self._groups.values():
            if messages:
                for m in messages:
                    self._mcap.add_message(*m)
                self._mcap.flush()  # closes the chunk
        self._groups = {}
        self._grouped_bytes = 0

    def _run(self) -> None:
        # Poll every POLL_INTERVAL_S and drain the queue, rather than wake per item:
        # at 1 kHz a wake-up per sample costs more than the encoding.
        next_flush = time.monotonic() + self._flush_interval_s
        try:
            while True:
                closing = False
                # drain, but flush at least every interval even under a flood
                drain_until = max(next_flush, time.monotonic() + POLL_INTERVAL_S)
                while time.monotonic() < drain_until:
                    try:
                        kind, payload, nbytes = self._queue.get_nowait()
                    except queue.Empty:
                        break
                    if nbytes:
                        with self._backlog_lock:
                            self._backlog_bytes -= nbytes
                    if kind == "close":
                        closing = True
                        break
                    self._handle(kind, payload)
                if closing:
                    self._emit_force(final=True)
                    self._write_groups()
                    return
                now = time.monotonic()
                if self._pending_n and now - self._pending_since >= FORCE_BATCH_MAX_AGE_S:
                    self._emit_force(final=True)
                if now >= next_flush:
                    self._emit_force(final=True)
                    self._sync()
                    next_flush = now + self._flush_interval_s
                time.sleep(max(0.0, min(POLL_INTERVAL_S, next_flush - time.monotonic())))
        except BaseException as exc:  # reported by _check() and close()
            self._error = exc

    def _handle(self, kind: str, payload: Any) -> None:
        if kind == "force":
            if not self._pending_n:
                self._pending_since = time.monotonic()
            self._pending.append(payload)
            self._pending_n += payload[0].size
            if self._pending_n >= ch.FORCE_BATCH_MAX_SAMPLES:
                self._emit_force(final=False)
        elif kind == "frame":
            t_ns, data, sequence, device_t_ns, channel = payload
            msg = CompressedImage(data=data, format="jpeg")
            msg.timestamp.FromNanoseconds(t_ns)
            publish_time = t_ns if device_t_ns is None else int(device_t_ns)
            self._write(channel, t_ns, msg.SerializeToString(), publish_time, sequence)
        elif kind == "rod":
            t_ns, xyz, touch, length = payload
            msg = pb.RodShape(
                t_ns=t_ns,
                injected_length_m=length,
                x_m=xyz[0].tolist(),
                y_m=xyz[1].tolist(),
                z_m=xyz[2].tolist(),
                contact=touch.tolist(),
            )
            self._write("rod", t_ns, msg.SerializeToString(), t_ns, self.message_counts["rod"])
        elif kind in ("injector", "event"):
            key = kind if kind == "injector" else "events"
            self._write(
                key,
                payload.t_ns,
                payload.SerializeToString(),
                payload.t_ns,
                self.message_counts[key],
            )
        elif kind == "metadata":
            self._add_metadata(*payload)
        elif kind == "attachment":
            self._add_attachment(*payload)
        elif kind == "flush":
            self._emit_force(final=True)
            self._sync()
            payload.set()

    def _emit_force(self, *, final: bool) -> None:
        """Write pending samples as ForceBatch messages; keep a short tail unless final."""
        if not self._pending_n:
            return
        parts = self._pending
        t, seq, counts, force = (
            np.concatenate([p[i] for p in parts]) if len(parts) > 1 else parts[0][i]
            for i in range(4)
        )
        n, i = t.size, 0
        while i < n:
            j = min(i + ch.FORCE_BATCH_MAX_SAMPLES, n)
            j = min(j, max(i + 1, int(np.searchsorted(t, t[i] + ch.FORCE_BATCH_MAX_SPAN_NS))))
            if j == n and not final and j - i < ch.FORCE_BATCH_MAX_SAMPLES:
                break
            msg = pb.ForceBatch(
                t_ns=t[i:j].tolist(),
                seq=seq[i:j].tolist(),
                counts=counts[i:j].tolist(),
                force_n=force[i:j].tolist(),
            )
            t0 = int(t[i])
            self._write("force", t0, msg.SerializeToString(), t0, self.message_counts["force"])
            self.samples_written += j - i
            i = j
        if i < n:
            self._pending = [(t[i:], seq[i:], counts[i:], force[i:])]
            self._pending_n = n - i
        else:
            self._pending = []
            self._pending_n = 0
