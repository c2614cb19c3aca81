"""One suite of scripted exchanges, run against the project's GRBL emulator and against
genuine GRBL 1.1h (grbl-sim): the emulator must behave like the firmware in everything
the driver relies on, and the driver must be right against the firmware.

Raw exchanges (bytes out, lines in, no driver) pin the firmware's behaviour; driver
exchanges check that `rig.grbl` handles it. Waits are on conditions with timeouts.
"""

import threading
import time

import pytest
from grbl_raw import Raw

from rig.config import InjectorConfig
from rig.errors import DeviceError, GrblAlarm
from rig.grbl import GrblDriver, GrblInjector

pytest_plugins = ["grbl_targets"]  # the `board` fixture: emulator and genuine firmware

FAST = ("$120=1000", "$121=1000", "$110=12000", "$111=12000")  # mm/s^2, mm/min


def _banner(s: str) -> bool:
    return s.startswith("Grbl 1.1")


def _raw(board, *setup):  # type: ignore[no-untyped-def]
    raw = Raw(board.device_path)
    n = len(raw.lines)
    raw.write(b"\x18")
    assert raw.wait(_banner, 2.0, n) is not None
    for line in setup:
        assert raw.send(line) == "ok", line
    return raw


def _driver(board, **kw):  # type: ignore[no-untyped-def]
    import serial

    drv = GrblDriver(
        serial.Serial(board.device_path, 115200, timeout=0.02), board.clock, response_timeout_s=3.0
    )
    drv.connect(**kw)
    return drv


def _wait_state(raw: Raw, prefix: str, timeout_s: float = 3.0) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = raw.status()
        if st is not None and st[1:].startswith(prefix):
            return st
    raise AssertionError(f"state {prefix} not reached in {timeout_s} s")


# -- raw exchanges: what the firmware does -------------------------------------------------
def test_status_report_and_ok(board):
    raw = _raw(board)
    st = raw.status()
    assert st is not None and st.startswith("<Idle|MPos:0.000,0.000,0.000|FS:0,0")
    assert raw.send("G91 G21 G1 X2 F600") == "ok"
    assert raw.send("G1 X1") == "ok"  # F and G91 are modal
    raw.close()


def test_pending_query_is_discarded_by_a_reset_while_moving(board):
    raw = _raw(board, *FAST)
    assert raw.send("G91 G1 X50 F3000") == "ok"
    _wait_state(raw, "Run")
    n = len(raw.lines)
    t_reset = raw.write(b"?\x18")
    alarm = raw.wait(lambda s: s.startswith("ALARM:"), 1.0, n)
    assert alarm is not None and alarm[1] == "ALARM:3"
    # Nothing answers bytes sent before the banner, which comes ~0.5 s later.
    raw.write(b"?")
    raw.write(b"$I\n")
    banner = raw.wait(_banner, 2.0, n)
    assert banner is not None and 0.3 < banner[0] - t_reset < 2.0
    got = [ln for _, ln in raw.lines[n:]]
    assert not any(ln.startswith("<") or ln == "ok" for ln in got), got
    st = raw.status()
    assert st is not None and st.startswith("<Alarm|")
    assert raw.send("G1 X1") == "error:9"
    raw.close()


def test_hold_while_idle_defers_lines_until_resume(board):
    raw = _raw(board, *FAST)
    raw.write(b"!")
    assert _wait_state(raw, "Hold:0")
    n = len(raw.lines)
    raw.write(b"G91 G1 X1 F600\n")
    assert raw.quiet(0.3, n) == []  # no ok while held
    raw.write(b"~")
    assert raw.wait(lambda s: s == "ok", 1.0, n) is not None
    raw.close()


def test_hard_limit_alarm_is_deaf_until_a_repeated_reset(board):
    raw = _raw(board, *FAST, "$21=1")
    assert raw.send("G91 G1 Y50 F3000") == "ok"
    _wait_state(raw, "Run")
    n = len(raw.lines)
    board.trip_hard_limit()
    got = raw.wait(lambda s: s.startswith("ALARM:"), 1.0, n)
    assert got is not None and got[1] == "ALARM:1"
    n = len(raw.lines)
    raw.write(b"?")
    raw.write(b"G1 Y1\n")
    later = raw.quiet(0.3, n)
    assert not any(ln.startswith("<") or ln == "ok" for ln in later), later
    # Resets until the banner: one sent too soon after the alarm is swallowed.
    for _ in range(5):
        n = len(raw.lines)
        raw.write(b"\x18")
        if raw.wait(_banner, 0.7, n) is not None:
            break
    else:
        raise AssertionError("no banner after 5 resets")
    st = raw.status()
    assert st is not None and st.startswith("<Alarm|")
    raw.close()


def test_soft_limit_alarm_answers_the_move_with_alarm_2(board):
    raw = _raw(board, *FAST, "$130=100", "$22=1", "$20=1")
    n = len(raw.lines)
    assert raw.send("$X") == "ok"
    assert raw.send("G90 G1 X1 F600", 1.0) == "ALARM:2"  # beyond 0: no ok
    assert not any(ln == "ok" for _, ln in raw.lines[n + 2 :])
    assert raw.status(0.3) is None
    raw.close()


def test_homing_enabled_powers_up_locked(board):
    raw = _raw(board, "$22=1")
    raw.close()
    board.power_cycle()
    raw = Raw(board.device_path)
    st = raw.status(2.0)
    assert st is not None and st.startswith("<Alarm|")
    assert raw.send("G91 G1 X1 F600") == "error:9"
    assert not any(ln.startswith("ALARM") for _, ln in raw.lines)
    raw.close()


def test_work_positions_come_with_the_offset(board):
    raw = _raw(board, *FAST, "$10=0")
    assert raw.send("G91 G1 X2 F600") == "ok"
    _wait_state(raw, "Idle")
    assert raw.send("G10 L20 P1 X5") == "ok"
    st = raw.status()
    assert st is not None and "WPos:5.000,0.000,0.000" in st and "WCO:-3.000,0.000,0.000" in st
    raw.close()


# -- driver exchanges: what rig.grbl makes of it -------------------------------------------
def test_driver_recovers_the_query_a_reset_discarded(board):
    drv = _driver(board)
    inj = GrblInjector(drv, InjectorConfig())
    inj.configure()

    def poll(results, errors, n=20):
        try:
            for _ in range(n):
                results.append(drv.query_status())
        except Exception as exc:
            errors.append(exc)

    for _ in range(5):
        inj.move(0.02, 0.1)
        errors: list[Exception] = []
        results: list = []
        t = threading.Thread(target=poll, args=(results, errors))
        t.start()
        drv.reset()  # a reset while moving: ALARM:3, banner ~0.5 s later
        t.join(10)
        assert errors == [] and len(results) == 20
        assert drv.query_status().state == "Alarm"
        drv.unlock()
    drv.close()


def test_driver_stops_a_hold_while_idle(board):
    drv = _driver(board)
    inj = GrblInjector(drv, InjectorConfig())
    inj.configure()
    drv.feed_hold()
    inj.stop()  # Hold:0 from idle: ends with a reset, no alarm
    assert drv.query_status().state == "Idle" and drv.alarm is None
    inj.move(0.001, 0.1)  # lines are answered again
    drv.close()


def test_driver_raises_a_soft_limit_alarm_not_a_timeout(board):
    drv = _driver(board)
    for line in (*FAST, "$130=100", "$22=1", "$20=1"):
        drv.send(line)
    drv.unlock()
    t0 = time.monotonic()
    with pytest.raises(GrblAlarm, match="ALARM:2: Soft limit"):
        drv.send("G90 G1 X1 F600")
    assert time.monotonic() - t0 < drv.response_timeout_s
    with pytest.raises(GrblAlarm, match="ALARM:2"):
        drv.query_status()  # at once: GRBL answers nothing until reset
    drv.reset()  # repeated until the banner
    assert drv.query_status().state == "Alarm"
    drv.close()


def test_driver_refuses_a_controller_locked_at_power_up(board):
    drv = _driver(board)
    drv.send("$22=1")
    drv.close()
    board.power_cycle()
    with pytest.raises(DeviceError, match=r"in Alarm at power-up: homing is enabled \(\$22=1\)"):
        _driver(board)


def test_driver_reads_work_positions(board):
    drv = _driver(board)
    inj = GrblInjector(drv, InjectorConfig(write_settings=False))
    for line in (*FAST, "$10=0", "$100=250", "$101=250"):
        drv.send(line)
    inj.move(0.002, 0.05)
    deadline = time.monotonic() + 3
    while drv.query_status().state != "Idle":
        assert time.monotonic() < deadline
    drv.send("G10 L20 P1 Y7")
    for _ in range(12):  # WCO comes only every few reports: the driver keeps it
        st = drv.query_status()
        assert st.axis_mm("Y") == pytest.approx(2.0) and st.wpos_mm[1] == pytest.approx(7.0)
    drv.close()
