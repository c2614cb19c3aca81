"""Make the sample recording in recordings/: a short simulated run with every channel.

    python -m sim.recording.sample            # writes recordings/sample-sim-D12.mcap
    python -m sim.recording.sample --replace  # regenerate it

The paper's rod in the D = 12 mm pipe, injected at 0.2 m/s (the rig's fastest,
to keep the file short) until lock-up (about 1 m, 5 s): force at 1 kHz,
injector state at 100 Hz, rod shapes and 640 x 128 side-view frames at 59.94 fps.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sim.model import Case
from sim.presets import paper_case

SAMPLE_PATH = Path(__file__).resolve().parents[2] / "recordings" / "sample-sim-D12.mcap"
SAMPLE_SPEED_M_S = 0.2
SAMPLE_TARGET_M = 1.4
FRAME_SIZE_PX = (640, 128)
JPEG_QUALITY = 70


def sample_case() -> Case:
    case = paper_case(12.0e-3, speed_m_s=SAMPLE_SPEED_M_S)
    return case.with_overrides(
        {"name": "sample-D12.0-v0.2", "injection.target_length_m": SAMPLE_TARGET_M}
    )


def make_sample(path: Path = SAMPLE_PATH, *, progress: bool = True) -> Path:
    """Simulate the sample case and write it to `path` (which must not exist)."""
    from sim.camera import CameraModel
    from sim.engine import simulate
    from sim.recording.simulated import write_simulation

    case = sample_case()
    result = simulate(case, progress=progress)
    width, height = FRAME_SIZE_PX
    camera = CameraModel.for_case(case, width_px=width, height_px=height)
    return write_simulation(
        result, path, camera=camera, seed=0, jpeg_quality=JPEG_QUALITY, progress=progress
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=SAMPLE_PATH, help="where to write it")
    parser.add_argument("--replace", action="store_true", help="replace an existing file")
    args = parser.parse_args(argv)
    if args.replace and args.out.exists():
        # the new sample is made beside the old one, which is replaced only once it exists
        from sim.recording.files import free_name

        new = make_sample(free_name(args.out))
        path = new.replace(args.out)
    else:
        path = make_sample(args.out)
    print(f"{path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
