"""A GRBL 1.1 emulator on a pty: line protocol, realtime bytes, settings, motion, alarms.

What it implements of GRBL 1.1h: `ok`/`error:N` per line; realtime `?` (status
`<State|MPos:x,y,z|FS:f,0>`, or WPos with WCO when $10=0), `!` feed hold
(decelerates: Hold:1, then Hold:0; from Idle straight to Hold:0), `~` resume,
0x18 soft reset (ALARM:3 if moving; banner), 0x85 jog cancel, 0x90-0x94 feed
override (re-plans the move in progress from its speed); `$$`, `$I`,
`$X`, `$N=V`; `$J=` jogs; G90/G91, G20/G21, G0/G1 with F (mm/min, the vector
feed), G10 L20 P1 (work offset); error:9 in Alarm, error:22 without a feed.
Each move runs a trapezoidal speed profile with the per-axis limits
($110-$112 mm/min, $120-$122 mm/s^2) projected on the move's direction,
against the rig clock. Like GRBL's planner, a move queued collinear with the
running one at the same feed joins it at full speed: the motors stop only at
the end of what is queued.

The behaviours of genuine GRBL 1.1h the driver relies on (the shared exchange
suite, tests/test_grbl_exchanges.py, runs against this emulator and the real
firmware alike):

- a `?` still pending when a soft reset arrives is discarded (no report);
- after a reset while moving, ALARM:3 at once and the banner `BOOT_S` later;
  bytes arriving in between are lost;
- in a hard or soft limit alarm (ALARM:1, ALARM:2) neither `?` nor lines are
  answered until a reset, and a reset within `ALARM_DEAF_S` of the alarm is
  swallowed; afterwards the state is Alarm;
- while held (Hold:0/Hold:1, also `!` while Idle) lines wait unanswered for
  `~` (or are discarded by a reset);
- with homing enabled ($22=1) it powers up in Alarm without an ALARM line;
- soft limits ($20=1): a target outside [-$13x, 0] raises ALARM:2 (no `ok`).

Faults: `alarm(code)` (as a hard limit would: stop at once, ALARM:N),
`unplug()`, `power_cycle()`. It logs every received chunk with its rig time
(`rx_log`), for byte-level tests and the feed-hold latency test.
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
UNLOCK_MSG = "[MSG:'$H'|'$X' to unlock]\r\n"
DEFAULT_SETTINGS: dict[int, float] = {
    0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 1, 11: 0.010, 12: 0.002, 13: 0,
    20: 0, 21: 0, 22: 0, 23: 0, 24: 25.0, 25: 500.0, 26: 250, 27: 1.0, 30: 1000, 31: 0, 32: 0,
    100: 250.0, 101: 250.0, 102: 250.0, 110: 500.0, 111: 500.0, 112: 500.0,
    120: 10.0, 121: 10.0, 122: 10.0, 130: 200.0, 131: 200.0, 132: 200.0,
}  # fmt: skip
AXES = "XYZ"
_WORD = re.compile(r"([A-Z])([-+]?\d*\.?\d+)")
BOOT_S = 0.5
"""Rig seconds from ALARM:3 to the banner (genuine GRBL: ~0.5 s); input is lost meanwhile."""
ALARM_DEAF_S = 0.5
"""A reset this soon (rig s) after a limit alarm is swallowed, as by genuine GRBL."""
WCO_EVERY = 10
"""WCO goes into every 10th report (GRBL's idle refresh count), and when it changed."""
_REALTIME = (0x3F, 0x21, 0x7E, 0x18, 0x85, 0x90, 0x91, 0x92, 0x93, 0x94)


@dataclass
class _Move:
    """A straight move that starts at speed `v0` and ends at rest, cruising at most at `v`.

    `hold`: a feed hold's deceleration from `v0` to rest (its length follows).
    """

    start_ns: int
    start_mm: np.ndarray
    unit: np.ndarray
    length_mm: float
    v_mm_s: float
    a_mm_s2: float
    v0_mm_s: float = 0.0
    jog: bool = False
    hold: bool = False
    feed_mm_min: float = 0.0  # the programmed feed (before the feed override)
    t_acc: float = field(init=False)
    t_cruise: float = field(init=False)
    t_dec: float = field(init=False)
    v_peak: float = field(init=False)

    def __post_init__(self) -> None:
        a, v, v0 = self.a_mm_s2, self.v_mm_s, self.v0_mm_s
        if self.hold:  # v0 -> 0 over v0^2 / 2a
            self.length_mm = v0 * v0 / (2 * a)
            self.t_acc, self.t_cruise, self.t_dec, self.v_peak = 0.0, 0.0, v0 / a, v0
            return
        length = self.length_mm
        # v0 -> vp (at +-a), cruise at vp, vp -> 0: the highest vp <= v that fits. A move
        # entered faster than v (a feed override down) slows to v at a, as GRBL re-plans.
        vp = min(v, math.sqrt(a * length + 0.5 * v0 * v0))
        if v0 * v0 / (2 * a) >= length:
            vp = max(vp, v0)  # cannot even stop in time at full deceleration: as fast as allowed
        d_change = abs(vp * vp - v0 * v0) / (2 * a)
        d_dec = vp * vp / (2 * a)
        self.v_peak = vp
        self.t_acc = abs(vp - v0) / a
        self.t_dec = vp / a
        self.t_cruise = max(length - d_change - d_dec, 0.0) / vp if vp > 0 else 0.0
        if d_change + d_dec > length + 1e-9:  # only when v0 alone overshoots
            self.length_mm = d_change + d_dec

    @property
    def duration_s(self) -> float:
        return self.t_acc + self.t_cruise + self.t_dec

    @property
    def end_ns(self) -> int:
        return self.start_ns + int(self.duration_s * 1e9)

    @property
    def end_mm(self) -> np.ndarray:
        return self.start_mm + self.unit * self.length_mm

    def along(self, t_ns: int) -> tuple[float, float]:
        """(distance along the move in mm, speed in mm/s) at rig time t."""
        a, vp, v0 = self.a_mm_s2, self.v_peak, self.v0_mm_s
        tau = min(max((t_ns - self.start_ns) * 1e-9, 0.0), self.duration_s)
        sign = 1.0 if vp >= v0 else -1.0
        if tau < self.t_acc:
            return v0 * tau + 0.5 * sign * a * tau * tau, v0 + sign * a * tau
        s1 = v0 * self.t_acc + 0.5 * sign * a * self.t_acc**2
        if tau < self.t_acc + self.t_cruise:
            return s1 + vp * (tau - self.t_acc), vp
        td = tau - self.t_acc - self.t_cruise
        s2 = s1 + vp * self.t_cruise
        return s2 + vp * td - 0.5 * a * td * td, max(vp - a * td, 0.0)

    def position(self, t_ns: int) -> np.ndarray:
        s, _ = self.along(t_ns)
        return self.start_mm + self.unit * s


class GrblEmulator:
    """An emulated GRBL 1.1h board on `port` (powered up when constructed)."""

    def __init__(
        self,
        port: PtyPort,
        clock: Clock,
        *,
        version: str = "1.1h",
        settings: dict[int, float] | None = None,
    ) -> None:
        self.port = port
        self.clock = clock
        self.banner = BANNER.replace(b"1.1h", version.encode())
        self.settings = dict(DEFAULT_SETTINGS) | (settings or {})
        self.state = "Idle"
        self.position_mm = np.zeros(3)
        self.wco_mm = np.zeros(3)
        self.queue: list[tuple[np.ndarray, float, bool]] = []  # (target, feed mm/min, jog)
        self.move: _Move | None = None
        self.history: list[tuple[_Move, int | None]] = []  # (move, cut at ns), oldest first
        self.remaining: tuple[np.ndarray, float, bool] | None = None  # after a hold
        self.absolute = True
        self.feed_mm_min: float | None = None
        self.feed_override = 100  # percent (realtime 0x90-0x94)
        self.rx_log: list[tuple[int, bytes]] = []
        self.report_ns: list[int] = []  # rig time each status report was taken
        self.lines: list[str] = []
        self.halted = False  # ALARM:1/2: deaf but to a reset
        self._halt_ns = 0
        self._halt_msg_sent = False
        self._banner_due_ns: int | None = None  # booting after ALARM:3: input is lost
        self._held_lines: list[str] = []  # lines waiting for `~` during a hold
        self._status_pending = False
        self._reports = 0
        self._wco_changed = True
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._power_up()
        self._thread = threading.Thread(target=self._loop, name="grbl-emulator", daemon=True)
        self._thread.start()

    def _power_up(self) -> None:
        """GRBL's start: locked in Alarm (no ALARM line) when homing is enabled."""
        self.state = "Alarm" if self.settings[22] else "Idle"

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
            self._halt(code, now)

    def _halt(self, code: int, now: int) -> None:
        self.position_mm = self._position(now)
        self._set_move(None, now)
        self.queue, self.remaining, self._held_lines = [], None, []
        self.state = "Alarm"
        self._status_pending = False
        if code in (1, 2):
            self.halted, self._halt_ns, self._halt_msg_sent = True, now, False
        self._send(f"ALARM:{code}\r\n")

    def power_cycle(self) -> None:
        """Switch the board off and on: position lost (0), settings kept, banner."""
        with self._lock:
            now = self.clock.now_ns()
            self.position_mm = self._position(now) * 0.0
            self._set_move(None, now)
            self.history.append(
                (_Move(now, self.position_mm.copy(), np.array([1.0, 0, 0]), 0.0, 1.0, 1.0), None)
            )
            self.move = None
            self._reset_state()
            self.halted = False
            self._power_up()
            self._send(self.banner.decode() + (UNLOCK_MSG if self.state == "Alarm" else ""))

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
            v0_mm_s=v_start_mm_s,
            feed_mm_min=feed_mm_min,
        )
        self._set_move(move, now)
        self.state = "Jog" if jog else "Run"

    def _join(self, target: np.ndarray, feed_mm_min: float, jog: bool, now: int) -> bool:
        """Append a move collinear with the running one at its feed: one longer move, replanned
        from the present position and speed (GRBL's planner joins such blocks at full speed)."""
        move = self.move
        if move is None or move.hold or move.jog or jog or self.queue or now >= move.end_ns:
            return False
        delta = target - move.end_mm
        extra = float(np.linalg.norm(delta))
        if extra < 1e-9 or float(np.dot(delta / extra, move.unit)) < 1 - 1e-9:
            return False
        v_max, a = self._limits(move.unit)
        v = min(feed_mm_min / 60 * self.feed_override / 100, v_max)
        if abs(v - move.v_mm_s) > 1e-6 * max(v, 1.0):
            return False
        s, speed = move.along(now)
        pos = move.start_mm + move.unit * s
        length = float(np.linalg.norm(target - pos))
        joined = _Move(now, pos, move.unit.copy(), length, v, a, v0_mm_s=speed,
                       feed_mm_min=feed_mm_min)  # fmt: skip
        self._set_move(joined, now)
        return True

    def _override(self, b: int, now: int) -> None:
        """Feed override (0x90 100 %, 0x91/0x92 +-10 %, 0x93/0x94 +-1 %; 10-200 %): a
        feed move in progress is re-planned from its current position and speed."""
        step = {0x91: 10, 0x92: -10, 0x93: 1, 0x94: -1}.get(b)
        new = 100 if step is None else min(200, max(10, self.feed_override + step))
        if new == self.feed_override:
            return
        self.feed_override = new
        move = self.move
        if move is None or move.jog or move.hold or self.state != "Run":
            return
        s, v = move.along(now)
        if s >= move.length_mm - 1e-9:
            return
        self.position_mm = move.start_mm + move.unit * s
        self._start(move.end_mm, move.feed_mm_min or move.v_mm_s * 60, False, now, v_start_mm_s=v)

    def _advance(self, now: int) -> None:
        """Finish moves whose time is up; start the next queued one; send a due banner."""
        if self._banner_due_ns is not None and now >= self._banner_due_ns:
            self._banner_due_ns = None
            self._send(self.banner.decode() + UNLOCK_MSG)
        while True:
            if self.move is not None and now >= self.move.end_ns:
                end = self.move.end_ns
                self.position_mm = self.move.position(end)
                was_hold = self.move.hold
                self._set_move(None, end)
                if was_hold:
                    self.state = "Hold:0"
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
        if move is None or move.hold:
            return
        s, v = move.along(now)
        pos = move.start_mm + move.unit * s
        self.position_mm = pos
        decel = _Move(now, pos, move.unit, 0.0, v, move.a_mm_s2, v0_mm_s=max(v, 1e-9), hold=True)
        feed = move.feed_mm_min or move.v_mm_s * 60
        self.remaining = (move.end_mm, feed, move.jog) if keep_remaining else None
        if not keep_remaining:
            self.queue = []
        self._set_move(decel, now)

    def _reset_state(self) -> None:
        self.queue, self.remaining, self._held_lines = [], None, []
        self.absolute, self.feed_mm_min = True, None
        self._status_pending = False
        self._reports, self._wco_changed = 0, True

    # -- realtime bytes ----------------------------------------------------------------
    def _realtime(self, b: int, now: int) -> None:
        self._advance(now)
        if b == 0x18:
            self._soft_reset(now)
            return
        if self.halted:
            return  # deaf to all but a reset
        if b == ord("?"):
            self._status_pending = True  # answered by the main loop (after this chunk)
        elif b == ord("!"):
            if self.state == "Run":
                self._decelerate(now, keep_remaining=True)
                self.state = "Hold:1"
            elif self.state == "Idle":
                self.state = "Hold:0"  # GRBL 1.1: a hold while idle is a hold all the same
            elif self.state == "Jog":  # GRBL 1.1: a hold during a jog cancels it
                self._decelerate(now, keep_remaining=False)
        elif b == ord("~"):
            if self.state == "Hold:0":
                if self.remaining is not None:
                    target, feed, jog = self.remaining
                    self.remaining = None
                    self.position_mm = self._position(now)
                    self._start(target, feed, jog, now)
                if self.move is None:
                    self.state = "Idle"
                held, self._held_lines = self._held_lines, []
                for line in held:
                    self._line(line, now)
        elif b == 0x85 and self.state == "Jog":
            self._decelerate(now, keep_remaining=False)
        elif 0x90 <= b <= 0x94:
            self._override(b, now)

    def _soft_reset(self, now: int) -> None:
        if self.halted and now - self._halt_ns < ALARM_DEAF_S * 1e9:
            return  # swallowed, as genuine GRBL does right after a limit alarm
        moving = self.move is not None and not (self.move.hold and self.state == "Hold:0")
        self.position_mm = self._position(now)
        self._set_move(None, now)
        self._reset_state()
        self.feed_override = 100  # GRBL restores the overrides on reset
        if self.halted or moving:
            self.state = "Alarm"
        elif self.state != "Alarm":
            self.state = "Idle"
        self.halted = False
        if moving:
            self._send("ALARM:3\r\n")
            self._banner_due_ns = now + int(BOOT_S * 1e9)
            return
        self._send(self.banner.decode() + (UNLOCK_MSG if self.state == "Alarm" else ""))

    def _status(self, now: int) -> str:
        self.report_ns.append(now)
        pos = self._position(now)
        speed = 0.0
        if self.move is not None:
            speed = self.move.along(now)[1] * 60
        if self.settings[10] == 0:
            kind, shown = "WPos", pos - self.wco_mm
        else:
            kind, shown = "MPos", pos
        text = ",".join(f"{p:.3f}" for p in shown)
        extra = ""
        if self._wco_changed or self._reports % WCO_EVERY == 0:
            extra = "|WCO:" + ",".join(f"{p:.3f}" for p in self.wco_mm)
            self._wco_changed = False
        self._reports += 1
        return f"<{self.state}|{kind}:{text}|FS:{speed:.0f},0{extra}>\r\n"

    # -- lines -------------------------------------------------------------------------
    def _line(self, line: str, now: int) -> None:
        self.lines.append(line)
        self._advance(now)
        if self.halted:
            if not self._halt_msg_sent:
                self._halt_msg_sent = True
                self._send("[MSG:Reset to continue]\r\n")
            return
        if self.state.startswith("Hold"):
            self._held_lines.append(line)  # GRBL's main loop is suspended until `~`
            return
        reply = self._execute(line.strip().upper().replace(" ", ""), now)
        if reply:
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
            return self._motion(line[3:], jog=True, now=now)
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
        if self.state in ("Alarm", "Jog"):
            return "error:9\r\n"
        if m := re.fullmatch(r"G10L20P1((?:[XYZ][-+]?\d*\.?\d+)+)", line):
            pos = self._position(now)
            for letter, value in _WORD.findall(m.group(1)):
                i = AXES.index(letter)
                self.wco_mm[i] = pos[i] - float(value)
            self._wco_changed = True
            return "ok\r\n"
        return self._motion(line, jog=False, now=now)

    def _motion(self, line: str, *, jog: bool, now: int) -> str:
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
        if self.queue:
            base = self.queue[-1][0]
        elif self.move is not None and not self.move.hold:
            base = self.move.end_mm
        elif self.remaining is not None:
            base = self.remaining[0]
        else:
            base = self._position(now)
        target = base.copy()
        for i, v in axes.items():
            # G90 targets are work coordinates: machine = work + WCO
            target[i] = v + self.wco_mm[i] if absolute else base[i] + v
        if self.settings[20] and any(
            not -self.settings[130 + i] - 1e-9 <= target[i] <= 1e-9 for i in range(3)
        ):
            self._halt(2, now)  # soft limit: ALARM:2, the line gets no ok
            return ""
        rate = (feed or math.inf) if motion != 0 or jog else math.inf
        if not self._join(target, rate, jog, now):
            self.queue.append((target, rate, jog))
            self._advance(now)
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
            now = self.clock.now_ns()
            if not data:
                with self._lock:
                    self._advance(now)
                continue
            self.rx_log.append((now, data))
            with self._lock:
                for b in data:
                    if self._banner_due_ns is not None:
                        self._advance(self.clock.now_ns())
                        if self._banner_due_ns is not None:
                            continue  # booting: the byte is lost
                    if b in _REALTIME:
                        self._realtime(b, now)
                    elif b == 0x0A:
                        self._line(pending.decode("ascii", "replace"), now)
                        pending.clear()
                    elif b != 0x0D:
                        pending.append(b)
                if self._banner_due_ns is not None:
                    pending.clear()
                if self._status_pending:  # the main loop's next pass answers `?`
                    self._status_pending = False
                    self._send(self._status(self.clock.now_ns()))
