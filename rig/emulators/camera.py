"""An emulated camera behind the `rig.camera.Camera` interface.

Frames come at `fps` on the camera's own clock; each carries the device's own
stamp (the exposure time on that clock) and the host's stamp at grab. The
camera's clock is the rig clock by default; `clock_offset_ns` and `drift_ppm`
give it its own epoch and rate, as a real camera's has (`true_t_ns` maps a
device stamp back to the rig time of the exposure, for tests). The picture comes
from `physics.frame(t, injected_length)` or, without one, a synthetic view of
an empty pipe. `drop(n)` loses the next n frames (the sequence counter still
advances, as a real camera's would). A camera given `trigger` (another emulated
camera, opened first) exposes at the same instants, as two cameras on one
hardware trigger do (the two-camera rig's side and top cameras).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from rig.camera import Frame
from rig.clock import Clock
from rig.emulators.physics import FramePhysics


class EmulatedCamera:
    def __init__(
        self,
        clock: Clock,
        physics: FramePhysics | None = None,
        length_source: Callable[[int], float] = lambda t_ns: 0.0,
        *,
        fps: float = 60000 / 1001,
        width_px: int = 320,
        height_px: int = 64,
        clock_offset_ns: int = 0,
        drift_ppm: float = 0.0,
        trigger: EmulatedCamera | None = None,
    ) -> None:
        self.trigger = trigger
        self._opened = False
        self.clock = clock
        self.clock_offset_ns = clock_offset_ns
        self.drift = drift_ppm * 1e-6
        self.physics = physics
        self.length_source = length_source
        self.fps = fps
        self.period_ns = 1e9 / fps
        self.width_px, self.height_px = width_px, height_px
        self._t0_ns = 0
        self._index = 0
        self._drop = 0
        self._lock = threading.Lock()
        self.dropped: list[int] = []
        self._closed = threading.Event()
        self._background = self._empty_pipe()

    def _empty_pipe(self) -> np.ndarray:
        img = np.full((self.height_px, self.width_px), 200, dtype=np.uint8)
        img[self.height_px // 4, :] = 60
        img[3 * self.height_px // 4, :] = 60
        return img

    def drop(self, n: int = 1) -> None:
        with self._lock:
            self._drop += n

    def open(self) -> None:
        if self.trigger is not None and self.trigger._opened:
            self._t0_ns = self.trigger._t0_ns
        else:
            self._t0_ns = self.clock.now_ns()
        self._index = 0
        self._opened = True

    def device_t_ns(self, rig_t_ns: int) -> int:
        """The camera clock's reading at rig time t."""
        return self.clock_offset_ns + int(round(rig_t_ns * (1 + self.drift)))

    def true_t_ns(self, device_t_ns: int) -> int:
        """The rig time at which the camera's clock read `device_t_ns`."""
        return int(round((device_t_ns - self.clock_offset_ns) / (1 + self.drift)))

    def read(self) -> Frame | None:
        while not self._closed.is_set():
            exposure = self._t0_ns + int(round(self._index * self.period_ns))
            self.clock.sleep_until(exposure)
            device_t = self.device_t_ns(exposure)
            index = self._index
            self._index += 1
            with self._lock:
                if self._drop:
                    self._drop -= 1
                    self.dropped.append(index)
                    continue
            image = None
            if self.physics is not None:
                image = self.physics.frame(exposure, self.length_source(exposure))
            if image is None:
                image = self._background.copy()
                col = index % self.width_px
                image[self.height_px // 2, col] = 0
            return Frame(self.clock.now_ns(), index, device_t, image)
        return None

    def close(self) -> None:
        self._closed.set()

    def describe(self) -> dict[str, str]:
        out = {
            "backend": "emulated",
            "source": "emulator",
            "width_px": str(self.width_px),
            "height_px": str(self.height_px),
            "fps": f"{self.fps:.5f}",
        }
        if self.trigger is not None:  # frame k of both cameras: the same exposure
            out["trigger"] = "camera"
        return out
