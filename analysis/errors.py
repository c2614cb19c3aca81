"""The analysis package's errors (one-line messages, printed by the CLI).

LockupError (sim.errors)
+-- AnalysisError        an analysis cannot be carried out on the data given (exit 2)
    +-- CalibrationError the background does not show what the camera calibration needs
"""

from __future__ import annotations

from sim.errors import EXIT_USAGE, LockupError


class AnalysisError(LockupError):
    """An analysis cannot be carried out on the data given."""

    exit_code = EXIT_USAGE


class CalibrationError(AnalysisError):
    """Pipe walls or the injector's edge cannot be found in the background frames."""
