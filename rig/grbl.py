"""The injectors: a GRBL 1.1 driver over an open serial port, and the two-injector model.

`GrblDriver` speaks GRBL 1.1's protocol: one line at a time, each answered by
`ok` or `error:N`; realtime bytes (`?` status, `!` feed hold, `~` resume, 0x85
jog cancel, 0x18 soft reset) written at once, between lines if need be. A
reader thread parses everything GRBL sends: responses, status reports
`<State|MPos:..|FS:..>` or `<State|WPos:..|WCO:..>`, `ALARM:N` (raised as
`GrblAlarm` with GRBL's meaning), the banner. Status reports are stamped when
GRBL took them: the midpoint of the `?` and its answer, less the report's own
time on a paced serial line (~5 ms at 115200 baud); the half round trip is the
stamp's uncertainty.

What genuine GRBL 1.1h does, and the driver relies on (measured on the
unmodified firmware in grbl-sim, see rig/emulators/genuine.py):

- a `?` pending when a soft reset arrives is discarded: the reset forgets it,
  and a query left unanswered for `REQUERY_S` is asked again;
- after a reset while moving (ALARM:3) the banner comes ~0.5 s later and bytes
  sent meanwhile get no reply: nothing is sent between a reset and its banner;
- in ALARM:1/ALARM:2 (hard or soft limit) GRBL answers neither `?` nor lines
  until a reset, and swallows a reset sent within ~0.5 s of the alarm:
  waiting calls raise the alarm at once and `reset()` repeats the reset;
- `!` while idle is Hold:0, and lines get no `ok` while held: `stop()` always
  ends a hold with a reset, which fails any call still waiting for an `ok`;
- with homing enabled ($22=1) GRBL powers up in Alarm without an ALARM line:
  `connect()` refuses a controller in Alarm;
- $10 selects MPos or WPos (with WCO every few reports) in reports: both parse.

`GrblInjector` moves the slave and the master injector together. In
"two-axis" mode one `G1` carries both axes the same distance, so both start and
stop together; GRBL's F is the *vector* feed, so a speed v on each of the two
axes needs F = v sqrt(2). In "ganged" mode (GRBL's dual-motor build) one axis
drives both motors and F = v. A long move is streamed (`MotionStream`) in short
segments, never more than `injector.stream_window_m` ahead of the motors: GRBL
has no host watchdog, so whatever sits in its planner runs on if the host dies.
"""

from __future__ import annotations

import collections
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

HALTING_ALARMS = frozenset({1, 2})
"""Hard and soft limit: GRBL then answers nothing but a reset (grbl/protocol.c)."""
RESET_BANNER_S = 1.5
"""Longest real wait for the banner after one reset (GRBL: ~0.5 s after ALARM:3, more on a loaded host)."""
RESET_ATTEMPTS = 4
"""Resets sent at most by `reset()` (one within ~0.5 s of a limit alarm is swallowed)."""
REQUERY_S = 0.25
"""A `?` unanswered this long (real s) was lost (e.g. to a reset): ask again."""

_RESET = "\x00reset"  # sentinels in the response queue: a reset, a halting alarm
_HALT = "\x00halt"


@dataclass(frozen=True)
class GrblStatus:
    """One status report: state ("Idle", "Run", "Hold:0", "Alarm", ...), positions in mm.

    `mpos_mm` is the machine position (reported as MPos, or WPos + WCO when
    GRBL reports work positions, $10=0); `wco_mm` is the work coordinate
    offset last reported (zeros until GRBL sends one).
    """

    t_ns: int
    state: str
    mpos_mm: tuple[float, float, float]
    feed_mm_min: float
    round_trip_ns: int
    wco_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def axis_mm(self, axis: str) -> float:
        return self.mpos_mm[AXES.index(axis)]

    @property
    def wpos_mm(self) -> tuple[float, float, float]:
        return tuple(m - o for m, o in zip(self.mpos_mm, self.wco_mm))  # type: ignore[return-value]


def _xyz(value: str) -> tuple[float, float, float]:
    vals = [float(v) for v in value.split(",")]
    return (*vals, 0.0, 0.0, 0.0)[:3]  # type: ignore[return-value]


def parse_status(
    line: str,
    t_ns: int = 0,
    round_trip_ns: int = 0,
    wco_mm: tuple[float, float, float] | None = None,
) -> GrblStatus:
    """Parse `<Idle|MPos:0.000,1.000,0.000|FS:0,0>` or `<Idle|WPos:..|FS:..|WCO:..>`.

    Fields come in any order; `wco_mm` is the offset known from earlier reports
    (GRBL sends WCO only every 10-30 reports and when it changes).
    """
    body = line.strip()[1:-1].split("|")
    state, feed = body[0], 0.0
    mpos: tuple[float, float, float] | None = None
    wpos: tuple[float, float, float] | None = None
    wco = wco_mm or (0.0, 0.0, 0.0)
    for part in body[1:]:
        key, _, value = part.partition(":")
        if key == "MPos":
            mpos = _xyz(value)
        elif key == "WPos":
            wpos = _xyz(value)
        elif key == "WCO":
            wco = _xyz(value)
        elif key in ("FS", "F"):
            feed = float(value.split(",")[0])
    if mpos is None:
        w = wpos or (0.0, 0.0, 0.0)
        mpos = (w[0] + wco[0], w[1] + wco[1], w[2] + wco[2])
    return GrblStatus(t_ns, state, mpos, feed, round_trip_ns, wco)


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
        self.queued_motion_mm: Callable[[], float] | None = None
        """Motion GRBL may still hold (set by the injector): said when the link is lost."""
        self.version: str | None = None
        self.build_info: list[str] = []
        self.alarm: GrblAlarm | None = None
        self.halted = False  # in ALARM:1/2 until a reset's banner
        self.link_error: LinkLost | None = None
        self.status: GrblStatus | None = None
        self.wco_mm: tuple[float, float, float] | None = None
        self.messages: list[str] = []
        self._responses: queue.Queue[str] = queue.Queue()
        self._info: list[str] = []
        self._write_lock = threading.Lock()
        self._command_lock = threading.Lock()
        self._status_cond = threading.Condition()
        self._status_seq = 0
        self._query_sent_ns = 0
        self._query_sent_real = 0.0
        self._round_trips: collections.deque[int] = collections.deque(maxlen=64)
        self._banner = threading.Event()
        self._ready = threading.Event()  # a banner since the last reset: GRBL listens
        self._running = threading.Event()
        self._thread: threading.Thread | None = None

    # -- connection --------------------------------------------------------------------
    def connect(self) -> str:
        """Start the reader, reset, wait for the banner; returns GRBL's version.

        Refuses (DeviceError) a controller that is in Alarm after the reset:
        homing enabled ($22=1) powers GRBL up locked, and a reset while moving
        leaves it locked; either needs the operator.
        """
        self.port.timeout = 0.02
        self._running.set()
        self._thread = threading.Thread(target=self._read_loop, name="grbl-reader", daemon=True)
        self._thread.start()
        try:
            self.reset()
        except DeviceError:
            raise DeviceError(
                f"injector controller on {getattr(self.port, 'port', '?')}: no GRBL banner "
                f"after a soft reset (is it a GRBL 1.1 board, at injector.baud?)"
            ) from None
        assert self.version is not None
        if not self.version.startswith("1.1"):
            raise DeviceError(f"injector controller runs Grbl {self.version}; this needs 1.1")
        self.build_info = [ln for ln in self.send("$I") if ln.startswith("[")]
        st = self.query_status()
        if st.state.startswith("Alarm"):
            why = (
                f"after {self.alarm}" if self.alarm is not None
                else "at power-up: homing is enabled ($22=1), so GRBL starts locked"
            )  # fmt: skip
            raise DeviceError(
                f"injector controller is in Alarm {why}; home the injectors ($H) or, once "
                f"the rig is safe, unlock them ($X), then retry"
            )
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
        """Send 0x18. GRBL discards a pending `?` and unanswered lines; until its banner
        the driver sends nothing (bytes in that window get no reply)."""
        self._banner.clear()
        self._ready.clear()
        with self._status_cond:
            self._query_sent_ns = 0
            self._status_cond.notify_all()
        self._responses.put(_RESET)
        self.realtime(SOFT_RESET)

    def reset(self, attempts: int = RESET_ATTEMPTS) -> None:
        """Soft-reset until the banner comes (GRBL swallows one sent too soon after a
        limit alarm); raises DeviceError after `attempts` resets without a banner."""
        for _ in range(attempts):
            self.soft_reset()
            if self._banner.wait(max(RESET_BANNER_S, self.response_timeout_s / attempts)):
                return
            if self.link_error is not None:
                raise self.link_error
        raise DeviceError(f"injector controller: no banner after {attempts} soft resets")

    def _raise_if_failed(self) -> None:
        if self.link_error is not None:
            raise self.link_error
        if self.halted and self.alarm is not None:
            raise self.alarm

    def _wait_ready(self, deadline: float, what: str) -> None:
        while not self._ready.wait(0.02):
            self._raise_if_failed()
            if time.monotonic() > deadline:
                raise DeviceError(f"injector controller: no banner after a reset ({what})")

    def send(self, line: str, timeout_s: float | None = None) -> list[str]:
        """Send one line, wait for `ok`; returns the lines GRBL sent before it.

        Raises GrblCommandError on error:N, GrblAlarm if GRBL is (or goes) in alarm
        on the way, LinkLost if the link ends, DeviceError on a timeout or when a
        reset discards the line.
        """
        timeout = self.response_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        with self._command_lock:
            self._wait_ready(deadline, f"to send {line!r}")
            self._raise_if_failed()
            while not self._responses.empty():
                self._responses.get_nowait()
            self._info = []
            self.write(line.encode("ascii") + b"\n")
            while True:
                try:
                    reply = self._responses.get(timeout=0.05)
                except queue.Empty:
                    self._raise_if_failed()
                    if time.monotonic() > deadline:
                        raise DeviceError(
                            f"injector controller: no answer to {line!r} within {timeout} s"
                        ) from None
                    continue
                if reply == "ok":
                    return list(self._info)
                if reply == _RESET:
                    raise DeviceError(f"injector controller: {line!r} discarded by a reset")
                if reply == _HALT:
                    self._raise_if_failed()
                    continue
                if reply.startswith("error:"):
                    code = int(reply[6:])
                    if code == 9 and self.alarm is not None:
                        raise self.alarm
                    raise GrblCommandError(code, line)

    def query_status(self, timeout_s: float | None = None) -> GrblStatus:
        """Send `?` (unless one is on its way: share its answer) and wait for the report."""
        timeout = self.response_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        self._wait_ready(deadline, "for a status report")
        with self._status_cond:
            seq = self._status_seq
            while self._status_seq <= seq:
                self._raise_if_failed()
                real = time.monotonic()
                lost = not self._query_sent_ns or real - self._query_sent_real > REQUERY_S
                if lost and self._ready.is_set():
                    self._query_sent_ns = self.clock.now_ns()
                    self._query_sent_real = real
                    self.write(STATUS_QUERY)
                if real > deadline:
                    raise DeviceError(f"injector controller: no status report within {timeout} s")
                self._status_cond.wait(min(0.05, max(deadline - real, 0.001)))
            assert self.status is not None
            return self.status

    def wait_status(self, after_seq: int, timeout_s: float) -> GrblStatus | None:
        """The first report numbered above `after_seq` (someone else asked), or None."""
        with self._status_cond:
            self._status_cond.wait_for(
                lambda: self._status_seq > after_seq or self.link_error is not None or self.halted,
                timeout_s,
            )
            return self.status if self._status_seq > after_seq else None

    @property
    def status_seq(self) -> int:
        return self._status_seq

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
    def _report_delay_ns(self, rtt_ns: int, length: int) -> int:
        """When GRBL took the report, after the `?` went out: the midpoint of the round
        trip, less the report's own time on the line where the line is paced (10 bits a
        byte at the port's baud, ~5 ms for 60 bytes at 115200: GRBL takes the report, then
        sends it). A pty is not paced: its round trips are shorter than that line time."""
        baud = float(getattr(self.port, "baudrate", 0) or 0)
        line_ns = int((length + 2) * 10 / baud * 1e9) if baud > 0 else 0
        self._round_trips.append(rtt_ns)
        paced = line_ns > 0 and min(self._round_trips) >= 0.8 * line_ns
        return max(rtt_ns - line_ns, 0) // 2 if paced else rtt_ns // 2

    def _lost(self, message: str) -> None:
        if self.link_error is None:
            queued = None
            if self.queued_motion_mm is not None:
                with contextlib.suppress(Exception):
                    queued = self.queued_motion_mm()
            if queued is None:
                tail = "the motors may still run: at most the motion queued in the controller"
            else:
                tail = (
                    f"the motors may still run: at most the queued motion, "
                    f"{queued:.1f} mm of injection"
                )
            self.link_error = LinkLost(f"{message}; {tail}")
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
                stamp = sent + self._report_delay_ns(rtt, len(line)) if sent else now
                try:
                    st = parse_status(line, stamp, rtt, self.wco_mm)
                except ValueError:
                    self.messages.append(line)  # torn report: the query is asked again
                    return
                self.status = st
                self.wco_mm = st.wco_mm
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
            if code in HALTING_ALARMS:
                self.halted = True
                self._responses.put(_HALT)
                with self._status_cond:
                    self._status_cond.notify_all()
            if self.on_alarm is not None:
                self.on_alarm(self.alarm)
        elif (m := _BANNER.search(line)) is not None:
            self.version = m.group(1)
            self.halted = False
            with self._status_cond:
                self._query_sent_ns = 0  # whatever was pending died with the reset
            self._banner.set()
            self._ready.set()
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
        self.stream: MotionStream | None = None
        if driver is not None:
            driver.queued_motion_mm = self.queued_motion_mm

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

    def segment_line(self, delta_m: float, speed_m_s: float) -> str:
        """`move_line` without spaces, to 1 um: a streamed segment (more fit GRBL's buffer)."""
        c = self.config
        mm = delta_m * 1e3
        if c.mode == "ganged":
            return f"G91G1{c.master_axis}{mm:.3f}F{speed_m_s * 60e3:.1f}"
        feed = speed_m_s * 60e3 * math.sqrt(2)
        return f"G91G1{c.slave_axis}{mm:.3f}{c.master_axis}{mm:.3f}F{feed:.1f}"

    def move(self, delta_m: float, speed_m_s: float) -> None:
        """One G1 for the whole move (short moves; long ones: `stream_move`)."""
        self.driver.send(self.move_line(delta_m, speed_m_s))

    def stream_move(self, delta_m: float, speed_m_s: float) -> MotionStream:
        """Start streaming a relative move in segments (see `MotionStream`)."""
        self.move_line(delta_m, speed_m_s)  # validates the speed before anything moves
        if self.stream is not None and self.stream.running:
            raise RigError("injector: a streamed move is still running")
        self.stream = MotionStream(self, delta_m, speed_m_s)
        self.stream.start()
        return self.stream

    def queued_motion_mm(self) -> float:
        """Motion the controller may hold beyond the last reported position (mm)."""
        s = self.stream
        return s.queued_mm() if s is not None and s.running else 0.0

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

        A reset in Hold:0 keeps the position and raises no alarm; a hold while
        idle is Hold:0 too (lines then wait for `~`), so the reset always follows.
        In a limit alarm GRBL has stopped the motors itself: nothing is sent.
        """
        stream = self.stream
        if stream is not None:
            stream.cancel()
        drv = self.driver
        if drv.halted:
            return
        drv.feed_hold()
        deadline = time.monotonic() + timeout_s
        while True:
            st = drv.query_status()
            if st.state in ("Hold:0", "Idle") or st.state.startswith("Alarm"):
                break
            if time.monotonic() > deadline:
                raise DeviceError(f"injectors still moving {timeout_s} s after a feed hold")
            time.sleep(0.005)
        drv.reset()
        if stream is not None:
            stream.join(timeout_s)


class MotionStream:
    """A relative move of both injectors streamed as short G1 segments.

    GRBL keeps running whatever its planner holds, so the motion sent beyond
    the last reported position is kept at most `injector.stream_window_m`:
    that is all the rod can move if the host dies. Collinear segments at one
    feed join at full speed in GRBL's planner, which only has to be able to
    stop at the end of what it holds: the window must exceed the stopping
    distance v^2 / 2a (checked in the configuration), or the planner slows.

    Lines go out by GRBL's character-counting protocol: as many as fit in its
    128-byte receive buffer are on their way at once, each `ok` frees its
    line's bytes, so the round trip of one `ok` (10-30 ms on a loaded host
    running grbl-sim) does not starve the planner.

    At a clock speed-up (emulated devices only) the host could not send the
    lines fast enough: segments then grow so at most `MAX_LINES_PER_REAL_S`
    go out per real second, and the window with them.
    """

    MAX_LINES_PER_REAL_S = 200.0
    RX_BUFFER_BYTES = 127  # GRBL 1.1's serial receive buffer (128) less one

    def __init__(self, injector: GrblInjector, delta_m: float, speed_m_s: float) -> None:
        self.injector = injector
        self.driver = injector.driver
        c = injector.config
        self.speed_m_s = speed_m_s
        self.direction = 1.0 if delta_m >= 0 else -1.0
        self.total_mm = abs(delta_m) * 1e3
        speedup = self.driver.clock.speedup
        seg = max(c.stream_segment_m, speed_m_s * speedup / self.MAX_LINES_PER_REAL_S)
        self.segment_mm = seg * 1e3
        self.window_mm = max(c.stream_window_m, 3 * seg) * 1e3
        self.sent_mm = 0.0  # along the move, sent to the controller
        self.done_mm = 0.0  # along the move, last reported
        self.segments = 0
        self.error: RigError | None = None
        self.finished = threading.Event()  # every segment sent and answered (or stopped)
        self._cancel = threading.Event()
        self._start_mm = 0.0
        self._in_flight: collections.deque[int] = collections.deque()  # bytes of unanswered lines
        self._thread = threading.Thread(target=self._loop, name="grbl-stream", daemon=True)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def start(self) -> None:
        st = self.driver.query_status()
        self._start_mm = st.axis_mm(self.injector.config.master_axis)
        self._thread.start()

    def cancel(self) -> None:
        """Send no more segments (what GRBL holds still runs: hold or reset it)."""
        self._cancel.set()

    def join(self, timeout_s: float | None = None) -> None:
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    def queued_mm(self) -> float:
        """Sent but not yet reported as done (an upper bound of what GRBL holds)."""
        return max(0.0, self.sent_mm - self.done_mm)

    def _progress(self, st: GrblStatus) -> float:
        pos = st.axis_mm(self.injector.config.master_axis)
        return (pos - self._start_mm) * self.direction

    def _segment(self) -> tuple[str, float] | None:
        """The next segment's line and length (mm), or None when all is sent."""
        left = self.total_mm - self.sent_mm
        if left <= 1e-9:
            return None
        step = min(self.segment_mm, left)
        if left - step < 0.25 * self.segment_mm:
            step = left  # no sliver of a last segment
        # Between rounded cumulative targets: the segments add up to the move exactly.
        delta = round(self.sent_mm + step, 3) - round(self.sent_mm, 3)
        return self.injector.segment_line(self.direction * delta * 1e-3, self.speed_m_s), step

    def _answer(self, reply: str, line_hint: str) -> None:
        drv = self.driver
        if reply == "ok":
            if self._in_flight:
                self._in_flight.popleft()
            return
        if reply == _RESET:
            raise DeviceError("injector controller: streamed segments discarded by a reset")
        if reply == _HALT:
            drv._raise_if_failed()
            return
        if reply.startswith("error:"):
            code = int(reply[6:])
            if code == 9 and drv.alarm is not None:
                raise drv.alarm
            raise GrblCommandError(code, line_hint)

    def _loop(self) -> None:
        drv = self.driver
        poll_s = 0.5 / max(self.injector.config.status_rate_hz, 1.0)
        deadline_s = drv.response_timeout_s
        try:
            with drv._command_lock:
                drv._wait_ready(time.monotonic() + deadline_s, "to stream a move")
                while not drv._responses.empty():
                    drv._responses.get_nowait()
                seq, last_news = drv.status_seq, time.monotonic()
                last_answer = last_news
                nxt = self._segment()
                while not self._cancel.is_set() and (nxt is not None or self._in_flight):
                    drv._raise_if_failed()
                    st = drv.status
                    if st is not None:
                        self.done_mm = max(self.done_mm, self._progress(st))
                    if nxt is not None:
                        line, step = nxt
                        room = self.RX_BUFFER_BYTES - sum(self._in_flight) >= len(line) + 1
                        if room and self.sent_mm + step - self.done_mm <= self.window_mm + 1e-9:
                            drv.write(line.encode("ascii") + b"\n")
                            self._in_flight.append(len(line) + 1)
                            self.sent_mm += step
                            self.segments += 1
                            nxt = self._segment()
                            continue
                    # Full (buffer or window): wait for an answer or a newer position.
                    try:
                        self._answer(drv._responses.get(timeout=poll_s), line if nxt else "")
                        last_answer = time.monotonic()
                        while not drv._responses.empty():
                            self._answer(drv._responses.get_nowait(), "")
                    except queue.Empty:
                        pass
                    if drv.status_seq != seq:
                        seq, last_news = drv.status_seq, time.monotonic()
                    elif time.monotonic() - last_news > 4 * poll_s:
                        drv.query_status()  # nobody polls: ask ourselves
                        seq, last_news = drv.status_seq, time.monotonic()
                    if not self._in_flight:
                        last_answer = time.monotonic()
                    elif time.monotonic() - last_answer > deadline_s:
                        raise DeviceError(
                            f"injector controller: no answer to a streamed segment within "
                            f"{deadline_s} s"
                        )
        except RigError as exc:
            if not self._cancel.is_set():
                self.error = exc
        finally:
            self.finished.set()
