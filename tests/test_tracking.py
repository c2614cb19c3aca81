"""The tracker on rendered frames whose truth is known: calibration, accuracy, NaNs."""

import dataclasses
import math
import zlib

import numpy as np
import pytest

from analysis.errors import AnalysisError, CalibrationError
from analysis.tracking import (
    AMBIGUOUS,
    BAD_WIDTH,
    NOT_SEEN,
    OK,
    OUTSIDE,
    Calibration,
    Tracker,
    average_frames,
    background_ahead_of_tip,
    calibrate,
    track_frame,
)
from sim.camera import CameraModel, decode_jpeg, encode_jpeg, render_background, render_frame
from sim.presets import DEFAULT, paper_case

ROD_D = DEFAULT.rod.diameter_m
DR = DEFAULT.dr_m
X = np.linspace(-0.02, 0.32, 1500)


def wall_shape(theta, x=X, dr=DR):
    return np.stack([x, dr * np.sin(theta), -dr * np.cos(theta)])


SHAPES = {
    "resting": np.zeros_like(X),
    "top": np.full_like(X, math.pi),
    "near_top": np.full_like(X, 0.93 * math.pi),
    "side": np.full_like(X, math.pi / 2),
    "sinusoid": 2.6 * np.sin(2 * np.pi * X / DEFAULT.wavelength_m),
    "helix": 2 * np.pi * X / 0.08,
}


def camera_frames(cam, shape, rng, *, quality=75, noise=2.5, blur=1.2, n_background=8):
    """Background frames and one frame of `shape`, noisy, blurred and JPEG-compressed."""

    def film(img):
        return decode_jpeg(encode_jpeg(img, quality))

    bgs = [
        film(render_background(cam, rng, noise=noise, blur_px=blur)) for _ in range(n_background)
    ]
    frame = film(render_frame(cam, shape, ROD_D, rng, noise=noise, blur_px=blur))
    return bgs, frame


def silhouette_truth(cam, shape):
    u, v, _ = cam.project_tube(shape, ROD_D / 2)
    return np.interp(np.arange(cam.width_px), u, v)


# An off-nominal real camera: shifted, tilted, a little zoomed.
ACTUAL = CameraModel(
    field_start_m=-0.0073, field_length_m=0.3021, axis_row_px=121.3, tilt_rad=0.004
)
NOMINAL = CameraModel()


def test_calibration_recovers_the_camera():
    rng = np.random.default_rng(5)
    bgs, _ = camera_frames(ACTUAL, wall_shape(SHAPES["resting"]), rng)
    cal = calibrate(average_frames(bgs), 12e-3, nominal=NOMINAL)
    cam = cal.camera
    assert cal.x_reference == "injector_edge"
    assert cam.pixel_size_m == pytest.approx(ACTUAL.pixel_size_m, rel=1.5e-3)
    assert cam.axis_row == pytest.approx(ACTUAL.axis_row, abs=0.05)
    assert cam.tilt_rad == pytest.approx(ACTUAL.tilt_rad, abs=1e-4)
    assert cam.field_start_m == pytest.approx(ACTUAL.field_start_m, abs=0.2 * ACTUAL.pixel_size_m)
    assert cal.wall_residual_px < 0.1
    # Pixel -> world with the fitted model agrees with the actual one: rows within
    # 0.05 px, columns within 1 px at the far end (a 1e-3 error of the scale).
    pts = wall_shape(SHAPES["sinusoid"])[:, ::50]
    du, dv = cam.world_to_pixel(pts) - ACTUAL.world_to_pixel(pts)
    assert np.abs(dv).max() < 0.05
    assert np.abs(du).max() < 1.0


def test_calibration_serialises():
    rng = np.random.default_rng(6)
    bgs, _ = camera_frames(NOMINAL, wall_shape(SHAPES["resting"]), rng, n_background=2)
    cal = calibrate(average_frames(bgs), 12e-3)
    assert Calibration.from_json(cal.to_json()) == cal
    with pytest.raises(AnalysisError, match="not a calibration JSON"):
        Calibration.from_json("{}")


def test_calibration_without_the_injector_edge_uses_the_nominal_offset():
    cam = CameraModel(field_start_m=0.0, field_length_m=0.30)
    rng = np.random.default_rng(7)
    bgs, _ = camera_frames(cam, wall_shape(SHAPES["resting"]), rng, n_background=2)
    cal = calibrate(average_frames(bgs), 12e-3, nominal=cam)
    assert cal.x_reference == "nominal"
    assert cal.camera.field_start_m == 0.0
    with pytest.raises(CalibrationError, match="injector's edge"):
        calibrate(average_frames(bgs), 12e-3)


def test_calibration_fails_in_one_line_without_a_pipe():
    with pytest.raises(CalibrationError, match="pipe walls not found"):
        calibrate(np.full((256, 1280), 180.0), 12e-3)


FAST_ACCURACY = {("helix", "side"), ("near_top", "top")}
"""The accuracy cases of the fast tier; the rest of the matrix runs in the slow tier."""


@pytest.mark.parametrize(
    ("name", "view"),
    [
        pytest.param(
            n, v, id=f"{n}-{v}", marks=[] if (n, v) in FAST_ACCURACY else [pytest.mark.slow]
        )
        for n in sorted(SHAPES)
        for v in ("side", "top")
    ],
)
def test_tracking_accuracy_on_noisy_blurred_jpeg_frames(view, name):
    cam = dataclasses.replace(ACTUAL, view=view)
    rng = np.random.default_rng(zlib.crc32(f"{view}-{name}".encode()))  # not hash(): salted
    shape = wall_shape(SHAPES[name])
    bgs, frame = camera_frames(cam, shape, rng)
    tracker = Tracker.from_background_frames(
        bgs, 12e-3, rod_diameter_m=ROD_D, nominal=dataclasses.replace(NOMINAL, view=view)
    )
    prof = tracker.track(frame)
    assert prof.view == view
    ok = prof.valid
    assert ok.sum() > 1200  # all but the injector's columns and the drawn rod's end
    err = prof.centre_row_px[ok] - silhouette_truth(cam, shape)[ok]
    assert np.sqrt(np.mean(err**2)) <= 0.15
    assert np.abs(err).max() < 0.6
    # Heights in metres, through the fitted camera and the silhouette model.
    depth = shape[1] if view == "side" else -shape[2]
    truth_height = shape[2] if view == "side" else shape[1]
    cols = np.arange(cam.width_px)
    x_m, height = prof.positions_m(
        tracker.camera,
        depth_m=np.interp(cols, tracker.camera.x_to_column(shape[0]), depth),
        rod_radius_m=ROD_D / 2,
    )
    expected = np.interp(x_m, shape[0], truth_height)
    assert np.sqrt(np.mean((height[ok] - expected[ok]) ** 2)) < 0.25 * cam.pixel_size_m


def test_other_pipes_and_views():
    case = paper_case(21.7e-3)
    cam = CameraModel.for_case(case)
    rng = np.random.default_rng(11)
    shape = wall_shape(SHAPES["sinusoid"], dr=case.dr_m)
    bgs, frame = camera_frames(cam, shape, rng)
    tracker = Tracker.from_background_frames(bgs, 21.7e-3, rod_diameter_m=ROD_D, nominal=cam)
    prof = tracker.track(frame)
    err = prof.centre_row_px[prof.valid] - silhouette_truth(cam, shape)[prof.valid]
    assert prof.valid.sum() > 1200
    assert np.sqrt(np.mean(err**2)) <= 0.15


def test_unseen_columns_and_implausible_widths_give_nan():
    cam = NOMINAL
    rng = np.random.default_rng(12)
    short = wall_shape(np.zeros(200), np.linspace(-0.01, 0.15, 200))
    bgs, frame = camera_frames(cam, short, rng)
    tracker = Tracker.from_background_frames(bgs, 12e-3, rod_diameter_m=ROD_D, nominal=cam)
    prof = tracker.track(frame)
    x = tracker.camera.column_to_x(np.arange(cam.width_px))
    beyond = x > 0.155
    assert np.all(np.isnan(prof.centre_row_px[beyond]))
    assert np.all(prof.status[beyond] == NOT_SEEN)
    assert np.all(prof.status[x < -0.0005] == OUTSIDE)
    assert np.all(prof.status[(x > 0.005) & (x < 0.145)] == OK)

    # A rod twice as thick is not this rod.
    thick = render_frame(cam, wall_shape(np.full_like(X, 1.2)), 2 * ROD_D, rng)
    prof = tracker.track(thick)
    assert np.all(np.isnan(prof.centre_row_px[x > 0.01]))
    assert np.mean(prof.status[x > 0.01] == BAD_WIDTH) > 0.95

    # Two strands in the same columns (e.g. crossing turns): ambiguous, not a guess.
    both = render_frame(cam, wall_shape(np.full_like(X, 0.0)), ROD_D, rng, noise=0)
    top = render_frame(cam, wall_shape(np.full_like(X, math.pi)), ROD_D, rng, noise=0)
    two = np.minimum(both, top)
    prof = tracker.track(two)
    assert np.all(np.isnan(prof.centre_row_px[x > 0.01]))
    assert np.all(prof.status[x > 0.01] == AMBIGUOUS)

    # The empty pipe: nothing seen anywhere.
    assert np.all(np.isnan(tracker.track(bgs[0]).centre_row_px))


def test_track_frame_with_a_raw_background_equals_the_tracker():
    rng = np.random.default_rng(13)
    shape = wall_shape(SHAPES["helix"])
    bgs, frame = camera_frames(NOMINAL, shape, rng, n_background=3)
    tracker = Tracker.from_background_frames(bgs, 12e-3, nominal=NOMINAL)
    a = tracker.track(frame)
    b = track_frame(frame, average_frames(bgs), tracker.camera)
    np.testing.assert_array_equal(a.centre_row_px, b.centre_row_px)
    with pytest.raises(AnalysisError, match=r"frame has shape \(10, 10\)"):
        tracker.track(np.zeros((10, 10), np.uint8))
    with pytest.raises(AnalysisError, match="no background frames"):
        average_frames([])


def test_background_ahead_of_the_tip_when_the_rod_is_always_in_view():
    cam = NOMINAL
    rng = np.random.default_rng(14)
    lengths = 0.01 + 0.0033 * np.arange(100)  # 0.2 m/s from l = 1 cm: never an empty frame
    frames = (
        (render_frame(cam, wall_shape(np.zeros(300), np.linspace(-0.02, ln, 300)), ROD_D, rng), ln)
        for ln in lengths
    )
    bg = background_ahead_of_tip(frames, cam)
    clean = render_background(cam, rng, noise=0.0)
    x = cam.column_to_x(np.arange(cam.width_px))
    ahead = x > 0.02
    assert np.abs(bg[:, ahead] - clean[:, ahead]).max() < 6  # a few frames of 2 DN noise
    assert np.abs(bg[:, x > 0.001] - clean[:, x > 0.001]).mean() < 1.5
    tracker = Tracker(calibrate(bg, 12e-3, nominal=cam), bg, rod_diameter_m=ROD_D)
    shape = wall_shape(SHAPES["sinusoid"])
    prof = tracker.track(render_frame(cam, shape, ROD_D, rng))
    err = prof.centre_row_px[prof.valid] - silhouette_truth(cam, shape)[prof.valid]
    assert prof.valid.sum() > 1200 and np.sqrt(np.mean(err**2)) <= 0.15
