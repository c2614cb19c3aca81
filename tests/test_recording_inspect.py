"""`lockup inspect`: counts, rates, gaps and drops computed from the data."""

import json

import numpy as np
import pytest

from sim.cli import main
from sim.recording import RecordingWriter
from sim.recording.inspect import format_report, inspect

MS = 1_000_000


@pytest.fixture(scope="module")
def gappy(tmp_path_factory):
    """2 s of 1 kHz force with 5 dropped samples and one 30 ms gap; frames with 2 missing."""
    path = tmp_path_factory.mktemp("insp") / "gappy.mcap"
    seq = np.arange(2000)
    seq = np.delete(seq, [100, 101, 102, 500, 1500])  # 5 dropped samples
    t = seq * MS
    t[t > 1200 * MS] += 30 * MS  # the clock stalls once: a 31 ms interval
    frame_seq = [i for i in range(120) if i not in (50, 51)]
    with RecordingWriter(path, metadata={"case": {"name": "g", "toml": "x = 1\n" * 40}}) as w:
        w.force(t, seq, np.zeros(seq.size), np.zeros(seq.size))
        for i in frame_seq:
            w.frame(i * 16_683_333, b"\xff\xd8 not decoded by inspect", i)
        for i in range(0, 2001, 10):
            w.injector(i * MS, 0.1, i * 1e-4, i * 1e-4, "Run")
        w.event(0, "run_start")
    return path


def test_inspect_counts_rates_gaps_drops(gappy):
    rep = inspect(gappy)
    by = {c.topic: c for c in rep.channels}
    f = by["/loadcell/force"]
    assert f.samples == 1995 and f.dropped == 5
    assert f.messages >= 1995 / 50
    assert f.max_interval_s == pytest.approx(0.031)
    assert f.gaps == 4  # the three drops (2, 4 and 2 ms intervals) and the stall
    assert f.rate_hz == pytest.approx(1994 / 2.029, rel=1e-3)
    im = by["/camera/image"]
    assert im.samples == 118 and im.dropped == 2 and im.gaps == 1
    assert im.rate_hz == pytest.approx(60000 / 1001 * 117 / 119, rel=1e-3)
    inj = by["/injector/state"]
    assert inj.samples == 201 and inj.rate_hz == pytest.approx(100) and inj.dropped is None
    assert by["/rod/shape"].samples == 0
    assert rep.duration_s == pytest.approx(2.029 - 0, abs=0.002)


def test_inspect_text_and_json(gappy, capsys):
    text = format_report(inspect(gappy))
    assert "/loadcell/force" in text and "lockup.v1.ForceBatch" in text
    assert "[case]" in text and "(240 chars)" in text  # long values shortened
    assert main(["inspect", str(gappy), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    force = [c for c in data["channels"] if c["topic"] == "/loadcell/force"][0]
    assert force["dropped"] == 5
    assert data["metadata"]["case"]["name"] == "g"
    assert main(["inspect", str(gappy)]) == 0
    assert "dropped" in capsys.readouterr().out
