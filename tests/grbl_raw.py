"""A serial port's host end without the driver, for scripted exchanges with a GRBL board."""

from __future__ import annotations

import re
import time

import serial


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
