"""`lockup compare`: several runs side by side on P(l) in one .rrd, read back."""

from __future__ import annotations

import pytest
from test_pipeline import make_recording
from test_replay import blueprint_of, column_rows, rrd_contents, temporal_rows

from analysis import compare as cp
from sim.cli import main


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory):
    """A test of three runs and two simulations with different seeds."""
    d = tmp_path_factory.mktemp("compare")
    test, s1, s2 = d / "test.mcap", d / "seed1.mcap", d / "seed2.mcap"
    make_recording(test, runs=3, view=None, l_end_m=0.8)
    make_recording(s1, view=None, source="simulation", l_end_m=0.8, seed=1)
    make_recording(s2, view=None, source="simulation", l_end_m=0.8, seed=2)
    return test, s1, s2


def test_every_run_side_by_side(recordings, tmp_path):
    test, s1, s2 = recordings
    c = cp.write_comparison([test, s1, s2], tmp_path / "runs.rrd")
    assert [r.label for r in c.runs] == [
        "test run 0", "test run 1", "test run 2", "seed1", "seed2"
    ]  # fmt: skip
    rows, timelines, _ = rrd_contents(c.path)
    for i, run in enumerate(c.runs):
        assert (
            temporal_rows(rows, timelines, f"/plots/P/run_{i:02d}") == len(run.analysis.curve) + 1
        )
    n_l_h = sum(r.analysis.l_h_m is not None for r in c.runs)
    assert n_l_h == 5 and temporal_rows(rows, timelines, "/plots/P/events/l_h") == n_l_h + 1
    assert rows["/plots/P/theory"] > 100
    # The table: a row per run, their mean and spread, the theory.
    text = str(column_rows(c.path, "/summary", "TextDocument:text")[0][0])  # type: ignore[index]
    for run in c.runs:
        assert f"| {run.label} | {run.analysis.l_h_m:.4f} |" in text
    assert "mean +- std" in text and "theory" in text
    # The whole run on the plot, the P axis on the comparison.
    views, panels = blueprint_of(c.path)
    (plot,) = [v for v in views.values() if v["ViewBlueprint:class_identifier"] == "TimeSeries"]
    assert plot["TimeAxis:view_range"] == {"start": None, "end": None}
    top = plot["ScalarAxis:range"][1]
    assert 1.5 * max(r.analysis.P_h_n for r in c.runs) * 1e3 < top
    assert panels["TimePanelBlueprint:timeline"] == "injected_mm"


def test_compare_cli(recordings, tmp_path, capsys):
    test, s1, _ = recordings
    out = tmp_path / "c.rrd"
    assert main(["compare", str(test), str(s1), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "test run 2" in printed and "seed1" in printed and "mean +- std" in printed
    assert out.exists()
    assert main(["compare", str(tmp_path / "missing.mcap")]) == 2
