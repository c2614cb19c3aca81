"""A stalled load-cell stream stops the injection before 5 mm go unmonitored, faults go
into the recording as timestamped "fault" events, and a lost injector link is not called a
stop (emulated devices, real drivers)."""

import threading

import numpy as np
import pytest
from waiting import wait_until

from rig.clock import Clock
from rig.config import RigConfig
from rig.emulators.rig import open_emulated_devices
from rig.errors import SafetyStop
from rig.protocol import ProtocolRun, ScriptedOperator
from sim.recording import RecordingReader

# Latencies and stops against the wall clock: alone, in the serial pass (tests/conftest.py).
pytestmark = pytest.mark.realtime

BASE = {
    "protocol.runs": 1,
    "protocol.tare_s": 0.3,
    "protocol.settle_s": 0.1,
    "camera.width_px": 160,
    "camera.height_px": 48,
}


def _until(predicate, timeout_s=20.0):
    wait_until(predicate, timeout_s)


@pytest.fixture
def rig():
    made = []

    def make(overrides, speedup=1.0):
        config = RigConfig().with_overrides({**BASE, **overrides})
        emu = open_emulated_devices(config, Clock(speedup=speedup))
        made.append(emu)
        return config, emu

    yield make
    for emu in made:
        emu.close()


def test_a_stalled_stream_stops_the_injection_within_5_mm(rig, tmp_path):
    # 0.05 m/s: 5 mm is 100 ms, so the host's own scheduling does not decide the outcome.
    config, emu = rig({"case.injection.speed_m_s": 0.05, "case.injection.target_length_m": 0.3})
    stalled = {}

    def stall_when_injecting():
        _until(lambda: emu.grbl.state == "Run" and emu.grbl.axis_mm("Y") > 10)
        stalled["t_ns"] = emu.devices.clock.now_ns()
        emu.daq.stall(10.0)  # the DAQ goes silent (its time-based stall would take 0.5 s)

    threading.Thread(target=stall_when_injecting, daemon=True).start()
    proto = ProtocolRun(config, emu.devices, ScriptedOperator(), tmp_path / "s.mcap")
    with pytest.raises(SafetyStop, match=r"no force sample over the last [\d.]+ mm of injection"):
        proto.run()
    sent = np.frombuffer(emu.daq.sent_ns, dtype=np.int64)
    last_seq = int(np.flatnonzero((sent > 0) & (sent <= stalled["t_ns"]))[-1])
    last_sample_ns = int(emu.daq.sample_time_ns(np.array([last_seq]))[0])
    hold_ns = emu.grbl.first_rx_ns(b"!", after_ns=stalled["t_ns"])
    assert hold_ns is not None
    unmonitored_mm = emu.grbl.axis_mm("Y", hold_ns) - emu.grbl.axis_mm("Y", last_sample_ns)
    # The check runs every 2 ms and allows 5 ms of lateness; a loaded host that ran it later
    # than that (measured: the gap before the check that fired) moved the rod on meanwhile.
    moved_m, gap_s = proto.acq.stall_trip
    late_mm = 50.0 * max(gap_s - 0.007, 0.0)  # at 0.05 m/s
    print(
        f"\nhold sent {unmonitored_mm:.2f} mm after the last force sample (check {gap_s * 1e3:.1f} ms late)"
    )
    assert 0 < unmonitored_mm < 5.0 + late_mm
    with RecordingReader(proto.path) as r:
        faults = [e for e in r.events() if e.kind == "fault"]
    assert any("no force sample over the last" in e.text for e in faults)


def test_faults_are_recorded_as_they_happen(rig, tmp_path):
    # Not about stalls: a loaded test machine's hiccups must not end the run.
    config, emu = rig(
        {"case.injection.target_length_m": 0.15, "loadcell.stall_distance_m": 0.1,
         "loadcell.stall_timeout_s": 5.0},
        speedup=2.0,
    )  # fmt: skip
    marks = {}

    def faults_during_tare(step):
        if step.startswith("prepare"):

            def inject():
                _until(lambda: emu.daq.next_seq > 200)
                marks["t_ns"] = emu.devices.clock.now_ns()
                emu.daq.garbage(b"\x01\x02\x03junk")
                emu.daq.corrupt(2)
                emu.daq.drop(3)
                emu.camera.drop(2)

            threading.Thread(target=inject, daemon=True).start()

    op = ScriptedOperator(on_prompt=faults_during_tare)
    result = ProtocolRun(config, emu.devices, op, tmp_path / "f.mcap").run()
    with RecordingReader(result.path) as r:
        faults = [e for e in r.events() if e.kind == "fault"]
    text = " | ".join(e.text for e in faults)
    for what in ("garbage bytes", "CRC errors", "dropped samples", "frames dropped"):
        assert what in text, text
    assert all(e.t_ns >= marks["t_ns"] and e.run == 1 for e in faults if "load cell: " in e.text)
    assert result.sync["daq_crc_errors"] != "0"


def test_a_lost_injector_link_is_not_reported_as_motors_stopped(rig, tmp_path):
    config, emu = rig({"case.injection.target_length_m": 0.5, "loadcell.stall_distance_m": 0.1})

    def unplug_when_injecting():
        _until(lambda: emu.grbl.state == "Run" and emu.grbl.axis_mm("Y") > 20)
        emu.grbl.unplug()

    threading.Thread(target=unplug_when_injecting, daemon=True).start()
    proto = ProtocolRun(config, emu.devices, ScriptedOperator(), tmp_path / "l.mcap")
    with pytest.raises(SafetyStop) as info:
        proto.run()
    text = str(info.value)
    assert "the motors may still run: at most the queued motion" in text
    assert "motors not confirmed stopped" in text and "motors stopped" not in text
    with RecordingReader(proto.path) as r:
        (stop,) = [e for e in r.events() if e.kind == "safety_stop"]
    assert "the motors may still run" in stop.text
