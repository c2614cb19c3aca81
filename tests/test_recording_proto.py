"""The protobuf code is generated reproducibly; each channel is defined once and
its schema in the file is enough to decode it (no generated code needed)."""

from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from sim.recording import channels
from sim.recording.proto import generate
from sim.recording.proto import lockup_v1_pb2 as pb


def test_generated_code_matches_committed(tmp_path):
    written = generate.generate(tmp_path)
    assert [p.name for p in written] == generate.generated_names()
    for path in written:
        committed = generate.PROTO_DIR / path.name
        assert path.read_text() == committed.read_text(), (
            f"{committed.name} is stale: run `make proto` and commit the result"
        )


def test_channels_are_unique_and_protobuf():
    topics = [c.topic for c in channels.CHANNELS]
    keys = [c.key for c in channels.CHANNELS]
    assert len(set(topics)) == len(topics) and len(set(keys)) == len(keys)
    for c in channels.CHANNELS:
        assert c.schema_encoding == c.message_encoding == "protobuf"
        assert channels.BY_TOPIC[c.topic] is c and channels.BY_KEY[c.key] is c
    assert channels.FRAMES.schema_name == "foxglove.CompressedImage"
    assert {c.schema_name for c in channels.CHANNELS} >= {
        "lockup.v1.ForceBatch",
        "lockup.v1.InjectorState",
        "lockup.v1.RodShape",
        "lockup.v1.Event",
    }


def test_schema_data_is_self_describing():
    """A reader with only the file's schema (as Foxglove/rerun have) decodes our messages."""
    msg = pb.ForceBatch(t_ns=[1, 2], seq=[7, 8], counts=[-3, 4], force_n=[0.5, 0.25])
    for i, spec in enumerate(channels.CHANNELS, start=1):
        schema = Schema(id=i, name=spec.schema_name, encoding="protobuf", data=spec.schema_data)
        decode = DecoderFactory().decoder_for("protobuf", schema)
        assert decode is not None
        if spec is channels.FORCE:
            out = decode(msg.SerializeToString())
            assert list(out.counts) == [-3, 4] and list(out.force_n) == [0.5, 0.25]
