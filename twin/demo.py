"""`lockup demo`: the paper's D = 12 mm case as a full test on the virtual rig.

Simulate the case (the reference), run the rig's test protocol (tare, inject to
lock-up, withdraw) on the emulated devices driven by the live twin (the simulator
stepped during the test with the injectors' actual motion), write the recording
to recordings/ under a new name, review it (analysis: video, force, the
simulation and the theory side by side in rerun) and print the summary.
Needs no hardware and no display.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from rig.clock import Clock
from rig.config import RigConfig
from rig.protocol import ConsoleOperator, run_test
from rig.virtual import open_virtual_devices, simulate_for
from sim.presets import paper_case


def demo_config(
    pipe_diameter_m: float = 12.0e-3, runs: int = 1, output_dir: str | Path = "recordings"
) -> RigConfig:
    """The rig as the paper ran it (section 3.3), filmed from the side at 1280x256."""
    return RigConfig(name="virtual desk rig").with_overrides(
        {
            "protocol.runs": runs,
            "protocol.tare_s": 5.0,
            "protocol.withdraw_speed_m_s": 0.2,
            "protocol.output_dir": str(output_dir),
            "camera.view": "side",
            "camera.width_px": 1280,
            "camera.height_px": 256,
            "camera.field_start_m": -0.005,
            "camera.field_length_m": 0.305,
            "case.name": paper_case(pipe_diameter_m).name,
            "case.pipe.inner_diameter_m": pipe_diameter_m,
        }
    )


@dataclass(frozen=True)
class DemoResult:
    recording: Path
    review: Path
    table: str


def run_demo(
    *,
    pipe_diameter_m: float = 12.0e-3,
    runs: int = 1,
    speedup: float = 1.0,
    output_dir: str | Path = "recordings",
    open_viewer: bool = False,
    progress: bool = True,
) -> DemoResult:
    """Run the demo; return the recording, the review (.rrd) and the summary table."""
    from analysis.review import build_review

    config = demo_config(pipe_diameter_m, runs, output_dir)
    say = print if progress else (lambda *a, **k: None)
    say(f"1/3 simulating {config.case.name} at the commanded speed (the reference)")
    result = simulate_for(config, progress=progress)
    clock = Clock(speedup=speedup)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = Path(output_dir) / f"demo-{config.case.name}-{stamp}.mcap"
    say(
        f"2/3 running the test protocol on the virtual rig ({speedup:g}x real time; "
        "the live twin steps the simulator with the injectors' motion)"
    )
    devices = open_virtual_devices(config, clock, progress=progress)
    try:
        test = run_test(config, devices, ConsoleOperator(assume_yes=True), path)
    finally:
        devices.close()
    say(f"    recording: {test.path}")
    say("3/3 reviewing the recording against the simulation and the theory")
    review = build_review(test.path, sim=result, spawn=open_viewer, run=0)
    return DemoResult(test.path, review.path, review.table())
