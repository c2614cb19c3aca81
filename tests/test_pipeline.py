"""The analysis pipeline on synthetic recordings whose truth is known.

`make_recording` writes a physical but synthetic run with the RecordingWriter:
a tare, then injection at v with the force of Eqs. 6 and 8 (for a friction
coefficient the analysis has to find) plus noise and the tare offset, the rod's
shape as an analytic sinusoid near the injector whose amplitude grows until the
rod reaches the top of the pipe at a chosen injected length (then wraps over
it), frames rendered from those shapes with `sim.camera.render_frame`, the tip
stopping at a chosen length, then a withdrawal. test_review and test_replay
use it too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from analysis import pipeline
from analysis.errors import AnalysisError
from sim import theory
from sim.camera import CameraModel, encode_jpeg, render_frame
from sim.events import Status
from sim.model import FRAME_RATE_HZ, Case
from sim.presets import paper_case
from sim.recording import RecordingReader, RecordingWriter
from sim.recording.metadata import case_record, run_record

T0_NS = 7_000_000_000  # the recording's clock does not start at 0
MU_TRUE = 0.50  # the friction the force is made with (the case says 0.54)
L_H_TRUE = 0.70  # the rod reaches the top of the pipe here (m)
L_TIP_STOP = 0.95  # the tip stops advancing here (m)
TARE_N = 0.040
TARE_S = 1.0


def small_camera(case: Case, view: str = "side") -> CameraModel:
    """A 640 x 128 camera over the 30 cm next to the injector (fast to render)."""
    return CameraModel.for_case(case, view=view, width_px=640, height_px=128)


@dataclass(frozen=True)
class Truth:
    case: Case
    mu: float
    l_h_m: float
    t_h_ns: int
    l_tip_stop_m: float
    l_end_m: float
    inject_ns: list[int]
    tare_n: float
    frames: int
    force_n: object  # P(l) of the synthetic run


def amplitude(length_m: float, l_h: float = L_H_TRUE) -> float:
    """Peak angle theta (from the bottom) of the rod's sinusoid at injected length l:
    from 0 at 0.4 l_h slowly to 0.55 pi 1 cm before l_h, then snapping to pi at l_h
    (section 5.1; facts: the snap happens within ~1 cm), then wrapping on."""
    l_s, l_snap = 0.4 * l_h, l_h - 0.01
    if length_m <= l_s:
        return 0.0
    if length_m <= l_snap:
        return 0.55 * math.pi * (length_m - l_s) / (l_snap - l_s)
    return 0.55 * math.pi + 0.45 * math.pi * (length_m - l_snap) / 0.01


def rod_shape(length_m: float, case: Case, el: float = 2.5e-3) -> np.ndarray:
    """(3, k) centreline: straight on the bottom, a sinusoid in theta near the injector."""
    dr = case.dr_m
    tip = min(length_m, L_TIP_STOP)
    x = np.arange(-0.02, tip + 1e-12, el)
    x[-1] = tip
    lam = case.wavelength_m
    region = 0.25
    bump = np.where((x > 0) & (x < region), np.sin(np.pi * np.clip(x, 0, region) / region) ** 2, 0)
    wave = np.sin(2 * np.pi * x / lam) * bump
    grid = np.linspace(0, region, 2001)
    peak = np.max(np.abs(np.sin(2 * np.pi * grid / lam) * np.sin(np.pi * grid / region) ** 2))
    theta = amplitude(length_m) * wave / peak
    return np.stack([x, dr * np.sin(theta), -dr * np.cos(theta)])


def make_recording(
    path: Path,
    *,
    case: Case | None = None,
    speed_m_s: float = 0.2,
    view: str | None = "side",
    shapes: bool = True,
    runs: int = 1,
    source: str = "rig",
    noise_n: float = 0.002,
    seed: int = 0,
    l_end_m: float | None = None,
    camera_metadata: bool = True,
    online_tare: bool = True,
) -> Truth:
    """Write a synthetic recording (module docstring); return what is true of it.

    online_tare: as the rig does, subtract the tare from every sample after
    "tare_done" and give its value in that event; else leave the offset in and
    give the event no value.
    """
    case = case or paper_case(12.0e-3, speed_m_s)
    rod = case.rod
    EI, w, dr = rod.bending_stiffness, rod.weight_per_length, case.dr_m
    rng = np.random.default_rng(seed)
    l_end = l_end_m or 0.97 * theory.lockup_length(EI, w, dr, MU_TRUE)
    sim = source == "simulation"
    tare_s = 0.0 if sim else TARE_S
    tare_n = 0.0 if sim else TARE_N
    inject_s = l_end / speed_m_s
    withdraw_s = 0.0 if sim else 0.3
    run_s = tare_s + inject_s + withdraw_s + (0.0 if sim else 0.1)
    cam = small_camera(case, view) if view else None

    def length_at(t: np.ndarray) -> np.ndarray:
        inj = np.clip(t - tare_s, 0, inject_s) * speed_m_s
        back = np.clip(t - tare_s - inject_s, 0, withdraw_s) * speed_m_s
        return inj - back

    def force_of(length: float) -> float:
        return theory.force_after_helix(length, EI, w, dr, MU_TRUE)

    meta = {
        "case": case_record(case),
        "run": run_record(source, note="synthetic"),
    }
    if cam is not None and camera_metadata:
        meta["camera"] = cam.to_metadata()
    inject_ns: list[int] = []
    n_frames = 0
    t_h_ns = 0
    with RecordingWriter(path, meta, {"case.toml": case.to_toml().encode()}) as wr:
        for r in range(runs):
            base = T0_NS + int(r * (run_s + 0.5) * 1e9)
            t = np.arange(0, run_s, 1e-3)
            t_ns = base + np.rint(t * 1e9).astype(np.int64)
            length = length_at(t)
            injecting = (t >= tare_s) & (t <= tare_s + inject_s)
            p = np.array([force_of(x) if i else 0.0 for x, i in zip(length, injecting)])
            f = p + tare_n + rng.normal(0, noise_n, t.size)
            if online_tare:
                f[t >= tare_s] -= tare_n
            seq = np.arange(t.size, dtype=np.uint32) + r * 100_000
            for i in range(0, t.size, 37):  # batches of uneven size, as a DAQ delivers
                j = i + 37
                wr.force(t_ns[i:j], seq[i:j], np.rint(f[i:j] / 1e-5), f[i:j])
            for k in range(0, t.size, 10):  # the injector at 100 Hz
                moving = tare_s <= t[k] <= tare_s + inject_s + withdraw_s
                wr.injector(int(t_ns[k]), speed_m_s if moving else 0.0, length[k], length[k],
                            "Run" if moving else "Idle", length[k])  # fmt: skip
            t_inject = base + int(tare_s * 1e9)
            inject_ns.append(t_inject)
            if not sim:
                wr.event(base, "run_start", f"run {r}", run=r)
                wr.event(base + int(tare_s * 1e9) - 1, "tare_done", "",
                         TARE_N if online_tare else math.nan, run=r)  # fmt: skip
            wr.event(t_inject, "inject_start", "", speed_m_s, run=r)
            t_h_ns = t_inject + int(round(L_H_TRUE / speed_m_s * 1e9))
            if sim:
                wr.event(t_h_ns, "helical_initiation", "synthetic", L_H_TRUE, run=r)
            if not sim:
                wr.event(t_inject + int(inject_s * 1e9), "withdraw_start", run=r)
            wr.event(base + int(run_s * 1e9) - 1, "run_end", "", float(length[-1]), run=r)
            frame_t = np.arange(0, run_s, 1 / FRAME_RATE_HZ)
            for tf in frame_t:
                lf = float(length_at(np.array([tf]))[0])
                shape = rod_shape(lf, case) if lf > 0 else None
                tf_ns = base + int(round(tf * 1e9))
                if shapes and shape is not None and tare_s <= tf <= tare_s + inject_s:
                    contact = np.hypot(shape[1], shape[2]) >= dr * (1 - 1e-9)
                    wr.rod(tf_ns, shape, contact, lf)
                if cam is not None:
                    img = render_frame(cam, shape, rod.diameter_m, rng)
                    wr.frame(tf_ns, encode_jpeg(img, 85), n_frames)
                    n_frames += 1
    return Truth(case, MU_TRUE, L_H_TRUE, t_h_ns, L_TIP_STOP, l_end, inject_ns, tare_n,
                 n_frames, np.vectorize(force_of))  # fmt: skip


def frame_length(speed_m_s: float = 0.2) -> float:
    """One frame's worth of injected length."""
    return speed_m_s / FRAME_RATE_HZ


@pytest.fixture(scope="module")
def side(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Truth]:
    path = tmp_path_factory.mktemp("side") / "side.mcap"
    return path, make_recording(path)


def test_force_events_of_a_rig_recording(side):
    path, truth = side
    a = pipeline.analyse(path)
    assert a.source == "rig" and a.run.index == 0
    # The rig subtracted the tare itself: the analysis finds it, and removes no more.
    assert a.tare_n == pytest.approx(TARE_N, abs=5e-4)
    assert a.run.recorded_tare_n == TARE_N and abs(a.offset_n) < 5e-4
    assert a.mu == pytest.approx(MU_TRUE, rel=0.01)
    # P_h: the mean of the (known) force over |l - l_h| < 2 cm, at the l_h found.
    grid = np.linspace(a.l_h_m - 0.02, a.l_h_m + 0.02, 401)
    assert a.P_h_n == pytest.approx(float(np.mean(truth.force_n(grid))), rel=0.02)
    EI, w, dr = a.theory["EI"], a.theory["w"], a.theory["dr"]
    l_l = theory.lockup_length(EI, w, dr, MU_TRUE)
    assert L_H_TRUE < a.l_l_force_m < l_l
    assert a.curve.l_m.max() == pytest.approx(truth.l_end_m, abs=2e-3)


def test_helical_initiation_from_video_and_shapes(side):
    path, truth = side
    a = pipeline.analyse(path, keep_profiles=True)
    assert a.video.status == Status.FOUND, a.video.status
    assert a.l_h_source == "video"
    assert a.video.l_m == pytest.approx(L_H_TRUE, abs=frame_length())
    assert a.video.tracked_rows_px.shape == (a.video.frames_tracked, 640)
    # The rod reached the top within the first 25 cm, where the sinusoid is.
    assert 0.0 < a.video.x_m < 0.25
    # Shapes: a free node above top_height_fraction dr, i.e. where the amplitude
    # passes acos(-0.95), just before the true top contact.
    theta = math.acos(-truth.case.numerics.top_height_fraction)
    l_expected = L_H_TRUE - 0.01 * (math.pi - theta) / (0.45 * math.pi)
    assert amplitude(l_expected) == pytest.approx(theta)
    assert a.shapes.l_h_m == pytest.approx(l_expected, abs=0.1 * frame_length())
    # The video sees the same instant through the mirror rule, within a frame.
    assert a.video.l_m == pytest.approx(l_expected, abs=frame_length())
    assert a.shapes.l_l_tip_m == pytest.approx(L_TIP_STOP, abs=0.025)


def test_summary_and_table(side):
    path, _ = side
    a = pipeline.analyse(path, video=False)
    s = a.summary()
    assert set(s) >= {"video", "force", "shapes", "events", "theory"}
    assert s["video"]["status"] == Status.NO_FRAMES
    assert s["force"]["l_h_source"] == "shapes"
    assert s["theory"]["l_h"] == pytest.approx(a.theory["l_h"])
    table = a.table(extra={"simulation": {"l_h": 0.71, "P_h": 0.04}})
    lines = table.splitlines()
    assert len(lines) == 6 and "simulation" in lines[1] and "theory" in lines[1]
    assert "0.7100" in table and "40.00" in table
    md = a.markdown()
    assert sum(line.startswith("|---") for line in md.splitlines()) == 1
    assert "| l_h (m) |" in md


def test_top_view_alone_gives_the_onset_through_refraction(tmp_path):
    """A top view cannot tell theta from pi - theta by position; the glass's magnification
    of the rod near the camera can (analysis.topview), and the pipeline uses it."""
    path = tmp_path / "top.mcap"
    make_recording(path, view="top", shapes=False, l_end_m=0.74)
    a = pipeline.analyse(path)
    assert a.video.view == "top" and a.video.status == Status.FOUND, a.video.reason
    assert "theta = pi" in a.video.reason
    assert a.video.l_m == pytest.approx(L_H_TRUE, abs=frame_length())
    assert a.l_h_source == "video" and a.P_h_n is not None
    assert a.mu == pytest.approx(MU_TRUE, rel=0.01)


def test_top_view_without_its_camera_is_undeterminable():
    """Without the calibrated top camera or the rod's diameter: undeterminable, no guess."""
    from analysis.onset import detect_helical_onset
    from analysis.tracking import TrackedProfile

    w = 8
    prof = TrackedProfile(
        view="top",
        centre_row_px=np.full(w, 10.0),
        width_px=np.full(w, 5.0),
        contrast=np.ones(w),
        status=np.zeros(w, dtype=np.uint8),
        axis_row_px=np.full(w, 12.0),
    )
    found = detect_helical_onset([prof, prof], [0, 1])
    assert found.status == Status.UNDETERMINABLE and "theta from pi - theta" in found.reason


def test_video_without_camera_metadata_calibrates_on_the_frames(tmp_path):
    path = tmp_path / "nocam.mcap"
    make_recording(path, shapes=False, l_end_m=0.74, camera_metadata=False)
    a = pipeline.analyse(path)
    assert a.video.status == Status.FOUND, a.video.status
    assert a.video.camera.width_px == 640
    assert a.video.l_m == pytest.approx(L_H_TRUE, abs=frame_length())


def test_runs_are_cut_by_their_events(tmp_path):
    path = tmp_path / "two.mcap"
    truth = make_recording(path, view=None, shapes=False, runs=2, l_end_m=0.3, seed=3)
    with RecordingReader(path) as r:
        runs = pipeline.list_runs(r)
    assert [s.index for s in runs] == [0, 1]
    assert [s.inject_ns for s in runs] == truth.inject_ns
    for span in runs:
        assert span.tare_window_ns is not None
        assert span.tare_window_ns[1] - span.tare_window_ns[0] == pytest.approx(TARE_S * 1e9, 1e-3)
    results = pipeline.analyse_all(path)
    assert len(results) == 2
    for a in results:
        assert a.tare_n == pytest.approx(TARE_N, abs=1e-3)
        assert abs(a.offset_n) < 1e-3
        assert a.injected_length_max_m == pytest.approx(0.3, abs=2e-3)
        assert a.mu == pytest.approx(MU_TRUE, rel=0.02)
    with pytest.raises(AnalysisError, match="run = 2"):
        pipeline.analyse(path, run=2)


def test_a_tare_the_recorder_did_not_apply_is_subtracted(tmp_path):
    path = tmp_path / "raw.mcap"
    make_recording(path, view=None, shapes=False, l_end_m=0.4, online_tare=False)
    a = pipeline.analyse(path)
    assert a.run.recorded_tare_n is None
    assert a.tare_n == pytest.approx(TARE_N, abs=5e-4) and a.offset_n == a.tare_n
    assert a.mu == pytest.approx(MU_TRUE, rel=0.01)
    assert abs(a.curve.P_n[0]) < 3e-3  # P(0) = 0 once the slack-loop tension is off


def test_a_simulated_recording_uses_its_recorded_event_and_no_tare(tmp_path):
    path = tmp_path / "sim.mcap"
    make_recording(path, view=None, shapes=False, source="simulation", l_end_m=0.8)
    a = pipeline.analyse(path)
    assert a.source == "simulation" and a.tare_n == 0.0 and a.run.tare_window_ns is None
    assert a.recorded.l_h_m == pytest.approx(L_H_TRUE)
    assert a.l_h_source == "recorded" and a.l_h_m == pytest.approx(L_H_TRUE)


def test_find_runs_without_run_events_is_one_run():
    runs = pipeline.find_runs([], 5, 100)
    assert runs == [pipeline.RunSpan(0, 5, 5, 100, None, None)]


def test_shape_events_of_a_rod_that_stays_down():
    case = paper_case()
    ls = np.linspace(0.1, 0.3, 20)
    cl = [rod_shape(x, case) for x in ls]  # amplitude 0 below 0.28 m, small above
    ev = pipeline.shape_events((ls * 1e10).astype(np.int64), ls, cl, case)
    assert ev.snapshots == 20 and ev.l_h_m is None and ev.t_h_ns is None


def test_case_is_required(tmp_path):
    path = tmp_path / "nocase.mcap"
    with RecordingWriter(path) as wr:
        wr.force([1, 2], [0, 1], [0, 0], [0.0, 0.0])
    with RecordingReader(path) as r, pytest.raises(AnalysisError, match="no case"):
        pipeline.case_of(r)
