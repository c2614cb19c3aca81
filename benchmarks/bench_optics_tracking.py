"""The tracker, the wall calibration and the video onset on frames of the physically
based renderer (`sim.optics`), each effect at each strength; and the tracker's speed.

    python benchmarks/bench_optics_tracking.py [--width 1280] [--effects shading,dust]

Per effect and strength: the camera is calibrated on 4 empty-pipe frames (JPEG q90),
then 5 rods are tracked (resting, touching the top, sinusoidal, helical, at mid
height): the centre row's rms and max error against the exact silhouette
(`sim.optics.true_silhouette`), over all columns and over the columns where the
rod's silhouette comes within 2 px of a wall; NaN columns outside the injector; the
pixel size's error. Then two frame sequences: a bump of the rod climbing the wall
to the top (the onset must come within 1 frame of the first frame whose true
silhouette reaches the top, i.e. lies within 0.5 px of the mirror image of its rest
position), and one that climbs only to 0.8 pi ("not reached" is the right answer).

Speed: frames per second of `Tracker.track` on 1280x256 frames, against OpenCV's
JPEG decoding of the same frames, measured in the same run (single-threaded).
"""

from __future__ import annotations

import argparse
import math
import time

import cv2
import numpy as np

from analysis.onset import detect_helical_onset
from analysis.tracking import Tracker
from sim import optics
from sim.camera import CameraModel, decode_jpeg, encode_jpeg
from sim.events import Status
from sim.presets import DEFAULT

ROD_D = DEFAULT.rod.diameter_m
DR = DEFAULT.dr_m
PERIOD_NS = 1e9 * 1001 / 60000


def camera(width: int) -> CameraModel:
    s = 0.305 / 1280
    return CameraModel(width_px=width, height_px=256, field_length_m=width * s)


def shapes(cam: CameraModel) -> dict[str, np.ndarray]:
    x = np.linspace(-0.02, cam.field_start_m + cam.field_length_m + 0.02, int(cam.width_px * 1.3))
    thetas = {
        "rest": np.zeros_like(x),
        "top": np.full_like(x, math.pi),
        "sinusoid": 2.6 * np.sin(2 * np.pi * x / DEFAULT.wavelength_m),
        "helix": 2 * np.pi * x / 0.08,
        "mid": np.full_like(x, math.pi / 2),
    }
    return {k: np.stack([x, DR * np.sin(t), -DR * np.cos(t)]) for k, t in thetas.items()}


def bump(cam: CameraModel, amplitude: float) -> np.ndarray:
    """The rod climbing the wall in a bump in the middle of the view."""
    x = np.linspace(-0.02, cam.field_start_m + cam.field_length_m + 0.02, int(cam.width_px * 1.3))
    centre = cam.field_start_m + 0.55 * cam.field_length_m
    width = 0.25 * cam.field_length_m
    theta = amplitude * np.exp(-(((x - centre) / width) ** 2))
    return np.stack([x, DR * np.sin(theta), -DR * np.cos(theta)])


def shot(img: np.ndarray) -> np.ndarray:
    return decode_jpeg(encode_jpeg(img, 90))


def near_wall_columns(scene: optics.Scene, top: np.ndarray, bottom: np.ndarray) -> np.ndarray:
    cam = scene.camera
    cols = np.arange(cam.width_px)
    r_px = cam.inner_radius_m / cam.pixel_size_m
    roll = math.radians(scene.optics.roll_deg)
    axis = cam.axis_row - (cols - cam.centre_column) * math.tan(roll)
    return ((top - (axis - r_px)) < 2.0) | (((axis + r_px) - bottom) < 2.0)


def accuracy(scene: optics.Scene, tracker: Tracker, rng: np.random.Generator) -> dict[str, float]:
    cam = scene.camera
    errs, near_errs, nan, total = [], [], 0, 0
    for line in shapes(cam).values():
        top, bottom = optics.true_silhouette(scene, line, ROD_D)
        truth = 0.5 * (top + bottom)
        prof = tracker.track(shot(optics.render(scene, line, ROD_D, rng)))
        seen = np.isfinite(truth) & tracker.background.in_field
        seen[-2:] = False  # the image's last columns: the blur's border
        e = prof.centre_row_px[seen] - truth[seen]
        nan += int(np.isnan(e).sum())
        total += int(seen.sum())
        errs.append(e[np.isfinite(e)])
        near = near_wall_columns(scene, top, bottom)[seen]
        near_errs.append(e[near & np.isfinite(e)])
    e = np.concatenate(errs)
    n = np.concatenate(near_errs)
    return {
        "rms": float(np.sqrt(np.mean(e**2))),
        "max": float(np.abs(e).max()),
        "wall_rms": float(np.sqrt(np.mean(n**2))) if n.size else math.nan,
        "wall_max": float(np.abs(n).max()) if n.size else math.nan,
        "nan_pct": 100.0 * nan / max(total, 1),
    }


def true_onset_frame(scene: optics.Scene, amplitudes: np.ndarray) -> tuple[int | None, float]:
    """First frame whose true silhouette reaches the mirror image of the rest position
    within 0.5 px, and the rest offset."""
    cam = scene.camera
    cols = np.arange(cam.width_px)
    axis = cam.axis_row
    below = []
    for a in amplitudes:
        top, bottom = optics.true_silhouette(scene, bump(cam, float(a)), ROD_D)
        below.append(0.5 * (top + bottom) - axis)
    below_arr = np.array(below)
    inside = cols > 0.1 * cam.width_px
    rest = float(np.nanmedian(below_arr[0][inside]))
    height = np.nanmax(-below_arr[:, inside] / rest, axis=1)
    hit = np.flatnonzero(height >= 1 - 0.5 / rest)
    return (int(hit[0]) if hit.size else None), rest


def onset_error(
    scene: optics.Scene, tracker: Tracker, rng: np.random.Generator, top_amplitude: float
) -> tuple[str, int | None, int | None]:
    """(status, detected frame, true frame) for a sequence climbing to `top_amplitude`."""
    amplitudes = np.concatenate(
        [np.zeros(4), np.linspace(0.0, top_amplitude, 12)[1:], np.full(4, top_amplitude)]
    )
    times = (5e9 + np.arange(amplitudes.size) * PERIOD_NS).astype(np.int64)
    profiles = [
        tracker.track(shot(optics.render(scene, bump(scene.camera, float(a)), ROD_D, rng)))
        for a in amplitudes
    ]
    onset = detect_helical_onset(profiles, times, rest_frames=4, min_rest_columns=20)
    truth, _ = true_onset_frame(scene, amplitudes)
    return onset.status, onset.frame_index, truth


def speed(width: int) -> tuple[float, float, float]:
    cv2.setNumThreads(1)
    cam = camera(width)
    rng = np.random.default_rng(0)
    results = []
    for name in ("fresnel", "all"):
        scene = optics.make_scene(cam, optics.EFFECTS[name][0])
        bgs = [shot(optics.render(scene, None, ROD_D, rng)) for _ in range(2)]
        tracker = Tracker.from_background_frames(bgs, 12e-3, rod_diameter_m=ROD_D, nominal=cam)
        jpegs = [encode_jpeg(optics.render(scene, s, ROD_D, rng), 90) for s in shapes(cam).values()]
        images = [decode_jpeg(j) for j in jpegs]
        tracker.track(images[0])
        n = 300
        t0 = time.perf_counter()
        for k in range(n):
            decode_jpeg(jpegs[k % len(jpegs)])
        decode = (time.perf_counter() - t0) / n
        t0 = time.perf_counter()
        for k in range(n):
            tracker.track(images[k % len(images)])
        results.append((time.perf_counter() - t0) / n)
    return decode, results[0], results[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=1280, help="image width (px) for accuracy")
    parser.add_argument("--effects", default=",".join(optics.EFFECTS), help="comma-separated")
    args = parser.parse_args()
    cam = camera(args.width)
    rng = np.random.default_rng(1)
    print(
        f"accuracy on {cam.width_px}x{cam.height_px} frames (pixel {cam.pixel_size_m * 1e6:.1f} um,"
        f" D = 12 mm), JPEG q90; onset: detected - true frame"
    )
    print(
        "| effect | strength | rms px | max px | rms px, walls | max px, walls | NaN % "
        "| pixel size % | onset (frames) | to 0.8 pi |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in args.effects.split(","):
        for k, opt in enumerate(optics.EFFECTS[name]):
            scene = optics.make_scene(cam, opt)
            bgs = [shot(optics.render(scene, None, ROD_D, rng)) for _ in range(4)]
            tracker = Tracker.from_background_frames(bgs, 12e-3, rod_diameter_m=ROD_D, nominal=cam)
            pix = 100 * (tracker.camera.pixel_size_m / cam.pixel_size_m - 1)
            acc = accuracy(scene, tracker, rng)
            status, found, truth = onset_error(scene, tracker, rng, math.pi)
            if status == Status.FOUND and found is not None and truth is not None:
                onset = f"{found - truth:+d}"
            else:
                onset = status
            status2, _, truth2 = onset_error(scene, tracker, rng, 0.8 * math.pi)
            never = "not reached" if status2 == Status.NOT_REACHED and truth2 is None else status2
            print(
                f"| {name} | {k + 1} | {acc['rms']:.3f} | {acc['max']:.3f} | "
                f"{acc['wall_rms']:.3f} | {acc['wall_max']:.3f} | {acc['nan_pct']:.2f} | "
                f"{pix:+.2f} | {onset} | {never} |",
                flush=True,
            )
    decode, base, full = speed(1280)
    print()
    print("speed, 1280x256, one core (reference: JPEG decode of the same frame)")
    print(f"JPEG decode           {decode * 1e3:7.3f} ms/frame")
    for label, t in (("tracker, clean", base), ("tracker, all effects", full)):
        print(
            f"{label:21s} {t * 1e3:7.3f} ms/frame = {1 / t:6.0f} frames/s = "
            f"{t / decode:5.2f} x decode (target >= 500 frames/s: "
            f"{'met' if 1 / t >= 500 else 'NOT met'})"
        )


if __name__ == "__main__":
    main()
