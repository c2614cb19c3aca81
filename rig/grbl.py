"""The injectors: a GRBL 1.1 driver over an open serial port, and the two-injector model.

`GrblDriver` speaks GRBL 1.1's protocol: one line at a time, each answered by
`ok` or `error:N`; realtime bytes (`?` status, `!` feed hold, `~` resume, 0x85
jog cancel, 0x18 soft reset) written at once, between lines if need be. A
reader thread parses everything GRBL sends: responses, status reports
`<State|MPos:..|FS:..>`, `ALARM:N` (raised as `GrblAlarm` with GRBL's meaning),
the banner. Status reports are stamped at the midpoint of the `?` and its
answer; the half round trip is the stamp's uncertainty.

`GrblInjector` moves the slave and the master injector together. In
"two-axis" mode one `G1` carries both axes the same distance, so both start and
stop together; GRBL's F is the *vector* feed, so a speed v on each of the two
axes needs F = v sqrt(2). In "ganged" mode (GRBL's dual-motor build) one axis
drives both motors and F = v.
"""

from __future__ import annotations

import contextlib
import math
import queue
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from rig.clock import Clock
from rig.config import InjectorConfig
from rig.errors import DeviceError, GrblAlarm, GrblCommandError, LinkLost, RigError

AXES = "XYZ"
STATUS_QUERY = b"?"
FEED_HOLD = b"!"
CYCLE_RESUME = b"~"
SOFT_RESET = b"\x18"
JOG_CANCEL = b"\x85"
_BANNER = re.compile(r"Grbl (\S+) \['\$' for help\]")


@dataclass(frozen=True)
class GrblStatus:
    """One status report: state ("Idle", "Run", "Hold:0", "Alarm", ...), MPos in mm."""

    t_ns: int
    state: str
    mpos_mm: tuple[float, float, float]
    feed_mm_min: float
    round_trip_ns: int

    def axis_mm(self, axis: str) -> float:
        return self.mpos_mm[AXES.index(axis)]


def parse_status(line: str, t_ns: int = 0, round_trip_ns: int = 0) -> GrblStatus:
    """Parse `<Idle|MPos:0.000,1.000,0.000|FS:0,0>` (fields in any order)."""
    body = line.strip()[1:-1].split("|")
    state, mpos, feed = body[0], (0.0, 0.0, 0.0), 0.0
    for part in body[1:]:
        key, _, value = part.partition(":")
        if key == "MPos":
            vals = [float(v) for v in value.split(",")]
            mpos = (*vals, 0.0, 0.0, 0.0)[:3]  # type: ignore[assignment]
        elif key in ("FS", "F"):
            feed = float(value.split(",")[0])
    return GrblStatus(t_ns, state, mpos, feed, round_trip_ns)


class GrblDriver:
    """GRBL 1.1 over an open serial port (a pty in tests, USB on the rig)."""

    def __init__(
        self,
        port: serial.SerialBase,
        clock: Clock,
        *,
        response_timeout_s: float = 2.0,
        on_alarm: Callable[[GrblAlarm], None] | None = None,
        on_link_lost: Callable[[LinkLost], None] | None = None,
    ) -> None:
        self.port = port
        self.clock = clock
        self.response_timeout_s = response_timeout_s
        self.on_alarm = on_alarm
        self.on_link_lost = on_link_lost
        self.version: str | None = None
        self.build_info: list[str] = []
        self.alarm: GrblAlarm | None = None
        self.link_error: LinkLost | None = None
        self.status: GrblStatus | None = None
        self.messages: list[str] = []
        self._responses: queue.Queue[str] = queue.Queue()
        self._info: list[str] = []
        self._write_lock = threading.Lock()
        self._command_lock = threading.Lock()
        self._status_cond = threading.Condition()
        self._status_seq = 0
        self._query_sent_ns = 0
        self._banner = threading.Event()
        self._running = threading.Event()
        self._thread: threading.Thread | None = None

    # -- connection --------------------------------------------------------------------
    def connect(self) -> str:
        """Start the reader, soft-reset, wait for the banner; returns GRBL's version."""
        self.port.timeout = 0.02
        self._running.set()
        self._thread = threading.Thread(target=self._read_loop, name="grbl-reader", daemon=True)
        self._thread.start()
        self.soft_reset()
        if not self._banner.wait(self.response_timeout_s):
            raise DeviceError(
                f"injector controller on {getattr(self.port, 'port', '?')}: no GRBL banner "
                f"after a soft reset (is it a GRBL 1.1 board, at injector.baud?)"
            )
        assert self.version is not None
        if not self.version.startswith("1.1"):
            raise DeviceError(f"injector controller runs Grbl {self.version}; this needs 1.1")
        self.build_info = [ln for ln in self.send("$I") if ln.startswith("[")]
        return self.version

    def close(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(1.0)
        with contextlib.suppress(serial.SerialException, OSError):
            self.port.close()

    # -- bytes out ---------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        if self.link_error is not None:
            raise self.link_error
        try:
            with self._write_lock:
                self.port.write(data)
        except (serial.SerialException, OSError) as exc:
            self._lost(f"injector controller link lost while writing: {exc}")
            assert self.link_error is not None
            raise self.link_error from None

    def realtime(self, byte: bytes) -> None:
        """Write one realtime byte now (GRBL acts on it without waiting for a line)."""
        self.write(byte)

    def feed_hold(self) -> None:
        self.realtime(FEED_HOLD)

    def resume(self) -> None:
        self.realtime(CYCLE_RESUME)

    def jog_cancel(self) -> None:
        self.realtime(JOG_CANCEL)

    def soft_reset(self) -> None:
        self._banner.clear()
        self.realtime(SOFT_RESET)

    def send(self, line: str, timeout_s: float | None = None) -> list[str]:
        """Send one line, wait for `ok`; returns the lines GRBL sent before it.

        Raises GrblCommandError on error:N, GrblAlarm if GRBL is (or goes) in alarm
        on the way, LinkLost if the link ends, DeviceError on a timeout.
        """
        timeout = self.response_timeout_s if timeout_s is None else timeout_s
        with self._command_lock:
            while not self._responses.empty():
                self._responses.get_nowait()
            self._info = []
            self.write(line.encode("ascii") + b"\n")
            deadline = time.monotonic() + timeout
            while True:
                try:
                    reply = self._responses.get(timeout=0.05)
                except queue.Empty:
                    if self.link_error is not None:
                        raise self.link_error from None
                    if time.monotonic() > deadline:
                        raise DeviceError(
                            f"injector controller: no answer to {line!r} within {timeout} s"
                        ) from None
                    continue
                if reply == "ok":
                    return list(self._info)
                if reply.startswith("error:"):
                    code = int(reply[6:])
                    if code == 9 and self.alarm is not None:
                        raise self.alarm
                    raise GrblCommandError(code, line)

    def query_status(self, timeout_s: float | None = None) -> GrblStatus:
        """Send `?` and wait for the report it triggers."""
        timeout = self.response_timeout_s if timeout_s is None else timeout_s
        with self._status_cond:
            seq = self._status_seq
            if not self._query_sent_ns:  # else one is on its way: share its answer
                self._query_sent_ns = self.clock.now_ns()
                self.write(STATUS_QUERY)
            if not self._status_cond.wait_for(lambda: self._status_seq > seq, timeout):
                if self.link_error is not None:
                    raise self.link_error
                raise DeviceError(f"injector controller: no status report within {timeout} s")
            assert self.status is not None
            return self.status

    def settings(self) -> dict[int, float]:
        out: dict[int, float] = {}
        for ln in self.send("$$"):
            m = re.fullmatch(r"\$(\d+)=([-+\d.]+).*", ln)
            if m:
                out[int(m.group(1))] = float(m.group(2))
        return out

    def unlock(self) -> None:
        """`$X`: leave the Alarm state (after the operator has made the rig safe)."""
        self.send("$X")
        self.alarm = None

    # -- bytes in ----------------------------------------------------------------------
    def _lost(self, message: str) -> None:
        if self.link_error is None:
            self.link_error = LinkLost(message)
            with self._status_cond:
                self._status_cond.notify_all()
            if self.on_link_lost is not None:
                self.on_link_lost(self.link_error)

    def _read_loop(self) -> None:
        buf = bytearray()
        while self._running.is_set():
            try:
                data = self.port.read(max(1, self.port.in_waiting))
            except (serial.SerialException, OSError, TypeError) as exc:
                if self._running.is_set():
                    self._lost(f"injector controller link lost: {exc}")
                return
            if not data:
                continue
            now = self.clock.now_ns()
            buf += data
            while b"\n" in buf:
                raw, _, rest = buf.partition(b"\n")
                buf = bytearray(rest)
                self._dispatch(raw.decode("ascii", "replace").strip(), now)

    def _dispatch(self, line: str, now: int) -> None:
        if not line:
            return
        if line.startswith("<") and line.endswith(">"):
            with self._status_cond:
                sent = self._query_sent_ns
                rtt = now - sent if sent else 0
                stamp = sent + rtt // 2 if sent else now
                self.status = parse_status(line, stamp, rtt)
                self._query_sent_ns = 0
                self._status_seq += 1
                self._status_cond.notify_all()
        elif line == "ok" or line.startswith("error:"):
            self._responses.put(line)
        elif line.startswith("ALARM:"):
            try:
                code = int(line[6:])
            except ValueError:
                code = -1
            self.alarm = GrblAlarm(code)
            if self.on_alarm is not None:
                self.on_alarm(self.alarm)
        elif (m := _BANNER.search(line)) is not None:
            self.version = m.group(1)
            self._banner.set()
        else:
            self.messages.append(line)
            self._info.append(line)


class GrblInjector:
    """The slave and the master injector on one GRBL board, moved as one.

    Positions are the master's (the injector that feeds the pipe); the injected
    length is the master's travel since `zero()`.
    """

    def __init__(self, driver: GrblDriver, config: InjectorConfig) -> None:
        self.driver = driver
        self.config = config
        self.origin_mm = 0.0

    def configure(self) -> None:
        """Write calibration and limits: $100.. steps/mm, $110.. mm/min, $120.. mm/s^2."""
        c = self.config
        axes = {c.slave_axis: c.slave_steps_per_mm, c.master_axis: c.master_steps_per_mm}
        lines = ["$10=1", "$13=0"]  # status reports carry MPos; report in mm
        for axis, steps in axes.items():
            i = AXES.index(axis)
            lines += [
                f"$10{i}={steps:.4f}",
                f"$11{i}={c.max_speed_m_s * 60e3:.3f}",
                f"$12{i}={c.acceleration_m_s2 * 1e3:.3f}",
            ]
        for ln in lines:
            self.driver.send(ln)

    def move_line(self, delta_m: float, speed_m_s: float) -> str:
        """The G-code of a relative move of both injectors by `delta_m` at `speed_m_s`."""
        c = self.config
        if not 0 < speed_m_s <= c.max_speed_m_s:
            raise RigError(
                f"injector speed = {speed_m_s!r} m/s: allowed range (0, {c.max_speed_m_s}]"
            )
        mm = delta_m * 1e3
        if c.mode == "ganged":
            return f"G91 G21 G1 {c.master_axis}{mm:.4f} F{speed_m_s * 60e3:.3f}"
        # F is the vector feed: two equal axis moves at v each need F = v sqrt(2).
        feed = speed_m_s * 60e3 * math.sqrt(2)
        return f"G91 G21 G1 {c.slave_axis}{mm:.4f} {c.master_axis}{mm:.4f} F{feed:.3f}"

    def move(self, delta_m: float, speed_m_s: float) -> None:
        self.driver.send(self.move_line(delta_m, speed_m_s))

    def status(self) -> GrblStatus:
        return self.driver.query_status()

    def zero(self) -> float:
        """Take the master's current position as injected length 0; returns it in m."""
        self.origin_mm = self.status().axis_mm(self.config.master_axis)
        return self.origin_mm * 1e-3

    def injected_length_m(self, status: GrblStatus) -> float:
        return (status.axis_mm(self.config.master_axis) - self.origin_mm) * 1e-3

    def positions_m(self, status: GrblStatus) -> tuple[float, float]:
        """(slave, master) machine positions in m."""
        c = self.config
        slave_axis = c.master_axis if c.mode == "ganged" else c.slave_axis
        return status.axis_mm(slave_axis) * 1e-3, status.axis_mm(c.master_axis) * 1e-3

    def hold(self) -> None:
        """Feed hold: decelerate to a stop (the fast path of the safety stop)."""
        self.driver.feed_hold()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Hold, wait for the motors to stand still, then soft-reset to flush the planner.

        A reset in Hold:0 or Idle keeps the position and raises no alarm.
        """
        self.driver.feed_hold()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            st = self.driver.query_status()
            if st.state in ("Hold:0", "Idle", "Alarm"):
                break
            time.sleep(0.005)
        else:
            raise DeviceError(f"injectors still moving {timeout_s} s after a feed hold")
        if st.state != "Idle":
            self.driver.soft_reset()
            if not self.driver._banner.wait(self.driver.response_timeout_s):
                raise DeviceError("injector controller: no banner after the soft reset")
