"""Helpers for tests that talk to devices: wait on a condition (never a fixed sleep), a
clock the test sets, and a serial port whose bytes are scripted (no thread, no pty)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from typing import TypeVar

T = TypeVar("T")


def wait_until(
    condition: Callable[[], T],
    timeout_s: float = 10.0,
    what: str = "the condition",
    *,
    poll_s: float = 0.001,
) -> T:
    """Return `condition()`'s value as soon as it is true; fail the test after `timeout_s`
    (real s). `poll_s` is how often it is asked (the device threads run meanwhile)."""
    deadline = time.monotonic() + timeout_s
    pause = threading.Event()
    while not (value := condition()):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        pause.wait(poll_s)
    return value


class FakeClock:
    """The rig clock's interface, at whatever time the test sets (integer ns)."""

    speedup = 1.0

    def __init__(self, t_ns: int = 1_000_000_000) -> None:
        self.t_ns = int(t_ns)

    def now_ns(self) -> int:
        return self.t_ns

    def now_s(self) -> float:
        return self.t_ns * 1e-9

    def sleep(self, rig_s: float) -> None:
        self.t_ns += max(0, int(rig_s * 1e9))


class ScriptedPort:
    """A serial port for a driver under test (pymeasure style): every write is kept;
    `replies` answers written lines; after `start_line` is written, reads return the
    scripted `chunks` one per read, each setting `clock` to its arrival time. When the
    script is exhausted `on_end()` runs (e.g. stopping the driver's loop) and reads
    return b"".
    """

    def __init__(
        self,
        clock: FakeClock,
        chunks: Iterable[tuple[int, bytes]] = (),
        *,
        replies: dict[bytes, bytes] | None = None,
        start_line: bytes = b"",
        on_end: Callable[[], None] | None = None,
    ) -> None:
        self.clock = clock
        self.chunks = list(chunks)
        self.replies = replies or {}
        self.start_line = start_line
        self.on_end = on_end
        self.written: list[bytes] = []
        self.streaming = not start_line
        self.timeout: float | None = None
        self.port = "scripted"
        self._reply = b""

    @property
    def in_waiting(self) -> int:
        if self._reply:
            return len(self._reply)
        return len(self.chunks[0][1]) if self.streaming and self.chunks else 0

    def write(self, data: bytes) -> int:
        self.written.append(bytes(data))
        self._reply += self.replies.get(bytes(data), b"")
        if self.start_line and bytes(data) == self.start_line:
            self.streaming = True
        return len(data)

    def flush(self) -> None:
        pass

    def reset_input_buffer(self) -> None:
        self._reply = b""

    def read(self, n: int = 1) -> bytes:
        if self._reply:
            out, self._reply = self._reply[:n], self._reply[n:]
            return out
        if not self.streaming:
            return b""
        if not self.chunks:
            if self.on_end is not None:
                self.on_end()
                self.on_end = None
            return b""
        t_ns, data = self.chunks.pop(0)
        self.clock.t_ns = int(t_ns)
        return data

    def close(self) -> None:
        pass
