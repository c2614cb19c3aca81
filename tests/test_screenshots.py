"""Each kind of .rrd (review, review cut at helical initiation, replay, comparison of
runs) opened in rerun's own viewer under Xvfb and saved as a PNG; what the window
shows is checked by colour: the plots hold the curves (not a window of noise around
the cursor), the 3-D view the simulated rod at a visible size. Slow (about a minute:
the viewer renders in software); skipped where xvfb-run or the viewer is missing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_pipeline import make_recording

from analysis import screenshots as shots
from analysis.compare import RUN_COLOURS
from analysis.replay import EXPERIMENT_RGBA, SIMULATION_RGBA

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shots.viewer_missing() is not None, reason=str(shots.viewer_missing())),
]


def _pixels_near(png: Path, box: tuple[float, float, float, float], rgb: tuple[int, ...]) -> int:
    """How many pixels of the box (fractions of the width and height) are within 40 of rgb."""
    from PIL import Image

    with Image.open(png) as im:
        a = np.asarray(im.convert("RGB"), dtype=np.int32)
    h, w, _ = a.shape
    x0, y0, x1, y1 = box
    part = a[int(y0 * h) : int(y1 * h), int(x0 * w) : int(x1 * w)]
    return int((np.abs(part - np.array(rgb[:3])).max(axis=2) < 40).sum())


def test_every_kind_of_rrd_in_the_real_viewer(tmp_path):
    rig, sim = tmp_path / "rig.mcap", tmp_path / "sim.mcap"
    make_recording(rig, l_end_m=0.85, runs=2)
    make_recording(sim, view=None, source="simulation", l_end_m=0.85, seed=1)
    pngs = shots.review_screenshots(rig, sim, tmp_path / "png", compare=[sim], size=(960, 540))
    names = [p.name for p in pngs]
    assert names == ["review.png", "review-events.png", "review-helical.png", "replay.png",
                     "compare.png"]  # fmt: skip
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000
    review = pngs[0]
    plot = (0.5, 0.05, 1.0, 0.6)  # P(l): the right column's upper part
    assert _pixels_near(review, plot, EXPERIMENT_RGBA) > 400
    assert _pixels_near(review, plot, SIMULATION_RGBA) > 200
    world = (0.0, 0.4, 0.5, 1.0)  # the 3-D view: the left column's lower part
    assert _pixels_near(review, world, SIMULATION_RGBA) > 400
    camera = (0.0, 0.05, 0.5, 0.35)  # the frame with the simulated rod over it
    assert _pixels_near(review, camera, SIMULATION_RGBA) > 50
    compare = pngs[4]
    for colour in RUN_COLOURS[:3]:  # two runs of the test and the simulation
        assert _pixels_near(compare, (0.0, 0.05, 1.0, 0.6), colour) > 200


def test_a_cut_copy_opens_at_its_moment(tmp_path):
    """The copy keeps the rows up to the cut and the static rows, nothing after."""
    from rerun.chunk import RrdReader

    from analysis.review import build_review

    rig = tmp_path / "rig.mcap"
    make_recording(rig, l_end_m=0.5, view=None)
    review = build_review(rig, tmp_path / "r.rrd")
    cut = shots.cut_rrd(review.path, tmp_path / "cut.rrd", review.blueprint,
                        timeline="injected_mm", upto=200, app="lockup-review")  # fmt: skip
    top = 0
    static = 0
    for chunk in RrdReader(cut).stream():
        batch = chunk.to_record_batch()
        if "injected_mm" in batch.schema.names:
            top = max(top, max(v for v in batch.column("injected_mm").to_pylist() if v is not None))
        static += chunk.is_static
    assert top == 200 and static > 0
    assert RrdReader(cut).blueprints()
