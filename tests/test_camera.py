"""The shared camera model (mapping, refraction) and the renderer."""

import math

import numpy as np
import pytest

from sim.camera import (
    CameraModel,
    Lighting,
    decode_jpeg,
    encode_jpeg,
    render_background,
    render_frame,
    rod_coverage,
    static_scene,
)
from sim.errors import ConfigError, RecordingError
from sim.presets import DEFAULT

ROD_D = DEFAULT.rod.diameter_m
DR = DEFAULT.dr_m


def wall_shape(theta: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(3, n) centreline lying on the wall at angle theta from the bottom."""
    return np.stack([x, DR * np.sin(theta), -DR * np.cos(theta)])


X = np.linspace(-0.02, 0.32, 1500)
SHAPES = {
    "resting": np.zeros_like(X),
    "top": np.full_like(X, math.pi),
    "side": np.full_like(X, math.pi / 2),
    "sinusoid": 2.6 * np.sin(2 * np.pi * X / DEFAULT.wavelength_m),
    "helix": 2 * np.pi * X / 0.08,
}


def trace_snell(cam: CameraModel, h: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Vector Snell's law through the wall for the ray entering at apparent height h:
    the interior ray as (point, direction) in (depth q, height p), None on total
    internal reflection. Independent of the closed form in sim.camera."""

    def hit(o: np.ndarray, d: np.ndarray, radius: float) -> np.ndarray:
        b = o @ d
        c = o @ o - radius**2
        return o + (-b - math.sqrt(b * b - c)) * d

    def refract(d: np.ndarray, normal: np.ndarray, eta: float) -> np.ndarray | None:
        cos_i = -normal @ d
        k = 1 - eta**2 * (1 - cos_i**2)
        if k < 0:
            return None
        return eta * d + (eta * cos_i - math.sqrt(k)) * normal

    n = cam.refractive_index
    o = np.array([-1.0, h])
    d = np.array([1.0, 0.0])
    p1 = hit(o, d, cam.outer_radius_m)
    d1 = refract(d, p1 / np.linalg.norm(p1), 1 / n)
    assert d1 is not None
    p2 = hit(p1, d1, cam.inner_radius_m)
    d2 = refract(d1, p2 / np.linalg.norm(p2), n)
    return None if d2 is None else (p2, d2)


def test_validation_names_the_field():
    with pytest.raises(ConfigError, match=r"camera.view = 'front': allowed values"):
        CameraModel(view="front")
    with pytest.raises(ConfigError, match=r"camera.field_length_m = -0.3: allowed range \(0"):
        CameraModel(field_length_m=-0.3)
    with pytest.raises(ConfigError, match=r"camera.width_px = 12.5"):
        CameraModel(width_px=12.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"camera.pipe_inner_diameter_m = 0.0336: the pipe"):
        CameraModel(pipe_inner_diameter_m=33.6e-3, height_px=128)
    with pytest.raises(ConfigError, match=r"camera.refractive_index = 0.9"):
        CameraModel(refractive_index=0.9)


def test_pixel_mapping_without_refraction_is_orthographic():
    cam = CameraModel(refraction=False, axis_row_px=100.25, tilt_rad=0.01)
    s = cam.pixel_size_m
    pts = np.array([[0.0, 0.1, 0.25], [0.002, -0.001, 0.0], [-0.003, 0.0, 0.004]])
    u, v = cam.world_to_pixel(pts)
    np.testing.assert_allclose(u, (pts[0] - cam.field_start_m) / s - 0.5)
    np.testing.assert_allclose(v, 100.25 + math.tan(0.01) * (u - 639.5) - pts[2] / s)
    np.testing.assert_allclose(cam.column_to_x(u), pts[0])
    np.testing.assert_allclose(cam.row_to_height(v, u), pts[2], atol=1e-15)
    top = CameraModel(view="top", refraction=False)
    np.testing.assert_allclose(top.world_to_pixel(pts)[1], top.axis_row - pts[1] / s)


@pytest.mark.parametrize("h_over_ri", [-0.99, -0.7, -0.3, 0.1, 0.5, 0.9, 0.999])
def test_deflection_matches_a_vector_snell_trace(h_over_ri):
    cam = CameraModel()
    h = h_over_ri * cam.inner_radius_m
    traced = trace_snell(cam, h)
    assert traced is not None
    point, direction = traced
    alpha = cam.deflection_rad(np.array(h))
    assert math.atan2(direction[1], direction[0]) == pytest.approx(float(alpha), abs=1e-9)
    # The interior line keeps Bouguer's invariant: distance |h| from the axis.
    assert abs(point[0] * direction[1] - point[1] * direction[0]) == pytest.approx(abs(h), rel=1e-9)


def test_apparent_interior_ends_exactly_at_the_inner_wall():
    cam = CameraModel()
    assert trace_snell(cam, 0.9999 * cam.inner_radius_m) is not None
    assert trace_snell(cam, 1.0001 * cam.inner_radius_m) is None  # totally reflected


def test_refraction_is_mirror_symmetric_and_invertible():
    cam = CameraModel()
    rng = np.random.default_rng(3)
    radius = rng.uniform(0, 0.98 * cam.inner_radius_m, 200)
    angle = rng.uniform(-math.pi, math.pi, 200)
    p, q = radius * np.cos(angle), radius * np.sin(angle)
    h = cam.apparent_height(p, q)
    np.testing.assert_allclose(cam.apparent_height(-p, q), -h, atol=1e-15)
    np.testing.assert_allclose(cam.height_from_apparent(h, q), p, atol=1e-12)
    assert np.all(np.abs(h) < cam.inner_radius_m)
    # The effect is real: points nearer the camera look higher than far ones.
    near, far = (
        cam.apparent_height(np.array(3e-3), np.array(-3e-3)),
        cam.apparent_height(np.array(3e-3), np.array(3e-3)),
    )
    assert near > 3e-3 > far


def test_top_contact_is_the_mirror_image_of_the_resting_rod():
    cam = CameraModel()
    rest = wall_shape(np.zeros(5), np.linspace(0.05, 0.25, 5))
    top = wall_shape(np.full(5, math.pi), np.linspace(0.05, 0.25, 5))
    _, v_rest, _ = cam.project_tube(rest, ROD_D / 2)
    _, v_top, _ = cam.project_tube(top, ROD_D / 2)
    np.testing.assert_allclose(v_rest + v_top, 2 * cam.axis_row, atol=1e-9)


def test_silhouette_inverse_recovers_the_height():
    cam = CameraModel()
    theta = np.linspace(0, 2 * math.pi, 50)
    pts = wall_shape(theta, np.full(50, 0.1))
    u, v, _ = cam.project_tube(pts, ROD_D / 2)
    p = cam.silhouette_to_height(cam.row_to_apparent(v, u), ROD_D / 2, pts[1])
    np.testing.assert_allclose(p, pts[2], atol=1e-9)


def silhouette_rows(image_cover: np.ndarray) -> np.ndarray:
    """Per column, the centroid row of a coverage map (NaN where empty)."""
    rows = np.arange(image_cover.shape[0])[:, None]
    total = image_cover.sum(axis=0)
    with np.errstate(invalid="ignore"):
        return np.where(total > 1, (image_cover * rows).sum(axis=0) / total, np.nan)


@pytest.mark.parametrize("view", ["side", "top"])
@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_rendered_rod_matches_projected_centreline_within_a_pixel(view, shape):
    cam = CameraModel(view=view)
    pts = wall_shape(SHAPES[shape], X)
    cover = rod_coverage(cam, pts, ROD_D)
    measured = silhouette_rows(cover)
    cols = np.arange(cam.width_px)
    u, v = cam.world_to_pixel(pts)
    projected = np.interp(cols, u, v)
    # Columns wholly inside the field, away from the cap at the end of the drawn rod.
    inside = (cam.column_to_x(cols - 0.5) > 0.002) & np.isfinite(measured)
    assert inside.sum() > 1200
    err = measured[inside] - projected[inside]
    assert np.max(np.abs(err)) < 1.0
    # ... and the silhouette's middle of project_tube to a small fraction of one.
    _, v_mid, _ = cam.project_tube(pts, ROD_D / 2)
    assert np.max(np.abs(measured[inside] - np.interp(cols, u, v_mid)[inside])) < 0.1


def test_nodes_upstream_of_the_injector_are_not_drawn():
    cam = CameraModel(field_start_m=-0.02, field_length_m=0.32)
    upstream = wall_shape(np.zeros(50), np.linspace(-0.015, -0.001, 50))
    assert rod_coverage(cam, upstream, ROD_D).max() == 0.0


def test_rendered_frame_shows_pipe_injector_and_rod():
    cam = CameraModel()
    rng = np.random.default_rng(0)
    bg = render_background(cam, rng, noise=0.0, blur_px=0.0).astype(float)
    scene = static_scene(cam)
    assert bg.shape == (256, 1280)
    axis = int(round(cam.axis_row))
    r_px = cam.inner_radius_m / cam.pixel_size_m
    interior = bg[axis, 600]
    band = bg[int(round(cam.axis_row - r_px - 2)), 600]
    assert band < 0.6 * interior  # the glass wall is darker than the interior
    assert bg[axis, 5] < 0.2 * interior  # the injector face at x < 0
    assert np.allclose(scene, static_scene(cam))  # cached and deterministic
    frame = render_frame(cam, wall_shape(np.zeros_like(X), X), ROD_D, rng, noise=0.0)
    row = int(round(cam.axis_row + DR / cam.pixel_size_m))
    assert frame[row, 600] < 0.3 * interior  # the rod is dark against the back-light


def test_noise_and_blur_are_what_was_asked():
    cam = CameraModel()
    clean = render_background(cam, np.random.default_rng(0), noise=0.0, blur_px=0.0)
    noisy = render_background(cam, np.random.default_rng(0), noise=3.0, blur_px=0.0)
    diff = noisy.astype(float) - clean
    assert 2.7 < diff[:, 100:].std() < 3.3
    blurred = render_background(cam, np.random.default_rng(0), noise=0.0, blur_px=2.0)
    assert (
        np.abs(np.diff(blurred.astype(float), axis=0)).max()
        < np.abs(np.diff(clean.astype(float), axis=0)).max()
    )
    with pytest.raises(ConfigError, match="camera.noise = -1"):
        render_background(cam, np.random.default_rng(0), noise=-1)


def test_jpeg_round_trip_and_bad_bytes():
    cam = CameraModel()
    img = render_frame(cam, wall_shape(SHAPES["sinusoid"], X), ROD_D, np.random.default_rng(1))
    data = encode_jpeg(img, 90)
    assert data[:2] == b"\xff\xd8"
    back = decode_jpeg(data)
    assert back.shape == img.shape and back.dtype == np.uint8
    assert np.abs(back.astype(float) - img).mean() < 1.5
    with pytest.raises(RecordingError, match="not a decodable JPEG"):
        decode_jpeg(b"not a jpeg")


def test_metadata_and_dict_round_trip():
    cam = CameraModel(view="top", axis_row_px=120.5, tilt_rad=-0.003, refraction=False)
    assert CameraModel.from_metadata(cam.to_metadata()) == cam
    assert CameraModel.from_metadata({**cam.to_metadata(), "jpeg_quality": "75"}) == cam
    assert CameraModel.from_dict(cam.to_dict()) == cam
    assert CameraModel.from_metadata(CameraModel().to_metadata()) == CameraModel()
    with pytest.raises(ConfigError, match="camera.zoom: unknown key"):
        CameraModel.from_dict({"zoom": 2})
    assert CameraModel.for_case(DEFAULT).pipe_inner_diameter_m == 12e-3


def test_lighting_validation():
    with pytest.raises(ConfigError, match="camera.lighting.rod_opacity = 1.5"):
        Lighting(rod_opacity=1.5)
