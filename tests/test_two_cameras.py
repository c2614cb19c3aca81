"""The two-camera virtual rig (issue 19): side and top cameras on one trigger, frames drawn
with the glass pipe's optics (sim.optics, tabulated) from the live twin's rod; the 3-D
centreline reconstructed from the recording against the rod the twin recorded.

One short protocol test (D = 21.7 mm, 0.2 m/s to lock-up or 0.9 m, 640 x 128 frames, 2x
real time) serves the module. It is judged by what the devices did: frames are paired by
their frame number (one trigger) and compared with the rod at their exposure, so a lagging
twin on a loaded machine delays the run but cannot fail it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis import pipeline
from analysis.stereo import reconstruct_recording
from rig.clock import Clock
from rig.config import RigConfig
from rig.protocol import ScriptedOperator, run_test
from rig.virtual import open_live_rig
from sim.cli import main
from sim.errors import ConfigError
from sim.recording import RecordingReader
from sim.recording import channels as ch
from twin.demo import demo_config

pytestmark = pytest.mark.realtime  # a live virtual-rig run at 2x: the serial pass


def _config(out):
    return demo_config(21.7e-3, runs=1, output_dir=out).with_overrides({
        "protocol.tare_s": 1.0,
        "protocol.settle_s": 0.1,
        "protocol.withdraw_speed_m_s": 0.2,
        "case.injection.speed_m_s": 0.2,
        "case.injection.target_length_m": 0.9,
        "camera.width_px": 640,
        "camera.height_px": 128,
        "camera.view": "side",
        "camera.top_camera": True,
        "camera.optics": "glass",
        "loadcell.stall_timeout_s": 30.0,
    })  # fmt: skip


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("two-cameras")
    config = _config(out)
    emu, twin = open_live_rig(config, Clock(speedup=2.0))
    try:
        result = run_test(config, emu.devices, ScriptedOperator())
    finally:
        emu.devices.close()
    return result.path


def test_the_rig_records_both_cameras_and_the_rod_they_show(recording):
    with RecordingReader(recording) as r:
        side = list(r.frames(decode=False))
        top = list(r.frames(decode=False, channel=ch.TOP_FRAMES.key))
        meta = r.metadata
        rods = list(r.rods())
        image = next(r.frames(channel=ch.TOP_FRAMES.key)).image
        drops = sum(
            int(e.value) for e in r.events() if e.kind == "fault" and "frames dropped" in e.text
        )
    assert meta[ch.METADATA_CAMERA]["view"] == "side"
    assert meta[ch.METADATA_CAMERA_TOP]["view"] == "top"
    assert meta[ch.METADATA_CAMERA_TOP]["trigger"] == "camera"
    assert meta["run"]["rig.camera.optics"] == "glass"
    assert image.shape == (128, 640)
    # one trigger: the same frame numbers at the same exposures; the counts differ only by
    # the frames each camera dropped (recorded as faults) and the two threads' last frames
    assert abs(len(side) - len(top)) <= 2 + drops and len(side) > 300
    by_seq = {f.sequence: f.device_t_ns for f in top}
    pairs = [(f.device_t_ns, by_seq[f.sequence]) for f in side if f.sequence in by_seq]
    assert len(pairs) >= len(side) - 2 - drops
    assert all(a == b for a, b in pairs)
    # the twin's rod at each side frame's exposure (frames drawn while the rod was in view)
    exposures = {f.device_t_ns for f in side}
    assert len(rods) > 0.9 * len(side)
    assert all(s.t_ns in exposures for s in rods)


def test_stereo_reconstructs_the_rod_within_half_a_millimetre(recording):
    res = reconstruct_recording(recording, every=20)
    s = res.summary()
    assert s["frames_compared"] >= 10
    assert s["rms_mm"] < 0.5 and s["max_frame_rms_mm"] < 0.5, s
    assert s["theta_rms_rad"] < 0.05, s
    # the comparison covers the buckled rod, not only the resting one
    swing = [np.nanmax(t) - np.nanmin(t) for t, ok in zip(res.theta_rad, res.compared) if ok]
    assert max(swing) > 2.0
    seen = np.isfinite(res.theta_rad[res.compared])
    assert seen.mean() > 0.5


def test_both_cameras_give_the_onset_of_the_3d_centreline(recording):
    """With both cameras the onset is the reconstructed rod's, by the simulator's own
    criterion (z above 0.95 dr, 3 frames): the frame in which the recorded rod first is
    there; each camera's own onset is reported beside it."""
    a = pipeline.analyse(recording)
    v = a.video
    assert v.status == pipeline.Status.FOUND and v.view == "side+top", v.reason
    assert v.reason.startswith("both cameras (3-D centreline") and "side view" in v.reason
    assert v.side is not None and v.side.status == pipeline.Status.FOUND
    assert v.top is not None and v.top.status == pipeline.Status.FOUND
    assert a.l_h_source == "video" and a.l_h_m == v.l_m
    with RecordingReader(recording) as r:
        span = pipeline.list_runs(r)[0]
        exposures = np.array(
            [f.device_t_ns for f in r.frames(span.inject_ns, span.end_ns + 1, decode=False)]
        )
    truth = int(np.searchsorted(exposures, a.shapes.t_h_ns))  # first frame at/after it
    assert abs(v.frame_index - truth) <= 1


def test_lockup_stereo_cli(recording, tmp_path, capsys):
    out = tmp_path / "theta.npz"
    assert main(["stereo", str(recording), "--every", "60", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "mm rms" in text and str(out) in text
    data = np.load(out)
    assert data["theta_rad"].shape == (data["t_ns"].size, data["x_m"].size)
    # an existing output is refused before any work (exit 2, one line)
    assert main(["stereo", str(recording), "-o", str(out)]) == 2


def test_stereo_needs_the_top_camera():
    from analysis.errors import AnalysisError

    sample = Path(__file__).parent.parent / "recordings" / "sample-sim-D12.mcap"
    with pytest.raises(AnalysisError, match="no top camera"):
        reconstruct_recording(sample)


def test_top_camera_config_is_checked():
    with pytest.raises(ConfigError, match="view = 'side'"):
        RigConfig().with_overrides({"camera.top_camera": True, "camera.view": "top"})
    with pytest.raises(ConfigError, match="optics_effect"):
        RigConfig().with_overrides({"camera.optics": "glass", "camera.optics_effect": "haze"})
    with pytest.raises(ConfigError, match="optics_strength"):
        RigConfig().with_overrides({
            "camera.optics": "glass", "camera.optics_effect": "fresnel", "camera.optics_strength": 2
        })  # fmt: skip


def test_replay_shows_both_cameras(recording, tmp_path):
    from rerun.chunk import RrdReader

    from analysis.replay import replay

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(replay(recording, tmp_path / "r.rrd"))).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    with RecordingReader(recording) as r:
        n_side, n_top = r.message_count("frames"), r.message_count("top_frames")
    assert rows["/camera/image"] == n_side and rows["/camera_top/image"] == n_top
