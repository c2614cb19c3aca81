"""A writer killed with SIGKILL mid-run: `recover` keeps everything but the last 250 ms."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from mcap.reader import SeekingReader

from sim.cli import main
from sim.errors import RecordingError
from sim.recording import RecordingReader, RecordingWriter
from sim.recording.files import part_path
from sim.recording.recover import default_output, recover

# Acquisition at 1 kHz (samples delivered 1-3 at a time, as a serial driver would)
# plus 59.94 fps frames, paced by the clock; prints the last enqueued sequence numbers.
WRITER = textwrap.dedent(
    """
    import sys, time
    import numpy as np, cv2
    from sim.recording import RecordingWriter
    img = cv2.GaussianBlur((np.random.default_rng(0).random((240, 320)) * 255).astype(np.uint8), (0, 0), 2)
    jpeg = cv2.imencode(".jpg", img)[1].tobytes()
    w = RecordingWriter(sys.argv[1], metadata={"run": {"source": "rig"}},
                        attachments={"case.toml": b"name = 'kill'\\n"})
    t0 = time.monotonic_ns()
    seq = frame = 0
    while True:
        now = time.monotonic_ns()
        while t0 + seq * 1_000_000 <= now:
            w.force([t0 + seq * 1_000_000], [seq], [seq % 1000], [seq * 1e-3])
            seq += 1
        if t0 + frame * 16_683_333 <= now:
            w.frame(now, jpeg, frame)
            frame += 1
        print(seq - 1, frame - 1, flush=True)
        time.sleep(0.001)  # the writer's pace (a 1 kHz rig), not a wait
    """
)

LOSS_LIMIT_S = 0.25


def test_sigkill_then_recover_keeps_all_but_last_250_ms(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True
    )
    try:
        line = proc.stdout.readline()
        assert line, "writer did not start"
        deadline = time.monotonic() + 60
        while int(line.split()[0]) < 1000:  # ~1 s of recording (10 flushes)
            assert time.monotonic() < deadline
            line = proc.stdout.readline()
        os.kill(proc.pid, signal.SIGKILL)
        rest = proc.stdout.read()  # lines written before the kill, still in the pipe
    finally:
        proc.kill()
        proc.wait()
    lines = [ln.split() for ln in [line, *rest.splitlines()]]
    last_seq, last_frame = (int(x) for x in [ln for ln in lines if len(ln) == 2][-1])
    assert not path.exists() and part_path(path).exists()

    report = recover(part_path(path))
    assert report.output == path and not report.complete
    with RecordingReader(path) as r:
        f = r.force()
        kept = int(f.seq[-1])
        # every sample up to the last kept one, in order, none missing
        np.testing.assert_array_equal(f.seq, np.arange(kept + 1))
        print(f"lost {last_seq - kept} ms of force")
        assert last_seq - kept <= LOSS_LIMIT_S * 1000, (last_seq, kept)
        frames = [fr.sequence for fr in r.frames(decode=False)]
        assert frames == list(range(len(frames)))
        assert last_frame - frames[-1] <= LOSS_LIMIT_S * 60000 / 1001 + 1
        assert r.attachments["case.toml"] == b"name = 'kill'\n"
        assert r.metadata["run"]["source"] == "rig"
        assert r.metadata["recovery"]["complete"] == "false"
    assert "cut short" in report.summary()


def test_recover_complete_file_loses_nothing(tmp_path, capsys):
    path = tmp_path / "ok.mcap"
    with RecordingWriter(path, metadata={"case": {"name": "c"}}) as w:
        w.force(np.arange(500), np.arange(500), np.zeros(500), np.ones(500))
        w.event(3, "note", "n")
    assert main(["recover", str(path)]) == 0
    out = capsys.readouterr().out
    assert "nothing was lost" in out
    with RecordingReader(tmp_path / "ok-recovered.mcap") as r:
        assert len(r.force()) == 500 and r.events()[0].text == "n"
        assert r.metadata["case"] == {"name": "c"}
        assert r.metadata["recovery"]["complete"] == "true"
    with pytest.raises(RecordingError, match="refusing to overwrite"):
        recover(path)  # ok-recovered.mcap exists now


def test_recover_truncated_mid_chunk(tmp_path):
    path = tmp_path / "t.mcap"
    with RecordingWriter(path) as w:
        for i in range(20):
            w.force(
                np.arange(i * 100, i * 100 + 100),
                np.arange(i * 100, i * 100 + 100),
                np.zeros(100),
                np.zeros(100),
            )
            w.flush()  # one chunk per 100 samples
    with open(path, "rb") as fh:
        chunk = SeekingReader(fh).get_summary().chunk_indexes[10]
    cut = tmp_path / "cut.mcap"  # ends inside the 11th chunk
    cut.write_bytes(path.read_bytes()[: chunk.chunk_start_offset + chunk.chunk_length // 2])
    report = recover(cut, tmp_path / "out.mcap")
    assert report.bytes_lost > 0 and not report.complete
    with RecordingReader(tmp_path / "out.mcap") as r:
        seq = r.force().seq
    np.testing.assert_array_equal(seq, np.arange(1000))  # the 10 complete chunks
    assert report.lost_span_ns == (1000, 1050)  # from the cut chunk's header


def test_default_output_names(tmp_path):
    assert default_output(tmp_path / "a.mcap.part") == tmp_path / "a.mcap"
    (tmp_path / "a.mcap").write_bytes(b"")
    assert default_output(tmp_path / "a.mcap.part") == tmp_path / "a-recovered.mcap"
    assert default_output(tmp_path / "b.mcap") == tmp_path / "b-recovered.mcap"
