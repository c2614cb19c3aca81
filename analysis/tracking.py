"""Tracking the rod in camera frames: its centre row and width per image column.

Pipeline (one frame = one grey image of the pipe, columns along x):

1. `calibrate` finds the pipe's inner walls in the background (an average of
   empty-pipe frames; the rod lies still at first, so a temporal median of the run
   would keep it) and the injector's edge (the reference mark at x = 0), and fits
   the shared `sim.camera.CameraModel`: pixel size from the known inner diameter
   (the apparent inner walls sit at h = +-R_i with and without refraction), axis
   row and tilt from the wall lines, x offset from the edge.
2. `prepare_background` fits, per column, a smooth back-light L across the
   interior (a quadratic in the row, away from the walls) and extends it a few
   pixels into the glass so that a rod touching the wall is measured as well.
3. `track_frame`: absorption A = (background - image) / L in the interior band.
   Per column (numba kernel): the peak of A ([1, 2, 1] smoothed); if it is strong
   enough, the rows where A falls to half the peak on either side, with linear
   subpixel interpolation; the centre is their midpoint, the width their distance.
   Not seen, a width outside the plausible range, a second object in the same
   column or a column in front of the injector give NaN (and a status code),
   never a guess.

The rendered frames of `sim.camera.render_frame` and filmed frames go through
the same functions.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from analysis.errors import AnalysisError, CalibrationError
from sim.camera import CameraModel

# Status codes of a tracked column.
OK = 0
NOT_SEEN = 1
BAD_WIDTH = 2
AMBIGUOUS = 3
OUTSIDE = 4
TRUNCATED = 5
STATUS_NAMES = ("ok", "not_seen", "bad_width", "ambiguous", "outside_field", "truncated")

SPILL_PX = 4
"""Rows beyond the apparent inner walls that are searched (blur spills the rod there)."""
FIT_MARGIN_PX = 3
"""Rows next to the walls left out of the back-light fit."""


# ---------------------------------------------------------------------------------------
# Calibration
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Calibration:
    """The camera model fitted to one recording's background, and how it was found."""

    camera: CameraModel
    top_wall_row_px: float
    """Upper inner wall's row at the centre column."""
    bottom_wall_row_px: float
    wall_residual_px: float
    """Rms residual of the two wall-line fits."""
    injector_edge_column_px: float | None
    x_reference: str
    """"injector_edge" (found in the image) or "nominal" (taken from the nominal camera)."""

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["camera"] = self.camera.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Calibration:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise AnalysisError(f"calibration: unknown keys {sorted(unknown)}")
        fields = dict(data)
        fields["camera"] = CameraModel.from_dict(dict(data["camera"]))
        return cls(**fields)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> Calibration:
        try:
            return cls.from_dict(json.loads(text))
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise AnalysisError(f"calibration: not a calibration JSON ({exc})") from None

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        try:
            return cls.from_json(Path(path).read_text())
        except OSError as exc:
            raise AnalysisError(f"{path}: cannot read calibration ({exc.strerror})") from None


def average_frames(frames: Iterable[np.ndarray] | np.ndarray) -> np.ndarray:
    """Mean of grey frames (H, W) as float32: the background of empty-pipe frames."""
    total: np.ndarray | None = None
    count = 0
    for frame in frames:
        img = np.asarray(frame)
        if img.ndim != 2:
            raise AnalysisError(f"frame has shape {img.shape}: need a grey image (H, W)")
        if total is None:
            total = np.zeros(img.shape, dtype=np.float64)
        elif img.shape != total.shape:
            raise AnalysisError(f"frame has shape {img.shape}: the others have {total.shape}")
        total += img
        count += 1
    if total is None:
        raise AnalysisError("no background frames: give frames of the empty pipe")
    return (total / count).astype(np.float32)


def background_ahead_of_tip(
    frames: Iterable[tuple[np.ndarray, float]],
    camera: CameraModel,
    *,
    margin_m: float = 5e-3,
    min_frames: int = 4,
) -> np.ndarray:
    """An empty-pipe background from frames in which the rod is already in the pipe.

    The tip never runs ahead of the injected length l, so a column whose x exceeds
    l + margin is empty in that frame (columns in front of the injector, x < 0, are
    always usable). Per column, the mean over its empty frames; columns never seen
    empty (the first l + margin of the pipe) copy the nearest column that was.
    `frames` yields (image, injected length in m) in time order; they are read
    until every column ahead of the tip has `min_frames`.
    """
    x_left = camera.column_to_x(np.arange(camera.width_px) - 0.5)
    total: np.ndarray | None = None
    count = np.zeros(camera.width_px)
    for image, length in frames:
        img = np.asarray(image, dtype=np.float64)
        if img.shape != (camera.height_px, camera.width_px):
            raise AnalysisError(
                f"frame has shape {img.shape}: the camera needs ({camera.height_px}, "
                f"{camera.width_px})"
            )
        if total is None:
            total = np.zeros_like(img)
        empty = (x_left + camera.pixel_size_m < 0) | (x_left > length + margin_m)
        if not empty.any():
            break
        total[:, empty] += img[:, empty]
        count[empty] += 1
        if count[x_left > length + margin_m].min(initial=min_frames) >= min_frames:
            break
    if total is None or not count.any():
        raise AnalysisError("no frame shows any column of the empty pipe: give background frames")
    seen = np.flatnonzero(count > 0)
    nearest = seen[np.clip(np.searchsorted(seen, np.arange(count.size)), 0, seen.size - 1)]
    return (total[:, nearest] / count[nearest]).astype(np.float32)


def _peak_offset(left: float, centre: float, right: float) -> float:
    """Subpixel offset of a peak from 3 samples: Gaussian fit if positive, else parabola."""
    if left > 0 and centre > 0 and right > 0:
        a, b, c = math.log(left), math.log(centre), math.log(right)
    else:
        a, b, c = left, centre, right
    den = a - 2 * b + c
    return 0.0 if den >= 0 else float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))


def _edge_near(profile: np.ndarray, guess: int, sign: int, half_window: int = 3) -> float | None:
    """Subpixel row of the step in `profile` nearest `guess` (sign +1: brightening
    downwards): the peak of the central differences, refined by a Gaussian fit to
    the three samples around it (a blurred step's derivative is near Gaussian)."""
    grad = np.zeros(profile.size)
    grad[1:-1] = sign * (profile[2:] - profile[:-2])
    lo = max(guess - half_window, 1)
    hi = min(guess + half_window, profile.size - 2)
    if hi <= lo:
        return None
    i = lo + int(np.argmax(grad[lo : hi + 1]))
    if grad[i] <= 0:
        return None
    return i + _peak_offset(grad[i - 1], grad[i], grad[i + 1])


def _fit_line(u: np.ndarray, v: np.ndarray, centre: float) -> tuple[float, float, np.ndarray]:
    """v = a + b (u - centre), least squares with two rounds of 3.5 MAD rejection."""
    keep = np.ones(u.size, bool)
    for _ in range(3):
        b, a = np.polyfit(u[keep] - centre, v[keep], 1)
        res = v - (a + b * (u - centre))
        mad = np.median(np.abs(res[keep])) + 0.01
        new = np.abs(res) < 3.5 * 1.4826 * mad
        if new.sum() < 3 or np.array_equal(new, keep):
            break
        keep = new
    return float(a), float(b), res[keep]


def calibrate(
    background: np.ndarray,
    pipe_inner_diameter_m: float,
    *,
    nominal: CameraModel | None = None,
    view: str | None = None,
    block_px: int = 32,
) -> Calibration:
    """Fit the camera model to an empty-pipe background (see the module docstring).

    `nominal` supplies what the image cannot tell (view, wall thickness, index,
    refraction) and, if the injector's edge is not in view, the x offset.
    """
    bg = np.asarray(background, dtype=np.float64)
    if bg.ndim != 2:
        raise CalibrationError(f"background has shape {bg.shape}: need a grey image (H, W)")
    height, width = bg.shape
    base = nominal if nominal is not None else CameraModel(width_px=width, height_px=height)
    if (base.width_px, base.height_px) != (width, height):
        raise CalibrationError(
            f"background is {width}x{height} px but the nominal camera is "
            f"{base.width_px}x{base.height_px} px"
        )
    view = base.view if view is None else view

    # Inner walls, per block of columns: the strongest brightening going into the
    # interior from its middle, upwards and downwards.
    level = np.median(bg)
    tops, bottoms, centres = [], [], []
    for c0 in range(0, width - block_px + 1, block_px):
        profile = bg[:, c0 : c0 + block_px].mean(axis=1)
        if profile.max() < 0.5 * level:  # the injector face covers this block
            continue
        seed = (
            int(round(float(base.axis_rows(c0 + block_px / 2))))
            if nominal is not None
            else height // 4 + int(np.argmax(profile[height // 4 : 3 * height // 4]))
        )
        dark = float(profile.min())
        mid = 0.5 * (profile[seed] + dark)
        up = seed
        while up > 0 and profile[up] > mid:
            up -= 1
        down = seed
        while down < height - 1 and profile[down] > mid:
            down += 1
        if up == 0 or down == height - 1:
            continue
        top = _edge_near(profile, up, +1)  # brightening downwards into the interior
        bottom = _edge_near(profile, down, -1)
        if top is not None and bottom is not None:
            tops.append(top)
            bottoms.append(bottom)
            centres.append(c0 + (block_px - 1) / 2)
    if len(centres) < 3:
        raise CalibrationError(
            "pipe walls not found in the background: need the empty pipe across the image"
        )
    uc = (width - 1) / 2
    u = np.asarray(centres)
    a_top, b_top, r_top = _fit_line(u, np.asarray(tops), uc)
    a_bot, b_bot, r_bot = _fit_line(u, np.asarray(bottoms), uc)
    separation_px = a_bot - a_top
    if separation_px < 8:
        raise CalibrationError(f"pipe walls found {separation_px:.1f} px apart: need at least 8")
    pixel_size_m = pipe_inner_diameter_m / separation_px
    tilt_rad = math.atan(0.5 * (b_top + b_bot))
    axis_row = 0.5 * (a_top + a_bot)
    residual = float(np.sqrt(np.mean(np.concatenate([r_top, r_bot]) ** 2)))

    # The injector's edge: the dark face on the left ends at x = 0.
    rows = slice(int(math.ceil(a_top + FIT_MARGIN_PX)), int(a_bot - FIT_MARGIN_PX))
    column_profile = bg[rows].mean(axis=0)
    edge = _injector_edge(column_profile)
    if edge is not None:
        field_start = -(edge + 0.5) * pixel_size_m
        x_reference = "injector_edge"
    elif nominal is not None:
        field_start = nominal.field_start_m
        x_reference = "nominal"
    else:
        raise CalibrationError(
            "the injector's edge (x = 0) is not in view: give the nominal camera for the x offset"
        )
    camera = dataclasses.replace(
        base,
        view=view,
        field_start_m=field_start,
        field_length_m=pixel_size_m * width,
        pipe_inner_diameter_m=pipe_inner_diameter_m,
        axis_row_px=axis_row,
        tilt_rad=tilt_rad,
    )
    return Calibration(
        camera=camera,
        top_wall_row_px=a_top,
        bottom_wall_row_px=a_bot,
        wall_residual_px=residual,
        injector_edge_column_px=edge,
        x_reference=x_reference,
    )


def _injector_edge(profile: np.ndarray) -> float | None:
    """Column of the dark-to-bright step at the left of a column profile, or None."""
    n = profile.size
    search = max(n // 5, 8)
    grad = np.zeros(n)
    grad[1:-1] = profile[2:] - profile[:-2]
    i = 1 + int(np.argmax(grad[1:search]))
    left = profile[: max(i - 2, 0)]
    right = profile[i + 3 : i + 3 + 16]
    if left.size == 0 or right.size == 0 or left.mean() > 0.5 * right.mean():
        return None
    return i + _peak_offset(grad[i - 1], grad[i], grad[i + 1])


# ---------------------------------------------------------------------------------------
# Background and per-frame tracking
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Background:
    """What the tracker precomputes from the empty-pipe background and the camera."""

    camera: CameraModel
    row0: int
    """First image row of the crop that holds every column's band."""
    mean: np.ndarray
    """Background over the crop, float32 (rows, W)."""
    inverse_light: np.ndarray
    """1 / L, the smooth interior back-light, over the crop, float32 (rows, W)."""
    band_lo: np.ndarray
    """First crop row searched per column, int64 (W,)."""
    band_hi: np.ndarray
    """Last crop row searched per column, int64 (W,)."""
    in_field: np.ndarray
    """Columns wholly at x > 0 (not in front of the injector), bool (W,)."""
    axis_row_px: np.ndarray
    """Row of the pipe axis per column, float64 (W,)."""


def prepare_background(background: np.ndarray, camera: CameraModel) -> Background:
    """Crop, back-light fit and search bands for `track_frame`."""
    bg = np.asarray(background, dtype=np.float32)
    if bg.shape != (camera.height_px, camera.width_px):
        raise AnalysisError(
            f"background has shape {bg.shape}: the camera needs "
            f"({camera.height_px}, {camera.width_px})"
        )
    u = np.arange(camera.width_px, dtype=float)
    axis = camera.axis_rows(u)
    r_px = camera.inner_radius_m / camera.pixel_size_m
    top, bottom = axis - r_px, axis + r_px
    row0 = max(int(math.floor(top.min())) - SPILL_PX - 1, 0)
    row1 = min(int(math.ceil(bottom.max())) + SPILL_PX + 1, camera.height_px - 1)
    crop = bg[row0 : row1 + 1]
    rows = np.arange(row0, row1 + 1, dtype=float)[:, None]

    # Quadratic back-light per column fitted away from the walls (weighted normal equations).
    t = (rows - axis[None, :]) / r_px
    weight = ((rows > top + FIT_MARGIN_PX) & (rows < bottom - FIT_MARGIN_PX)).astype(float)
    if np.any(weight.sum(axis=0) < 4):
        raise AnalysisError("pipe interior narrower than 4 rows away from its walls")
    design = np.stack([np.ones_like(t), t, t * t])  # (3, rows, W)
    normal = np.einsum("irw,jrw,rw->wij", design, design, weight)
    rhs = np.einsum("irw,rw,rw->wi", design, weight, crop.astype(float))
    coef = np.linalg.solve(normal, rhs[..., None])[..., 0]  # (W, 3)
    light = np.einsum("irw,wi->rw", design, coef)
    in_field = camera.column_to_x(u - 0.5) >= 0.0
    if np.any(light[:, in_field] <= 1.0):
        raise AnalysisError("background too dark inside the pipe: is the back-light on?")
    light = np.maximum(light, 1.0)  # columns in front of the injector are not tracked

    band_lo = np.maximum(np.ceil(top - SPILL_PX) - row0, 0).astype(np.int64)
    band_hi = np.minimum(np.floor(bottom + SPILL_PX) - row0, row1 - row0).astype(np.int64)
    return Background(
        camera=camera,
        row0=row0,
        mean=np.ascontiguousarray(crop),
        inverse_light=np.ascontiguousarray((1.0 / light).astype(np.float32)),
        band_lo=band_lo,
        band_hi=band_hi,
        in_field=in_field,
        axis_row_px=axis,
    )


@dataclass(frozen=True, eq=False)
class TrackedProfile:
    """The rod in one frame, per image column (NaN where not measured).

    `centre_row_px` is the subpixel row of the rod's silhouette centre; the
    apparent offset from the pipe axis is `axis_row_px - centre_row_px` (up in the
    image: +z in the side view, +y in the top view).
    """

    view: str
    centre_row_px: np.ndarray
    width_px: np.ndarray
    contrast: np.ndarray
    """Peak absorption of the rod in each column (0: nothing, 1: opaque)."""
    status: np.ndarray
    """uint8 codes, names in `STATUS_NAMES`."""
    axis_row_px: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return self.status == OK

    def height_px(self) -> np.ndarray:
        """Apparent offset above the axis, px (NaN where not measured)."""
        return self.axis_row_px - self.centre_row_px

    def positions_m(
        self,
        camera: CameraModel,
        depth_m: float | np.ndarray = 0.0,
        rod_radius_m: float | None = None,
    ) -> np.ndarray:
        """(2, W): x and height (z in the side view, y in the top view) per column, for
        a rod at the given depth along the view, refraction undone. With
        `rod_radius_m` the silhouette model of `CameraModel.project_tube` is inverted
        (exact for the renderer); without, the centre is taken as a point."""
        u = np.arange(self.centre_row_px.size, dtype=float)
        if rod_radius_m is None:
            height = camera.row_to_height(self.centre_row_px, u, depth_m)
        else:
            h_mid = camera.row_to_apparent(self.centre_row_px, u)
            height = np.full(u.size, np.nan)
            ok = np.isfinite(h_mid)
            depth = np.broadcast_to(np.asarray(depth_m, float), u.shape)
            height[ok] = camera.silhouette_to_height(h_mid[ok], rod_radius_m, depth[ok])
        return np.stack([camera.column_to_x(u), height])


@numba.njit(cache=True)
def _track_columns(
    image: np.ndarray,
    mean: np.ndarray,
    inverse_light: np.ndarray,
    band_lo: np.ndarray,
    band_hi: np.ndarray,
    in_field: np.ndarray,
    min_contrast: float,
    min_width: float,
    max_width: float,
    centre: np.ndarray,
    width: np.ndarray,
    contrast: np.ndarray,
    status: np.ndarray,
) -> None:
    """Per column: half-maximum edges of the smoothed absorption (module docstring)."""
    rows, cols = image.shape
    a = np.empty(rows)
    s = np.empty(rows)
    for j in range(cols):
        centre[j] = np.nan
        width[j] = np.nan
        contrast[j] = np.nan
        if not in_field[j]:
            status[j] = 4
            continue
        lo, hi = band_lo[j], band_hi[j]
        for i in range(lo, hi + 1):
            a[i] = (mean[i, j] - image[i, j]) * inverse_light[i, j]
        s[lo] = a[lo]
        s[hi] = a[hi]
        peak_i = lo
        for i in range(lo + 1, hi):
            s[i] = 0.25 * a[i - 1] + 0.5 * a[i] + 0.25 * a[i + 1]
            if s[i] > s[peak_i]:
                peak_i = i
        peak = s[peak_i]
        contrast[j] = peak
        if peak < min_contrast:
            status[j] = 1
            continue
        half = 0.5 * peak
        i = peak_i
        while i > lo and s[i] >= half:
            i -= 1
        if s[i] >= half:
            status[j] = 5
            continue
        top = i + (half - s[i]) / (s[i + 1] - s[i])
        k = peak_i
        while k < hi and s[k] >= half:
            k += 1
        if s[k] >= half:
            status[j] = 5
            continue
        bottom = k - (half - s[k]) / (s[k - 1] - s[k])
        # A second object above half the peak elsewhere in the column: ambiguous.
        other = False
        for m in range(lo, hi + 1):
            if (m < i - 2 or m > k + 2) and s[m] >= half:
                other = True
                break
        w = bottom - top
        width[j] = w
        if other:
            status[j] = 3
        elif w < min_width or w > max_width:
            status[j] = 2
        else:
            status[j] = 0
            centre[j] = 0.5 * (top + bottom)


def track_frame(
    image: np.ndarray,
    background: Background | np.ndarray,
    cam: CameraModel,
    *,
    rod_diameter_m: float | None = None,
    min_contrast: float = 0.25,
    width_range: tuple[float, float] = (0.7, 1.6),
) -> TrackedProfile:
    """The rod's centre row and width per column of one grey frame.

    `background` is a prepared `Background` (fast) or the empty-pipe image (H, W).
    With `rod_diameter_m`, widths outside `width_range` times the rod's width in
    pixels are implausible (the upper bound allows a rod sloping in the image);
    without it, widths from 2 px to 90 % of the pipe are accepted.
    """
    bg = background if isinstance(background, Background) else prepare_background(background, cam)
    img = np.asarray(image)
    if img.shape != (cam.height_px, cam.width_px):
        raise AnalysisError(
            f"frame has shape {img.shape}: the camera needs ({cam.height_px}, {cam.width_px})"
        )
    crop = img[bg.row0 : bg.row0 + bg.mean.shape[0]]
    if rod_diameter_m is not None:
        nominal_px = rod_diameter_m / cam.pixel_size_m
        min_w, max_w = width_range[0] * nominal_px, width_range[1] * nominal_px
    else:
        min_w, max_w = 2.0, 0.9 * cam.pipe_inner_diameter_m / cam.pixel_size_m
    n = cam.width_px
    centre = np.empty(n)
    width = np.empty(n)
    contrast = np.empty(n)
    status = np.empty(n, dtype=np.uint8)
    _track_columns(
        crop.astype(np.float32, copy=False),
        bg.mean,
        bg.inverse_light,
        bg.band_lo,
        bg.band_hi,
        bg.in_field,
        min_contrast,
        min_w,
        max_w,
        centre,
        width,
        contrast,
        status,
    )
    centre += bg.row0
    return TrackedProfile(
        view=cam.view,
        centre_row_px=centre,
        width_px=width,
        contrast=contrast,
        status=status,
        axis_row_px=bg.axis_row_px,
    )


class Tracker:
    """Holds the calibration and the prepared background; tracks frame after frame."""

    def __init__(
        self,
        calibration: Calibration,
        background: np.ndarray,
        *,
        rod_diameter_m: float | None = None,
        min_contrast: float = 0.25,
    ) -> None:
        self.calibration = calibration
        self.camera = calibration.camera
        self.background = prepare_background(background, self.camera)
        self.rod_diameter_m = rod_diameter_m
        self.min_contrast = min_contrast

    @classmethod
    def from_background_frames(
        cls,
        frames: Iterable[np.ndarray] | np.ndarray,
        pipe_inner_diameter_m: float,
        *,
        rod_diameter_m: float | None = None,
        nominal: CameraModel | None = None,
        min_contrast: float = 0.25,
    ) -> Tracker:
        """Average empty-pipe frames, calibrate on them, and prepare the tracker."""
        bg = average_frames(frames)
        calibration = calibrate(bg, pipe_inner_diameter_m, nominal=nominal)
        return cls(calibration, bg, rod_diameter_m=rod_diameter_m, min_contrast=min_contrast)

    def track(self, image: np.ndarray) -> TrackedProfile:
        return track_frame(
            image,
            self.background,
            self.camera,
            rod_diameter_m=self.rod_diameter_m,
            min_contrast=self.min_contrast,
        )

    def track_all(
        self, images: Sequence[np.ndarray] | Iterable[np.ndarray]
    ) -> list[TrackedProfile]:
        return [self.track(img) for img in images]
