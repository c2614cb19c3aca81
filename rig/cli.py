"""Subcommands of `lockup` owned by `rig`."""

from __future__ import annotations

from typing import Any


def register(subparsers: Any) -> None:
    """Add rig's subcommands to `lockup` (none yet)."""
