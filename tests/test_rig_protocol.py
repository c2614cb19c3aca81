"""The test protocol end to end against the emulated devices, and each safety stop.

The real drivers talk to the GRBL and DAQ emulators over ptys; the clock runs
faster than real time where the test is about the sequence, at real time where
it is about latency.
"""

import _thread
import contextlib
import threading

import numpy as np
import pytest
from waiting import wait_until

from rig.clock import Clock
from rig.config import RigConfig
from rig.emulators.physics import FunctionPhysics
from rig.emulators.rig import open_emulated_devices
from rig.errors import SafetyStop
from rig.protocol import MANUAL_STEPS, ProtocolRun, ScriptedOperator
from sim.errors import ConfigError
from sim.model import FRAME_RATE_HZ
from sim.recording import RecordingReader

# Latencies and stops against the wall clock: alone, in the serial pass (tests/conftest.py).
pytestmark = pytest.mark.realtime

FAST = {
    "protocol.tare_s": 1.0,
    "protocol.settle_s": 0.1,
    "protocol.withdraw_speed_m_s": 0.2,
    "case.injection.speed_m_s": 0.2,
    "camera.width_px": 160,
    "camera.height_px": 48,
}


def when_injecting(emu, action, after_mm=10.0):
    """Run `action` once the injector has moved `after_mm` (a thread that waits on the
    emulated controller's motion, with a timeout; never a fixed delay)."""

    def watch():
        with contextlib.suppress(AssertionError):
            wait_until(lambda: emu.grbl.axis_mm("Y") > after_mm, 30.0, "the injection")
            action()

    threading.Thread(target=watch, daemon=True, name="fault-injector").start()


def assert_standing_still(emu):
    """The controller plans no more motion: its position now and a second later agree."""
    now = emu.grbl.clock.now_ns()
    assert emu.grbl.position_at(now + 1_000_000_000).tolist() == emu.grbl.position_at(now).tolist()


def _setup(overrides, speedup, physics=None):
    config = RigConfig().with_overrides({**FAST, **overrides})
    clock = Clock(speedup=speedup)
    emu = open_emulated_devices(config, clock, physics)
    return config, emu


@pytest.fixture
def emulated():
    made = []

    def make(overrides, speedup=10.0, physics=None):
        config, emu = _setup(overrides, speedup, physics)
        made.append(emu)
        return config, emu

    yield make
    for emu in made:
        emu.close()


def test_whole_protocol_records_every_channel(emulated, tmp_path):
    # at 10x: the live lock-up rule places each force sample by its own stamp, so the
    # status polling rate and the delivery lag (both in rig time) do not matter
    config, emu = emulated({"protocol.runs": 2, "case.injection.target_length_m": 1.2})
    op = ScriptedOperator()
    op.add_note("chalk looks uneven near the injector")
    proto = ProtocolRun(config, emu.devices, op, tmp_path / "test.mcap")
    result = proto.run()

    assert op.prompts == list(MANUAL_STEPS)
    assert [o.stop_reason for o in result.runs] == ["lockup", "lockup"]
    # How well force and injector position were stamped (rig time: at 10x a host delay
    # counts ten times): the error of the injector's position at its stamps, and the
    # force stamps' error times the speed.
    with RecordingReader(result.path) as r:
        inj, f = r.injector(), r.force()
    moving = inj.state == "Run"
    truth_m = np.array([emu.grbl.axis_mm("Y", int(t)) for t in inj.t_ns[moving]]) * 1e-3
    late = f.seq > 1500  # once the DAQ clock fit has converged
    force_err_s = np.abs(f.t_ns[late] - emu.daq.sample_time_ns(f.seq[late])) * 1e-9
    sync_m = np.percentile(np.abs(truth_m - inj.master_position_m[moving]), 99) + 0.2 * (
        np.percentile(force_err_s, 99)
    )
    for o in result.runs:
        assert o.tare_n == pytest.approx(0.15, abs=0.005)  # the emulated slack-loop tension
        # The closed form locks up at 0.973 m; the rise to 40 mu w begins before it.
        assert 0.8 - sync_m < o.lockup_length_m < 0.98 + sync_m, sync_m

    # The rule of the live stop applied to the recording (force binned by injected
    # length, as the analysis does) finds the same onset from the recorded data.
    from analysis.pipeline import analyse
    from sim.events import lockup_onset

    p = config.protocol
    for i, o in enumerate(result.runs):
        a = analyse(result.path, run=i, video=False)
        assert a.recorded.l_l_m == pytest.approx(o.lockup_length_m)
        again = lockup_onset(a.curve.l_m, a.curve.P_n, p.lockup_slope_n_per_m,
                             span_m=p.lockup_window_m, min_force_n=p.lockup_min_force_n)  # fmt: skip
        assert again == pytest.approx(o.lockup_length_m, abs=1e-3)

    r = RecordingReader(result.path)
    assert not (tmp_path / "test.mcap.part").exists()
    f = r.force()
    assert np.all(np.diff(f.seq.astype(np.int64)) == 1)  # gap-free
    assert np.all(np.diff(f.t_ns) > 0)
    duration_ns = f.t_ns[-1] - f.t_ns[0]
    assert len(f.t_ns) == pytest.approx(duration_ns * 1e-6, rel=0.01)  # 1 kHz
    assert np.median(np.diff(f.t_ns)) == pytest.approx(1e6, rel=1e-3)
    tared = [e.t_ns for e in r.events() if e.kind == "tare_done"][0]
    window = (f.t_ns > tared) & (f.t_ns < tared + 200_000_000)
    assert np.median(f.force_n[window]) == pytest.approx(0.0, abs=0.01)  # tared
    assert np.median(f.force_n[:500]) == pytest.approx(0.15, abs=0.01)  # the slack loop

    frames = list(r.frames(decode=False))
    assert len(frames) == pytest.approx(duration_ns * 1e-9 * FRAME_RATE_HZ, rel=0.05)
    stamps = np.array([fr.t_ns for fr in frames])
    assert np.all(np.diff(stamps) > 0)  # each frame its own stamp
    device = np.array([fr.device_t_ns for fr in frames])
    assert np.median(np.diff(device)) == pytest.approx(1e9 / FRAME_RATE_HZ, rel=1e-3)

    inj = r.injector()
    assert {"Idle", "Run"} <= set(inj.state)
    longest = max(o.injected_length_m for o in result.runs)
    assert inj.injected_length_m.max() == pytest.approx(longest, abs=0.02)
    assert np.all(inj.slave_position_m == inj.master_position_m)

    events = r.events()
    kinds = [e.kind for e in events if e.run == 1]
    assert kinds == [
        "run_start", "tare_done", "inject_start", "lockup", "withdraw_start", "run_end"
    ] or kinds == [
        "run_start", "note", "tare_done", "inject_start", "lockup", "withdraw_start", "run_end"
    ]  # fmt: skip
    notes = [e for e in events if e.kind == "note" and "chalk" in e.text]
    assert len(notes) == 1 and notes[0].run == 1
    assert {"case", "run", "calibration", "camera", "sync"} <= set(r.metadata)
    assert r.metadata["run"]["source"] == "emulated"
    assert "case.toml" in r.attachments and "rig.toml" in r.attachments
    sync = r.metadata["sync"]
    assert int(sync["daq_dropped"]) == 0 and int(sync["camera_dropped"]) == 0
    # Force and injector position on one clock (sync measured at real time below).
    after = inj.t_ns > f.t_ns[0]
    truth = np.array([emu.grbl.axis_mm("Y", int(t)) for t in inj.t_ns[after]]) * 1e-3
    err = np.abs(truth - inj.master_position_m[after])
    assert np.percentile(err, 50) < 0.2 * 10e-3  # v x 10 ms of rig time = 1 ms real


def test_synchronisation_at_real_time(emulated, tmp_path):
    """Force within 1 ms of injector position, video within one frame of force."""
    config, emu = emulated(
        {"protocol.runs": 1, "protocol.tare_s": 1.5, "case.injection.target_length_m": 0.2},
        speedup=1.0,
    )
    result = ProtocolRun(config, emu.devices, ScriptedOperator(), tmp_path / "t.mcap").run()
    r = RecordingReader(result.path)
    f, inj = r.force(), r.injector()
    # Force stamps against the instants the emulated DAQ took the samples.
    late = f.seq > 1500
    force_err = f.t_ns[late] - emu.daq.sample_time_ns(f.seq[late])
    # Injector stamps against the emulated motion at those instants.
    moving = inj.state == "Run"
    truth = np.array([emu.grbl.axis_mm("Y", int(t)) for t in inj.t_ns[moving]]) * 1e-3
    pos_err_s = np.abs(truth - inj.master_position_m[moving]) / 0.2
    # Frames: host stamp against the camera's own exposure stamp.
    frames = list(r.frames(decode=False))
    frame_lag = np.array([fr.t_ns - fr.device_t_ns for fr in frames])
    print(
        f"force stamp error p50 {np.median(np.abs(force_err)) * 1e-6:.3f} ms, "
        f"p99 {np.percentile(np.abs(force_err), 99) * 1e-6:.3f} ms; injector stamp error "
        f"p50 {np.median(pos_err_s) * 1e3:.3f} ms, p99 {np.percentile(pos_err_s, 99) * 1e3:.3f} ms;"
        f" frame lag p50 {np.median(frame_lag) * 1e-6:.3f} ms, "
        f"p99 {np.percentile(frame_lag, 99) * 1e-6:.3f} ms"
    )
    assert np.percentile(np.abs(force_err), 99) < 1e6
    assert np.median(pos_err_s) < 1e-3
    assert np.percentile(pos_err_s, 90) < 2e-3
    assert np.median(frame_lag) < 2e6
    # Host grab stamps: a loaded 2-core CPU delays a few frames by more than one period.
    assert np.mean(frame_lag > 1e9 / FRAME_RATE_HZ) < 0.25
    assert float(result.sync["injector_stamp_uncertainty_p50_ms"]) < 1.0


def test_run_ends_at_the_target_length(emulated, tmp_path):
    config, emu = emulated({"protocol.runs": 1, "case.injection.target_length_m": 0.3})
    result = ProtocolRun(config, emu.devices, ScriptedOperator(), tmp_path / "t.mcap").run()
    (run,) = result.runs
    assert run.stop_reason == "target_reached" and run.injected_length_m == pytest.approx(0.3)
    kinds = [e.kind for e in RecordingReader(result.path).events()]
    assert "target_reached" in kinds and "lockup" not in kinds
    assert emu.grbl.axis_mm("Y") == pytest.approx(0.0, abs=1e-6)  # withdrawn


def test_force_limit_holds_within_10_ms(emulated, tmp_path):
    over = FunctionPhysics(lambda t, length: 5.0 if length > 0.02 else 0.0)
    config, emu = emulated(
        {"protocol.runs": 1, "protocol.tare_s": 0.3, "case.injection.target_length_m": 0.5},
        speedup=1.0,
        physics=over,
    )
    proto = ProtocolRun(config, emu.devices, ScriptedOperator(), tmp_path / "t.mcap")
    with pytest.raises(SafetyStop, match=r"force 5\.\d+ N beyond loadcell.force_limit_n = 4 N"):
        proto.run()
    trip = proto.acq.limit.trip
    sent_ns = emu.daq.sent_ns[trip.seq]
    hold_ns = emu.grbl.first_rx_ns(b"!", after_ns=sent_ns)
    assert hold_ns is not None
    print(
        f"feed hold: {(hold_ns - sent_ns) * 1e-6:.3f} ms from the DAQ writing the sample to "
        f"the GRBL reading '!' ({(trip.hold_sent_ns - trip.arrival_ns) * 1e-6:.3f} ms in the host)"
    )
    assert hold_ns - sent_ns < 10e6
    wait_until(lambda: emu.grbl.state in ("Idle", "Hold:0"), what="the controller to stop")
    assert_standing_still(emu)
    r = RecordingReader(proto.path)
    (stop,) = [e for e in r.events() if e.kind == "safety_stop"]
    assert "beyond loadcell.force_limit_n" in stop.text


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        ("alarm", "ALARM:1: Hard limit triggered"),
        ("unplug_daq", "load cell DAQ link lost"),
        ("stall_daq", "load cell DAQ stream stalled"),
        ("unplug_grbl", "injector controller link lost"),
        ("ctrl_c", r"interrupted by the operator \(Ctrl-C\)"),
    ],
)
def test_faults_stop_the_motors_and_close_the_recording(emulated, tmp_path, fault, message):
    config, emu = emulated(
        {
            "protocol.runs": 1,
            "case.injection.target_length_m": 1.0,
            # short only where the stall is the fault: elsewhere a loaded CPU's pause
            # must not turn into a stall that wins the race with the injected fault
            "loadcell.stall_timeout_s": 0.2 if fault == "stall_daq" else 1.0,
        },
        speedup=2.0,
    )
    action = {
        "alarm": lambda: emu.grbl.alarm(1),
        "unplug_daq": emu.daq.unplug,
        "stall_daq": lambda: emu.daq.stall(5.0),
        "unplug_grbl": emu.grbl.unplug,
        "ctrl_c": _thread.interrupt_main,
    }[fault]

    when_injecting(emu, action)
    proto = ProtocolRun(config, emu.devices, ScriptedOperator(), tmp_path / "t.mcap")
    with pytest.raises(SafetyStop, match=message) as info:
        proto.run()
    assert str(info.value).count("\n") == 0 and "recording closed" in str(info.value)
    if fault != "unplug_grbl":
        assert_standing_still(emu)
        assert emu.grbl.first_rx_ns(b"!") is not None
    r = RecordingReader(proto.path)  # closed cleanly, readable
    stops = [e for e in r.events() if e.kind == "safety_stop"]
    assert len(stops) == 1
    assert len(r.force().t_ns) > 0


def test_dropped_camera_frames_are_detected(emulated, tmp_path):
    config, emu = emulated({"protocol.runs": 1, "case.injection.target_length_m": 0.2})

    when_injecting(emu, lambda: emu.camera.drop(4))
    result = ProtocolRun(config, emu.devices, ScriptedOperator(), tmp_path / "t.mcap").run()
    assert result.sync["camera_dropped"] == "4"
    frames = list(RecordingReader(result.path).frames(decode=False))
    seq = np.array([f.sequence for f in frames])
    assert np.diff(seq).max() == 5  # the device's counter skipped the lost frames


def test_injection_beyond_the_pipe_is_refused_before_anything_moves():
    with pytest.raises(ConfigError, match="the pipe's length and the spool's"):
        RigConfig().with_overrides({"case.injection.target_length_m": 2.5})
