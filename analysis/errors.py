"""The analysis package's errors (one-line messages, printed by the CLI)."""

from __future__ import annotations

from sim.errors import LockupError


class AnalysisError(LockupError):
    """An analysis cannot be carried out on the data given."""
