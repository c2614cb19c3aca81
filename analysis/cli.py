"""Subcommands of `lockup` owned by `analysis`."""

from __future__ import annotations

from typing import Any


def register(subparsers: Any) -> None:
    """Add analysis's subcommands to `lockup` (none yet)."""
