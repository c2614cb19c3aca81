"""Helical initiation from video on synthetic sequences whose truth is known."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from analysis import pipeline
from analysis.errors import AnalysisError
from analysis.onset import detect_helical_onset
from analysis.pipeline import InjectedLength, list_runs, video_onset
from analysis.tracking import Tracker
from sim.camera import CameraModel, decode_jpeg, encode_jpeg, render_background, render_frame
from sim.events import Status
from sim.presets import DEFAULT
from sim.recording import RecordingWriter
from sim.recording.metadata import case_record

ROD_D = DEFAULT.rod.diameter_m
DR = DEFAULT.dr_m
X = np.linspace(-0.02, 0.32, 900)
PERIOD_NS = 1e9 * 1001 / 60000
SPEED = 0.1
CAM = CameraModel(axis_row_px=126.7, tilt_rad=0.002)


def shape(amplitude_rad: float) -> np.ndarray:
    """The rod climbs the wall in a bump centred at x = 0.15 m, up to `amplitude_rad`."""
    theta = amplitude_rad * np.exp(-(((X - 0.15) / 0.04) ** 2))
    return np.stack([X, DR * np.sin(theta), -DR * np.cos(theta)])


def frame_times(n: int, seed: int = 0) -> np.ndarray:
    """Frame stamps with arrival jitter (never i / 59.94 exactly)."""
    rng = np.random.default_rng(seed)
    return (5_000_000_000 + np.arange(n) * PERIOD_NS + rng.uniform(-1e6, 1e6, n)).astype(np.int64)


def film(cam, amplitudes, seed=1):
    rng = np.random.default_rng(seed)

    def shot(img):
        return decode_jpeg(encode_jpeg(img, 75))

    bgs = [shot(render_background(cam, rng)) for _ in range(4)]
    frames = [shot(render_frame(cam, shape(a), ROD_D, rng)) for a in amplitudes]
    return bgs, frames


def track(cam, amplitudes, seed=1):
    bgs, frames = film(cam, amplitudes, seed)
    tracker = Tracker.from_background_frames(bgs, 12e-3, rod_diameter_m=ROD_D, nominal=cam)
    return tracker, [tracker.track(f) for f in frames]


def true_signal(cam, amplitudes, tolerance_px=0.5):
    """The peak normalised height of the true silhouette per frame, and the threshold."""
    cols = np.arange(cam.width_px)

    def offset(a):
        u, v, _ = cam.project_tube(shape(a), ROD_D / 2)
        return np.interp(cols, u, v) - cam.axis_rows(cols)

    rest = np.median(offset(0.0)[200:])
    return np.array([(-offset(a) / rest)[100:].max() for a in amplitudes]), 1 - tolerance_px / rest


def length_at(times):
    t0 = times[0]
    return lambda t: SPEED * (np.asarray(t, float) - t0) * 1e-9 + 0.4


def test_snap_to_the_top_is_found_at_the_right_frame():
    # Rest, slow growth to 100 degrees, a snap to the top within 5 frames, then the helix.
    amplitudes = np.concatenate(
        [
            np.zeros(8),
            np.linspace(0, 1.75, 14),
            np.linspace(1.75, math.pi, 6)[1:],
            np.full(5, math.pi),
        ]
    )
    times = frame_times(amplitudes.size)
    tracker, profiles = track(CAM, amplitudes)
    onset = detect_helical_onset(profiles, times, length_at(times), camera=tracker.camera)
    assert onset.status == Status.FOUND and onset.found
    truth, threshold = true_signal(CAM, amplitudes)
    first_true = int(np.argmax(truth >= threshold))
    assert onset.frame_index == first_true
    assert onset.t_ns is not None and onset.injected_length_m is not None
    assert times[first_true - 1] <= onset.t_ns <= times[first_true]
    expected_length = length_at(times)(onset.t_ns)
    assert onset.injected_length_m == pytest.approx(float(expected_length), abs=1e-9)
    assert onset.x_m == pytest.approx(0.15, abs=0.01)
    assert onset.rest_offset_px == pytest.approx(DR / CAM.pixel_size_m, rel=0.03)
    assert onset.signal[:8] == pytest.approx(-1.0, abs=0.02)


def test_slow_approach_gets_a_sub_frame_estimate():
    # theta_max grows linearly to pi over 40 frames, stays: z approaches +dr quadratically.
    amplitudes = np.concatenate([np.zeros(6), np.linspace(0, math.pi, 41), np.full(4, math.pi)])
    times = frame_times(amplitudes.size, seed=2)
    _, profiles = track(CAM, amplitudes, seed=3)
    onset = detect_helical_onset(profiles, times, length_at(times))
    truth, threshold = true_signal(CAM, amplitudes)
    # The true crossing time, interpolated between the true signal's frames.
    k = int(np.argmax(truth >= threshold))
    f = (threshold - truth[k - 1]) / (truth[k] - truth[k - 1])
    t_true = times[k - 1] + f * (times[k] - times[k - 1])
    assert onset.found
    assert abs(onset.t_ns - t_true) < 0.35 * PERIOD_NS
    assert 0.0 < onset.fraction <= 1.0
    # Before the top: the onset precedes theta = pi (the last 1/2 px) but not by much.
    t_pi = times[6 + 40]
    assert t_pi - 3 * PERIOD_NS < onset.t_ns <= t_pi


def test_a_rod_that_never_reaches_the_top():
    amplitudes = np.concatenate([np.zeros(6), np.linspace(0, 2.2, 20)])
    times = frame_times(amplitudes.size)
    _, profiles = track(CAM, amplitudes)
    onset = detect_helical_onset(profiles, times, length_at(times))
    assert onset.status == Status.NOT_REACHED and not onset.found
    assert onset.t_ns is None and onset.injected_length_m is None
    assert np.nanmax(onset.signal) < 0.8


def test_a_single_frame_at_the_top_does_not_count():
    amplitudes = np.concatenate([np.zeros(6), [math.pi], np.zeros(3), [math.pi] * 3])
    times = frame_times(amplitudes.size)
    _, profiles = track(CAM, amplitudes)
    onset = detect_helical_onset(profiles, times, length_at(times), persistence_frames=3)
    assert onset.found and onset.frame_index == 10
    single = detect_helical_onset(profiles[:10], times[:10], persistence_frames=2)
    assert single.status == Status.NOT_REACHED


def test_top_view_reports_that_the_onset_cannot_be_determined():
    cam = dataclasses.replace(CAM, view="top")
    amplitudes = np.concatenate([np.zeros(4), np.full(4, math.pi)])
    _, profiles = track(cam, amplitudes)
    onset = detect_helical_onset(profiles, frame_times(amplitudes.size))
    assert onset.status == Status.UNDETERMINABLE and not onset.found
    assert "theta from pi - theta" in onset.reason
    assert onset.t_ns is None and onset.injected_length_m is None and onset.frame_index is None


def test_bad_inputs_fail_in_one_line():
    _, profiles = track(CAM, np.zeros(3))
    with pytest.raises(AnalysisError, match="t_ns has 2 times for 3 frames"):
        detect_helical_onset(profiles, frame_times(2))
    with pytest.raises(AnalysisError, match="must increase"):
        detect_helical_onset(profiles, np.array([3, 2, 1]))
    with pytest.raises(AnalysisError, match="no frames"):
        detect_helical_onset([], [])
    with pytest.raises(AnalysisError, match="cannot find its rest position"):
        detect_helical_onset(profiles, frame_times(3), min_rest_columns=5000)
    tracker, _ = track(CAM, np.zeros(1))
    side = np.stack([X, np.full_like(X, DR), np.zeros_like(X)])  # on the wall, at mid height
    frame = render_frame(CAM, side, ROD_D, np.random.default_rng(0))
    lifted = [tracker.track(frame)] * 3
    with pytest.raises(AnalysisError, match="need it on the bottom"):
        detect_helical_onset(lifted, frame_times(3))


def test_onset_from_a_recording(tmp_path):
    """The analysis's one video path (`pipeline.video_onset`) on a recording: background
    before inject_start, length from the injector's logged position."""
    amplitudes = np.concatenate([np.zeros(6), np.linspace(0, math.pi, 12), np.full(4, math.pi)])
    bgs, frames = film(CAM, amplitudes, seed=4)
    t_bg = 1_000_000_000 + np.arange(len(bgs)) * int(PERIOD_NS)
    t_inject = int(t_bg[-1] + PERIOD_NS)
    times = t_inject + frame_times(amplitudes.size, seed=5) - 5_000_000_000 + int(PERIOD_NS)
    metadata = {"case": case_record(DEFAULT), "camera": CAM.to_metadata()}
    path = tmp_path / "run.mcap"
    with RecordingWriter(path, metadata) as w:
        w.event(int(t_bg[0]), "run_start")
        for i, (t, img) in enumerate(zip(t_bg, bgs)):
            w.frame(int(t), encode_jpeg(img, 95), i)
        w.event(t_inject, "inject_start")
        for t in range(t_inject - 50_000_000, int(times[-1]) + 50_000_000, 10_000_000):
            length = SPEED * max(t - t_inject, 0) * 1e-9
            w.injector(t, SPEED, 0.2 + length, 0.4 + length, "Run", length)
        for i, (t, img) in enumerate(zip(times, frames)):
            w.frame(int(t), encode_jpeg(img, 95), len(bgs) + i)
    from sim.recording import RecordingReader

    reader = RecordingReader(path)
    (run,) = list_runs(reader)
    onset = video_onset(reader, run, DEFAULT, InjectedLength.of(reader))
    assert onset.camera.axis_row == pytest.approx(126.7, abs=0.05)
    assert onset.status == Status.FOUND and onset.frames_tracked == amplitudes.size
    _, profiles = track(CAM, amplitudes, seed=4)
    rest = detect_helical_onset(profiles, times).rest_offset_px
    # "at the top" as the engine has it: above top_height_fraction of the mirror image
    tolerance = (1 - DEFAULT.numerics.top_height_fraction) * rest
    direct = detect_helical_onset(profiles, times, tolerance_px=tolerance)
    assert onset.frame_index == direct.frame_index  # counted from the start of injection
    assert abs(onset.t_ns - direct.t_ns) < 0.05 * PERIOD_NS
    expected = SPEED * (onset.t_ns - t_inject) * 1e-9
    assert onset.l_m == pytest.approx(expected, abs=1e-6)


SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "sample-sim-D12.mcap"


@pytest.mark.skipif(not SAMPLE.exists(), reason="the sample recording is not there")
def test_onset_on_the_sample_simulated_recording():
    """Video onset of a simulated run against the engine's own l_h (first top contact)."""
    from sim.recording import RecordingReader

    reader = RecordingReader(SAMPLE)
    (run,) = list_runs(reader)
    onset = video_onset(reader, run, pipeline.case_of(reader), InjectedLength.of(reader))
    assert onset.status == Status.FOUND
    l_h_engine = float(reader.metadata["run"]["l_h_m"])
    assert onset.l_m == pytest.approx(l_h_engine, abs=0.01)
