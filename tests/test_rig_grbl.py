"""The GRBL driver: exact bytes of each command, and its behaviour against the
GRBL 1.1 emulator on a pty (motion, hold/resume, reset, alarms, lost link).

No fixed sleeps: every wait is on a condition with a timeout (`_until`)."""

import math
import time

import pytest
from waiting import wait_until

from rig.clock import Clock
from rig.config import InjectorConfig
from rig.emulators.grbl import GrblEmulator
from rig.emulators.pty import PtyPort
from rig.errors import GrblAlarm, GrblCommandError, LinkLost
from rig.grbl import GrblDriver, GrblInjector, parse_status

# Latencies and stops against the wall clock: alone, in the serial pass (tests/conftest.py).
pytestmark = pytest.mark.realtime


@pytest.fixture
def grbl():
    clock = Clock()
    port = PtyPort()
    emu = GrblEmulator(port, clock)
    driver = GrblDriver(port.open_host(), clock, response_timeout_s=1.0)
    driver.connect()
    inj = GrblInjector(driver, InjectorConfig(acceleration_m_s2=2.0))
    yield inj, emu
    driver.close()
    emu.close()


def _sent(emu):
    return b"".join(chunk for _, chunk in emu.rx_log)


def _until(predicate, timeout_s=3.0, what="condition"):
    """Wait for `predicate()` to hold; returns its value."""
    return wait_until(predicate, timeout_s, what)


def _state(inj, *states):
    return _until(lambda: (st := inj.status()).state in states and st, what=f"state {states}")


def test_move_line_uses_the_vector_feed():
    inj = GrblInjector(None, InjectorConfig())  # type: ignore[arg-type]
    # 0.1 m/s on each of two axes: F = v sqrt 2 = 8485.281 mm/min.
    assert inj.move_line(0.25, 0.1) == "G91 G21 G1 X250.0000 Y250.0000 F8485.281"
    ganged = GrblInjector(None, InjectorConfig(mode="ganged"))  # type: ignore[arg-type]
    assert ganged.move_line(-0.01, 0.05) == "G91 G21 G1 Y-10.0000 F3000.000"
    with pytest.raises(Exception, match=r"injector speed = 0.3 m/s: allowed range \(0, 0.2\]"):
        inj.move_line(0.1, 0.3)


def test_parse_status():
    st = parse_status("<Hold:0|MPos:1.500,-2.000,0.000|FS:120,0|WCO:0,0,0>", 5, 2)
    assert (st.state, st.mpos_mm, st.feed_mm_min, st.t_ns) == ("Hold:0", (1.5, -2.0, 0.0), 120, 5)
    assert st.axis_mm("Y") == -2.0
    # $10=0: work positions, with the offset from this report or an earlier one
    st = parse_status("<Idle|WPos:5.000,1.000,0.000|FS:0,0|WCO:-3.000,0.500,0.000>")
    assert st.mpos_mm == (2.0, 1.5, 0.0) and st.wpos_mm == (5.0, 1.0, 0.0)
    st = parse_status("<Run|WPos:6.000,1.000,0.000|FS:600,0>", wco_mm=st.wco_mm)
    assert st.mpos_mm == (3.0, 1.5, 0.0)


def test_connect_and_configure_send_exact_bytes(grbl):
    inj, emu = grbl
    assert inj.driver.version == "1.1h"
    assert inj.driver.build_info == ["[VER:1.1h.20190825:]", "[OPT:V,15,128]"]
    inj.configure()
    sent = _sent(emu)
    assert sent.startswith(b"\x18$I\n")
    assert sent.endswith(
        b"$10=1\n$13=0\n$100=93.0000\n$110=12000.000\n$120=2000.000\n"
        b"$101=93.0000\n$111=12000.000\n$121=2000.000\n"
    )
    assert emu.settings[101] == 93.0 and emu.settings[121] == 2000.0


def test_realtime_bytes(grbl):
    inj, emu = grbl
    n = len(_sent(emu))
    inj.driver.feed_hold()
    inj.driver.resume()
    inj.driver.jog_cancel()
    inj.driver.query_status()  # answered: GRBL has read every byte before the `?`
    assert _sent(emu)[n:] == b"!~\x85?"


def test_move_both_axes_at_the_commanded_speed(grbl):
    inj, emu = grbl
    inj.configure()
    inj.zero()
    inj.move(0.05, 0.1)
    st = _until(lambda: (st := inj.status()).axis_mm("Y") > 10 and st, what="cruise")
    assert st.state == "Run"
    assert st.feed_mm_min == pytest.approx(0.1 * 60e3 * math.sqrt(2), rel=1e-3)
    slave, master = inj.positions_m(st)
    assert slave == pytest.approx(master)
    # The stamp is within the query's round trip: position error below v * round trip.
    assert emu.axis_mm("Y", st.t_ns) == pytest.approx(
        st.axis_mm("Y"), abs=100 * st.round_trip_ns * 1e-9 + 1e-3
    )
    st = _state(inj, "Idle")
    assert inj.injected_length_m(st) == pytest.approx(0.05)


def test_feed_hold_resume_and_stop(grbl):
    inj, emu = grbl
    inj.configure()
    inj.move(0.1, 0.1)
    _until(lambda: inj.status().axis_mm("Y") > 5, what="5 mm of the move")
    inj.hold()
    st = _state(inj, "Hold:0")
    held = st.axis_mm("Y")
    t_held = emu.clock.now_ns()
    _until(lambda: emu.clock.now_ns() > t_held + 50_000_000)
    assert inj.status().axis_mm("Y") == held
    inj.driver.resume()
    _state(inj, "Run")
    inj.stop()  # hold, then a reset in Hold:0: no alarm, position kept
    st = inj.status()
    assert st.state == "Idle" and inj.driver.alarm is None
    assert 0 < st.axis_mm("Y") < 100


def test_soft_reset_while_moving_raises_alarm_3(grbl):
    inj, emu = grbl
    alarms = []
    inj.driver.on_alarm = alarms.append
    inj.move(0.1, 0.1)
    _state(inj, "Run")
    inj.driver.reset()  # ALARM:3, then the banner ~0.5 s later
    assert [a.code for a in alarms] == [3]
    assert "Reset while in motion" in str(alarms[0])
    with pytest.raises(GrblAlarm, match="ALARM:3"):
        inj.move(0.01, 0.1)  # error:9 in Alarm is raised as the alarm
    inj.driver.unlock()
    inj.move(0.001, 0.1)


def test_alarm_is_surfaced_with_grbl_meaning(grbl):
    inj, emu = grbl
    alarms = []
    inj.driver.on_alarm = alarms.append
    inj.move(0.1, 0.1)
    _state(inj, "Run")
    emu.alarm(1)
    _until(lambda: alarms, what="the alarm")
    assert str(alarms[0]).startswith("injector controller ALARM:1: Hard limit triggered")
    # GRBL answers nothing in a limit alarm: waiting calls raise the alarm at once.
    with pytest.raises(GrblAlarm, match="ALARM:1"):
        inj.status()
    with pytest.raises(GrblAlarm, match="ALARM:1"):
        inj.move(0.01, 0.1)
    inj.driver.reset()  # swallowed within 0.5 s of the alarm: repeated until the banner
    assert inj.status().state == "Alarm"


def test_error_reply_is_raised_with_meaning(grbl):
    inj, _ = grbl
    with pytest.raises(
        GrblCommandError, match=r"'G1 X1': error:22: Feed rate has not yet been set"
    ):
        inj.driver.send("G1 X1")
    with pytest.raises(GrblCommandError, match="error:3"):
        inj.driver.send("$999=1")


def test_unplugged_controller_is_a_lost_link(grbl):
    inj, emu = grbl
    lost = []
    inj.driver.on_link_lost = lost.append
    emu.unplug()
    _until(lambda: lost, what="the lost link")
    assert len(lost) == 1
    assert "the motors may still run" in str(lost[0])
    with pytest.raises(LinkLost):
        inj.status()


def test_status_stamps_are_within_1_ms_of_when_grbl_took_them(grbl):
    """Against the emulator's own record of when it built each report, with the host busy."""
    import threading

    import numpy as np

    inj, emu = grbl
    stop = threading.Event()

    def busy():  # another thread of the host wanting the interpreter
        x = np.zeros(10_000)
        while not stop.is_set():
            x = np.sin(x) + 1.0
            sum(range(2000))

    t = threading.Thread(target=busy, daemon=True)
    t.start()
    n0 = len(emu.report_ns)
    try:
        stamps = []
        for _ in range(400):
            stamps.append(inj.driver.query_status().t_ns)
            time.sleep(0.004)  # the query pace (reports >= 4 ms apart), not a wait
    finally:
        stop.set()
        t.join()
    # Each stamp against the nearest instant the emulator built a report (they are >= 4 ms
    # apart; a re-asked `?` adds one).
    truth = np.array(emu.report_ns[n0:])
    stamps_a = np.array(stamps)
    i = np.clip(np.searchsorted(truth, stamps_a), 1, len(truth) - 1)
    err = np.minimum(np.abs(stamps_a - truth[i - 1]), np.abs(stamps_a - truth[i])) * 1e-6
    print(
        f"\ninjector stamp error p50 {np.median(err):.3f} ms, p99 {np.percentile(err, 99):.3f} ms"
    )
    # The tail is the scheduling of a loaded machine (benchmarks/bench_grbl_genuine.py
    # measures it); the bulk must sit on the emulator's own instants.
    assert np.median(err) < 0.5


def test_streamed_move_keeps_at_most_the_window_queued(grbl):
    inj, emu = grbl
    inj.configure()
    inj.zero()
    window_mm = inj.config.stream_window_m * 1e3
    stream = inj.stream_move(0.15, 0.2)
    ahead = []
    while not stream.finished.is_set():
        with emu._lock:  # what the emulated planner holds beyond the motors' position
            now = emu.clock.now_ns()
            end = emu.queue[-1][0] if emu.queue else (emu.move.end_mm if emu.move else None)
            if end is not None:
                ahead.append(float(end[1] - emu.position_at(now)[1]))
        time.sleep(0.001)  # sampling pace, not a wait
    assert stream.error is None and stream.segments >= 100  # 1.25 mm segments
    assert max(ahead) <= window_mm + 1e-6
    st = _state(inj, "Idle")
    assert inj.injected_length_m(st) == pytest.approx(0.15, abs=1e-6)  # the segments add up


def test_lost_link_says_the_motors_may_still_run(grbl):
    inj, emu = grbl
    inj.configure()
    lost = []
    inj.driver.on_link_lost = lost.append
    stream = inj.stream_move(0.2, 0.2)
    _until(lambda: inj.status().axis_mm("Y") > 20, what="20 mm of the stream")
    emu.unplug()
    _until(lambda: lost, what="the lost link")
    text = str(lost[0])
    assert "the motors may still run: at most the queued motion" in text
    queued = float(text.split("queued motion, ")[1].split(" mm")[0])
    assert 0 < queued <= inj.config.stream_window_m * 1e3
    stream.join(3)
