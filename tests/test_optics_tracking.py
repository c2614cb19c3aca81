"""The tracker, the wall calibration and the video onset on the physically based
renderer (`sim.optics`): every effect at every strength, against the exact silhouette.

Frames are 320x256 with the default camera's pixel size (the 76 mm next to the
injector), so that the optics near the walls are those of the 1280x256 view.
"""

import dataclasses
import functools
import math

import numpy as np
import pytest

from analysis.onset import detect_helical_onset
from analysis.tracking import Tracker
from sim import optics
from sim.camera import CameraModel, decode_jpeg, encode_jpeg
from sim.events import Status
from sim.presets import DEFAULT

ROD_D = DEFAULT.rod.diameter_m
DR = DEFAULT.dr_m
S = 0.305 / 1280
CAM = CameraModel(width_px=320, height_px=256, field_length_m=320 * S)
X = np.linspace(-0.02, CAM.field_start_m + CAM.field_length_m + 0.02, 420)
PERIOD_NS = 1e9 * 1001 / 60000

KNOWN_GAPS = {
    ("chalk", 1): "chalk blotches over both edges of a column and its neighbours: 0.15 px rms",
    ("chalk", 2): "chalk blotches over both edges of a column and its neighbours: 0.26 px rms",
    ("low_contrast", 2): "front light 0.7 of the back-light: the outer edge at the wall is "
    "lost, the model's width of a rod crossing in depth is not its own: 0.31 px rms",
}
"""Effect strengths the tracker does not yet meet (strict: a fix makes them XPASS)."""

CASES = [
    pytest.param(
        name,
        k,
        id=f"{name}-{k + 1}",
        marks=(
            [pytest.mark.xfail(strict=True, reason=KNOWN_GAPS[(name, k)])]
            if (name, k) in KNOWN_GAPS
            else []
        )
        # fast tier: the strongest of each effect but motion blur (sub-frames: 8 s a case)
        + ([pytest.mark.slow] if k < len(levels) - 1 or name == "motion" else []),
    )
    for name, levels in optics.EFFECTS.items()
    if name != "all"
    for k in range(len(levels))
]


def rod(theta: np.ndarray) -> np.ndarray:
    return np.stack([X, DR * np.sin(theta), -DR * np.cos(theta)])


def shot(img: np.ndarray) -> np.ndarray:
    return decode_jpeg(encode_jpeg(img, 90))


@functools.cache  # each calibration once: the onset films reuse them
def scene_and_tracker(name: str, k: int) -> tuple[optics.Scene, Tracker]:
    scene = optics.make_scene(CAM, optics.EFFECTS[name][k])
    rng = np.random.default_rng(k)
    bgs = [shot(optics.render(scene, None, ROD_D, rng)) for _ in range(3)]
    return scene, Tracker.from_background_frames(bgs, 12e-3, rod_diameter_m=ROD_D, nominal=CAM)


def test_fresnel_darkening_of_the_empty_pipe_matches_the_measured_numbers():
    # Facts file: about 0.86 on the axis, 0.6 at 1.3 px and 0.4 at 0.5 px from the wall.
    tables = optics.ray_tables(CameraModel(), optics.BASE)
    h = tables.h0 + tables.dh * np.arange(tables.background.size)
    cam = CameraModel()
    at = lambda d_px: float(  # noqa: E731
        np.interp(cam.inner_radius_m - d_px * cam.pixel_size_m, h, tables.background)
    )
    assert at(cam.inner_radius_m / cam.pixel_size_m) == pytest.approx(0.863, abs=0.005)
    assert at(1.3) == pytest.approx(0.6, abs=0.03)
    assert at(0.5) == pytest.approx(0.4, abs=0.03)
    # Grazing the outer surface nothing enters the glass; outside the pipe all light passes.
    assert tables.background[1] < 0.2
    assert tables.background[0] == 1.0
    # The renderer's empty pipe is these tables times the back-light.
    scene = optics.make_scene(CAM, dataclasses.replace(optics.BASE, noise_dn=0, shot_noise=0))
    img = optics.radiance(scene, None, ROD_D)
    assert img[int(CAM.axis_row), 200] == pytest.approx(215 * 0.863, rel=0.005)


def test_true_silhouette_is_the_rendered_rod():
    scene = optics.make_scene(CAM, dataclasses.replace(optics.BASE, blur_px=0, noise_dn=0))
    line = rod(np.full_like(X, 0.7))
    top, bottom = optics.true_silhouette(scene, line, ROD_D)
    cover = optics.radiance(scene, line, ROD_D) < 0.5 * optics.radiance(scene, None, ROD_D)
    cols = np.arange(100, 300)
    rows = cover[:, cols].sum(axis=0)
    assert np.abs(rows - (bottom[cols] - top[cols])).max() < 1.01
    u, v, half = CAM.project_tube(line, ROD_D / 2)  # refraction as sim.camera models it
    expected = np.interp(cols, u, v)
    assert np.abs(0.5 * (top + bottom)[cols] - expected).max() < 0.05
    assert np.abs((bottom - top)[cols] - 2 * np.interp(cols, u, half)).max() < 0.1


def test_rendered_edges_are_where_the_silhouette_is():
    # A flat rod's edge pixel is covered by the silhouette's fraction of it, also when
    # the edge lies within 1/8 px of the pixel's border (no ray of the base sampling
    # falls on the rod there: the pixel and its neighbours are sampled more finely).
    scene = optics.make_scene(CAM, dataclasses.replace(optics.BASE, blur_px=0, noise_dn=0))
    empty = optics.radiance(scene, None, ROD_D)
    col = 160
    for theta in (0.0, 0.3, 2.0):
        line = rod(np.full_like(X, theta))
        top, _ = optics.true_silhouette(scene, line, ROD_D)
        img = optics.radiance(scene, line, ROD_D)
        i = int(np.floor(top[col] + 0.5))  # the pixel holding the edge
        inside = img[i + 2, col]
        covered = (empty[i, col] - img[i, col]) / (empty[i, col] - inside)
        assert i + 0.5 - covered == pytest.approx(top[col], abs=0.04)


def test_tracking_a_frame_does_not_depend_on_the_frames_before():
    # The column kernel once read rows beyond a column's band (other columns' values,
    # or whatever memory held): results then depended on what ran before.
    scene, tracker = scene_and_tracker("fresnel", 0)
    rng = np.random.default_rng(3)
    frames = [
        shot(optics.render(scene, rod(np.full_like(X, t)), ROD_D, rng)) for t in (0.0, 2.0, math.pi)
    ]
    first = tracker.track(frames[0])
    for frame in frames[1:]:
        tracker.track(frame)
    again = tracker.track(frames[0])
    np.testing.assert_array_equal(first.centre_row_px, again.centre_row_px)
    np.testing.assert_array_equal(first.status, again.status)


@pytest.mark.parametrize(("name", "k"), CASES)
def test_tracker_and_calibration_hold_under_each_effect(name, k):
    scene, tracker = scene_and_tracker(name, k)
    assert tracker.calibration.walls == "optics"
    assert tracker.camera.pixel_size_m == pytest.approx(S, rel=0.005)
    rng = np.random.default_rng(100 + k)
    errors, near, nan, total = [], [], 0, 0
    for theta in (0.0, math.pi, None):
        shape = 2.6 * np.sin(2 * np.pi * X / 0.147) if theta is None else np.full_like(X, theta)
        line = rod(shape)
        top, bottom = optics.true_silhouette(scene, line, ROD_D)
        truth = 0.5 * (top + bottom)
        prof = tracker.track(shot(optics.render(scene, line, ROD_D, rng)))
        seen = np.isfinite(truth) & tracker.background.in_field
        seen[-2:] = False
        err = prof.centre_row_px[seen] - truth[seen]
        nan += int(np.isnan(err).sum())
        total += int(seen.sum())
        errors.append(err[np.isfinite(err)])
        if theta is not None:  # resting on the bottom, touching the top: within 2 px
            near.append(err[np.isfinite(err)])
    e = np.concatenate(errors)
    n = np.concatenate(near)
    assert np.sqrt(np.mean(e**2)) <= 0.15
    assert np.abs(e).max() <= 0.5
    assert np.sqrt(np.mean(n**2)) <= 0.15
    assert nan / total < 0.01


def bump(amplitude: float) -> np.ndarray:
    centre = CAM.field_start_m + 0.55 * CAM.field_length_m
    theta = amplitude * np.exp(-(((X - centre) / (0.25 * CAM.field_length_m)) ** 2))
    return rod(theta)


def film(name: str, k: int, amplitudes: np.ndarray):
    scene, tracker = scene_and_tracker(name, k)
    rng = np.random.default_rng(7)
    profiles = [
        tracker.track(shot(optics.render(scene, bump(float(a)), ROD_D, rng))) for a in amplitudes
    ]
    times = (5e9 + np.arange(amplitudes.size) * PERIOD_NS).astype(np.int64)
    return scene, profiles, times


def true_first_frame(scene: optics.Scene, amplitudes: np.ndarray) -> int | None:
    """The first frame whose true silhouette lies within 0.5 px of the mirror image of
    its rest position (the rod at the top of the pipe)."""
    below = []
    for a in amplitudes:
        top, bottom = optics.true_silhouette(scene, bump(float(a)), ROD_D)
        below.append(0.5 * (top + bottom) - CAM.axis_row)
    below = np.array(below)[:, 40:]
    rest = float(np.nanmedian(below[0]))
    hit = np.flatnonzero(np.nanmax(-below / rest, axis=1) >= 1 - 0.5 / rest)
    return int(hit[0]) if hit.size else None


FAST_ONSET = {"fresnel", "shading", "dust", "specular"}
"""The onset cases of the fast tier; the other effects (motion blur: 25 s) in the slow tier."""

STRONGEST = [
    pytest.param(n, len(v) - 1, id=n, marks=[] if n in FAST_ONSET else [pytest.mark.slow])
    for n, v in optics.EFFECTS.items()
    if n != "all"
]


@pytest.mark.parametrize(("name", "k"), STRONGEST)
def test_onset_within_one_frame_under_each_effect(name, k):
    # Rest, a climb over 10 frames to the top, held: the snap of helical initiation.
    amplitudes = np.concatenate([np.zeros(3), np.linspace(0, math.pi, 11)[1:], np.full(3, math.pi)])
    scene, profiles, times = film(name, k, amplitudes)
    onset = detect_helical_onset(profiles, times, rest_frames=3, min_rest_columns=20)
    truth = true_first_frame(scene, amplitudes)
    assert truth is not None
    assert onset.status == Status.FOUND
    assert abs(onset.frame_index - truth) <= 1


@pytest.mark.parametrize(("name", "k"), [("shading", 2), ("low_contrast", 2), ("fresnel", 0)])
def test_not_reached_when_the_rod_stops_short_of_the_top(name, k):
    amplitudes = np.concatenate(
        [np.zeros(3), np.linspace(0, 0.8 * math.pi, 7)[1:], np.full(3, 0.8 * math.pi)]
    )
    scene, profiles, times = film(name, k, amplitudes)
    assert true_first_frame(scene, amplitudes) is None
    onset = detect_helical_onset(profiles, times, rest_frames=3, min_rest_columns=20)
    assert onset.status == Status.NOT_REACHED
