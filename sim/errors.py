"""The project's exception tree.

Every error a user can cause derives from `LockupError`; the CLI prints such an
error as one line (and exits 2) instead of a traceback. Each package derives its
own base from it (`rig.errors.RigError`, `analysis.errors.AnalysisError`).

    LockupError
    +-- ConfigError        bad parameter or config file (also a ValueError)
    +-- SimulationError    the engine could not continue (blow-up, bad step)
    +-- RecordingError     unreadable, truncated or foreign recording
    +-- OutputError        a refused output path (a ConfigError and a RecordingError)
"""

from __future__ import annotations


class LockupError(Exception):
    """Base of all errors meant for the user; the message is one line."""


class ConfigError(LockupError, ValueError):
    """A parameter is out of range or a config file has an unknown key."""


class SimulationError(LockupError):
    """The simulation stopped: blow-up, an unstable time step, a bad state."""


class RecordingError(LockupError):
    """A recording cannot be read or written."""


class OutputError(ConfigError, RecordingError):
    """An output path is refused before any work: it exists, is an input, is a
    directory, has the wrong suffix, or its folder is missing or not writable."""
