"""The two GRBL boards the exchange suite runs against: the project's emulator and genuine
GRBL 1.1h (unmodified firmware built for the host by grbl-sim, behind a pty).

`grbl_sim_exe` builds grbl_sim.exe once per source version into pytest's cache
(seconds) and skips, with the reason, where the source or a compiler is
missing. Test modules load the fixtures with `pytest_plugins = ["grbl_targets"]`.
"""

from __future__ import annotations

import fcntl
import hashlib
import time
from pathlib import Path

import pytest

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
        with (cache / "build.lock").open("w") as lock:  # pytest-xdist workers build it once
            fcntl.flock(lock, fcntl.LOCK_EX)
            exe = build_grbl_sim(cache)
        print(f"\ngenuine GRBL: {exe} (ready in {time.monotonic() - t0:.1f} s)")
        return exe
    except GrblSimUnavailable as exc:
        print(f"\ngenuine GRBL tests skipped: {exc}")
        pytest.skip(str(exc))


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


@pytest.fixture(  # genuine GRBL at real time: the slow tier, alone
    params=["emulator", pytest.param("genuine", marks=[pytest.mark.slow, pytest.mark.realtime])]
)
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
