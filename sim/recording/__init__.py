"""The recording format: MCAP files with protobuf channels, one for simulated and
real runs alike (see `sim.recording.channels` for the channels).

    from sim.recording import RecordingWriter, RecordingReader, channels
"""

from sim.recording import channels
from sim.recording.reader import ChannelInfo, RecordingReader
from sim.recording.records import Event, ForceSeries, Frame, InjectorSeries, RodSnapshot
from sim.recording.writer import RecordingWriter

__all__ = [
    "ChannelInfo",
    "Event",
    "ForceSeries",
    "Frame",
    "InjectorSeries",
    "RecordingReader",
    "RecordingWriter",
    "RodSnapshot",
    "channels",
]
