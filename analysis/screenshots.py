"""Look at the .rrd files as a person would: open each in rerun's own viewer (native,
software rendering under Xvfb: no GPU or display needed) and save what the window
shows, at chosen moments.

    python -m analysis.screenshots --recording RUN.mcap --sim SIM.mcap -o docs/images
    make screenshots          # a virtual-rig test and a simulation, then the above

Per kind of .rrd: the review of a virtual-rig run as it opens (the end of the
injection, lock-up), with its events log in front, and cut at helical initiation, the replay at the first
lock-up, and the comparison of every run. A moment is chosen by logging a copy
of the .rrd cut at that moment (the blueprint opens "following", i.e. at the end
of the data). Needs `xvfb-run` (Debian: xvfb xauth mesa-vulkan-drivers
libgl1-mesa-dri) and the `rerun` executable of the rerun-sdk package.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import AnalysisError
from analysis.replay import LENGTH, TIME

SIZE = (1600, 900)
"""Window size in logical points; the viewer saves it at twice that in pixels."""


def viewer_missing() -> str | None:
    """Why no screenshot can be taken here (None: it can)."""
    if shutil.which("xvfb-run") is None:
        return "xvfb-run missing (apt-get install xvfb xauth mesa-vulkan-drivers libgl1-mesa-dri)"
    if _rerun_exe() is None:
        return "the rerun viewer executable is not on PATH nor beside this Python"
    return None


def _rerun_exe() -> str | None:
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.exists() else shutil.which("rerun")


def screenshot(
    rrd: str | os.PathLike[str],
    png: str | os.PathLike[str],
    size: tuple[int, int] = SIZE,
    timeout_s: float = 300.0,
    blueprint: str | os.PathLike[str] | None = None,
) -> Path:
    """Open `rrd` in a fresh viewer under Xvfb and save the window to `png`
    (`blueprint`: an .rbl file to open it with instead of its own).

    The virtual screen is wider than the window so that the pointer (at the screen's
    centre) is off the window and no hover tooltip is drawn."""
    why = viewer_missing()
    if why is not None:
        raise AnalysisError(f"screenshot: {why}")
    out = Path(png)
    out.parent.mkdir(parents=True, exist_ok=True)
    w, h = size
    cmd = [
        "xvfb-run", "-a", "-s", f"-screen 0 {4 * w + 200}x{h + 100}x24",
        str(_rerun_exe()), "--new", "--window-size", f"{w}x{h}", "--screenshot-to", str(out),
        str(rrd), *([str(blueprint)] if blueprint is not None else []),
    ]  # fmt: skip
    env = {**os.environ, "WINIT_X11_SCALE_FACTOR": "1"}
    try:
        subprocess.run(cmd, check=True, timeout=timeout_s, env=env, capture_output=True)  # noqa: S603
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
        raise AnalysisError(f"screenshot: the viewer did not save {out} ({exc})") from None
    if not out.exists():
        raise AnalysisError(f"screenshot: the viewer did not save {out}")
    return out


def cut_rrd(
    src: str | os.PathLike[str],
    dst: str | os.PathLike[str],
    blueprint: Any,
    *,
    timeline: str,
    upto: float,
    app: str,
) -> Path:
    """A copy of `src` holding the rows at or before `upto` on `timeline` (seconds on
    "time", millimetres on "injected_mm"), and the static rows, with `blueprint`: it
    opens at that moment. Rows not on that timeline are kept."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import rerun as rr
    from rerun.chunk import Chunk, RrdReader

    limit: Any = int(round(upto)) if timeline == LENGTH else np.timedelta64(int(upto * 1e9), "ns")
    stream = rr.RecordingStream(app, recording_id=f"{app}:{Path(dst).stem}")
    stream.save(Path(dst), default_blueprint=blueprint)
    kept = []
    for chunk in RrdReader(Path(src)).stream():
        batch = chunk.to_record_batch()
        if chunk.is_static or timeline not in batch.schema.names:
            kept.append(chunk)
            continue
        col = batch.column(timeline)
        mask = pc.fill_null(pc.less_equal(col, pa.scalar(limit, type=col.type)), True)
        part = batch.filter(mask)
        if part.num_rows:
            kept += Chunk.from_record_batch(part)
    rr.send_chunks(kept, recording=stream)
    stream.flush()
    stream.disconnect()
    return Path(dst)


def review_screenshots(
    recording: str | os.PathLike[str],
    sim: str | os.PathLike[str] | None,
    out_dir: str | os.PathLike[str],
    *,
    compare: Sequence[str | os.PathLike[str]] = (),
    size: tuple[int, int] = SIZE,
    work_dir: str | os.PathLike[str] | None = None,
) -> list[Path]:
    """Every kind of .rrd of `recording`, looked at: the review (as it opens, and at
    helical initiation), the replay (at the first lock-up, else as it opens), and
    the comparison of the runs of `recording` and `compare`. Returns the PNGs."""
    from analysis.compare import write_comparison
    from analysis.replay import replay
    from analysis.review import build_review, review_blueprint

    out = Path(out_dir)
    with tempfile.TemporaryDirectory(dir=work_dir) as tmp:
        work = Path(tmp)
        shots: list[Path] = []
        review = build_review(recording, work / "review.rrd", sim=sim, simulate=sim is None)
        shots.append(screenshot(review.path, out / "review.png", size))
        if review.layout is not None:
            events = review_blueprint(dataclasses.replace(review.layout, tab="events"))
            events.save("lockup-review", work / "events.rbl")
            shots.append(screenshot(review.path, out / "review-events.png", size,
                                    blueprint=work / "events.rbl"))  # fmt: skip
        a = review.analysis
        l_h = a.l_h_m or (review.simulation.l_h_m if review.simulation else None)
        if l_h is not None:
            cut = cut_rrd(review.path, work / "review-lh.rrd", review.blueprint,
                          timeline=LENGTH, upto=(l_h + 0.01) * 1e3, app="lockup-review")  # fmt: skip
            shots.append(screenshot(cut, out / "review-helical.png", size))
        rrd = replay(recording, work / "replay.rrd")
        moment = _first_lockup_s(recording)
        if moment is not None and math.isfinite(moment):
            rrd = cut_rrd(rrd, work / "replay-cut.rrd", _replay_blueprint_of(recording),
                          timeline=TIME, upto=moment, app="lockup-replay")  # fmt: skip
        shots.append(screenshot(rrd, out / "replay.png", size))
        comparison = write_comparison([recording, *compare], work / "runs.rrd")
        shots.append(screenshot(comparison.path, out / "compare.png", size))
    return shots


def _first_lockup_s(recording: str | os.PathLike[str]) -> float | None:
    """Seconds from the recording's start to its first lock-up event (replay's "time")."""
    from sim.recording import RecordingReader

    with RecordingReader(recording) as r:
        for e in r.events():
            if e.kind == "lockup":
                return (e.t_ns - r.start_ns) * 1e-9 + 0.05
    return None


def _replay_blueprint_of(recording: str | os.PathLike[str]) -> Any:
    """The blueprint `replay` gives this recording."""
    from analysis.replay import replay_blueprint_for
    from sim.recording import RecordingReader

    with RecordingReader(recording) as r:
        return replay_blueprint_for(r)


def shrink(png: str | os.PathLike[str], width: int) -> Path:
    """Resize a screenshot in place to `width` pixels (README pictures)."""
    from PIL import Image

    path = Path(png)
    with Image.open(path) as im:
        h = round(im.height * width / im.width)
        small = im.convert("RGB").resize((width, h), Image.Resampling.LANCZOS)
    small.save(path, optimize=True)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.screenshots", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--recording", required=True, help="a recording of a test (.mcap)")
    p.add_argument("--sim", help="a simulated recording to compare (default: simulate)")
    p.add_argument("--compare", nargs="*", default=[], help="more recordings for compare.png")
    p.add_argument("-o", "--output", default="docs/images", help="where the PNGs go")
    p.add_argument("--prefix", default="rerun-", help="prefix of the PNG names")
    p.add_argument("--width", type=int, default=1600, help="PNG width in pixels")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        shots = review_screenshots(args.recording, args.sim, tmp, compare=args.compare)
        out = Path(args.output)
        out.mkdir(parents=True, exist_ok=True)
        for shot in shots:
            dst = out / f"{args.prefix}{shot.name}"
            shutil.copyfile(shrink(shot, args.width), dst)
            print(dst)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
