"""`lockup replay`: every channel of a recording in an .rrd, read back with RrdReader."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader
from test_pipeline import make_recording

from analysis import replay as rp
from sim.cli import main
from sim.recording import RecordingReader


def rrd_contents(path: Path) -> tuple[dict[str, int], dict[str, set[str]], list[dict[str, str]]]:
    """Rows per entity (static rows included), timelines per entity, and the
    blueprint's views (class, name, origin) of an .rrd."""
    reader = RrdReader(path)
    rows: dict[str, int] = defaultdict(int)
    timelines: dict[str, set[str]] = defaultdict(set)
    for chunk in reader.stream():
        rows[chunk.entity_path] += chunk.num_rows
        timelines[chunk.entity_path].update(chunk.timeline_names)
    views: dict[str, dict[str, str]] = defaultdict(dict)
    blueprints = reader.blueprints()
    assert blueprints, f"{path}: no blueprint"
    for chunk in reader.stream(store=blueprints[0]):
        batch = chunk.to_record_batch()
        for name, key in (
            ("ViewBlueprint:class_identifier", "class"),
            ("ViewBlueprint:display_name", "name"),
            ("ViewBlueprint:space_origin", "origin"),
        ):
            if name in batch.schema.names:
                views[chunk.entity_path][key] = batch.column(name).to_pylist()[0][0]
    return dict(rows), dict(timelines), list(views.values())


def blueprint_of(path: Path) -> tuple[dict[str, dict[str, object]], dict[str, object]]:
    """The blueprint of an .rrd: per view (by name) its class, origin and properties
    ("TimeAxis:view_range", "ScalarAxis:range", "EyeControls3D:position", ...), and
    the panels' properties ("TimePanelBlueprint:timeline", ...)."""
    reader = RrdReader(path)
    by_id: dict[str, dict[str, object]] = defaultdict(dict)
    panels: dict[str, object] = {}
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        parts = chunk.entity_path.strip("/").split("/")
        for name in batch.schema.names:
            if ":" not in name:
                continue
            value = batch.column(name).to_pylist()[0]
            value = value[0] if isinstance(value, list) and len(value) == 1 else value
            if parts[0] == "view":
                by_id[parts[1]][name] = value
            elif parts[0].endswith("_panel"):
                panels[name] = value
    views = {str(v["ViewBlueprint:display_name"]): v for v in by_id.values()}
    return views, panels


def column_rows(path: Path, entity: str, column: str) -> list[object]:
    """Every row of one component column of an entity (static rows without it skipped)."""
    out: list[object] = []
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path == entity and column in batch.schema.names:
            out += batch.column(column).to_pylist()
    return out


def temporal_rows(rows: dict[str, int], timelines: dict[str, set[str]], entity: str) -> int:
    """Rows of an entity (static style rows included), checking it is on both timelines."""
    assert {rp.TIME, rp.LENGTH} <= timelines[entity], (entity, timelines[entity])
    return rows[entity]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "rig.mcap"
    make_recording(path, l_end_m=0.4, speed_m_s=0.2)
    return path


def test_every_channel_is_replayed_on_both_timelines(recording, tmp_path):
    out = rp.replay(recording, tmp_path / "r.rrd")
    rows, timelines, views = rrd_contents(out)
    with RecordingReader(recording) as r:
        n_force = len(r.force())
        n_inj = len(r.injector())
        states = r.injector().state
        n_frames = r.message_count("frames")
        n_rods = r.message_count("rod")
        n_events = len(r.events())
        meta = set(r.metadata)
    assert temporal_rows(rows, timelines, "/camera/image") == n_frames
    # Scalars carry one static style row besides the samples.
    assert temporal_rows(rows, timelines, "/loadcell/force_n") == n_force + 1
    assert temporal_rows(rows, timelines, "/loadcell/counts") == n_force + 1
    for key in ("speed/commanded_speed_m_s", "position/slave_position_m",
                "position/master_position_m", "position/injected_length_m"):  # fmt: skip
        assert temporal_rows(rows, timelines, f"/injector/{key}") == n_inj + 1
    changes = 1 + int(np.sum(states[1:] != states[:-1]))
    assert temporal_rows(rows, timelines, "/injector/state") == changes
    assert temporal_rows(rows, timelines, "/world/rod") == n_rods + 1
    assert temporal_rows(rows, timelines, "/world/rod/contact") == n_rods + 1
    assert temporal_rows(rows, timelines, "/events") == n_events
    assert rows["/world/pipe"] == 1
    assert {f"/metadata/{m}" for m in meta} <= set(rows)
    classes = {v["class"] for v in views}
    assert classes == {"2D", "3D", "TimeSeries", "TextLog", "TextDocument"}
    # Newtons and counts on plots of their own; every plot shows the whole recording.
    bp, panels = blueprint_of(out)
    plots = {v["ViewBlueprint:space_origin"]: v for v in bp.values()
             if v["ViewBlueprint:class_identifier"] == "TimeSeries"}  # fmt: skip
    assert set(plots) == {"/loadcell/force_n", "/loadcell/counts", "/injector/position",
                          "/injector/speed"}  # fmt: skip
    for view in plots.values():
        assert view["TimeAxis:view_range"] == {"start": None, "end": None}  # infinite
    assert panels["TimePanelBlueprint:timeline"] == rp.TIME
    # Wall contact only where the rod is injected (x > 0).
    xs = [p[0] for row in column_rows(out, "/world/rod/contact", "Points3D:positions")
          if row for p in row]  # fmt: skip
    assert xs and min(xs) > 0


def test_replay_cli_prints_how_to_open(recording, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "cli.rrd"
    assert main(["replay", str(recording), "-o", str(out), "--open"]) == 0
    text = capsys.readouterr().out
    assert f"rerun {out}" in text and "no display" in text
    assert out.stat().st_size > 10_000


def test_replay_of_a_foreign_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap")
    assert main(["replay", str(bad)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "not an MCAP file" in err


def test_metadata_markdown_shortens_and_shows_the_case():
    text = rp.metadata_markdown("case", {"toml": "a = 1\n", "x": "y" * 400})
    assert "```toml\na = 1\n```" in text and "..." in text and "| x |" in text
