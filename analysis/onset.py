"""Helical initiation from video: the first moment the rod reaches the top of the
pipe (paper section 5.1), seen from the side.

The mirror rule (facts file, "Seeing the rod"): in the side view the rod's centre
is at z = -dr cos(theta); it reaches +dr only at theta = pi, and refraction by the
glass maps heights mirror-symmetrically about the horizontal plane through the
axis. So the rod touching the top appears exactly at the mirror image, about the
pipe's axis row (the middle of the two inner walls found in the image), of where
it rested on the bottom in the first frames. No pixel size, refraction model or
depth is needed; biases of the tracker that are symmetric about the axis (the
silhouette next to a wall) cancel.

Per frame, the normalised height of each column is

    H = (axis_row - centre_row) / rest_offset_px       (-1 resting, +1 at the top)

and the frame's signal is the largest H that `min_columns` neighbouring columns
all reach (one noisy column cannot trigger). Helical initiation is the engine's
rule (`sim.events.helical_initiation`): the first frame of `persistence_frames`
(`HELICAL_HOLD_CHECKS`) consecutive frames whose signal reaches
1 - tolerance_px / rest_offset_px; the sub-frame time interpolates the signal
linearly between that frame and the one before. The time becomes an injected
length through the injector's logged position. From a recording:
`analysis.pipeline.video_onset`.

A top view sees y = dr sin(theta), the same for theta and pi - theta; the glass's
refraction breaks the tie (a rod near the camera is magnified more: `analysis.topview`).
Given top-view profiles, the calibrated top camera and the rod's diameter,
`detect_helical_onset` uses that method (`analysis.topview.detect_top_view_onset`:
theta per column from the silhouette's offset and width, the first frame of 3 in which
neighbouring columns reach theta within `top_tolerance_rad` of pi); without the camera
or the diameter a top view stays undeterminable, never a guess.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from analysis.errors import AnalysisError
from analysis.tracking import TrackedProfile
from sim.camera import CameraModel
from sim.events import HELICAL_HOLD_CHECKS, Status, helical_initiation

TOP_VIEW_REASON = (
    "a top view sees the lateral position dr sin(theta), which cannot tell theta from "
    "pi - theta: without the calibrated top camera and the rod's diameter (refraction's "
    "magnification, analysis.topview) the rod reaching the top needs the side view"
)
TOP_TOLERANCE_RAD = 0.12
"""A top view's rod is at the top within this of theta = pi (`analysis.topview`)."""


@dataclass(frozen=True)
class Onset:
    """Helical initiation found in a frame sequence, or why it was not."""

    status: Status
    """FOUND, NOT_REACHED (the rod never reached the top) or UNDETERMINABLE."""
    reason: str
    t_ns: int | None = None
    """Sub-frame time of the onset."""
    injected_length_m: float | None = None
    frame_index: int | None = None
    """First frame at the top (of the persistent run)."""
    fraction: float | None = None
    """The onset lies this fraction of the way from frame_index - 1 to frame_index."""
    column_px: float | None = None
    """Where along the image the rod first reached the top."""
    x_m: float | None = None
    rest_offset_px: float | None = None
    """Distance of the resting rod below the axis, px (the mirror rule's reference)."""
    threshold: float | None = None
    """The normalised height that counts as touching the top."""
    signal: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    """Per frame: the normalised peak height (-1 resting, +1 at the top; NaN: none)."""

    @property
    def found(self) -> bool:
        return self.status == Status.FOUND

    def summary(self) -> dict[str, Any]:
        """The scalar fields, JSON-friendly (for the recording's analysis)."""
        return {
            k: getattr(self, k)
            for k in (
                "status",
                "reason",
                "t_ns",
                "injected_length_m",
                "frame_index",
                "fraction",
                "column_px",
                "x_m",
                "rest_offset_px",
                "threshold",
            )
        }


def _window_min(values: np.ndarray, width: int) -> np.ndarray:
    """Minimum over `width` neighbouring columns (the last axis); -inf where any is NaN."""
    filled = np.where(np.isfinite(values), values, -np.inf)
    if filled.shape[-1] < width:
        return np.full(filled.shape[:-1] + (1,), -np.inf)
    return np.lib.stride_tricks.sliding_window_view(filled, width, axis=-1).min(axis=-1)


def detect_helical_onset(
    profiles: Sequence[TrackedProfile],
    t_ns: Sequence[int] | np.ndarray,
    injected_length_at: Callable[[np.ndarray], Any] | None = None,
    *,
    camera: CameraModel | None = None,
    rest_frames: int = 30,
    min_rest_columns: int = 50,
    tolerance_px: float = 0.5,
    min_columns: int = 5,
    persistence_frames: int = HELICAL_HOLD_CHECKS,
    rod_diameter_m: float | None = None,
    top_tolerance_rad: float = TOP_TOLERANCE_RAD,
) -> Onset:
    """Helical initiation from tracked side-view frames (module docstring), or from
    top-view frames with `camera` (calibrated) and `rod_diameter_m`.

    `t_ns` are the frames' times; `injected_length_at(t_ns_array)` converts
    times to injected lengths (e.g. `RecordingReader.injected_length_at`);
    `camera` (optional) converts the column to x. The rest position is the median
    offset below the axis in the first `rest_frames` frames in which at least
    `min_rest_columns` columns see the rod.
    """
    times = np.asarray(t_ns, dtype=np.int64)
    if len(profiles) == 0:
        raise AnalysisError("no frames to look for helical initiation in")
    if times.shape != (len(profiles),):
        raise AnalysisError(f"t_ns has {times.size} times for {len(profiles)} frames")
    if np.any(np.diff(times) <= 0):
        raise AnalysisError("t_ns must increase strictly from frame to frame")
    views = {p.view for p in profiles}
    if views == {"top"}:
        if camera is None or rod_diameter_m is None or camera.view != "top":
            return Onset(status=Status.UNDETERMINABLE, reason=TOP_VIEW_REASON)
        return _top_view_onset(
            profiles, times, injected_length_at, camera, rod_diameter_m,
            top_tolerance_rad, min_columns, persistence_frames,
        )  # fmt: skip
    if views != {"side"}:
        raise AnalysisError(f"profiles of views {sorted(views)}: need one view")
    for name, value, lo in (
        ("rest_frames", rest_frames, 1),
        ("min_columns", min_columns, 1),
        ("persistence_frames", persistence_frames, 1),
        ("min_rest_columns", min_rest_columns, 1),
    ):
        if int(value) != value or value < lo:
            raise AnalysisError(f"{name} = {value!r}: allowed range [{lo}, inf) (integer)")
    if not tolerance_px > 0:
        raise AnalysisError(f"tolerance_px = {tolerance_px!r}: allowed range (0, inf)")

    # Offset below the axis per frame and column (rows grow downwards).
    below = np.stack([p.centre_row_px - p.axis_row_px for p in profiles])
    seen = np.isfinite(below).sum(axis=1)
    rest_idx = np.flatnonzero(seen >= min_rest_columns)[:rest_frames]
    if rest_idx.size == 0:
        raise AnalysisError(
            f"no frame sees the rod in {min_rest_columns} columns: cannot find its rest position"
        )
    rest = float(np.nanmedian(below[rest_idx]))
    if not rest > 2.0:
        raise AnalysisError(
            f"the rod rests {rest:.2f} px below the pipe axis in the first frames: need it on "
            "the bottom (more than 2 px below) for the mirror rule"
        )
    height = -below / rest
    threshold = 1.0 - tolerance_px / rest
    windows = _window_min(height, min_columns)  # (frames, W - min_columns + 1)
    signal = windows.max(axis=1)
    signal_out = np.where(np.isfinite(signal), signal, np.nan)

    crossing = helical_initiation(times, signal_out, threshold, persistence_frames)
    common: dict[str, Any] = {"rest_offset_px": rest, "threshold": threshold, "signal": signal_out}
    if crossing is None:
        return Onset(
            status=Status.NOT_REACHED,
            reason=(
                f"the rod never stayed at the top (within {tolerance_px} px of the mirror image "
                f"of its rest position) for {persistence_frames} frames"
            ),
            **common,
        )
    i, t_onset, fraction = crossing.index, crossing.t_ns, crossing.fraction
    if i > 0 and np.isfinite(signal[i - 1]):
        reason = "rod reached the mirror image of its rest position"
    else:
        reason = "rod at the top from its first measured frame: no sub-frame estimate"
    column = float(np.argmax(windows[i]) + (min_columns - 1) / 2)
    length = None
    if injected_length_at is not None:
        length = float(np.asarray(injected_length_at(np.array([t_onset]))).reshape(-1)[0])
    return Onset(
        status=Status.FOUND,
        reason=reason,
        t_ns=t_onset,
        injected_length_m=length,
        frame_index=i,
        fraction=fraction,
        column_px=column,
        x_m=None if camera is None else float(camera.column_to_x(column)),
        **common,
    )


def _top_view_onset(
    profiles: Sequence[TrackedProfile],
    times: np.ndarray,
    injected_length_at: Callable[[np.ndarray], Any] | None,
    camera: CameraModel,
    rod_diameter_m: float,
    tolerance_rad: float,
    min_columns: int,
    persistence_frames: int,
) -> Onset:
    """The top view's onset (`analysis.topview`), with its injected length."""
    from analysis.topview import detect_top_view_onset

    found = detect_top_view_onset(
        profiles,
        times,
        camera,
        rod_diameter_m,
        tolerance_rad=tolerance_rad,
        min_columns=min_columns,
        persistence_frames=persistence_frames,
    )
    if not found.found or injected_length_at is None or found.t_ns is None:
        return found
    length = float(np.asarray(injected_length_at(np.array([found.t_ns]))).reshape(-1)[0])
    return dataclasses.replace(found, injected_length_m=length)
