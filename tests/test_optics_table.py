"""The tabulated glass renderer (sim.optics_table, the live twin's "glass" optics) against
the ray tracer it tabulates (sim.optics.render): the same rods, tracked by the same tracker
calibrated on sim.optics' empty pipe, must come out at the same rows and widths."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from analysis.tracking import Tracker
from sim import optics
from sim.camera import CameraModel
from sim.optics_table import GlassRenderer
from sim.presets import DEFAULT

D_ROD = DEFAULT.rod.diameter_m
DR = DEFAULT.dr_m


def camera(view: str = "side") -> CameraModel:
    s = 0.305 / 1280  # the default pixel size, 76 mm of pipe
    return CameraModel(view=view, width_px=320, height_px=256, field_length_m=320 * s)


def rods(cam: CameraModel) -> dict[str, np.ndarray]:
    x = np.linspace(-0.02, cam.field_start_m + cam.field_length_m + 0.02, 300)
    thetas = {
        "rest": np.zeros_like(x),
        "top": np.full_like(x, math.pi),
        "helix": 2 * np.pi * x / 0.08,  # slopes up to 0.35 in the view
    }
    return {k: np.stack([x, DR * np.sin(t), -DR * np.cos(t)]) for k, t in thetas.items()}


CASES = [  # (view, effect, strength index, rms px, max px, empty pipe: mean and max DN)
    ("side", "fresnel", 0, 0.05, 0.15, 0.2, 2),
    ("side", "dust", 1, 0.10, 0.7, 0.2, 2),
    # the roll rotates the finished picture (bilinear): single pixels at the glass band's
    # sharp edges differ by up to 50 DN, the rows the tracker reads do not
    ("side", "roll", 1, 0.06, 0.2, 0.5, 60),
    ("top", "shading", 0, 0.05, 0.15, 0.2, 2),
]


@pytest.mark.parametrize("view,effect,k,rms_px,max_px,empty_mean,empty_max", CASES)
def test_tabulated_frames_track_like_the_ray_traced_ones(
    view, effect, k, rms_px, max_px, empty_mean, empty_max
):
    cam = camera(view)
    o = dataclasses.replace(optics.EFFECTS[effect][k], noise_dn=0.0, shot_noise=0.0)
    table = GlassRenderer(cam, o, D_ROD)
    scene = optics.make_scene(cam, o)
    rng = np.random.default_rng(0)
    tracker = Tracker.from_background_frames(
        [optics.render(scene, None, D_ROD, rng)], cam.pipe_inner_diameter_m,
        rod_diameter_m=D_ROD, nominal=cam,
    )  # fmt: skip
    # the empty pipe itself: the static maps are sim.optics' own
    empty = np.abs(table.render(None, rng).astype(int) - optics.render(scene, None, D_ROD, rng))
    assert np.mean(empty) < empty_mean and np.max(empty) <= empty_max
    for name, rod in rods(cam).items():
        a = tracker.track(optics.render(scene, rod, D_ROD, rng))
        b = tracker.track(table.render(rod, rng))
        both = a.valid & b.valid
        assert both.sum() > 200, name
        d = a.centre_row_px[both] - b.centre_row_px[both]
        assert np.sqrt(np.mean(d**2)) < rms_px, (name, np.sqrt(np.mean(d**2)))
        assert np.max(np.abs(d)) < max_px, (name, np.max(np.abs(d)))
        # widths (what the top view's refraction cue reads) within 0.1 px on average
        dw = a.width_px[both] - b.width_px[both]
        assert abs(np.mean(dw)) < 0.1, (name, np.mean(dw))


def test_motion_blur_smears_the_rod_along_x_as_the_ray_tracer_does():
    cam = camera()
    o = dataclasses.replace(optics.EFFECTS["motion"][2], noise_dn=0.0, shot_noise=0.0)
    table = GlassRenderer(cam, o, D_ROD)
    scene = optics.make_scene(cam, o)
    rng = np.random.default_rng(0)
    rod = rods(cam)["helix"]
    a = optics.render(scene, rod, D_ROD, rng).astype(float)
    b = table.render(rod, rng).astype(float)
    still = GlassRenderer(cam, dataclasses.replace(o, speed_m_s=0.0), D_ROD).render(rod, rng)
    # the smeared picture (14 px of travel) is nearer the ray tracer's than the still one
    assert np.abs(a - b).mean() < 0.5 * np.abs(a - still.astype(float)).mean()
    tracker = Tracker.from_background_frames(
        [optics.render(scene, None, D_ROD, rng)], cam.pipe_inner_diameter_m,
        rod_diameter_m=D_ROD, nominal=cam,
    )  # fmt: skip
    pa, pb = tracker.track(a.astype(np.uint8)), tracker.track(b.astype(np.uint8))
    ok = pa.valid & pb.valid
    assert np.sqrt(np.mean((pa.centre_row_px[ok] - pb.centre_row_px[ok]) ** 2)) < 0.08


def test_the_live_twin_draws_with_the_optics_its_config_names():
    from rig.live_twin import FrameRenderer, GlassFrameRenderer, frame_renderer

    cam = dataclasses.replace(camera(), height_px=128)
    rod = rods(cam)["helix"]
    ideal = frame_renderer(cam, D_ROD, optics="ideal")
    glass = frame_renderer(cam, D_ROD, optics="glass", optics_model=optics.BASE)
    rays = frame_renderer(cam, D_ROD, optics="glass_rays", optics_model=optics.BASE)
    assert isinstance(ideal, FrameRenderer) and isinstance(glass, GlassFrameRenderer)
    frames = [r.render(rod) for r in (ideal, glass, rays)]
    assert all(f.shape == (128, 320) and f.dtype == np.uint8 for f in frames)
    # the glass pictures agree with each other (noise averaged out over 9 x 9 px), not
    # with the idealised one
    import cv2

    g, r, i = (cv2.blur(f.astype(np.float32), (9, 9)) for f in frames[1:] + frames[:1])
    assert np.abs(g - r).mean() < 1.0 < 4.0 < np.abs(g - i).mean()
    with pytest.raises(ValueError, match="allowed values"):
        frame_renderer(cam, D_ROD, optics="fog")
