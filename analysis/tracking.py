"""Tracking the rod in camera frames: its centre row and width per image column.

Pipeline (one frame = one grey image of the pipe, columns along x):

1. `calibrate` finds the pipe's inner walls in the background (an average of
   empty-pipe frames; the rod lies still at first, so a temporal median of the run
   would keep it) and the injector's edge (the reference mark at x = 0), and fits
   the shared `sim.camera.CameraModel`: pixel size from the known inner diameter
   (the apparent inner walls sit at h = +-R_i with and without refraction), axis
   row and tilt from the wall lines, x offset from the edge.
2. `prepare_background` crops the band around the pipe and prepares the
   normalisation of the absorption: the empty pipe pixel by pixel where the
   glass's optics explain the background (`analysis.wallfit`), else a smooth
   back-light (per column a quadratic across the interior).
3. `track_frame`: absorption A = (background - image) x that normalisation.
   Per column (numba kernel): the strongest pair of a rising and a falling edge
   of A a plausible width apart, each at the half level of its own two plateaus.
   Then along the columns (`_centre_kernel`): an edge at a wall whose step is weak
   (the back-light through the far wall as dark as a front-lit rod), next to
   saturated pixels, off its neighbours' line, with a step well under the frame's
   typical one, or making the width jump (chalk, dust) is left out; each edge is
   then a robust local quadratic over the inliers of its 2 x 6 neighbouring
   columns (so a spoilt column takes its edge from its neighbours); the centre is
   the two fitted edges' middle, or one fitted edge plus half the width (the clean
   neighbours', or at a wall the silhouette model's). Not seen, a width outside
   the plausible range, a second object in the same column, a column in front of
   the injector or one without a usable edge give NaN (and a status code).

The rendered frames of `sim.camera.render_frame` and filmed frames go through
the same functions.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from analysis.errors import AnalysisError, CalibrationError
from analysis.wallfit import WallFit, fit_walls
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
"""Rows next to the walls left out of the interior's brightness check."""
NEIGHBOURS = 6
"""Columns either side of a column whose edges an edge is checked against and fitted with."""
MAX_EDGE_DEV_PX = 0.6
"""An edge further than this from its neighbours' line is always an outlier."""
WIDTH_TOL_PX = 0.3
"""A silhouette this much wider or narrower than its neighbours' has one bad edge."""
WEAK_STEP = 0.8
"""An edge whose step is under this fraction of the frame's typical step is doubtful."""
SATURATED_DN = 250.0
"""Background pixels this bright (a specular stripe) carry no measurement."""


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
    walls: str = "edges"
    """"optics" (the glass's optics fitted, `analysis.wallfit`) or "edges" (steepest steps)."""
    wall_fit: dict[str, float | None] | None = None
    """The fitted optics (`analysis.wallfit.WallFit` as a dict) when walls == "optics"."""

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
    fit_optics: bool = True,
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
    walls, wall_fit = "edges", None
    if fit_optics and base.refraction:
        fit = _fit_optics(bg, base, axis_row, 0.5 * (b_top + b_bot), separation_px / 2)
        if fit is not None:
            walls, wall_fit = "optics", dataclasses.asdict(fit)
            axis_row, tilt_rad = fit.axis_row_px, math.atan(fit.slope)
            half = fit.inner_radius_px
            a_top, a_bot = axis_row - half, axis_row + half
            pixel_size_m = pipe_inner_diameter_m / (2 * half)
            residual = fit.relative_residual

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
        walls=walls,
        wall_fit=wall_fit,
    )


OPTICS_FIT_MAX_RESIDUAL = 0.03
"""The optics fit is used when it explains the background within 3 % rms."""


def _fit_optics(
    bg: np.ndarray, base: CameraModel, axis_row: float, slope: float, half_px: float
) -> WallFit | None:
    """The wall fit of `analysis.wallfit` from the edge-based first guess, or None when
    the background is not the picture of a glass pipe it models (residual too large,
    or the fit ran a third away from the edges' first guess)."""
    width = bg.shape[1]
    u = np.arange(width)
    # Columns clear of the injector's face (dark): its block would not fit.
    level = np.median(bg)
    clear = bg.max(axis=0) > 0.5 * level
    clear &= np.convolve(clear, np.ones(9), "same") >= 9
    try:
        fit = fit_walls(
            bg,
            base,
            axis_row_px=axis_row,
            slope=slope,
            inner_radius_px=half_px,
            columns=clear & (u >= 0),
        )
    except (ValueError, np.linalg.LinAlgError):
        return None
    if fit.relative_residual > OPTICS_FIT_MAX_RESIDUAL:
        return None
    if not 0.75 < fit.inner_radius_px / half_px < 1.33:
        return None
    # The interior's transmission falls to 0 at the wall: the darkest rows of the
    # blurred profile lie up to 2 px inside the fitted wall, never outside it. A
    # picture without that dip (idealised glass bands) is not this model's.
    dip = fit.dip_radius_px
    if dip is None or not dip - 0.5 <= fit.inner_radius_px <= dip + 2.0:
        return None
    return fit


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
    """The background over the crop, float32 (rows, W)."""
    inverse: np.ndarray
    """1 / (background - stripe) over the crop, float32 (rows, W), where the stripe is
    light added in front of the rod (a specular reflection on the glass: a narrow
    bright bump across the rows); 0 where the background is saturated, black or
    dominated by the stripe (those pixels carry no measurement)."""
    band_lo: np.ndarray
    """First crop row searched per column, int64 (W,)."""
    band_hi: np.ndarray
    """Last crop row searched per column, int64 (W,)."""
    in_field: np.ndarray
    """Columns wholly at x > 0 (not in front of the injector), bool (W,)."""
    axis_row_px: np.ndarray
    """Row of the pipe axis per column, float64 (W,)."""
    reach_px: int
    """How far from an edge its two plateau levels are read (from the blur)."""
    wall_top_px: np.ndarray
    """Rows of the apparent inner walls per column (crop rows), float64 (W,)."""
    wall_bottom_px: np.ndarray
    edge_sigma_px: float = 1.0
    """Gaussian sigma of a blurred edge in the smoothed absorption (blur, smoothing, pixel)."""

    @functools.cached_property
    def mean_cols(self) -> np.ndarray:
        """`mean` column by column (W, rows): the kernel walks down the columns."""
        return np.ascontiguousarray(self.mean.T)

    @functools.cached_property
    def inverse_cols(self) -> np.ndarray:
        return np.ascontiguousarray(self.inverse.T)


def prepare_background(
    background: np.ndarray, camera: CameraModel, *, blur_px: float = 1.0, per_pixel: bool = False
) -> Background:
    """Crop, inverse background and search bands for `track_frame`.

    `blur_px` (the Gaussian blur found by the wall fit, if any) sets how far from
    an edge its plateau levels are read. The absorption is the light the rod takes
    away relative to the back-light: with `per_pixel` (a background the glass's
    optics explain, `Calibration.walls == "optics"`) relative to the empty pipe pixel
    by pixel, which divides out the Fresnel losses of the near wall that the rod's
    own light suffers as well, and dust on the glass; otherwise relative to a smooth
    back-light (per column a quadratic fitted to the interior), because dividing by
    a background with sharp steps (piecewise-constant glass bands) distorts a blurred
    edge next to them.
    """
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
    in_field = camera.column_to_x(u - 0.5) >= 0.0
    interior = (np.arange(row0, row1 + 1)[:, None] > top + FIT_MARGIN_PX) & (
        np.arange(row0, row1 + 1)[:, None] < bottom - FIT_MARGIN_PX
    )
    if np.any(np.median(np.where(interior, crop, np.nan)[:, in_field], axis=0) <= 2.0):
        raise AnalysisError("background too dark inside the pipe: is the back-light on?")
    stripe = _stripe(crop)
    crop, stripe, restored = _desaturate(crop, stripe)
    usable = (crop >= 2.0) & ((crop < SATURATED_DN) | restored) & (stripe < crop - stripe)
    level = crop - stripe
    if not per_pixel:
        level = _smooth_backlight(level, top - row0, bottom - row0)
    inverse = np.where(usable, 1.0 / np.maximum(level, 1.0), 0.0).astype(np.float32)
    band_lo = np.maximum(np.ceil(top - SPILL_PX) - row0, 0).astype(np.int64)
    band_hi = np.minimum(np.floor(bottom + SPILL_PX) - row0, row1 - row0).astype(np.int64)
    sigma = math.sqrt(max(blur_px, 0.3) ** 2 + 0.5)  # with the tracker's [1, 2, 1] smoothing
    reach = int(np.clip(math.ceil(2.2 * sigma + 0.5), 3, 6))
    return Background(
        camera=camera,
        row0=row0,
        mean=np.ascontiguousarray(crop),
        inverse=np.ascontiguousarray(inverse),
        band_lo=band_lo,
        band_hi=band_hi,
        in_field=in_field,
        axis_row_px=axis,
        reach_px=reach,
        edge_sigma_px=math.sqrt(max(blur_px, 0.3) ** 2 + 0.5 + 1 / 12),
        wall_top_px=top - row0,
        wall_bottom_px=bottom - row0,
    )


def _smooth_backlight(crop: np.ndarray, top: np.ndarray, bottom: np.ndarray) -> np.ndarray:
    """Per column a quadratic in the row fitted to the interior away from the walls (a
    robust fit: dust and the stripe are left out), over the whole crop."""
    rows = np.arange(crop.shape[0], dtype=float)[:, None]
    mid = 0.5 * (top + bottom)
    half = 0.5 * (bottom - top)
    t = (rows - mid[None, :]) / half[None, :]
    weight = ((rows > top + FIT_MARGIN_PX) & (rows < bottom - FIT_MARGIN_PX)).astype(float)
    design = np.stack([np.ones_like(t), t, t * t])
    data = crop.astype(float)
    for _ in range(3):
        normal = np.einsum("irw,jrw,rw->wij", design, design, weight)
        rhs = np.einsum("irw,rw,rw->wi", design, weight, data)
        coef = np.linalg.solve(normal + 1e-9 * np.eye(3), rhs[..., None])[..., 0]
        light = np.einsum("irw,wi->rw", design, coef)
        res = data - light
        inside = weight > 0
        scale = 1.4826 * np.median(np.abs(res[inside])) + 1e-6
        weight = (inside & (np.abs(res) < 4 * scale)).astype(float)
    return light.astype(np.float32)


def _desaturate(crop: np.ndarray, stripe: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The background under a saturated specular stripe, restored per column from the
    stripe's unsaturated flanks: the stripe is a blurred Gaussian across the rows (a
    parabola in log), on a back-light that is linear over its few rows. Where the frame
    under the stripe is not saturated (the dark rod in front of it), the rod's
    absorption is then measured there too. Returns (background, stripe, restored)."""
    bg = crop.astype(np.float64)
    st = stripe.astype(np.float64)
    restored = np.zeros(crop.shape, dtype=bool)
    sat = crop >= SATURATED_DN
    n = crop.shape[0]
    for j in np.flatnonzero(sat.any(axis=0)):
        rows = np.flatnonzero(sat[:, j])
        a, b = int(rows.min()), int(rows.max())
        if b - a > 8:
            continue  # not a narrow stripe
        a, b = a - 4, b + 4  # the flanks: the stripe's sigma is about a pixel
        if a < 3 or b > n - 4:
            continue
        prof = bg[:, j]
        y0, y1 = prof[a - 3 : a].mean(), prof[b + 1 : b + 4].mean()
        v = np.arange(a, b + 1, dtype=float)
        base = y0 + (y1 - y0) * (v - (a - 2)) / ((b + 2) - (a - 2))
        bump = prof[a : b + 1] - base
        fit_rows = (~sat[a : b + 1, j]) & (bump > 0.05 * bump.max())
        if fit_rows.sum() < 3 or not (
            fit_rows[: (b - a) // 2 + 1].any() and fit_rows[(b - a) // 2 :].any()
        ):
            continue
        c2, c1, c0 = np.polyfit(v[fit_rows], np.log(bump[fit_rows]), 2)
        if c2 >= 0:
            continue
        model = np.exp(c0 + c1 * v + c2 * v * v)
        if model.max() > 6 * SATURATED_DN:
            continue
        inside = sat[a : b + 1, j]
        bg[a : b + 1, j] = np.where(inside, base + model, prof[a : b + 1])
        st[a : b + 1, j] = model
        restored[a : b + 1, j] = inside
    return bg.astype(np.float32), st.astype(np.float32), restored


def _stripe(crop: np.ndarray) -> np.ndarray:
    """Light added by a specular stripe: where a column's background stands out by more
    than 4 % above its running median over 9 rows (a bump narrower than that), else 0."""
    pad = np.pad(crop, ((4, 4), (0, 0)), mode="edge")
    smooth = np.median(np.lib.stride_tricks.sliding_window_view(pad, 9, axis=0), axis=-1)
    bump = crop - smooth
    level = float(np.median(crop))
    return np.where(bump > 0.04 * level, bump, 0.0).astype(np.float32)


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


@numba.njit(cache=True, error_model="numpy")
def _crossing(s: np.ndarray, near: int, lo: int, hi: int, level: float, rising: bool) -> float:
    """Subpixel row nearest `near` where s crosses `level` (rising: s grows with the row)."""
    best = -1.0
    best_d = 1e9
    for i in range(max(lo, 0), min(hi, s.size - 1)):
        a, b = s[i], s[i + 1]
        if (rising and a < level <= b) or (not rising and a >= level > b):
            x = i + (level - a) / (b - a)
            d = abs(x - near)
            if d < best_d:
                best_d = d
                best = x
    return best


@numba.njit(cache=True, error_model="numpy")
def _track_columns(
    image: np.ndarray,
    mean: np.ndarray,
    inverse: np.ndarray,
    band_lo: np.ndarray,
    band_hi: np.ndarray,
    in_field: np.ndarray,
    reach: int,
    sigma: float,
    min_contrast: float,
    min_width: float,
    max_width: float,
    top_edge: np.ndarray,
    bottom_edge: np.ndarray,
    contrast: np.ndarray,
    step_top: np.ndarray,
    step_bottom: np.ndarray,
    doubt: np.ndarray,
    status: np.ndarray,
) -> None:
    """Per column: the rod's two edges (`track_frame`); image, mean and inverse are
    transposed crops (W, rows)."""
    cols, rows = image.shape
    a = np.zeros(rows)
    good = np.zeros(rows, dtype=np.bool_)
    s = np.zeros(rows)
    g = np.zeros(rows)
    ups = np.empty(32, dtype=np.int64)
    downs = np.empty(32, dtype=np.int64)
    for j in range(cols):
        top_edge[j] = np.nan
        bottom_edge[j] = np.nan
        contrast[j] = np.nan
        doubt[j] = 0
        if not in_field[j]:
            status[j] = 4
            continue
        lo, hi = band_lo[j], band_hi[j]
        # Absorption relative to the empty pipe; unusable pixels (saturated) bridged.
        last = -1
        for i in range(lo, hi + 1):
            v = image[j, i]
            w = inverse[j, i]
            good[i] = w > 0.0 and v < 254.0
            # Saturated both in the frame and in the (restored) background: the stripe
            # in front of the bright back-light, no rod (the rod would darken it).
            if w > 0.0 and v >= 254.0 and mean[j, i] >= 254.0:
                good[i] = True
                v = mean[j, i]
            if good[i]:
                a[i] = (mean[j, i] - v) * w
                if last >= 0 and last < i - 1:
                    for m in range(last + 1, i):
                        f = (m - last) / (i - last)
                        a[m] = a[last] * (1.0 - f) + a[i] * f
                elif last < 0:
                    for m in range(lo, i):
                        a[m] = a[i]
                last = i
        if last < 0:
            status[j] = 1
            continue
        for m in range(last + 1, hi + 1):
            a[m] = a[last]
        # Smoothing [1, 2, 1], central gradient and its local extremes in one sweep.
        s[lo] = a[lo]
        s[hi] = a[hi]
        g[lo] = 0.0
        g[hi] = 0.0
        n_up = 0
        n_down = 0
        s[lo + 1] = 0.25 * a[lo] + 0.5 * a[lo + 1] + 0.25 * a[lo + 2]
        for i in range(lo + 2, hi):
            s[i] = 0.25 * a[i - 1] + 0.5 * a[i] + 0.25 * a[i + 1]
            g[i - 1] = 0.5 * (s[i] - s[i - 2])
        g[hi - 1] = 0.5 * (s[hi] - s[hi - 2])
        g_min = 0.4 * min_contrast  # weaker extremes are noise, not edges
        for i in range(lo + 1, hi):
            gi = g[i]
            if gi > g_min:
                if gi >= g[i - 1] and gi > g[i + 1] and n_up < ups.size:
                    ups[n_up] = i
                    n_up += 1
            elif gi < -g_min and gi <= g[i - 1] and gi < g[i + 1] and n_down < downs.size:
                downs[n_down] = i
                n_down += 1
        # An edge hidden in bridged (unusable) rows: the run's ends are candidates.
        for i in range(lo + 1, hi):
            if good[i] != good[i - 1]:
                if g[i] > 0.0 and n_up < ups.size:
                    ups[n_up] = i
                    n_up += 1
                elif g[i] < 0.0 and n_down < downs.size:
                    downs[n_down] = i
                    n_down += 1
        best = 0.0
        bt = -1
        bb = -1
        other_width = False
        for p in range(n_up):
            t = ups[p]
            for q in range(n_down):
                d = downs[q] - t
                if d < 2:
                    continue
                if min_width - 1.0 <= d <= max_width + 1.0:
                    if g[t] - g[downs[q]] > best:
                        best = g[t] - g[downs[q]]
                        bt = t
                        bb = downs[q]
                else:
                    other_width = True
        if bt < 0:
            status[j] = 2 if other_width else 1  # an object of another width, or none
            continue
        peak = s[bt]
        for i in range(bt, bb + 1):
            if s[i] > peak:
                peak = s[i]
        contrast[j] = peak
        if peak < min_contrast:
            status[j] = 1
            continue
        # Each edge at the half level of its own two plateaus (shading and a
        # translucent rod make the levels differ from edge to edge).
        mid = (bt + bb) // 2
        out_t = s[max(bt - reach, lo)]
        out_b = s[min(bb + reach, hi)]
        # Inside: the most absorbing level within reach (a chalk spot is lighter).
        in_t = s[min(bt + 2, mid)]
        for i in range(bt + 2, min(bt + reach, mid) + 1):
            in_t = max(in_t, s[i])
        in_b = s[max(bb - 2, mid)]
        for i in range(max(bb - reach, mid), bb - 1):
            in_b = max(in_b, s[i])
        # Shading makes the inside a ramp (the normal's component along the light is
        # linear across a cylinder's silhouette): the level at the edge is the ramp
        # extrapolated to it, and a blurred step onto a ramp of slope b crosses the
        # half level 0.4 b sigma (b sigma phi(0)) further in.
        lev_t = 0.5 * (out_t + in_t)
        u1, u2 = min(bt + reach, mid), min(bt + reach + 2, mid)
        if u2 > u1:
            b_t = (s[u2] - s[u1]) / (u2 - u1)
            lin = s[u1] - b_t * (u1 - bt)
            if lin > 0.5 * in_t:
                lev_t = 0.5 * (out_t + lin) + 0.3989 * b_t * sigma
        lev_b = 0.5 * (out_b + in_b)
        u1, u2 = max(bb - reach, mid), max(bb - reach - 2, mid)
        if u1 > u2:
            b_b = (s[u2] - s[u1]) / (u1 - u2)
            lin = s[u1] - b_b * (bb - u1)
            if lin > 0.5 * in_b:
                lev_b = 0.5 * (out_b + lin) + 0.3989 * b_b * sigma
        # (Both searches stay inside the band: beyond it s holds other columns' values.)
        top = _crossing(s, bt, max(bt - reach, lo), min(bt + reach, mid), lev_t, True)
        bottom = _crossing(s, bb, max(bb - reach, mid), min(bb + reach, hi), lev_b, False)
        if top < 0.0 or bottom < 0.0:
            status[j] = 5
            continue
        # An edge next to unusable pixels is doubtful (bit 1: top, bit 2: bottom).
        for i in range(max(int(top) - reach, lo), min(int(top) + reach + 1, hi + 1)):
            if not good[i]:
                doubt[j] |= 1
        for i in range(max(int(bottom) - reach, lo), min(int(bottom) + reach + 1, hi + 1)):
            if not good[i]:
                doubt[j] |= 2
        # A second object above half the peak elsewhere in the column: ambiguous.
        other = False
        for m in range(lo, hi + 1):
            if (m < top - reach - 1 or m > bottom + reach + 1) and s[m] >= 0.5 * peak:
                other = True
                break
        top_edge[j] = top
        bottom_edge[j] = bottom
        # An outside level below 0 is the far wall's darkening behind a front-lit rod
        # (reversed contrast): such an edge counts as weak.
        step_top[j] = in_t - out_t if out_t > -0.1 else 0.0
        step_bottom[j] = in_b - out_b if out_b > -0.1 else 0.0
        status[j] = 3 if other else 0


@functools.lru_cache(maxsize=32)
def half_width_table(cam: CameraModel, rod_diameter_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(h_mid, half width): the silhouette's half-width in pixels against the apparent
    height of its middle, for the rod lying on the wall (`CameraModel.project_tube`,
    the mean over the rod in front of and behind the axis plane)."""
    r = rod_diameter_m / 2
    dr = cam.inner_radius_m - r
    theta = np.linspace(0.0, math.pi, 181)
    out_h, out_w = [], []
    for sign in (1.0, -1.0):
        pts = np.stack([np.full_like(theta, 0.1), sign * dr * np.sin(theta), -dr * np.cos(theta)])
        if cam.view == "top":  # the same geometry seen from above: p = y, q = -z
            pts = np.stack([pts[0], -pts[2], -sign * pts[1]])
        probe = dataclasses.replace(cam, axis_row_px=None, tilt_rad=0.0)
        u, v, half = probe.project_tube(pts, r)
        out_h.append(-(v - probe.axis_rows(u)) * cam.pixel_size_m)
        out_w.append(half)
    h = 0.5 * (out_h[0] + out_h[1])
    w = 0.5 * (out_w[0] + out_w[1])
    order = np.argsort(h)
    grid = np.linspace(h.min(), h.max(), 257)  # uniform: the kernel interpolates directly
    return grid, np.interp(grid, h[order], w[order])


@numba.njit(cache=True, inline="always")
def _insert_sorted(buf: np.ndarray, m: int, v: float) -> int:
    """Insert v into the sorted buf[:m] (insertion sort); the new count."""
    p = m
    while p > 0 and buf[p - 1] > v:
        buf[p] = buf[p - 1]
        p -= 1
    buf[p] = v
    return m + 1


@numba.njit(cache=True, inline="always")
def _sorted_median(buf: np.ndarray, m: int) -> float:
    """Median of the sorted buf[:m] (NaN if empty)."""
    if m == 0:
        return np.nan
    return buf[m // 2] if m % 2 == 1 else 0.5 * (buf[m // 2 - 1] + buf[m // 2])


@numba.njit(cache=True)
def _running_median(values: np.ndarray, k: int = 3) -> np.ndarray:
    """Median of the finite values among each element's 2k + 1 neighbours (NaN if none)."""
    n = values.size
    out = np.empty(n)
    buf = np.empty(2 * k + 1)
    for j in range(n):
        m = 0
        for i in range(max(j - k, 0), min(j + k + 1, n)):
            v = values[i]
            if v == v:
                m = _insert_sorted(buf, m, v)
        out[j] = _sorted_median(buf, m)
    return out


@numba.njit(cache=True, error_model="numpy")
def _detrended_median(values: np.ndarray, usable: np.ndarray, k: int) -> np.ndarray:
    """Per element: the median over its usable neighbours within k of value minus local
    slope times offset, the slope being the median of the adjacent differences (robust
    to single outliers, and unbiased for a sloping line also at the ends)."""
    n = values.size
    diff = np.full(n, np.nan)
    for i in range(n - 1):
        if usable[i] and usable[i + 1]:
            diff[i] = values[i + 1] - values[i]
    slope = _running_median(diff, max(k // 2, 1))
    out = np.full(n, np.nan)
    buf = np.empty(2 * k + 1)
    for j in range(n):
        sl = slope[j] if slope[j] == slope[j] else 0.0
        m = 0
        for i in range(max(j - k, 0), min(j + k + 1, n)):
            if not usable[i]:
                continue
            m = _insert_sorted(buf, m, values[i] - sl * (i - j))
        out[j] = _sorted_median(buf, m)
    return out


@numba.njit(cache=True, error_model="numpy")
def _edge_inliers(
    values: np.ndarray, usable: np.ndarray, k: int, inlier: np.ndarray, dev: np.ndarray
) -> None:
    """A column's edge is an outlier when it leaves the detrended median of its 2 k + 1
    neighbours by more than 4 robust sigmas (at least 0.2, at most MAX_EDGE_DEV_PX:
    chalk or dust on it). dev: the signed departure (NaN where not usable)."""
    n = values.size
    med = _detrended_median(values, usable, k)
    absdev = np.empty(n)
    m = 0
    for j in range(n):
        dev[j] = np.nan
        if usable[j] and med[j] == med[j]:
            dev[j] = values[j] - med[j]
            absdev[m] = abs(dev[j])
            m += 1
    thr = 0.4
    if m > 4:
        scale = 1.4826 * np.median(absdev[:m])
        thr = min(max(4.0 * scale, 0.2), MAX_EDGE_DEV_PX)
    for j in range(n):
        inlier[j] = dev[j] == dev[j] and abs(dev[j]) <= thr


@numba.njit(cache=True, error_model="numpy")
def _edge_line_fit(
    values: np.ndarray,
    inlier: np.ndarray,
    k: int,
    fit: np.ndarray,
    slope: np.ndarray,
    support: np.ndarray,
) -> None:
    """One edge's rows along the columns, fitted robustly: per column a quadratic in the
    column, least squares over the inliers within k with tricube weights (the edge is
    smooth over a rod's width: a rod bends over centimetres). support: 2 where inliers
    lie on both sides (or the column is one), 1 on one side only, 0 none."""
    n = values.size
    tricube = np.empty(2 * k + 1)
    for m in range(-k, k + 1):
        q = abs(m) / (k + 1)
        tricube[m + k] = (1.0 - q * q * q) ** 3
    for j in range(n):
        fit[j] = np.nan
        slope[j] = np.nan
        support[j] = 0
        s0 = s1 = s2 = s3 = s4 = 0.0
        t0 = t1 = t2 = 0.0
        left = right = False
        cnt = 0
        for i in range(max(j - k, 0), min(j + k + 1, n)):
            if not inlier[i]:
                continue
            d = float(i - j)
            w = tricube[i - j + k]
            s0 += w
            s1 += w * d
            s2 += w * d * d
            s3 += w * d * d * d
            s4 += w * d * d * d * d
            v = values[i]
            t0 += w * v
            t1 += w * v * d
            t2 += w * v * d * d
            cnt += 1
            if i < j:
                left = True
            elif i > j:
                right = True
        if cnt < 3:
            continue
        support[j] = 2 if (inlier[j] or (left and right)) else 1
        # Quadratic if it is well determined, else a line.
        det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2)
        if cnt >= 5 and (inlier[j] or (left and right)) and abs(det) > 1e-9 * s0 * s2 * s4:
            a0 = (
                t0 * (s2 * s4 - s3 * s3) - s1 * (t1 * s4 - s3 * t2) + s2 * (t1 * s3 - s2 * t2)
            ) / det
            a1 = (
                s0 * (t1 * s4 - t2 * s3) - t0 * (s1 * s4 - s3 * s2) + s2 * (s1 * t2 - t1 * s2)
            ) / det
            fit[j] = a0
            slope[j] = a1
        else:
            den = s0 * s2 - s1 * s1
            if abs(den) < 1e-12:
                fit[j] = t0 / s0
                slope[j] = 0.0
            else:
                a1 = (s0 * t1 - s1 * t0) / den
                fit[j] = (t0 - a1 * s1) / s0
                slope[j] = a1


@numba.njit(cache=True, error_model="numpy")
def _centre_kernel(
    top: np.ndarray,
    bottom: np.ndarray,
    step_top: np.ndarray,
    step_bottom: np.ndarray,
    doubt: np.ndarray,
    status: np.ndarray,
    axis: np.ndarray,
    wall_top: np.ndarray,
    wall_bottom: np.ndarray,
    h_tab_px: np.ndarray,
    w_tab: np.ndarray,
    margin: float,
    k: int,
    centre: np.ndarray,
    width: np.ndarray,
) -> None:
    """The rules of `_centres`, column by column (status updated in place)."""
    n = top.size
    ok = status == 0
    use_t = np.zeros(n, dtype=np.bool_)
    stretch0 = np.ones(n)
    use_b = np.zeros(n, dtype=np.bool_)
    hw_model = np.full(n, np.nan)
    wall_t = np.zeros(n, dtype=np.bool_)
    wall_b = np.zeros(n, dtype=np.bool_)
    for j in range(n):
        if not ok[j]:
            continue
        # Slope of the rod in the image from the neighbours' edges (the gentler of the
        # two: chalk may spoil one); the fitted slope replaces it below.
        a = j - 1 if j > 0 and ok[j - 1] else j
        b = j + 1 if j < n - 1 and ok[j + 1] else j
        sl = 0.0
        if b > a:
            s_top = (top[b] - top[a]) / (b - a)
            s_bot = (bottom[b] - bottom[a]) / (b - a)
            sl = s_top if abs(s_top) < abs(s_bot) else s_bot
        stretch = math.sqrt(1.0 + sl * sl)
        stretch0[j] = stretch
        weak_top = not (step_top[j] >= 0.7 * step_bottom[j])
        weak_bottom = not (step_bottom[j] >= 0.7 * step_top[j])
        c = 0.5 * (top[j] + bottom[j])
        hw = 0.0
        near_top = near_bottom = False
        for _ in range(2):
            f = (axis[j] - c - h_tab_px[0]) / (h_tab_px[1] - h_tab_px[0])
            f = min(max(f, 0.0), w_tab.size - 1.001)
            i0 = int(f)
            hw = (w_tab[i0] + (f - i0) * (w_tab[i0 + 1] - w_tab[i0])) * stretch
            # At a wall the outer edge is used only if it is as strong as the inner one.
            near_bottom = (top[j] + 2 * hw > wall_bottom[j] - margin) and weak_bottom
            near_top = (bottom[j] - 2 * hw < wall_top[j] + margin) and weak_top
            if near_bottom and not near_top:
                c = top[j] + hw
            elif near_top and not near_bottom:
                c = bottom[j] - hw
        hw_model[j] = hw
        wall_t[j] = near_top
        wall_b[j] = near_bottom
        use_t[j] = not near_top and (doubt[j] & 1) == 0
        use_b[j] = not near_bottom and (doubt[j] & 2) == 0
    t_in = np.empty(n, dtype=np.bool_)
    t_dev = np.empty(n)
    b_in = np.empty(n, dtype=np.bool_)
    b_dev = np.empty(n)
    _edge_inliers(top, use_t, k, t_in, t_dev)
    _edge_inliers(bottom, use_b, k, b_in, b_dev)
    # Each edge's step against its typical step in this frame: chalk on the rod at an
    # edge lightens the rod there, and moves that edge inwards.
    st_t = np.median(step_top[ok]) if ok.any() else 1.0
    st_b = np.median(step_bottom[ok]) if ok.any() else 1.0
    rt = step_top / max(st_t, 1e-6)
    rb = step_bottom / max(st_b, 1e-6)
    for j in range(n):
        if t_in[j] and b_in[j]:
            if rt[j] < WEAK_STEP and rb[j] > 1.2 * rt[j]:
                t_in[j] = False
            elif rb[j] < WEAK_STEP and rt[j] > 1.2 * rb[j]:
                b_in[j] = False
    # Both edges inliers but the silhouette's width off its neighbours': the edge with
    # the weaker step is the corrupted one.
    w_raw = bottom - top
    both = t_in & b_in
    w_med = _detrended_median(w_raw, both, k)
    for j in range(n):
        if both[j] and w_med[j] == w_med[j] and abs(w_raw[j] - w_med[j]) > WIDTH_TOL_PX:
            if rt[j] < rb[j]:
                t_in[j] = False
            else:
                b_in[j] = False
    t_fit = np.empty(n)
    t_slope = np.empty(n)
    t_sup = np.empty(n, dtype=np.int64)
    b_fit = np.empty(n)
    b_slope = np.empty(n)
    b_sup = np.empty(n, dtype=np.int64)
    _edge_line_fit(top, t_in, k, t_fit, t_slope, t_sup)
    _edge_line_fit(bottom, b_in, k, b_fit, b_slope, b_sup)
    # The rod's width where both edges are inliers, smoothed the same way.
    both = t_in & b_in
    w_fit = np.empty(n)
    w_slope = np.empty(n)
    w_sup = np.empty(n, dtype=np.int64)
    _edge_line_fit(w_raw, both, k, w_fit, w_slope, w_sup)
    for j in range(n):
        centre[j] = np.nan
        width[j] = np.nan
        if not ok[j]:
            continue
        have_t = t_sup[j] == 2
        have_b = b_sup[j] == 2
        if (wall_t[j] or wall_b[j]) and w_sup[j] >= 1:
            # At a wall: the width of the nearest clean columns (the model below is that
            # of a straight rod along the wall, not of one crossing in depth), else...
            w = w_fit[j]
        elif wall_t[j] or wall_b[j]:
            # ...the model's width, stretched by the inner edge's fitted slope.
            sl = t_slope[j] if wall_b[j] else b_slope[j]
            sl = sl if sl == sl else 0.0
            w = 2.0 * hw_model[j] / stretch0[j] * math.sqrt(1.0 + sl * sl)
        elif w_sup[j] >= 1:
            w = w_fit[j]
        else:
            w = 2.0 * hw_model[j]
        if have_t and have_b and not (wall_t[j] or wall_b[j]):
            centre[j] = 0.5 * (t_fit[j] + b_fit[j])
            width[j] = b_fit[j] - t_fit[j]
        elif have_t and not wall_t[j]:
            centre[j] = t_fit[j] + 0.5 * w
            width[j] = w
        elif have_b and not wall_b[j]:
            centre[j] = b_fit[j] - 0.5 * w
            width[j] = w
        else:
            status[j] = 5


def _centres(
    top: np.ndarray,
    bottom: np.ndarray,
    steps: np.ndarray,
    doubt: np.ndarray,
    status: np.ndarray,
    bg: Background,
    cam: CameraModel,
    rod_diameter_m: float | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre rows (crop rows), widths and statuses from the two edges per column.

    * An edge within `reach_px` + 1.5 px of its wall (the rod resting on the bottom or
      touching the top) whose step is under 70 % of the other edge's is not used:
      there the back-light through the far wall can be as dark as a front-lit rod.
      The centre is the inner edge plus the silhouette's half-width
      (`half_width_table`, times sqrt(1 + slope^2) with the inner edge's fitted slope).
    * An edge next to unusable pixels (a saturated stripe), one off the detrended
      median of its neighbours (`_edge_inliers`), one whose step is under
      `WEAK_STEP` of the frame's typical step while the other's is not, or the
      weaker one of a pair whose width leaves the neighbours' by `WIDTH_TOL_PX`
      (chalk or dust on it) is left out.
    * Each edge is the local quadratic fit over its inliers (`_edge_line_fit`);
      the centre is the middle of the two, or one plus half the neighbours' width;
      a column without a usable edge on either side is "truncated".
    """
    ok = status == OK
    if rod_diameter_m is None:
        status = np.where(ok & (doubt != 0), TRUNCATED, status).astype(np.uint8)
        return 0.5 * (top + bottom), bottom - top, status
    h_tab, w_tab = half_width_table(cam, rod_diameter_m)
    centre = np.empty(top.size)
    width = np.empty(top.size)
    status = status.copy()
    _centre_kernel(
        top,
        bottom,
        steps[0],
        steps[1],
        doubt.copy(),
        status,
        bg.axis_row_px - bg.row0,
        bg.wall_top_px,
        bg.wall_bottom_px,
        h_tab / cam.pixel_size_m,
        w_tab,
        bg.reach_px + 1.5,
        NEIGHBOURS,
        centre,
        width,
    )
    return centre, width, status


def track_frame(
    image: np.ndarray,
    background: Background | np.ndarray,
    cam: CameraModel,
    *,
    rod_diameter_m: float | None = None,
    min_contrast: float = 0.08,
    width_range: tuple[float, float] = (0.7, 1.6),
) -> TrackedProfile:
    """The rod's centre row and width per column of one grey frame.

    Per column (numba kernel): the absorption A = (background - image) over the
    empty pipe (pixel by pixel where its optics were fitted: the glass's own
    darkening, dust on the glass and uneven light divide out; else over a smooth
    back-light; saturated pixels are bridged and flagged); smoothed by [1, 2, 1];
    the rod is the strongest pair of a rising and a falling edge of A a plausible
    width apart; each edge lies where A crosses the half level of the plateaus
    `reach_px` outside and inside it. Along the columns, spoilt edges are left out
    and each edge is fitted robustly over its neighbours (`_centres`).

    `background` is a prepared `Background` (fast) or the empty-pipe image (H, W).
    With `rod_diameter_m`, widths outside `width_range` times the rod's width in
    pixels are implausible (the upper bound allows a rod sloping in the image);
    without it, widths from 2 px to 90 % of the pipe are accepted. Columns whose
    peak absorption is below `min_contrast` see no rod.
    """
    bg = background if isinstance(background, Background) else prepare_background(background, cam)
    img = np.asarray(image)
    if img.shape != (cam.height_px, cam.width_px):
        raise AnalysisError(
            f"frame has shape {img.shape}: the camera needs ({cam.height_px}, {cam.width_px})"
        )
    crop = img[bg.row0 : bg.row0 + bg.inverse.shape[0]]
    if rod_diameter_m is not None:
        nominal_px = rod_diameter_m / cam.pixel_size_m
        min_w, max_w = width_range[0] * nominal_px, width_range[1] * nominal_px
    else:
        nominal_px = float("nan")
        min_w, max_w = 2.0, 0.9 * cam.pipe_inner_diameter_m / cam.pixel_size_m
    n = cam.width_px
    top = np.empty(n)
    bottom = np.empty(n)
    contrast = np.empty(n)
    doubt = np.empty(n, dtype=np.uint8)
    status = np.empty(n, dtype=np.uint8)
    steps = np.full((2, n), np.nan)
    _track_columns(
        np.ascontiguousarray(crop.T, dtype=np.float32),
        bg.mean_cols,
        bg.inverse_cols,
        bg.band_lo,
        bg.band_hi,
        bg.in_field,
        bg.reach_px,
        bg.edge_sigma_px,
        min_contrast,
        min_w,
        max_w,
        top,
        bottom,
        contrast,
        steps[0],
        steps[1],
        doubt,
        status,
    )
    centre, width, status = _centres(top, bottom, steps, doubt, status, bg, cam, rod_diameter_m)
    bad = (status == OK) & ((width < min_w) | (width > max_w))
    status = np.where(bad, BAD_WIDTH, status).astype(np.uint8)
    centre = np.where(status == OK, centre + bg.row0, np.nan)
    return TrackedProfile(
        view=cam.view,
        centre_row_px=centre,
        width_px=np.where(np.isin(status, (OK, BAD_WIDTH, AMBIGUOUS)), width, np.nan),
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
        min_contrast: float = 0.08,
    ) -> None:
        self.calibration = calibration
        self.camera = calibration.camera
        fitted = calibration.wall_fit.get("blur_px") if calibration.wall_fit else None
        blur = float(fitted) if fitted is not None else 1.0
        self.background = prepare_background(
            background, self.camera, blur_px=blur, per_pixel=calibration.walls == "optics"
        )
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
        min_contrast: float = 0.08,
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
