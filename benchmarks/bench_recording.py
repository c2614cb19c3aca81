"""CPU cost of recording: sustained 1 kHz force plus 59.94 fps 1280x720 JPEG frames.

    python benchmarks/bench_recording.py [--seconds 10] [--batch 1] [--dir DIR]

An acquisition loop paced by the clock delivers load-cell samples (`--batch` at
a time, every `--batch` ms) and a JPEG frame every 1001/60000 s, first to a sink
that discards them (the reference: the cost of the loop itself), then to a
RecordingWriter. The share of one core is process CPU time (all threads) over
wall time; the recording's cost is the difference. Target: under 20 %.
Frames are encoded once beforehand: the camera delivers JPEG, the recorder
does not encode it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from sim.model import FRAME_RATE_HZ

FRAME_PERIOD_NS = round(1e9 / FRAME_RATE_HZ)


def make_frames(n: int = 8) -> list[bytes]:
    """Distinct 1280x720 side-view frames of the rod in the pipe, JPEG q90."""
    from sim.camera import CameraModel, encode_jpeg, render_frame
    from sim.presets import DEFAULT

    cam = CameraModel.for_case(DEFAULT, width_px=1280, height_px=720, field_length_m=0.1)
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        x = np.linspace(-0.01, 0.1, 120)
        dr = DEFAULT.dr_m
        line = np.vstack([x, dr * np.sin(60 * x + i), -dr * np.cos(40 * x + 0.3 * i)])
        out.append(encode_jpeg(render_frame(cam, line, DEFAULT.rod.diameter_m, rng), 90))
    return out


class NullSink:
    """Takes what a RecordingWriter takes and drops it."""

    def force(self, *args: Any) -> None:
        pass

    def frame(self, *args: Any) -> None:
        pass

    def close(self) -> None:
        pass


def acquire(sink: Any, seconds: float, batch: int, frames: list[bytes]) -> tuple[float, float]:
    """Run the paced acquisition loop; return (wall s, CPU s) including sink.close()."""
    cpu0, wall0 = time.process_time(), time.perf_counter()
    t0 = time.monotonic_ns()
    end = t0 + int(seconds * 1e9)
    seq = frame = 0
    next_force, next_frame = t0, t0
    rng = np.random.default_rng(1)
    while True:
        now = time.monotonic_ns()
        if now >= end:
            break
        while next_force <= now:
            s = np.arange(seq, seq + batch)
            t = t0 + s * 1_000_000
            counts = rng.integers(0, 1 << 20, batch).astype(np.int32)
            sink.force(t, s, counts, counts * 1e-5)
            seq += batch
            next_force += batch * 1_000_000
        if next_frame <= now:
            sink.frame(now, frames[frame % len(frames)], frame)
            frame += 1
            next_frame += FRAME_PERIOD_NS
        time.sleep(max(min(next_force, next_frame) - time.monotonic_ns(), 0) * 1e-9)
    sink.close()
    return time.perf_counter() - wall0, time.process_time() - cpu0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each run")
    parser.add_argument("--batch", type=int, default=1, help="force samples per delivery")
    parser.add_argument("--dir", type=Path, default=None, help="where to write the recording")
    args = parser.parse_args(argv)

    from sim.recording import RecordingReader, RecordingWriter

    frames = make_frames()
    kb = np.mean([len(f) for f in frames]) / 1e3
    print(f"frames: 1280x720 JPEG q90, {kb:.0f} kB each; force: 1 kHz in batches of {args.batch}")
    wall_ref, cpu_ref = acquire(NullSink(), args.seconds, args.batch, frames)
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        writer = RecordingWriter(Path(tmp) / "bench.mcap")
        wall_rec, cpu_rec = acquire(writer, args.seconds, args.batch, frames)
        size = writer.path.stat().st_size
        with RecordingReader(writer.path) as r:
            t = time.perf_counter()
            force = r.force()
            read_s = time.perf_counter() - t
            n_frames = r.message_count("frames")
    share_ref, share_rec = cpu_ref / wall_ref, cpu_rec / wall_rec
    cost = share_rec - share_ref
    print(f"{'run':<28s} {'wall s':>7s} {'CPU s':>7s} {'share of one core':>18s}")
    print(f"{'reference (no recording)':<28s} {wall_ref:7.2f} {cpu_ref:7.2f} {share_ref:17.1%}")
    print(f"{'recording':<28s} {wall_rec:7.2f} {cpu_rec:7.2f} {share_rec:17.1%}")
    verdict = "meets" if cost < 0.20 else "MISSES"
    print(
        f"recording's own cost: {cost:.1%} of one core ({verdict} the 20 % target); "
        f"recording / reference CPU = {cpu_rec / max(cpu_ref, 1e-9):.1f}x"
    )
    print(
        f"wrote {len(force)} force samples, {n_frames} frames, {size / 1e6:.1f} MB "
        f"({size / 1e6 / wall_rec:.1f} MB/s); dropped frames: {writer.frames_dropped}"
    )
    per_minute_ms = read_s / max(len(force), 1) * 60_000 * 1e3
    print(
        f"reading the force back: {read_s * 1e3:.1f} ms for {len(force)} samples "
        f"(60 s of 1 kHz: about {per_minute_ms:.0f} ms)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
