"""The two GRBL boards the exchange suite runs against: the project's emulator and genuine
GRBL 1.1h (unmodified firmware built for the host by grbl-sim, behind a pty).

`grbl_sim_exe` builds grbl_sim.exe once per source version into pytest's cache
(seconds) and skips, with the reason, where the source or a compiler is
missing. Test modules import the fixtures from here.
"""

from __future__ import annotations

import hashlib
import re
import time
from pathlib import Path

import pytest
import serial

from rig.clock import Clock
from rig.emulators.genuine import (
    BUILD_SCRIPT,
    GenuineGrbl,
    GrblSimUnavailable,
    build_grbl_sim,
    grbl_sim_source,
)
from rig.emulators.grbl import GrblEmulator
from rig.emulators.pty import PtyPort


@pytest.fixture(scope="session")
def grbl_sim_exe(pytestconfig, tmp_path_factory) -> Path:  # type: ignore[no-untyped-def]
    try:
        src = grbl_sim_source()
        digest = hashlib.sha256()
        for name in (BUILD_SCRIPT, "grbl-sim-host.patch"):
            p = src / name
            digest.update(p.read_bytes() if p.is_file() else b"")
        name = f"grbl-sim-{digest.hexdigest()[:12]}"
        store = getattr(pytestconfig, "cache", None)  # pytest's cache, else this session's tmp
        cache = store.mkdir(name) if store is not None else tmp_path_factory.mktemp(name)
        t0 = time.monotonic()
        exe = build_grbl_sim(cache)
        print(f"\ngenuine GRBL: {exe} (ready in {time.monotonic() - t0:.1f} s)")
        return exe
    except GrblSimUnavailable as exc:
        print(f"\ngenuine GRBL tests skipped: {exc}")
        pytest.skip(str(exc))


class Raw:
    """The host end of a serial port without the driver: bytes out, lines in, timed."""

    def __init__(self, device_path: str) -> None:
        self.port = serial.Serial(device_path, 115200, timeout=0.01)
        self.lines: list[tuple[float, str]] = []
        self._buf = b""

    def write(self, data: bytes) -> float:
        self.port.write(data)
        return time.monotonic()

    def _pump(self) -> None:
        data = self.port.read(4096)
        if data:
            now = time.monotonic()
            self._buf += data
            *done, self._buf = re.split(rb"\r?\n", self._buf)
            self.lines += [(now, d.decode().strip()) for d in done if d.strip()]

    def wait(self, predicate, timeout_s: float, after: int = 0) -> tuple[float, str] | None:  # type: ignore[no-untyped-def]
        """The first line at index >= `after` matching `predicate`, or None after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        i = after
        while True:
            while i < len(self.lines):
                if predicate(self.lines[i][1]):
                    return self.lines[i]
                i += 1
            if time.monotonic() > deadline:
                return None
            self._pump()

    def quiet(self, seconds: float, after: int = 0) -> list[str]:
        """Everything that arrives within `seconds` (for checking that nothing does)."""
        self.wait(lambda _: False, seconds)
        return [ln for _, ln in self.lines[after:]]

    def send(self, line: str, timeout_s: float = 1.0) -> str | None:
        """A line and its answer (ok / error:N / ALARM:N), or None."""
        n = len(self.lines)
        self.write(line.encode() + b"\n")
        got = self.wait(lambda s: s == "ok" or s.startswith(("error:", "ALARM:")), timeout_s, n)
        return None if got is None else got[1]

    def status(self, timeout_s: float = 0.5) -> str | None:
        n = len(self.lines)
        self.write(b"?")
        got = self.wait(lambda s: s.startswith("<"), timeout_s, n)
        return None if got is None else got[1]

    def close(self) -> None:
        self.port.close()


class Board:
    """One board under test: `device_path` to open, `clock`, and the physical actions."""

    name = ""
    clock: Clock
    device_path: str

    def trip_hard_limit(self) -> None: ...

    def power_cycle(self) -> None: ...

    def close(self) -> None: ...


class EmulatedBoard(Board):
    name = "emulator"

    def __init__(self) -> None:
        self.clock = Clock()
        self.pty = PtyPort()
        self.emu = GrblEmulator(self.pty, self.clock)
        self.device_path = self.pty.device_path

    def trip_hard_limit(self) -> None:
        self.emu.alarm(1)

    def power_cycle(self) -> None:
        self.emu.power_cycle()

    def close(self) -> None:
        self.emu.close()


class GenuineBoard(Board):
    name = "genuine"

    def __init__(self, exe: Path, workdir: Path) -> None:
        self.clock = Clock()
        self.sim = GenuineGrbl(exe, workdir)
        self.device_path = self.sim.device_path

    def trip_hard_limit(self) -> None:
        self.sim.close_limit_switch(True)

    def power_cycle(self) -> None:
        self.sim.close_limit_switch(False)
        self.sim.restart()

    def close(self) -> None:
        self.sim.close()


@pytest.fixture(params=["emulator", "genuine"])
def board(request, tmp_path):  # type: ignore[no-untyped-def]
    if request.param == "genuine":
        b: Board = GenuineBoard(request.getfixturevalue("grbl_sim_exe"), tmp_path / "grbl")
    else:
        b = EmulatedBoard()
    yield b
    b.close()


@pytest.fixture
def genuine(grbl_sim_exe, tmp_path):  # type: ignore[no-untyped-def]
    b = GenuineBoard(grbl_sim_exe, tmp_path / "grbl")
    yield b
    b.close()
