"""The physically based picture of `sim.optics`, fast enough for the live twin (59.94 fps).

`sim.optics.render` traces every ray through the glass (0.2-0.5 s per 1280x256
frame), too slow for a camera that must deliver a frame every 16.7 ms. Almost all
of that work is the same in every frame: the empty pipe, its Fresnel darkening,
the dust on the glass, the stripe, the back-light's gradient and the vignetting do
not move. What moves is the rod, and in one column (one plane x = const) its
picture depends only on where its cross-section lies, (p, q) = (height across the
view, depth along it). So `GlassRenderer`:

* renders the empty pipe once with `sim.optics.radiance` (with and without the
  dust on each wall, with and without the light's gradient, stripe and vignetting:
  the static maps of the picture, exactly as `sim.optics` draws them);
* renders once, with the same ray tracer, a table of the column profile of a rod
  lying along x at every (p, q) of a grid over the disk the rod's axis can reach
  (rings 1 mm apart from the axis to the wall, 1/2 px apart along each ring;
  each profile traced at 4 sub-rows per pixel):
  Fresnel losses, the rod's shading, its translucency, the far wall's Fresnel
  and the diffuser, as `sim.optics` computes them; separately for the rod's front
  light, the light it transmits and its silhouette, so that dust on the near glass
  dims all of it and dust on the far glass only what comes through or past the rod;
* per frame: the rod's (p, q) at each column's x (the first crossing of the
  centreline), the profiles interpolated bilinearly from the table, composed with
  the static maps; then `sim.optics`'s camera: motion blur (a box along x over the
  exposure's travel), defocus (pillbox), lens blur, roll (the picture rotated about
  the pipe axis at the centre column), read and shot noise, 8-bit saturation.

What it approximates, against `sim.optics.render`: the rod's own slope in each
column (the table's rod lies along x; a rod sloping by s = dp/dx in the view cuts the
column's plane in an ellipse sqrt(1 + s^2) as tall, so its layer is stretched by that
about its middle, and shaded as a level rod). What it leaves out: chalk on the
rod (a texture moving with the rod's material: not drawn), a rod crossing one
column twice (the first crossing along the rod is drawn), the tip's end cap.
`tests/test_optics_table.py` compares it with `sim.optics.render` on the same rods.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numba
import numpy as np

from sim import optics as O
from sim.camera import CameraModel, _as_points

Q_STEP_M = 1.0e-3
"""Largest step of the table's rings in radius (the picture changes slowly with the
depth; the outermost ring is the wall, where the rod mostly lies)."""
P_STEP_PX = 0.5
"""Largest step along a ring of the table, px. The table is traced before the lens, with
sharp edges: blending two profiles keeps the first moment of each edge, so the blend
of profiles half a pixel apart puts the edge where it is (the lens blur follows)."""
SUB_ROWS = 4
"""Rows traced per pixel row for the table (4 sub-rows x `TABLE_SUPERSAMPLE` rays)."""
TABLE_SUPERSAMPLE = 2
BLOCK_COLUMNS = 3
"""Columns of the table camera per (p, q) (the middle one is read)."""


@numba.njit(cache=True, nogil=True)
def _interpolate(
    table: np.ndarray,
    p: np.ndarray,
    q: np.ndarray,
    dr: float,
    d_rho: float,
    n_phi: np.ndarray,
    ring_off: np.ndarray,
    out: np.ndarray,
) -> None:
    """out[:, j]: the table's profile at (p[j], q[j]), linear in rho between its rings and
    in phi along each ring (`GlassRenderer._profiles`)."""
    n_rings = n_phi.size
    rows = table.shape[1]
    for j in range(p.size):
        rad = min(math.sqrt(p[j] * p[j] + q[j] * q[j]), dr)
        phi = math.atan2(q[j], p[j])
        if phi < 0.0:
            phi += 2.0 * math.pi
        fr = min(max(rad / d_rho, 0.0), n_rings - 1 - 1e-9)
        ir = int(fr)
        wr = fr - ir
        for r in range(rows):
            out[r, j] = 0.0
        for ring, weight in ((ir, 1.0 - wr), (ir + 1, wr)):
            n = n_phi[ring]
            fp = phi / (2.0 * math.pi) * n
            ip = min(int(fp), n - 1)
            wp = fp - ip
            a = ring_off[ring] + ip
            b = ring_off[ring] + (0 if ip + 1 >= n else ip + 1)
            wa, wb = (1.0 - wp) * weight, wp * weight
            for r in range(rows):
                out[r, j] += table[a, r] * wa + table[b, r] * wb


@numba.njit(cache=True, nogil=True)
def _stretch_kernel(layer: np.ndarray, factor: np.ndarray, out: np.ndarray) -> None:
    rows, cols = layer.shape
    for j in range(cols):
        k = factor[j]
        total = 0.0
        moment = 0.0
        for r in range(rows):
            a = abs(layer[r, j])
            total += a
            moment += a * r
        if total <= 0.0 or k <= 1.0 + 1e-9:
            for r in range(rows):
                out[r, j] = layer[r, j]
            continue
        centre = moment / total
        for r in range(rows):
            f = centre + (r - centre) / k
            if f <= 0.0 or f >= rows - 1:
                out[r, j] = 0.0
                continue
            i = int(f)
            w = f - i
            out[r, j] = layer[i, j] * (1.0 - w) + layer[i + 1, j] * w


def _stretched(layer: np.ndarray, factor: np.ndarray) -> np.ndarray:
    """Each column of a rod's layer (zero away from the rod) stretched by `factor` about
    its centroid, linearly resampled."""
    out = np.empty_like(layer)
    _stretch_kernel(np.ascontiguousarray(layer), np.ascontiguousarray(factor), out)
    return out


def _plain_scene(cam: CameraModel, optics: O.Optics) -> O.Scene:
    """A scene without dust or chalk (`sim.optics.make_scene` would allocate their maps
    over the whole field even when empty: 200 MB for the table's long camera)."""
    clean = dataclasses.replace(optics, dust_near=0.0, dust_far=0.0, chalk_coverage=0.0)
    one = np.ones((1, 1))
    geo = np.array([0.0, 1.0, 0.0, 1.0])
    return O.Scene(cam, clean, O.ray_tables(cam, clean), one, one, geo, one, geo)


def _box_x(length_px: float) -> np.ndarray:
    """A centred box of `length_px` along x (fractional ends), 1 x odd, normalised."""
    half = int(math.ceil(length_px / 2))
    j = np.arange(-half, half + 1, dtype=float)
    w = np.clip(np.minimum(j + 0.5, length_px / 2) - np.maximum(j - 0.5, -length_px / 2), 0, 1)
    return (w / w.sum()).astype(np.float32)[None, :]


def _world(view: str, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(y, z) of cross-section points (p, q)."""
    if view == "side":
        return q, p
    return p, -q


class GlassRenderer:
    """`sim.optics`'s picture of a centreline in `camera`'s view, tabulated (module
    docstring); `render(centreline, rng)` gives a uint8 (H, W) frame in a few ms."""

    def __init__(
        self,
        camera: CameraModel,
        optics: O.Optics,
        rod_diameter_m: float,
        *,
        q_step_m: float = Q_STEP_M,
        p_step_px: float = P_STEP_PX,
    ) -> None:
        cam = dataclasses.replace(camera, tilt_rad=0.0)
        self.camera, self.optics, self.d = cam, optics, float(rod_diameter_m)
        r = self.d / 2
        self.dr = cam.inner_radius_m - r
        h, w = cam.height_px, cam.width_px
        # -- the static maps (unrolled; the roll is applied to the whole picture) -------
        # (no roll, no motion: the whole picture is rotated and the rod's layer smeared
        # along x per frame)
        still = dataclasses.replace(optics, roll_deg=0.0, speed_m_s=0.0)
        flat = dataclasses.replace(
            still, backlight_dn=1.0, gradient=0.0, vignetting=0.0, specular_dn=0.0
        )
        clean = dataclasses.replace(flat, dust_near=0.0, dust_far=0.0, chalk_coverage=0.0)
        bg = O.radiance(_plain_scene(cam, clean), None, self.d)
        safe = np.where(bg > 1e-9, bg, 1.0)
        self.dust_near = np.ones((h, w))
        self.dust_far = np.ones((h, w))
        if optics.dust_near > 0 or optics.dust_far > 0:
            # Same seed, same camera: the dust maps of `make_scene` are those of the frame.
            # (the far wall's map is drawn after the near one's from one generator: it is
            # the ratio of the picture with both to the picture with the near dust alone)
            near_only = dataclasses.replace(flat, dust_far=0.0, chalk_coverage=0.0)
            both = dataclasses.replace(flat, chalk_coverage=0.0)
            near = O.radiance(O.make_scene(cam, near_only), None, self.d)
            self.dust_near = near / safe
            if optics.dust_far > 0:
                rad_both = O.radiance(O.make_scene(cam, both), None, self.d)
                self.dust_far = rad_both / np.where(near > 1e-9, near, 1.0)
        self.dust_near[bg <= 1e-9] = 1.0
        self.dust_far[bg <= 1e-9] = 1.0
        # Grey level = gain * relative radiance + offset (back-light, gradient, stripe,
        # vignetting of `sim.optics.radiance`), from the clean pipe with and without light.
        lit = still
        if optics.specular_dn > 0:
            self.offset = O.radiance(
                _plain_scene(cam, dataclasses.replace(lit, backlight_dn=0.0)), None, self.d
            )
        else:
            self.offset = np.zeros((h, w))
        if optics.gradient > 0 or optics.vignetting > 0 or optics.specular_dn > 0:
            full = O.radiance(_plain_scene(cam, lit), None, self.d)
            self.gain = np.where(bg > 1e-9, (full - self.offset) / safe, 0.0)
        else:
            self.gain = np.full((h, w), optics.backlight_dn)
        self.background = bg
        # -- the table of rod profiles ---------------------------------------------------
        self._build_table(cam, clean, q_step_m, p_step_px)
        # -- per frame: the empty picture, the camera's blur ------------------------------
        self.empty_rel = bg * self.dust_near * self.dust_far
        self._empty_dn = self._camera_blur(
            (self.gain * self.empty_rel + self.offset).astype(np.float32)
        )
        self._x_cols = cam.column_to_x(np.arange(w, dtype=float))
        self._noise = np.random.default_rng(optics.seed + 1).standard_normal(
            2 * h * w, dtype=np.float32
        )

    # -- the table ---------------------------------------------------------------------
    def _build_table(
        self, cam: CameraModel, clean: O.Optics, q_step: float, p_step_px: float
    ) -> None:
        # Rings of radius rho_i (the last on the wall, rho = dr, where the rod mostly lies:
        # exact there) and angle phi around the axis, (p, q) = rho (cos phi, sin phi).
        dr, s = self.dr, cam.pixel_size_m
        n_rho = max(int(math.ceil(dr / q_step)) + 1, 2)
        self.rho = np.linspace(0.0, dr, n_rho)
        step = p_step_px * s
        n_phi = np.maximum(np.ceil(2 * math.pi * self.rho / step).astype(np.int64), 1)
        self.n_phi = n_phi
        self.ring_off = np.concatenate([[0], np.cumsum(n_phi)[:-1]]).astype(np.int64)
        ps, qs = [], []
        for r, n in zip(self.rho, n_phi, strict=True):
            phi = 2 * math.pi * np.arange(n) / n
            ps.append(r * np.cos(phi))
            qs.append(r * np.sin(phi))
        p_all, q_all = np.concatenate(ps), np.concatenate(qs)
        # The pipe's rows (plus the blur's reach) are all a rod can change.
        half_rows = cam.outer_radius_m / s + 2
        self.r0 = max(int(math.floor(cam.axis_row - half_rows)), 0)
        self.r1 = min(int(math.ceil(cam.axis_row + half_rows)) + 1, cam.height_px)
        o = self.optics
        need_parts = o.dust_far > 0
        variants = {"full": clean}
        if need_parts:
            variants["black"] = dataclasses.replace(clean, rod_front=0.0, rod_transmission=0.0)
            if o.rod_transmission > 0:
                variants["front"] = dataclasses.replace(clean, rod_transmission=0.0)
        traced = {k: self._trace_table(cam, v, p_all, q_all) for k, v in variants.items()}
        full = traced["full"]
        if need_parts:
            black = traced["black"]
            front = traced.get("front", full)
            # composed per pixel as dust_near * (F + dust_far * (T + B))
            self.t_front = front - black
            self.t_through = full - front + black
        else:
            self.t_front = full
            self.t_through = None

    def _trace_table(
        self, cam: CameraModel, optics: O.Optics, p: np.ndarray, q: np.ndarray
    ) -> np.ndarray:
        """(positions, rows r0..r1) relative radiance of a level rod at each (p, q)."""
        s, k, n = cam.pixel_size_m, SUB_ROWS, p.size
        fine_s = s / k
        width = BLOCK_COLUMNS * n
        x_start = 0.05  # away from the injector face (x < 0 is drawn dark)
        rows = self.r1 - self.r0
        tcam = dataclasses.replace(
            cam,
            width_px=width,
            height_px=k * rows,
            field_start_m=x_start,
            field_length_m=width * fine_s,
            axis_row_px=k * (cam.axis_row - self.r0) + (k - 1) / 2,
        )
        # A rod held at each position over its block, turning in between.
        xb = x_start + np.arange(n) * BLOCK_COLUMNS * fine_s
        xs = np.stack([xb + 0.75 * fine_s, xb + (BLOCK_COLUMNS - 0.75) * fine_s], axis=1).ravel()
        pp, qq = np.repeat(p, 2), np.repeat(q, 2)
        xs = np.concatenate([[x_start - 0.02], xs, [xs[-1] + 0.02]])
        pp = np.concatenate([[pp[0]], pp, [pp[-1]]])
        qq = np.concatenate([[qq[0]], qq, [qq[-1]]])
        y, z = _world(cam.view, pp, qq)
        centreline = np.stack([xs, y, z])
        table_optics = dataclasses.replace(optics, supersample=TABLE_SUPERSAMPLE, seed=0)
        rel = O.radiance(_plain_scene(tcam, table_optics), centreline, self.d)
        cols = rel[:, BLOCK_COLUMNS // 2 :: BLOCK_COLUMNS][:, :n]  # (k rows, n)
        per_row = cols.reshape(rows, k, n).mean(axis=1)  # (rows, n)
        return np.ascontiguousarray(per_row.T)

    # -- per frame ---------------------------------------------------------------------
    def _crossings(
        self, centreline_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per column: (seen, p, q, dp/dx) of the rod's first crossing of the column's plane."""
        pts = _as_points(centreline_m)
        xc = self._x_cols
        w = xc.size
        seen = np.zeros(w, dtype=bool)
        p_out = np.zeros(w)
        q_out = np.zeros(w)
        slope = np.zeros(w)
        p, q = self.camera._height_depth(pts)
        x = pts[0]
        finite = np.isfinite(x) & np.isfinite(p) & np.isfinite(q)
        if finite.all() and x.size >= 2 and np.all(np.diff(x) > 0):  # the usual case
            seen = (xc >= x[0]) & (xc <= x[-1]) & (xc > 0.0)
            seg = np.clip(np.searchsorted(x, xc) - 1, 0, x.size - 2)
            slope = (np.diff(p) / np.diff(x))[seg]
            return seen, np.interp(xc, x, p), np.interp(xc, x, q), slope
        # segments in reverse order, so that the first along the rod is written last
        s0 = self.camera.pixel_size_m
        for i in range(x.size - 2, -1, -1):
            if not (finite[i] and finite[i + 1]) or x[i] == x[i + 1]:
                continue
            lo, hi = (x[i], x[i + 1]) if x[i] < x[i + 1] else (x[i + 1], x[i])
            if hi <= 0.0:
                continue
            a = max(int(math.ceil((lo - xc[0]) / s0)), 0)
            b = min(int(math.floor((hi - xc[0]) / s0)), w - 1)
            if b < a:
                continue
            cols = np.arange(a, b + 1)
            f = (xc[cols] - x[i]) / (x[i + 1] - x[i])
            p_out[cols] = p[i] + f * (p[i + 1] - p[i])
            q_out[cols] = q[i] + f * (q[i + 1] - q[i])
            slope[cols] = (p[i + 1] - p[i]) / (x[i + 1] - x[i])
            seen[cols] = True
        seen &= xc > 0.0
        return seen, p_out, q_out, slope

    def _profiles(self, table: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Interpolation of the table at (p, q) per column, linear in rho between rings and
        in phi along each ring: (rows, columns)."""
        out = np.empty((table.shape[1], p.size))
        _interpolate(
            table,
            np.ascontiguousarray(p, dtype=np.float64),
            np.ascontiguousarray(q, dtype=np.float64),
            self.dr,
            float(self.rho[1] - self.rho[0]),
            self.n_phi,
            self.ring_off,
            out,
        )
        return out

    def _camera_blur(self, image: np.ndarray) -> np.ndarray:
        o = self.optics
        if o.defocus_px > 0:
            kernel = getattr(self, "_disc", None)
            if kernel is None:
                kernel = self._disc = O.pillbox(o.defocus_px)
            image = cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REFLECT)
        if o.blur_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), sigmaX=o.blur_px, borderType=cv2.BORDER_REFLECT)
        return image

    def clean(self, centreline_m: np.ndarray | None) -> np.ndarray:
        """The noise-free picture after the lens (float32 grey levels, unrolled)."""
        if centreline_m is None:
            return self._empty_dn
        seen, p, q, slope = self._crossings(centreline_m)
        if not seen.any():
            return self._empty_dn
        cols = np.flatnonzero(seen)
        r0, r1 = self.r0, self.r1
        band = self.empty_rel[r0:r1].copy()
        dn = self.dust_near[r0:r1, cols]
        bg = self.background[r0:r1, cols]
        # A rod sloping by s = dp/dx cuts the plane x = const in an ellipse sqrt(1 + s^2)
        # as tall as the level rod's circle: its layer is stretched about its middle.
        stretch = np.sqrt(1.0 + slope[cols] ** 2)
        front = self._profiles(self.t_front, p[cols], q[cols])
        if self.t_through is None:
            band[:, cols] = dn * (bg + _stretched(front - bg, stretch))
        else:
            through = self._profiles(self.t_through, p[cols], q[cols])
            front = _stretched(front, stretch)  # the rod's own light alone
            through = bg + _stretched(through - bg, stretch)
            band[:, cols] = dn * (front + self.dust_far[r0:r1, cols] * through)
        grey = (self.gain[r0:r1] * band + self.offset[r0:r1]).astype(np.float32)
        o = self.optics
        travel_px = o.speed_m_s * o.exposure_s / self.camera.pixel_size_m
        if travel_px > 1.0:  # the rod moving along x over the exposure: a box along x
            empty = (self.gain[r0:r1] * self.empty_rel[r0:r1] + self.offset[r0:r1]).astype(
                np.float32
            )
            grey = empty + cv2.filter2D(
                grey - empty, -1, _box_x(travel_px), borderType=cv2.BORDER_REPLICATE
            )
        m = 12  # rows beyond the band re-blurred: more than the blur's reach
        a0, a1 = max(r0 - m, 0), min(r1 + m, self.camera.height_px)
        work = self._empty_nofilter()[a0:a1].copy()
        work[r0 - a0 : r1 - a0] = grey
        out = self._empty_dn.copy()
        out[a0:a1] = self._camera_blur(work)
        return out

    def _empty_nofilter(self) -> np.ndarray:
        cached = getattr(self, "_empty_raw", None)
        if cached is None:
            cached = (self.gain * self.empty_rel + self.offset).astype(np.float32)
            self._empty_raw = cached
        return cached

    def render(self, centreline_m: np.ndarray | None, rng: np.random.Generator) -> np.ndarray:
        """A camera frame, uint8 (H, W)."""
        image = self.clean(centreline_m)
        o, cam = self.optics, self.camera
        if o.roll_deg != 0.0:
            # sim.optics rotates its rays about (centre column, axis row) by roll_deg
            rot = cv2.getRotationMatrix2D((cam.centre_column, cam.axis_row), o.roll_deg, 1.0)
            image = cv2.warpAffine(
                image,
                rot,
                (cam.width_px, cam.height_px),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REFLECT,
            )
        if o.noise_dn > 0 or o.shot_noise > 0:
            sigma = np.sqrt(o.noise_dn**2 + o.shot_noise * np.maximum(image, 0.0))
            off = int(rng.integers(0, self._noise.size - image.size))
            image = image + self._noise[off : off + image.size].reshape(image.shape) * sigma
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)
