"""Unreadable files give one-line RecordingErrors (with the recover hint where it
helps), in the API and on the command line, never a traceback."""

import subprocess
import sys

import numpy as np
import pytest
from cli_run import lockup
from mcap.reader import SeekingReader
from mcap.writer import Writer as McapWriter

from sim.errors import RecordingError
from sim.recording import RecordingReader, RecordingWriter, channels


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    path = tmp_path_factory.mktemp("bad") / "good.mcap"
    with RecordingWriter(path, flush_interval_s=0.01) as w:
        for i in range(0, 3000, 10):
            t = np.arange(i, i + 10) * 1_000_000
            w.force(t, np.arange(i, i + 10), np.zeros(10), np.zeros(10))
            if i % 500 == 0:
                w.flush()  # several chunks
        w.event(5, "note", "x")
    return path


def cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True, timeout=120
    )


def foreign(path, topic="/imu", schema_name="acme.Imu", encoding="protobuf", data=b"\x08\x01"):
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile="", library="somebody else")
        sid = w.register_schema(schema_name, encoding, b"")
        cid = w.register_channel(topic, encoding, sid)
        w.add_message(cid, 1, data, 1)
        w.finish()


def cases(good, tmp):
    blob = good.read_bytes()
    (tmp / "zero.mcap").write_bytes(b"")
    (tmp / "magic.mcap").write_bytes(b"PK\x03\x04" + blob[4:])
    (tmp / "truncated.mcap").write_bytes(blob[: len(blob) // 2])
    (tmp / "tail.mcap").write_bytes(blob[:-5])
    foreign(tmp / "foreign.mcap")
    foreign(tmp / "schema.mcap", topic=channels.FORCE.topic, schema_name="acme.Force")
    foreign(
        tmp / "json.mcap",
        topic=channels.EVENTS.topic,
        schema_name="lockup.v1.Event",
        encoding="json",
        data=b"{}",
    )
    return {
        "zero.mcap": r"empty file \(0 bytes\)",
        "magic.mcap": r"not an MCAP file \(wrong magic bytes\)",
        "truncated.mcap": "truncated or unfinished recording.*lockup recover",
        "tail.mcap": "truncated or unfinished recording.*lockup recover",
        "foreign.mcap": r"not a lockup recording \(no lockup.v1 channels; topics: /imu\)",
        "schema.mcap": "channel /loadcell/force has schema 'acme.Force'.*expects 'lockup.v1.ForceBatch'",
        "json.mcap": "channel /events has schema 'lockup.v1.Event' .*'json' messages",
        "missing.mcap": "cannot open",
    }


def test_bad_files_raise_one_line_errors(good, tmp_path):
    for name, pattern in cases(good, tmp_path).items():
        with pytest.raises(RecordingError, match=pattern) as info:
            RecordingReader(tmp_path / name)
        assert "\n" not in str(info.value), name


def test_corrupt_chunk_is_reported_on_read(good, tmp_path):
    blob = bytearray(good.read_bytes())
    with open(good, "rb") as fh:
        chunk = SeekingReader(fh).get_summary().chunk_indexes[1]
    # zero 8 bytes inside the chunk's compressed records
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2
    blob[mid : mid + 8] = bytes(8)
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(blob))
    with (
        pytest.raises(RecordingError, match="corrupt recording.*lockup recover") as info,
        RecordingReader(path) as r,
    ):
        r.force()
    assert "\n" not in str(info.value)


def test_cli_inspect_bad_files_one_line(good, tmp_path):
    for name in cases(good, tmp_path):
        r = lockup("inspect", str(tmp_path / name))  # in-process: the same main()
        assert r.returncode == 2, (name, r.stderr)
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
        assert r.stderr.startswith("lockup inspect: error: ")
    r = cli("inspect", str(tmp_path / "truncated.mcap"))  # and once through the interpreter
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert f"lockup recover {tmp_path / 'truncated.mcap'}" in r.stderr


def test_cli_recover_bad_files_one_line(tmp_path):
    (tmp_path / "zero.mcap").write_bytes(b"")
    (tmp_path / "text.mcap").write_text("hello")
    for run, name, message in [
        (cli, "zero.mcap", "nothing to recover"),  # through the interpreter
        (lockup, "text.mcap", "wrong magic"),  # in-process
    ]:
        r = run("recover", str(tmp_path / name))
        assert r.returncode == 2 and message in r.stderr and r.stderr.count("\n") == 1
