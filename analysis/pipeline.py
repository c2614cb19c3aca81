"""The analysis of one injection run of a recording: the paper's events from the
force, the video and the rod shapes, beside the theory.

    from analysis.pipeline import analyse
    a = analyse("run.mcap")          # the first injection run
    print(a.table())                 # l_h, P_h, l_l, mu: video / force / shapes / events / theory
    a.summary()                      # the same as a dict, the paper's symbols, SI units

A simulated and a filmed recording go through the same code; they differ only
in what they hold:

- runs: the events "run_start", "tare_done", "inject_start", "withdraw_start"
  and "run_end" (with their `run` index) cut the recording into injection runs;
  a recording without them (or a simulated one, which has no tare) is one run
  with tare 0;
- the tare: the slack-loop tension is the mean force over the tare window
  (from "run_start" to "tare_done"). A "tare_done" event whose value is a number
  says the recorder subtracted that tare from every later sample (the rig does):
  the analysis then removes only what remains, the window's mean minus that
  value (about 0); without a value it subtracts the whole mean;
- the force: P(l) tare-corrected and binned by injected length
  (`analysis.force_events.force_curve`), mu from the straight regime (Eq. 6),
  P_h over |l - l_h| < 2 cm (section 5.2), lock-up where P runs away and stays up
  (`sim.events.lockup_length`, the rule of the rig's live stop);
- the video (side view): helical initiation, the first moment the rod reaches
  the top of the pipe (section 5.1), from the tracked profiles with the mirror
  rule (`analysis.onset`): "at the top" is, as in the simulator, above
  `numerics.top_height_fraction` (0.95) of the way from the axis to the mirror
  image of the rest position; a top view cannot see it and says so (`video.status`);
- the rod shapes (a simulated recording has them): helical initiation by the
  engine's rule (`sim.events.helical_initiation`: a free node above
  `numerics.top_height_fraction` dr in `sim.events.HELICAL_HOLD_CHECKS` snapshots in a
  row, interpolated from the snapshot before), and the experiment's lock-up, the tip
  stopping (`sim.events.tip_stop_length`);
- the events the recording itself holds (a simulator's own l_h and l_l, or the
  rig's on-line lock-up);
- the theory: `sim.theory.predict(case)` (Eqs. 3, 7, 9).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from analysis import force_events as fe
from analysis.errors import AnalysisError
from sim import events as ev
from sim import theory
from sim.errors import ConfigError
from sim.events import BIN_M, Status
from sim.model import Case
from sim.recording import RecordingReader
from sim.recording.records import Event

TARE_DEFAULT_S = 5.0
"""The tare window before "tare_done" when the run has no "run_start" (the paper: ~5 s)."""
MU_FIT_RANGE = (0.2, 0.8)
"""mu is fitted over [0.2, 0.8] l_h (the straight and sinusoidal regimes, Eq. 6)."""


@dataclass(frozen=True)
class RunSpan:
    """One injection run of a recording, on the recording's clock (ns)."""

    index: int
    start_ns: int
    inject_ns: int
    """Start of injection ("inject_start"; the run's start when absent)."""
    end_ns: int
    """End of injection: "withdraw_start", else "run_end", else the next run or the end."""
    tare_window_ns: tuple[int, int] | None
    """Force samples averaged for the tare (None: no tare, 0 N)."""
    recorded_tare_n: float | None = None
    """The tare the recorder says (the "tare_done" value) it subtracted from later samples."""


@dataclass(frozen=True)
class VideoOnset:
    """Helical initiation from the video (or why there is none)."""

    status: Status
    """found, not_reached, no_frames, undeterminable (a top view) or untracked (no
    empty-pipe background, walls not found); `reason` says why."""
    view: str | None = None
    reason: str = ""
    t_ns: int | None = None
    l_m: float | None = None
    x_m: float | None = None
    """Where along the pipe the rod first reached the top."""
    frame_index: int | None = None
    """Index (within the run's frames) of the first frame at the top."""
    subframe: float | None = None
    """The onset lies this fraction of the way from the frame before to that frame."""
    frames_tracked: int = 0
    tracked_t_ns: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64), repr=False)
    """Times of the tracked frames (for the review's overlay)."""
    tracked_rows_px: np.ndarray = field(default_factory=lambda: np.empty((0, 0)), repr=False)
    """(frames, W): the tracked centre row per column, NaN where not seen."""
    camera: Any = None
    """The calibrated `sim.camera.CameraModel` (None when nothing was tracked)."""
    side: VideoOnset | None = None
    """A two-camera recording's side-view onset alone (`video_onset`)."""
    top: VideoOnset | None = None
    """A two-camera recording's top-view onset alone (`video_onset`)."""

    @property
    def determinable(self) -> bool:
        """False when undeterminable or nothing could be tracked."""
        return self.status in (Status.FOUND, Status.NOT_REACHED)


@dataclass(frozen=True)
class ShapeEvents:
    """Events from rod shapes (simulated snapshots, or a 3-D tracker's)."""

    snapshots: int
    l_h_m: float | None
    t_h_ns: int | None
    l_l_tip_m: float | None


@dataclass(frozen=True)
class RecordedEvents:
    """What the recording's own events say (the simulator's, or the rig's on-line ones)."""

    l_h_m: float | None
    t_h_ns: int | None
    l_l_self_contact_m: float | None
    l_l_tip_stop_m: float | None
    l_l_m: float | None
    """A "lockup" event of another kind (e.g. the rig's force-and-tip rule)."""


@dataclass(frozen=True)
class RunAnalysis:
    """Everything found in one injection run. Lengths m, forces N, times ns."""

    path: str
    source: str
    """The "run" metadata's source: "simulation", "rig", "virtual-rig", or "unknown"."""
    case: Case
    run: RunSpan
    tare_n: float
    """The slack-loop tension over the tare window (0 without a tare)."""
    offset_n: float
    """What the analysis subtracted from the recorded force: the tare, less the part
    the recorder had already subtracted (module docstring)."""
    curve: fe.ForceCurve
    mu: float | None
    """Friction coefficient from the straight regime (Eq. 6); None when too short."""
    l_h_m: float | None
    """The helical initiation used for P_h: video, else shapes, else the recorded event."""
    l_h_source: str | None
    P_h_n: float | None
    P_h_std_n: float | None
    l_l_force_m: float | None
    """Where P runs away and stays up (`sim.events.lockup_length`, 40 mu w)."""
    video: VideoOnset
    shapes: ShapeEvents
    recorded: RecordedEvents
    theory: dict[str, float]
    injected_length_max_m: float
    notes: tuple[str, ...] = ()

    @property
    def t_h_ns(self) -> int | None:
        if self.l_h_source == "video":
            return self.video.t_ns
        if self.l_h_source == "shapes":
            return self.shapes.t_h_ns
        if self.l_h_source == "recorded":
            return self.recorded.t_h_ns
        return None

    def summary(self) -> dict[str, Any]:
        """The paper's symbols per source, SI units (None where not found)."""
        th = self.theory
        return {
            "recording": self.path,
            "source": self.source,
            "case": self.case.name,
            "run": self.run.index,
            "tare_n": self.tare_n,
            "offset_n": self.offset_n,
            "video": {
                "l_h": self.video.l_m,
                "t_h": _s(self.video.t_ns, self.run.inject_ns),
                "status": self.video.status,
            },
            "force": {
                "P_h": self.P_h_n,
                "P_h_std": self.P_h_std_n,
                "l_h_used": self.l_h_m,
                "l_h_source": self.l_h_source,
                "l_l": self.l_l_force_m,
                "mu": self.mu,
            },
            "shapes": {
                "l_h": self.shapes.l_h_m,
                "t_h": _s(self.shapes.t_h_ns, self.run.inject_ns),
                "l_l_tip_stop": self.shapes.l_l_tip_m,
            },
            "events": {
                "l_h": self.recorded.l_h_m,
                "l_l_self_contact": self.recorded.l_l_self_contact_m,
                "l_l_tip_stop": self.recorded.l_l_tip_stop_m,
                "l_l": self.recorded.l_l_m,
            },
            "theory": {"l_h": th["l_h"], "P_h": th["P_h"], "l_l": th["l_l"], "mu": th["mu"]},
        }

    def table(self, extra: dict[str, dict[str, float | None]] | None = None) -> str:
        """A one-screen text table: rows l_h, P_h, l_l, mu; a column per source.

        `extra` adds columns, e.g. {"simulation": {"l_h": ..., "P_h": ..., "l_l": ...}}.
        """
        return format_table(self.columns(extra), title=self.title())

    def markdown(self, extra: dict[str, dict[str, float | None]] | None = None) -> str:
        """The same table in markdown (the review's summary document)."""
        return format_table(self.columns(extra), title=self.title(), markdown=True)

    def title(self) -> str:
        return (
            f"{os.path.basename(self.path)}: run {self.run.index} ({self.source}), "
            f"case {self.case.name}, D = {self.case.pipe.inner_diameter_m * 1e3:.1f} mm, "
            f"v = {self.case.injection.speed_m_s:g} m/s, tare {self.tare_n * 1e3:.2f} mN"
        )

    def columns(
        self, extra: dict[str, dict[str, float | None]] | None = None
    ) -> dict[str, dict[str, float | None]]:
        """The table's columns: source -> {"l_h", "P_h", "l_l", "mu"}."""
        l_l_events = self.recorded.l_l_self_contact_m or self.recorded.l_l_tip_stop_m
        cols: dict[str, dict[str, float | None]] = {
            "video": {"l_h": self.video.l_m},
            "force": {
                "P_h": self.P_h_n,
                "l_l": self.l_l_force_m,
                "mu": self.mu,
            },
            "shapes": {"l_h": self.shapes.l_h_m, "l_l": self.shapes.l_l_tip_m},
            "events": {
                "l_h": self.recorded.l_h_m,
                "l_l": l_l_events if l_l_events is not None else self.recorded.l_l_m,
            },
        }
        cols.update(extra or {})
        cols["theory"] = {
            "l_h": self.theory["l_h"],
            "P_h": self.theory["P_h"],
            "l_l": self.theory["l_l"],
            "mu": self.theory["mu"],
        }
        return cols


def _s(t_ns: int | None, t0_ns: int) -> float | None:
    return None if t_ns is None else (t_ns - t0_ns) * 1e-9


_ROWS = (("l_h", "l_h (m)", "{:.4f}"), ("P_h", "P_h (mN)", "{:.2f}"),
         ("l_l", "l_l (m)", "{:.4f}"), ("mu", "mu", "{:.3f}"))  # fmt: skip


def format_table(
    columns: dict[str, dict[str, float | None]], *, title: str = "", markdown: bool = False
) -> str:
    """Rows l_h, P_h, l_l, mu against the given columns; '-' where a value is missing."""
    names = list(columns)
    body: list[list[str]] = []
    for key, label, fmt in _ROWS:
        row = [label]
        for name in names:
            value = columns[name].get(key)
            if value is None or not math.isfinite(value):
                row.append("-")
            else:
                row.append(fmt.format(value * 1e3 if key == "P_h" else value))
        body.append(row)
    header = ["", *names]
    if markdown:
        lines = [f"**{title}**", ""] if title else []
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "---|" * len(header))
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    out = [title] if title else []
    out.append("  ".join(h.rjust(w) for h, w in zip(header, widths)))
    out += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in body]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------
# Reading the recording
# ---------------------------------------------------------------------------------------


@contextmanager
def open_recording(source: str | os.PathLike[str] | RecordingReader) -> Iterator[RecordingReader]:
    """A reader for a path (closed afterwards), or the reader given (left open)."""
    if isinstance(source, RecordingReader):
        yield source
        return
    reader = RecordingReader(source)
    try:
        yield reader
    finally:
        reader.close()


def case_of(reader: RecordingReader) -> Case:
    """The recording's case: the "case" metadata's TOML, else the case.toml attachment."""
    from sim.recording import channels as ch

    record = reader.metadata.get(ch.METADATA_CASE, {})
    if "toml" in record:
        return Case.from_toml(record["toml"], source=f'{reader.path} metadata "case"')
    blob = reader.attachments.get(ch.ATTACHMENT_CASE)
    if blob is not None:
        return Case.from_toml(blob.decode(), source=f"{reader.path} attachment case.toml")
    raise AnalysisError(
        f'{reader.path}: no case in the recording (neither a "case" metadata record nor a '
        "case.toml attachment); pass the case explicitly"
    )


def find_runs(events: list[Event], start_ns: int, end_ns: int) -> list[RunSpan]:
    """Cut a recording into injection runs by its events (see the module docstring)."""
    kinds = {"run_start", "tare_done", "inject_start", "withdraw_start", "run_end"}
    by_run: dict[int, dict[str, int]] = {}
    tare_values: dict[int, float] = {}
    for e in events:
        if e.kind in kinds:
            by_run.setdefault(e.run, {}).setdefault(e.kind, e.t_ns)
        if e.kind == "tare_done" and math.isfinite(e.value):
            tare_values.setdefault(e.run, float(e.value))
    if not by_run:
        return [RunSpan(0, start_ns, start_ns, end_ns, None)]
    runs: list[RunSpan] = []
    order = sorted(by_run, key=lambda i: min(by_run[i].values()))
    for pos, idx in enumerate(order):
        ev = by_run[idx]
        begin = ev.get("run_start", min(ev.values()))
        nxt = min(by_run[order[pos + 1]].values()) if pos + 1 < len(order) else end_ns
        inject = ev.get("inject_start", begin)
        stop = ev.get("withdraw_start", ev.get("run_end", nxt))
        tare_window = None
        if "tare_done" in ev:
            t1 = ev["tare_done"]
            t0 = ev["run_start"] if "run_start" in ev else t1 - int(TARE_DEFAULT_S * 1e9)
            tare_window = (t0, t1)
        runs.append(RunSpan(idx, begin, inject, stop, tare_window, tare_values.get(idx)))
    return runs


class InjectedLength:
    """Time (ns) -> injected length (m), from the injector channel or the rod shapes."""

    def __init__(self, t_ns: np.ndarray, length_m: np.ndarray) -> None:
        if len(t_ns) < 2:
            raise AnalysisError(
                "no injected length in the recording (fewer than 2 injector states and "
                "rod shapes): cannot relate time to injected length"
            )
        self.t_ns = np.asarray(t_ns, dtype=np.int64)
        self.length_m = np.asarray(length_m, dtype=np.float64)

    @classmethod
    def of(cls, reader: RecordingReader) -> InjectedLength:
        inj = reader.injector()
        if len(inj) >= 2:
            return cls(inj.t_ns, inj.injected_length_m)
        snaps = [(s.t_ns, s.injected_length_m) for s in reader.rods()]
        t = np.array([s[0] for s in snaps], dtype=np.int64)
        return cls(t, np.array([s[1] for s in snaps], dtype=np.float64))

    def __call__(self, t_ns: Any) -> np.ndarray:
        return ev.length_at(t_ns, self.t_ns, self.length_m)

    def at(self, t_ns: int) -> float:
        return float(self(np.array([t_ns]))[0])


# ---------------------------------------------------------------------------------------
# Events from rod shapes
# ---------------------------------------------------------------------------------------


def top_height_m(case: Case) -> float:
    """The centre height above which a node is at the top of the pipe (the engine's
    criterion: `numerics.top_height_fraction` dr)."""
    return ev.top_height_m(case.dr_m, case.numerics.top_height_fraction)


def shape_events(
    t_ns: np.ndarray,
    length_m: np.ndarray,
    centrelines: list[np.ndarray],
    case: Case,
    length_at: Callable[[np.ndarray], np.ndarray] | None = None,
) -> ShapeEvents:
    """l_h (the engine's rule, `sim.events.helical_initiation`: the first of
    `HELICAL_HOLD_CHECKS` snapshots in a row with a free node at the top, linearly
    interpolated in time from the snapshot before) and the tip stop
    (`sim.events.tip_stop_length`, after l_h), from rod shapes.

    A node is free when it lies more than one element inside the pipe (the driven
    nodes at the injector are not). `length_at` maps ns to injected length (default:
    the snapshots' own lengths).
    """
    m = len(centrelines)
    if m == 0:
        return ShapeEvents(0, None, None, None)
    z_top = top_height_m(case)
    x_free = case.numerics.element_length_m
    height = np.full(m, -np.inf)
    tip = np.full(m, np.nan)
    for i, c in enumerate(centrelines):
        free = c[0] > x_free
        if free.any():
            height[i] = float(np.max(c[2][free]))
        inside = c[0] > 0
        if inside.any():
            tip[i] = float(np.max(c[0][inside]))
    l_h = t_h = None
    crossing = ev.helical_initiation(t_ns, height, z_top)
    if crossing is not None:
        t_h = crossing.t_ns
        at = length_at if length_at is not None else (lambda t: ev.length_at(t, t_ns, length_m))
        l_h = float(at(np.array([t_h]))[0])
    ok = np.isfinite(tip)
    after = l_h if l_h is not None else 0.0
    l_tip = ev.tip_stop_length(length_m[ok], tip[ok], after_m=after) if ok.sum() > 2 else None
    return ShapeEvents(m, l_h, t_h, l_tip)


# ---------------------------------------------------------------------------------------
# Events from the video
# ---------------------------------------------------------------------------------------


def video_onset(
    reader: RecordingReader,
    run: RunSpan,
    case: Case,
    length: InjectedLength,
    *,
    keep_profiles: bool = False,
) -> VideoOnset:
    """Helical initiation from the run's frames (see `analysis.onset`).

    The tracker's background is the mean of the frames before injection (the
    empty pipe during the tare); a simulated recording, which starts injecting at
    once, gets the empty pipe rendered with its own camera model; another recording
    without such frames but with its "camera" metadata gets the columns ahead of the
    rod's tip (`analysis.tracking.background_ahead_of_tip`). The camera is
    calibrated on that background (walls and injector edge), the nominal camera
    of the "camera" metadata supplying what the image cannot tell.

    A side view gives the onset by the mirror rule; a top view by refraction's
    magnification (`analysis.topview`). A two-camera recording (side on
    /camera/image, top on /camera/top/image) uses both: the onset is that of the 3-D
    centreline the two views reconstruct (`analysis.stereo.stereo_onset`: the
    simulator's own criterion, z above top_height_fraction dr, held 3 frames), with
    view "side+top"; each camera's own onset is kept (`side`, `top`) and the reason
    gives all three; when the reconstruction finds none, the side view's stands (or
    the top view's when the side view cannot be tracked).
    """
    from sim.recording import channels as ch

    first = camera_onset(reader, run, case, length, keep_profiles=keep_profiles)
    top_record = reader.metadata.get(ch.METADATA_CAMERA_TOP)
    if not top_record or not reader.message_count(ch.TOP_FRAMES.key):
        return first
    top = camera_onset(
        reader, run, case, length, channel=ch.TOP_FRAMES.key, keep_profiles=keep_profiles
    )
    both = _stereo_onset(reader, run, case, length)
    views = [
        f"side view (mirror rule): {_onset_text(first, both)}",
        f"top view (refraction): {_onset_text(top, both)}",
    ]
    if both is not None and both.found and both.t_ns is not None:
        reason = "both cameras (3-D centreline above top_height_fraction dr); " + "; ".join(views)
        return dataclasses.replace(
            first,
            status=Status.FOUND,
            view="side+top",
            reason=reason,
            t_ns=int(both.t_ns),
            l_m=both.injected_length_m,
            x_m=None,
            frame_index=both.frame_index,
            subframe=None,
            side=first,
            top=top,
        )
    if first.status == Status.FOUND:
        return dataclasses.replace(
            first, reason="side view; " + "; ".join(views), side=first, top=top
        )
    if first.status in (Status.UNTRACKED, Status.UNDETERMINABLE) and top.determinable:
        return dataclasses.replace(top, reason="top view; " + "; ".join(views), side=first, top=top)
    return dataclasses.replace(first, reason="; ".join(views), side=first, top=top)


def _onset_text(one: VideoOnset, both: Any) -> str:
    if one.status != Status.FOUND or one.l_m is None:
        return f"{one.status} ({one.reason})"
    text = f"l = {one.l_m:.4f} m"
    if both is not None and both.found and both.injected_length_m is not None:
        # (in injected length: each camera's frames have their own clock map)
        text += f", {1e3 * (one.l_m - both.injected_length_m):+.1f} mm from the 3-D onset"
    return text


def _stereo_onset(reader: RecordingReader, run: RunSpan, case: Case, length: InjectedLength) -> Any:
    """The 3-D centreline's onset (`analysis.stereo.stereo_onset`), None if the two
    cameras cannot be reconstructed."""
    from analysis import stereo

    starts = [r.start_ns for r in list_runs(reader)]
    try:
        rec = stereo.reconstruct_recording(reader, run=starts.index(run.start_ns))
    except (AnalysisError, ConfigError, ValueError):
        return None
    return stereo.stereo_onset(rec, top_height_m(case), length)


def camera_onset(
    reader: RecordingReader,
    run: RunSpan,
    case: Case,
    length: InjectedLength,
    *,
    channel: str = "frames",
    keep_profiles: bool = False,
) -> VideoOnset:
    """Helical initiation from one camera's frames ("frames" or "top_frames", with the
    metadata record "camera" or "camera_top"); `video_onset`'s docstring."""
    from analysis import onset as on
    from analysis.tracking import Tracker
    from sim.camera import CameraModel, render_background
    from sim.recording import channels as ch

    key = ch.METADATA_CAMERA if channel == ch.FRAMES.key else ch.METADATA_CAMERA_TOP
    record = reader.metadata.get(key)
    nominal = CameraModel.from_metadata(record) if record else CameraModel.for_case(case)
    if channel == ch.TOP_FRAMES.key and nominal.view != "top":
        nominal = dataclasses.replace(nominal, view="top")
    frames_of = functools.partial(reader.frames, channel=channel)
    empty = [_grey(f.image) for f in frames_of(run.start_ns, run.inject_ns)]
    if not empty and reader.metadata.get("run", {}).get("source") == "simulation":
        # A simulated run injects from its first frame; its empty pipe is known exactly.
        empty = [render_background(nominal, np.random.default_rng(0), noise=0.0)]
    if not empty and record:
        # The rod is in the pipe from the first frame: assemble the empty pipe from the
        # columns ahead of its tip (the nominal camera says where the columns are).
        from analysis.tracking import background_ahead_of_tip

        frames = ((_grey(f.image), length.at(f.t_ns)) for f in frames_of(run.inject_ns))
        with contextlib.suppress(AnalysisError):
            empty = [background_ahead_of_tip(frames, nominal)]
    if not empty:
        return VideoOnset(Status.UNTRACKED, reason="no frame of the empty pipe before injection")
    try:
        height, width = empty[0].shape
        if (nominal.width_px, nominal.height_px) != (width, height):
            # The "camera" metadata did not give the frame size: take the frames'.
            nominal = dataclasses.replace(
                nominal,
                width_px=width,
                height_px=height,
                pipe_inner_diameter_m=case.pipe.inner_diameter_m,
                axis_row_px=None,
            )
        tracker = Tracker.from_background_frames(
            empty, case.pipe.inner_diameter_m, rod_diameter_m=case.rod.diameter_m, nominal=nominal
        )
    except (AnalysisError, ConfigError) as exc:
        return VideoOnset(Status.UNTRACKED, view=nominal.view, reason=str(exc))
    t_list: list[int] = []
    profiles = []
    for frame in frames_of(run.inject_ns, run.end_ns + 1):
        t_list.append(frame.t_ns)
        profiles.append(tracker.track(_grey(frame.image)))
    t_ns = np.array(t_list, dtype=np.int64)
    base = VideoOnset(
        Status.NO_FRAMES,
        view=nominal.view,
        frames_tracked=len(profiles),
        tracked_t_ns=t_ns,
        tracked_rows_px=(
            np.stack([p.centre_row_px for p in profiles])
            if keep_profiles and profiles
            else np.empty((0, 0))
        ),
        camera=tracker.camera,
    )
    if not profiles:
        return base
    try:
        d = case.rod.diameter_m
        if nominal.view == "top":
            # "At the top" as the simulator defines it: z above top_height_fraction of dr,
            # i.e. theta within pi - acos(-fraction) of pi.
            tol = math.pi - math.acos(-case.numerics.top_height_fraction)
            found = on.detect_helical_onset(
                profiles, t_ns, length, camera=tracker.camera, rod_diameter_m=d,
                top_tolerance_rad=tol,
            )  # fmt: skip
        else:
            found = on.detect_helical_onset(profiles, t_ns, length, camera=tracker.camera)
        if found.rest_offset_px:
            # "At the top" as the simulator defines it: above top_height_fraction of the
            # way from the axis to the mirror image of the rest position.
            tolerance = (1 - case.numerics.top_height_fraction) * found.rest_offset_px
            found = on.detect_helical_onset(
                profiles, t_ns, length, camera=tracker.camera, tolerance_px=tolerance
            )
    except AnalysisError as exc:
        return dataclasses.replace(base, status=Status.UNTRACKED, reason=str(exc))
    if found.status == Status.UNDETERMINABLE:
        return dataclasses.replace(base, status=Status.UNDETERMINABLE, reason=found.reason)
    if found.status != Status.FOUND or found.t_ns is None:
        return dataclasses.replace(base, status=Status.NOT_REACHED, reason=found.reason)
    return dataclasses.replace(
        base,
        status=Status.FOUND,
        reason=found.reason,
        t_ns=int(found.t_ns),
        l_m=found.injected_length_m,
        x_m=found.x_m,
        frame_index=found.frame_index,
        subframe=found.fraction,
    )


def _grey(image: np.ndarray | None) -> np.ndarray:
    if image is None:
        raise AnalysisError("frame read without pixels")
    return image if image.ndim == 2 else image.mean(axis=2).astype(np.uint8)


# ---------------------------------------------------------------------------------------
# The analysis
# ---------------------------------------------------------------------------------------


def _recorded(events: list[Event]) -> RecordedEvents:
    def first(kind: str, text: str | None = None) -> Event | None:
        for e in events:
            if e.kind == kind and (text is None or e.text == text):
                return e
        return None

    def value(e: Event | None) -> float | None:
        return None if e is None or not math.isfinite(e.value) else float(e.value)

    h = first("helical_initiation")
    other = [e for e in events if e.kind == "lockup" and e.text not in ("tip_stop", "self_contact")]
    return RecordedEvents(
        l_h_m=value(h),
        t_h_ns=None if h is None else h.t_ns,
        l_l_self_contact_m=value(first("lockup", "self_contact")),
        l_l_tip_stop_m=value(first("lockup", "tip_stop")),
        l_l_m=value(other[0]) if other else None,
    )


def analyse(
    source: str | os.PathLike[str] | RecordingReader,
    *,
    case: Case | None = None,
    run: int = 0,
    video: bool = True,
    keep_profiles: bool = False,
) -> RunAnalysis:
    """Analyse injection run number `run` (position among the runs, from 0).

    `case` overrides the recording's own; `video=False` skips the frames;
    `keep_profiles` keeps the tracked rows for the review's overlay.
    """
    with open_recording(source) as reader:
        the_case = case if case is not None else case_of(reader)
        runs = list_runs(reader)
        if not 0 <= run < len(runs):
            raise AnalysisError(f"run = {run}: allowed range [0, {len(runs) - 1}]")
        span = runs[run]
        source_name = reader.metadata.get("run", {}).get("source", "unknown")
        notes: list[str] = []
        length = InjectedLength.of(reader)
        force = reader.force(span.start_ns, span.end_ns + 1)
        if len(force) == 0:
            raise AnalysisError(f"{reader.path}: run {span.index} holds no force sample")
        tare_n = offset_n = 0.0
        if span.tare_window_ns is not None:
            tare_n = offset_n = fe.tare(force.t_ns, force.force_n, *span.tare_window_ns)
            if span.recorded_tare_n is not None:
                offset_n = tare_n - span.recorded_tare_n
        curve = fe.force_curve(
            force.t_ns,
            force.force_n,
            length.t_ns,
            length.length_m,
            tare_n=offset_n,
            bin_m=BIN_M,
            t0_ns=span.inject_ns,
            t1_ns=span.end_ns,
        )
        events = [e for e in reader.events(span.start_ns, span.end_ns + 1)]
        recorded = _recorded(events)

        snaps = list(reader.rods(span.inject_ns, span.end_ns + 1))
        shapes = shape_events(
            np.array([s.t_ns for s in snaps], dtype=np.int64),
            np.array([s.injected_length_m for s in snaps]),
            [s.centreline_m for s in snaps],
            the_case,
            length,
        )
        if video and reader.message_count("frames"):
            vid = video_onset(reader, span, the_case, length, keep_profiles=keep_profiles)
        else:
            vid = VideoOnset(Status.NO_FRAMES)

    th = theory.predict(the_case)
    l_h, l_h_source = None, None
    for value, name in ((vid.l_m, "video"), (shapes.l_h_m, "shapes"), (recorded.l_h_m, "recorded")):
        if value is not None:
            l_h, l_h_source = value, name
            break
    P_h = P_h_std = None
    if l_h is not None:
        try:
            P_h, P_h_std = fe.force_at(curve, l_h, ev.P_H_HALF_WINDOW_M)
        except AnalysisError as exc:
            notes.append(f"P_h: {exc}")
    l_ref = l_h if l_h is not None else th["l_h"]
    mu = None
    try:
        mu = fe.friction_coefficient(
            curve, th["w"], MU_FIT_RANGE[0] * l_ref, MU_FIT_RANGE[1] * l_ref
        )
    except AnalysisError as exc:
        notes.append(f"mu: {exc}")
    slope = ev.lockup_slope_n_per_m(mu if mu is not None and mu > 0 else th["mu"], th["w"])
    after = l_h if l_h is not None else 0.5 * l_ref
    l_l_force = ev.lockup_onset(curve.l_m, curve.P_n, slope, after_m=after)
    return RunAnalysis(
        path=str(reader.path),
        source=source_name,
        case=the_case,
        run=span,
        tare_n=tare_n,
        offset_n=offset_n,
        curve=curve,
        mu=mu,
        l_h_m=l_h,
        l_h_source=l_h_source,
        P_h_n=P_h,
        P_h_std_n=P_h_std,
        l_l_force_m=l_l_force,
        video=vid,
        shapes=shapes,
        recorded=recorded,
        theory=th,
        injected_length_max_m=float(curve.l_m.max()),
        notes=tuple(notes),
    )


def list_runs(reader: RecordingReader) -> list[RunSpan]:
    """The injection runs of a recording (see `find_runs`)."""
    return find_runs(reader.events(), reader.start_ns, reader.end_ns)


def analyse_all(
    source: str | os.PathLike[str] | RecordingReader, *, case: Case | None = None
) -> list[RunAnalysis]:
    """`analyse` for every injection run of the recording."""
    with open_recording(source) as reader:
        return [analyse(reader, case=case, run=i) for i in range(len(list_runs(reader)))]
