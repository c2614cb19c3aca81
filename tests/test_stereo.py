"""Two cameras (side and top), each calibrated on its own empty pipe: the 3-D
centreline and theta(s) of the rod, against the rendered truth."""

import functools
import math

import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.stereo import reconstruct, rms_distance_m
from analysis.tracking import Tracker
from sim import optics
from sim.camera import CameraModel, decode_jpeg, encode_jpeg
from sim.presets import DEFAULT

ROD_D = DEFAULT.rod.diameter_m
DR = DEFAULT.dr_m
S = 0.305 / 1280
SIDE = CameraModel(width_px=320, height_px=256, field_length_m=320 * S)
TOP = CameraModel(
    view="top",
    width_px=320,
    height_px=256,
    field_start_m=-0.004,
    field_length_m=320 * S * 1.01,
    axis_row_px=125.0,
)
X = np.linspace(-0.02, 0.1, 500)


def shot(img):
    return decode_jpeg(encode_jpeg(img, 90))


def tracker(scene):
    rng = np.random.default_rng(1)
    bgs = [shot(optics.render(scene, None, ROD_D, rng)) for _ in range(3)]
    return Tracker.from_background_frames(bgs, 12e-3, rod_diameter_m=ROD_D, nominal=scene.camera)


@functools.cache
def two_cameras() -> tuple[optics.Scene, optics.Scene, Tracker, Tracker]:
    """The side and top scenes and their trackers: the same for every case, built once."""
    look = optics.EFFECTS["shading"][1]
    side_scene, top_scene = optics.make_scene(SIDE, look), optics.make_scene(TOP, look)
    return side_scene, top_scene, tracker(side_scene), tracker(top_scene)


@pytest.mark.parametrize(
    "theta",
    [
        pytest.param(2 * np.pi * X / 0.05, id="helix"),
        pytest.param(2.6 * np.sin(2 * np.pi * X / 0.147), id="sinusoid"),
        pytest.param(np.full_like(X, math.pi), id="top"),
    ],
)
def test_two_cameras_reconstruct_the_rod_within_half_a_millimetre(theta):
    line = np.stack([X, DR * np.sin(theta), -DR * np.cos(theta)])
    side_scene, top_scene, side_tr, top_tr = two_cameras()
    rng = np.random.default_rng(2)
    side = side_tr.track(shot(optics.render(side_scene, line, ROD_D, rng)))
    top = top_tr.track(shot(optics.render(top_scene, line, ROD_D, rng)))
    rec = reconstruct(side, side_tr.camera, top, top_tr.camera, ROD_D)
    seen = np.isfinite(rec.y_m) & (rec.x_m > 0.002)
    assert seen.sum() > 250
    rms = rms_distance_m(rec, line)
    assert rms < 0.5e-3
    assert rms < 0.1e-3  # what it does: tens of micrometres
    true_theta = np.interp(rec.x_m[seen], X, theta)
    dtheta = np.angle(np.exp(1j * (rec.theta_rad[seen] - true_theta)))
    assert np.sqrt(np.mean(dtheta**2)) < 0.05


def test_reconstruct_needs_a_side_and_a_top_view():
    scene = optics.make_scene(SIDE)
    tr = tracker(scene)
    prof = tr.track(shot(optics.render(scene, None, ROD_D, np.random.default_rng(0))))
    with pytest.raises(AnalysisError, match="need a side and a top view"):
        reconstruct(prof, tr.camera, prof, tr.camera, ROD_D)
