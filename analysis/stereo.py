"""Two cameras, side and top, each calibrated on its own empty pipe: the rod's 3-D
centreline and theta(s, t) over the common field of view.

The side view measures the apparent height of the rod's silhouette middle, which
depends on its height z and (through the glass's refraction) on its depth y; the
top view measures the apparent lateral position, which depends on y and on its
depth -z. Neither alone gives a point (a side view cannot tell y from -y), both
together do: starting from depth 0, each view's silhouette model
(`CameraModel.silhouette_to_height`) is inverted with the other view's latest
estimate as its depth, a few times (the coupling is weak: a fixed point within
micrometres after 4 rounds). The points are kept inside the pipe (|(y, z)| at most
R_i - r); theta = atan2(y, -z) (z = -dr cos(theta), y = dr sin(theta)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.errors import AnalysisError
from analysis.tracking import TrackedProfile
from sim.camera import CameraModel


@dataclass(frozen=True)
class Reconstruction:
    """The rod seen by both cameras at the x of the side camera's columns."""

    x_m: np.ndarray
    y_m: np.ndarray
    """NaN where either view did not see the rod."""
    z_m: np.ndarray
    theta_rad: np.ndarray
    """Angle around the pipe from the bottom (0) through +y (pi / 2) to the top (pi)."""

    @property
    def centreline_m(self) -> np.ndarray:
        """(3, n) points, NaN where unseen."""
        return np.stack([self.x_m, self.y_m, self.z_m])


def reconstruct(
    side: TrackedProfile,
    side_camera: CameraModel,
    top: TrackedProfile,
    top_camera: CameraModel,
    rod_diameter_m: float,
    *,
    rounds: int = 4,
) -> Reconstruction:
    """The 3-D centreline from one side and one top frame taken at the same time."""
    if side.view != "side" or top.view != "top":
        raise AnalysisError(f"views {side.view!r} and {top.view!r}: need a side and a top view")
    if side_camera.view != "side" or top_camera.view != "top":
        raise AnalysisError("the cameras must be the side and the top camera, in that order")
    r = rod_diameter_m / 2
    u_side = np.arange(side.centre_row_px.size, dtype=float)
    x = side_camera.column_to_x(u_side)
    h_side = side_camera.row_to_apparent(side.centre_row_px, u_side)
    # The top view's apparent lateral position at the same x.
    u_top = top_camera.x_to_column(x)
    cols_top = np.arange(top.centre_row_px.size, dtype=float)
    row_top = np.interp(u_top, cols_top, top.centre_row_px, left=np.nan, right=np.nan)
    # Interpolation across an unseen neighbour would invent a position.
    left = np.clip(np.floor(u_top).astype(int), 0, cols_top.size - 1)
    right = np.clip(left + 1, 0, cols_top.size - 1)
    row_top[~(np.isfinite(top.centre_row_px[left]) & np.isfinite(top.centre_row_px[right]))] = (
        np.nan
    )
    h_top = top_camera.row_to_apparent(row_top, u_top)
    ok = np.isfinite(h_side) & np.isfinite(h_top)
    y = np.full(x.size, np.nan)
    z = np.full(x.size, np.nan)
    if ok.any():
        lim = side_camera.inner_radius_m - r
        yy = np.zeros(int(ok.sum()))
        zz = np.zeros_like(yy)
        for _ in range(rounds):
            zz = side_camera.silhouette_to_height(h_side[ok], r, np.clip(yy, -lim, lim))
            yy = top_camera.silhouette_to_height(h_top[ok], r, np.clip(-zz, -lim, lim))
        rad = np.hypot(yy, zz)
        scale = np.where(rad > lim, lim / np.maximum(rad, 1e-12), 1.0)
        y[ok], z[ok] = yy * scale, zz * scale
    theta = np.arctan2(y, -z)
    return Reconstruction(x_m=x, y_m=y, z_m=z, theta_rad=theta)


def rms_distance_m(rec: Reconstruction, centreline_m: np.ndarray) -> float:
    """Rms distance (m) in the cross-section from the reconstructed points to the true
    centreline at the same x (the truth interpolated along x, which must increase)."""
    pts = np.asarray(centreline_m, float)
    ok = np.isfinite(rec.y_m) & (rec.x_m > pts[0].min()) & (rec.x_m < pts[0].max())
    if not ok.any():
        raise AnalysisError("no column seen by both cameras inside the true centreline's span")
    ty = np.interp(rec.x_m[ok], pts[0], pts[1])
    tz = np.interp(rec.x_m[ok], pts[0], pts[2])
    return float(np.sqrt(np.mean((rec.y_m[ok] - ty) ** 2 + (rec.z_m[ok] - tz) ** 2)))
