"""The live twin's real-time factor: the paper's pipes run through the test protocol on
the virtual rig (the demo's set-up: 0.1 m/s, 1280x256 frames, 1 s tare) at clock
speed-ups 1, 2 and 4.

For the injection (inject_start to withdraw_start) it prints the real-time factor the
engine reached (rig seconds the engine advanced per real second; the clock's speed-up
is the most it can be; injection to lock-up or 1.3 x Eq. 9), its capacity (rig seconds per second spent stepping, what an
idle core would give), the largest lag behind the clock and the twin_lag events. The
machine's load average is printed first: on a shared machine rerun it idle.

    python benchmarks/bench_live_twin.py                 # all six pipes, 1/2/4x
    python benchmarks/bench_live_twin.py 12 21.7 --speedups 2 4
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from rig.clock import Clock
from rig.errors import SafetyStop
from rig.protocol import ScriptedOperator, run_test
from rig.virtual import open_live_rig
from sim import theory
from sim.recording import RecordingReader
from twin.demo import demo_config

PIPES_MM = (6.6, 12.0, 14.0, 18.5, 21.7, 33.6)


def one(diameter_mm: float, speedup: float, out: str) -> dict[str, Any]:
    config = demo_config(diameter_mm * 1e-3, runs=1, output_dir=out)
    c = config.case
    l_l = theory.lockup_length(
        c.rod.bending_stiffness, c.rod.weight_per_length, c.dr_m, c.friction.mu
    )
    config = config.with_overrides(
        {
            "protocol.tare_s": 1.0,
            "protocol.settle_s": 0.1,
            "loadcell.stall_timeout_s": 60.0,
            # past the first self-contact today's engine lets the rod pass through itself:
            # inject at most 1.3 x Eq. 9
            "case.injection.target_length_m": min(config.reach_m, 1.3 * l_l),
        }
    )
    clock = Clock(speedup=speedup)
    emu, twin = open_live_rig(config, clock)
    stop = ""
    path = Path(out) / f"bench-{diameter_mm:g}-{speedup:g}.mcap"
    try:
        run_test(config, emu.devices, ScriptedOperator(), path)
    except SafetyStop as exc:  # e.g. a blow-up withdrawing a rod that passed through itself
        stop = str(exc).split(" (motors")[0]
    finally:
        emu.devices.close()
    with RecordingReader(path) as r:
        events = list(r.events())
        lengths = r.injector().injected_length_m
    t_in = next(e.t_ns for e in events if e.kind == "inject_start")
    ends = [e.t_ns for e in events if e.kind in ("withdraw_start", "safety_stop")]
    t_out = ends[0]
    prog = np.array(twin.progress, dtype=np.float64)
    window = (prog[:, 1] >= t_in) & (prog[:, 1] <= t_out)
    p = prog[window] if window.sum() >= 2 else prog
    real = p[-1, 0] - p[0, 0]
    engine = (p[-1, 2] - p[0, 2]) * 1e-9
    stepping = p[-1, 3] - p[0, 3]
    lags = [e.value for e in events if e.kind == "twin_lag"]
    return {
        "stop": stop,
        "length_m": float(np.max(lengths)),
        "rtf": engine / real,
        "capacity": engine / stepping if stepping > 0 else float("inf"),
        "max_lag_s": max(twin.max_lag_s, max(lags, default=0.0)),
        "lag_events": float(len(lags)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pipes", nargs="*", type=float, default=list(PIPES_MM), help="D in mm")
    ap.add_argument("--speedups", nargs="*", type=float, default=[1.0, 2.0, 4.0])
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(" D mm  speed-up  injected m  real-time factor  capacity  max lag s  lag events")
    with tempfile.TemporaryDirectory() as out:
        for d in args.pipes:
            for s in args.speedups:
                r = one(d, s, out)
                print(
                    f"{d:5.1f}  {s:8g}  {r['length_m']:10.3f}  {r['rtf']:16.2f}  "
                    f"{r['capacity']:8.2f}  {r['max_lag_s']:9.3f}  {r['lag_events']:10.0f}"
                    + (f"  ({r['stop'][:90]})" if r["stop"] else ""),
                    flush=True,
                )


if __name__ == "__main__":
    main()
