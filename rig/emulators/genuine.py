"""Genuine GRBL 1.1h on a pty: GRBL's unmodified firmware in grbl-sim, behind a Python bridge.

`build_grbl_sim(cache_dir)` runs the project's copy of `build-grbl-sim.sh`
(../shared/thirdparty, or `$LOCKUP_GRBL_SIM_SRC`) once and returns the path of
`grbl_sim.exe`; `GrblSimUnavailable` says why it cannot (no source, no
compiler). `GenuineGrbl` runs that executable with its stdin/stdout bridged to
a `PtyPort`, so the host opens `device_path` with pyserial exactly as it would
an Arduino's USB port.

Why a Python bridge and not socat: the firmware must outlive its host (the
kill -9 test measures how far the motors run on after the host died), and
grbl-sim exits on EOF, which socat forwards when the host's end closes. The
bridge keeps the pty's slave end open, copies bytes both ways, drops output
nobody reads (a real USB-serial link does the same; blocking it would stall
the simulated stepper interrupt and fake a stop), logs every line GRBL sends
with its arrival time (`lines`), and offers a side channel (`inject`, `query`)
to question the firmware after the host is gone.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
import threading
import time
from pathlib import Path

from rig.emulators.pty import PtyPort
from rig.errors import RigError

BUILD_SCRIPT = "build-grbl-sim.sh"
ENV_SOURCE = "LOCKUP_GRBL_SIM_SRC"
_REPO = Path(__file__).resolve().parents[2]
_BANNER = re.compile(rb"Grbl 1\.1\S* \['\$' for help\]")


class GrblSimUnavailable(RigError):
    """grbl-sim cannot be built here (the reason is the message)."""


def grbl_sim_source() -> Path:
    """The folder holding build-grbl-sim.sh (GRBL's source and grbl-sim)."""
    candidates = []
    if os.environ.get(ENV_SOURCE):
        candidates.append(Path(os.environ[ENV_SOURCE]))
    for up in (_REPO.parent, _REPO.parent.parent):
        candidates.append(up / "shared" / "thirdparty")
    for c in candidates:
        if (c / BUILD_SCRIPT).is_file():
            return c
    raise GrblSimUnavailable(
        f"genuine GRBL source not found (looked for {BUILD_SCRIPT} in "
        f"{', '.join(map(str, candidates))}; set {ENV_SOURCE})"
    )


def build_grbl_sim(cache_dir: str | Path) -> Path:
    """Build grbl_sim.exe into `cache_dir` (once: an existing build is reused)."""
    out = Path(cache_dir)
    exe = out / "grbl_sim.exe"
    if exe.is_file():
        return exe
    src = grbl_sim_source()
    missing = [t for t in ("gcc", "make", "patch") if shutil.which(t) is None]
    if missing:
        raise GrblSimUnavailable(f"cannot build genuine GRBL: {', '.join(missing)} not installed")
    out.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(
        ["bash", str(src / BUILD_SCRIPT), str(out)], capture_output=True, text=True, timeout=300
    )
    if proc.returncode != 0 or not exe.is_file():
        tail = (proc.stdout + proc.stderr).strip().splitlines()[-1:] or ["no output"]
        raise GrblSimUnavailable(f"building genuine GRBL failed: {tail[0]}")
    return exe


class GenuineGrbl:
    """grbl_sim.exe (genuine GRBL 1.1h) behind a pty, in `workdir` (its EEPROM.DAT lives there).

    `speedup` is grbl-sim's time factor: the firmware's clock runs that much
    faster than real time (the rig's `Clock` must use the same factor).
    """

    def __init__(
        self, exe: str | Path, workdir: str | Path, *, speedup: float = 1.0, boot_s: float = 5.0
    ) -> None:
        self.exe = Path(exe)
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.speedup = speedup
        self.port = PtyPort()
        self.device_path = self.port.device_path
        self.lines: list[tuple[float, str]] = []  # (time.monotonic(), line) of all GRBL sent
        self.dropped_bytes = 0
        self.host_writes = True  # False: output goes to the log only (the host is gone)
        self._cond = threading.Condition()
        self._proc: subprocess.Popen[bytes] | None = None
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self.start(boot_s)

    # -- process -----------------------------------------------------------------------
    def start(self, boot_s: float = 5.0) -> None:
        """Power up (again): start the firmware and wait for its power-up banner."""
        self._stop.clear()
        n = len(self.lines)
        self._proc = subprocess.Popen(
            [str(self.exe), "-n", "-b", str(self.workdir / "block.out"), "-t", f"{self.speedup:g}"],
            cwd=self.workdir,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            bufsize=0,
        )
        self._threads = [
            threading.Thread(target=self._to_grbl, name="grbl-sim-in", daemon=True),
            threading.Thread(target=self._from_grbl, name="grbl-sim-out", daemon=True),
        ]
        for t in self._threads:
            t.start()
        if not self.wait_line(lambda ln: _BANNER.search(ln.encode()) is not None, boot_s, n):
            self.stop()
            raise GrblSimUnavailable(f"grbl_sim.exe printed no banner within {boot_s:g} s")

    def stop(self) -> None:
        """Power off (EEPROM.DAT keeps the settings)."""
        self._stop.set()
        proc, self._proc = self._proc, None
        if proc is not None:
            with contextlib.suppress(OSError):
                proc.kill()
            proc.wait(5)
        for t in self._threads:
            t.join(1.0)

    def restart(self, boot_s: float = 5.0) -> None:
        """Power-cycle the board (the host's port stays open, as over a USB hub)."""
        self.stop()
        self.start(boot_s)

    def close(self) -> None:
        self.stop()
        self.port.close()

    @property
    def pid(self) -> int:
        assert self._proc is not None
        return self._proc.pid

    def close_limit_switch(self, closed: bool = True) -> None:
        """The patched grbl-sim's Y limit switch: SIGUSR1 closes it, SIGUSR2 opens it."""
        import signal

        assert self._proc is not None
        self._proc.send_signal(signal.SIGUSR1 if closed else signal.SIGUSR2)

    # -- the bridge --------------------------------------------------------------------
    def _to_grbl(self) -> None:
        proc = self._proc
        assert proc is not None and proc.stdin is not None
        while not self._stop.is_set():
            data = self.port.read(0.01)
            if not data:
                if self.port.unplugged:
                    return
                continue
            try:
                proc.stdin.write(data)
            except (OSError, ValueError):
                return

    def _from_grbl(self) -> None:
        proc = self._proc
        assert proc is not None and proc.stdout is not None
        buf = b""
        fd = proc.stdout.fileno()
        while True:
            try:
                data = os.read(fd, 4096)
            except OSError:
                return
            if not data:
                return
            now = time.monotonic()
            if self.host_writes and not self._write_nonblocking(data):
                self.dropped_bytes += len(data)
            buf += data
            *done, buf = re.split(rb"\r?\n", buf)
            with self._cond:
                for raw in done:
                    if raw.strip():
                        self.lines.append((now, raw.decode("ascii", "replace").strip()))
                self._cond.notify_all()

    def _write_nonblocking(self, data: bytes) -> bool:
        """Hand bytes to the host; False when its buffer is full (nobody reads)."""
        import select

        view = memoryview(data)
        deadline = time.monotonic() + 0.05
        while view and time.monotonic() < deadline:
            try:
                _, ready, _ = select.select([], [self.port._master], [], 0.01)
                if ready:
                    view = view[os.write(self.port._master, view) :]
            except BlockingIOError:
                continue
            except (OSError, ValueError):
                return False
        return not view

    # -- the side channel ----------------------------------------------------------------
    def inject(self, data: bytes) -> None:
        """Write to the firmware's serial input directly (not through the host's port)."""
        assert self._proc is not None and self._proc.stdin is not None
        self._proc.stdin.write(data)

    def wait_line(self, predicate, timeout_s: float, after: int = 0) -> str | None:  # type: ignore[no-untyped-def]
        """The first line (index >= `after`) satisfying `predicate`, waiting up to `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            i = after
            while True:
                while i < len(self.lines):
                    if predicate(self.lines[i][1]):
                        return self.lines[i][1]
                    i += 1
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def query(self, timeout_s: float = 1.0) -> str | None:
        """A status report asked for on the side channel (`?`), or None."""
        n = len(self.lines)
        self.inject(b"?")
        return self.wait_line(lambda ln: ln.startswith("<"), timeout_s, n)
