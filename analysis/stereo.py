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

`reconstruct_recording` does it for every frame of a two-camera recording (the rig's
camera.top_camera: side frames on /camera/image, top frames on /camera/top/image),
each camera calibrated on its own empty pipe, and compares with the recorded rod
(/rod/shape, which the virtual rig records at each frame's time): `lockup stereo`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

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


class SilhouetteInverse:
    """`CameraModel.silhouette_to_height` of one camera and rod, tabulated: the silhouette
    middle's apparent height over a grid of (height p, depth q) inside the reach of the
    rod's axis (801 heights x 65 depths), inverted along p by linear interpolation and
    blended between the two depths around q (20 times faster than the Newton solve per
    point; within 0.5 um of it)."""

    def __init__(self, camera: CameraModel, radius_m: float, n_p: int = 801, n_q: int = 65):
        lim = (camera.inner_radius_m - radius_m) * (1 - 1e-9)
        self.lim = lim
        self.q = np.linspace(-lim, lim, n_q)
        # each depth's heights reach as far as the neighbouring depth nearer the axis (the
        # blend between the two needs both; a little beyond the axis's reach, still inside)
        inner = np.maximum(np.abs(self.q) - (self.q[1] - self.q[0]), 0.0)
        reach = np.sqrt(np.maximum(lim**2 - inner**2, 0.0))
        frac = np.linspace(-1.0, 1.0, n_p)
        self.p = reach[:, None] * frac[None, :]
        qq = np.broadcast_to(self.q[:, None], self.p.shape)
        pts_p, pts_q = self.p.ravel(), qq.ravel()
        if camera.view == "side":  # p = z, q = y
            y, z = pts_q, pts_p
        else:  # p = y, q = -z
            y, z = pts_p, -pts_q
        x = np.full(y.size, camera.column_to_x(camera.centre_column))
        u, v, _ = camera.project_tube(np.stack([x, y, z]), radius_m)
        self.h = camera.row_to_apparent(v, u).reshape(self.p.shape)

    def __call__(self, h_mid_m: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        h = np.asarray(h_mid_m, float)
        q = np.clip(np.asarray(depth_m, float), -self.lim, self.lim)
        f = (q - self.q[0]) / (self.q[1] - self.q[0])
        i = np.clip(f.astype(int), 0, self.q.size - 2)
        w = np.clip(f - i, 0.0, 1.0)
        out = np.zeros_like(h)
        for k in np.unique(i):
            sel = i == k
            lo = np.interp(h[sel], self.h[k], self.p[k])
            hi = np.interp(h[sel], self.h[k + 1], self.p[k + 1])
            out[sel] = lo * (1 - w[sel]) + hi * w[sel]
        return out


def reconstruct(
    side: TrackedProfile,
    side_camera: CameraModel,
    top: TrackedProfile,
    top_camera: CameraModel,
    rod_diameter_m: float,
    *,
    rounds: int = 4,
    inverses: tuple[SilhouetteInverse, SilhouetteInverse] | None = None,
) -> Reconstruction:
    """The 3-D centreline from one side and one top frame taken at the same time.
    `inverses`: the two cameras' tabulated `SilhouetteInverse` (side, top), for many
    frames; default: `CameraModel.silhouette_to_height`."""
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
            if inverses is None:
                zz = side_camera.silhouette_to_height(h_side[ok], r, np.clip(yy, -lim, lim))
                yy = top_camera.silhouette_to_height(h_top[ok], r, np.clip(-zz, -lim, lim))
            else:
                zz = inverses[0](h_side[ok], np.clip(yy, -lim, lim))
                yy = inverses[1](h_top[ok], np.clip(-zz, -lim, lim))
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


# ---------------------------------------------------------------------------------------
# From a two-camera recording
# ---------------------------------------------------------------------------------------

TIP_MARGIN_PX = 2.0
"""Columns this close to the rod's tip or to the injector are left out of the comparison
with the true rod (the silhouette's end cap is not a cross-section)."""


@dataclass(frozen=True)
class StereoRun:
    """theta(x, t) and the 3-D centreline over the field of view, per side-camera frame of
    one run of a two-camera recording, and their errors against the recording's rod."""

    t_ns: np.ndarray
    """(k,) the side frames' times."""
    injected_length_m: np.ndarray
    """(k,)"""
    x_m: np.ndarray
    """(n,) x of the side camera's columns."""
    y_m: np.ndarray
    """(k, n) NaN where either camera did not see the rod."""
    z_m: np.ndarray
    theta_rad: np.ndarray
    """(k, n) angle around the pipe from the bottom (0) through +y to the top (pi)."""
    s_m: np.ndarray
    """(k, n) arc length along the reconstructed centreline from the first seen column
    plus that column's x (the rod's length from the injector, if it runs straight to it)."""
    rms_mm: np.ndarray
    """(k,) rms distance in the cross-section to the recorded rod at the frame's time
    (NaN: no recorded rod then, or it doubles back in view)."""
    theta_rms_rad: np.ndarray
    """(k,) rms of theta's error against the recorded rod (same columns)."""
    side_camera: CameraModel
    top_camera: CameraModel

    @property
    def compared(self) -> np.ndarray:
        return np.isfinite(self.rms_mm)

    def summary(self) -> dict[str, float]:
        """Pooled rms over the compared frames (mm, rad), their worst and their count."""
        ok = self.compared
        seen = np.isfinite(self.y_m)
        out = {
            "frames": float(self.t_ns.size),
            "frames_compared": float(ok.sum()),
            "columns_seen_fraction": float(seen.mean()) if seen.size else 0.0,
        }
        if ok.any():
            out["rms_mm"] = float(np.sqrt(np.mean(self.rms_mm[ok] ** 2)))
            out["max_frame_rms_mm"] = float(np.max(self.rms_mm[ok]))
            out["theta_rms_rad"] = float(np.sqrt(np.mean(self.theta_rms_rad[ok] ** 2)))
        return out


def _truth_errors(
    rec: Reconstruction, centreline_m: np.ndarray, margin_m: float
) -> tuple[float, float]:
    """(rms distance m, theta rms rad) against a true centreline; NaN when it doubles back
    in view or no column is comparable."""
    pts = np.asarray(centreline_m, float)
    pts = pts[:, pts[0] > 0] if np.any(pts[0] > 0) else pts[:, :0]
    if pts.shape[1] < 2 or np.any(np.diff(pts[0]) <= 0):
        return math.nan, math.nan
    lo, hi = max(pts[0, 0], 0.0) + margin_m, pts[0, -1] - margin_m
    ok = np.isfinite(rec.y_m) & (rec.x_m > lo) & (rec.x_m < hi)
    if not ok.any():
        return math.nan, math.nan
    ty = np.interp(rec.x_m[ok], pts[0], pts[1])
    tz = np.interp(rec.x_m[ok], pts[0], pts[2])
    dist = np.sqrt(np.mean((rec.y_m[ok] - ty) ** 2 + (rec.z_m[ok] - tz) ** 2))
    dth = np.angle(np.exp(1j * (rec.theta_rad[ok] - np.arctan2(ty, -tz))))
    return float(dist), float(np.sqrt(np.mean(dth**2)))


def _arc_length(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    seen = np.isfinite(y)
    out = np.full(x.size, np.nan)
    idx = np.flatnonzero(seen)
    if idx.size == 0:
        return out
    xs, ys, zs = x[idx], y[idx], z[idx]
    step = np.sqrt(np.diff(xs) ** 2 + np.diff(ys) ** 2 + np.diff(zs) ** 2)
    out[idx] = xs[0] + np.concatenate([[0.0], np.cumsum(step)])
    return out


def reconstruct_recording(
    source: Any,
    *,
    run: int = 0,
    every: int = 1,
    progress: bool = False,
) -> StereoRun:
    """The rod's 3-D centreline per frame of a two-camera recording (side camera on
    /camera/image, top camera on /camera/top/image, "camera" and "camera_top" metadata).

    Each camera is calibrated on its own empty pipe (the frames before injection); each
    side frame (every `every`-th) is paired with its top frame: the same frame number when
    the "camera_top" metadata says the cameras share a trigger (the virtual rig's), else
    the top frame nearest in time (within half a period); both are tracked and
    `reconstruct`ed. Where the recording holds rod shapes (a virtual-rig or simulated
    recording) the reconstruction is compared with the shape at the frame's exposure: the
    virtual rig records one per side frame at its exposure time, which is the frame's
    device stamp (the emulated camera's clock is the rig's; the recorded stamp is the
    host's map of it, which a lagging twin delays).
    """
    from tqdm import tqdm

    from analysis.pipeline import case_of, list_runs, open_recording
    from analysis.tracking import Tracker
    from sim.recording import channels as ch

    if int(every) != every or every < 1:
        raise AnalysisError(f"every = {every!r}: allowed range [1, inf) (integer)")
    with open_recording(source) as reader:
        case = case_of(reader)
        runs = list_runs(reader)
        if not 0 <= run < len(runs):
            raise AnalysisError(f"run = {run}: allowed range [0, {len(runs) - 1}]")
        span = runs[run]
        meta = reader.metadata
        if ch.METADATA_CAMERA_TOP not in meta or not reader.message_count(ch.TOP_FRAMES.key):
            raise AnalysisError(
                f'{reader.path}: no top camera (/camera/top/image and its "camera_top" '
                "metadata): a 3-D centreline needs the side and the top view"
            )
        trackers = {}
        for key, record in ((ch.FRAMES.key, ch.METADATA_CAMERA), (ch.TOP_FRAMES.key, ch.METADATA_CAMERA_TOP)):  # fmt: skip
            nominal = CameraModel.from_metadata(meta.get(record, {}))
            want = "side" if key == ch.FRAMES.key else "top"
            if nominal.view != want:
                raise AnalysisError(
                    f"{reader.path}: the {record!r} camera looks from the {nominal.view}: "
                    f"a two-camera recording has the side camera first and the top camera second"
                )
            empty = [_grey(f.image) for f in reader.frames(span.start_ns, span.inject_ns, channel=key)]  # fmt: skip
            if not empty:
                raise AnalysisError(
                    f"{reader.path}: no {want}-camera frame of the empty pipe before injection "
                    "to calibrate on"
                )
            trackers[key] = Tracker.from_background_frames(
                empty, case.pipe.inner_diameter_m, rod_diameter_m=case.rod.diameter_m,
                nominal=nominal,
            )  # fmt: skip
        side_t, side_seq, side_dev, side_img = [], [], [], []
        for k, f in enumerate(reader.frames(span.inject_ns, span.end_ns + 1)):
            if k % every == 0:
                side_t.append(f.t_ns)
                side_seq.append(f.sequence)
                side_dev.append(f.device_t_ns if f.device_t_ns is not None else f.t_ns)
                side_img.append(f.image)
        top_frames = list(
            reader.frames(span.inject_ns, span.end_ns + 1, decode=False, channel=ch.TOP_FRAMES.key)
        )
        shapes = list(reader.rods(span.inject_ns, span.end_ns + 1))
        shape_t = np.array([s.t_ns for s in shapes], dtype=np.int64)
        st = np.array(side_t, dtype=np.int64)
        lengths = reader.injected_length_at(st) if st.size else np.empty(0)
        half_period = 0.5e9 / float(ch.TOP_FRAMES.nominal_rate_hz or 59.94)
        pair = np.full(st.size, -1)
        if meta[ch.METADATA_CAMERA_TOP].get("trigger") == "camera":
            # cameras on one trigger: frame k of each is the same exposure
            by_seq = {f.sequence: k for k, f in enumerate(top_frames)}
            pair = np.array([by_seq.get(q, -1) for q in side_seq], dtype=np.int64)
        elif top_frames:  # the top frame nearest in time, within half a period
            top_t = np.array([f.t_ns for f in top_frames], dtype=np.int64)
            j = np.clip(np.searchsorted(top_t, st), 1, max(top_t.size - 1, 1))
            j0 = np.where(np.abs(top_t[j - 1] - st) <= np.abs(top_t[j] - st), j - 1, j)
            pair = np.where(np.abs(top_t[j0] - st) <= half_period, j0, -1)
        wanted = {int(pair[i]): i for i in range(st.size) if pair[i] >= 0}
        top_img: dict[int, np.ndarray] = {}
        for k, f in enumerate(reader.frames(span.inject_ns, span.end_ns + 1, channel=ch.TOP_FRAMES.key)):  # fmt: skip
            if k in wanted and f.image is not None:
                top_img[k] = f.image
    side_tr, top_tr = trackers[ch.FRAMES.key], trackers[ch.TOP_FRAMES.key]
    side_cam, top_cam = side_tr.camera, top_tr.camera
    d = case.rod.diameter_m
    n = side_cam.width_px
    k_frames = st.size
    ys, zs, th, ss = (np.full((k_frames, n), np.nan) for _ in range(4))
    rms = np.full(k_frames, np.nan)
    th_rms = np.full(k_frames, np.nan)
    x_cols = side_cam.column_to_x(np.arange(n, dtype=float))
    margin = TIP_MARGIN_PX * side_cam.pixel_size_m
    inverses = (SilhouetteInverse(side_cam, d / 2), SilhouetteInverse(top_cam, d / 2))
    frames = tqdm(range(k_frames), desc="stereo", unit="frame", disable=not progress, leave=False)
    for i in frames:
        if pair[i] < 0 or int(pair[i]) not in top_img:
            continue
        rec = reconstruct(
            side_tr.track(_grey(side_img[i])), side_cam,
            top_tr.track(_grey(top_img[int(pair[i])])), top_cam, d, inverses=inverses,
        )  # fmt: skip
        ys[i], zs[i], th[i] = rec.y_m, rec.z_m, rec.theta_rad
        ss[i] = _arc_length(rec.x_m, rec.y_m, rec.z_m)
        if shape_t.size:
            t_exp = side_dev[i]
            near = int(np.argmin(np.abs(shape_t - t_exp)))
            if abs(int(shape_t[near]) - int(t_exp)) <= half_period:
                dist, dth = _truth_errors(rec, shapes[near].centreline_m, margin)
                rms[i], th_rms[i] = dist * 1e3, dth
    return StereoRun(
        t_ns=st,
        injected_length_m=np.asarray(lengths, dtype=float),
        x_m=x_cols,
        y_m=ys,
        z_m=zs,
        theta_rad=th,
        s_m=ss,
        rms_mm=rms,
        theta_rms_rad=th_rms,
        side_camera=side_cam,
        top_camera=top_cam,
    )


def _grey(image: np.ndarray | None) -> np.ndarray:
    if image is None:
        raise AnalysisError("frame read without pixels")
    return image if image.ndim == 2 else image.mean(axis=2).astype(np.uint8)


def save_npz(result: StereoRun, path: Any, *, overwrite: str = "refuse") -> Any:
    """theta(x, t), s and the centreline as a NumPy .npz (published atomically)."""
    from sim.recording.files import atomic_output

    with atomic_output(path, overwrite=overwrite) as (final, fh):  # type: ignore[arg-type]
        np.savez_compressed(
            fh,
            t_ns=result.t_ns,
            injected_length_m=result.injected_length_m,
            x_m=result.x_m,
            y_m=result.y_m,
            z_m=result.z_m,
            theta_rad=result.theta_rad,
            s_m=result.s_m,
            rms_mm=result.rms_mm,
            theta_rms_rad=result.theta_rms_rad,
        )
    return final


@dataclass(frozen=True)
class StereoOnset:
    """Helical initiation from the 3-D centreline: the engine's rule on the reconstructed
    rod (`sim.events.helical_initiation`: the first of 3 frames in a row in which
    `min_columns` neighbouring columns all lie above top_height_fraction dr)."""

    found: bool
    frame_index: int | None
    """Index among `StereoRun.t_ns` of the first frame at the top."""
    t_ns: int | None
    """Sub-frame crossing time (the side frames' recorded stamps)."""
    injected_length_m: float | None
    height_m: np.ndarray
    """(k,) per frame: the highest z that `min_columns` neighbouring columns all reach."""


def stereo_onset(
    result: StereoRun,
    top_height_m: float,
    injected_length_at: Any = None,
    *,
    min_columns: int = 5,
) -> StereoOnset:
    """The onset in a `reconstruct_recording` result (every frame: `every=1`), with the
    simulator's criterion z >= top_height_m in world coordinates (`top_height_m`:
    `analysis.pipeline.top_height_m(case)`)."""
    from sim.events import helical_initiation

    z = np.where(np.isfinite(result.z_m), result.z_m, -np.inf)
    if z.shape[1] < min_columns or z.shape[0] == 0:
        return StereoOnset(False, None, None, None, np.full(z.shape[0], np.nan))
    windows = np.lib.stride_tricks.sliding_window_view(z, min_columns, axis=1).min(axis=2)
    height = windows.max(axis=1)
    height = np.where(np.isfinite(height), height, np.nan)
    crossing = helical_initiation(result.t_ns, height, top_height_m)
    if crossing is None:
        return StereoOnset(False, None, None, None, height)
    length = None
    if injected_length_at is not None:
        length = float(np.asarray(injected_length_at(np.array([crossing.t_ns]))).reshape(-1)[0])
    return StereoOnset(True, crossing.index, crossing.t_ns, length, height)
