"""`lockup review RECORDING [--sim SIMRECORDING | --simulate]`: experiment against
simulation and theory in rerun, laid out by a blueprint.

    write_review("run.mcap", "run-review.rrd", simulate=True)   # -> Path

What the .rrd holds (rows of the injection on two timelines: "time", a duration
since the start of injection, and "injected_mm", the injected length in
millimetres; the tare before it is on "time" only; series are sent as columns,
one call per entity; forces in mN, lengths in m):

    /camera/image                    EncodedImage: the recording's JPEG frames, as recorded
    /camera/tracked                  LineStrips2D: the tracked centreline over each frame
    /camera/simulation               LineStrips2D: the simulated rod through the same camera
    /world/pipe (+ /injector)        Cylinders3D: the pipe, transparent; the injector's face
    /world/rod/simulation (+ /contact)  LineStrips3D: the simulated rod (Points3D: the
                                     injected nodes touching the wall)
    /world/rod/experiment (+ /contact)  the recording's rod shapes, where it has them
    /world/side_view_track           LineStrips3D: for a filmed run without shapes, the side
                                     view's tracked centreline (x, z), drawn on a plane
                                     behind the pipe and labelled: a projection, not a shape
    /plots/P/{experiment,simulation} Scalars: P(l) in 1 mm bins of injection, mN
    /plots/P/theory                  Scalars: Eqs. 6 and 8 against injected length
    /plots/P/events/<source>_<l_h|l_l>  points: each value of the summary table, at P(l)
    /plots/P_1khz/{experiment,simulation}  Scalars: the tared 1 kHz force, mN
    /events                          TextLog: the recording's events (values with units),
                                     the table's values, the simulation's events, theory
    /summary                         TextDocument: the l_h / P_h / l_l / mu table

The blueprint opens on the "injected_mm" timeline at the end of the run: the plot
shows the whole injection (not the viewer's window around the cursor) with the
y axis on the comparison (the simulation's post-lock-up spikes beyond it), the
3-D view looks down the pipe from behind the injector, and play replays the
injection in real time (fps = the injection speed in mm/s).
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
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
    event_level,
    event_text,
    injected_contacts,
    log_rod_shapes,
    open_viewer,
    pipe_eye,
    quiet_panels,
    rod_points,
    rrd_output,
    whole_run_axis,
)
from sim import theory
from sim.events import Status, time_at_length
from sim.model import Case
from sim.recording import RecordingReader

SIM_EXTRA_M = 0.05
SIM_EXTRA_FRACTION = 0.2
"""`--simulate` injects up to 1.2 times the experiment's longest injection (at least
5 cm beyond it), so that a simulation locking up a little later is seen to."""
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
    """Injected length -> the first time it was reached (`sim.events.time_at_length`)."""
    return functools.partial(time_at_length, t=t_s, lengths_m=length_m)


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


MN = 1e3
"""Forces are plotted in mN, as the table gives them."""
SIM_LINE_RGBA = (*SIMULATION_RGBA[:3], 190)
"""The simulation's curve a little transparent, so that the experiment's shows through."""
TRACK_RGBA = (90, 200, 255, 255)
"""The tracked centreline over the (grey) frames: the experiment's blue, lightened."""


def _side_view_track(rows_px: np.ndarray, camera: Any, every: int, y_m: float) -> list[np.ndarray]:
    """Per frame, the side view's tracked centreline as 3-D points (x, y_m, z): what a
    single side camera measures, drawn on a plane at y = y_m (behind the pipe)."""
    u = np.arange(rows_px.shape[1], dtype=np.float64)[::every]
    x = camera.column_to_x(u)
    out = []
    for row in rows_px[:, ::every]:
        ok = np.isfinite(row) & (x > 0)
        z = camera.row_to_height(row[ok], u[ok])
        out.append(np.stack([x[ok], np.full(ok.sum(), y_m), z], axis=1))
    return out


def _through_camera(camera: Any, centrelines: Sequence[np.ndarray]) -> list[list[np.ndarray]]:
    """Per snapshot, the injected part of a (3, k) centreline in the camera's field,
    projected with the shared camera model (`sim.camera.CameraModel.world_to_pixel`)
    as (u, v) pixel polylines."""
    x0 = max(camera.field_start_m, 0.0)
    x1 = camera.field_start_m + camera.field_length_m
    out: list[list[np.ndarray]] = []
    for c in centrelines:
        c = np.asarray(c, dtype=np.float64)
        keep = (c[0] >= x0) & (c[0] <= x1)
        if keep.sum() < 2:
            out.append([])
            continue
        uv = camera.world_to_pixel(c[:, keep])
        out.append([np.ascontiguousarray(uv.T)])
    return out


# ---------------------------------------------------------------------------------------
# What the review shows: the table's values as markers, and the layout
# ---------------------------------------------------------------------------------------

SOURCE_NAMES = {
    "video": "video",
    "force": "force",
    "shapes": "rod shapes",
    "events": "recorded event",
    "theory": "theory",
}
MARKER_SHAPES = {
    ("video", "l_h"): "up",
    ("shapes", "l_h"): "diamond",
    ("events", "l_h"): "circle",
    ("force", "l_l"): "down",
    ("shapes", "l_l"): "square",
    ("events", "l_l"): "cross",
}
"""Within the experiment (one colour) each estimate has its own shape; the
simulation and the theory use "up" for l_h and "down" for l_l, in their colours."""
THEORY_EQUATION = {"l_h": "Eq. 7", "l_l": "Eq. 9"}


@dataclass(frozen=True)
class Marker:
    """One value of the summary table (l_h or l_l of one source), where it sits on P(l)."""

    source: str
    key: str
    l_m: float
    P_n: float
    name: str
    """Who found it: "experiment, video", "simulation", "theory (Eq. 7)", ..."""
    color: tuple[int, ...]
    shape: str

    @property
    def label(self) -> str:
        """The legend's entry: symbol, source and value."""
        return f"{self.key} {self.name}: {self.l_m:.4f} m"

    @property
    def entity(self) -> str:
        return f"/plots/P/events/{self.source.replace(' ', '_')}_{self.key}"


def _curve_at(curve: fe.ForceCurve, l_m: float) -> float:
    return float(np.interp(l_m, curve.l_m, curve.P_n)) if len(curve) else math.nan


def review_markers(a: pl.RunAnalysis, series: SimSeries | None, p_top_n: float) -> list[Marker]:
    """A marker per l_h / l_l of the summary table (the same columns, so the plot,
    the log and the table agree), on its source's curve; the theory's on Eq. 8's."""
    extra = {series.label: series.column()} if series is not None else {}
    th = a.theory
    out: list[Marker] = []
    for source, column in a.columns(extra).items():
        for key in ("l_h", "l_l"):
            value = column.get(key)
            if value is None or not math.isfinite(value):
                continue
            if series is not None and source == series.label:
                p = _curve_at(series.curve(), value)
                color, shape, name = SIMULATION_RGBA, "up" if key == "l_h" else "down", source
            elif source == "theory":
                if value > _data_reach_m(a, series):
                    continue  # past every curve: in the table, not on the plot
                p = theory.force_after_helix(min(value, 0.999 * th["l_l"]), th["EI"], th["w"],
                                             th["dr"], th["mu"])  # fmt: skip
                color, shape = THEORY_RGBA, "up" if key == "l_h" else "down"
                name = f"theory ({THEORY_EQUATION[key]})"
            else:
                p = _curve_at(a.curve, value)
                color, shape = EXPERIMENT_RGBA, MARKER_SHAPES.get((source, key), "plus")
                name = f"experiment, {SOURCE_NAMES.get(source, source)}"
            p = min(p, 0.97 * p_top_n) if math.isfinite(p) else 0.97 * p_top_n
            out.append(Marker(source, key, float(value), float(p), name, color, shape))
    return out


def _data_reach_m(a: pl.RunAnalysis, series: SimSeries | None) -> float:
    """The longest injection of the experiment and the simulation."""
    sim = float(np.nanmax(series.length_m)) if series is not None and len(series.length_m) else 0.0
    return max(a.injected_length_max_m, sim)


def plot_top_n(a: pl.RunAnalysis, series: SimSeries | None) -> float:
    """The P axis's top: room for the comparison up to lock-up (twice the largest
    P_h, the force at each lock-up), not the simulation's spikes after it."""
    th = a.theory
    cands = [2.0 * p for p in (a.P_h_n, th["P_h"]) if p is not None and math.isfinite(p)]
    if a.l_l_force_m is not None:
        cands.append(1.15 * _curve_at(a.curve, a.l_l_force_m))
    if series is not None:
        if series.P_h_n is not None:
            cands.append(2.0 * series.P_h_n)
        l_l = series.column()["l_l"]
        if l_l is not None:
            cands.append(1.15 * _curve_at(series.curve(), l_l))
    cands = [c for c in cands if math.isfinite(c) and c > 0]
    return max(cands) if cands else 0.1


@dataclass(frozen=True)
class Layout:
    """What the blueprint needs to open on the data: the P axis, the 3-D framing,
    the playback rate, and whether there is a camera."""

    p_top_n: float
    reach_m: float
    inner_diameter_m: float
    speed_m_s: float
    camera: bool = True
    tab: str = "summary"
    """Which of "summary" and "events" is in front below the plot."""
    side_view_track: bool = False
    """The experiment's rod is a side view's track (no rod shapes): say so."""


def review_blueprint(layout: Layout | None = None) -> Any:
    """Camera over the 3-D rod on the left; P(l) over summary/events on the right."""
    import rerun.blueprint as rrb

    lay = layout or Layout(0.1, 0.6, 0.012, 0.1)
    top_mn = lay.p_top_n * MN
    p_axis = rrb.ScalarAxis(range=(-0.04 * top_mn, top_mn))
    legend = rrb.PlotLegend(corner="LeftTop")
    left: list[Any] = [
        rrb.Spatial3DView(
            name="3-D, true scale: simulated rod (red) in the pipe; the filmed rod's side "
            "view (x, z: blue), drawn behind the pipe"
            if lay.side_view_track
            else "rod in the pipe, near the injector (3-D, true scale)",
            origin="/world",
            eye_controls=pipe_eye(lay.reach_m, lay.inner_diameter_m),
        )
    ]
    if lay.camera:
        left.insert(0, rrb.Spatial2DView(
            name="camera: frame, tracked centreline (blue), simulated rod (red)", origin="/camera"
        ))  # fmt: skip
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*left, row_shares=[1, 2][-len(left) :]),
            rrb.Vertical(
                rrb.Tabs(
                    rrb.TimeSeriesView(
                        name="P (mN, 1 mm means) against injected length (mm)",
                        origin="/plots/P",
                        axis_x=whole_run_axis(),
                        axis_y=p_axis,
                        plot_legend=legend,
                    ),
                    rrb.TimeSeriesView(
                        name="P (mN, 1 kHz samples) against injected length (mm)",
                        origin="/plots/P_1khz",
                        axis_x=whole_run_axis(),
                        axis_y=p_axis,
                        plot_legend=legend,
                    ),
                ),
                rrb.Tabs(
                    rrb.TextDocumentView(name="summary", origin="/summary"),
                    rrb.TextLogView(name="events", origin="/events"),
                    active_tab=1 if lay.tab == "events" else 0,
                ),
                row_shares=[3, 2],
            ),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(
            timeline=LENGTH,
            fps=max(lay.speed_m_s * 1e3, 1.0),
            play_state="following",
            state="collapsed",
        ),  # fmt: skip
        *quiet_panels(),
    )


@dataclass(frozen=True)
class Review:
    """A written review: the .rrd, the analysis, and the simulation compared."""

    path: Path
    analysis: pl.RunAnalysis
    simulation: SimSeries | None
    blueprint: Any = field(default=None, repr=False, compare=False)
    """The rerun blueprint the .rrd opens with."""
    layout: Layout | None = None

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
    series = _simulation_for(a, sim, simulate, progress)
    p_top = plot_top_n(a, series)
    layout = Layout(p_top, _reach_m(a, series), a.case.pipe.inner_diameter_m,
                    a.case.injection.speed_m_s, camera=a.video.status != Status.NO_FRAMES,
                    side_view_track=_has_side_view_track(a))  # fmt: skip
    blueprint = review_blueprint(layout)
    log = Rerun(out, "lockup-review", blueprint)
    with RecordingReader(src) as reader:
        at = _clock(a, pl.InjectedLength.of(reader))
        _log_camera(log, reader, a, series, at)
        _log_experiment_rod(log, reader, a, at)
        exp_time = _log_experiment_force(log, reader, a, at)
        events = reader.events(a.run.start_ns, a.run.end_ns + 1)
    _log_theory(log, a, exp_time, _data_reach_m(a, series))
    sim_time = _log_simulation(log, a, series) if series is not None else None
    markers = review_markers(a, series, p_top)
    _log_markers(log, markers, exp_time, sim_time, series)
    _log_events(log, a, events, at, markers, exp_time, series, sim_time)
    log.markdown(
        "/summary", _summary_markdown(a, {series.label: series.column()} if series else {})
    )
    path = log.close()
    if spawn:
        open_viewer(path)
    return Review(path, a, series, blueprint, layout)


# ---------------------------------------------------------------------------------------
# The steps of build_review
# ---------------------------------------------------------------------------------------

At = Callable[[Any], tuple[np.ndarray, np.ndarray]]
"""Recording time (ns) -> (s since injection, injected length m; NaN outside it)."""


def _simulation_for(
    a: pl.RunAnalysis, sim: str | os.PathLike[str] | Any | None, simulate: bool, progress: bool
) -> SimSeries | None:
    """The simulation to compare: run on the recording's case, read from a simulated
    recording, or taken from a `SimResult`."""
    if simulate:
        l_max = a.injected_length_max_m
        reach = max(l_max + SIM_EXTRA_M, (1 + SIM_EXTRA_FRACTION) * l_max)
        return run_simulation(a.case, reach, progress=progress)
    if isinstance(sim, str | os.PathLike):
        return SimSeries.from_recording(sim)
    if sim is not None:
        return SimSeries.from_result(sim)
    return None


def _reach_m(a: pl.RunAnalysis, series: SimSeries | None) -> float:
    """How much of the pipe the 3-D view frames: the injected length at the helix
    (l_h of the experiment or the simulation), within the recording."""
    l_h = a.l_h_m or (series.l_h_m if series is not None else None) or a.theory["l_h"]
    return float(min(l_h, a.injected_length_max_m, a.case.pipe.length_m))


def _clock(a: pl.RunAnalysis, length: pl.InjectedLength) -> At:
    """Times of the run on the two timelines; before injection (the tare) on "time" only."""
    t0, t1 = a.run.inject_ns, a.run.end_ns

    def at(t_ns: Any) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t_ns, dtype=np.int64)
        injecting = (t >= t0) & (t <= t1)
        return (t - t0) * 1e-9, np.where(injecting, length(t), np.nan)

    return at


def _log_camera(
    log: Rerun, reader: RecordingReader, a: pl.RunAnalysis, series: SimSeries | None, at: At
) -> None:
    """The frames as recorded, the tracked centreline over them, and the simulated rod
    through the same camera model."""
    span = a.run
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
                     color=TRACK_RGBA, radius_px=2.0)  # fmt: skip
    if series is not None and vid.camera is not None and series.centrelines:
        # Over the frames only: where the cursor is past the last frame, the frame and
        # the simulated rod over it stay at the same injected length.
        last = int(np.searchsorted(series.snap_length_m, a.injected_length_max_m, side="right"))
        log.strips2d("/camera/simulation", series.snap_t_s[:last], series.snap_length_m[:last],
                     _through_camera(vid.camera, series.centrelines[:last]),
                     color=SIMULATION_RGBA, radius_px=0.8, draw_order=60.0)  # fmt: skip


def _has_side_view_track(a: pl.RunAnalysis) -> bool:
    """Whether the experiment's rod is drawn from a side view's track (`_log_experiment_rod`)."""
    vid = a.video
    return (a.shapes.snapshots == 0 and bool(vid.tracked_rows_px.size)
            and vid.camera is not None and vid.camera.view == "side")  # fmt: skip


def _log_experiment_rod(log: Rerun, reader: RecordingReader, a: pl.RunAnalysis, at: At) -> None:
    """The pipe; the experiment's rod: its recorded shapes, else the side view's track
    on a plane behind the pipe (one camera measures x and z only)."""
    span, vid = a.run, a.video
    radius = a.case.rod.radius_m
    log.pipe("/world/pipe", a.case.pipe.length_m, a.case.pipe.inner_diameter_m)
    snaps = list(reader.rods(span.inject_ns, span.end_ns + 1))
    if snaps:
        ts, _ = at([s.t_ns for s in snaps])
        ls = np.array([s.injected_length_m for s in snaps])
        log_rod_shapes(log, "/world/rod/experiment", ts, ls, snaps, EXPERIMENT_RGBA, radius)
    elif _has_side_view_track(a):
        ts, ls = at(vid.tracked_t_ns)
        behind = vid.camera.outer_radius_m + 2 * radius
        pts = _side_view_track(vid.tracked_rows_px, vid.camera, TRACK_EVERY_COLUMN, behind)
        log.strips3d("/world/side_view_track", ts, ls, pts, color=EXPERIMENT_RGBA,
                     radius_m=0.5 * radius)  # fmt: skip


def _log_experiment_force(
    log: Rerun, reader: RecordingReader, a: pl.RunAnalysis, at: At
) -> Callable[[Any], np.ndarray]:
    """The tared force: its 1 mm means on P(l) and the 1 kHz samples; returns the
    experiment's length -> time."""
    span = a.run
    force = reader.force(span.inject_ns, span.end_ns + 1)
    ts, ls = at(force.t_ns)
    log.scalars("/plots/P_1khz/experiment", ts, ls, (force.force_n - a.offset_n) * MN,
                name="experiment (1 kHz)", color=EXPERIMENT_RGBA, size=1.0,
                aggregation="MinMax")  # fmt: skip
    ok = np.isfinite(ls)
    exp_time = _time_of_length(ls[ok], ts[ok])
    log.scalars("/plots/P/experiment", exp_time(a.curve.l_m), a.curve.l_m, a.curve.P_n * MN,
                name="experiment (1 mm means)", color=EXPERIMENT_RGBA, size=2.5)  # fmt: skip
    return exp_time


def _log_theory(
    log: Rerun, a: pl.RunAnalysis, exp_time: Callable[[Any], np.ndarray], reach_m: float
) -> None:
    """P against injected length from Eqs. 6 and 8, over the data, up to just before
    Eq. 9's lock-up."""
    th = a.theory
    l_top = min(reach_m, 0.999 * th["l_l"])
    l_grid = np.arange(0.0, l_top, pl.BIN_M)
    p_grid = [theory.force_after_helix(x, th["EI"], th["w"], th["dr"], th["mu"]) for x in l_grid]
    log.scalars("/plots/P/theory", exp_time(l_grid), l_grid, np.asarray(p_grid) * MN,
                name="theory (Eqs. 6, 8)", color=THEORY_RGBA, size=1.5)  # fmt: skip


def _log_simulation(
    log: Rerun, a: pl.RunAnalysis, series: SimSeries
) -> Callable[[Any], np.ndarray]:
    """The simulation's force (1 mm means, 1 kHz) and its rod in the pipe; returns
    the simulation's length -> time."""
    radius = a.case.rod.radius_m
    log.scalars("/plots/P_1khz/simulation", series.t_s, series.length_m, series.force_n * MN,
                name="simulation (1 kHz)", color=SIM_LINE_RGBA, size=1.0,
                aggregation="MinMax")  # fmt: skip
    sim_curve = series.curve()
    sim_time = _time_of_length(series.length_m, series.t_s)
    log.scalars("/plots/P/simulation", sim_time(sim_curve.l_m), sim_curve.l_m, sim_curve.P_n * MN,
                name="simulation (1 mm means)", color=SIM_LINE_RGBA, size=1.5)  # fmt: skip
    log.strips3d("/world/rod/simulation", series.snap_t_s, series.snap_length_m,
                 [rod_points(c) for c in series.centrelines], color=SIMULATION_RGBA,
                 radius_m=radius)  # fmt: skip
    log.points3d("/world/rod/simulation/contact", series.snap_t_s, series.snap_length_m,
                 [injected_contacts(c, k) for c, k in zip(series.centrelines, series.contacts)],
                 color=CONTACT_RGBA, radius_m=0.6 * radius)  # fmt: skip
    return sim_time


def _log_markers(
    log: Rerun,
    markers: Sequence[Marker],
    exp_time: Callable[[Any], np.ndarray],
    sim_time: Callable[[Any], np.ndarray] | None,
    series: SimSeries | None,
) -> None:
    """Each table value as a point on P(l), named with its value."""
    for m in markers:
        is_sim = series is not None and m.source == series.label and sim_time is not None
        time_of = sim_time if is_sim and sim_time is not None else exp_time
        log.scalars(m.entity, time_of([m.l_m]), [m.l_m], [m.P_n * MN], name=m.label,
                    color=m.color, points=True, marker=m.shape, size=9.0)  # fmt: skip


def _log_events(
    log: Rerun,
    a: pl.RunAnalysis,
    events: Sequence[Any],
    at: At,
    markers: Sequence[Marker],
    exp_time: Callable[[Any], np.ndarray],
    series: SimSeries | None,
    sim_time: Callable[[Any], np.ndarray] | None,
) -> None:
    """One log: the recording's events at their times (values with their units), the
    table's values at their lengths, and the simulation's events at its own times."""
    ev_t, ev_l = at([e.t_ns for e in events])
    t_list, l_list = list(ev_t), list(ev_l)
    texts = [f"recorded: {event_text(e.kind, e.text, e.value)}" for e in events]
    levels = [event_level(e.kind) for e in events]
    for m in markers:
        is_sim = series is not None and m.source == series.label
        time_of = sim_time if is_sim and sim_time is not None else exp_time
        what = "helical initiation" if m.key == "l_h" else "lock-up"
        t_list.append(float(time_of([m.l_m])[0]))
        l_list.append(m.l_m)
        texts.append(f"{m.name}: {what}, {m.key} = {m.l_m:.4f} m")
        levels.append("DEBUG" if m.source == "theory" else "INFO")
    p_h = [(a.P_h_n, a.l_h_m, "experiment, force", exp_time)]
    if series is not None:
        p_h.append((series.P_h_n, series.l_h_m, series.label, sim_time or exp_time))
    for value, l_h, who, time_of in p_h:
        if value is None or l_h is None:
            continue
        t_list.append(float(time_of([l_h])[0]))
        l_list.append(l_h)
        texts.append(f"{who}: P_h = {value * MN:.2f} mN over |l - l_h| < 2 cm")
        levels.append("INFO")
    if texts:
        order = np.argsort(np.asarray(t_list), kind="stable")
        log.text_log("/events", np.asarray(t_list)[order], np.asarray(l_list)[order],
                     [texts[i] for i in order], [levels[i] for i in order])  # fmt: skip


def _summary_markdown(a: pl.RunAnalysis, extra: dict[str, dict[str, float | None]]) -> str:
    lines = [a.markdown(extra), ""]
    lines.append(f"- video: {a.video.status}" + (f" ({a.video.reason})" if a.video.reason else ""))
    if a.l_h_source is not None:
        lines.append(f"- P_h is averaged over |l - l_h| < 2 cm at the l_h from {a.l_h_source}")
    if a.mu is not None:
        lo, hi = (f * (a.l_h_m or a.theory["l_h"]) for f in pl.MU_FIT_RANGE)
        lines.append(f"- mu from P = mu w l (Eq. 6) fitted over l in [{lo:.3f}, {hi:.3f}] m")
    lines.append(
        "- theory: Eq. 7 (l_h), Eq. 3 (P_h, Chen), Eq. 9 (l_l), with the case's mu; the plot "
        "is P (mN) against the injected_mm timeline; every value here is a marker on it"
    )
    lines += [f"- note: {n}" for n in a.notes]
    for key in ("l_h", "l_l"):
        ref = a.theory[key]
        vals = [(n, c.get(key)) for n, c in a.columns(extra).items() if n != "theory"]
        ratios = ", ".join(f"{n} {v / ref:.2f}" for n, v in vals if v is not None and ref)
        if ratios and math.isfinite(ref):
            lines.append(f"- {key} / theory: {ratios}")
    return "\n".join(lines)
