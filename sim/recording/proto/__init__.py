"""The recording's own protobuf messages (package `lockup.v1`), generated from
lockup_v1.proto by `python -m sim.recording.proto.generate` (`make proto`)."""
