"""What is in a recording: channels, counts, duration, rates, gaps, dropped
samples and metadata (the report behind `lockup inspect`)."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.errors import RecordingError
from sim.recording import channels as ch
from sim.recording.reader import RecordingReader

GAP_FACTOR = 1.5
"""An interval longer than this many nominal periods counts as a gap."""


@dataclass(frozen=True)
class ChannelStats:
    """One channel's numbers. Times in seconds; rates in samples per second."""

    topic: str
    schema: str
    messages: int
    samples: int
    """Force samples for the load cell (several per message), else messages."""
    first_s: float | None
    last_s: float | None
    rate_hz: float | None
    nominal_rate_hz: float | None
    max_interval_s: float | None
    gaps: int
    """Intervals longer than GAP_FACTOR nominal periods (channels with a nominal rate)."""
    dropped: int | None
    """Samples or frames missing from the sequence numbers (None: no sequence)."""
    backwards: int
    """Times that went backwards between consecutive samples."""

    @property
    def duration_s(self) -> float:
        if self.first_s is None or self.last_s is None:
            return 0.0
        return self.last_s - self.first_s


@dataclass(frozen=True)
class InspectReport:
    path: Path
    size_bytes: int
    profile: str
    library: str
    start_s: float
    end_s: float
    channels: list[ChannelStats]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, int]
    """name -> size in bytes."""

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["path"] = str(self.path)
        out["duration_s"] = self.duration_s
        return out


def _sequence_drops(seq: np.ndarray) -> int:
    if seq.size < 2:
        return 0
    step = np.mod(np.diff(seq.astype(np.int64)), 1 << 32)
    return int(np.sum(np.maximum(step - 1, 0)))


def _stats(
    spec: ch.ChannelSpec | None,
    topic: str,
    schema: str,
    messages: int,
    t_ns: np.ndarray,
    seq: np.ndarray | None,
) -> ChannelStats:
    nominal = spec.nominal_rate_hz if spec else None
    first = last = rate = max_dt = None
    gaps = backwards = 0
    if t_ns.size:
        first, last = float(t_ns.min()) * 1e-9, float(t_ns.max()) * 1e-9
    if t_ns.size > 1:
        dt = np.diff(t_ns).astype(np.float64) * 1e-9
        backwards = int(np.sum(dt < 0))
        max_dt = float(dt.max())
        span = (float(t_ns.max()) - float(t_ns.min())) * 1e-9
        rate = (t_ns.size - 1) / span if span > 0 else None
        if nominal:
            gaps = int(np.sum(dt > GAP_FACTOR / nominal))
    return ChannelStats(
        topic=topic,
        schema=schema,
        messages=messages,
        samples=int(t_ns.size),
        first_s=first,
        last_s=last,
        rate_hz=rate,
        nominal_rate_hz=nominal,
        max_interval_s=max_dt,
        gaps=gaps,
        dropped=None if seq is None else _sequence_drops(seq),
        backwards=backwards,
    )


def inspect(path: str | os.PathLike[str]) -> InspectReport:
    """Read the whole recording once and report on it (RecordingError if unreadable)."""
    p = Path(path)
    with RecordingReader(p) as r:
        r.verify()  # the data section's CRC: a flipped byte anywhere is an error
        times: dict[str, list[int]] = {c.key: [] for c in ch.CHANNELS}
        seqs: dict[str, list[int]] = {"frames": []}
        force = r.force()
        for spec, _, message in r.raw_messages(
            ("injector", "frames", "rod", "events"), time_order=False
        ):
            try:
                spec.message_type.FromString(message.data)
            except Exception:
                raise RecordingError(
                    f"{p}: message {message.sequence} on {spec.topic} at t_ns = "
                    f"{message.log_time} does not decode as {spec.schema_name}; "
                    f"run `lockup recover {p}` to keep the rest"
                ) from None
            times[spec.key].append(message.log_time)
            if spec.key == "frames":
                seqs["frames"].append(message.sequence)
        stats: list[ChannelStats] = []
        for topic, info in sorted(r.channels.items()):
            seq: np.ndarray | None
            if info.spec is None:
                t = np.empty(0, dtype=np.int64)
                stats.append(_stats(None, topic, info.schema_name, info.message_count, t, None))
                continue
            spec = info.spec
            if spec.key == "force":
                t, seq = force.t_ns, force.seq
            else:
                # file order within a channel is its time order for our writer; sort anyway
                t = np.sort(np.array(times[spec.key], dtype=np.int64))
                seq = np.array(seqs[spec.key], dtype=np.int64) if spec.key in seqs else None
            stats.append(_stats(spec, topic, info.schema_name, info.message_count, t, seq))
        # from the samples, not the messages: a force batch's log_time is its first sample
        firsts = [c.first_s for c in stats if c.first_s is not None]
        lasts = [c.last_s for c in stats if c.last_s is not None]
        return InspectReport(
            path=p,
            size_bytes=p.stat().st_size,
            profile=r.profile,
            library=r.library,
            start_s=min(firsts, default=r.start_ns * 1e-9),
            end_s=max(lasts, default=r.end_ns * 1e-9),
            channels=stats,
            metadata=r.metadata,
            attachments={k: len(v) for k, v in r.attachments.items()},
        )


def _fmt(x: float | None, spec: str) -> str:
    width = int(spec.split(".")[0])
    return f"{'-':>{width}s}" if x is None else format(x, spec)


def format_report(rep: InspectReport, *, full_metadata: bool = False) -> str:
    """The report as text; long metadata values are shortened unless full_metadata."""
    lines = [
        f"{rep.path}  ({rep.size_bytes / 1e6:.2f} MB, profile {rep.profile!r}, {rep.library})",
        f"  duration {rep.duration_s:.3f} s  (t = {rep.start_s:.3f} s to {rep.end_s:.3f} s)",
    ]
    interrupted = rep.metadata.get(ch.METADATA_INTERRUPTED)
    if interrupted is not None:
        lines.append(
            f"  warning: this recording did not finish ({interrupted.get('reason', '?')}): "
            "its data ends there, the run is incomplete"
        )
    lines += [
        "",
        f"  {'topic':<18s} {'schema':<26s} {'messages':>8s} {'samples':>8s} {'rate/Hz':>9s}"
        f" {'nominal':>8s} {'max gap/ms':>10s} {'gaps':>5s} {'dropped':>7s}",
    ]
    for c in rep.channels:
        max_ms = None if c.max_interval_s is None else c.max_interval_s * 1e3
        lines.append(
            f"  {c.topic:<18s} {c.schema:<26s} {c.messages:>8d} {c.samples:>8d}"
            f" {_fmt(c.rate_hz, '9.2f')} {_fmt(c.nominal_rate_hz, '8.2f')}"
            f" {_fmt(max_ms, '10.2f')} {c.gaps:>5d}"
            f" {'-' if c.dropped is None else c.dropped:>7}"
        )
        if c.backwards:
            lines.append(f"    warning: time went backwards {c.backwards} times")
    lines += ["", "  metadata:"]
    for name, data in rep.metadata.items():
        lines.append(f"    [{name}]")
        for key, value in data.items():
            text = value
            if not full_metadata and ("\n" in value or len(value) > 70):
                first = value.splitlines()[0] if value else ""
                text = f"{first[:60]}... ({len(value)} chars)"
            lines.append(f"      {key} = {text}")
    lines += ["", "  attachments:"]
    lines += [f"    {name} ({size} bytes)" for name, size in rep.attachments.items()] or [
        "    none"
    ]
    return "\n".join(lines)
