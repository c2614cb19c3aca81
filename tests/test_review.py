"""`lockup review` and `lockup figures`: the .rrd read back (entities, counts, both
timelines, the blueprint), the simulator's own recording through the review, and
the PNGs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader
from test_pipeline import L_H_TRUE, make_recording
from test_replay import blueprint_of, column_rows, rrd_contents, temporal_rows

from analysis import review as rv
from analysis.errors import AnalysisError
from sim import theory
from sim.cli import main
from sim.events import Status
from sim.model import FRAME_RATE_HZ
from sim.presets import paper_case
from sim.recording import RecordingReader
from sim.study.results import ResultsTable


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A filmed (rig) run and a simulated one with rod shapes, of the same case."""
    d = tmp_path_factory.mktemp("review")
    rig, sim = d / "rig.mcap", d / "sim.mcap"
    make_recording(rig, l_end_m=0.85)
    make_recording(sim, view=None, source="simulation", l_end_m=0.85, seed=1)
    return rig, sim


def test_review_against_a_simulated_recording(recordings, tmp_path):
    rig, sim = recordings
    review = rv.build_review(rig, tmp_path / "r.rrd", sim=sim)
    rows, timelines, views = rrd_contents(review.path)
    a = review.analysis
    with RecordingReader(rig) as r:
        span = a.run
        n_frames = sum(1 for _ in r.frames(span.start_ns, span.end_ns + 1, decode=False))
        n_force = len(r.force(span.inject_ns, span.end_ns + 1))
        n_shapes = sum(1 for _ in r.rods(span.inject_ns, span.end_ns + 1))
        n_events = len(r.events(span.start_ns, span.end_ns + 1))
    with RecordingReader(sim) as r:
        n_sim_shapes = r.message_count("rod")
    # The frames as recorded, the tracked centreline and the simulated rod over them.
    assert temporal_rows(rows, timelines, "/camera/image") == n_frames
    assert temporal_rows(rows, timelines, "/camera/tracked") == a.video.frames_tracked + 1
    assert rows["/camera/simulation"] > 1
    # 1 kHz force, the 1 mm means, the theory; each with one static style row.
    assert temporal_rows(rows, timelines, "/plots/P_1khz/experiment") == n_force + 1
    assert temporal_rows(rows, timelines, "/plots/P/experiment") == len(a.curve) + 1
    assert temporal_rows(rows, timelines, "/plots/P/theory") > 500
    assert temporal_rows(rows, timelines, "/plots/P_1khz/simulation") > 500
    assert temporal_rows(rows, timelines, "/plots/P/simulation") > 500
    # A marker per value of the table, named with it.
    markers = {e.rsplit("/", 1)[1] for e in rows if e.startswith("/plots/P/events/")}
    reach = max(a.injected_length_max_m, float(review.simulation.length_m.max()))
    expected = {f"{src}_{key}" for src, col in review.columns().items()
                for key in ("l_h", "l_l") if col.get(key) is not None
                and (src != "theory" or col[key] <= reach)}  # fmt: skip  # theory past the data: table only
    assert markers == expected and "video_l_h" in markers and "simulation_l_h" in markers
    for marker in markers:
        assert temporal_rows(rows, timelines, f"/plots/P/events/{marker}") == 2
    # The rods in 3-D inside the pipe.
    assert temporal_rows(rows, timelines, "/world/rod/experiment") == n_shapes + 1
    assert temporal_rows(rows, timelines, "/world/rod/simulation") == n_sim_shapes + 1
    assert rows["/world/pipe"] == 1
    # The recording's events, every table value, P_h; the summary table.
    assert temporal_rows(rows, timelines, "/events") >= n_events + len(markers) + 2
    log = [str(t) for t in column_rows(review.path, "/events", "TextLog:text")]
    for m in rv.review_markers(a, review.simulation, 1.0):
        assert any(f"{m.key} = {m.l_m:.4f} m" in t and m.name in t for t in log), m
    assert rows["/summary"] == 1
    summary = _text(review.path, "/summary")
    assert "| simulation |" in summary or "simulation |" in summary
    assert f"{L_H_TRUE:.4f}" in summary  # the simulated recording's own l_h
    # The layout: the whole run on P(l), in mN, up to the comparison's scale.
    views, panels = blueprint_of(review.path)
    by_origin = {v["ViewBlueprint:space_origin"]: v["ViewBlueprint:class_identifier"]
                 for v in views.values()}  # fmt: skip
    assert by_origin == {
        "/camera": "2D",
        "/world": "3D",
        "/plots/P": "TimeSeries",
        "/plots/P_1khz": "TimeSeries",
        "/summary": "TextDocument",
        "/events": "TextLog",
    }
    for v in views.values():
        if v["ViewBlueprint:class_identifier"] == "TimeSeries":
            assert v["TimeAxis:view_range"] == {"start": None, "end": None}  # infinite
            lo, hi = v["ScalarAxis:range"]
            assert lo < 0 < 1.5 * a.P_h_n * 1e3 < hi < 20 * a.P_h_n * 1e3
        if v["ViewBlueprint:class_identifier"] == "3D":
            assert v["EyeControls3D:position"][0] < 0 < v["EyeControls3D:look_target"][0]
    assert panels["TimePanelBlueprint:timeline"] == "injected_mm"
    assert panels["TimePanelBlueprint:fps"] == pytest.approx(a.case.injection.speed_m_s * 1e3)
    table = review.table()
    assert "simulation" in table.splitlines()[1]


def _text(path: Path, entity: str) -> str:
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity:
            return str(chunk.to_record_batch().column("TextDocument:text").to_pylist()[0][0])
    raise AssertionError(f"{entity} not in {path}")


def test_review_of_a_simulator_run_finds_its_l_h_within_a_frame(tmp_path):
    """Done-when of the issue: a recording from the simulator through the review; the
    l_h from its frames agrees with the simulator's own event within one frame of
    injection. `--simulate` reruns the same (seeded) case beside it."""
    from sim.engine import simulate
    from sim.recording.simulated import write_simulation

    case = paper_case(21.7e-3, 0.2)
    result = simulate(case, stop_after_helical_m=0.03)
    assert result.events.l_h_m is not None
    path = write_simulation(result, tmp_path / "sim.mcap")
    review = rv.build_review(path, tmp_path / "sim.rrd", simulate=True)
    a = review.analysis
    assert a.source == "simulation"
    assert a.video.status == Status.FOUND, a.video.status
    one_frame = case.injection.speed_m_s / FRAME_RATE_HZ
    assert abs(a.video.l_m - result.events.l_h_m) <= one_frame
    assert abs(a.shapes.l_h_m - result.events.l_h_m) <= one_frame
    assert a.recorded.l_h_m == pytest.approx(result.events.l_h_m)
    # The rerun of the same case gives the same l_h (the engine is seeded).
    assert review.simulation is not None
    assert review.simulation.l_h_m == pytest.approx(result.events.l_h_m, abs=1e-9)
    assert a.mu == pytest.approx(case.friction.mu, rel=0.03)
    rows, timelines, _ = rrd_contents(review.path)
    n_sim = len(review.simulation.snap_t_s)
    assert temporal_rows(rows, timelines, "/world/rod/simulation") == n_sim + 1
    assert temporal_rows(rows, timelines, "/world/rod/experiment") == a.shapes.snapshots + 1
    assert a.shapes.snapshots >= len(result.snapshot_t_s) - 2
    # Wall contact drawn for the injected part only (the rod upstream is allocated too).
    assert any(result.contact[i][result.centreline_m[i][0] < 0].any()
               for i in range(len(result.contact)))  # fmt: skip
    for entity in ("/world/rod/simulation/contact", "/world/rod/experiment/contact"):
        xs = [p[0] for row in column_rows(review.path, entity, "Points3D:positions")
              if row for p in row]  # fmt: skip
        assert xs and min(xs) > 0, entity
    # The simulated rod through the shared camera model lands on the rod the tracker
    # found in the frames (the frames are rendered from the same simulation).
    vid = a.video
    assert vid.camera is not None and vid.tracked_rows_px.size
    j = len(vid.tracked_t_ns) - 1
    t_j = (vid.tracked_t_ns[j] - a.run.inject_ns) * 1e-9
    k = int(np.argmin(np.abs(result.snapshot_t_s - t_j)))
    (uv,) = rv._through_camera(vid.camera, [result.centreline_m[k]])[0]
    u = np.rint(uv[:, 0]).astype(int)
    inside = (u >= 0) & (u < vid.tracked_rows_px.shape[1])
    tracked = vid.tracked_rows_px[j][u[inside]]
    seen = np.isfinite(tracked)
    assert seen.sum() > 20
    err = np.abs(uv[inside, 1][seen] - tracked[seen])
    assert np.median(err) < 1.0  # px


def test_review_with_a_sim_result_and_no_frames(recordings, tmp_path):
    """A SimResult passed directly; a recording without frames has no camera entities."""
    from sim.engine.result import Events, SimResult

    _, sim = recordings
    s = rv.SimSeries.from_recording(sim)
    result = SimResult(
        case=s.case,
        t_s=s.t_s,
        injected_length_m=s.length_m,
        force_n=s.force_n,
        tip_x_m=np.zeros_like(s.t_s),
        snapshot_t_s=s.snap_t_s,
        snapshot_length_m=s.snap_length_m,
        centreline_m=np.zeros((0, 3, 2)),
        contact=np.zeros((0, 2), bool),
        events=Events(0.7, 3.5, 0.03, 0.001, None, None, "callback"),
        metadata={},
    )
    review = rv.build_review(sim, tmp_path / "s.rrd", sim=result)
    rows, _, _ = rrd_contents(review.path)
    assert "/camera/image" not in rows and "/camera/tracked" not in rows
    assert review.simulation is not None and review.simulation.l_h_m == 0.7
    assert review.columns()["simulation"]["P_h"] == 0.03
    with pytest.raises(AnalysisError, match="not both"):
        rv.write_review(sim, tmp_path / "x.rrd", sim=sim, simulate=True)


def test_review_cli_prints_the_table_and_the_path(recordings, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rig, sim = recordings
    out = tmp_path / "cli.rrd"
    assert main(["review", str(rig), "--sim", str(sim), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "l_h (m)" in text and "simulation" in text and "theory" in text
    assert f"rerun {out}" in text and out.exists()


def _results(path: Path) -> Path:
    t = ResultsTable(path)
    for name, D in (("fig4", 12e-3), ("fig4", 21.7e-3), ("fig6", 12e-3), ("fig7", 12e-3),
                    ("fig8", 14e-3), ("custom", 18.5e-3)):  # fmt: skip
        p = theory.predict(paper_case(D))
        t.append({
            "key": f"{name}-{D}", "name": name, "D_m": D, "dr_m": p["dr"], "mu": p["mu"],
            "xi_dr": p["xi_dr"], "xi_r": p["xi_r"], "eta": p["eta"], "lambda_m": p["lambda"],
            "kappa_n_bar": 0.0, "l_h_bar": 1.2 * p["l_h_bar"], "P_h_bar": 2 * math.sqrt(2),
            "l_l_bar": p["l_l"] / p["lambda"],
        })  # fmt: skip
    return path


def test_figures_from_results_and_recordings(recordings, tmp_path, capsys):
    rig, sim = recordings
    csv = _results(tmp_path / "study.csv")
    out = tmp_path / "figs"
    assert main(["figures", "--results", str(csv), "--recording", str(rig), str(sim),
                 "-o", str(out)]) == 0  # fmt: skip
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([
        "fig4-fig4.png", "fig5-fig4.png", "fig6-fig6.png", "fig7-fig7.png", "fig8-fig8.png",
        "fig4-custom.png", "fig5-custom.png", "fig3b.png",
    ])  # fmt: skip
    for p in out.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    printed = capsys.readouterr().out.split()
    assert len(printed) == len(names)


def test_figures_of_a_single_study_and_errors(tmp_path, capsys):
    t = ResultsTable(tmp_path / "only.csv")
    for D in (12e-3, 21.7e-3):
        p = theory.predict(paper_case(D))
        t.append({"key": str(D), "name": "fig6", "D_m": D, "mu": p["mu"], "xi_dr": p["xi_dr"],
                  "eta": p["eta"], "l_h_bar": p["l_h_bar"]})  # fmt: skip
    assert main(["figures", "--results", str(t.path), "-o", str(tmp_path / "o")]) == 0
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["fig6.png"]
    assert main(["figures"]) == 2
    assert main(["figures", "--results", str(tmp_path / "missing.csv")]) == 2
    err = capsys.readouterr().err
    assert "give --results" in err and "no such results table" in err
