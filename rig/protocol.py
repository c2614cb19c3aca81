"""The test protocol of the paper's section 3.3, run safely.

A test: (i) clean the pipe, (ii) condition the rod, (iii) prepare the injection
subsystem (operator steps), then `protocol.runs` times: record the slack-loop
tension for `tare_s` (the tare), (iv) inject at the case's speed until the
target length (refused before moving if beyond the pipe's or the spool's
length), lock-up, or the force limit, then (v) withdraw. Everything goes to
one recording with run boundaries as events; operator notes become "note"
events.

Failing safe: a force over the limit (feed hold from the acquisition thread),
a lost link, a GRBL alarm, Ctrl-C or any exception stops the motors, records
a "safety_stop" event with the reason, closes the recording cleanly and raises
`SafetyStop` (one line). Lock-up is an outcome, not a fault: injection stops,
the event is recorded, the rod is withdrawn and the next run starts.
"""

from __future__ import annotations

import contextlib
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Protocol

from rig.acquisition import Acquisition
from rig.config import RigConfig
from rig.devices import RigDevices
from rig.errors import RigError, SafetyStop

MANUAL_STEPS = (
    "clean the pipe: pull a cotton cloth through it to remove chalk from the last test",
    "condition the rod: coat it with chalk, wipe off the excess at constant pressure",
    "prepare the injection subsystem: thread the rod through slave and master, set the slack loop",
)


class Operator(Protocol):
    """The person at the rig (a console, or a script in tests)."""

    def confirm(self, step: str) -> None:
        """Block until the operator has done `step` (raise to abort)."""
        ...

    def notes(self) -> list[str]:
        """Notes typed since the last call."""
        ...

    def show(self, line: str) -> None: ...


class ConsoleOperator:
    """Prompts on the terminal; any line typed while a run goes on is a note."""

    def __init__(self, assume_yes: bool = False) -> None:
        self.assume_yes = assume_yes
        self._notes: queue.Queue[str] = queue.Queue()
        self._prompt_done = threading.Event()
        self._reader: threading.Thread | None = None

    def confirm(self, step: str) -> None:
        if self.assume_yes:
            print(f"[step] {step}: assumed done (--yes)")
            return
        input(f"[step] {step}\n       press Enter when done (Ctrl-C aborts) ")

    def notes(self) -> list[str]:
        if self._reader is None and not self.assume_yes and sys.stdin.isatty():
            self._reader = threading.Thread(target=self._read, daemon=True, name="notes")
            self._reader.start()
        out = []
        while not self._notes.empty():
            out.append(self._notes.get_nowait())
        return out

    def _read(self) -> None:
        for line in sys.stdin:
            if line.strip():
                self._notes.put(line.strip())

    def show(self, line: str) -> None:
        print(line, flush=True)


@dataclass
class ScriptedOperator:
    """An operator for tests: confirms every step, delivers notes queued by `add_note`."""

    prompts: list[str] = field(default_factory=list)
    shown: list[str] = field(default_factory=list)
    _pending: list[str] = field(default_factory=list)
    on_prompt: Callable[[str], None] | None = None

    def confirm(self, step: str) -> None:
        self.prompts.append(step)
        if self.on_prompt is not None:
            self.on_prompt(step)

    def add_note(self, text: str) -> None:
        self._pending.append(text)

    def notes(self) -> list[str]:
        out, self._pending = self._pending, []
        return out

    def show(self, line: str) -> None:
        self.shown.append(line)


@dataclass(frozen=True)
class RunOutcome:
    run: int
    tare_n: float
    stop_reason: str  # "target_reached" | "lockup"
    injected_length_m: float
    max_force_n: float
    lockup_length_m: float | None


@dataclass(frozen=True)
class ProtocolResult:
    path: Path
    runs: tuple[RunOutcome, ...]
    sync: dict[str, str]


def default_path(config: RigConfig) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path(config.protocol.output_dir) / f"test-{config.case.name}-{stamp}.mcap"


class ProtocolRun:
    """One test on `devices`, recorded to `path`."""

    POLL_S = 0.005  # rig seconds between checks of the run loop

    def __init__(
        self,
        config: RigConfig,
        devices: RigDevices,
        operator: Operator,
        path: str | Path | None = None,
    ) -> None:
        from sim.recording import RecordingWriter  # noqa: F401  (fail early if missing)

        self.config = config
        self.devices = devices
        self.clock = devices.clock
        self.operator = operator
        self.path = Path(path) if path is not None else default_path(config)
        self.outcomes: list[RunOutcome] = []
        self.run_index = 0
        self.acq: Acquisition | None = None
        self.writer: Any = None

    # -- the recording -------------------------------------------------------------------
    def _metadata(self) -> tuple[dict[str, dict[str, str]], dict[str, bytes]]:
        from sim.recording import channels
        from sim.recording.metadata import case_record

        case = self.config.case
        cal = self.devices.loadcell.calibration
        described = self.devices.describe()
        meta = {
            channels.METADATA_CASE: case_record(case),
            channels.METADATA_RUN: {
                "source": self.devices.source,
                "rig": self.config.name,
                "runs": str(self.config.protocol.runs),
                "clock_speedup": f"{self.clock.speedup:g}",
                "wall_time_offset_ns": str(time.time_ns() - self.clock.now_ns()),
                **{f"rig.{k}": v for k, v in self.config.flat().items()},
            },
            channels.METADATA_CALIBRATION: {
                "points": repr([list(p) for p in cal.points]),
                "gain_n_per_count": f"{cal.gain_n_per_count:.9g}",
                "offset_n": f"{cal.offset_n:.9g}",
                "max_residual_n": f"{cal.max_residual_n:.4g}",
                "force_limit_n": f"{self.config.loadcell.force_limit_n:g}",
                **{f"injector.{k}": v for k, v in described["injector"].items()},
                **{f"loadcell.{k}": v for k, v in described["loadcell"].items()},
            },
            channels.METADATA_CAMERA: {
                **described.get("camera", {"enabled": "false"}),
                "view": self.config.camera.view,
                "field_start_m": f"{self.config.camera.field_start_m:g}",
                "field_length_m": f"{self.config.camera.field_length_m:g}",
                "pipe_inner_diameter_m": f"{case.pipe.inner_diameter_m:g}",
            },
        }
        if "camera_top" in described:
            meta[channels.METADATA_CAMERA_TOP] = {
                **described["camera_top"],
                "view": "top",
                "field_start_m": f"{self.config.camera.field_start_m:g}",
                "field_length_m": f"{self.config.camera.field_length_m:g}",
                "pipe_inner_diameter_m": f"{case.pipe.inner_diameter_m:g}",
            }
        attachments = {
            "case.toml": case.to_toml().encode(),
            "rig.toml": self.config.to_toml().encode(),
        }
        return meta, attachments

    def event(self, kind: str, text: str = "", value: float = math.nan) -> None:
        self.writer.event(self.clock.now_ns(), kind, text, value, self.run_index)

    def _on_notice(self, notice: Any) -> None:
        """A device's notice (the live twin's lag, its failure): an event, shown; a fatal
        one stops the test like any fault."""
        with contextlib.suppress(Exception):
            self.writer.event(notice.t_ns, notice.kind, notice.text, notice.value, self.run_index)
        self.operator.show(notice.text)
        if notice.fatal and self.acq is not None:
            self.acq._on_fault(RigError(notice.text))

    def _on_shape(self, t_ns: int, centreline_m: Any, contact: Any, length_m: float) -> None:
        """The virtual rig's rod at a frame's exposure (/rod/shape: the truth its frames show)."""
        with contextlib.suppress(Exception):
            self.writer.rod(t_ns, centreline_m, contact, length_m)

    def _stall_distance_m(self) -> float | None:
        """The unmonitored-motion limit of the load-cell watchdog (`loadcell.stall_distance_m`);
        none for the virtual rig, whose force arrives late by the live twin's lag (recorded
        as twin_lag events, never extrapolated): there the time-based stall still holds."""
        if self.devices.source == "virtual-rig":
            return None
        return self.config.loadcell.stall_distance_m

    # -- the test ------------------------------------------------------------------------
    def run(self) -> ProtocolResult:
        from sim.recording import RecordingWriter

        for step in MANUAL_STEPS:
            self.operator.confirm(step)
        meta, attachments = self._metadata()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = RecordingWriter(self.path, meta, attachments, overwrite="rename")
        self.path = self.writer.path
        p = self.config.protocol
        self.acq = Acquisition(
            self.devices,
            self.writer,
            force_limit_n=self.config.loadcell.force_limit_n,
            status_rate_hz=self.config.injector.status_rate_hz,
            jpeg_quality=self.config.camera.jpeg_quality,
            camera_fps=self.config.camera.fps,
            stall_distance_m=self._stall_distance_m(),
        )
        for source in self.devices.notice_sources:
            source.subscribe(self._on_notice)
            shapes = getattr(source, "subscribe_shapes", None)
            if shapes is not None:  # the virtual rig's simulated rod, at each frame's time
                shapes(self._on_shape)
        reason: str | None = None
        try:
            self.acq.start()
            for i in range(1, p.runs + 1):
                self.run_index = self.acq.run_index = i
                self.outcomes.append(self._one_run(i))
            self.run_index = 0
            self.event(
                "note",
                "test complete: "
                + "; ".join(
                    f"run {o.run}: {o.stop_reason} at {o.injected_length_m:.3f} m"
                    for o in self.outcomes
                ),
            )
        except KeyboardInterrupt:
            reason = "interrupted by the operator (Ctrl-C)"
        except RigError as exc:
            reason = str(exc)
        except Exception as exc:  # fail safe on anything
            reason = f"unexpected {type(exc).__name__}: {exc}"
        finally:
            if reason is not None:
                self._emergency_stop(reason)
            sync = self._finish()
        if reason is not None:
            raise SafetyStop(f"{reason} ({self._motors()}; recording closed: {self.path})")
        return ProtocolResult(self.path, tuple(self.outcomes), sync)

    def _motors(self) -> str:
        """What is known of the motors after a stop: with the injector link lost, not much."""
        if self.devices.injector.driver.link_error is not None:
            return "motors not confirmed stopped: the injector link is lost"
        return "motors stopped"

    def _emergency_stop(self, reason: str) -> None:
        with contextlib.suppress(Exception):
            self.devices.injector.hold()
        with contextlib.suppress(Exception):
            self.devices.injector.stop(timeout_s=5.0)
        with contextlib.suppress(Exception):
            self.event("safety_stop", reason)
        self.operator.show(f"SAFETY STOP: {reason}")

    def _drain(self, timeout_s: float = 60.0) -> None:
        """Let devices that lag the clock (the live twin) deliver up to now before the
        recording closes, so a late stream is recorded in full, not cut."""
        assert self.acq is not None
        t_end = self.clock.now_ns()
        for source in self.devices.notice_sources:
            wait = getattr(source, "wait_caught_up", None)
            if wait is not None:
                wait(t_end, timeout_s)
        # then the last samples' way to the host (stamps of a late stream may fall short
        # of t_end: the DAQ clock fit maps late arrivals; so a short bound)
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline and self.acq.fault is None:
            recent = self.acq.force_recent
            if recent and recent[-1][0] >= t_end - 10_000_000:
                break
            time.sleep(0.002)

    def _finish(self) -> dict[str, str]:
        sync: dict[str, str] = {}
        assert self.acq is not None
        if self.devices.notice_sources:
            with contextlib.suppress(Exception):
                self._drain()
        with contextlib.suppress(Exception):
            self.acq.stop()
        with contextlib.suppress(Exception):
            sync = self.acq.sync_report()
            self.writer.add_metadata("sync", sync)
        self.writer.close()
        return sync

    # -- one run -------------------------------------------------------------------------
    def _check(self) -> None:
        assert self.acq is not None
        self.acq.raise_fault()
        trip = self.acq.limit.trip
        if trip is not None:
            raise SafetyStop(
                f"force {trip.force_n:.3f} N beyond loadcell.force_limit_n = "
                f"{self.config.loadcell.force_limit_n:g} N (feed hold sent "
                f"{(trip.hold_sent_ns - trip.arrival_ns) * 1e-6:.2f} ms after the sample arrived)"
            )
        for note in self.operator.notes():
            self.event("note", note)

    def _sleep(self, rig_s: float) -> None:
        end = self.clock.now_ns() + int(rig_s * 1e9)
        while self.clock.now_ns() < end:
            self._check()
            self.clock.sleep(min(self.POLL_S, (end - self.clock.now_ns()) * 1e-9))

    def _status(self) -> Any:
        assert self.acq is not None
        return self.acq.wait_status(self.acq.status_count)

    def _one_run(self, i: int) -> RunOutcome:
        acq, inj, cfg = self.acq, self.devices.injector, self.config
        assert acq is not None
        p, case = cfg.protocol, cfg.case
        self.operator.show(f"run {i}/{p.runs}: recording the slack-loop tension for {p.tare_s:g} s")
        self.event("run_start", f"run {i} of {p.runs}")
        self._status()
        inj.zero()
        # The tare: the slack loop's tension with the injectors at rest (paper: about 5 s).
        self.devices.loadcell.tare_n = 0.0
        acq.begin_tare()
        self._sleep(p.tare_s)
        tare = acq.end_tare()
        self.event("tare_done", f"slack-loop tension {tare:.4f} N over {p.tare_s:g} s", tare)

        target = case.injection.target_length_m
        speed = case.injection.speed_m_s
        st = self._status()
        already = inj.injected_length_m(st)
        if already + target > cfg.reach_m + 1e-9:
            raise SafetyStop(
                f"refused before moving: injecting {target:g} m from {already:.3f} m exceeds "
                f"{cfg.reach_m:g} m (the pipe's length and the spool's, the shorter)"
            )
        acq.limit.rearm()
        from rig.safety import LockupDetector

        lock = LockupDetector(p.lockup_slope_n_per_m, p.lockup_window_m, p.lockup_min_force_n)
        acq.lockup = lock
        self.event("inject_start", f"inject {target:g} m at {speed:g} m/s", speed)
        acq.commanded_speed_m_s = speed
        # Streamed in segments: GRBL never holds more than injector.stream_window_m of it.
        stream = inj.stream_move(target, speed)
        self.operator.show(f"run {i}: injecting {target:g} m at {speed:g} m/s")
        reason, max_force, length = "target_reached", -math.inf, 0.0
        moving_seen = False
        while True:
            self._check()
            if stream.error is not None:
                raise stream.error
            st = self._status()
            length = inj.injected_length_m(st)
            force = acq.force_n()
            if force is not None:
                max_force = max(max_force, force)
                if lock.poll():
                    inj.stop()
                    reason = "lockup"
                    self.event(
                        "lockup",
                        f"force rising {lock.slope_at_detection:.3g} N/m over "
                        f"{p.lockup_window_m:g} m of injection from {lock.detected_at_m:.4f} m",
                        lock.detected_at_m or length,
                    )
                    break
            moving_seen = moving_seen or st.state == "Run"
            if (
                stream.finished.is_set()
                and st.state == "Idle"
                and (moving_seen or length >= target - 1e-4)
            ):
                self.event("target_reached", f"injected {length:.4f} m", length)
                break
            self.clock.sleep(self.POLL_S)
        acq.commanded_speed_m_s = 0.0
        acq.lockup = None
        st = self._status()
        length = inj.injected_length_m(st)
        self._withdraw(length)
        self._sleep(p.settle_s)
        self.event("run_end", f"run {i}: {reason} at {length:.4f} m", length)
        return RunOutcome(i, tare, reason, length, max_force, lock.detected_at_m)

    def _withdraw(self, length_m: float) -> None:
        acq, inj = self.acq, self.devices.injector
        assert acq is not None
        speed = self.config.protocol.withdraw_speed_m_s
        self.event("withdraw_start", f"withdraw {length_m:.4f} m at {speed:g} m/s", speed)
        if length_m <= 1e-6:
            return
        acq.commanded_speed_m_s = -speed
        stream = inj.stream_move(-length_m, speed)
        moving_seen = False
        while True:
            self._check()
            if stream.error is not None:
                raise stream.error
            st = self._status()
            moving_seen = moving_seen or st.state == "Run"
            if (
                stream.finished.is_set()
                and st.state == "Idle"
                and (moving_seen or inj.injected_length_m(st) <= 1e-4)
            ):
                break
            self.clock.sleep(self.POLL_S)
        acq.commanded_speed_m_s = 0.0


def run_test(
    config: RigConfig,
    devices: RigDevices,
    operator: Operator,
    path: str | Path | None = None,
) -> ProtocolResult:
    """Run one test (all its runs) on `devices`; see `ProtocolRun`."""
    return ProtocolRun(config, devices, operator, path).run()
