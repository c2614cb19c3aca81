"""The camera: one interface, an OpenCV driver, drop detection and the device clock's map.

A driver stamps each frame with the rig clock the moment it is grabbed
(`Frame.t_ns`) and with the device's own timestamp when the backend gives one
(`device_t_ns`: OpenCV's V4L2 backend gives the driver's buffer timestamp as
CAP_PROP_POS_MSEC; the emulated camera has its own clock). Grab stamps are late
by however long the host took to get to the frame (46-130 ms seen under load),
so `CameraThread` maps the device stamps onto the rig clock the way the DAQ's
sample clock is mapped (`rig.daq.SampleClockFit`, with the device nanosecond
as the "sample"): rate from the lower envelope of (grab - device), offset from
the least-delayed grab. Recorded frames carry the mapped stamp (monotone), the
grab lag is kept for the sync report. Dropped frames are found from the
spacing of the device stamps, never assumed from a frame counter:
`FrameDropDetector`.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from rig.clock import Clock
from rig.errors import DeviceError


@dataclass(frozen=True)
class Frame:
    """One grabbed frame: host stamp (rig clock ns), frame counter, device stamp, pixels."""

    t_ns: int
    sequence: int
    device_t_ns: int | None
    image: np.ndarray


class Camera(Protocol):
    """What the protocol needs from a camera."""

    def open(self) -> None: ...

    def read(self) -> Frame | None:
        """The next frame (blocks until it is grabbed); None when the source ended."""
        ...

    def close(self) -> None: ...

    def describe(self) -> dict[str, str]:
        """Backend, source, actual resolution and frame rate (for metadata and `check`)."""
        ...


class FrameDropDetector:
    """Counts frames missing between consecutive stamps (gap > 1.5 nominal periods)."""

    def __init__(self, fps: float) -> None:
        self.period_ns = 1e9 / fps
        self.last_ns: int | None = None
        self.dropped = 0
        self.frames = 0
        self.gaps: list[tuple[int, int]] = []  # (t_ns of the frame after the gap, frames missing)

    def add(self, t_ns: int) -> int:
        """Register a frame; returns how many frames were missing just before it."""
        self.frames += 1
        missing = 0
        if self.last_ns is not None:
            gap = t_ns - self.last_ns
            if gap > 1.5 * self.period_ns:
                missing = round(gap / self.period_ns) - 1
                self.dropped += missing
                if len(self.gaps) < 1000:
                    self.gaps.append((t_ns, missing))
        self.last_ns = t_ns
        return missing


def parse_source(source: str) -> int | str:
    """'0' -> device index 0; anything else (URL, file path) stays a string."""
    return int(source) if source.strip().isdigit() else source


class OpenCvCamera:
    """A camera, stream or video file through `cv2.VideoCapture`.

    Asks for the configured resolution and frame rate; a video file is replayed
    at its own rate against the rig clock (so a recorded test can stand in for
    the camera).
    """

    def __init__(
        self, source: str, clock: Clock, *, width_px: int, height_px: int, fps: float
    ) -> None:
        self.source = parse_source(source)
        self.clock = clock
        self.width_px, self.height_px, self.fps = width_px, height_px, fps
        self._cap: object | None = None
        self._seq = 0
        self._is_file = isinstance(self.source, str) and Path(self.source).is_file()
        self._file_t0_ns = 0

    def open(self) -> None:
        import cv2

        cap = cv2.VideoCapture(self.source)
        if not cap.isOpened():
            raise DeviceError(f"camera {self.source!r}: cannot open (camera.source)")
        if not self._is_file:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width_px)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height_px)
            cap.set(cv2.CAP_PROP_FPS, self.fps)
        else:
            self.fps = cap.get(cv2.CAP_PROP_FPS) or self.fps
        self._cap = cap
        self._file_t0_ns = self.clock.now_ns()

    def read(self) -> Frame | None:
        import cv2

        cap = self._cap
        if cap is None:
            raise DeviceError("camera: read() before open()")
        if self._is_file:
            self.clock.sleep_until(self._file_t0_ns + int(self._seq * 1e9 / self.fps))
        if not cap.grab():  # type: ignore[attr-defined]
            return None
        t_ns = self.clock.now_ns()
        ok, image = cap.retrieve()  # type: ignore[attr-defined]
        if not ok:
            return None
        pos_ms = cap.get(cv2.CAP_PROP_POS_MSEC)  # type: ignore[attr-defined]
        device = int(pos_ms * 1e6) if pos_ms and pos_ms > 0 else None
        frame = Frame(t_ns, self._seq, device, image)
        self._seq += 1
        return frame

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()  # type: ignore[attr-defined]
            self._cap = None

    def describe(self) -> dict[str, str]:
        import cv2

        out = {"backend": "opencv", "source": str(self.source), "requested_fps": f"{self.fps:.5f}"}
        if self._cap is not None:
            cap = self._cap
            out |= {
                "api": str(cap.getBackendName()),  # type: ignore[attr-defined]
                "width_px": str(int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))),  # type: ignore[attr-defined]
                "height_px": str(int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))),  # type: ignore[attr-defined]
                "fps": f"{cap.get(cv2.CAP_PROP_FPS):.5f}",  # type: ignore[attr-defined]
            }
        return out


class CameraThread:
    """Grabs frames in a thread and hands each (JPEG-encoded) to `on_frame`."""

    def __init__(
        self,
        camera: Camera,
        fps: float,
        on_frame: object,
        *,
        jpeg_quality: int = 90,
        on_drop: Callable[[Frame, int], None] | None = None,
    ) -> None:
        import cv2  # noqa: F401  (imported here, not in the thread: an import holds the GIL)

        self.camera = camera
        self.on_frame = on_frame
        self.on_drop = on_drop
        self.jpeg_quality = jpeg_quality
        self.drops = FrameDropDetector(fps)
        self.error: Exception | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="camera", daemon=True)
        self.encode_s = 0.0
        from rig.daq import SampleClockFit

        # One "sample" per device nanosecond: period 1 ns nominal, a window of 4096 frames.
        self.device_clock = SampleClockFit(1e9, window=4096, min_span_s=1.0, bucket=1)
        self.grab_lag_ns: list[int] = []  # grab stamp - mapped stamp, per frame

    def map_stamp(self, frame: Frame) -> Frame:
        """The frame with its device stamp mapped onto the rig clock (grab stamp if none)."""
        if frame.device_t_ns is None:
            return frame
        self.device_clock.update(frame.device_t_ns, frame.t_ns)
        t = int(self.device_clock.stamp(np.array([frame.device_t_ns], dtype=np.int64))[0])
        self.grab_lag_ns.append(frame.t_ns - t)
        return dataclasses.replace(frame, t_ns=t)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def _loop(self) -> None:
        import cv2

        params = [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality]
        try:
            while not self._stop.is_set():
                frame = self.camera.read()
                if frame is None:
                    return
                frame = self.map_stamp(frame)
                missing = self.drops.add(
                    frame.device_t_ns if frame.device_t_ns is not None else frame.t_ns
                )
                if missing and self.on_drop is not None:
                    self.on_drop(frame, missing)
                t0 = time.perf_counter()
                ok, buf = cv2.imencode(".jpg", frame.image, params)
                self.encode_s += time.perf_counter() - t0
                if not ok:
                    raise DeviceError(f"camera: JPEG encoding of frame {frame.sequence} failed")
                self.on_frame(frame, buf.tobytes())  # type: ignore[operator]
        except Exception as exc:  # reported by the protocol, which stops safely
            self.error = exc
