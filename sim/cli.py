"""The `lockup` command.

Each package owns its subcommands: it exposes `register(subparsers)` under the
`lockup.commands` entry-point group (see pyproject.toml), and `main` discovers
them, so `sim` never imports `rig` or `analysis`. Handlers import their heavy
dependencies lazily so that `lockup --help` stays fast.

Any `LockupError` (bad input, unreadable file, a stopped run) is printed as one
line and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points
from typing import Any

from sim.errors import LockupError

# The subcommand modules of `sim`; each has `add_parser(subparsers)`.
_SIM_COMMANDS = (
    "sim.commands.theory",
    "sim.commands.simulate",
    "sim.commands.study",
    "sim.commands.inspect",
    "sim.commands.recover",
)


def register(subparsers: Any) -> None:
    """Add sim's subcommands (theory, simulate, inspect, recover) to `lockup`."""
    import importlib

    for module in _SIM_COMMANDS:
        importlib.import_module(module).add_parser(subparsers)


def build_parser() -> argparse.ArgumentParser:
    from sim.commands import OneLineParser  # a usage error is one line, too

    parser = OneLineParser(
        prog="lockup",
        description="Digital twin of the rod-injection lock-up rig (Miller et al. 2015).",
    )
    from sim import __version__

    parser.add_argument("--version", action="version", version=f"lockup-twin {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for ep in sorted(entry_points(group="lockup.commands"), key=lambda e: e.name):
        ep.load()(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.handler(args)
    except LockupError as exc:
        print(f"lockup {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        detail = str(exc).splitlines()[0] if str(exc) else ""
        print(
            f"lockup {args.command}: interrupted{': ' + detail if detail else ''}", file=sys.stderr
        )
        return 130
    except BrokenPipeError:  # the reader went away (`lockup inspect ... | head`)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
