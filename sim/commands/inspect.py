"""`lockup inspect FILE`: channels, counts, rates, gaps, drops and metadata of a recording."""

from __future__ import annotations

import argparse
from typing import Any

from sim.commands import print_json


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "inspect",
        help="summarise a recording (.mcap): channels, rates, gaps, drops, metadata",
        description="Print a recording's channels with message counts, duration, rates, the "
        "longest interval and gaps against the nominal rate, dropped samples (from sequence "
        "numbers), and its metadata records and attachments.",
    )
    p.add_argument("file", metavar="FILE", help="a recording (.mcap)")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.add_argument("--full", action="store_true", help="print long metadata values in full")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from sim.recording.inspect import format_report, inspect

    report = inspect(args.file)
    if args.json:
        print_json(report.to_dict())
    else:
        print(format_report(report, full_metadata=args.full))
    return 0
