"""What a top view alone can tell: the rod's angle theta around the pipe, and so
helical initiation (the rod reaching the top).

The naive answer is "nothing": the lateral position y = dr sin(theta) is the same
for theta and pi - theta. But the glass wall refracts, and the ray geometry
(`sim.camera.CameraModel`) depends on the depth of the rod along the view: a rod
near the top of the pipe (near the camera of a top view) is magnified more than
one on the bottom. In the default 1280x256 view of the D = 12 mm pipe (3.16 mm
rod) the silhouette is 12.63 px wide resting on the bottom and 13.97 px touching
the top, both at y = 0; 12.18 px at theta = 57 deg and 15.05 px at 123 deg, whose
apparent lateral offsets also differ (14.8 and 16.8 px): `branch_table` prints
these. The tracker measures widths to about 0.1 px, so the two branches are 13 to
29 of its errors apart everywhere except within a few degrees of theta = pi/2,
where they meet (the rod on the side of the pipe). Continuity from the known
resting state (theta = 0 on the lower branch) carries the branch through that
point: the rod can reach the top only by passing y = +-dr.

So, per column, theta is the value whose silhouette (offset, width) through the
camera model is nearest the tracked one (`theta_from_top_view`), and the onset is
the first frame, held for 3 frames, in which some columns reach theta within
`tolerance_rad` of pi (`detect_top_view_onset`). Near the top the lateral
position is linear in pi - theta (dr (pi - theta)), so the top view is in fact
more sensitive there than the side view (quadratic: dr (pi - theta)^2 / 2).
Depth of focus is a weaker cue (the rod moves by 2 dr = 8.8 mm in depth, a
telecentric lens's depth of field is usually larger) and is not used.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from analysis.errors import AnalysisError
from analysis.onset import Onset
from analysis.tracking import TrackedProfile
from sim.camera import CameraModel
from sim.events import Status


def branch_table(
    cam: CameraModel, rod_diameter_m: float, thetas: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(theta, apparent offset px, silhouette width px) of the rod lying on the wall,
    seen from the top (`cam.view` must be "top")."""
    if cam.view != "top":
        raise AnalysisError(f"camera view {cam.view!r}: the branch table is for a top view")
    th = np.linspace(0.0, 2 * math.pi, 721) if thetas is None else np.asarray(thetas, float)
    r = rod_diameter_m / 2
    dr = cam.inner_radius_m - r
    probe = dataclasses.replace(cam, axis_row_px=None, tilt_rad=0.0)
    pts = np.stack([np.full_like(th, 0.1), dr * np.sin(th), -dr * np.cos(th)])
    u, v, half = probe.project_tube(pts, r)
    return th, probe.axis_rows(u) - v, 2 * half


def theta_from_top_view(
    profile: TrackedProfile,
    cam: CameraModel,
    rod_diameter_m: float,
    *,
    width_weight: float = 1.0,
) -> np.ndarray:
    """theta per column (NaN where untracked) from a top view's offset and width.

    The nearest point of the (offset, width) curve of `branch_table`, the width
    divided by sqrt(1 + slope^2) first (a rod sloping in the image is wider per
    column); `width_weight` scales the width's part of the distance.
    """
    if profile.view != "top":
        raise AnalysisError(f"profile of view {profile.view!r}: need the top view")
    th, off, wid = branch_table(cam, rod_diameter_m)
    h = profile.height_px()
    slope = np.gradient(profile.centre_row_px)
    w = profile.width_px / np.sqrt(1.0 + np.nan_to_num(slope, nan=0.0) ** 2)
    out = np.full(h.size, np.nan)
    ok = np.isfinite(h) & np.isfinite(w)
    d = (h[ok, None] - off[None, :]) ** 2 + (width_weight * (w[ok, None] - wid[None, :])) ** 2
    out[ok] = th[np.argmin(d, axis=1)]
    return out


def detect_top_view_onset(
    profiles: Sequence[TrackedProfile],
    t_ns: Sequence[int] | np.ndarray,
    cam: CameraModel,
    rod_diameter_m: float,
    *,
    tolerance_rad: float = 0.12,
    min_columns: int = 5,
    persistence_frames: int = 3,
) -> Onset:
    """Helical initiation from top-view frames: the first frame of `persistence_frames`
    in which `min_columns` neighbouring columns all lie within `tolerance_rad` of
    theta = pi (module docstring)."""
    times = np.asarray(t_ns, dtype=np.int64)
    if len(profiles) == 0 or times.shape != (len(profiles),):
        raise AnalysisError("need one time per top-view frame")
    closeness = []
    for p in profiles:
        theta = theta_from_top_view(p, cam, rod_diameter_m)
        away = np.abs(np.angle(np.exp(1j * (theta - math.pi))))  # |theta - pi| mod 2 pi
        filled = np.where(np.isfinite(away), away, np.inf)
        windows = np.lib.stride_tricks.sliding_window_view(filled, min_columns).max(axis=1)
        closeness.append(float(windows.min()))
    near = np.array(closeness) <= tolerance_rad
    run = near.copy()
    for k in range(1, persistence_frames):
        run[: run.size - k] &= near[k:]
        run[run.size - k :] = False
    first = np.flatnonzero(run)
    signal = np.array(closeness)
    if first.size == 0:
        return Onset(
            status=Status.NOT_REACHED,
            reason=f"theta never stayed within {tolerance_rad} rad of pi for "
            f"{persistence_frames} frames (top view, refraction branch)",
            signal=signal,
        )
    i = int(first[0])
    return Onset(
        status=Status.FOUND,
        reason="top view: the rod's offset and width reached those of theta = pi",
        t_ns=int(times[i]),
        frame_index=i,
        fraction=1.0,
        signal=signal,
    )
