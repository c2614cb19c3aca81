"""A pseudo-terminal pair that pyserial opens like a USB serial adapter.

The emulator owns the master end (put in raw mode so nothing is echoed or
translated); the host opens `device_path` with `serial.Serial`. Writes are
paced by the emulator (a pty never drops bytes: it blocks when full).
`unplug()` closes the master end: the host's next read fails as with a pulled
USB cable.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import tty

import serial


class PtyPort:
    """One emulated serial port."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._master)
        tty.setraw(self._slave)
        # non-blocking, so that a write into a full pty (a host that stopped reading)
        # never holds the lock that `unplug` needs: `write` waits in select instead
        os.set_blocking(self._master, False)
        self.device_path = os.ttyname(self._slave)
        self._lock = threading.Lock()
        self.unplugged = False

    def open_host(self, baud: int = 115200, timeout_s: float = 0.05) -> serial.Serial:
        """The host's end, opened the way a driver opens real hardware."""
        return serial.Serial(self.device_path, baudrate=baud, timeout=timeout_s)

    def read(self, timeout_s: float) -> bytes:
        """What the host sent (b"" after `timeout_s` real seconds of silence)."""
        if self.unplugged:
            return b""
        try:
            ready, _, _ = select.select([self._master], [], [], timeout_s)
            if not ready:
                return b""
            return os.read(self._master, 4096)
        except (OSError, ValueError):
            return b""

    def write(self, data: bytes) -> bool:
        """Send to the host (waits while the pty is full); False when unplugged."""
        view = memoryview(data)
        while view:
            try:
                _, ready, _ = select.select([], [self._master], [], 0.05)
            except (OSError, ValueError):
                return False
            with self._lock:
                if self.unplugged:
                    return False
                if not ready:
                    continue
                try:
                    n = os.write(self._master, view)
                except BlockingIOError:
                    continue
                except OSError:
                    return False
            view = view[n:]
        return not self.unplugged

    def unplug(self) -> None:
        """Pull the cable: the host sees EOF on its next read."""
        with self._lock:
            if self.unplugged:
                return
            self.unplugged = True
            for fd in (self._master, self._slave):
                with contextlib.suppress(OSError):
                    os.close(fd)

    close = unplug
