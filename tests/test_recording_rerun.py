"""Interoperability: rerun's MCAP import shows the frames as images and decodes the
protobuf channels into structs."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.recording import RecordingWriter

rerun = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402


def rerun_cli() -> str:
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


def test_rerun_mcap_import(tmp_path):
    import cv2

    img = (np.arange(64 * 128).reshape(64, 128) % 251).astype(np.uint8)
    jpeg = cv2.imencode(".jpg", img)[1].tobytes()
    src = tmp_path / "r.mcap"
    with RecordingWriter(src, metadata={"case": {"name": "rr"}}) as w:
        w.force(np.arange(100) * 1_000_000, np.arange(100), np.zeros(100), np.ones(100))
        for i in range(3):
            w.frame(i * 16_683_333, jpeg, i)
            w.rod(i * 16_683_333, np.zeros((3, 5)), np.zeros(5, bool), 0.01 * i)
        w.injector(0, 0.1, 0.0, 0.0, "Run")
        w.event(0, "run_start")
    rrd = tmp_path / "r.rrd"
    r = subprocess.run(
        [rerun_cli(), "mcap", "convert", str(src), "--timeline-type", "duration", "-o", str(rrd)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    columns: dict[str, dict[str, str]] = {}
    rows: dict[str, int] = {}
    for chunk in RrdReader(str(rrd)).stream():
        batch = chunk.to_record_batch()
        cols = columns.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            cols[name] = str(batch.schema.field(name).type)
        if "EncodedImage:blob" in batch.schema.names:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert "EncodedImage:blob" in columns["/camera/image"]
    assert rows["/camera/image"] == 3
    for topic, schema in [
        ("/loadcell/force", "lockup.v1.ForceBatch"),
        ("/injector/state", "lockup.v1.InjectorState"),
        ("/rod/shape", "lockup.v1.RodShape"),
        ("/events", "lockup.v1.Event"),
    ]:
        arrow_type = columns[topic][f"{schema}:message"]
        assert "struct<" in arrow_type, (topic, arrow_type)
    assert (
        "force_n: list<item: double" in columns["/loadcell/force"]["lockup.v1.ForceBatch:message"]
    )
