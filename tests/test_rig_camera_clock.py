"""Frames are stamped with the camera's own timestamps mapped onto the rig clock (as the DAQ's
sample clock is), not when the host got round to grabbing them."""

import threading

import numpy as np
import pytest

from rig.camera import CameraThread
from rig.clock import Clock
from rig.emulators.camera import EmulatedCamera

# Latencies and stops against the wall clock: alone, in the serial pass (tests/conftest.py).
pytestmark = pytest.mark.realtime


def test_device_stamps_map_onto_the_rig_clock_under_load():
    clock = Clock()
    # The camera's own clock: another epoch, 150 ppm fast.
    cam = EmulatedCamera(clock, fps=60000 / 1001, clock_offset_ns=-7 * 10**12, drift_ppm=150)
    cam.open()
    frames = []
    got = threading.Event()

    def on_frame(frame, jpeg):
        frames.append(frame)
        if len(frames) >= 300:
            got.set()

    stop = threading.Event()

    def busy():  # the host's other work, wanting the interpreter and a core
        x = np.zeros(20_000)
        while not stop.is_set():
            x = np.sin(x) + 1.0
            sum(range(3000))

    load = threading.Thread(target=busy, daemon=True)
    load.start()
    thread = CameraThread(cam, cam.fps, on_frame, jpeg_quality=50)
    thread.start()
    try:
        assert got.wait(30), "the camera delivered too few frames"
    finally:
        stop.set()
        cam.close()
        thread.stop()
        load.join()
    assert thread.error is None
    t = np.array([f.t_ns for f in frames])
    truth = np.array([cam.true_t_ns(f.device_t_ns) for f in frames])
    settled = slice(90, None)  # the fit's rate needs a second of frames
    err = np.abs(t - truth)[settled] * 1e-6
    lag = np.array(thread.grab_lag_ns)[settled] * 1e-6
    grab_err = lag + (t - truth)[settled] * 1e-6
    print(
        f"\nframe stamp error p50 {np.median(err):.3f} ms, p99 {np.percentile(err, 99):.3f} ms "
        f"(grab stamps: p99 {np.percentile(grab_err, 99):.3f} ms, max {grab_err.max():.1f} ms)"
    )
    assert np.all(np.diff(t) > 0)  # monotone
    assert np.median(err) < 1.0
    assert np.percentile(err, 99) < 2.0
