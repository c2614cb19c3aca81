"""A video filmed separately (a camcorder file, as in the paper) imported into a
recording, its frames put on the recording's clock.

The camcorder's clock is not the rig's. One event seen by both ties them:

* ``sync="injection"``: the start of injection. In the recording it is the
  ``inject_start`` event; in the video, the moment the picture starts to change:
  per frame the number of pixels (in the pipe's rows) more than 5 noise sigmas
  from the still scene (the median of the first frames); the first frame clearly
  above the still level (6 robust sigmas, 2 % of the way to the peak, 5 pixels),
  and the growth over it and the next 3 frames (the rod moves at a steady speed)
  extrapolated back to the still level, kept within the interval before that frame.
* ``sync="led"``: an LED flash in view. In the recording it is a ``note`` event
  whose text starts with "led"; in the video, the first frame in which the mean
  brightness of the LED's region crosses half way from its dark to its lit level,
  interpolated linearly between that frame and the one before.

The output is a new recording with every force sample, injector report, rod shape,
event, metadata record and attachment of the original, the video's frames (JPEG)
stamped ``t_ns = t_video + offset``, and a "video" metadata record with the file,
the method, the offset and the frame rate. The original's own frames, if any,
are refused (one camera per recording).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from analysis.errors import AnalysisError
from sim.camera import encode_jpeg
from sim.recording import RecordingReader, RecordingWriter
from sim.recording import channels as ch

SYNC_METHODS = ("injection", "led")
BASELINE_FRAMES = 10
"""Frames at the start of the video that show the still scene (before the event)."""


@dataclass(frozen=True)
class ImportResult:
    output: Path
    frames: int
    offset_ns: int
    """Added to the video's frame times to put them on the recording's clock."""
    video_event_s: float
    """The sync event in the video's own time."""
    recording_event_ns: int
    fps: float


def read_video(path: str | Path) -> Iterator[tuple[float, np.ndarray]]:
    """(time in s from the video's start, grey frame) for each frame of a video file."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise AnalysisError(f"{path}: not a video file OpenCV can read")
    fps = cap.get(cv2.CAP_PROP_FPS) or 0.0
    index = 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            t_ms = cap.get(cv2.CAP_PROP_POS_MSEC)
            t = t_ms / 1e3 if t_ms > 0 or index == 0 else index / fps
            grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
            yield t, grey
            index += 1
    finally:
        cap.release()


def _first_crossing(signal: np.ndarray, baseline_frames: int = 10) -> tuple[int, float]:
    """Index of the first sample that rises clearly above the start's level, and the
    level it must cross (6 robust sigmas, 2 % of the way to the peak and 5 above)."""
    if signal.size <= baseline_frames + 1:
        raise AnalysisError(f"video has {signal.size} frames: need more than {baseline_frames + 1}")
    base = signal[1 : baseline_frames + 1]
    level = float(np.median(base))
    sigma = 1.4826 * float(np.median(np.abs(base - level))) + 1e-9
    peak = float(np.max(signal[1:]))
    threshold = level + max(6 * sigma, 0.02 * (peak - level), 5.0)
    above = np.flatnonzero(signal[baseline_frames:] > threshold)
    if above.size == 0 or peak <= level + 6 * sigma:
        raise AnalysisError("the sync event is not seen in the video (no clear change)")
    return int(above[0] + baseline_frames), threshold


def video_event_time(
    times_s: np.ndarray,
    frames: list[np.ndarray],
    sync: str,
    *,
    led_roi: tuple[int, int, int, int] | None = None,
    rows: tuple[int, int] | None = None,
) -> float:
    """The sync event's time in the video's clock (module docstring)."""
    if sync == "led":
        if led_roi is None:
            raise AnalysisError("sync by LED needs its region: x, y, width, height in px")
        x, y, w, h = led_roi
        signal = np.array([float(f[y : y + h, x : x + w].mean()) for f in frames])
        dark = float(np.median(signal[:10]))
        lit = float(np.max(signal))
        if lit - dark < 10:
            raise AnalysisError("the LED flash is not seen in its region (under 10 grey levels)")
        half = 0.5 * (dark + lit)
        k = int(np.flatnonzero(signal > half)[0])
        if k == 0:
            raise AnalysisError("the LED is lit in the first frame: start the video before it")
        f = (half - signal[k - 1]) / (signal[k] - signal[k - 1])
        return float(times_s[k - 1] + f * (times_s[k] - times_s[k - 1]))
    if sync == "injection":
        r0, r1 = rows if rows is not None else (0, frames[0].shape[0])
        stack = np.stack([f[r0:r1].astype(np.float32) for f in frames[:BASELINE_FRAMES]])
        reference = np.median(stack, axis=0)
        sigma = 1.4826 * float(np.median(np.abs(stack - reference))) + 0.5
        changed = np.array(
            [float(np.count_nonzero(np.abs(f[r0:r1] - reference) > 5 * sigma)) for f in frames]
        )
        k, _ = _first_crossing(changed, BASELINE_FRAMES)
        # The moving rod changes more pixels every frame: extrapolate the first frames'
        # growth back to the still level (sub-frame), within the frame interval.
        base = float(np.median(changed[:BASELINE_FRAMES]))
        ks = np.arange(k, min(k + 4, len(frames)))
        if ks.size >= 2:
            slope, icpt = np.polyfit(times_s[ks], changed[ks], 1)
            if slope > 0:
                t0 = (base - icpt) / slope
                return float(np.clip(t0, times_s[k - 1], times_s[k]))
        return float(0.5 * (times_s[k - 1] + times_s[k]))
    raise AnalysisError(f"sync = {sync!r}: allowed values {', '.join(SYNC_METHODS)}")


def recording_event_ns(reader: RecordingReader, sync: str) -> int:
    events = reader.events()
    if sync == "injection":
        hits = [e.t_ns for e in events if e.kind == "inject_start"]
        what = "an inject_start event"
    else:
        hits = [e.t_ns for e in events if e.kind == "note" and e.text.lower().startswith("led")]
        what = "a note event whose text starts with 'led'"
    if not hits:
        raise AnalysisError(f"{reader.path}: no {what} to synchronise the video with")
    return int(min(hits))


def import_video(
    video: str | Path,
    recording: str | Path,
    output: str | Path,
    *,
    sync: str = "injection",
    led_roi: tuple[int, int, int, int] | None = None,
    rows: tuple[int, int] | None = None,
    quality: int = 90,
) -> ImportResult:
    """Import `video` into a copy of `recording` written to `output` (module docstring)."""
    if sync not in SYNC_METHODS:
        raise AnalysisError(f"sync = {sync!r}: allowed values {', '.join(SYNC_METHODS)}")
    items = list(read_video(video))
    if not items:
        raise AnalysisError(f"{video}: no frames")
    times = np.array([t for t, _ in items])
    frames = [f for _, f in items]
    if np.any(np.diff(times) <= 0):
        raise AnalysisError(f"{video}: frame times do not increase")
    t_video = video_event_time(times, frames, sync, led_roi=led_roi, rows=rows)
    with RecordingReader(recording) as reader:
        if reader.message_count(ch.FRAMES.key) > 0:
            raise AnalysisError(
                f"{recording}: already has camera frames (one camera per recording)"
            )
        t_rec = recording_event_ns(reader, sync)
        offset = int(round(t_rec - t_video * 1e9))
        fps = float(1.0 / np.median(np.diff(times)))
        meta = {k: dict(v) for k, v in reader.metadata.items()}
        meta["video"] = {
            "file": Path(video).name,
            "sync": sync,
            "offset_ns": str(offset),
            "video_event_s": f"{t_video:.6f}",
            "fps": f"{fps:.5f}",
            "frames": str(len(frames)),
        }
        with RecordingWriter(output, meta, reader.attachments) as out:
            force = reader.force()
            if len(force):
                out.force(force.t_ns, force.seq, force.counts, force.force_n)
            inj = reader.injector()
            for i in range(len(inj)):
                out.injector(
                    int(inj.t_ns[i]),
                    float(inj.commanded_speed_m_s[i]),
                    float(inj.slave_position_m[i]),
                    float(inj.master_position_m[i]),
                    str(inj.state[i]),
                    float(inj.injected_length_m[i]),
                )
            for snap in reader.rods():
                out.rod(snap.t_ns, snap.centreline_m, snap.contact, snap.injected_length_m)
            for e in reader.events():
                out.event(e.t_ns, e.kind, e.text, e.value, e.run)
            for i, (t, img) in enumerate(zip(times, frames, strict=True)):
                out.frame(int(round(t * 1e9)) + offset, encode_jpeg(img, quality), i)
            path = out.path
    return ImportResult(
        output=Path(path),
        frames=len(frames),
        offset_ns=offset,
        video_event_s=t_video,
        recording_event_ns=t_rec,
        fps=fps if math.isfinite(fps) else 0.0,
    )
