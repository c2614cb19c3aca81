"""RecordingReader: a finished recording as numpy time series and iterators.

    with RecordingReader("run.mcap") as r:
        f = r.force()                      # ForceSeries of numpy arrays
        l = r.injected_length_at(f.t_ns)   # injected length at the force samples
        for frame in r.frames(t0_ns, t1_ns):
            ...

Time ranges are half-open, [t0_ns, t1_ns), on the recording's clock. A file that
is not a readable lockup recording raises a one-line RecordingError (with the
hint to run `lockup recover` when it looks cut short).
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Channel, Message
from mcap.stream_reader import MAGIC_SIZE

from sim.errors import RecordingError
from sim.recording import channels as ch
from sim.recording.records import Event, ForceSeries, Frame, InjectorSeries, RodSnapshot

MCAP_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_OPCODE = 0x02
_DATA_END_OPCODE = 0x0F
FOOTER_RECORD_SIZE = 1 + 8 + 8 + 8 + 4
"""opcode, length, summary_start, summary_offset_start, summary_crc."""
DATA_END_RECORD_SIZE = 1 + 8 + 4


@dataclass(frozen=True)
class FooterInfo:
    """The footer of an MCAP file and what its CRCs say."""

    summary_start: int
    summary_offset_start: int
    summary_crc: int
    """0: the writer did not compute it."""


def read_footer(fh: Any, size: int, *, check_summary: bool = True) -> FooterInfo | str:
    """The footer of an MCAP file, with its end magic and the summary CRC checked;
    or the reason it is unusable ("truncated...", "corrupt...")."""
    if size < 2 * len(MCAP_MAGIC) + FOOTER_RECORD_SIZE:
        return "truncated or unfinished recording (shorter than an MCAP header and footer)"
    fh.seek(size - len(MCAP_MAGIC))
    if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        return "truncated or unfinished recording (no MCAP magic at the end)"
    footer_at = size - len(MCAP_MAGIC) - FOOTER_RECORD_SIZE
    fh.seek(footer_at)
    raw = fh.read(FOOTER_RECORD_SIZE)
    opcode, length, start, offset_start, crc = struct.unpack("<BQQQI", raw)
    if opcode != _FOOTER_OPCODE or length != FOOTER_RECORD_SIZE - 9:
        return "corrupt footer record"
    if start > footer_at or offset_start > footer_at or (start and start < len(MCAP_MAGIC)):
        return f"corrupt footer (summary offset {start} outside the file)"
    if start and crc and check_summary:
        fh.seek(start)
        actual = zlib.crc32(fh.read(footer_at + 1 + 8 + 8 + 8 - start))
        if actual != crc:
            return f"corrupt summary (CRC {actual:#010x}, the footer says {crc:#010x})"
    return FooterInfo(start, offset_start, crc)


def data_section_crc(fh: Any, footer: FooterInfo) -> tuple[int, int] | None:
    """(stored, computed) CRC of the data section (None: not recorded or no summary)."""
    if not footer.summary_start:
        return None
    at = footer.summary_start - DATA_END_RECORD_SIZE
    fh.seek(at)
    raw = fh.read(DATA_END_RECORD_SIZE)
    if len(raw) != DATA_END_RECORD_SIZE:
        return None
    opcode, length, stored = struct.unpack("<BQI", raw)
    if opcode != _DATA_END_OPCODE or length != 4:
        return (-1, 0)  # the summary does not follow a DataEnd record: damaged
    if stored == 0:
        return None
    fh.seek(0)
    crc, left = 0, at
    while left > 0:
        block = fh.read(min(left, 1 << 22))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        left -= len(block)
    return stored, crc


@dataclass(frozen=True)
class ChannelInfo:
    """A channel as the file's summary describes it."""

    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    message_count: int
    spec: ch.ChannelSpec | None
    """The lockup channel it is, or None for a channel this format does not define."""


def _recover_hint(path: Path) -> str:
    return f"run `lockup recover {path}` to rewrite its complete messages into a valid file"


class RecordingReader:
    """Read a lockup recording (MCAP). Use as a context manager, or call close()."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self._file = open(self.path, "rb")  # noqa: SIM115 - closed by close()
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot open ({exc.strerror})") from None
        try:
            self._open()
        except BaseException:
            self._file.close()
            raise

    def _open(self) -> None:
        size = os.fstat(self._file.fileno()).st_size
        if size == 0:
            raise RecordingError(f"{self.path}: empty file (0 bytes), not a recording")
        head = self._file.read(MAGIC_SIZE)
        if head != MCAP_MAGIC:
            raise RecordingError(f"{self.path}: not an MCAP file (wrong magic bytes)")
        footer = read_footer(self._file, size)
        if isinstance(footer, str):
            raise RecordingError(f"{self.path}: {footer}; " + _recover_hint(self.path))
        self._footer = footer
        self._file.seek(0)
        try:
            self._mcap = SeekingReader(self._file, validate_crcs=True)
            summary = self._mcap.get_summary()
        except Exception:
            summary = None
        if summary is None or summary.statistics is None:
            raise RecordingError(
                f"{self.path}: truncated or unfinished recording (no valid MCAP summary); "
                + _recover_hint(self.path)
            )
        self._summary = summary
        counts = summary.statistics.channel_message_counts
        infos: dict[str, ChannelInfo] = {}
        self._channel_ids: dict[str, int] = {}
        for cid, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            info = ChannelInfo(
                topic=channel.topic,
                schema_name=schema.name if schema else "",
                schema_encoding=schema.encoding if schema else "",
                message_encoding=channel.message_encoding,
                message_count=int(counts.get(cid, 0)),
                spec=ch.BY_TOPIC.get(channel.topic),
            )
            if info.spec is not None:
                expected = (info.spec.schema_name, ch.SCHEMA_ENCODING, ch.MESSAGE_ENCODING)
                found = (info.schema_name, info.schema_encoding, info.message_encoding)
                if found != expected:
                    raise RecordingError(
                        f"{self.path}: channel {channel.topic} has schema {found[0]!r} "
                        f"({found[1] or 'no'} schema, {found[2]!r} messages); this format "
                        f"expects {expected[0]!r} (protobuf)"
                    )
                self._channel_ids[info.spec.key] = cid
            infos[channel.topic] = info
        if not self._channel_ids:
            topics = ", ".join(sorted(infos)) or "none"
            raise RecordingError(
                f"{self.path}: not a lockup recording (no {ch.FORMAT} channels; topics: {topics})"
            )
        self.channels: dict[str, ChannelInfo] = infos
        try:
            self._metadata: dict[str, dict[str, str]] = {}
            for record in self._mcap.iter_metadata():
                self._metadata.setdefault(record.name, {}).update(record.metadata)
            self._attachments = {a.name: bytes(a.data) for a in self._mcap.iter_attachments()}
            self._header = self._mcap.get_header()
        except Exception as exc:
            raise self._corrupt(exc) from None

    def verify(self) -> None:
        """Check the CRC of the whole data section (every chunk, index and record
        before the summary); RecordingError when it does not match."""
        crcs = data_section_crc(self._file, self._footer)
        if crcs is not None and crcs[0] < 0:
            raise RecordingError(
                f"{self.path}: corrupt data section (no DataEnd record before the summary); "
                + _recover_hint(self.path)
            )
        if crcs is not None and crcs[0] != crcs[1]:
            raise RecordingError(
                f"{self.path}: corrupt data section (CRC {crcs[1]:#010x}, the file says "
                f"{crcs[0]:#010x}); " + _recover_hint(self.path)
            )

    @property
    def interrupted(self) -> dict[str, str] | None:
        """The "interrupted" metadata record of a recording that did not finish."""
        return self._metadata.get(ch.METADATA_INTERRUPTED)

    # -- whole-file facts -------------------------------------------------------------
    @property
    def metadata(self) -> dict[str, dict[str, str]]:
        """The metadata records, {name: {key: value}} (later records of a name update it)."""
        return {k: dict(v) for k, v in self._metadata.items()}

    @property
    def attachments(self) -> dict[str, bytes]:
        return dict(self._attachments)

    @property
    def profile(self) -> str:
        return str(self._header.profile)

    @property
    def library(self) -> str:
        return str(self._header.library)

    @property
    def start_ns(self) -> int:
        """log_time of the first message."""
        assert self._summary.statistics is not None
        return int(self._summary.statistics.message_start_time)

    @property
    def end_ns(self) -> int:
        """log_time of the last message."""
        assert self._summary.statistics is not None
        return int(self._summary.statistics.message_end_time)

    def message_count(self, key: str) -> int:
        """How many messages a lockup channel ("force", "frames", ...) holds."""
        cid = self._channel_ids.get(key)
        if cid is None:
            return 0
        assert self._summary.statistics is not None
        return int(self._summary.statistics.channel_message_counts.get(cid, 0))

    # -- messages -----------------------------------------------------------------
    def _corrupt(self, exc: BaseException) -> RecordingError:
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return RecordingError(
            f"{self.path}: corrupt recording ({detail}); " + _recover_hint(self.path)
        )

    def raw_messages(
        self,
        keys: tuple[str, ...] | None = None,
        t0_ns: int | None = None,
        t1_ns: int | None = None,
        *,
        time_order: bool = True,
    ) -> Iterator[tuple[ch.ChannelSpec, Channel, Message]]:
        """Undecoded messages of lockup channels, in log-time (or file) order."""
        if t0_ns is not None and t1_ns is not None and t0_ns > t1_ns:
            raise RecordingError(f"time range t0_ns = {t0_ns} > t1_ns = {t1_ns}")
        wanted = [ch.BY_KEY[k] for k in keys] if keys else list(ch.CHANNELS)
        topics = [s.topic for s in wanted if s.key in self._channel_ids]
        if not topics:
            return
        try:
            it = self._mcap.iter_messages(
                topics=topics,
                log_time_order=time_order,
                starting_at=t0_ns,
                ending_before=t1_ns,
            )
            for _schema, channel, message in it:
                yield ch.BY_TOPIC[channel.topic], channel, message
        except RecordingError:
            raise
        except Exception as exc:
            raise self._corrupt(exc) from None

    def _decoded(
        self, spec: ch.ChannelSpec, t0_ns: int | None, t1_ns: int | None
    ) -> Iterator[tuple[Message, Any]]:
        parse = spec.message_type.FromString
        for _, _, message in self.raw_messages((spec.key,), t0_ns, t1_ns):
            try:
                decoded = parse(message.data)
            except Exception as exc:
                raise self._corrupt(exc) from None
            yield message, decoded

    def force(self, t0_ns: int | None = None, t1_ns: int | None = None) -> ForceSeries:
        """Load-cell samples with t0_ns <= t_ns < t1_ns, as numpy arrays."""
        if t0_ns is not None and t1_ns is not None and t0_ns > t1_ns:
            raise RecordingError(f"time range t0_ns = {t0_ns} > t1_ns = {t1_ns}")
        lookback = None if t0_ns is None else t0_ns - ch.FORCE_BATCH_MAX_SPAN_NS
        t, seq, counts, force = [], [], [], []
        for _, m in self._decoded(ch.FORCE, lookback, t1_ns):
            n = len(m.t_ns)
            t.append(np.fromiter(m.t_ns, np.int64, n))
            seq.append(np.fromiter(m.seq, np.uint32, n))
            counts.append(np.fromiter(m.counts, np.int32, n))
            force.append(np.fromiter(m.force_n, np.float64, n))
        if not t:
            empty = np.empty(0)
            return ForceSeries(
                empty.astype(np.int64), empty.astype(np.uint32), empty.astype(np.int32), empty
            )
        tt: np.ndarray = np.concatenate(t)
        ss, cc, ff = np.concatenate(seq), np.concatenate(counts), np.concatenate(force)
        keep = np.ones(tt.size, dtype=bool)
        if t0_ns is not None:
            keep &= tt >= t0_ns
        if t1_ns is not None:
            keep &= tt < t1_ns
        if not keep.all():
            tt, ss, cc, ff = tt[keep], ss[keep], cc[keep], ff[keep]
        return ForceSeries(tt, ss, cc, ff)

    def injector(self, t0_ns: int | None = None, t1_ns: int | None = None) -> InjectorSeries:
        """Injector status reports with t0_ns <= t_ns < t1_ns, as numpy arrays."""
        rows = [m for _, m in self._decoded(ch.INJECTOR, t0_ns, t1_ns)]
        return InjectorSeries(
            t_ns=np.array([m.t_ns for m in rows], dtype=np.int64),
            commanded_speed_m_s=np.array([m.commanded_speed_m_s for m in rows], dtype=np.float64),
            slave_position_m=np.array([m.slave_position_m for m in rows], dtype=np.float64),
            master_position_m=np.array([m.master_position_m for m in rows], dtype=np.float64),
            state=np.array([m.state for m in rows], dtype=str),
            injected_length_m=np.array([m.injected_length_m for m in rows], dtype=np.float64),
        )

    def injected_length_at(self, t_ns: Any) -> np.ndarray:
        """Injected length interpolated at the times `t_ns` (e.g. the force samples'):
        from the injector channel, or from the rod snapshots when it is empty."""
        series = self.injector()
        if len(series):
            return series.injected_length_at(t_ns)
        from sim.events import length_at

        snaps = [(s.t_ns, s.injected_length_m) for s in self.rods()]
        ts, ls = np.array(snaps, dtype=np.float64).reshape(-1, 2).T
        return length_at(t_ns, ts, ls)

    def frames(
        self,
        t0_ns: int | None = None,
        t1_ns: int | None = None,
        decode: bool = True,
        channel: str = "frames",
    ) -> Iterator[Frame]:
        """Camera frames with t0_ns <= t_ns < t1_ns; pixels decoded unless decode=False.
        `channel`: "frames" (the camera) or "top_frames" (a two-camera rig's top camera)."""
        import cv2

        if channel not in ch.FRAME_CHANNELS:
            raise RecordingError(
                f"frame channel {channel!r}: allowed values {', '.join(ch.FRAME_CHANNELS)}"
            )
        for message, m in self._decoded(ch.BY_KEY[channel], t0_ns, t1_ns):
            jpeg = bytes(m.data)
            image = None
            if decode:
                image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_UNCHANGED)
                if image is None:
                    raise RecordingError(
                        f"{self.path}: frame {message.sequence} at t_ns={message.log_time} "
                        f"is not a decodable {m.format or 'image'}"
                    )
            device = None if message.publish_time == message.log_time else message.publish_time
            yield Frame(
                t_ns=int(message.log_time),
                sequence=int(message.sequence),
                device_t_ns=device,
                jpeg=jpeg,
                image=image,
            )

    def rods(self, t0_ns: int | None = None, t1_ns: int | None = None) -> Iterator[RodSnapshot]:
        """Rod shapes with t0_ns <= t_ns < t1_ns."""
        for _, m in self._decoded(ch.ROD, t0_ns, t1_ns):
            k = len(m.x_m)
            xyz = np.empty((3, k))
            xyz[0] = np.fromiter(m.x_m, np.float64, k)
            xyz[1] = np.fromiter(m.y_m, np.float64, k)
            xyz[2] = np.fromiter(m.z_m, np.float64, k)
            yield RodSnapshot(
                t_ns=int(m.t_ns),
                centreline_m=xyz,
                contact=np.fromiter(m.contact, bool, len(m.contact)),
                injected_length_m=float(m.injected_length_m),
            )

    def events(self, t0_ns: int | None = None, t1_ns: int | None = None) -> list[Event]:
        """Events with t0_ns <= t_ns < t1_ns, in time order."""
        return [
            Event(t_ns=int(m.t_ns), kind=m.kind, text=m.text, value=float(m.value), run=int(m.run))
            for _, m in self._decoded(ch.EVENTS, t0_ns, t1_ns)
        ]

    # -- lifetime ----------------------------------------------------------------------
    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> RecordingReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
