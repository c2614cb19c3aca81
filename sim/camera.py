"""The camera model shared by the rig's camera emulator and the analysis's tracker,
and the renderer that draws the rod in the glass pipe as that camera sees it.

Geometry (the common coordinates: x along the pipe from the injector, z up, y
lateral, origin on the pipe axis at the injector):

* ``view="side"`` looks horizontally along +y: image columns follow x, rows
  follow z (up in the image). ``view="top"`` looks down along -z: columns follow
  x, rows follow y (up in the image).
* The projection is orthographic (a telecentric lens): column
  ``u = (x - field_start_m) / s - 0.5`` with ``s = field_length_m / width_px``
  the pixel size on the object, so pixel 0 spans ``[field_start_m, field_start_m + s]``.
  Row ``v = axis_row_px + tan(tilt_rad) (u - u_c) - h / s`` where ``h`` is the
  apparent height of the point above the pipe axis (a small tilt of the camera is
  modelled as a shear of the rows, valid for tilts of a few degrees).
* Refraction (optional): a ray parallel to the viewing direction at apparent
  height ``h`` crosses the glass wall (inner radius R_i, outer R_o, index n) in
  the pipe's cross-section plane. By Bouguer's invariant ``n r sin(phi) = h`` it
  leaves the wall into the pipe's air as a straight line at distance ``|h|``
  from the axis, turned by

      alpha(h) = [asin(h/R_i) - asin(h/(n R_i))] - [asin(h/R_o) - asin(h/(n R_o))]

  (the second bracket bends the ray towards the axis at the outer surface, the
  first away from it at the inner surface). A point at height ``p`` and depth
  ``q`` (distance along the viewing direction, from the axis) is seen at the ``h``
  whose line passes through it: ``p cos(alpha) - q sin(alpha) = h``. Rays with
  ``R_i < |h| < R_o`` are totally reflected at the inner surface: the interior is
  seen exactly over ``|h| < R_i``, with and without refraction, so the apparent
  inner walls measure the pipe's inner diameter. ``alpha`` is odd in ``h``, so the
  map is mirror-symmetric about the horizontal plane through the axis: a rod
  touching the top appears exactly at the mirror image of a rod resting on the
  bottom (the calibration-free onset test of ``analysis.onset``).

The renderer draws, for a centreline ``(3, k)``: uneven back-lighting, the pipe
(interior, glass bands, darker outer edges), the injector face (x < 0, dark: the
reference mark for the x calibration), the rod's silhouette (a chain of
antialiased capsules between the projected tangent edges of each node), Gaussian
blur and Gaussian read noise, as 8-bit grey. `encode_jpeg` / `decode_jpeg` wrap
OpenCV's codec.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numba
import numpy as np

from sim.errors import ConfigError, RecordingError
from sim.model import Case

VIEWS = ("side", "top")

DEFAULT_WALL_THICKNESS_M = 1.5e-3
"""Wall of the rig's borosilicate pipes (an assumption: the paper does not give it)."""

BOROSILICATE_INDEX = 1.47


def _check(name: str, value: float, lo: float, hi: float = math.inf, lo_open: bool = True) -> None:
    bad = (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or value < lo
        or (lo_open and value == lo)
        or value > hi
    )
    if bad:
        left = "(" if lo_open else "["
        right = ")" if hi == math.inf else "]"
        raise ConfigError(f"camera.{name} = {value!r}: allowed range {left}{lo:g}, {hi:g}{right}")


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics and placement of one camera, and its pixel <-> world mapping.

    See the module docstring for the geometry. All lengths in metres, pixel
    coordinates ``(u, v)`` = (column, row) with pixel centres at integers.
    """

    view: str = "side"
    width_px: int = 1280
    height_px: int = 256
    field_start_m: float = -0.005
    """x at the left edge of the image; 5 mm of the injector face are in view."""
    field_length_m: float = 0.305
    """x span of the image's width (the 30 cm next to the injector, plus the mark)."""
    pipe_inner_diameter_m: float = 12.0e-3
    wall_thickness_m: float = DEFAULT_WALL_THICKNESS_M
    refraction: bool = True
    refractive_index: float = BOROSILICATE_INDEX
    axis_row_px: float | None = None
    """Row of the pipe axis at the centre column (default: the image's middle)."""
    tilt_rad: float = 0.0
    """Slope of the axis in the image (rows per column = tan(tilt_rad))."""

    def __post_init__(self) -> None:
        if self.view not in VIEWS:
            raise ConfigError(f"camera.view = {self.view!r}: allowed values 'side', 'top'")
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 8 <= value <= 16384:
                raise ConfigError(f"camera.{name} = {value!r}: allowed range [8, 16384] (integer)")
        _check("field_start_m", self.field_start_m, -math.inf, lo_open=False)
        _check("field_length_m", self.field_length_m, 0.0)
        _check("pipe_inner_diameter_m", self.pipe_inner_diameter_m, 0.0)
        _check("wall_thickness_m", self.wall_thickness_m, 0.0)
        _check("refractive_index", self.refractive_index, 1.0, 4.0, lo_open=False)
        _check("tilt_rad", self.tilt_rad, -0.2, 0.2, lo_open=False)
        if self.axis_row_px is not None:
            _check("axis_row_px", self.axis_row_px, -0.5, self.height_px - 0.5, lo_open=False)
        if not isinstance(self.refraction, bool):
            raise ConfigError(f"camera.refraction = {self.refraction!r}: must be a bool")
        if self.outer_radius_m / self.pixel_size_m > self.height_px / 2:
            raise ConfigError(
                f"camera.pipe_inner_diameter_m = {self.pipe_inner_diameter_m!r}: the pipe "
                f"({2 * self.outer_radius_m / self.pixel_size_m:.0f} px) must fit the image's "
                f"height_px = {self.height_px}"
            )

    @classmethod
    def for_case(cls, case: Case, **overrides: Any) -> CameraModel:
        """The default camera looking at `case`'s pipe."""
        return cls(pipe_inner_diameter_m=case.pipe.inner_diameter_m, **overrides)

    # -- derived ------------------------------------------------------------------
    @property
    def pixel_size_m(self) -> float:
        """s: object-side size of one (square) pixel."""
        return self.field_length_m / self.width_px

    @property
    def inner_radius_m(self) -> float:
        return self.pipe_inner_diameter_m / 2

    @property
    def outer_radius_m(self) -> float:
        return self.pipe_inner_diameter_m / 2 + self.wall_thickness_m

    @property
    def axis_row(self) -> float:
        """The axis row at the centre column (resolved default)."""
        return (self.height_px - 1) / 2 if self.axis_row_px is None else self.axis_row_px

    @property
    def centre_column(self) -> float:
        return (self.width_px - 1) / 2

    def axis_rows(self, u: np.ndarray | float) -> np.ndarray:
        """Row of the pipe axis at column(s) `u` (tilt included)."""
        return self.axis_row + math.tan(self.tilt_rad) * (np.asarray(u, float) - self.centre_column)

    # -- refraction (module docstring) ---------------------------------------------
    def deflection_rad(self, h_m: np.ndarray) -> np.ndarray:
        """alpha(h): the turn of the ray of apparent height h inside the pipe."""
        h = np.asarray(h_m, float)
        if not self.refraction:
            return np.zeros_like(h)
        n, ri, ro = self.refractive_index, self.inner_radius_m, self.outer_radius_m
        return (np.arcsin(h / ri) - np.arcsin(h / (n * ri))) - (
            np.arcsin(h / ro) - np.arcsin(h / (n * ro))
        )

    def _deflection_slope(self, h: np.ndarray) -> np.ndarray:
        n, ri, ro = self.refractive_index, self.inner_radius_m, self.outer_radius_m

        def d_asin(c: float) -> np.ndarray:
            return 1.0 / np.sqrt(np.maximum(c * c - h * h, 1e-300))

        return d_asin(ri) - d_asin(n * ri) - d_asin(ro) + d_asin(n * ro)

    def apparent_height(self, p_m: np.ndarray, q_m: np.ndarray) -> np.ndarray:
        """h seen for a point at height p (above the axis, across the view) and depth q.

        Points must lie inside the pipe (p^2 + q^2 < R_i^2); points outside are
        clipped to the apparent interior.
        """
        p = np.asarray(p_m, float)
        q = np.asarray(q_m, float)
        if not self.refraction:
            return p.copy()
        return _tangent_height(self, p, q, 0.0)

    def height_from_apparent(
        self, h_m: np.ndarray, depth_m: np.ndarray | float = 0.0
    ) -> np.ndarray:
        """Inverse of `apparent_height`: the height p on the ray h at depth q."""
        h = np.asarray(h_m, float)
        if not self.refraction:
            return h.copy()
        a = self.deflection_rad(np.clip(h, -self.inner_radius_m, self.inner_radius_m))
        return (h + np.asarray(depth_m, float) * np.sin(a)) / np.cos(a)

    def _height_depth(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p, q): height across the view and depth along it, from (3, n) points."""
        if self.view == "side":  # camera at -y looking +y: p = z, q = y
            return points_m[2], points_m[1]
        return points_m[1], -points_m[2]  # camera at +z looking -z: p = y, q = -z

    # -- pixel <-> world -------------------------------------------------------------
    def x_to_column(self, x_m: np.ndarray | float) -> np.ndarray:
        return (np.asarray(x_m, float) - self.field_start_m) / self.pixel_size_m - 0.5

    def column_to_x(self, u: np.ndarray | float) -> np.ndarray:
        """x of column(s) u (pixel centres at integer u)."""
        return self.field_start_m + (np.asarray(u, float) + 0.5) * self.pixel_size_m

    def height_to_row(self, h_m: np.ndarray | float, u: np.ndarray | float) -> np.ndarray:
        """Row of apparent height h at column u."""
        return self.axis_rows(u) - np.asarray(h_m, float) / self.pixel_size_m

    def row_to_apparent(
        self, v: np.ndarray | float, u: np.ndarray | float | None = None
    ) -> np.ndarray:
        """Apparent height h (refraction not undone) of row v at column u."""
        uu = self.centre_column if u is None else u
        return (self.axis_rows(uu) - np.asarray(v, float)) * self.pixel_size_m

    def row_to_height(
        self,
        v: np.ndarray | float,
        u: np.ndarray | float | None = None,
        depth_m: np.ndarray | float = 0.0,
    ) -> np.ndarray:
        """z (side view) or y (top view) of row v at column u, for a point at the given
        depth along the view (default 0: the plane through the axis)."""
        return self.height_from_apparent(self.row_to_apparent(v, u), depth_m)

    def world_to_pixel(self, points_m: np.ndarray) -> np.ndarray:
        """(3, n) world points -> (2, n) float pixel coordinates (u column, v row)."""
        pts = _as_points(points_m)
        p, q = self._height_depth(pts)
        u = self.x_to_column(pts[0])
        return np.stack([u, self.height_to_row(self.apparent_height(p, q), u)])

    def project_tube(
        self, centreline_m: np.ndarray, radius_m: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A tube's silhouette per node: (u, v of the silhouette's middle, half-width), px.

        The silhouette edges are the rays tangent to the tube's cross-section,
        ``p cos(alpha) - q sin(alpha) - h = +-r`` (exact for a tube along x).
        """
        pts = _as_points(centreline_m)
        p, q = self._height_depth(pts)
        if self.refraction:
            # The point lies +r above its lower tangent ray and -r below its upper one.
            lo = _tangent_height(self, p, q, radius_m)
            hi = _tangent_height(self, p, q, -radius_m)
        else:
            hi, lo = p + radius_m, p - radius_m
        u = self.x_to_column(pts[0])
        s = self.pixel_size_m
        return u, self.height_to_row(0.5 * (hi + lo), u), 0.5 * (hi - lo) / s

    def silhouette_to_height(
        self, h_mid_m: np.ndarray, radius_m: float, depth_m: np.ndarray | float = 0.0
    ) -> np.ndarray:
        """Inverse of `project_tube`'s middle: the height p of a tube's axis, at the
        given depth, whose silhouette middle appears at apparent height h_mid."""
        h_mid = np.asarray(h_mid_m, float)
        if not self.refraction:
            return h_mid.copy()
        q = np.broadcast_to(np.asarray(depth_m, float), h_mid.shape)
        # The tube's axis stays inside the pipe by its radius: |(p, q)| <= R_i - r.
        lim = np.sqrt(np.maximum((self.inner_radius_m - radius_m) ** 2 - q * q, 0.0)) * (1 - 1e-9)

        def middle(p: np.ndarray) -> np.ndarray:
            return 0.5 * (
                _tangent_height(self, p, q, radius_m) + _tangent_height(self, p, q, -radius_m)
            )

        p = np.clip(h_mid, -lim, lim)
        delta = 1e-7 * self.inner_radius_m
        for _ in range(20):
            g = middle(p) - h_mid
            slope = (middle(p + delta) - middle(p - delta)) / (2 * delta)
            step = g / slope
            p = np.clip(p - step, -lim, lim)
            if np.all(np.abs(step) < 1e-12):
                break
        return p

    # -- serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CameraModel:
        known = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in known:
                raise ConfigError(
                    f"camera.{key}: unknown key (allowed: {', '.join(sorted(known))})"
                )
        return cls(**data)

    def to_metadata(self) -> dict[str, str]:
        """The recording's "camera" metadata record (every value a string)."""
        return {k: ("" if v is None else repr(v)) for k, v in self.to_dict().items()}

    @classmethod
    def from_metadata(cls, record: dict[str, str]) -> CameraModel:
        """Inverse of `to_metadata`; unknown keys (e.g. a driver's own) are ignored."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name not in record:
                continue
            text = record[f.name]
            try:
                if f.name == "view":
                    out[f.name] = text.strip("'\"")
                elif f.name == "refraction":
                    out[f.name] = text.strip().lower() in ("true", "1")
                elif f.name in ("width_px", "height_px"):
                    out[f.name] = int(text)
                elif text == "" or text == "None":
                    out[f.name] = None
                else:
                    out[f.name] = float(text)
            except ValueError:
                raise ConfigError(f"camera.{f.name} = {text!r}: not a number") from None
        return cls(**out)


def _tangent_height(cam: CameraModel, p: np.ndarray, q: np.ndarray, offset_m: float) -> np.ndarray:
    """The ray h that passes `offset_m` below the point (p, q) (0: through it).

    Solves p cos(alpha(h)) - q sin(alpha(h)) - h = offset by Newton's method; alpha
    is small, so h = p - offset is an excellent start.
    """
    lim = cam.inner_radius_m * (1 - 1e-9)
    h = np.clip(p - offset_m, -lim, lim)
    for _ in range(30):
        a = cam.deflection_rad(h)
        g = p * np.cos(a) - q * np.sin(a) - h - offset_m
        dg = (-p * np.sin(a) - q * np.cos(a)) * cam._deflection_slope(h) - 1.0
        step = g / dg
        h = np.clip(h - step, -lim, lim)
        if np.all(np.abs(step) < 1e-13):
            break
    return h


def _as_points(points_m: np.ndarray) -> np.ndarray:
    pts = np.asarray(points_m, dtype=float)
    if pts.ndim != 2 or pts.shape[0] != 3:
        raise ConfigError(f"points_m has shape {pts.shape}: allowed shape (3, n)")
    return pts


# ---------------------------------------------------------------------------------------
# Renderer
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Lighting:
    """The static look of the scene (transmissions relative to the back-light)."""

    level_dn: float = 205.0
    """Back-light seen through the empty pipe at the image centre, grey levels."""
    gradient: float = 0.15
    """Relative change of the back-light from the left to the right edge."""
    vignetting: float = 0.2
    """Relative fall-off of the back-light at the image corners."""
    rod_opacity: float = 0.85
    glass_transmission: float = 0.5
    wall_edge_transmission: float = 0.3
    wall_edge_width_m: float = 0.3e-3
    board_transmission: float = 0.85
    injector_transmission: float = 0.1

    def __post_init__(self) -> None:
        _check("lighting.level_dn", self.level_dn, 0.0, 255.0)
        for name in ("gradient", "vignetting"):
            _check(f"lighting.{name}", getattr(self, name), 0.0, 0.9, lo_open=False)
        for name in (
            "rod_opacity",
            "glass_transmission",
            "wall_edge_transmission",
            "board_transmission",
            "injector_transmission",
        ):
            _check(f"lighting.{name}", getattr(self, name), 0.0, 1.0, lo_open=False)
        _check("lighting.wall_edge_width_m", self.wall_edge_width_m, 0.0, lo_open=False)


@functools.lru_cache(maxsize=16)
def static_scene(cam: CameraModel, lighting: Lighting = Lighting()) -> np.ndarray:
    """The empty pipe, noise- and blur-free: float32 (H, W) grey levels.

    Each pixel is the exact box average of the piecewise-constant transmission
    over the apparent heights its row spans, times the back-light.
    """
    s = cam.pixel_size_m
    u = np.arange(cam.width_px, dtype=float)
    v = np.arange(cam.height_px, dtype=float)[:, None]
    h_top = (cam.axis_rows(u)[None, :] - (v - 0.5)) * s  # apparent heights at pixel edges
    h_bot = h_top - s
    ri, ro = cam.inner_radius_m, cam.outer_radius_m
    edge = min(lighting.wall_edge_width_m, ro - ri)
    knots = np.array([0.0, ri, ro - edge, ro, ro + 10.0])
    values = np.array(
        [1.0, lighting.glass_transmission, lighting.wall_edge_transmission]
        + [lighting.board_transmission]
    )
    cumulative = np.concatenate([[0.0], np.cumsum(values * np.diff(knots))])

    def integral(h: np.ndarray) -> np.ndarray:  # odd antiderivative of T(|h|)
        return np.sign(h) * np.interp(np.abs(h), knots, cumulative)

    transmission = (integral(h_top) - integral(h_bot)) / s
    # Injector face: x < 0, box-averaged over each column's x span.
    x_left = cam.column_to_x(u - 0.5)
    covered = np.clip(-x_left / s, 0.0, 1.0)
    transmission *= 1.0 - (1.0 - lighting.injector_transmission) * covered[None, :]
    return (backlight(cam, lighting) * transmission).astype(np.float32)


def backlight(cam: CameraModel, lighting: Lighting = Lighting()) -> np.ndarray:
    """The smooth, uneven illumination (H, W), grey levels."""
    uu = np.linspace(-1.0, 1.0, cam.width_px)[None, :]
    vv = np.linspace(-1.0, 1.0, cam.height_px)[:, None]
    radial = (uu**2 + vv**2) / 2
    return lighting.level_dn * (1 + lighting.gradient * uu / 2) * (1 - lighting.vignetting * radial)


@numba.njit(cache=True)
def _rasterise_capsules(
    u: np.ndarray, v: np.ndarray, r: np.ndarray, draw: np.ndarray, out: np.ndarray
) -> None:
    """Union (max) of antialiased capsules between consecutive nodes i, i+1 with draw[i].

    Coverage = clip(radius - distance + 1/2, 0, 1): the box-filtered half-plane.
    """
    height, width = out.shape
    for i in range(u.size - 1):
        if not draw[i]:
            continue
        ua, va, ra = u[i], v[i], r[i]
        ub, vb, rb = u[i + 1], v[i + 1], r[i + 1]
        reach = max(ra, rb) + 1.0
        c0 = max(int(math.floor(min(ua, ub) - reach)), 0)
        c1 = min(int(math.ceil(max(ua, ub) + reach)), width - 1)
        r0 = max(int(math.floor(min(va, vb) - reach)), 0)
        r1 = min(int(math.ceil(max(va, vb) + reach)), height - 1)
        du, dv = ub - ua, vb - va
        length2 = du * du + dv * dv
        for row in range(r0, r1 + 1):
            for col in range(c0, c1 + 1):
                t = 0.0
                if length2 > 0.0:
                    t = ((col - ua) * du + (row - va) * dv) / length2
                    t = min(max(t, 0.0), 1.0)
                eu = col - (ua + t * du)
                ev = row - (va + t * dv)
                c = ra + t * (rb - ra) - math.sqrt(eu * eu + ev * ev) + 0.5
                c = min(max(c, 0.0), 1.0)
                if c > out[row, col]:
                    out[row, col] = c


def rod_coverage(cam: CameraModel, centreline_m: np.ndarray, rod_diameter_m: float) -> np.ndarray:
    """Fraction of each pixel covered by the rod's silhouette, float64 (H, W).

    Nodes upstream of the injector (x <= 0) are not drawn, nor are NaN nodes.
    """
    _check("rod_diameter_m", rod_diameter_m, 0.0, cam.pipe_inner_diameter_m)
    pts = _as_points(centreline_m)
    out = np.zeros((cam.height_px, cam.width_px))
    if pts.shape[1] < 2:
        return out
    finite = np.all(np.isfinite(pts), axis=0)
    safe = np.where(finite, pts, 0.0)
    u, v, r = cam.project_tube(safe, rod_diameter_m / 2)
    inside = pts[0] > 0
    draw = finite[:-1] & finite[1:] & (inside[:-1] | inside[1:])
    _rasterise_capsules(u, v, r, draw, out)
    return out


def render_frame(
    cam: CameraModel,
    centreline_m: np.ndarray | None,
    rod_diameter_m: float,
    rng: np.random.Generator,
    *,
    blur_px: float = 1.0,
    noise: float = 2.0,
    lighting: Lighting = Lighting(),
) -> np.ndarray:
    """One camera frame, uint8 (H, W): the rod (None: the empty pipe) in the pipe.

    `blur_px` is the Gaussian blur's sigma (0: none), `noise` the Gaussian read
    noise's sigma in grey levels (0: none).
    """
    _check("blur_px", blur_px, 0.0, 20.0, lo_open=False)
    _check("noise", noise, 0.0, 100.0, lo_open=False)
    scene = static_scene(cam, lighting)
    if centreline_m is not None:
        cover = rod_coverage(cam, centreline_m, rod_diameter_m)
        scene = scene * (1.0 - lighting.rod_opacity * cover).astype(np.float32)
    if blur_px > 0:
        scene = cv2.GaussianBlur(scene, (0, 0), sigmaX=blur_px, borderType=cv2.BORDER_REFLECT)
    if noise > 0:
        scene = scene + rng.standard_normal(scene.shape, dtype=np.float32) * np.float32(noise)
    return np.clip(np.rint(scene), 0, 255).astype(np.uint8)


def render_background(
    cam: CameraModel,
    rng: np.random.Generator,
    *,
    blur_px: float = 1.0,
    noise: float = 2.0,
    lighting: Lighting = Lighting(),
) -> np.ndarray:
    """A frame of the empty pipe (for the tracker's background)."""
    return render_frame(cam, None, 0.0, rng, blur_px=blur_px, noise=noise, lighting=lighting)


def encode_jpeg(image: np.ndarray, quality: int = 90) -> bytes:
    """JPEG bytes of a grey uint8 image (OpenCV's encoder)."""
    if image.dtype != np.uint8 or image.ndim != 2:
        raise ConfigError(
            f"image has dtype {image.dtype} and shape {image.shape}: need uint8 (H, W)"
        )
    if not 1 <= quality <= 100:
        raise ConfigError(f"quality = {quality!r}: allowed range [1, 100]")
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ConfigError("image could not be JPEG-encoded")
    return buf.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray:
    """Grey uint8 (H, W) image from JPEG bytes; RecordingError if they are not a JPEG."""
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise RecordingError(f"frame of {len(data)} bytes is not a decodable JPEG image")
    return img
