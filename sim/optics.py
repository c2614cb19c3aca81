"""A physically based renderer of the rod in the glass pipe, ray by ray.

`sim.camera.render_frame` draws an idealised picture (a silhouette of constant
opacity, piecewise-constant glass bands). Real footage of a back-lit glass pipe
differs in ways that bias a tracker near the walls; this module renders them from
the physics so that the tracker can be tested against pictures it was not tuned on:

* Fresnel transmission (unpolarised, ``T = 1 - (r_s^2 + r_p^2) / 2``) at each of
  the four air/glass surfaces a ray crosses, at the angle of incidence the ray
  really has there. By Bouguer's invariant (``n r sin(phi) = h``, module
  `sim.camera`) the ray of apparent height ``h`` meets the outer surfaces at
  ``asin(h / R_o)`` and the inner ones at ``asin(h / (n R_i))`` inside the glass,
  so the interior darkens steeply towards the walls (grazing transmission at
  the inner surface goes to 0 at ``|h| = R_i``).
* The direction in which each ray leaves the pipe towards the back-light
  (``2 alpha`` through the interior, a total internal reflection inside the glass
  band ``R_i < |h| < R_o``), and a diffuser of finite angular size: rays turned
  beyond its acceptance see the dark room.
* The rod: the ray's first hit on the tube (the exact cross-section of a locally
  straight tube in the ray's plane ``x = const``), its translucency (Beer-Lambert
  along the chord), front light reflected from its surface with shading along the
  surface normal (the lit side brighter), chalk on the rod (moving with it).
* Dust on the near glass (in front of everything) and on the far glass (behind
  the rod: it modulates only the light transmitted through the rod).
* A specular stripe: front light reflected by the outer glass surface, added at a
  fixed apparent height, possibly saturating the sensor.
* Back-light gradient, vignetting, lens blur (Gaussian) and defocus (a pillbox),
  motion blur (sub-frames over the exposure, the rod moving along x at a given
  speed), camera roll (a true rotation of the image about its centre), read and
  shot noise, 8-bit saturation.

Each effect has named strengths (`EFFECTS`); `true_silhouette` gives, per image
column, the exact rows of the rod's silhouette edges by the same ray geometry
(bisection on hit / no hit), which is the truth a tracker is scored against.
The camera's geometry is `sim.camera.CameraModel` (its ``tilt_rad`` is ignored
here: the roll of `Optics` is the rotation the picture really has).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numba
import numpy as np

from sim.camera import CameraModel, _as_points, _check
from sim.errors import ConfigError

TABLE_SIZE = 16001
"""Samples of the per-height optical tables over [-R_o, R_o]."""
ROD_INDEX = 1.41
"""Refractive index of the silicone (VPS) rod, for the light it transmits."""
MAX_CROSSINGS = 4
"""Crossings of the rod with one plane x = const that are drawn (a rod folding back)."""


@dataclass(frozen=True)
class Optics:
    """What the scene and the camera do to the light (defaults: a clean, sharp view)."""

    backlight_dn: float = 215.0
    """Diffuser radiance seen straight through air, grey levels."""
    diffuser_half_angle_deg: float = 45.0
    """Rays leaving the pipe turned by less than this see the full back-light..."""
    diffuser_edge_deg: float = 25.0
    """...and beyond it the back-light falls to 0 over this many degrees (cos^2)."""
    gradient: float = 0.0
    """Relative change of the back-light from the left to the right edge."""
    vignetting: float = 0.0
    """Relative fall-off of the image at its corners (lens vignetting, all light)."""
    rod_transmission: float = 0.0
    """Back-light transmitted through the rod along its diameter (Beer-Lambert)."""
    rod_front: float = 0.05
    """Front light reflected by the rod, relative to the back-light."""
    shading: float = 0.0
    """The lit side of the rod is (1 + shading) times as bright as the dark side."""
    light_angle_deg: float = 90.0
    """Direction of the front light in the image plane (90: from the image's top)."""
    chalk_coverage: float = 0.0
    """Fraction of the rod's surface covered by chalk spots."""
    chalk_level: float = 2.0
    """Chalk's brightness relative to the rod's front-lit surface (its albedo over the
    rod's; the result is capped at 0.95 of the back-light)."""
    dust_near: float = 0.0
    """Dust spots per mm^2 on the near glass (in front of the rod)."""
    dust_far: float = 0.0
    """Dust spots per mm^2 on the far glass (behind the rod)."""
    dust_opacity: float = 0.6
    dust_radius_m: float = 0.12e-3
    specular_dn: float = 0.0
    """Peak of the highlight stripe reflected by the outer glass surface, grey levels."""
    specular_height: float = 0.3
    """Apparent height of the stripe, as a fraction of R_o (+: above the axis)."""
    specular_width_m: float = 0.25e-3
    """Gaussian sigma of the stripe across the pipe."""
    blur_px: float = 0.8
    """Lens blur (Gaussian sigma), px."""
    defocus_px: float = 0.0
    """Defocus: radius of the pillbox blur, px."""
    speed_m_s: float = 0.0
    """Speed of the rod along x during the exposure (motion blur)."""
    exposure_s: float = 1 / 60
    roll_deg: float = 0.0
    """Roll of the camera about its optical axis."""
    noise_dn: float = 1.5
    """Read noise sigma, grey levels."""
    shot_noise: float = 0.05
    """Shot-noise variance per grey level (sigma = sqrt(shot_noise * value))."""
    supersample: int = 4
    """Rays per pixel along the rows (half as many along the columns, at least 1)."""
    seed: int = 0
    """Seed of the dust and chalk patterns (static for one scene)."""

    def __post_init__(self) -> None:
        for name in ("backlight_dn", "specular_dn"):
            _check(f"optics.{name}", getattr(self, name), 0.0, 1000.0, lo_open=False)
        for name in ("gradient", "vignetting"):
            _check(f"optics.{name}", getattr(self, name), 0.0, 0.9, lo_open=False)
        for name in ("rod_transmission", "rod_front", "chalk_coverage"):
            _check(f"optics.{name}", getattr(self, name), 0.0, 1.0, lo_open=False)
        _check("optics.dust_opacity", self.dust_opacity, 0.0, 1.0, lo_open=False)
        _check("optics.chalk_level", self.chalk_level, 0.0, 20.0, lo_open=False)
        _check("optics.shading", self.shading, 0.0, 4.0, lo_open=False)
        for name in ("dust_near", "dust_far", "speed_m_s", "defocus_px", "blur_px"):
            _check(f"optics.{name}", getattr(self, name), 0.0, 100.0, lo_open=False)
        _check("optics.roll_deg", self.roll_deg, -5.0, 5.0, lo_open=False)
        _check("optics.exposure_s", self.exposure_s, 0.0, 1.0, lo_open=False)
        _check("optics.noise_dn", self.noise_dn, 0.0, 100.0, lo_open=False)
        _check("optics.shot_noise", self.shot_noise, 0.0, 10.0, lo_open=False)
        if not isinstance(self.supersample, int) or not 1 <= self.supersample <= 16:
            raise ConfigError(f"optics.supersample = {self.supersample!r}: allowed [1, 16]")


BASE = Optics()
"""The clean reference: Fresnel optics, a dark rod, sharp, little noise."""

EFFECTS: dict[str, tuple[Optics, ...]] = {
    "fresnel": (BASE,),
    "shading": tuple(
        dataclasses.replace(BASE, rod_front=0.45, shading=g) for g in (0.1, 0.25, 0.5)
    ),
    "specular": tuple(dataclasses.replace(BASE, specular_dn=a) for a in (30.0, 80.0, 200.0)),
    "dust": tuple(
        dataclasses.replace(
            BASE, rod_transmission=0.1, rod_front=0.4, dust_near=k, dust_far=k, dust_opacity=op
        )
        for k, op in ((0.3, 0.4), (1.0, 0.6), (2.0, 0.7))
    ),
    "chalk": tuple(
        dataclasses.replace(BASE, rod_front=0.3, chalk_coverage=c) for c in (0.1, 0.25, 0.4)
    ),
    "illumination": tuple(
        dataclasses.replace(BASE, gradient=g, vignetting=v)
        for g, v in ((0.2, 0.2), (0.4, 0.4), (0.6, 0.6))
    ),
    "defocus": tuple(dataclasses.replace(BASE, defocus_px=r) for r in (1.0, 2.0, 3.0)),
    "motion": tuple(
        dataclasses.replace(BASE, speed_m_s=0.2, exposure_s=e) for e in (1 / 500, 1 / 120, 1 / 60)
    ),
    "roll": tuple(dataclasses.replace(BASE, roll_deg=r) for r in (0.25, 0.5, 1.0)),
    "low_contrast": tuple(dataclasses.replace(BASE, rod_front=f) for f in (0.3, 0.5, 0.7)),
    "all": (
        dataclasses.replace(
            BASE,
            rod_transmission=0.05,
            rod_front=0.5,
            shading=0.25,
            specular_dn=120.0,
            dust_near=1.0,
            dust_far=1.0,
            chalk_coverage=0.15,
            gradient=0.3,
            vignetting=0.3,
            defocus_px=1.5,
            speed_m_s=0.2,
            exposure_s=1 / 120,
            roll_deg=1.0,
            noise_dn=2.0,
        ),
    ),
}
"""Each effect at increasing strengths (the benchmark's and the tests' rows)."""


# ---------------------------------------------------------------------------------------
# Optics of one ray through the pipe (per apparent height h, tabulated)
# ---------------------------------------------------------------------------------------


def fresnel_transmission(n1: float, n2: float, incidence_rad: np.ndarray) -> np.ndarray:
    """Unpolarised Fresnel transmission from index n1 into n2 (0 beyond total reflection)."""
    ci = np.cos(incidence_rad)
    st = n1 / n2 * np.sin(incidence_rad)
    ok = np.abs(st) < 1.0
    ct = np.sqrt(np.maximum(1.0 - st * st, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        rs = (n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)
        rp = (n2 * ci - n1 * ct) / (n2 * ci + n1 * ct)
    t = 1.0 - 0.5 * (rs * rs + rp * rp)
    return np.where(ok, np.nan_to_num(t, nan=0.0), 0.0)


def diffuser_acceptance(optics: Optics, turn_rad: np.ndarray) -> np.ndarray:
    """Back-light seen by a ray leaving the pipe turned by `turn_rad` (1: full)."""
    a = np.degrees(np.abs(turn_rad))
    t = np.clip((a - optics.diffuser_half_angle_deg) / max(optics.diffuser_edge_deg, 1e-9), 0, 1)
    return np.cos(0.5 * math.pi * t) ** 2


@dataclass(frozen=True, eq=False)
class RayTables:
    """Per apparent height h (TABLE_SIZE samples over [-R_o, R_o]) the optics of its ray."""

    h0: float
    dh: float
    background: np.ndarray
    """Transmission of the empty pipe (four surfaces, or the glass band) x diffuser."""
    near: np.ndarray
    """Transmission of the near wall alone (two surfaces; 0 in the glass band)."""
    far: np.ndarray
    """Transmission of the far wall x diffuser (interior rays)."""
    alpha: np.ndarray
    """Deflection of the ray inside the pipe (sim.camera.CameraModel.deflection_rad)."""


def ray_tables(cam: CameraModel, optics: Optics) -> RayTables:
    n, ri, ro = cam.refractive_index, cam.inner_radius_m, cam.outer_radius_m
    h = np.linspace(-ro, ro, TABLE_SIZE)
    a = np.abs(h)
    inside = a < ri
    glass = ~inside & (a < ro)
    t_outer = fresnel_transmission(1.0, n, np.arcsin(np.minimum(a / ro, 1.0)))
    t_inner = fresnel_transmission(n, 1.0, np.arcsin(np.minimum(a / (n * ri), 1.0)))
    alpha = np.zeros_like(h)
    alpha[inside] = cam.deflection_rad(h[inside]) if cam.refraction else 0.0
    # Glass band: in at the outer surface, totally reflected at the inner one, out again
    # (turn = (pi - 2 phi) - 2 (i - t), with sin phi = h / (n R_i), i, t at the outer surface).
    i_o = np.arcsin(np.minimum(a / ro, 1.0))
    t_o = np.arcsin(np.minimum(a / (n * ro), 1.0))
    phi = np.arcsin(np.minimum(a / (n * ri), 1.0))
    glass_turn = (math.pi - 2 * phi) - 2 * (i_o - t_o)
    near = np.where(inside, t_outer * t_inner, 0.0)
    far = np.where(inside, t_outer * t_inner * diffuser_acceptance(optics, 2 * alpha), 0.0)
    background = np.where(
        inside,
        near * far,
        np.where(glass, t_outer**2 * diffuser_acceptance(optics, glass_turn), 1.0),
    )
    return RayTables(
        h0=-ro, dh=2 * ro / (TABLE_SIZE - 1), background=background, near=near, far=far, alpha=alpha
    )


# ---------------------------------------------------------------------------------------
# The rod's crossings of the planes x = const
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _crossings(
    pts: np.ndarray,
    arc: np.ndarray,
    x0: float,
    dx: float,
    n_grid: int,
    out: np.ndarray,
    count: np.ndarray,
) -> None:
    """Per grid plane x_g = x0 + g dx: where each segment crosses it (centre, unit tangent,
    arc length), up to MAX_CROSSINGS; out is (n_grid, MAX_CROSSINGS, 7)."""
    for g in range(n_grid):
        count[g] = 0
    for i in range(pts.shape[1] - 1):
        xa, xb = pts[0, i], pts[0, i + 1]
        if not (np.isfinite(xa) and np.isfinite(xb)) or xa == xb:
            continue
        if max(xa, xb) <= 0.0:
            continue  # inside the injector
        lo, hi = min(xa, xb), max(xa, xb)
        g0 = max(int(math.ceil((lo - x0) / dx)), 0)
        g1 = min(int(math.floor((hi - x0) / dx)), n_grid - 1)
        tx, ty, tz = pts[0, i + 1] - xa, pts[1, i + 1] - pts[1, i], pts[2, i + 1] - pts[2, i]
        norm = math.sqrt(tx * tx + ty * ty + tz * tz)
        for g in range(g0, g1 + 1):
            xg = x0 + g * dx
            if xg < 0.0 or count[g] >= out.shape[1]:
                continue
            f = (xg - xa) / (xb - xa)
            k = count[g]
            out[g, k, 0] = pts[1, i] + f * ty
            out[g, k, 1] = pts[2, i] + f * tz
            out[g, k, 2] = tx / norm
            out[g, k, 3] = ty / norm
            out[g, k, 4] = tz / norm
            out[g, k, 5] = arc[i] + f * (arc[i + 1] - arc[i])
            out[g, k, 6] = xg
            count[g] += 1


# ---------------------------------------------------------------------------------------
# The ray tracer
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _lookup(table: np.ndarray, h0: float, dh: float, h: float) -> float:
    f = (h - h0) / dh
    if f <= 0.0:
        return table[0]
    n = table.size
    if f >= n - 1:
        return table[n - 1]
    i = int(f)
    w = f - i
    return table[i] * (1.0 - w) + table[i + 1] * w


@numba.njit(cache=True)
def _map2(m: np.ndarray, a0: float, da: float, b0: float, db: float, a: float, b: float) -> float:
    """Nearest sample of a 2-D map over (a, b); 1 outside it."""
    i = int(round((a - a0) / da))
    j = int(round((b - b0) / db))
    if i < 0 or j < 0 or i >= m.shape[0] or j >= m.shape[1]:
        return 1.0
    return m[i, j]


@numba.njit(cache=True)
def _trace(
    x: float,
    h: float,
    side: bool,
    ri: float,
    ro: float,
    tab_h0: float,
    tab_dh: float,
    t_bg: np.ndarray,
    t_near: np.ndarray,
    t_far: np.ndarray,
    t_alpha: np.ndarray,
    cross: np.ndarray,
    count: np.ndarray,
    cx0: float,
    cdx: float,
    x_shift: float,
    radius: float,
    params: np.ndarray,
    dust_n: np.ndarray,
    dust_f: np.ndarray,
    dust_geo: np.ndarray,
    chalk: np.ndarray,
    chalk_geo: np.ndarray,
) -> tuple[float, int]:
    """Radiance (relative to the back-light) of the ray at (x, h); and 1 if it hit the rod.

    params: rod_transmission, rod_front, shading k, light (cos, sin), chalk_level.
    """
    a = abs(h)
    if a >= ro:
        return 1.0, 0
    dn = _map2(dust_n, dust_geo[0], dust_geo[1], dust_geo[2], dust_geo[3], x, h)
    if a >= ri:
        return _lookup(t_bg, tab_h0, tab_dh, h) * dn, 0
    alpha = _lookup(t_alpha, tab_h0, tab_dh, h)
    ca, sa = math.cos(alpha), math.sin(alpha)
    half = math.sqrt(ri * ri - h * h)
    # The ray inside: (p, q) = h (ca, -sa) + t (sa, ca), t in [-half, half].
    p0, q0 = h * ca, -h * sa
    dp, dq = sa, ca
    p_far = p0 + half * dp
    df = _map2(dust_f, dust_geo[0], dust_geo[1], dust_geo[2], dust_geo[3], x, p_far)
    best_t = 1e30
    best = -1
    chord = 0.0
    impact = 0.0
    # World coordinates of the ray: side view p = z, q = y; top view p = y, q = -z.
    g = int(round((x - x_shift - cx0) / cdx))
    if 0 <= g < count.size:
        for k in range(count[g]):
            ax, ay, az = cross[g, k, 2], cross[g, k, 3], cross[g, k, 4]
            if abs(ax) < 1e-6:
                continue
            shift = (x - x_shift - cross[g, k, 6]) / ax
            cy = cross[g, k, 0] + ay * shift
            cz = cross[g, k, 1] + az * shift
            if side:
                oy, oz = q0 - cy, p0 - cz
                ddy, ddz = dq, dp
            else:
                oy, oz = p0 - cy, -q0 - cz
                ddy, ddz = dp, -dq
            # w = o - (o.a) a with o = (0, oy, oz) (the ray's plane), same for d.
            oa = oy * ay + oz * az
            wx, wy, wz = -oa * ax, oy - oa * ay, oz - oa * az
            da_ = ddy * ay + ddz * az
            vx, vy, vz = -da_ * ax, ddy - da_ * ay, ddz - da_ * az
            qa = vx * vx + vy * vy + vz * vz
            qb = wx * vx + wy * vy + wz * vz
            qc = wx * wx + wy * wy + wz * wz - radius * radius
            disc = qb * qb - qa * qc
            if disc <= 0.0 or qa <= 0.0:
                continue
            root = math.sqrt(disc)
            # The locally straight tube may poke through the wall where the rod
            # touches it: the ray hits if its chord through the tube meets the interior.
            t_in = max((-qb - root) / qa, -half)
            t_out = (-qb + root) / qa
            if t_in < best_t and t_in <= half and t_out >= -half:
                best_t = t_in
                best = k
                chord = 2.0 * root / qa
                impact = math.sqrt(max(qc + radius * radius - qb * qb / qa, 0.0)) / radius
    tn = _lookup(t_near, tab_h0, tab_dh, h)
    if best < 0:
        return _lookup(t_bg, tab_h0, tab_dh, h) * dn * df, 0
    # The hit: normal and where on the rod's surface it is.
    k = best
    ax, ay, az = cross[g, k, 2], cross[g, k, 3], cross[g, k, 4]
    shift = (x - x_shift - cross[g, k, 6]) / ax
    cy = cross[g, k, 0] + ay * shift
    cz = cross[g, k, 1] + az * shift
    pp, qq = p0 + best_t * dp, q0 + best_t * dq
    if side:
        py, pz = qq, pp
    else:
        py, pz = pp, -qq
    oy, oz = py - cy, pz - cz
    along = oy * ay + oz * az
    nx, ny, nz = -along * ax, oy - along * ay, oz - along * az
    nn = math.sqrt(nx * nx + ny * ny + nz * nz) + 1e-30
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    # Shading: the normal's component along the light's direction in the image plane.
    n_up = nz if side else ny
    n_across = nx
    lit = params[3] * n_across + params[4] * n_up
    front = params[1] * (1.0 + params[2] * lit)
    # Light through the rod: Beer-Lambert along the chord, Fresnel in and out of a
    # cylinder of index ROD_INDEX at the impact parameter b, and the turn 2 (i - t)
    # it gives the ray, on top of the pipe's own (the diffuser must still be seen).
    b = min(impact, 1.0)
    inc = math.asin(b)
    ref = math.asin(b / ROD_INDEX)
    t_rod = _fresnel(1.0, ROD_INDEX, inc) ** 2
    turn = abs(2.0 * alpha) + 2.0 * (inc - ref)
    accept = _acceptance(turn, params[6], params[7])
    transmitted = params[0] ** (chord / (2.0 * radius)) * t_rod * accept * _far_normal(t_far) * df
    value = tn * dn * (front + transmitted)
    # Chalk: a spot map over (arc length, azimuth about the tangent).
    if chalk.shape[0] > 1:
        e1x, e1y, e1z = -az * ax, -az * ay, 1.0 - az * az  # z minus its tangential part
        e1n = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z) + 1e-30
        e1x, e1y, e1z = e1x / e1n, e1y / e1n, e1z / e1n
        e2x, e2y, e2z = ay * e1z - az * e1y, az * e1x - ax * e1z, ax * e1y - ay * e1x
        psi = math.atan2(nx * e2x + ny * e2y + nz * e2z, nx * e1x + ny * e1y + nz * e1z)
        s_arc = cross[g, k, 5] + shift + along
        c = 1.0 - _map2(chalk, chalk_geo[0], chalk_geo[1], -math.pi, chalk_geo[3], s_arc, psi)
        value = value * (1.0 - c) + c * tn * dn * params[5]
    return value, 1


@numba.njit(cache=True)
def _fresnel(n1: float, n2: float, inc: float) -> float:
    st = n1 / n2 * math.sin(inc)
    if st >= 1.0:
        return 0.0
    ci, ct = math.cos(inc), math.sqrt(1.0 - st * st)
    rs = (n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)
    rp = (n2 * ci - n1 * ct) / (n2 * ci + n1 * ct)
    return 1.0 - 0.5 * (rs * rs + rp * rp)


@numba.njit(cache=True)
def _acceptance(turn: float, half: float, edge: float) -> float:
    t = min(max((abs(turn) - half) / edge, 0.0), 1.0)
    c = math.cos(0.5 * math.pi * t)
    return c * c


@numba.njit(cache=True)
def _far_normal(t_far: np.ndarray) -> float:
    """The far wall's transmission at normal incidence (light through the rod is diffuse)."""
    return t_far[t_far.size // 2]


@numba.njit(cache=True)
def _pixel_mean(
    du,
    dv,
    ss_v,
    ss_u,
    pixel,
    field_start,
    centre_col,
    cos_r,
    sin_r,
    side,
    ri,
    ro,
    tab_h0,
    tab_dh,
    t_bg,
    t_near,
    t_far,
    t_alpha,
    cross,
    count,
    cx0,
    cdx,
    x_shifts,
    radius,
    params,
    dust_n,
    dust_f,
    dust_geo,
    chalk,
    chalk_geo,
    injector_transmission,
):  # type: ignore[no-untyped-def]
    """Mean radiance of ss_v x ss_u rays over one pixel and the exposure's sub-frames, and
    the fraction of them that hit the rod."""
    total = 0.0
    hits = 0
    for a in range(ss_v):
        for b in range(ss_u):
            uu = du + (b + 0.5) / ss_u - 0.5
            vv = dv - ((a + 0.5) / ss_v - 0.5)
            xi = uu * cos_r + vv * sin_r
            et = -uu * sin_r + vv * cos_r
            x = field_start + (centre_col + xi + 0.5) * pixel
            h = et * pixel
            for m in range(x_shifts.size):
                v, hit = _trace(
                    x,
                    h,
                    side,
                    ri,
                    ro,
                    tab_h0,
                    tab_dh,
                    t_bg,
                    t_near,
                    t_far,
                    t_alpha,
                    cross,
                    count,
                    cx0,
                    cdx,
                    x_shifts[m],
                    radius,
                    params,
                    dust_n,
                    dust_f,
                    dust_geo,
                    chalk,
                    chalk_geo,
                )
                if x < 0:
                    v *= injector_transmission
                total += v
                hits += hit
    n = ss_v * ss_u * x_shifts.size
    return total / n, hits / n


@numba.njit(cache=True)
def _render(
    width: int,
    height: int,
    ss_v: int,
    ss_u: int,
    pixel: float,
    field_start: float,
    centre_col: float,
    axis_row: float,
    cos_r: float,
    sin_r: float,
    side: bool,
    ri: float,
    ro: float,
    tab_h0: float,
    tab_dh: float,
    t_bg: np.ndarray,
    t_near: np.ndarray,
    t_far: np.ndarray,
    t_alpha: np.ndarray,
    cross: np.ndarray,
    count: np.ndarray,
    cx0: float,
    cdx: float,
    x_shifts: np.ndarray,
    radius: float,
    params: np.ndarray,
    dust_n: np.ndarray,
    dust_f: np.ndarray,
    dust_geo: np.ndarray,
    chalk: np.ndarray,
    chalk_geo: np.ndarray,
    injector_transmission: float,
    out: np.ndarray,
) -> None:
    """Mean radiance (relative to the back-light) over ss_v x ss_u rays per pixel, and over
    the sub-frames of the exposure (the rod shifted by each of x_shifts)."""
    args = (
        pixel,
        field_start,
        centre_col,
        cos_r,
        sin_r,
        side,
        ri,
        ro,
        tab_h0,
        tab_dh,
        t_bg,
        t_near,
        t_far,
        t_alpha,
        cross,
        count,
        cx0,
        cdx,
        x_shifts,
        radius,
        params,
        dust_n,
        dust_f,
        dust_geo,
        chalk,
        chalk_geo,
        injector_transmission,
    )
    # First pass: every pixel at the base sampling, and the fraction of rays on the rod.
    frac = np.zeros((height, width))
    near = np.zeros((height, width), dtype=np.bool_)
    for row in range(height):
        for col in range(width):
            # Skip pixels far outside the pipe quickly (their rays see the board).
            du = col - centre_col
            dv = axis_row - row
            eta = -du * sin_r + dv * cos_r
            if abs(eta) * pixel > ro + 3 * pixel:
                xi = du * cos_r + dv * sin_r
                xx = field_start + (centre_col + xi + 0.5) * pixel
                out[row, col] = injector_transmission if xx < 0 else 1.0
                continue
            near[row, col] = True
            value, frac[row, col] = _pixel_mean(du, dv, ss_v, ss_u, *args)
            out[row, col] = value
    # Second pass, 4 x the rays along the rows: pixels crossed
    # by a wall, by the rod's edge (some rays on the rod, some not) and their
    # neighbours (an edge within 1 / (2 ss_v) of a pixel's border hits none of its rays).
    for row in range(height):
        for col in range(width):
            if not near[row, col]:
                continue
            du = col - centre_col
            dv = axis_row - row
            eta = -du * sin_r + dv * cos_r
            e_hi = (abs(eta) + 1.0) * pixel
            e_lo = (abs(eta) - 1.0) * pixel
            f = frac[row, col]
            refine = (0.0 < f < 1.0) or (e_lo < ri < e_hi) or (e_lo < ro < e_hi)
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                r2, c2 = row + dr, col + dc
                if 0 <= r2 < height and 0 <= c2 < width and near[r2, c2] and frac[r2, c2] != f:
                    refine = True
            if refine:
                value, _ = _pixel_mean(du, dv, 4 * ss_v, ss_u, *args)
                out[row, col] = value


@numba.njit(cache=True)
def _column_hits(
    col: float,
    rows: np.ndarray,
    pixel: float,
    field_start: float,
    centre_col: float,
    axis_row: float,
    cos_r: float,
    sin_r: float,
    side: bool,
    ri: float,
    ro: float,
    tab_h0: float,
    tab_dh: float,
    t_bg: np.ndarray,
    t_near: np.ndarray,
    t_far: np.ndarray,
    t_alpha: np.ndarray,
    cross: np.ndarray,
    count: np.ndarray,
    cx0: float,
    cdx: float,
    radius: float,
    params: np.ndarray,
    dust_n: np.ndarray,
    dust_geo: np.ndarray,
    chalk: np.ndarray,
    chalk_geo: np.ndarray,
    out: np.ndarray,
) -> None:
    """1 where the ray through (col, row) hits the rod (x > 0), for each row in rows."""
    for i in range(rows.size):
        du = col - centre_col
        dv = axis_row - rows[i]
        xi = du * cos_r + dv * sin_r
        et = -du * sin_r + dv * cos_r
        x = field_start + (centre_col + xi + 0.5) * pixel
        h = et * pixel
        if x <= 0:
            out[i] = 0
            continue
        _, hit = _trace(
            x,
            h,
            side,
            ri,
            ro,
            tab_h0,
            tab_dh,
            t_bg,
            t_near,
            t_far,
            t_alpha,
            cross,
            count,
            cx0,
            cdx,
            0.0,
            radius,
            params,
            dust_n,
            dust_n,
            dust_geo,
            chalk,
            chalk_geo,
        )
        out[i] = hit


# ---------------------------------------------------------------------------------------
# Public interface
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Scene:
    """The static parts of one camera's scene: tables, dust and chalk maps."""

    camera: CameraModel
    optics: Optics
    tables: RayTables
    dust_near: np.ndarray
    dust_far: np.ndarray
    dust_geo: np.ndarray
    chalk: np.ndarray
    chalk_geo: np.ndarray


def _dust_map(
    rng: np.random.Generator,
    density_mm2: float,
    opacity: float,
    radius: float,
    x_range: tuple[float, float],
    h_range: float,
    res: float,
) -> np.ndarray:
    nx = int((x_range[1] - x_range[0]) / res) + 1
    nh = int(2 * h_range / res) + 1
    m = np.ones((nx, nh))
    area_mm2 = (x_range[1] - x_range[0]) * 2 * h_range * 1e6
    n = rng.poisson(density_mm2 * area_mm2) if density_mm2 > 0 else 0
    if n == 0:
        return m
    xs = rng.uniform(0, nx - 1, n)
    hs = rng.uniform(0, nh - 1, n)
    rs = radius / res * rng.uniform(0.4, 1.6, n)
    ops = opacity * rng.uniform(0.5, 1.0, n)
    ii = np.arange(nx)[:, None]
    jj = np.arange(nh)[None, :]
    for x, h, r, op in zip(xs, hs, rs, ops, strict=True):
        i0, i1 = max(int(x - r - 2), 0), min(int(x + r + 3), nx)
        j0, j1 = max(int(h - r - 2), 0), min(int(h + r + 3), nh)
        d = np.hypot(ii[i0:i1] - x, jj[:, j0:j1] - h)
        cover = np.clip(r - d + 0.5, 0, 1)
        m[i0:i1, j0:j1] *= 1 - op * cover
    return m


def make_scene(cam: CameraModel, optics: Optics = BASE, rod_length_m: float = 3.0) -> Scene:
    """Tables and the seeded dust and chalk patterns of one camera's view."""
    rng = np.random.default_rng(optics.seed)
    res = cam.pixel_size_m / 3
    x_range = (cam.field_start_m - 0.01, cam.field_start_m + cam.field_length_m + 0.01)
    dn = _dust_map(
        rng,
        optics.dust_near,
        optics.dust_opacity,
        optics.dust_radius_m,
        x_range,
        cam.outer_radius_m,
        res,
    )
    df = _dust_map(
        rng,
        optics.dust_far,
        optics.dust_opacity,
        optics.dust_radius_m,
        x_range,
        cam.outer_radius_m,
        res,
    )
    geo = np.array([x_range[0], res, -cam.outer_radius_m, res])
    if optics.chalk_coverage > 0:
        ds = 0.1e-3
        n_s, n_psi = int(rod_length_m / ds) + 1, 64
        noise = rng.standard_normal((n_s // 8 + 2, n_psi // 8 + 1))  # blotches ~1 mm
        big = cv2.resize(noise.astype(np.float32), (n_psi, n_s), interpolation=cv2.INTER_CUBIC)
        level = np.quantile(big, 1 - optics.chalk_coverage)
        chalk = 1.0 - np.clip((big - level) * 3.0, 0, 1).astype(float)
        chalk_geo = np.array([-0.5, ds, -math.pi, 2 * math.pi / (n_psi - 1)])
    else:
        chalk = np.ones((1, 1))
        chalk_geo = np.array([0.0, 1.0, 0.0, 1.0])
    return Scene(cam, optics, ray_tables(cam, optics), dn, df, geo, chalk, chalk_geo)


def _params(optics: Optics) -> np.ndarray:
    k = optics.shading / (2.0 + optics.shading)
    ang = math.radians(optics.light_angle_deg)
    return np.array(
        [
            optics.rod_transmission,
            optics.rod_front,
            k,
            math.cos(ang),
            math.sin(ang),
            min(optics.chalk_level * optics.rod_front, 0.95),
        ]
    )


def _crossing_grid(scene: Scene, centreline_m: np.ndarray | None, margin: float):
    cam = scene.camera
    cdx = cam.pixel_size_m / 8
    cx0 = cam.field_start_m - margin
    n_grid = int((cam.field_length_m + 2 * margin) / cdx) + 1
    cross = np.zeros((n_grid, MAX_CROSSINGS, 7))
    count = np.zeros(n_grid, dtype=np.int64)
    if centreline_m is not None:
        pts = _as_points(centreline_m)
        seg = np.sqrt(np.sum(np.diff(pts, axis=1) ** 2, axis=0))
        arc = np.concatenate([[0.0], np.cumsum(np.nan_to_num(seg))])
        _crossings(np.ascontiguousarray(pts), arc, cx0, cdx, n_grid, cross, count)
    return cross, count, cx0, cdx


def _common(scene: Scene):
    cam, t = scene.camera, scene.tables
    r = math.radians(scene.optics.roll_deg)
    return (
        cam.pixel_size_m,
        cam.field_start_m,
        cam.centre_column,
        cam.axis_row,
        math.cos(r),
        math.sin(r),
        cam.view == "side",
        cam.inner_radius_m,
        cam.outer_radius_m,
        t.h0,
        t.dh,
        t.background,
        t.near,
        t.far,
        t.alpha,
    )


def radiance(scene: Scene, centreline_m: np.ndarray | None, rod_diameter_m: float) -> np.ndarray:
    """Noise-free image (H, W) in grey levels before the lens: rays, sub-frames, back-light."""
    cam, optics = scene.camera, scene.optics
    if centreline_m is not None:
        _check("rod_diameter_m", rod_diameter_m, 0.0, cam.pipe_inner_diameter_m)
    travel = optics.speed_m_s * optics.exposure_s
    n_sub = 1 if travel == 0 else int(min(max(math.ceil(travel / (cam.pixel_size_m / 2)), 2), 24))
    shifts = (np.arange(n_sub) + 0.5) / n_sub - 0.5 if n_sub > 1 else np.zeros(1)
    cross, count, cx0, cdx = _crossing_grid(scene, centreline_m, 0.02 + travel)
    out = np.empty((cam.height_px, cam.width_px))
    ss_v = optics.supersample
    ss_u = max(optics.supersample // 2, 1)
    _render(  # type: ignore[call-arg]
        cam.width_px,
        cam.height_px,
        ss_v,
        ss_u,
        *_common(scene)[:7],
        *_common(scene)[7:],
        cross,
        count,
        cx0,
        cdx,
        shifts * travel,
        rod_diameter_m / 2,
        _params(optics),
        scene.dust_near,
        scene.dust_far,
        scene.dust_geo,
        scene.chalk,
        scene.chalk_geo,
        0.1,
        out,
    )
    uu = np.linspace(-1.0, 1.0, cam.width_px)[None, :]
    vv = np.linspace(-1.0, 1.0, cam.height_px)[:, None]
    light = optics.backlight_dn * (1 + optics.gradient * uu / 2)
    image = out * light
    if optics.specular_dn > 0:
        # The stripe lies on the outer glass surface at a fixed apparent height (rolled
        # with the camera): reflected front light, added.
        r = math.radians(optics.roll_deg)
        du = np.arange(cam.width_px)[None, :] - cam.centre_column
        dv = cam.axis_row - np.arange(cam.height_px)[:, None]
        eta = (-du * math.sin(r) + dv * math.cos(r)) * cam.pixel_size_m
        h_s = optics.specular_height * cam.outer_radius_m
        image = image + optics.specular_dn * np.exp(
            -0.5 * ((eta - h_s) / optics.specular_width_m) ** 2
        )
    return image * (1 - optics.vignetting * (uu**2 + vv**2) / 2)


def pillbox(radius_px: float) -> np.ndarray:
    """Defocus: a disc of radius `radius_px` (area-weighted on an 8 x 8 sub-grid), normalised."""
    n = int(math.ceil(radius_px)) + 1
    sub = (np.arange(8) + 0.5) / 8 - 0.5
    yy, xx = np.mgrid[-n : n + 1, -n : n + 1].astype(float)
    d = np.hypot(xx[..., None, None] + sub[:, None], yy[..., None, None] + sub[None, :])
    acc = (d <= radius_px).sum(axis=(2, 3)).astype(float)
    return (acc / acc.sum()).astype(np.float32)


def render(
    scene: Scene,
    centreline_m: np.ndarray | None,
    rod_diameter_m: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """One camera frame, uint8 (H, W): lens blur, defocus, noise and saturation applied."""
    optics = scene.optics
    image: np.ndarray = radiance(scene, centreline_m, rod_diameter_m).astype(np.float32)
    if optics.defocus_px > 0:
        image = cv2.filter2D(image, -1, pillbox(optics.defocus_px), borderType=cv2.BORDER_REFLECT)
    if optics.blur_px > 0:
        image = cv2.GaussianBlur(
            image, (0, 0), sigmaX=optics.blur_px, borderType=cv2.BORDER_REFLECT
        )
    if optics.noise_dn > 0 or optics.shot_noise > 0:
        sigma = np.sqrt(optics.noise_dn**2 + optics.shot_noise * np.maximum(image, 0))
        image = image + rng.standard_normal(image.shape, dtype=np.float32) * sigma
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def true_silhouette(
    scene: Scene, centreline_m: np.ndarray, rod_diameter_m: float, *, step_px: float = 0.25
) -> tuple[np.ndarray, np.ndarray]:
    """Per image column: the rows of the rod's silhouette edges (top, bottom), NaN where the
    column's centre line does not meet the rod. One silhouette per column: with several,
    the longest."""
    cam = scene.camera
    cross, count, cx0, cdx = _crossing_grid(scene, centreline_m, 0.02)
    common = _common(scene)
    ro_px = cam.outer_radius_m / cam.pixel_size_m
    top = np.full(cam.width_px, np.nan)
    bottom = np.full(cam.width_px, np.nan)
    r = math.radians(scene.optics.roll_deg)
    params = _params(scene.optics)

    def hits(col: float, rows: np.ndarray) -> np.ndarray:
        out = np.zeros(rows.size, dtype=np.int64)
        _column_hits(  # type: ignore[call-arg]
            col,
            rows,
            *common,
            cross,
            count,
            cx0,
            cdx,
            rod_diameter_m / 2,
            params,
            scene.dust_near,
            scene.dust_geo,
            scene.chalk,
            scene.chalk_geo,
            out,
        )
        return out

    for col in range(cam.width_px):
        axis = cam.axis_row - (col - cam.centre_column) * math.tan(r)
        rows = np.arange(axis - ro_px - 1, axis + ro_px + 1, step_px)
        hit = hits(float(col), rows)
        if not hit.any():
            continue
        edges = np.flatnonzero(np.diff(hit))
        starts = [0] if hit[0] else []
        starts += [int(e) + 1 for e in edges if hit[e + 1]]
        best = max(starts, key=lambda s0: int(np.argmin(np.append(hit[s0:], 0))))
        end = best + int(np.argmin(np.append(hit[best:], 0))) - 1
        lo = _bisect(hits, col, rows[best - 1], rows[best]) if best > 0 else rows[0]
        hi = _bisect(hits, col, rows[end + 1], rows[end]) if end + 1 < rows.size else rows[-1]
        top[col], bottom[col] = lo, hi
    return top, bottom


def _bisect(hits, col: float, outside: float, inside: float) -> float:
    a, b = outside, inside
    for _ in range(20):
        m = 0.5 * (a + b)
        if hits(col, np.array([m]))[0]:
            b = m
        else:
            a = m
    return 0.5 * (a + b)
