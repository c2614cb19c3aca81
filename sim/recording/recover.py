"""Recover a recording cut short (crash, kill -9, power loss).

The writer closes an MCAP chunk and flushes the file every flush interval
(0.1 s), so a file cut short holds every message up to the last flush, then
at most one incomplete record. `recover` reads the file record by record,
copies every complete schema, channel, message, metadata record and
attachment into a new, valid recording (adding a "recovery" metadata record),
and reports where the readable data ends and what could not be read.
"""

from __future__ import annotations

import os
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer as McapWriter

from sim.errors import RecordingError
from sim.recording.files import PART_SUFFIX, claim, part_path, publish
from sim.recording.reader import MCAP_MAGIC

# A Chunk record begins: opcode (1), length (8), message_start_time (8), message_end_time (8).
_CHUNK_OPCODE = 0x06
_TEMP_SUFFIX = ".recovering"


@dataclass(frozen=True)
class RecoveryReport:
    """What `recover` kept and what it could not read."""

    source: Path
    output: Path
    complete: bool
    """The source had its footer: it was closed cleanly and nothing was lost."""
    messages: dict[str, int]
    """Messages kept per topic."""
    last_t_ns: dict[str, int]
    """log_time of the last kept message per topic."""
    metadata_records: int
    attachments: int
    bytes_read: int
    """Bytes of the source up to the end of its last complete record."""
    bytes_lost: int
    """Bytes after that (an incomplete record)."""
    stop_reason: str
    """Why reading stopped ("footer" for a complete file, else the error)."""
    lost_span_ns: tuple[int, int] | None = field(default=None)
    """Message times of the incomplete chunk, when its header survived."""

    @property
    def end_ns(self) -> int | None:
        """log_time of the last kept message of any channel."""
        return max(self.last_t_ns.values()) if self.last_t_ns else None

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
        if self.complete:
            lines.append("  the source was complete (it has its footer): nothing was lost")
        else:
            end = self.end_ns
            end_text = "before any message" if end is None else f"at t = {end * 1e-9:.3f} s"
            lines.append(
                f"  the source was cut short: its data ends {end_text}; what was recorded "
                "after that (the writer's last flush interval, <= 0.25 s) is lost"
            )
            lines.append(f"  {self.bytes_lost} trailing bytes were unreadable ({self.stop_reason})")
            if self.lost_span_ns is not None:
                a, b = self.lost_span_ns
                lines.append(
                    f"  the incomplete chunk held messages from t = {a * 1e-9:.3f} s "
                    f"to {b * 1e-9:.3f} s"
                )
        return "\n".join(lines)


def default_output(source: Path) -> Path:
    """run.mcap.part -> run.mcap; run.mcap -> run-recovered.mcap."""
    if source.name.endswith(PART_SUFFIX):
        target = source.with_name(source.name[: -len(PART_SUFFIX)])
        if not target.exists():
            return target
        source = target
    return source.with_name(f"{source.stem}-recovered{source.suffix or '.mcap'}")


def _chunk_span(raw: bytes) -> tuple[int, int] | None:
    """Message time span from the header of an incomplete Chunk record, if present."""
    if len(raw) >= 25 and raw[0] == _CHUNK_OPCODE:
        start, end = struct.unpack_from("<QQ", raw, 9)
        return int(start), int(end)
    return None


def recover(
    source: str | os.PathLike[str], output: str | os.PathLike[str] | None = None
) -> RecoveryReport:
    """Rewrite every complete message of `source` into a new recording.

    output: default `default_output(source)`; never overwritten (RecordingError).
    """
    src = Path(source)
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
        fh.seek(0)
        target = Path(output) if output is not None else default_output(src)
        final, out = claim(target, "refuse", _TEMP_SUFFIX)
        try:
            report = _copy(src, fh, size, final, out)
        except BaseException:
            out.close()
            os.unlink(part_path(final, _TEMP_SUFFIX))
            raise
    publish(part_path(final, _TEMP_SUFFIX), final)
    return report


def _copy(src: Path, fh: Any, size: int, final: Path, out: Any) -> RecoveryReport:
    # Records are copied as they are read; chunks are broken up by the stream reader.
    reader = StreamReader(fh, emit_chunks=True, validate_crcs=True)
    writer: McapWriter | None = None
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topics: dict[int, str] = {}
    messages: Counter[str] = Counter()
    last_t: dict[str, int] = {}
    n_meta = n_att = 0
    complete = False
    stop_reason = "end of file"
    good_end = len(MCAP_MAGIC)
    pending: list[Any] = []

    def get_writer(profile: str = "", library: str = "") -> McapWriter:
        nonlocal writer
        if writer is None:
            writer = McapWriter(out)
            writer.start(profile=profile, library=f"{library} (recovered)".strip())
        return writer

    def put(record: Any) -> None:
        nonlocal n_meta, n_att
        w = get_writer()
        if isinstance(record, Schema):
            if record.id not in schema_ids:
                schema_ids[record.id] = w.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel):
            if record.id not in channel_ids:
                sid = schema_ids.get(record.schema_id, 0)
                channel_ids[record.id] = w.register_channel(
                    record.topic, record.message_encoding, sid, dict(record.metadata)
                )
                topics[record.id] = record.topic
        elif isinstance(record, Message):
            if record.channel_id in channel_ids:
                w.add_message(
                    channel_ids[record.channel_id],
                    record.log_time,
                    record.data,
                    record.publish_time,
                    record.sequence,
                )
                topic = topics[record.channel_id]
                messages[topic] += 1
                last_t[topic] = max(last_t.get(topic, 0), record.log_time)
        elif isinstance(record, Metadata):
            w.add_metadata(record.name, dict(record.metadata))
            n_meta += 1
        elif isinstance(record, Attachment):
            w.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
            n_att += 1

    from mcap.records import Header
    from mcap.stream_reader import breakup_chunk

    try:
        for record in reader.records:
            if isinstance(record, Header):
                get_writer(record.profile, record.library)
            elif isinstance(record, Chunk):
                # Only a whole, CRC-valid chunk counts; its contents go in together.
                pending = breakup_chunk(record, validate_crc=True)
                for inner in pending:
                    put(inner)
            elif isinstance(record, Footer):
                complete = True
                stop_reason = "footer"
            else:
                put(record)
            good_end = fh.tell()
    except Exception as exc:  # the incomplete tail: anything the stream reader chokes on
        text = str(exc).splitlines()[0] if str(exc) else ""
        stop_reason = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    if complete:
        good_end = size
    fh.seek(good_end)
    lost_span = _chunk_span(fh.read(25)) if not complete else None
    w = get_writer()
    w.add_metadata(
        "recovery",
        {
            "source": src.name,
            "complete": str(complete).lower(),
            "bytes_read": str(good_end),
            "bytes_lost": str(size - good_end),
            "stop_reason": stop_reason,
            "end_ns": str(max(last_t.values())) if last_t else "",
        },
    )
    w.finish()
    out.flush()
    os.fsync(out.fileno())
    out.close()
    return RecoveryReport(
        source=src,
        output=final,
        complete=complete,
        messages=dict(messages),
        last_t_ns=last_t,
        metadata_records=n_meta,
        attachments=n_att,
        bytes_read=good_end,
        bytes_lost=size - good_end,
        stop_reason=stop_reason,
        lost_span_ns=lost_span,
    )
