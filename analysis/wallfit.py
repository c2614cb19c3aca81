"""The pipe's walls from an empty-pipe background by fitting the optics of the glass.

The inside of a back-lit glass pipe darkens towards the walls (Fresnel transmission
at grazing incidence, `sim.optics`), so the steepest step near a wall lies about a
pixel inside it and edge detectors put the walls too close together (the pixel size
comes out several per cent too large). Here the whole cross-section profile of the
background is fitted instead: per block of columns, the profile across the pipe is

    B(v) = G_sigma * [ L(v) T((a - v) / rho) ]     (pixel-averaged)

with T the transmission of the empty pipe per apparent height (four Fresnel surfaces
inside, the totally reflected glass band, the diffuser's acceptance of the turned
rays: `sim.optics.ray_tables`), L a quadratic back-light across the pipe per block
(linear parameters, solved exactly for each trial), G_sigma a Gaussian blur, a the
axis row (a line over the image: a0 + slope (u - u_c)), rho the inner radius in
pixels; the wall thickness (R_o / R_i), the diffuser's half-angle and edge are fitted
too. Levenberg-Marquardt on the nonlinear parameters with iteratively reweighted
residuals (dust, a specular stripe and the rod's ends are outliers). The fit
reports its relative residual so that the caller can fall back to edge detection
when the picture is not of this kind (e.g. `sim.camera.render_frame`'s idealised
glass bands).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from sim.camera import CameraModel
from sim.optics import Optics, ray_tables

FINE = 4
"""Sub-samples per pixel row of the model profile (before the blur)."""
PAD_X = 6.0
"""The transmission tables reach |h| = PAD_X R_i (1 beyond the glass)."""


@dataclass(frozen=True)
class WallFit:
    axis_row_px: float
    """Axis row at the centre column."""
    slope: float
    """Rows per column of the axis."""
    inner_radius_px: float
    blur_px: float
    outer_ratio: float
    """R_o / R_i."""
    diffuser_half_angle_deg: float
    diffuser_edge_deg: float
    defocus_px: float
    """Radius of the defocus disc (its line spread is a semicircle) besides the Gaussian."""
    relative_residual: float
    """Rms residual / mean level of the profiles (robust weights)."""
    dip_radius_px: float | None = None
    """Half the distance between the darkest rows next to the walls (the first guess)."""

    def camera(self, base: CameraModel, inner_diameter_m: float) -> CameraModel:
        """`base` with the fitted pixel size, axis, tilt and wall thickness."""
        s = inner_diameter_m / 2 / self.inner_radius_px
        return dataclasses.replace(
            base,
            field_length_m=s * base.width_px,
            pipe_inner_diameter_m=inner_diameter_m,
            wall_thickness_m=inner_diameter_m / 2 * (self.outer_ratio - 1),
            axis_row_px=self.axis_row_px,
            tilt_rad=math.atan(self.slope),
        )

    def optics(self) -> Optics:
        return Optics(
            diffuser_half_angle_deg=self.diffuser_half_angle_deg,
            diffuser_edge_deg=self.diffuser_edge_deg,
        )


@functools.lru_cache(maxsize=64)
def transmission_profile(
    base: CameraModel, outer_ratio: float, half_angle: float, edge: float
) -> tuple[np.ndarray, np.ndarray]:
    """(x, C): x = h / R_i (apparent height) and the antiderivatives C_k(x) of
    T(x) x^k, k = 0, 1, 2 (3, n), T the empty pipe's transmission (1 beyond the glass)."""
    ri = base.inner_radius_m
    cam = dataclasses.replace(base, wall_thickness_m=ri * (outer_ratio - 1))
    tab = ray_tables(
        cam, Optics(diffuser_half_angle_deg=half_angle, diffuser_edge_deg=max(edge, 0.5))
    )
    dx = tab.dh / ri
    x_in = tab.h0 / ri + dx * np.arange(tab.background.size)
    pad = int(math.ceil((PAD_X - x_in[-1]) / dx))
    x = np.concatenate(
        [x_in[0] - dx * np.arange(pad, 0, -1), x_in, x_in[-1] + dx * np.arange(1, pad + 1)]
    )
    t = np.concatenate([np.ones(pad), tab.background, np.ones(pad)])
    f = np.stack([t, t * x, t * x * x])
    mid = 0.5 * (f[:, 1:] + f[:, :-1]) * dx  # trapezoid rule
    return x, np.concatenate([np.zeros((3, 1)), np.cumsum(mid, axis=1)], axis=1)


def fit_walls(
    background: np.ndarray,
    base: CameraModel,
    *,
    axis_row_px: float,
    slope: float,
    inner_radius_px: float,
    block_px: int = 32,
    max_blocks: int = 10,
    columns: np.ndarray | None = None,
    iterations: int = 40,
    blur_px: float = 1.0,
) -> WallFit:
    """Fit the pipe model to `background` (module docstring), from a first guess."""
    bg = np.asarray(background, dtype=np.float64)
    height, width = bg.shape
    uc = (width - 1) / 2
    use = np.ones(width, bool) if columns is None else np.asarray(columns, bool)
    blocks, profiles = [], []
    starts = [
        c0
        for c0 in range(0, width - block_px + 1, block_px)
        if use[c0 : c0 + block_px].mean() >= 0.9
    ]
    if len(starts) > max_blocks:  # enough for a line: spread over the image
        starts = [
            starts[i] for i in np.linspace(0, len(starts) - 1, max_blocks).round().astype(int)
        ]
    for c0 in starts:
        blocks.append(c0 + (block_px - 1) / 2)
        # Dust only darkens: a high percentile over the block's columns ignores it.
        profiles.append(np.percentile(bg[:, c0 : c0 + block_px], 80, axis=1))
    if len(blocks) < 2:
        raise ValueError("fewer than 2 blocks of columns to fit the walls on")
    ub = np.asarray(blocks)
    prof = np.asarray(profiles)  # (B, H)
    ratio0 = base.outer_radius_m / base.inner_radius_m
    reach = int(math.ceil(inner_radius_px * ratio0 + 5))
    a_rows = axis_row_px + slope * (ub - uc)
    r0 = max(int(math.floor(a_rows.min())) - reach, 0)
    r1 = min(int(math.ceil(a_rows.max())) + reach, height - 1)
    rows = np.arange(r0, r1 + 1)
    data = prof[:, r0 : r1 + 1]
    n_rows = rows.size
    fine = (
        r0 - 0.5 + np.arange(n_rows * FINE) / FINE
    )  # (F,): index FINE // 2 of each row is its centre
    level = float(np.median(data))

    def model(p: np.ndarray) -> np.ndarray:
        a0, sl, rho, sigma, ratio, half, edge, disc = p
        x_tab, cum = transmission_profile(base, ratio, half, edge)
        a = a0 + sl * (ub - uc)  # (B,)
        # The pixel (box) average at fine positions, exactly from the antiderivatives:
        # mean over [v - 1/2, v + 1/2] of T(x) x^k, x = (a - v) / rho.
        x_hi = (a[:, None] - (fine[None, :] - 0.5)) / rho
        x_lo = (a[:, None] - (fine[None, :] + 0.5)) / rho
        basis = np.stack(
            [rho * (np.interp(x_hi, x_tab, c) - np.interp(x_lo, x_tab, c)) for c in cum],
            axis=1,
        )  # (B, 3, F)
        flat = basis.reshape(-1, basis.shape[-1]).astype(np.float32)
        k = _psf(sigma, disc)
        blurred = cv2.sepFilter2D(
            flat, -1, k, np.ones((1, 1), np.float32), borderType=cv2.BORDER_REPLICATE
        )
        pix = blurred.reshape(len(ub), 3, n_rows, FINE)[..., FINE // 2]  # at the pixel centres
        return pix.astype(np.float64)

    weights = np.ones_like(data)

    def residual(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pix = model(p)
        w = weights
        normal = np.einsum("bir,bjr,br->bij", pix, pix, w)
        rhs = np.einsum("bir,br,br->bi", pix, data, w)
        coef = np.linalg.solve(normal + 1e-9 * np.eye(3), rhs[..., None])[..., 0]
        fit = np.einsum("bir,bi->br", pix, coef)
        return data - fit, fit

    dip = _dip_radius(data, a_rows - r0)
    rho0 = dip or inner_radius_px
    lo = np.array([-np.inf, -0.2, 4.0, 0.1, 1.02, 5.0, 3.0, 0.0])
    hi = np.array([np.inf, 0.2, height, 6.0, 2.5, 85.0, 60.0, 8.0])
    steps = np.array([0.01, 1e-5, 0.01, 0.01, 1e-3, 0.1, 0.1, 0.02])

    def lm(p: np.ndarray, w: np.ndarray, iters: int) -> tuple[np.ndarray, np.ndarray]:
        nonlocal weights
        weights = w
        lam = 1e-2
        res, _ = residual(p)
        for _ in range(iters):
            sw = np.sqrt(weights).ravel()
            r = res.ravel() * sw
            jac = np.empty((r.size, p.size))
            for i in range(p.size):
                q = p.copy()
                q[i] += steps[i]
                jac[:, i] = -((residual(q)[0].ravel() * sw) - r) / steps[i]
            jtj = jac.T @ jac
            g = jac.T @ r
            improved = False
            for _ in range(8):
                delta = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), g)
                trial = np.clip(p + delta, lo, hi)
                tres, _ = residual(trial)
                if np.sum(weights * tres**2) < np.sum(weights * res**2):
                    p, res = trial, tres
                    lam = max(lam / 3, 1e-7)
                    improved = True
                    break
                lam *= 5
            if not improved or np.all(np.abs(delta) < 0.05 * steps):
                break
        return p, res

    def cost(res: np.ndarray) -> float:
        return float(np.sum(weights * res**2))

    # A few starts over the diffuser's angle (the one parameter with several minima).
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    for half, disc in ((30.0, 0.0), (45.0, 0.0), (60.0, 0.0), (45.0, 2.0)):
        start = np.array([axis_row_px, slope, rho0, blur_px, ratio0, half, 20.0, disc])
        p, res = lm(start, np.ones_like(data), 6)
        if best is None or cost(res) < best[0]:
            best = (cost(res), p, res)
    assert best is not None
    _, p, res = best
    for _ in range(3):  # reweight: Tukey's biweight at 4.7 robust sigmas, refit
        scale = 1.4826 * np.median(np.abs(res)) + 1e-6
        z = res / (4.7 * scale)
        p, res = lm(p, np.where(np.abs(z) < 1, (1 - z * z) ** 2, 0.0), iterations // 3)
    rel = float(np.sqrt(np.sum(weights * res**2) / max(weights.sum(), 1)) / level)
    return WallFit(
        axis_row_px=float(p[0]),
        slope=float(p[1]),
        inner_radius_px=float(p[2]),
        blur_px=float(p[3]),
        outer_ratio=float(p[4]),
        diffuser_half_angle_deg=float(p[5]),
        diffuser_edge_deg=float(p[6]),
        defocus_px=float(p[7]),
        relative_residual=rel,
        dip_radius_px=dip,
    )


def _psf(sigma: float, disc: float) -> np.ndarray:
    """The line spread on the fine grid: a Gaussian (sigma px) convolved with the
    projection of a defocus disc of radius `disc` px (a semicircle), float32 column."""
    s = max(sigma, 0.05) * FINE
    k = cv2.getGaussianKernel(2 * int(math.ceil(4 * s)) + 1, s)[:, 0]
    r = disc * FINE
    if r >= 1.0:
        x = np.arange(-int(math.ceil(r)), int(math.ceil(r)) + 1, dtype=float)
        semi = np.sqrt(np.maximum(r * r - x * x, 0.0))
        k = np.convolve(k, semi / semi.sum())
    return (k / k.sum()).astype(np.float32)[:, None]


def _dip_radius(data: np.ndarray, axis: np.ndarray) -> float | None:
    """Half the distance between the dark dips at the inner walls (the interior's
    transmission falls to 0 there), median over the blocks; None if not found."""
    radii = []
    for prof, a in zip(data, axis, strict=True):
        c = int(round(a))
        if not 2 < c < prof.size - 3:
            continue
        centre = prof[c]
        found = []
        for step in (-1, 1):
            i = c
            while 1 <= i + step < prof.size - 1:
                i += step
                if prof[i] < 0.85 * centre and prof[i] <= prof[i - 1] and prof[i] <= prof[i + 1]:
                    den = prof[i - 1] - 2 * prof[i] + prof[i + 1]
                    off = 0.5 * (prof[i - 1] - prof[i + 1]) / den if den > 0 else 0.0
                    found.append(i + float(np.clip(off, -0.5, 0.5)))
                    break
        if len(found) == 2:
            radii.append(0.5 * (found[1] - found[0]))
    return float(np.median(radii)) if radii else None
