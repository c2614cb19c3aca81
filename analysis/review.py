"""`lockup review RECORDING [--sim SIMRECORDING | --simulate]`: experiment against
simulation and theory in rerun, laid out by a blueprint.

    write_review("run.mcap", "run-review.rrd", simulate=True)   # -> Path

What the .rrd holds (every row on two timelines: "time", a duration since the
start of injection, and "injected_um", the injected length in micrometres; the
series are sent as columns, one call per entity):

    /camera/image                    EncodedImage: the recording's JPEG frames, as recorded
    /camera/tracked                  LineStrips2D: the tracked centreline over each frame
    /world/pipe                      Cylinders3D: the pipe, transparent
    /world/rod/sim (+ /contact)      LineStrips3D: the simulated rod (Points3D: wall contact)
    /world/rod/exp (+ /contact)      LineStrips3D: the recording's rod shapes, or for a filmed
                                     run the side view's tracked centreline at y = 0
    /plots/force/experiment          Scalars: the tared 1 kHz force P
    /plots/force/experiment_mean     Scalars: P(l) in 1 mm bins of injection
    /plots/force/simulation(_mean)   Scalars: the same for the simulation
    /plots/force/theory              Scalars: Eqs. 6 and 8 against injected length
    /plots/force/markers/<event>     Scalars as points: l_h and l_l of each source, at P(l)
    /events                          TextLog: the recording's and the detected events
    /summary                         TextDocument: the l_h / P_h / l_l / mu table

Select the "injected_um" timeline (the default) to read the plot as P against l.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis import force_events as fe
from analysis import pipeline as pl
from analysis.errors import AnalysisError
from analysis.replay import (
    CONTACT_RGBA,
    EXPERIMENT_RGBA,
    LENGTH,
    SIMULATION_RGBA,
    THEORY_RGBA,
    Rerun,
    discards_unfinished,
    open_viewer,
    rod_points,
    rrd_output,
)
from sim import theory
from sim.model import Case
from sim.recording import RecordingReader

SIM_EXTRA_M = 0.05
"""`--simulate` injects this much beyond the experiment's longest injection."""
TRACK_EVERY_COLUMN = 4
"""The tracked centreline is drawn through every 4th column."""


@dataclass(frozen=True)
class SimSeries:
    """A simulated run, from a `SimResult` or a simulated recording.

    Times are seconds since the start of injection; centrelines (3, k) per snapshot.
    """

    label: str
    case: Case
    t_s: np.ndarray
    length_m: np.ndarray
    force_n: np.ndarray
    snap_t_s: np.ndarray
    snap_length_m: np.ndarray
    centrelines: list[np.ndarray]
    contacts: list[np.ndarray]
    l_h_m: float | None
    P_h_n: float | None
    l_l_self_contact_m: float | None
    l_l_tip_stop_m: float | None

    @classmethod
    def from_result(cls, result: Any, label: str = "simulation") -> SimSeries:
        """From a `sim.engine.SimResult` (its time starts with the injection)."""
        ev = result.events
        return cls(
            label=label,
            case=result.case,
            t_s=np.asarray(result.t_s, dtype=np.float64),
            length_m=np.asarray(result.injected_length_m, dtype=np.float64),
            force_n=np.asarray(result.force_n, dtype=np.float64),
            snap_t_s=np.asarray(result.snapshot_t_s, dtype=np.float64),
            snap_length_m=np.asarray(result.snapshot_length_m, dtype=np.float64),
            centrelines=[np.asarray(c) for c in result.centreline_m],
            contacts=[np.asarray(c, dtype=bool) for c in result.contact],
            l_h_m=ev.l_h_m,
            P_h_n=ev.P_h_n,
            l_l_self_contact_m=ev.l_l_self_contact_m,
            l_l_tip_stop_m=ev.l_l_tip_stop_m,
        )

    @classmethod
    def from_recording(cls, path: str | os.PathLike[str], label: str = "simulation") -> SimSeries:
        """From a simulated recording (`lockup simulate -o FILE.mcap`), its first run."""
        a = pl.analyse(path, video=False)
        with RecordingReader(path) as r:
            span = a.run
            t0 = span.inject_ns
            force = r.force(span.inject_ns, span.end_ns + 1)
            length = pl.InjectedLength.of(r)
            snaps = list(r.rods(span.inject_ns, span.end_ns + 1))
        rec = a.recorded
        return cls(
            label=label,
            case=a.case,
            t_s=(force.t_ns - t0) * 1e-9,
            length_m=length(force.t_ns),
            force_n=force.force_n - a.offset_n,
            snap_t_s=np.array([(s.t_ns - t0) * 1e-9 for s in snaps]),
            snap_length_m=np.array([s.injected_length_m for s in snaps]),
            centrelines=[s.centreline_m for s in snaps],
            contacts=[s.contact for s in snaps],
            l_h_m=rec.l_h_m if rec.l_h_m is not None else a.shapes.l_h_m,
            P_h_n=a.P_h_n,
            l_l_self_contact_m=rec.l_l_self_contact_m,
            l_l_tip_stop_m=rec.l_l_tip_stop_m
            if rec.l_l_tip_stop_m is not None
            else a.shapes.l_l_tip_m,
        )

    def curve(self) -> fe.ForceCurve:
        t_ns = np.rint(self.t_s * 1e9).astype(np.int64)
        return fe.force_curve(t_ns, self.force_n, t_ns, self.length_m, bin_m=pl.BIN_M)

    def column(self) -> dict[str, float | None]:
        """The summary table's column."""
        l_l = self.l_l_self_contact_m
        return {"l_h": self.l_h_m, "P_h": self.P_h_n,
                "l_l": l_l if l_l is not None else self.l_l_tip_stop_m}  # fmt: skip


def run_simulation(case: Case, length_m: float, *, progress: bool = False) -> SimSeries:
    """Simulate `case` up to `length_m` of injection (or its lock-up)."""
    from sim.engine import simulate

    def stop(t_s: float, injected_m: float) -> bool:
        return injected_m >= length_m

    return SimSeries.from_result(simulate(case, progress=progress, stop=stop))


def _time_of_length(length_m: np.ndarray, t_s: np.ndarray) -> Callable[[Any], np.ndarray]:
    """Injected length -> the first time it was reached (the length never shrinks
    while injecting; a withdrawal is cut off by the running maximum)."""
    grow = np.maximum.accumulate(length_m)
    keep = np.concatenate([[True], np.diff(grow) > 0])

    def f(lengths: Any) -> np.ndarray:
        return np.interp(np.asarray(lengths, dtype=np.float64), grow[keep], t_s[keep])

    return f


def _tracked_strips(rows_px: np.ndarray, every: int = TRACK_EVERY_COLUMN) -> list[list[np.ndarray]]:
    """Per frame, the tracked centre rows as (u, v) polylines broken where not seen."""
    out: list[list[np.ndarray]] = []
    u = np.arange(rows_px.shape[1], dtype=np.float64)[::every]
    for row in rows_px[:, ::every]:
        ok = np.isfinite(row)
        strips: list[np.ndarray] = []
        if ok.any():
            cuts = np.flatnonzero(np.diff(ok.astype(np.int8)))
            for seg in np.split(np.arange(row.size), cuts + 1):
                if ok[seg[0]] and seg.size >= 2:
                    strips.append(np.stack([u[seg], row[seg]], axis=1))
        out.append(strips)
    return out


def _tracked_world(rows_px: np.ndarray, camera: Any, every: int) -> list[np.ndarray]:
    """Per frame, the side view's tracked centreline as 3-D points (x, 0, z)."""
    u = np.arange(rows_px.shape[1], dtype=np.float64)[::every]
    x = camera.column_to_x(u)
    out = []
    for row in rows_px[:, ::every]:
        ok = np.isfinite(row) & (x > 0)
        z = camera.row_to_height(row[ok], u[ok])
        out.append(np.stack([x[ok], np.zeros(ok.sum()), z], axis=1))
    return out


def review_blueprint() -> Any:
    """Camera over the 3-D rod on the left; P(l) over summary/events on the right."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="camera + tracked centreline", origin="/camera"),
                rrb.Spatial3DView(name="rod in the pipe", origin="/world"),
                row_shares=[1, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="P against injected length", origin="/plots/force"),
                rrb.Tabs(
                    rrb.TextDocumentView(name="summary", origin="/summary"),
                    rrb.TextLogView(name="events", origin="/events"),
                ),
                row_shares=[3, 2],
            ),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline=LENGTH),
        collapse_panels=False,
    )


def _marker(
    log: Rerun,
    name: str,
    l_m: float | None,
    curve: fe.ForceCurve,
    time_of: Callable[[Any], np.ndarray],
    color: tuple[int, ...],
) -> None:
    if l_m is None or len(curve) == 0:
        return
    p = float(np.interp(l_m, curve.l_m, curve.P_n))
    log.scalars(f"/plots/force/markers/{name}", time_of([l_m]), [l_m], [p], name=name,
                color=color, points=True)  # fmt: skip


@dataclass(frozen=True)
class Review:
    """A written review: the .rrd, the analysis, and the simulation compared."""

    path: Path
    analysis: pl.RunAnalysis
    simulation: SimSeries | None

    def columns(self) -> dict[str, dict[str, float | None]]:
        extra = {self.simulation.label: self.simulation.column()} if self.simulation else {}
        return self.analysis.columns(extra)

    def table(self) -> str:
        """The one-screen l_h / P_h / l_l / mu table, simulation column included."""
        return pl.format_table(self.columns(), title=self.analysis.title())


def write_review(
    recording: str | os.PathLike[str],
    rrd_path: str | os.PathLike[str] | None = None,
    *,
    sim: str | os.PathLike[str] | Any | None = None,
    simulate: bool = False,
    spawn: bool = False,
    case: Case | None = None,
    run: int = 0,
    progress: bool = False,
) -> Path:
    """Write the review of `recording` (run `run`) to `rrd_path` (default: beside the
    recording, "-review.rrd"); return the path.

    sim: a simulated recording's path, or a `SimResult`; simulate: run the engine on
    the recording's case instead. spawn: open the viewer (only where there is a
    display).
    """
    return build_review(
        recording, rrd_path, sim=sim, simulate=simulate, spawn=spawn, case=case, run=run,
        progress=progress,
    ).path  # fmt: skip


@discards_unfinished
def build_review(
    recording: str | os.PathLike[str],
    rrd_path: str | os.PathLike[str] | None = None,
    *,
    sim: str | os.PathLike[str] | Any | None = None,
    simulate: bool = False,
    spawn: bool = False,
    case: Case | None = None,
    run: int = 0,
    progress: bool = False,
) -> Review:
    """`write_review`, returning the analysis and the simulation with the path."""
    if sim is not None and simulate:
        raise AnalysisError("give either a simulation (--sim) or --simulate, not both")
    src = Path(recording)
    out = rrd_output(rrd_path, src.with_name(src.stem + "-review.rrd"), [src, sim])
    with RecordingReader(src) as check:
        check.verify()  # the data section's CRC: never review a damaged file silently
    a = pl.analyse(src, case=case, run=run, keep_profiles=True)
    span = a.run
    t0 = span.inject_ns
    series: SimSeries | None = None
    if simulate:
        series = run_simulation(a.case, a.injected_length_max_m + SIM_EXTRA_M, progress=progress)
    elif isinstance(sim, str | os.PathLike):
        series = SimSeries.from_recording(sim)
    elif sim is not None:
        series = SimSeries.from_result(sim)

    log = Rerun(out, "lockup-review", review_blueprint())
    with RecordingReader(src) as reader:
        length = pl.InjectedLength.of(reader)

        def at(t_ns: Any) -> tuple[np.ndarray, np.ndarray]:
            t = np.asarray(t_ns, dtype=np.int64)
            return (t - t0) * 1e-9, length(t)

        # The camera, and the tracked centreline over it.
        batch_t: list[int] = []
        batch: list[bytes] = []
        for frame in reader.frames(span.start_ns, span.end_ns + 1, decode=False):
            batch_t.append(frame.t_ns)
            batch.append(frame.jpeg)
            if len(batch) >= 256:
                log.images("/camera/image", *at(batch_t), batch)
                batch_t, batch = [], []
        log.images("/camera/image", *at(batch_t), batch)
        vid = a.video
        if vid.tracked_rows_px.size:
            ts, ls = at(vid.tracked_t_ns)
            log.strips2d("/camera/tracked", ts, ls, _tracked_strips(vid.tracked_rows_px),
                         color=(0, 255, 0, 255))  # fmt: skip

        # The experiment's rod in 3-D: its recorded shapes, else the side view's track.
        radius = a.case.rod.radius_m
        log.pipe("/world/pipe", a.case.pipe.length_m, a.case.pipe.inner_diameter_m)
        snaps = list(reader.rods(span.inject_ns, span.end_ns + 1))
        if snaps:
            ts, _ = at([s.t_ns for s in snaps])
            ls = np.array([s.injected_length_m for s in snaps])
            log.strips3d("/world/rod/exp", ts, ls, [rod_points(s.centreline_m) for s in snaps],
                         color=EXPERIMENT_RGBA, radius_m=radius)  # fmt: skip
            touching = [np.ascontiguousarray(s.centreline_m[:, s.contact].T) for s in snaps]
            log.points3d("/world/rod/exp/contact", ts, ls, touching, color=CONTACT_RGBA,
                         radius_m=0.6 * radius)  # fmt: skip
        elif vid.tracked_rows_px.size and vid.camera is not None:
            ts, ls = at(vid.tracked_t_ns)
            pts = _tracked_world(vid.tracked_rows_px, vid.camera, TRACK_EVERY_COLUMN)
            log.strips3d("/world/rod/exp", ts, ls, pts, color=EXPERIMENT_RGBA, radius_m=radius)

        # The force: 1 kHz, tared, and its 1 mm means.
        force = reader.force(span.inject_ns, span.end_ns + 1)
        ts, ls = at(force.t_ns)
        log.scalars("/plots/force/experiment", ts, ls, force.force_n - a.offset_n,
                    name="experiment P (1 kHz)", color=EXPERIMENT_RGBA)  # fmt: skip
        exp_time = _time_of_length(ls, ts)
        log.scalars("/plots/force/experiment_mean", exp_time(a.curve.l_m), a.curve.l_m,
                    a.curve.P_n, name="experiment P (1 mm mean)",
                    color=EXPERIMENT_RGBA)  # fmt: skip
        events = reader.events(span.start_ns, span.end_ns + 1)
        ev_t, ev_l = at([e.t_ns for e in events])

    # The theory against injected length (Eqs. 6, 8), up to just before Eq. 9's lock-up.
    th = a.theory
    l_top = min(a.injected_length_max_m, 0.999 * th["l_l"])
    l_grid = np.arange(0.0, l_top, pl.BIN_M)
    p_grid = [theory.force_after_helix(x, th["EI"], th["w"], th["dr"], th["mu"]) for x in l_grid]
    log.scalars("/plots/force/theory", exp_time(l_grid), l_grid, p_grid,
                name="theory (Eqs. 6, 8)", color=THEORY_RGBA)  # fmt: skip

    # The simulation.
    extra: dict[str, dict[str, float | None]] = {}
    if series is not None:
        log.scalars("/plots/force/simulation", series.t_s, series.length_m, series.force_n,
                    name="simulation P (1 kHz)", color=SIMULATION_RGBA)  # fmt: skip
        sim_curve = series.curve()
        sim_time = _time_of_length(series.length_m, series.t_s)
        log.scalars("/plots/force/simulation_mean", sim_time(sim_curve.l_m), sim_curve.l_m,
                    sim_curve.P_n, name="simulation P (1 mm mean)",
                    color=SIMULATION_RGBA)  # fmt: skip
        strips = [rod_points(c) for c in series.centrelines]
        log.strips3d("/world/rod/sim", series.snap_t_s, series.snap_length_m, strips,
                     color=SIMULATION_RGBA, radius_m=radius)  # fmt: skip
        touching = [np.ascontiguousarray(c[:, k].T) for c, k in zip(series.centrelines,
                                                                   series.contacts)]  # fmt: skip
        log.points3d("/world/rod/sim/contact", series.snap_t_s, series.snap_length_m, touching,
                     color=CONTACT_RGBA, radius_m=0.6 * radius)  # fmt: skip
        _marker(log, "l_h_simulation", series.l_h_m, sim_curve, sim_time, SIMULATION_RGBA)
        l_l_sim = series.column()["l_l"]
        _marker(log, "l_l_simulation", l_l_sim, sim_curve, sim_time, SIMULATION_RGBA)
        extra[series.label] = series.column()

    # Events: the recording's, then what the analysis found; markers on the plot.
    texts = [f"{e.kind}: {e.text}" if e.text else e.kind for e in events]
    levels = ["WARN" if e.kind in ("lockup", "safety_stop") else "INFO" for e in events]
    t_list, l_list = list(ev_t), list(ev_l)
    found = (
        ("l_h_video", a.video.l_m, "helical initiation (video)"),
        ("l_h_shapes", a.shapes.l_h_m, "helical initiation (rod shapes)"),
        ("l_l_force", a.l_l_force_m, "lock-up (force runaway)"),
        ("l_l_tip", a.shapes.l_l_tip_m, "lock-up (tip stopped)"),
        ("l_h_theory", th["l_h"], "helical initiation (Eq. 7)"),
    )
    for name, value, what in found:
        if value is None:
            continue
        _marker(log, name, value, a.curve, exp_time, THEORY_RGBA if "theory" in name
                else EXPERIMENT_RGBA)  # fmt: skip
        t_list.append(float(exp_time([value])[0]))
        l_list.append(value)
        texts.append(f"detected: {what} at l = {value:.4f} m")
        levels.append("DEBUG" if "theory" in name else "INFO")
    if texts:
        order = np.argsort(np.asarray(t_list), kind="stable")
        log.text_log("/events", np.asarray(t_list)[order], np.asarray(l_list)[order],
                     [texts[i] for i in order], [levels[i] for i in order])  # fmt: skip

    log.markdown("/summary", _summary_markdown(a, extra))
    path = log.close()
    if spawn:
        open_viewer(path)
    return Review(path, a, series)


def _summary_markdown(a: pl.RunAnalysis, extra: dict[str, dict[str, float | None]]) -> str:
    lines = [a.markdown(extra), ""]
    lines.append(f"- video: {a.video.status}" + (f" ({a.video.reason})" if a.video.reason else ""))
    if a.l_h_source is not None:
        lines.append(f"- P_h is averaged over |l - l_h| < 2 cm at the l_h from {a.l_h_source}")
    if a.mu is not None:
        lo, hi = (f * (a.l_h_m or a.theory["l_h"]) for f in pl.MU_FIT_RANGE)
        lines.append(f"- mu from P = mu w l (Eq. 6) fitted over l in [{lo:.3f}, {hi:.3f}] m")
    lines.append(
        "- theory: Eq. 7 (l_h), Eq. 3 (P_h, Chen), Eq. 9 (l_l), with the case's mu; "
        "select the injected_um timeline to read the plot as P(l)"
    )
    lines += [f"- note: {n}" for n in a.notes]
    for key in ("l_h", "l_l"):
        ref = a.theory[key]
        vals = [(n, c.get(key)) for n, c in a.columns(extra).items() if n != "theory"]
        ratios = ", ".join(f"{n} {v / ref:.2f}" for n, v in vals if v is not None and ref)
        if ratios and math.isfinite(ref):
            lines.append(f"- {key} / theory: {ratios}")
    return "\n".join(lines)
