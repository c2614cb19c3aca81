"""The camera: drop detection from stamps, the emulated camera, OpenCV on a video file."""

import cv2
import numpy as np
import pytest
from waiting import wait_until

from rig.camera import CameraThread, FrameDropDetector, OpenCvCamera, parse_source
from rig.clock import Clock
from rig.emulators.camera import EmulatedCamera
from sim.model import FRAME_RATE_HZ

PERIOD_NS = 1e9 / FRAME_RATE_HZ


def test_drop_detector_counts_missing_frames_from_stamps():
    d = FrameDropDetector(FRAME_RATE_HZ)
    stamps = [round(i * PERIOD_NS) for i in (0, 1, 2, 5, 6, 8)]
    missing = [d.add(t) for t in stamps]
    assert missing == [0, 0, 0, 2, 0, 1] and d.dropped == 3 and d.frames == 6
    # Jitter of a fifth of a period is not a drop.
    d2 = FrameDropDetector(FRAME_RATE_HZ)
    for i in range(10):
        d2.add(round(i * PERIOD_NS + (PERIOD_NS / 5) * (-1) ** i))
    assert d2.dropped == 0


def test_parse_source():
    assert parse_source("0") == 0 and parse_source(" 2 ") == 2
    assert parse_source("rtsp://cam/1") == "rtsp://cam/1"


def test_emulated_camera_drops_are_seen_through_the_camera_thread():
    clock = Clock(speedup=5.0)
    cam = EmulatedCamera(clock, width_px=64, height_px=32)
    cam.open()
    got = []
    thread = CameraThread(cam, FRAME_RATE_HZ, lambda f, jpeg: got.append((f, jpeg)))
    cam.drop(3)  # the first three frames never arrive
    thread.start()
    wait_until(lambda: len(got) >= 10, what="10 frames")
    cam.drop(2)
    wait_until(lambda: len(got) >= 20, what="10 more frames")
    cam.close()
    thread.stop()
    assert thread.error is None
    assert thread.drops.dropped == 2  # the leading three are before the first stamp
    seq = [f.sequence for f, _ in got]
    assert seq[0] == 3 and max(np.diff(seq)) == 3
    assert all(j[:2] == b"\xff\xd8" for _, j in got)  # JPEG
    dev = np.array([f.device_t_ns for f, _ in got])
    assert np.median(np.diff(dev)) == pytest.approx(PERIOD_NS, abs=1)


def test_opencv_camera_replays_a_video_file_at_its_rate(tmp_path):
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FRAME_RATE_HZ, (64, 48))
    for i in range(12):
        w.write(np.full((48, 64, 3), i * 20, np.uint8))
    w.release()
    clock = Clock()
    cam = OpenCvCamera(str(path), clock, width_px=64, height_px=48, fps=30)
    cam.open()
    frames = []
    while (f := cam.read()) is not None:
        frames.append(f)
    cam.close()
    assert len(frames) == 12 and [f.sequence for f in frames] == list(range(12))
    assert frames[0].image.shape == (48, 64, 3)
    gaps = np.diff([f.t_ns for f in frames])
    assert np.median(gaps) == pytest.approx(PERIOD_NS, rel=0.2)  # the file's 59.94 fps
    assert cam.describe()["backend"] == "opencv"


def test_opencv_camera_refuses_a_missing_source(tmp_path):
    cam = OpenCvCamera(str(tmp_path / "none.avi"), Clock(), width_px=64, height_px=48, fps=30)
    with pytest.raises(Exception, match="cannot open"):
        cam.open()
