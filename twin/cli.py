"""Subcommands of `lockup` owned by the composition layer: `lockup demo`.

lockup demo                               the D = 12 mm test on the virtual rig, reviewed
"""

from __future__ import annotations

import argparse
from typing import Any


def register(subparsers: Any) -> None:
    """Add `lockup demo`."""
    _add_demo(subparsers)


def _add_demo(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the paper's D = 12 mm test on the virtual rig, recorded and reviewed",
        description="Simulate the paper's Fig. 3 case, run the test protocol on the virtual rig "
        "(tare, inject to lock-up, withdraw), write the recording to recordings/ under a new "
        "name, review it in rerun and print l_h and P_h from the video, the force, the "
        "simulation and the theory. No hardware or display needed.",
    )
    p.add_argument("--pipe-diameter", type=float, default=12.0e-3, metavar="M",
                   help="pipe inner diameter, m (default 0.012)")  # fmt: skip
    p.add_argument(
        "--runs", type=int, default=1, help="injections (default 1; the first is reviewed)"
    )
    p.add_argument("--speedup", type=float, default=1.0,
                   help="virtual rig clock speed-up (default 1: past lock-up the live twin "
                   "needs about half a core per real second; faster runs lag and say so)")  # fmt: skip
    p.add_argument("--output-dir", default="recordings", help="where the recording goes")
    p.add_argument("--open", action="store_true", help="open the rerun viewer (needs a display)")
    p.set_defaults(handler=demo)


def demo(args: argparse.Namespace) -> int:
    from twin.demo import run_demo

    out = run_demo(pipe_diameter_m=args.pipe_diameter, runs=args.runs, speedup=args.speedup,
                   output_dir=args.output_dir, open_viewer=args.open)  # fmt: skip
    print()
    print(out.table)
    print(
        f"\nrecording: {out.recording}\nreview:    {out.review}  (open it with: rerun {out.review})"
    )
    return 0
