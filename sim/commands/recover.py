"""`lockup recover FILE`: rewrite a recording cut short into a valid file."""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "recover",
        help="rewrite a recording cut short (crash, kill, power loss) into a valid file",
        description="Copy every complete message, metadata record and attachment of FILE into "
        "a new recording and report what was lost. FILE.mcap.part becomes FILE.mcap; any "
        "other FILE becomes FILE-recovered.mcap. Never overwrites.",
    )
    p.add_argument("file", metavar="FILE", help="the recording to recover (.mcap or .mcap.part)")
    p.add_argument("-o", "--output", metavar="OUT", help="where to write the recovered file")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from sim.recording.recover import recover

    report = recover(args.file, args.output)
    print(report.summary())
    return 0
