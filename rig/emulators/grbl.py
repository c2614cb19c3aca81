"""A GRBL 1.1 emulator on a pty: line protocol, realtime bytes, settings, motion, alarms.

What it implements of GRBL 1.1h: `ok`/`error:N` per line; realtime `?` (status
`<State|MPos:x,y,z|FS:f,0>`), `!` feed hold (decelerates: Hold:1, then Hold:0),
`~` resume, 0x18 soft reset (ALARM:3 if moving; banner), 0x85 jog cancel,
0x90-0x94 feed override (re-plans the move in progress from its speed);
`$$`, `$I`, `$X`, `$N=V`; `$J=` jogs; G90/G91, G20/G21, G0/G1 with F (mm/min,
the vector feed); error:9 in Alarm, error:22 without a feed. Each move runs
a trapezoidal speed profile with the per-axis limits ($110-$112 mm/min,
$120-$122 mm/s^2) projected on the move's direction, against the rig clock.

Faults: `alarm(code)` (as a hard limit would: stop at once, ALARM:N),
`unplug()`. It logs every received chunk with its rig time (`rx_log`), for
byte-level tests and the feed-hold latency test.
"""

from __future__ import annotations

import math
import re
import threading
from dataclasses import dataclass, field

import numpy as np

from rig.clock import Clock
from rig.emulators.pty import PtyPort

BANNER = b"\r\nGrbl 1.1h ['$' for help]\r\n"
DEFAULT_SETTINGS: dict[int, float] = {
    0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 1, 11: 0.010, 12: 0.002, 13: 0,
    20: 0, 21: 0, 22: 0, 23: 0, 24: 25.0, 25: 500.0, 26: 250, 27: 1.0, 30: 1000, 31: 0, 32: 0,
    100: 250.0, 101: 250.0, 102: 250.0, 110: 500.0, 111: 500.0, 112: 500.0,
    120: 10.0, 121: 10.0, 122: 10.0, 130: 200.0, 131: 200.0, 132: 200.0,
}  # fmt: skip
AXES = "XYZ"
_WORD = re.compile(r"([A-Z])([-+]?\d*\.?\d+)")


@dataclass
class _Move:
    """A straight move from rest to rest (or a deceleration from `v0` to rest)."""

    start_ns: int
    start_mm: np.ndarray
    unit: np.ndarray
    length_mm: float
    v_mm_s: float
    a_mm_s2: float
    v0_mm_s: float = 0.0
    jog: bool = False
    v_start_mm_s: float = 0.0  # a move re-planned while moving (feed override) starts here
    feed_mm_min: float = 0.0  # the programmed feed (before the override)
    t_acc: float = field(init=False)
    t_cruise: float = field(init=False)
    t_dec: float = field(init=False)
    v_peak: float = field(init=False)

    def __post_init__(self) -> None:
        a, v, v0, length = self.a_mm_s2, self.v_mm_s, self.v0_mm_s, self.length_mm
        if v0 > 0:  # a pure deceleration (feed hold): v0 -> 0 over v0^2 / 2a
            self.t_acc, self.t_cruise, self.t_dec, self.v_peak = 0.0, 0.0, v0 / a, v0
            self.length_mm = v0 * v0 / (2 * a)
            return
        if self.v_start_mm_s > 0:  # from v_start to v (up or down), cruise, down to rest
            vs = self.v_start_mm_s
            d_dec = v * v / (2 * a)
            d_ramp = abs(v * v - vs * vs) / (2 * a)
            if d_ramp + d_dec > length:  # no room to cruise: the highest speed that fits
                v = max(min(math.sqrt(max(a * length + vs * vs / 2, 0.0)), max(v, vs)), 1e-9)
                d_dec = v * v / (2 * a)
                d_ramp = abs(v * v - vs * vs) / (2 * a)
            self.v_peak = v
            self.t_acc = abs(v - vs) / a
            self.t_dec = v / a
            self.t_cruise = max(length - d_ramp - d_dec, 0.0) / v
            return
        d_acc = v * v / (2 * a)
        if 2 * d_acc >= length:
            self.v_peak = math.sqrt(a * length)
            self.t_acc = self.t_dec = self.v_peak / a
            self.t_cruise = 0.0
        else:
            self.v_peak = v
            self.t_acc = self.t_dec = v / a
            self.t_cruise = (length - 2 * d_acc) / v

    @property
    def duration_s(self) -> float:
        return self.t_acc + self.t_cruise + self.t_dec

    @property
    def end_ns(self) -> int:
        return self.start_ns + int(self.duration_s * 1e9)

    def along(self, t_ns: int) -> tuple[float, float]:
        """(distance along the move in mm, speed in mm/s) at rig time t."""
        a, vp = self.a_mm_s2, self.v_peak
        tau = min(max((t_ns - self.start_ns) * 1e-9, 0.0), self.duration_s)
        if self.v0_mm_s > 0:
            return vp * tau - 0.5 * a * tau * tau, vp - a * tau
        vs = self.v_start_mm_s
        ramp = a if vp >= vs else -a
        if tau < self.t_acc:
            return vs * tau + 0.5 * ramp * tau * tau, vs + ramp * tau
        s_acc = vs * self.t_acc + 0.5 * ramp * self.t_acc**2
        if tau < self.t_acc + self.t_cruise:
            return s_acc + vp * (tau - self.t_acc), vp
        td = tau - self.t_acc - self.t_cruise
        return s_acc + vp * self.t_cruise + vp * td - 0.5 * a * td * td, max(vp - a * td, 0.0)

    def position(self, t_ns: int) -> np.ndarray:
        s, _ = self.along(t_ns)
        return self.start_mm + self.unit * s


class GrblEmulator:
    """An emulated GRBL 1.1h board on `port`."""

    def __init__(self, port: PtyPort, clock: Clock, *, version: str = "1.1h") -> None:
        self.port = port
        self.clock = clock
        self.banner = BANNER.replace(b"1.1h", version.encode())
        self.settings = dict(DEFAULT_SETTINGS)
        self.state = "Idle"
        self.position_mm = np.zeros(3)
        self.queue: list[tuple[np.ndarray, float, bool]] = []  # (target, feed mm/min, jog)
        self.move: _Move | None = None
        self.history: list[tuple[_Move, int | None]] = []  # (move, cut at ns), oldest first
        self.remaining: tuple[np.ndarray, float, bool] | None = None  # after a hold
        self.absolute = True
        self.feed_mm_min: float | None = None
        self.feed_override = 100  # percent (realtime 0x90-0x94)
        self.rx_log: list[tuple[int, bytes]] = []
        self.lines: list[str] = []
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="grbl-emulator", daemon=True)
        self._thread.start()

    # -- what tests and the virtual rig read -----------------------------------------
    def axis_mm(self, axis: str, t_ns: int | None = None) -> float:
        """Machine position of one axis at rig time t (now by default)."""
        with self._lock:
            now = self.clock.now_ns()
            self._advance(now)
            return float(self.position_at(now if t_ns is None else t_ns)[AXES.index(axis)])

    def position_at(self, t_ns: int) -> np.ndarray:
        """Machine position (mm) at any rig time since the emulator started."""
        with self._lock:
            for move, cut in reversed(self.history):
                if move.start_ns <= t_ns:
                    return move.position(t_ns if cut is None else min(t_ns, cut))
            return self.history[0][0].start_mm.copy() if self.history else self.position_mm.copy()

    def _set_move(self, move: _Move | None, now: int) -> None:
        """Replace the current move (cutting it at `now`), keeping the history."""
        current = self.move
        cut = current is not None and now < current.end_ns
        if cut and self.history and self.history[-1][0] is current:
            self.history[-1] = (self.history[-1][0], now)
        self.move = move
        if move is not None:
            self.history.append((move, None))

    def length_source(self, axis: str = "Y", origin_mm: float = 0.0):  # type: ignore[no-untyped-def]
        """A function t_ns -> injected length (m) along `axis` (the master injector)."""
        return lambda t_ns: (self.axis_mm(axis, t_ns) - origin_mm) * 1e-3

    def first_rx_ns(self, byte: bytes, after_ns: int = 0) -> int | None:
        """Rig time at which `byte` first arrived after `after_ns`."""
        for t, chunk in self.rx_log:
            if t >= after_ns and byte in chunk:
                return t
        return None

    # -- faults ----------------------------------------------------------------------
    def alarm(self, code: int) -> None:
        """Enter Alarm as a hard limit would: motion stops at once, ALARM:N is sent."""
        with self._lock:
            now = self.clock.now_ns()
            self.position_mm = self._position(now)
            self._set_move(None, now)
            self.queue, self.remaining = [], None
            self.state = "Alarm"
        self._send(f"ALARM:{code}\r\n")

    def unplug(self) -> None:
        self._stop.set()
        self.port.unplug()

    def close(self) -> None:
        self._stop.set()
        self.port.close()
        self._thread.join(1.0)

    # -- motion ----------------------------------------------------------------------
    def _position(self, t_ns: int | None = None) -> np.ndarray:
        if self.move is None:
            return self.position_mm.copy()
        return self.move.position(self.clock.now_ns() if t_ns is None else t_ns)

    def _limits(self, unit: np.ndarray) -> tuple[float, float]:
        """(max speed mm/s, max acceleration mm/s^2) along `unit`, per-axis limits projected."""
        v, a = math.inf, math.inf
        for i, u in enumerate(unit):
            if abs(u) > 1e-12:
                v = min(v, self.settings[110 + i] / 60 / abs(u))
                a = min(a, self.settings[120 + i] / abs(u))
        return v, a

    def _start(
        self,
        target: np.ndarray,
        feed_mm_min: float,
        jog: bool,
        now: int,
        v_start_mm_s: float = 0.0,
    ) -> None:
        delta = target - self.position_mm
        length = float(np.linalg.norm(delta))
        if length < 1e-9:
            return
        unit = delta / length
        v_max, a = self._limits(unit)
        scale = 1.0 if jog or not math.isfinite(feed_mm_min) else self.feed_override / 100
        move = _Move(
            now,
            self.position_mm.copy(),
            unit,
            length,
            min(feed_mm_min / 60 * scale, v_max),
            a,
            jog=jog,
            v_start_mm_s=v_start_mm_s,
            feed_mm_min=feed_mm_min,
        )
        self._set_move(move, now)
        self.state = "Jog" if jog else "Run"

    def _override(self, b: int, now: int) -> None:
        """Feed override (0x90 100 %, 0x91/0x92 +-10 %, 0x93/0x94 +-1 %; 10-200 %): a
        feed move in progress is re-planned from its current position and speed."""
        step = {0x91: 10, 0x92: -10, 0x93: 1, 0x94: -1}.get(b)
        new = 100 if step is None else min(200, max(10, self.feed_override + step))
        if new == self.feed_override:
            return
        self.feed_override = new
        move = self.move
        if move is None or move.jog or move.v0_mm_s > 0 or self.state != "Run":
            return
        s, v = move.along(now)
        if s >= move.length_mm - 1e-9:
            return
        self.position_mm = move.start_mm + move.unit * s
        target = move.start_mm + move.unit * move.length_mm
        self._start(target, move.feed_mm_min, False, now, v_start_mm_s=v)

    def _advance(self, now: int) -> None:
        """Finish moves whose time is up; start the next queued one."""
        while True:
            if self.move is not None and now >= self.move.end_ns:
                end = self.move.end_ns
                self.position_mm = self.move.position(end)
                was_decel = self.move.v0_mm_s > 0
                self._set_move(None, end)
                if was_decel:
                    self.state = "Hold:0" if self.remaining is not None else "Idle"
                    return
                self.state = "Idle"
                if self.queue:
                    target, feed, jog = self.queue.pop(0)
                    self._start(target, feed, jog, end)
                    continue
            if self.move is None and self.queue and self.state in ("Idle", "Run", "Jog"):
                target, feed, jog = self.queue.pop(0)
                self._start(target, feed, jog, now)
                continue
            return

    def _decelerate(self, now: int, keep_remaining: bool) -> None:
        move = self.move
        if move is None or move.v0_mm_s > 0:
            return
        s, v = move.along(now)
        pos = move.start_mm + move.unit * s
        self.position_mm = pos
        decel = _Move(now, pos, move.unit, 0.0, v, move.a_mm_s2, v0_mm_s=max(v, 1e-9))
        target = move.start_mm + move.unit * move.length_mm
        feed = move.feed_mm_min or move.v_mm_s * 60
        self.remaining = (target, feed, move.jog) if keep_remaining else None
        if not keep_remaining:
            self.queue = []
        self._set_move(decel, now)

    # -- realtime bytes ----------------------------------------------------------------
    def _realtime(self, b: int) -> None:
        now = self.clock.now_ns()
        with self._lock:
            self._advance(now)
            if b == ord("?"):
                self._send(self._status(now))
            elif b == ord("!"):
                if self.state == "Run":
                    self._decelerate(now, keep_remaining=True)
                    self.state = "Hold:1"
                elif self.state == "Jog":  # GRBL 1.1: a hold during a jog cancels it
                    self._decelerate(now, keep_remaining=False)
            elif b == ord("~"):
                if self.state == "Hold:0" and self.remaining is not None:
                    target, feed, jog = self.remaining
                    self.remaining = None
                    self._start(target, feed, jog, now)
                    if self.move is None:
                        self.state = "Idle"
            elif 0x90 <= b <= 0x94:
                self._override(b, now)
            elif b == 0x85:
                if self.state == "Jog":
                    self._decelerate(now, keep_remaining=False)
            elif b == 0x18:
                moving = self.move is not None
                self.position_mm = self._position(now)
                self._set_move(None, now)
                self.queue, self.remaining = [], None
                self.absolute, self.feed_mm_min = True, None
                self.feed_override = 100  # GRBL restores the overrides on reset
                if moving:
                    self.state = "Alarm"
                    self._send("ALARM:3\r\n")
                elif self.state != "Alarm":
                    self.state = "Idle"
                self._send(self.banner.decode())
                if self.state == "Alarm":
                    self._send("[MSG:'$H'|'$X' to unlock]\r\n")

    def _status(self, now: int) -> str:
        pos = self._position(now)
        speed = 0.0
        if self.move is not None:
            speed = self.move.along(now)[1] * 60
        mpos = ",".join(f"{p:.3f}" for p in pos)
        return f"<{self.state}|MPos:{mpos}|FS:{speed:.0f},0>\r\n"

    # -- lines -------------------------------------------------------------------------
    def _line(self, line: str) -> None:
        self.lines.append(line)
        now = self.clock.now_ns()
        with self._lock:
            self._advance(now)
            reply = self._execute(line.strip().upper().replace(" ", ""), now)
        self._send(reply)

    def _execute(self, line: str, now: int) -> str:
        if not line:
            return "ok\r\n"
        if line == "$$":
            return "".join(f"${k}={v:g}\r\n" for k, v in sorted(self.settings.items())) + "ok\r\n"
        if line == "$I":
            return "[VER:1.1h.20190825:]\r\n[OPT:V,15,128]\r\nok\r\n"
        if line == "$X":
            if self.state == "Alarm":
                self.state = "Idle"
                return "[MSG:Caution: Unlocked]\r\nok\r\n"
            return "ok\r\n"
        if line.startswith("$J="):
            if self.state not in ("Idle", "Jog"):
                return "error:8\r\n"
            return self._motion(line[3:], jog=True)
        if line.startswith("$"):
            m = re.fullmatch(r"\$(\d+)=([-+]?\d*\.?\d+)", line)
            if not m:
                return "error:3\r\n"
            if self.state not in ("Idle", "Alarm"):
                return "error:8\r\n"
            key = int(m.group(1))
            if key not in self.settings:
                return "error:3\r\n"
            self.settings[key] = float(m.group(2))
            return "ok\r\n"
        if self.state == "Alarm":
            return "error:9\r\n"
        if self.state == "Jog":
            return "error:9\r\n"
        return self._motion(line, jog=False)

    def _motion(self, line: str, *, jog: bool) -> str:
        words = _WORD.findall(line)
        if "".join(a + b for a, b in words) != line:
            return "error:1\r\n" if not jog else "error:16\r\n"
        absolute = self.absolute
        motion: int | None = None
        feed = None if jog else self.feed_mm_min
        axes: dict[int, float] = {}
        for letter, value in words:
            v = float(value)
            if letter == "G":
                if v in (90, 91):
                    absolute = v == 90
                elif v in (20, 21):
                    if v == 20:
                        return "error:20\r\n"  # the emulator speaks millimetres only
                elif v in (0, 1):
                    if jog:
                        return "error:16\r\n"
                    motion = int(v)
                else:
                    return "error:20\r\n"
            elif letter == "F":
                feed = v
            elif letter in AXES:
                axes[AXES.index(letter)] = v
            else:
                return "error:20\r\n"
        if not jog:
            self.absolute = absolute
            if feed is not None:
                self.feed_mm_min = feed
        if not axes:
            return "error:16\r\n" if jog else "ok\r\n"
        if (jog or motion == 1) and not feed:
            return "error:22\r\n"
        # The target is relative to where the planner will be when this move starts.
        base = (
            self.queue[-1][0]
            if self.queue
            else (
                self.move.start_mm + self.move.unit * self.move.length_mm
                if self.move is not None and self.move.v0_mm_s == 0
                else self._position()
            )
        )
        target = base.copy() if absolute else base.copy()
        for i, v in axes.items():
            target[i] = v if absolute else base[i] + v
        rate = feed if motion != 0 or jog else math.inf
        self.queue.append((target, float(rate or math.inf), jog))
        self._advance(self.clock.now_ns())
        return "ok\r\n"

    # -- I/O -----------------------------------------------------------------------------
    def _send(self, text: str) -> None:
        self.port.write(text.encode("ascii"))

    def _loop(self) -> None:
        pending = bytearray()
        while not self._stop.is_set():
            data = self.port.read(0.002)
            if self.port.unplugged:
                return
            if not data:
                with self._lock:
                    self._advance(self.clock.now_ns())
                continue
            self.rx_log.append((self.clock.now_ns(), data))
            for b in data:
                if b in (0x3F, 0x21, 0x7E, 0x18, 0x85) or 0x90 <= b <= 0x94:
                    self._realtime(b)
                elif b == 0x0A:
                    self._line(pending.decode("ascii", "replace"))
                    pending.clear()
                elif b != 0x0D:
                    pending.append(b)
