"""The analysis package's errors (one-line messages, printed by the CLI).

LockupError (sim.errors)
+-- AnalysisError        an analysis cannot be carried out on the data given
    +-- CalibrationError the background does not show what the camera calibration needs
"""

from __future__ import annotations

from sim.errors import LockupError


class AnalysisError(LockupError):
    """An analysis cannot be carried out on the data given."""


class CalibrationError(AnalysisError):
    """Pipe walls or the injector's edge cannot be found in the background frames."""
