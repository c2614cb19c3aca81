"""`lockup import-video`: a separately filmed video put on a recording's clock."""

import cv2
import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.importvideo import import_video
from sim import cli as sim_cli
from sim.camera import CameraModel, render_frame
from sim.cli import main
from sim.presets import DEFAULT
from sim.recording import RecordingReader, RecordingWriter
from sim.recording.metadata import case_record

FPS = 30000 / 1001
CAM = CameraModel(width_px=320, height_px=64)
T_INJECT_REC = 7_000_000_000  # the recording's clock
T_INJECT_VIDEO = 1.234  # the camcorder's clock
T_LED_VIDEO = 0.777
SPEED = 0.1


def write_video(path, n=80, led=False):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (320, 64))
    assert writer.isOpened()
    rng = np.random.default_rng(0)
    for i in range(n):
        t = i / FPS
        tip = 0.03 + SPEED * max(0.0, t - T_INJECT_VIDEO)
        x = np.linspace(-0.01, tip, 200)
        line = np.stack([x, np.zeros_like(x), -DEFAULT.dr_m * np.ones_like(x)])
        img = render_frame(CAM, line, DEFAULT.rod.diameter_m, rng)
        if led and t >= T_LED_VIDEO:
            img[2:8, 300:310] = 255
        writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    writer.release()


def write_recording(path, led_note=False):
    with RecordingWriter(path, {"case": case_record(DEFAULT)}) as w:
        t = np.arange(0, 12_000_000_000, 1_000_000, dtype=np.int64)
        w.force(t, np.arange(t.size), np.zeros(t.size, np.int32), np.zeros(t.size))
        for tt in range(0, 12_000_000_000, 10_000_000):
            length = SPEED * max(0.0, (tt - T_INJECT_REC) * 1e-9)
            w.injector(tt, SPEED, length, length, "Run")
        w.event(T_INJECT_REC, "inject_start")
        if led_note:
            w.event(T_INJECT_REC - int((T_INJECT_VIDEO - T_LED_VIDEO) * 1e9), "note", "LED flash")


@pytest.mark.parametrize("sync", ["injection", "led"])
def test_video_frames_land_on_the_recording_clock_within_a_frame(tmp_path, sync):
    video, rec, out = tmp_path / "cam.avi", tmp_path / "run.mcap", tmp_path / "run-video.mcap"
    write_video(video, led=sync == "led")
    write_recording(rec, led_note=sync == "led")
    res = import_video(video, rec, out, sync=sync, led_roi=(300, 2, 10, 6))
    assert res.frames == 80 and res.fps == pytest.approx(FPS, rel=1e-3)
    with RecordingReader(out) as r:
        frames = list(r.frames())
        assert len(frames) == 80
        assert len(r.force()) == 12000 and len(r.injector()) == 1200
        assert r.metadata["video"]["sync"] == sync
        assert [e.kind for e in r.events()][0] in ("inject_start", "note")
    truth = T_INJECT_REC + (np.arange(80) / FPS - T_INJECT_VIDEO) * 1e9
    err = np.array([f.t_ns for f in frames]) - truth
    assert np.abs(err).max() < 1e9 / FPS  # within one frame
    assert abs(np.mean(err)) < 0.5e9 / FPS


def test_import_video_command_and_its_errors(tmp_path, capsys, monkeypatch):
    # Only this project's commands (a shared environment may hold other plugins).
    real = sim_cli.entry_points
    monkeypatch.setattr(
        sim_cli,
        "entry_points",
        lambda group: [e for e in real(group=group) if e.name in ("sim", "rig", "analysis")],
    )
    video, rec = tmp_path / "cam.avi", tmp_path / "run.mcap"
    write_video(video)
    write_recording(rec)
    assert main(["import-video", str(video), str(rec)]) == 0
    assert (tmp_path / "run-video.mcap").exists()
    assert "80 frames" in capsys.readouterr().out
    # Never over an existing file; no LED note to sync with; not a video.
    assert main(["import-video", str(video), str(rec)]) == 2
    assert (
        main(
            [
                "import-video",
                str(video),
                str(rec),
                "-o",
                str(tmp_path / "b.mcap"),
                "--sync",
                "led",
                "--led-roi",
                "300,2,10,6",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "error" in err
    (tmp_path / "x.avi").write_bytes(b"not a video")
    with pytest.raises(AnalysisError, match="not a video file"):
        import_video(tmp_path / "x.avi", rec, tmp_path / "c.mcap")
