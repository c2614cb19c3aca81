"""The load-cell DAQ firmware running in simavr: the board's own image on an emulated ATmega328P.

`build_firmware(dir)` builds rig/firmware/loadcell (the `.elf`/`.hex` that avrdude
flashes, and the simavr test bench) with its Makefile; `SimavrDaq` runs the image
with its UART on a pty (`device_path`, opened by the real driver exactly like the
board's USB serial port) and an ADS1220 model on its SPI bus whose differential
input follows a force waveform through `Ads1220FrontEnd` (the documented load cell
+ ADC). The bench logs every conversion (emulated cycle of its START/SYNC, the code)
and every byte the host sent, so tests can check the sample clock in emulated time.

`toolchain_missing()` says why it cannot run here (no avr-gcc, no simavr headers).

By hand, a board for `lockup rig run` without hardware (Ctrl-C ends it):

    python -m rig.emulators.simavr_daq --link /tmp/lcdaq --force 0.15
    # then loadcell.port = "/tmp/lcdaq" and loadcell.calibration as printed
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.clock import Clock
from rig.errors import DeviceError

FIRMWARE_DIR = Path(__file__).resolve().parents[1] / "firmware" / "loadcell"
F_CPU_HZ = 16_000_000
"""The Uno's clock: the bench counts emulated time in its cycles."""
ADC_FULL_SCALE = 1 << 23
SIMAVR_INCLUDE = Path("/usr/include/simavr/sim_avr.h")


def toolchain_missing() -> str | None:
    """Why the firmware cannot be built and run in simavr here (None: it can)."""
    for tool in ("make", "avr-gcc", "avr-objcopy", "cc"):
        if shutil.which(tool) is None:
            return f"{tool} not found (Debian: gcc-avr avr-libc simavr libsimavr-dev)"
    if not SIMAVR_INCLUDE.exists():
        return f"{SIMAVR_INCLUDE} not found (Debian: libsimavr-dev)"
    return None


@dataclass(frozen=True)
class FirmwareBuild:
    elf: Path
    hex: Path
    harness: Path


def build_firmware(build_dir: str | Path) -> FirmwareBuild:
    """`make -C rig/firmware/loadcell BUILD=build_dir all harness` (up to date: no work)."""
    build_dir = Path(build_dir).resolve()
    r = subprocess.run(
        ["make", "-C", str(FIRMWARE_DIR), f"BUILD={build_dir}", "all", "harness"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if r.returncode != 0:
        tail = (r.stdout + r.stderr).strip().splitlines()[-5:]
        raise DeviceError("firmware build failed: " + " | ".join(tail))
    return FirmwareBuild(
        build_dir / "loadcell.elf", build_dir / "loadcell.hex", build_dir / "simavr-harness"
    )


@dataclass(frozen=True)
class Ads1220FrontEnd:
    """A bridge load cell read ratiometrically by an ADS1220 (gain 128, reference = excitation).

    The paper's cell: 4.5 N capacity. `sensitivity_v_per_v` is the bridge output at
    capacity per volt of excitation (2 mV/V is typical of small beam cells). The
    gain must be what the firmware writes to the ADC (register 0: gain 128).
    """

    capacity_n: float = 4.5
    sensitivity_v_per_v: float = 0.002
    excitation_v: float = 5.0
    gain: int = 128

    @property
    def counts_per_n(self) -> float:
        return self.sensitivity_v_per_v * self.gain * ADC_FULL_SCALE / self.capacity_n

    @property
    def resolution_n(self) -> float:
        """One ADC count in newtons (the noise of a real ADC is larger: README)."""
        return 1.0 / self.counts_per_n

    def volts(self, force_n: float) -> float:
        """The bridge's differential output at this force."""
        return force_n * self.sensitivity_v_per_v * self.excitation_v / self.capacity_n

    def counts(self, force_n: float) -> int:
        """The ideal ADC code (rounded, clipped to int24), as the bench's ADS1220 gives it."""
        x = math.floor(self.volts(force_n) * self.gain / self.excitation_v * ADC_FULL_SCALE + 0.5)
        return max(-ADC_FULL_SCALE, min(ADC_FULL_SCALE - 1, x))

    def calibration(self) -> tuple[tuple[float, float], ...]:
        """Two-point `loadcell.calibration` for this front end: zero and capacity."""
        return ((0.0, 0.0), (self.counts_per_n * self.capacity_n, self.capacity_n))


@dataclass(frozen=True)
class BenchLog:
    """What the bench recorded, in emulated CPU cycles."""

    start_cycle: np.ndarray  # int64, the START/SYNC of each conversion (the sampling instant)
    code: np.ndarray  # int32, the ADC's result for it
    rx_cycle: np.ndarray  # int64, each byte the host sent, when the UART took it
    rx_byte: np.ndarray  # uint8


class SimavrDaq:
    """The firmware image in simavr, its UART on a pty, its ADC input following `wave`.

    `wave` is (t_s, force_n) points, linear in between, t = 0 at the first sample of
    the first stream. `speed` is emulated seconds per real second (0: as fast as the
    host allows; the pty paces it). `duration_s`: the bench stops that long after the
    first sample (None: it runs until `close()`). `link`: also a symlink to the pty
    there (a fixed name for `loadcell.port`). `live`: the force comes from `set_force`
    (or `follow`) instead of `wave`, so it can follow the rig (e.g. the injected length).
    """

    def __init__(
        self,
        build: FirmwareBuild,
        wave: Sequence[tuple[float, float]] = ((0.0, 0.0),),
        *,
        front_end: Ads1220FrontEnd | None = None,
        speed: float = 1.0,
        duration_s: float | None = None,
        workdir: str | Path | None = None,
        link: str | Path | None = None,
        live: bool = False,
    ) -> None:
        self.front_end = front_end or Ads1220FrontEnd()
        self._tmp = None if workdir else tempfile.TemporaryDirectory(prefix="simavr-daq-")
        self.workdir = Path(workdir) if workdir else Path(self._tmp.name)  # type: ignore[union-attr]
        self.log_path = self.workdir / "bench.log"
        wave_path = self.workdir / "wave.txt"
        wave_path.write_text(
            "".join(f"{t!r} {self.front_end.volts(f)!r}\n" for t, f in wave), encoding="ascii"
        )
        cmd = [
            str(build.harness),
            "--elf", str(build.elf),
            "--wave", str(wave_path),
            "--vref", repr(self.front_end.excitation_v),
            "--log", str(self.log_path),
            "--speed", repr(speed),
        ]  # fmt: skip
        if duration_s is not None:
            cmd += ["--duration", repr(duration_s)]
        if link is not None:
            cmd += ["--link", str(link)]
        if live:
            cmd += ["--live"]
        self.stderr_path = self.workdir / "bench.stderr"
        with open(self.stderr_path, "wb") as err:  # a file: a chatty simavr never blocks
            self.process = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE if live else subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
            )
        self._live_lock = threading.Lock()
        self._follow_stop = threading.Event()
        self._follower: threading.Thread | None = None
        self.lines: list[str] = []
        self._pty = threading.Event()
        self._done = threading.Event()
        self._reader = threading.Thread(target=self._read, name="simavr-stdout", daemon=True)
        self._reader.start()
        if not self._pty.wait(10.0) or self.device_path is None:
            tail = self.stderr_path.read_text(errors="replace")[-300:]
            self.close()
            raise DeviceError(f"simavr bench did not start: {tail.strip() or 'no pty'}")

    @property
    def device_path(self) -> str | None:
        for line in self.lines:
            if line.startswith("PTY "):
                return line.split(None, 1)[1]
        return None

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.strip())
            if line.startswith("PTY "):
                self._pty.set()
            if line.startswith("DONE"):
                self._done.set()
        self._pty.set()
        self._done.set()

    def wait_done(self, timeout_s: float) -> str:
        """Wait for the bench to end (its `duration_s`); its summary line."""
        if not self._done.wait(timeout_s):
            raise TimeoutError(f"simavr bench still running after {timeout_s:g} s")
        return next((x for x in self.lines if x.startswith("DONE")), "")

    def log(self) -> BenchLog:
        """The conversions and host bytes logged so far (complete after close/wait_done)."""
        starts: list[tuple[int, int]] = []
        rx: list[tuple[int, int]] = []
        with contextlib.suppress(FileNotFoundError), open(self.log_path, encoding="ascii") as f:
            for line in f:
                parts = line.split()
                if len(parts) != 3:
                    continue  # a line being written
                if parts[0] == "S":
                    starts.append((int(parts[1]), int(parts[2])))
                elif parts[0] == "R":
                    rx.append((int(parts[1]), int(parts[2])))
        s = np.array(starts, dtype=np.int64).reshape(-1, 2)
        r = np.array(rx, dtype=np.int64).reshape(-1, 2)
        return BenchLog(s[:, 0], s[:, 1].astype(np.int32), r[:, 0], r[:, 1].astype(np.uint8))

    def set_force(self, force_n: float) -> None:
        """(live) The force on the cell from now on (the bench takes it within 0.1 ms)."""
        stdin = self.process.stdin
        if stdin is None:
            raise DeviceError("set_force needs SimavrDaq(..., live=True)")
        with self._live_lock, contextlib.suppress(BrokenPipeError, ValueError, OSError):
            stdin.write(f"{self.front_end.volts(force_n)!r}\n")
            stdin.flush()

    def follow(self, force: Callable[[int], float], clock: Clock, period_s: float = 0.001) -> None:
        """(live) Set the force to `force(clock.now_ns())` every `period_s` real seconds."""

        def loop() -> None:
            while not self._follow_stop.wait(period_s):
                self.set_force(force(clock.now_ns()))

        self.set_force(force(clock.now_ns()))
        self._follower = threading.Thread(target=loop, name="simavr-follow", daemon=True)
        self._follower.start()

    def close(self) -> None:
        self._follow_stop.set()
        if self._follower is not None:
            self._follower.join(2.0)
        if self.process.stdin is not None:
            with contextlib.suppress(OSError):
                self.process.stdin.close()
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(5.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5.0)
        self._reader.join(2.0)
        if self.process.stdout is not None:
            self.process.stdout.close()
        if self._tmp is not None and not os.environ.get("SIMAVR_DAQ_KEEP"):
            self._tmp.cleanup()

    def __enter__(self) -> SimavrDaq:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the firmware in simavr at real speed on a pty until Ctrl-C (or SIGTERM)."""
    import argparse
    import signal

    p = argparse.ArgumentParser(prog="python -m rig.emulators.simavr_daq", description=main.__doc__)
    p.add_argument("--link", help="make this path a symlink to the pty")
    p.add_argument("--force", type=float, default=0.0, help="constant force on the cell, N")
    p.add_argument("--build-dir", default=str(FIRMWARE_DIR / "build"))
    args = p.parse_args(argv)
    reason = toolchain_missing()
    if reason:
        print(f"error: {reason}", file=sys.stderr)
        return 2
    fe = Ads1220FrontEnd()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with SimavrDaq(build_firmware(args.build_dir), [(0.0, args.force)], link=args.link) as daq:
        cal = ", ".join(f"[{c!r}, {f!r}]" for c, f in fe.calibration())
        print(f'loadcell.port = "{args.link or daq.device_path}"')
        print(f"loadcell.calibration = [{cal}]", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            stop.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
