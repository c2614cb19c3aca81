"""Helical initiation from a top view alone: refraction tells theta from pi - theta."""

import math

import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.topview import branch_table, detect_top_view_onset, theta_from_top_view
from analysis.tracking import Tracker
from sim import optics
from sim.camera import CameraModel, decode_jpeg, encode_jpeg
from sim.events import Status
from sim.presets import DEFAULT

ROD_D = DEFAULT.rod.diameter_m
DR = DEFAULT.dr_m
S = 0.305 / 1280
CAM = CameraModel(view="top", width_px=320, height_px=256, field_length_m=320 * S)
X = np.linspace(-0.02, CAM.field_start_m + CAM.field_length_m + 0.02, 420)


def shot(img):
    return decode_jpeg(encode_jpeg(img, 90))


def rod(theta):
    return np.stack([X, DR * np.sin(theta), -DR * np.cos(theta)])


@pytest.fixture(scope="module")
def rig():
    scene = optics.make_scene(CAM, optics.EFFECTS["shading"][1])
    rng = np.random.default_rng(3)
    bgs = [shot(optics.render(scene, None, ROD_D, rng)) for _ in range(3)]
    return scene, Tracker.from_background_frames(bgs, 12e-3, rod_diameter_m=ROD_D, nominal=CAM)


def test_the_branches_differ_in_width_by_many_tracker_errors():
    th, off, wid = branch_table(
        CameraModel(view="top"), ROD_D, np.array([0, 1.0, math.pi - 1.0, math.pi])
    )
    assert off[0] == pytest.approx(0, abs=1e-9) and off[3] == pytest.approx(0, abs=1e-9)
    assert wid[3] - wid[0] > 1.2  # top 13.97 px, bottom 12.63 px, both at y = 0
    assert wid[2] - wid[1] > 2.5  # 57 and 123 degrees
    with pytest.raises(AnalysisError, match="top view"):
        branch_table(CameraModel(), ROD_D)


@pytest.mark.parametrize("theta", [0.0, 0.6, 1.2, 2.0, 2.6, 3.0, math.pi])
def test_theta_is_recovered_from_a_top_view(rig, theta):
    scene, tracker = rig
    prof = tracker.track(
        shot(optics.render(scene, rod(np.full_like(X, theta)), ROD_D, np.random.default_rng(4)))
    )
    est = theta_from_top_view(prof, tracker.camera, ROD_D)[40:]
    assert np.nanmedian(np.abs(np.angle(np.exp(1j * (est - theta))))) < 0.1


def bump(a):
    centre = CAM.field_start_m + 0.55 * CAM.field_length_m
    return rod(a * np.exp(-(((X - centre) / (0.25 * CAM.field_length_m)) ** 2)))


@pytest.mark.parametrize(
    ("top", "expected"), [(math.pi, Status.FOUND), (0.8 * math.pi, Status.NOT_REACHED)]
)
def test_top_view_onset(rig, top, expected):
    scene, tracker = rig
    amplitudes = np.concatenate([np.zeros(2), np.linspace(0, top, 11)[1:], np.full(3, top)])
    rng = np.random.default_rng(5)
    profiles = [tracker.track(shot(optics.render(scene, bump(a), ROD_D, rng))) for a in amplitudes]
    times = (np.arange(amplitudes.size) * 1e9 / 59.94).astype(np.int64)
    onset = detect_top_view_onset(profiles, times, tracker.camera, ROD_D)
    assert onset.status == expected
    if expected == Status.FOUND:
        truth = int(np.argmax(np.abs(amplitudes - math.pi) <= 0.12))
        assert abs(onset.frame_index - truth) <= 1
