"""Subcommands of `lockup` owned by `analysis`: review, replay, compare, figures,
import-video, stereo.

Handlers import their heavy dependencies (rerun, matplotlib, the tracker) lazily
so that `lockup --help` stays fast.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

STUDY_FIGURES_BY_NAME: dict[str, tuple[str, ...]] = {
    "fig4": ("fig4", "fig5"),
    "fig6": ("fig6",),
    "fig7": ("fig7",),
    "fig8": ("fig8",),
}
"""Which figures a study's rows make, by the results table's "name" column."""
DEFAULT_STUDY_FIGURES = ("fig4", "fig5")


def register(subparsers: Any) -> None:
    """Add analysis's subcommands (review, replay, compare, figures) to `lockup`."""
    p = subparsers.add_parser(
        "review",
        help="experiment vs simulation vs theory in rerun (.rrd with a layout)",
        description="Analyse a recording (force, video, rod shapes: l_h, P_h, l_l, mu), print "
        "the table beside the theory, and write an .rrd for the rerun viewer: the frames with "
        "the tracked centreline, the rod in 3-D inside the pipe, P against injected length for "
        "experiment, simulation and theory, the events, a summary. Timelines: time (since "
        "injection) and injected_mm (injected length, millimetres).",
    )
    p.add_argument("recording", metavar="RECORDING", help="a recording (.mcap)")
    sim = p.add_mutually_exclusive_group()
    sim.add_argument("--sim", metavar="SIMRECORDING", help="a simulated recording to compare")
    sim.add_argument(
        "--simulate", action="store_true", help="simulate the recording's case and compare"
    )
    p.add_argument("-o", "--output", metavar="FILE.rrd", help="default: RECORDING-review.rrd")
    p.add_argument(
        "--run",
        type=int,
        metavar="N",
        help="which injection run, by its number in the recording as the table prints it "
        "(the rig counts from 1; default: the first)",
    )
    p.add_argument("--open", action="store_true", help="open the rerun viewer (needs a display)")
    p.set_defaults(handler=run_review)

    p = subparsers.add_parser(
        "replay",
        help="show every channel of a recording in rerun",
        description="Write every channel of a recording (simulated or real: frames, force, "
        "injector state, rod shapes, events, metadata) to an .rrd on the time and injected_mm "
        "timelines.",
    )
    p.add_argument("recording", metavar="RECORDING", help="a recording (.mcap)")
    p.add_argument("-o", "--output", metavar="FILE.rrd", help="default: RECORDING.rrd")
    p.add_argument("--open", action="store_true", help="open the rerun viewer (needs a display)")
    p.set_defaults(handler=run_replay)

    p = subparsers.add_parser(
        "compare",
        help="several runs side by side on P(l) in rerun (a test's runs, seeds)",
        description="Analyse every injection run of the recordings given (the runs of a test, "
        "simulations across seeds, or both), print l_h, P_h, l_l and mu per run with their "
        "mean and spread, and write one .rrd with every run's P(l) side by side.",
    )
    p.add_argument("recordings", nargs="+", metavar="RECORDING", help="recordings (.mcap)")
    p.add_argument("-o", "--output", metavar="FILE.rrd", help="default: FIRST-runs.rrd")
    p.add_argument("--open", action="store_true", help="open the rerun viewer (needs a display)")
    p.set_defaults(handler=run_compare)

    p = subparsers.add_parser(
        "figures",
        help="the paper's Figs. 3b-8 as PNGs, from recordings and study results",
        description="Fig. 3b (P against l, l_h and lock-up marked) from recordings (experiment and "
        "simulated); Figs. 4 and 5, 6, 7, 8 from parameter-study results tables, chosen by "
        "their 'name' column (fig4 -> Figs. 4 and 5; fig6; fig7; fig8; others -> 4 and 5).",
    )
    p.add_argument("--results", nargs="+", default=[], metavar="CSV", help="study results")
    p.add_argument("--recording", nargs="+", default=[], metavar="MCAP", help="recordings")
    p.add_argument("-o", "--output", metavar="DIR", default="figures", help="default: figures/")
    p.set_defaults(handler=run_figures)

    p = subparsers.add_parser(
        "import-video",
        help="import a separately filmed video into a recording, synchronised",
        description="Put a camcorder file's frames on a recording's clock (by the start of "
        "injection seen in both, or an LED flash: a 'note' event whose text starts with 'led' "
        "and the LED's region in the video) and write a new recording with everything.",
    )
    p.add_argument("video", metavar="VIDEO", help="a video file OpenCV can read")
    p.add_argument("recording", metavar="RECORDING", help="the run's recording (.mcap)")
    p.add_argument("-o", "--output", metavar="FILE.mcap", help="default: RECORDING-video.mcap")
    p.add_argument("--sync", choices=("injection", "led"), default="injection")
    p.add_argument("--led-roi", metavar="X,Y,W,H", help="the LED's region in the video, px")
    p.set_defaults(handler=run_import_video)

    p = subparsers.add_parser(
        "stereo",
        help="the rod's 3-D centreline and theta(s, t) from a two-camera recording",
        description="Calibrate the side camera (/camera/image) and the top camera "
        "(/camera/top/image) each on its empty pipe, reconstruct the rod's centreline and its "
        "angle theta around the pipe per frame over the field of view, compare with the "
        "recording's rod shapes where it has them (virtual rig, simulation), print the rms, "
        "and write theta(x, t), s and y, z per frame to an .npz.",
    )
    p.add_argument("recording", metavar="RECORDING", help="a two-camera recording (.mcap)")
    p.add_argument("-o", "--output", metavar="FILE.npz", help="default: RECORDING-stereo.npz")
    p.add_argument("--run", type=int, metavar="N", help="which injection run (default: the first)")
    p.add_argument(
        "--every", type=int, default=1, metavar="K", help="every K-th side frame (default 1)"
    )
    p.set_defaults(handler=run_stereo)


def run_review(args: argparse.Namespace) -> int:
    from analysis.replay import has_display, how_to_open
    from analysis.review import build_review

    review = build_review(
        args.recording,
        args.output,
        sim=args.sim,
        simulate=args.simulate,
        run=run_position(args.recording, args.run),
        spawn=args.open,
        progress=sys.stderr.isatty(),  # a bar only on a terminal: errors stay one line
    )
    print(review.table())
    print(how_to_open(review.path))
    if args.open and not has_display():
        print("no display here (DISPLAY / WAYLAND_DISPLAY unset): the viewer was not opened")
    return 0


def run_position(recording: str, number: int | None) -> int:
    """The position (from 0) of the injection run numbered `number` in the recording
    (the number its events carry and the table prints); the first when None."""
    if number is None:
        return 0
    from analysis.errors import AnalysisError
    from analysis.pipeline import list_runs, open_recording

    with open_recording(recording) as reader:
        numbers = [r.index for r in list_runs(reader)]
    if number not in numbers:
        raise AnalysisError(
            f"--run {number}: {recording} holds run{'s' if len(numbers) > 1 else ''} "
            + ", ".join(str(n) for n in numbers)
        )
    return numbers.index(number)


def run_import_video(args: argparse.Namespace) -> int:
    from analysis.errors import AnalysisError
    from analysis.importvideo import import_video

    roi = None
    if args.led_roi:
        try:
            x, y, w, h = (int(v) for v in args.led_roi.split(","))
        except ValueError:
            raise AnalysisError(f"--led-roi {args.led_roi!r}: need X,Y,W,H (integers)") from None
        roi = (x, y, w, h)
    out = args.output or str(Path(args.recording).with_suffix("")) + "-video.mcap"
    res = import_video(args.video, args.recording, out, sync=args.sync, led_roi=roi)
    print(
        f"{res.output}: {res.frames} frames at {res.fps:.3f} fps, synchronised by {args.sync} "
        f"(video {res.video_event_s:.4f} s = recording t_ns {res.recording_event_ns})"
    )
    return 0


def run_stereo(args: argparse.Namespace) -> int:
    from analysis.stereo import reconstruct_recording, save_npz
    from sim.recording.files import check_output

    out = args.output or str(Path(args.recording).with_suffix("")) + "-stereo.npz"
    check_output(out, (".npz",), inputs=(args.recording,))  # refused before the work
    res = reconstruct_recording(
        args.recording,
        run=run_position(args.recording, args.run),
        every=args.every,
        progress=sys.stderr.isatty(),
    )
    s = res.summary()
    print(
        f"{int(s['frames'])} frame pairs reconstructed, {100 * s['columns_seen_fraction']:.0f} % "
        "of the columns seen by both cameras"
    )
    if "rms_mm" in s:
        print(
            f"against the recorded rod ({int(s['frames_compared'])} frames): centreline "
            f"{s['rms_mm']:.3f} mm rms (worst frame {s['max_frame_rms_mm']:.3f} mm), theta "
            f"{s['theta_rms_rad']:.4f} rad rms"
        )
    else:
        print("the recording holds no rod shapes to compare with")
    print(f"theta(x, t), s, y, z: {save_npz(res, out)}")
    return 0


def run_replay(args: argparse.Namespace) -> int:
    from analysis.replay import has_display, how_to_open, replay

    path = replay(args.recording, args.output, spawn=args.open, progress=sys.stderr.isatty())
    print(how_to_open(path))
    if args.open and not has_display():
        print("no display here (DISPLAY / WAYLAND_DISPLAY unset): the viewer was not opened")
    return 0


def run_compare(args: argparse.Namespace) -> int:
    from analysis.compare import write_comparison
    from analysis.replay import has_display, how_to_open

    comparison = write_comparison(args.recordings, args.output, spawn=args.open)
    print(comparison.table())
    print(how_to_open(comparison.path))
    if args.open and not has_display():
        print("no display here (DISPLAY / WAYLAND_DISPLAY unset): the viewer was not opened")
    return 0


def run_figures(args: argparse.Namespace) -> int:
    from sim.errors import ConfigError

    if not args.results and not args.recording:
        raise ConfigError("figures: give --results CSV and/or --recording MCAP")
    out = Path(args.output)
    written = [*study_figures(args.results, out), *recording_figures(args.recording, out)]
    for path in written:
        print(path)
    return 0


def study_figures(tables: Sequence[str | Path], out_dir: str | Path) -> list[Path]:
    """The figures of each results table, per study name (`STUDY_FIGURES_BY_NAME`).

    A table holding one study writes `figN.png`; a table of several studies
    writes `figN-NAME.png` per study.
    """
    from analysis import figures
    from analysis.errors import AnalysisError
    from sim.study.results import ResultsTable

    out = Path(out_dir)
    written: list[Path] = []
    for table_path in tables:
        table = ResultsTable(table_path)
        if not table.path.exists():
            raise AnalysisError(f"{table.path}: no such results table")
        rows = [r for r in table.rows() if not r.get("error")]
        names = sorted({r.get("name", "") for r in rows})
        if not names:
            raise AnalysisError(f"{table.path}: no finished case in the results table")
        with tempfile.TemporaryDirectory() as tmp:
            for name in names:
                part = ResultsTable(Path(tmp) / f"{name or 'study'}.csv")
                for row in rows:
                    if row.get("name", "") == name:
                        part.append(row)
                for fig in STUDY_FIGURES_BY_NAME.get(name, DEFAULT_STUDY_FIGURES):
                    stem = fig if len(names) == 1 else f"{fig}-{name or 'study'}"
                    written.append(figures.STUDY_FIGURES[fig](part, out / f"{stem}.png"))
    return written


def recording_figures(recordings: Sequence[str | Path], out_dir: str | Path) -> list[Path]:
    """Fig. 3b per pipe diameter: P(l) of every recording in that pipe (experiments
    and simulations, told apart by their "run" metadata), l_h marked, with the
    theory of the first one's case. One pipe writes fig3b.png, several fig3b-D12.0.png..."""
    from analysis import figures
    from analysis.pipeline import analyse

    groups: dict[str, list[Any]] = {}
    for path in recordings:
        a = analyse(path)
        groups.setdefault(f"D{a.case.pipe.inner_diameter_m * 1e3:.1f}", []).append(a)
    written = []
    for name, analyses in groups.items():
        series = []
        for a in analyses:
            sim = a.source == "simulation"
            kind = {"simulation": "simulation", "virtual-rig": "virtual rig"}.get(
                a.source, "experiment"
            )
            label = f"{kind} ({Path(a.path).stem})"
            c = a.curve
            l_l = a.columns()["events"]["l_l"] or a.l_l_force_m
            series.append(
                figures.Series(label, c.l_m, c.P_n, a.l_h_m, "o" if not sim else "-", l_l_m=l_l)
            )
        th = analyses[0].theory
        stem = "fig3b" if len(groups) == 1 else f"fig3b-{name}"
        written.append(
            figures.fig3b(
                series,
                Path(out_dir) / f"{stem}.png",
                EI=th["EI"],
                w=th["w"],
                dr=th["dr"],
                mu=th["mu"],
            )  # fmt: skip
        )
    return written
