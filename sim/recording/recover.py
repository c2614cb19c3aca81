"""Recover a recording cut short (crash, kill -9, power loss) or damaged.

The writer closes an MCAP chunk and flushes the file every flush interval
(0.1 s), so a file cut short holds every message up to the last flush, then
at most one incomplete record. `recover` walks the file record by record and
copies every intact schema, channel, message, metadata record and attachment
into a new, valid recording (adding a "recovery" metadata record):

* a chunk whose CRC does not match (a flipped byte), or that does not
  decompress, is skipped and reading goes on after it: one damaged chunk loses
  that chunk only. What it held is reported per channel (message count and
  time range) from the message-index records the writer puts after each chunk;
* a record whose length runs past the end is the incomplete tail of a file cut
  short; a record whose header is garbage makes `recover` scan forward for the
  next intact chunk;
* messages of the format's channels that do not decode as their protobuf type
  are counted and reported, not copied;
* when the source's summary is intact (its CRC matches) its per-channel message
  counts are compared with what was kept, so that "nothing lost" is said only
  when it is true.
"""

from __future__ import annotations

import io
import mmap
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import breakup_chunk
from mcap.writer import Writer as McapWriter

from sim.errors import RecordingError
from sim.recording import channels as ch
from sim.recording.files import PART_SUFFIX, check_output, claim, discard, part_path, publish
from sim.recording.reader import MCAP_MAGIC, FooterInfo, data_section_crc, read_footer

_TEMP_SUFFIX = ".recovering"
_READERS: dict[int, Any] = {
    0x01: Header.read,
    0x02: Footer.read,
    0x03: Schema.read,
    0x04: Channel.read,
    0x06: Chunk.read,
    0x07: MessageIndex.read,
    0x09: Attachment.read,
    0x0B: Statistics.read,
    0x0C: Metadata.read,
    0x0F: DataEnd.read,
}
_CHUNK = 0x06
_MESSAGE = 0x05
_MAX_OPCODE = 0x0F


@dataclass
class ChannelLoss:
    """What one channel lost: messages in skipped chunks, undecodable messages."""

    messages: int = 0
    """Messages in damaged chunks (from their message indexes, or the summary)."""
    spans_ns: list[tuple[int, int]] = field(default_factory=list)
    """log_time ranges of the lost messages, one per damaged chunk."""
    undecodable: int = 0
    """Messages that did not decode as the channel's type (not copied)."""


@dataclass(frozen=True)
class RecoveryReport:
    """What `recover` kept and what it could not read."""

    source: Path
    output: Path
    complete: bool
    """The source had its footer and an intact summary: it was closed cleanly."""
    messages: dict[str, int]
    """Messages kept per topic."""
    last_t_ns: dict[str, int]
    """log_time of the last kept message per topic."""
    metadata_records: int
    attachments: int
    bytes_read: int
    """Bytes of the source up to the end of its last intact record."""
    bytes_lost: int
    """Bytes that could not be used (an incomplete tail, damaged chunks, garbage)."""
    stop_reason: str
    """Why reading stopped ("footer" for a complete file, else the error)."""
    lost_span_ns: tuple[int, int] | None = None
    """Message times of the incomplete chunk at the end, when its header survived."""
    lost: dict[str, ChannelLoss] = field(default_factory=dict)
    """Per topic: messages in damaged chunks and undecodable ones."""
    damaged: list[str] = field(default_factory=list)
    """One line per damaged region (offset, size, why)."""
    expected: dict[str, int] | None = None
    """Messages per topic according to the source's intact summary (None: no summary)."""
    interrupted: dict[str, str] | None = None
    """The source's "interrupted" metadata record (the run did not finish)."""
    foreign: dict[str, int] = field(default_factory=dict)
    """Messages on channels this format does not define, copied without decoding."""
    cut_short: bool = False
    """The data section ends early (no DataEnd or footer record was reached)."""
    data_crc_ok: bool | None = None
    """The data section's CRC matched (None: the file has none, or no footer)."""

    @property
    def end_ns(self) -> int | None:
        """log_time of the last kept message of any channel."""
        return max(self.last_t_ns.values()) if self.last_t_ns else None

    @property
    def missing(self) -> dict[str, int]:
        """Per topic, messages the summary lists that were not kept."""
        if self.expected is None:
            return {}
        out = {t: n - self.messages.get(t, 0) for t, n in self.expected.items()}
        return {t: n for t, n in out.items() if n > 0}

    @property
    def nothing_lost(self) -> bool:
        """True only if every byte and every message of the source was kept."""
        return (
            self.complete
            and self.bytes_lost == 0
            and not self.damaged
            and not any(v.messages or v.undecodable for v in self.lost.values())
            and not self.missing
        )

    def summary(self) -> str:
        """A short human report."""
        kept = sum(self.messages.values())
        lines = [f"recovered {self.source} -> {self.output}"]
        lines.append(
            f"  kept {kept} messages on {len(self.messages)} channels, "
            f"{self.metadata_records} metadata records, {self.attachments} attachments"
        )
        for topic in sorted(self.messages):
            lines.append(
                f"    {topic:<20s} {self.messages[topic]:>8d} messages, "
                f"last at t = {self.last_t_ns[topic] * 1e-9:.3f} s"
            )
        for topic, n in sorted(self.foreign.items()):
            lines.append(f"    {topic:<20s} copied {n} messages without decoding (not this format)")
        if self.nothing_lost:
            lines.append("  the source was complete (it has its footer): nothing was lost")
        else:
            lines += self._losses()
        if self.interrupted is not None:
            lines.append(
                f"  note: the recording says it was interrupted "
                f"({self.interrupted.get('reason', '?')}): the run itself is incomplete"
            )
        return "\n".join(lines)

    def _losses(self) -> list[str]:
        lines = []
        for region in self.damaged:
            lines.append(f"  damaged: {region}")
        for topic, loss in sorted(self.lost.items()):
            if loss.messages:
                spans = ", ".join(f"t = {a * 1e-9:.3f}-{b * 1e-9:.3f} s" for a, b in loss.spans_ns)
                lines.append(
                    f"  lost on {topic}: {loss.messages} messages"
                    + (f" ({spans})" if spans else "")
                )
            if loss.undecodable:
                lines.append(
                    f"  lost on {topic}: {loss.undecodable} messages that do not decode "
                    "as the channel's type (not copied)"
                )
        for topic, n in sorted(self.missing.items()):
            counted = self.lost.get(topic, ChannelLoss())
            extra = n - counted.messages - counted.undecodable
            if extra > 0:
                lines.append(f"  lost on {topic}: {extra} more messages the summary lists")
        if self.cut_short:
            end = self.end_ns
            end_text = "before any message" if end is None else f"at t = {end * 1e-9:.3f} s"
            lines.append(
                f"  the source was cut short: its data ends {end_text}; what was recorded "
                "after that (the writer's last flush interval, <= 0.25 s) is lost"
            )
            lines.append(f"  {self.bytes_lost} bytes were unreadable ({self.stop_reason})")
            if self.lost_span_ns is not None:
                a, b = self.lost_span_ns
                lines.append(
                    f"  the incomplete chunk held messages from t = {a * 1e-9:.3f} s "
                    f"to {b * 1e-9:.3f} s"
                )
        elif self.bytes_lost:
            lines.append(f"  {self.bytes_lost} bytes in damaged records were skipped")
        if self.data_crc_ok and not self.cut_short:
            lines.append(
                "  the data section is intact (its CRC matches): every message and record "
                "in it was kept"
            )
        return lines


def default_output(source: Path) -> Path:
    """run.mcap.part -> run.mcap; run.mcap -> run-recovered.mcap."""
    if source.name.endswith(PART_SUFFIX):
        target = source.with_name(source.name[: -len(PART_SUFFIX)])
        if target.suffix == ".mcap" and not target.exists():
            return target
        source = target
    return source.with_name(f"{source.stem}-recovered.mcap")


def _chunk_span(raw: bytes) -> tuple[int, int] | None:
    """Message time span from the header of an incomplete Chunk record, if present."""
    if len(raw) >= 25 and raw[0] == _CHUNK:
        start, end = struct.unpack_from("<QQ", raw, 9)
        return int(start), int(end)
    return None


def recover(
    source: str | os.PathLike[str], output: str | os.PathLike[str] | None = None
) -> RecoveryReport:
    """Rewrite every intact message of `source` into a new recording.

    output: default `default_output(source)`; never overwritten, never the
    source (checked before reading).
    """
    src = Path(source)
    if src.is_dir():
        raise RecordingError(f"{src}: is a directory, not a recording")
    try:
        size = src.stat().st_size
        fh = open(src, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecordingError(f"{src}: cannot open ({exc.strerror})") from None
    with fh:
        if size == 0:
            raise RecordingError(f"{src}: empty file (0 bytes): nothing to recover")
        if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise RecordingError(f"{src}: not an MCAP file (wrong magic bytes): cannot recover")
        target = Path(output) if output is not None else default_output(src)
        check_output(target, (".mcap",), inputs=[src], option="output", temp_suffix=_TEMP_SUFFIX)
        final, out = claim(target, "refuse", _TEMP_SUFFIX)
        try:
            with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
                report = _Copier(src, data, final, out).run()
        except BaseException:
            out.close()
            discard(part_path(final, _TEMP_SUFFIX))
            raise
    publish(part_path(final, _TEMP_SUFFIX), final)
    return report


def _parse(opcode: int, body: bytes) -> Any:
    if opcode == _MESSAGE:
        return Message.read(ReadDataStream(io.BytesIO(body)), len(body))
    reader = _READERS.get(opcode)
    return None if reader is None else reader(ReadDataStream(io.BytesIO(body)))


class _Copier:
    """One pass over the source's records, writing the intact ones to `out`."""

    def __init__(self, src: Path, data: Any, final: Path, out: Any) -> None:
        self.src, self.data, self.final, self.out = src, data, final, out
        self.size = len(data)
        self.writer: McapWriter | None = None
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.kept: dict[str, int] = {}
        self.last_t: dict[str, int] = {}
        self.lost: dict[str, ChannelLoss] = {}
        self.foreign: dict[str, int] = {}
        self.damaged: list[str] = []
        self.bytes_skipped = 0
        self.n_meta = self.n_att = 0
        self.interrupted: dict[str, str] | None = None
        self.data_crc_ok: bool | None = None

    # -- the source's summary, if intact: channel definitions and message counts ------
    def _summary(self) -> tuple[FooterInfo | None, dict[str, int] | None]:
        footer = read_footer(_MemFile(self.data), self.size)
        if isinstance(footer, str):
            if "corrupt" in footer:
                self.damaged.append(f"{footer}: ignored, rebuilt from the data")
            unchecked = read_footer(_MemFile(self.data), self.size, check_summary=False)
            if isinstance(unchecked, FooterInfo):
                crcs = data_section_crc(_MemFile(self.data), unchecked)
                if crcs is not None:
                    self.data_crc_ok = crcs[0] == crcs[1]
            return None, None
        crcs = data_section_crc(_MemFile(self.data), footer)
        if crcs is not None:
            self.data_crc_ok = crcs[0] == crcs[1]
        if not footer.summary_start:
            return footer, None
        counts: dict[int, int] | None = None
        pos = footer.summary_start
        end = self.size - len(MCAP_MAGIC) - 29
        while pos + 9 <= end:
            opcode, length = struct.unpack_from("<BQ", self.data, pos)
            if pos + 9 + length > end:
                break
            record = _safe_parse(opcode, bytes(self.data[pos + 9 : pos + 9 + length]))
            if isinstance(record, Schema):
                self.schemas.setdefault(record.id, record)
            elif isinstance(record, Channel):
                self.channels.setdefault(record.id, record)
            elif isinstance(record, Statistics):
                counts = dict(record.channel_message_counts)
            pos += 9 + length
        if counts is None:
            return footer, None
        expected: dict[str, int] = {}
        for cid, n in counts.items():
            channel = self.channels.get(cid)
            if channel is not None and n:
                expected[channel.topic] = expected.get(channel.topic, 0) + int(n)
        return footer, expected

    # -- writing -------------------------------------------------------------------
    def _writer(self, header: Header | None = None) -> McapWriter:
        if self.writer is None:
            self.writer = McapWriter(self.out, enable_crcs=True, enable_data_crcs=True)
            profile = header.profile if header else ""
            library = header.library if header else ""
            self.writer.start(profile=profile, library=f"{library} (recovered)".strip())
        return self.writer

    def _channel(self, cid: int) -> int | None:
        """The output's id for the source's channel `cid` (registering it)."""
        if cid in self.channel_ids:
            return self.channel_ids[cid]
        channel = self.channels.get(cid)
        if channel is None:
            return None
        w = self._writer()
        sid = 0
        if channel.schema_id:
            schema = self.schemas.get(channel.schema_id)
            if schema is None:
                return None
            if schema.id not in self.schema_ids:
                self.schema_ids[schema.id] = w.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            sid = self.schema_ids[schema.id]
        self.channel_ids[cid] = w.register_channel(
            channel.topic, channel.message_encoding, sid, dict(channel.metadata)
        )
        return self.channel_ids[cid]

    def _message(self, m: Message) -> None:
        channel = self.channels.get(m.channel_id)
        out_id = self._channel(m.channel_id)
        topic = channel.topic if channel is not None else f"channel {m.channel_id}"
        if out_id is None or channel is None:
            self.lost.setdefault(topic, ChannelLoss()).undecodable += 1
            return
        spec = ch.BY_TOPIC.get(topic)
        if spec is not None:
            try:
                spec.message_type.FromString(bytes(m.data))
            except Exception:
                self.lost.setdefault(topic, ChannelLoss()).undecodable += 1
                return
        else:
            self.foreign[topic] = self.foreign.get(topic, 0) + 1
        self._writer().add_message(out_id, m.log_time, m.data, m.publish_time, m.sequence)
        self.kept[topic] = self.kept.get(topic, 0) + 1
        self.last_t[topic] = max(self.last_t.get(topic, 0), m.log_time)

    def _record(self, record: Any) -> None:
        if isinstance(record, Header):
            self._writer(record)
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Message):
            self._message(record)
        elif isinstance(record, Metadata):
            self._writer().add_metadata(record.name, dict(record.metadata))
            self.n_meta += 1
            if record.name == ch.METADATA_INTERRUPTED:
                self.interrupted = dict(record.metadata)
        elif isinstance(record, Attachment):
            self._writer().add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
            self.n_att += 1

    # -- damage ----------------------------------------------------------------------
    def _lost_chunk(self, pos: int, length: int, why: str, chunk: Chunk | None) -> None:
        self.damaged.append(f"chunk at byte {pos} ({length + 9} bytes) skipped: {why}")
        self.bytes_skipped += length + 9
        if chunk is not None:
            self.damaged[-1] += (
                f" (its header: messages t = {chunk.message_start_time * 1e-9:.3f}-"
                f"{chunk.message_end_time * 1e-9:.3f} s)"
            )

    def _lost_index(self, index: MessageIndex) -> None:
        """A message index after a damaged chunk: the messages that chunk held."""
        channel = self.channels.get(index.channel_id)
        if channel is None or not index.records:
            return
        loss = self.lost.setdefault(channel.topic, ChannelLoss())
        times = [t for t, _ in index.records]
        loss.messages += len(times)
        loss.spans_ns.append((min(times), max(times)))

    def _resync(self, pos: int) -> int | None:
        """The offset of the next intact chunk after garbage at `pos`, if any."""
        at = pos + 1
        while True:
            at = self.data.find(b"\x06", at)
            if at < 0 or at + 9 > self.size:
                return None
            (length,) = struct.unpack_from("<Q", self.data, at + 1)
            if at + 9 + length <= self.size and length >= 40:
                record = _safe_parse(_CHUNK, bytes(self.data[at + 9 : at + 9 + length]))
                if isinstance(record, Chunk):
                    try:
                        breakup_chunk(record, validate_crc=True)
                        return at
                    except Exception:  # noqa: S110 - not a chunk after all, look further
                        pass
            at += 1

    # -- the pass ----------------------------------------------------------------------
    def run(self) -> RecoveryReport:
        footer, expected = self._summary()
        pos = len(MCAP_MAGIC)
        good_end = pos
        reached_end = False
        stop_reason = "end of file"
        in_bad_chunk = False
        while True:
            if pos + 9 > self.size:
                if pos < self.size:
                    stop_reason = "incomplete record header"
                break
            opcode, length = struct.unpack_from("<BQ", self.data, pos)
            end = pos + 9 + length
            if opcode == 0 or opcode > _MAX_OPCODE:
                nxt = self._resync(pos)
                skip_to = self.size if nxt is None else nxt
                self.damaged.append(
                    f"garbage at byte {pos} (record opcode {opcode:#04x}); "
                    + ("no intact chunk after it" if nxt is None else f"resumed at byte {nxt}")
                )
                self.bytes_skipped += skip_to - pos
                if nxt is None:
                    stop_reason = f"garbage at byte {pos}"
                    good_end = self.size
                    break
                pos = nxt
                continue
            if end > self.size:
                nxt = self._resync(pos)
                if nxt is None:  # the incomplete tail of a file cut short
                    stop_reason = f"record at byte {pos} runs past the end of the file"
                    break
                self.damaged.append(
                    f"record at byte {pos} with a damaged length; resumed at byte {nxt}"
                )
                self.bytes_skipped += nxt - pos
                pos = good_end = nxt
                continue
            body = bytes(self.data[pos + 9 : end])
            if opcode == _CHUNK:
                in_bad_chunk = False
                try:
                    chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
                except Exception as exc:
                    self._lost_chunk(pos, length, _why(exc), None)
                    in_bad_chunk = True
                else:
                    try:
                        inner = breakup_chunk(chunk, validate_crc=True)
                    except Exception as exc:
                        self._lost_chunk(pos, length, _why(exc), chunk)
                        in_bad_chunk = True
                    else:
                        for record in inner:
                            self._record(record)
            else:
                try:
                    record = _parse(opcode, body)
                except Exception as exc:
                    self.damaged.append(
                        f"record {opcode:#04x} at byte {pos} ({length + 9} bytes): {_why(exc)}"
                    )
                    self.bytes_skipped += length + 9
                    record = None
                if isinstance(record, MessageIndex):
                    if in_bad_chunk:
                        self._lost_index(record)
                else:
                    in_bad_chunk = False
                    if isinstance(record, Footer):
                        reached_end = True
                        stop_reason = "footer"
                        good_end = self.size
                        break
                    if isinstance(record, DataEnd):
                        # the summary follows: repeated definitions and indexes, not data
                        reached_end = True
                        stop_reason = "footer"
                        good_end = self.size
                        break
                    elif record is not None:
                        self._record(record)
            pos = end
            good_end = pos
        complete = reached_end and footer is not None
        data_damage = any(not d.startswith("corrupt summary") for d in self.damaged)
        if self.data_crc_ok is False and not data_damage:
            self.damaged.append(
                "the data section's CRC does not match: a record outside the chunks' "
                "contents (metadata, an index, a chunk header) is damaged; copied as read"
            )
        lost_span = None
        if not complete and good_end < self.size:
            lost_span = _chunk_span(bytes(self.data[good_end : good_end + 25]))
        bytes_lost = (self.size - good_end) + self.bytes_skipped
        # chunks without message indexes: their loss is what the summary says is missing
        end_ns = str(max(self.last_t.values())) if self.last_t else ""
        w = self._writer()
        w.add_metadata(
            "recovery",
            {
                "source": self.src.name,
                "complete": str(complete).lower(),
                "bytes_read": str(good_end),
                "bytes_lost": str(bytes_lost),
                "damaged": "; ".join(self.damaged),
                "stop_reason": stop_reason,
                "end_ns": end_ns,
            },
        )
        w.finish()
        self.out.flush()
        os.fsync(self.out.fileno())
        self.out.close()
        return RecoveryReport(
            source=self.src,
            output=self.final,
            complete=complete,
            messages=dict(self.kept),
            last_t_ns=dict(self.last_t),
            metadata_records=self.n_meta,
            attachments=self.n_att,
            bytes_read=good_end,
            bytes_lost=bytes_lost,
            stop_reason=stop_reason,
            lost_span_ns=lost_span,
            lost=self.lost,
            damaged=list(self.damaged),
            expected=expected,
            interrupted=self.interrupted,
            foreign=dict(self.foreign),
            cut_short=not reached_end,
            data_crc_ok=self.data_crc_ok,
        )


def _why(exc: BaseException) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _safe_parse(opcode: int, body: bytes) -> Any:
    try:
        return _parse(opcode, body)
    except Exception:
        return None


class _MemFile:
    """A file-like view of an mmap for `read_footer`."""

    def __init__(self, data: Any) -> None:
        self._data, self._pos = data, 0

    def seek(self, pos: int) -> None:
        self._pos = pos

    def read(self, n: int) -> bytes:
        out = bytes(self._data[self._pos : self._pos + n])
        self._pos += len(out)
        return out
