"""A SimResult written as a recording: the same channels as a rig run, the case
and events preserved; the committed sample opens and has every channel."""

import math

import numpy as np
import pytest

from sim.camera import CameraModel
from sim.engine import Events, SimResult
from sim.model import FRAME_RATE_HZ, Case
from sim.presets import DEFAULT, field_case
from sim.recording import RecordingReader, channels
from sim.recording.metadata import case_from_record
from sim.recording.sample import SAMPLE_PATH
from sim.recording.simulated import (
    NEWTON_PER_COUNT,
    newton_per_count,
    visible_nodes,
    write_simulation,
)

# the events of a known synthetic run (the engine's own Events, other values)
EVENTS = Events(l_h_m=0.03, t_h_s=0.25, P_h_n=0.033, P_h_std_n=0.001,
                l_l_self_contact_m=0.045, l_l_tip_stop_m=0.04, stop_reason="lockup")  # fmt: skip


def synthetic(duration_s=0.5, k=40, case=DEFAULT, events=EVENTS):
    v = case.injection.speed_m_s
    t = np.arange(1, int(duration_s * 1000) + 1) / 1000.0
    length = v * t
    force = case.friction.dynamic * case.rod.weight_per_length * length
    ts = np.arange(int(duration_s * FRAME_RATE_HZ) + 1) / FRAME_RATE_HZ
    ls = v * ts
    x = np.linspace(-0.1, 0.0, k)[None, :] + ls[:, None]
    dr = case.dr_m
    cl = np.stack([x, 0.5 * dr * np.sin(60 * x), -dr * np.cos(30 * x)], axis=1)
    contact = np.hypot(cl[:, 1], cl[:, 2]) >= 0.99 * dr
    return SimResult(
        case,
        t,
        length,
        force,
        length,
        ts,
        ls,
        cl,
        contact,
        events,
        {"dt_s": 3e-5, "n_elements": k - 1, "note": None},
    )


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    res = synthetic()
    cam = CameraModel.for_case(res.case, width_px=320, height_px=64, field_length_m=0.1)
    path = write_simulation(res, tmp_path_factory.mktemp("sim") / "s.mcap", camera=cam)
    return res, path


def test_channels_match_the_result(written):
    res, path = written
    with RecordingReader(path) as r:
        f = r.force()
        np.testing.assert_array_equal(f.t_ns, np.rint(res.t_s * 1e9).astype(np.int64))
        np.testing.assert_array_equal(f.force_n, res.force_n)
        np.testing.assert_array_equal(f.counts, np.rint(res.force_n / NEWTON_PER_COUNT))
        np.testing.assert_array_equal(f.seq, np.arange(res.t_s.size))
        inj = r.injector()
        assert np.all(np.diff(inj.t_ns)[:-1] == 10_000_000)  # 100 Hz, then the end
        assert inj.t_ns[-1] == f.t_ns[-1]
        np.testing.assert_allclose(
            inj.injected_length_at(f.t_ns), res.injected_length_m, atol=1e-12
        )
        np.testing.assert_array_equal(inj.master_position_m, inj.slave_position_m)
        assert set(inj.state[:-1]) == {"Run"} and inj.state[-1] == "Idle"
        assert inj.commanded_speed_m_s[0] == res.case.injection.speed_m_s
        assert inj.commanded_speed_m_s[-1] == 0.0
        rods = list(r.rods())
        assert len(rods) == res.snapshot_t_s.size
        np.testing.assert_array_equal(rods[7].centreline_m, res.centreline_m[7])
        np.testing.assert_array_equal(rods[7].contact, res.contact[7])
        frames = list(r.frames())
        assert [fr.t_ns for fr in frames] == [s.t_ns for s in rods]
        assert [fr.sequence for fr in frames] == list(range(len(frames)))
        assert frames[-1].image.shape == (64, 320)
        # the rod darkens the frame once it is in view
        assert frames[-1].image.mean() < frames[0].image.mean()


def test_events_and_metadata(written):
    res, path = written
    with RecordingReader(path) as r:
        ev = [(e.kind, e.text) for e in r.events()]
        assert ev == [
            ("run_start", res.case.name),
            ("inject_start", ""),
            ("helical_initiation", "free part reached the pipe top; P_h = 0.033 N +- 0.001 N"),
            ("lockup", "tip_stop"),
            ("lockup", "self_contact"),
            ("run_end", "lockup"),
        ]
        by_kind = {(e.kind, e.text): e for e in r.events()}
        assert by_kind[("helical_initiation", ev[2][1])].t_ns == 250_000_000
        lock = by_kind[("lockup", "self_contact")]
        assert lock.value == 0.045 and lock.t_ns == pytest.approx(0.45e9, abs=1e6)
        md = r.metadata
        assert case_from_record(md["case"]) == res.case
        assert md["case"]["pipe.inner_diameter_m"] == "0.012"
        assert md["run"]["source"] == "simulation" and md["run"]["l_h_m"] == "0.03"
        assert md["run"]["engine.n_elements"] == "39"
        assert md["calibration"]["newton_per_count"] == "1e-05"
        assert CameraModel.from_metadata(md["camera"]).width_px == 320
        assert Case.from_toml(r.attachments[channels.ATTACHMENT_CASE].decode()) == res.case


def test_without_frames_and_target_reached(tmp_path):
    res = synthetic(0.2, events=Events(None, None, None, None, None, None, "target_length"))
    path = write_simulation(res, tmp_path / "nf.mcap", frames=False)
    with RecordingReader(path) as r:
        assert r.message_count("frames") == 0 and r.message_count("rod") > 0
        assert [e.kind for e in r.events()][-2:] == ["target_reached", "run_end"]
        assert "camera" not in r.metadata


def test_calibration_scales_for_large_forces():
    assert newton_per_count(np.array([0.05, -0.1])) == NEWTON_PER_COUNT
    big = np.array([3.0e5])  # field-scale forces overflow int32 at 10 uN
    scale = newton_per_count(big)
    assert big[0] / scale <= 2**31 - 1 and math.log10(scale).is_integer()
    assert field_case().rod.diameter_m > 0.1


def test_visible_nodes_start_at_the_injector():
    x = np.array([[-0.02, -0.01, 0.0, 0.01, 0.02], [0] * 5, [0] * 5], dtype=float)
    np.testing.assert_array_equal(visible_nodes(x)[0], [0.0, 0.01, 0.02])
    assert visible_nodes(x - 1.0) is None


def test_sample_recording_has_every_channel():
    assert SAMPLE_PATH.exists(), "run `python -m sim.recording.sample`"
    assert SAMPLE_PATH.stat().st_size < 5e6
    with RecordingReader(SAMPLE_PATH) as r:
        for spec in channels.CHANNELS:
            if spec is channels.TOP_FRAMES:  # a two-camera rig's: not in a simulation's
                assert r.message_count(spec.key) == 0
                continue
            assert r.message_count(spec.key) > 0, spec.topic
        assert r.metadata["run"]["source"] == "simulation"
        kinds = {e.kind for e in r.events()}
        assert {"helical_initiation", "lockup"} <= kinds
        f = r.force()
        assert np.all(np.diff(f.t_ns) == 1_000_000) and f.dropped_samples() == 0
        first = next(r.frames())
        assert first.image is not None and first.image.ndim == 2
        assert case_from_record(r.metadata["case"]).pipe.inner_diameter_m == 0.012
