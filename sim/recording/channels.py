"""THE definition of every channel of a lockup recording: topic, message type,
schema and encodings. Writers (simulator, rig) and readers (analysis) import
these specs; no other module spells a topic.

A recording is an MCAP file (profile "lockup") whose channels are all
protobuf-encoded (rerun and Foxglove decode protobuf; frames are
`foxglove.CompressedImage`, shown as images by both):

    topic             message type                 rate        log_time
    /loadcell/force   lockup.v1.ForceBatch         1 kHz       first sample's t_ns
    /injector/state   lockup.v1.InjectorState      ~100 Hz     t_ns
    /camera/image     foxglove.CompressedImage     59.94 fps   t_ns (host arrival)
    /camera/top/image foxglove.CompressedImage     59.94 fps   t_ns (a second camera, top view)
    /rod/shape        lockup.v1.RodShape           59.94 Hz    t_ns
    /events           lockup.v1.Event              sporadic    t_ns

Every time is integer nanoseconds of one monotonic clock. A frame's MCAP
`sequence` is the camera's frame counter and its `publish_time` the camera's own
timestamp (equal to log_time when the camera gives none).

Metadata records: "case" (the Case flattened to section.field -> str, plus
"toml"), "run" (source, software_version, wall_time_offset_ns, format, ...),
"calibration", "camera" (the camera of /camera/image: its view, field, ...) and,
for a two-camera rig, "camera_top" (the camera of /camera/top/image, view "top"; the
first camera is then the side view); the attachment "case.toml" holds the case file.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from google.protobuf.descriptor import FileDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorSet

from sim.model import FRAME_RATE_HZ
from sim.recording.proto import lockup_v1_pb2 as pb

FORMAT = "lockup.v1"
"""The recording format's name and version (the protobuf package of its messages)."""

PROFILE = "lockup"
"""The MCAP header's profile field."""

SCHEMA_ENCODING = "protobuf"
MESSAGE_ENCODING = "protobuf"


@dataclass(frozen=True)
class ChannelSpec:
    """One channel: where it goes, what it carries, how it is encoded."""

    key: str
    """Short name used in reports and APIs ("force", "frames", ...)."""
    topic: str
    message_type: Any
    """The generated protobuf class of the channel's messages."""
    description: str
    nominal_rate_hz: float | None
    """Expected sample rate (None: sporadic); inspect reports gaps against it."""
    chunk_group: str = "series"
    """Channels of one group share MCAP chunks; other groups get chunks of their own
    (a reader of the force then never decompresses frames)."""

    @property
    def schema_name(self) -> str:
        return str(self.message_type.DESCRIPTOR.full_name)

    @property
    def schema_encoding(self) -> str:
        return SCHEMA_ENCODING

    @property
    def message_encoding(self) -> str:
        return MESSAGE_ENCODING

    @cached_property
    def schema_data(self) -> bytes:
        """A FileDescriptorSet of the message's .proto file and its imports."""
        fds = FileDescriptorSet()
        seen: set[str] = set()

        def add(fd: FileDescriptor) -> None:
            for dep in fd.dependencies:
                if dep.name not in seen:
                    seen.add(dep.name)
                    add(dep)
            fd.CopyToProto(fds.file.add())

        add(self.message_type.DESCRIPTOR.file)
        return fds.SerializeToString(deterministic=True)


FORCE = ChannelSpec(
    "force",
    "/loadcell/force",
    pb.ForceBatch,
    "load-cell samples: sequence number, raw counts, injection force P (N)",
    1000.0,
)
INJECTOR = ChannelSpec(
    "injector",
    "/injector/state",
    pb.InjectorState,
    "commanded speed, positions of both injectors, controller state, injected length",
    None,
)
FRAMES = ChannelSpec(
    "frames",
    "/camera/image",
    CompressedImage,
    "camera frames as JPEG (foxglove.CompressedImage)",
    FRAME_RATE_HZ,
    chunk_group="frames",
)
TOP_FRAMES = ChannelSpec(
    "top_frames",
    "/camera/top/image",
    CompressedImage,
    "frames of the second camera, filming the pipe from the top, as JPEG",
    FRAME_RATE_HZ,
    chunk_group="frames",
)
FRAME_CHANNELS: tuple[str, ...] = ("frames", "top_frames")
"""Keys of the channels that carry camera frames."""
ROD = ChannelSpec(
    "rod",
    "/rod/shape",
    pb.RodShape,
    "rod centreline (m, pipe frame) and wall contact per node",
    None,
    chunk_group="shapes",
)
EVENTS = ChannelSpec(
    "events",
    "/events",
    pb.Event,
    "run start/end, tare, helical initiation, lock-up, safety stops, notes",
    None,
)

CHANNELS: tuple[ChannelSpec, ...] = (FORCE, INJECTOR, FRAMES, TOP_FRAMES, ROD, EVENTS)
BY_TOPIC: dict[str, ChannelSpec] = {c.topic: c for c in CHANNELS}
BY_KEY: dict[str, ChannelSpec] = {c.key: c for c in CHANNELS}

FORCE_BATCH_MAX_SAMPLES = 50
"""A ForceBatch holds at most this many samples ..."""
FORCE_BATCH_MAX_SPAN_NS = 50_000_000
"""... spanning less than this from its first sample (readers look back this far)."""

EVENT_KINDS: tuple[str, ...] = (
    "run_start",
    "run_end",
    "tare_done",
    "inject_start",
    "withdraw_start",
    "helical_initiation",
    "lockup",
    "safety_stop",
    "note",
    "target_reached",
    "twin_lag",  # the virtual rig's live twin fell behind the clock; value: the lag, s
    "fault",  # a device fault as it happened (garbage, CRC errors, drops, stalls, lost links)
)

METADATA_CASE = "case"
METADATA_RUN = "run"
METADATA_CALIBRATION = "calibration"
METADATA_CAMERA = "camera"
METADATA_CAMERA_TOP = "camera_top"
METADATA_INTERRUPTED = "interrupted"
"""Written when a recording did not finish (Ctrl-C, SIGTERM, a failed run): it
stays NAME.part; keys reason, complete ("false"), wall_time_ns, note."""
ATTACHMENT_CASE = "case.toml"
RUN_SOURCES: tuple[str, ...] = ("simulation", "rig", "virtual-rig")

MEDIA_TYPES: dict[str, str] = {
    ".toml": "application/toml",
    ".json": "application/json",
    ".txt": "text/plain",
    ".csv": "text/csv",
    ".png": "image/png",
    ".jpg": "image/jpeg",
}


def media_type(name: str) -> str:
    """The media type recorded for an attachment, from its name's extension."""
    suffix = name[name.rfind(".") :].lower() if "." in name else ""
    return MEDIA_TYPES.get(suffix, "application/octet-stream")
