"""Speed of the tracker (target: >= 500 frames/s on one core, 1280x256) and of the
renderer (the camera emulator must keep up with 59.94 fps).

    python benchmarks/bench_tracking.py [--frames 400]

The reference, measured in the same run on the same frames, is OpenCV's JPEG
decoding of a frame (work every frame of a recording costs anyway): the tracker's
cost is printed as a multiple of it, and as frames per second. Single-threaded:
OpenCV is limited to one thread, numba kernels are serial.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from analysis.tracking import Tracker
from sim.camera import CameraModel, decode_jpeg, encode_jpeg, render_background, render_frame
from sim.model import FRAME_RATE_HZ
from sim.presets import DEFAULT


def shapes(n: int) -> list[np.ndarray]:
    """Rods from resting through sinusoidal to helical, on the wall."""
    x = np.linspace(-0.01, 0.31, 640)
    out = []
    for i in range(n):
        growth = i / max(n - 1, 1)
        theta = (0.3 + 2.7 * growth) * np.sin(2 * np.pi * x / 0.147 + i) + growth * 40 * x
        out.append(np.stack([x, DEFAULT.dr_m * np.sin(theta), -DEFAULT.dr_m * np.cos(theta)]))
    return out


def per_call_s(fn, items, repeat: int) -> float:
    fn(items[0])  # warm-up (numba compile, caches)
    t0 = time.perf_counter()
    for k in range(repeat):
        fn(items[k % len(items)])
    return (time.perf_counter() - t0) / repeat


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400, help="tracked frames to time")
    args = parser.parse_args()
    cv2.setNumThreads(1)

    cam = CameraModel.for_case(DEFAULT)
    rng = np.random.default_rng(0)
    d = DEFAULT.rod.diameter_m
    lines = shapes(16)
    jpegs = [encode_jpeg(render_frame(cam, line, d, rng), 75) for line in lines]
    images = [decode_jpeg(j) for j in jpegs]
    backgrounds = [decode_jpeg(encode_jpeg(render_background(cam, rng), 75)) for _ in range(8)]
    tracker = Tracker.from_background_frames(backgrounds, 12e-3, rod_diameter_m=d, nominal=cam)

    decode_s = per_call_s(decode_jpeg, jpegs, args.frames)
    track_s = per_call_s(tracker.track, images, args.frames)
    render_s = per_call_s(lambda line: render_frame(cam, line, d, rng), lines, 60)
    encode_s = per_call_s(lambda img: encode_jpeg(img, 75), images, 120)
    period_s = 1 / FRAME_RATE_HZ

    print(f"frames {cam.width_px}x{cam.height_px}, {args.frames} tracked")
    print(f"reference: JPEG decode      {decode_s * 1e3:7.3f} ms/frame")
    print(
        f"tracker                     {track_s * 1e3:7.3f} ms/frame = {1 / track_s:7.0f} frames/s"
        f" = {track_s / decode_s:5.2f} x decode   (target >= 500 frames/s: "
        f"{'met' if 1 / track_s >= 500 else 'NOT met'})"
    )
    print(
        f"renderer + JPEG encode      {(render_s + encode_s) * 1e3:7.3f} ms/frame = "
        f"{(render_s + encode_s) / period_s:5.2f} x the 59.94 fps frame period"
        f" = {(render_s + encode_s) / decode_s:5.1f} x decode"
    )


if __name__ == "__main__":
    main()
