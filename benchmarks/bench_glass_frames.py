"""The live twin's camera with the glass pipe's optics: time per frame against the
59.94 fps budget (16.68 ms), per effect and strength of `sim.optics.EFFECTS`.

    python benchmarks/bench_glass_frames.py [--width 1280] [--height 256] [--effects fresnel,all]

Per row: the tabulated renderer's build time (once per camera and optics) and its time
per 1280x256 frame (median and best of the rod shapes of `bench_optics_tracking.shapes`,
each rendered several times), the real-time factor (budget / median frame time), and in
the same run the idealised `FrameRenderer` (the twin's "ideal" optics) and one frame of
`sim.optics.render` (ray by ray, "glass_rays") as references. Single-threaded.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_optics_tracking import shapes  # noqa: E402

from rig.live_twin import FrameRenderer  # noqa: E402
from sim import optics  # noqa: E402
from sim.camera import CameraModel  # noqa: E402
from sim.optics_table import GlassRenderer  # noqa: E402
from sim.presets import DEFAULT  # noqa: E402

BUDGET_MS = 1e3 * 1001 / 60000
D = DEFAULT.rod.diameter_m


def frame_times(render, rods, repeats: int = 4) -> np.ndarray:
    out = []
    for _ in range(repeats):
        for rod in rods:
            t0 = time.perf_counter()
            render(rod)
            out.append(time.perf_counter() - t0)
    return np.array(out) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=256)
    ap.add_argument("--effects", default=",".join(optics.EFFECTS))
    args = ap.parse_args()
    cam = CameraModel(width_px=args.width, height_px=args.height)
    rods = list(shapes(cam).values())
    ideal = FrameRenderer(cam, D)
    ideal.render(rods[0])
    t_ideal = frame_times(ideal.render, rods)
    print(f"camera {args.width}x{args.height}, budget {BUDGET_MS:.2f} ms a frame (59.94 fps)")
    print(f"ideal FrameRenderer: median {np.median(t_ideal):.2f} ms, best {t_ideal.min():.2f} ms\n")
    print(
        "| effect | strength | build s | frame ms (median) | best ms | real-time factor | rays: one frame s |"
    )
    print("|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for name in args.effects.split(","):
        for k, o in enumerate(optics.EFFECTS[name]):
            t0 = time.perf_counter()
            table = GlassRenderer(cam, o, D)
            build = time.perf_counter() - t0
            table.render(rods[0], rng)
            t = frame_times(lambda rod, table=table: table.render(rod, rng), rods)
            scene = optics.make_scene(cam, o)
            t0 = time.perf_counter()
            optics.render(scene, rods[3], D, rng)
            rays = time.perf_counter() - t0
            print(
                f"| {name} | {k + 1} | {build:.1f} | {np.median(t):.2f} | {t.min():.2f} | "
                f"{BUDGET_MS / np.median(t):.1f} | {rays:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
