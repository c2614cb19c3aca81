"""Corruption is detected (summary CRC, chunk CRCs, footer magic, data-section CRC)
and `recover` keeps everything intact: a damaged chunk loses that chunk only, and
the report says per channel what was lost ("nothing lost" only when true)."""

import struct

import numpy as np
import pytest
from mcap.reader import SeekingReader
from mcap.writer import Writer as McapWriter

from sim.cli import main
from sim.errors import RecordingError
from sim.recording import RecordingReader, RecordingWriter, channels
from sim.recording.files import part_path
from sim.recording.inspect import inspect
from sim.recording.reader import FOOTER_RECORD_SIZE, MCAP_MAGIC
from sim.recording.recover import recover

N_CHUNKS = 20
PER_CHUNK = 100


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    path = tmp_path_factory.mktemp("integrity") / "good.mcap"
    with RecordingWriter(path, metadata={"case": {"name": "c"}}) as w:
        for i in range(N_CHUNKS):
            t = np.arange(i * PER_CHUNK, (i + 1) * PER_CHUNK) * 1_000_000
            w.force(t, np.arange(i * PER_CHUNK, (i + 1) * PER_CHUNK), np.zeros(PER_CHUNK),
                    np.zeros(PER_CHUNK))  # fmt: skip
            w.event(int(t[0]), "note", f"chunk {i}")
            w.flush()  # one force chunk and one events chunk per step
    return path


def chunk_indexes(path):
    with open(path, "rb") as fh:
        return SeekingReader(fh).get_summary().chunk_indexes


def summary_start(blob):
    return struct.unpack_from("<Q", blob, len(blob) - len(MCAP_MAGIC) - FOOTER_RECORD_SIZE + 9)[0]


def flipped(blob, pos, path):
    b = bytearray(blob)
    b[pos] ^= 0x40
    path.write_bytes(bytes(b))
    return path


def test_writer_fills_the_data_section_crc(good):
    blob = good.read_bytes()
    at = summary_start(blob) - 13
    opcode, length, crc = struct.unpack_from("<BQI", blob, at)
    assert opcode == 0x0F and length == 4 and crc != 0
    with RecordingReader(good) as r:
        r.verify()


def test_flipped_byte_in_summary_is_an_error_not_other_numbers(good, tmp_path, capsys):
    blob = good.read_bytes()
    start = summary_start(blob)
    for k, pos in enumerate(range(start + 5, len(blob) - 8 - FOOTER_RECORD_SIZE, 97)):
        bad = flipped(blob, pos, tmp_path / f"s{k}.mcap")
        with pytest.raises(RecordingError, match="corrupt summary|corrupt footer"):
            RecordingReader(bad)
        assert main(["inspect", str(bad)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err


def test_footer_magic_and_data_crc_are_checked(good, tmp_path):
    blob = good.read_bytes()
    with pytest.raises(RecordingError, match="no MCAP magic at the end"):
        RecordingReader(flipped(blob, len(blob) - 3, tmp_path / "m.mcap"))
    # a byte in a message index (outside any chunk's CRC): inspect's data CRC finds it
    idx = chunk_indexes(good)[3]
    pos = idx.chunk_start_offset + idx.chunk_length + 20
    with pytest.raises(RecordingError, match="corrupt data section"):
        inspect(flipped(blob, pos, tmp_path / "i.mcap"))


def chunk_topics(path, index):
    """Messages per topic inside one chunk of an intact file."""
    from mcap.records import Chunk, Message
    from mcap.stream_reader import ReadDataStream, breakup_chunk

    with open(path, "rb") as fh:
        summary = SeekingReader(fh).get_summary()
        fh.seek(index.chunk_start_offset + 9)
        chunk = Chunk.read(ReadDataStream(fh))
    out = {}
    for rec in breakup_chunk(chunk):
        if isinstance(rec, Message):
            topic = summary.channels[rec.channel_id].topic
            out[topic] = out.get(topic, 0) + 1
    return out


def test_recover_skips_one_damaged_chunk_and_goes_on(good, tmp_path):
    blob = good.read_bytes()
    indexes = chunk_indexes(good)
    target = indexes[len(indexes) // 2]
    in_chunk = chunk_topics(good, target)
    pos = target.chunk_start_offset + target.chunk_length - 30  # inside the compressed data
    bad = flipped(blob, pos, tmp_path / "chunk.mcap")
    with pytest.raises(RecordingError, match="corrupt"), RecordingReader(bad) as r:
        r.force()
        r.events()
    report = recover(bad, tmp_path / "out.mcap")
    with RecordingReader(good) as r:
        total = {info.topic: info.message_count for info in r.channels.values()}
    lost = {t: n - report.messages.get(t, 0) for t, n in total.items() if n}
    # exactly that chunk is lost, and the report says so per channel
    assert {t: n for t, n in lost.items() if n} == in_chunk
    for topic, n in in_chunk.items():
        assert report.lost[topic].messages == n
        assert report.lost[topic].spans_ns and f"lost on {topic}: {n} messages" in report.summary()
    assert "nothing was lost" not in report.summary() and not report.nothing_lost
    with RecordingReader(tmp_path / "out.mcap") as r:  # the rest is readable and complete
        # the damaged chunk held one flush interval: at most PER_CHUNK force samples
        assert N_CHUNKS * PER_CHUNK - PER_CHUNK <= len(r.force()) < N_CHUNKS * PER_CHUNK
        assert len(r.events()) == N_CHUNKS - in_chunk.get(channels.EVENTS.topic, 0)


def test_recover_of_an_intact_file_says_nothing_lost(good, tmp_path):
    report = recover(good, tmp_path / "same.mcap")
    assert report.nothing_lost and "nothing was lost" in report.summary()
    assert report.missing == {}


def test_recover_refuses_its_input_and_a_directory(good, tmp_path, capsys):
    assert main(["recover", str(good), "-o", str(good)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert main(["recover", str(good), "-o", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
    assert main(["recover", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_undecodable_and_foreign_messages_are_reported(tmp_path):
    path = tmp_path / "mixed.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile=channels.PROFILE, library="test")
        spec = channels.EVENTS
        sid = w.register_schema(spec.schema_name, spec.schema_encoding, spec.schema_data)
        cid = w.register_channel(spec.topic, spec.message_encoding, sid)
        fid = w.register_channel("/imu", "protobuf", w.register_schema("acme.Imu", "protobuf", b""))
        w.add_message(cid, 1, b"\xff\xff\xff", 1)  # not a lockup.v1.Event
        w.add_message(cid, 2, spec.message_type(kind="note", text="ok").SerializeToString(), 2)
        w.add_message(fid, 3, b"\x08\x01", 3)
        w.finish()
    report = recover(path, tmp_path / "fixed.mcap")
    assert report.lost[spec.topic].undecodable == 1
    assert report.messages[spec.topic] == 1 and report.foreign == {"/imu": 1}
    text = report.summary()
    assert "1 messages that do not decode" in text and "without decoding" in text
    assert not report.nothing_lost


def test_interrupted_writer_stays_part_and_says_so(tmp_path):
    path = tmp_path / "run.mcap"
    with pytest.raises(KeyboardInterrupt), RecordingWriter(path) as w:
        w.force([1, 2], [0, 1], [0, 0], [0.0, 0.0])
        raise KeyboardInterrupt
    assert not path.exists() and part_path(path).exists()
    with RecordingReader(part_path(path)) as r:
        assert r.interrupted is not None and "interrupted" in r.interrupted["reason"]
        assert len(r.force()) == 2
    report = recover(part_path(path))
    assert report.output == path and "interrupted" in report.summary()
