"""The `lockup` command.

Each package owns its subcommands: it exposes `register(subparsers)` under the
`lockup.commands` entry-point group (see pyproject.toml), and `main` discovers
them, so `sim` never imports `rig` or `analysis`. Handlers import their heavy
dependencies lazily so that `lockup --help` stays fast.

Any `LockupError` (bad input, unreadable file, a stopped run) is printed as one
line on stderr; the exit status says which kind (`sim.errors.exit_code_for`): 0
success, 1 the work failed, 2 usage error or invalid input, 130 interrupted
(Ctrl-C or SIGTERM), 141 the output's reader went away.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from importlib.metadata import entry_points
from typing import Any

from sim.errors import EXIT_BROKEN_PIPE, EXIT_INTERRUPTED, exit_code_for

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


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)  # a usage error exits 2 here (argparse)
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _interrupt) if in_main else None  # as Ctrl-C
    try:
        rc = args.handler(args)
    except BaseException as exc:
        code = exit_code_for(exc)
        if code is None:
            raise  # a bug: show its traceback
        if code == EXIT_BROKEN_PIPE:  # the reader went away (`lockup inspect ... | head`)
            import os

            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return code
        if code == EXIT_INTERRUPTED:
            detail = str(exc).splitlines()[0] if str(exc) else ""
            what = "interrupted" + (f": {detail}" if detail else "")
        else:
            what = f"error: {exc}"
        print(f"lockup {args.command}: " + what.replace("\n", " "), file=sys.stderr)
        return code
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous or signal.SIG_DFL)
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
