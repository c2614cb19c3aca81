"""The project's exception tree and the command's exit status.

Every error a user can cause derives from `LockupError`; the CLI prints such an
error as one line instead of a traceback and exits with the error's `exit_code`.
Each package derives its own base from it (`rig.errors.RigError`,
`analysis.errors.AnalysisError`).

    LockupError            exit 1 unless a subclass says otherwise
    +-- ConfigError        bad parameter or config file (also a ValueError): exit 2
    +-- SimulationError    the engine could not continue (blow-up, bad step): exit 1
    +-- RecordingError     unreadable, truncated or foreign recording given: exit 2
    +-- OutputError        a refused output path (a ConfigError and a RecordingError): exit 2

Exit status of `lockup` (`exit_code_for`):

    0    success
    1    the work failed: a hardware fault, a safety stop, an engine blow-up,
         unreadable data discovered mid-way
    2    usage error or invalid input: a bad option, an invalid config value, a wrong,
         missing or corrupt input file, a refused output path
    130  interrupted (Ctrl-C, SIGTERM)
    141  the reader of the output went away (`lockup inspect ... | head`)
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141


class LockupError(Exception):
    """Base of all errors meant for the user; the message is one line.

    `exit_code` is the class's exit status; an instance may carry its own (e.g. a
    recording that turns unreadable half-way through a run: `EXIT_FAILURE`)."""

    exit_code: int = EXIT_FAILURE

    def __init__(self, *args: object, exit_code: int | None = None) -> None:
        super().__init__(*args)
        if exit_code is not None:
            self.exit_code = exit_code


class ConfigError(LockupError, ValueError):
    """A parameter is out of range or a config file has an unknown key."""

    exit_code = EXIT_USAGE


class SimulationError(LockupError):
    """The simulation stopped: blow-up, an unstable time step, a bad state."""


class RecordingError(LockupError):
    """A recording cannot be read or written."""

    exit_code = EXIT_USAGE


class OutputError(ConfigError, RecordingError):
    """An output path is refused before any work: it exists, is an input, is a
    directory, has the wrong suffix, or its folder is missing or not writable."""


_USAGE_OS_ERRORS = (
    FileNotFoundError,
    FileExistsError,
    IsADirectoryError,
    NotADirectoryError,
    PermissionError,
)


def exit_code_for(exc: BaseException) -> int | None:
    """The exit status for an error the CLI reports in one line; None for anything
    else (a bug: its traceback is shown)."""
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    if isinstance(exc, BrokenPipeError):
        return EXIT_BROKEN_PIPE
    if isinstance(exc, LockupError):
        return int(exc.exit_code)
    if isinstance(exc, _USAGE_OS_ERRORS):
        return EXIT_USAGE  # a missing input, a refused output path
    if isinstance(exc, OSError):
        return EXIT_FAILURE  # the disk filled up, a device went away, ...
    return None
