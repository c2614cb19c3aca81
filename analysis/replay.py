"""`lockup replay RECORDING`: every channel of any recording (simulated or real) in rerun.

    replay("run.mcap", "run.rrd")      # -> Path of the .rrd; `rerun run.rrd` opens it

Entities (all on two timelines: "time", a duration from the recording's first
message, and "injected_mm", the injected length in millimetres, a sequence; rows
before the first injector state are on "time" only):

    /camera/image                EncodedImage, the JPEG bytes as recorded (no re-encode)
    /camera_top/image            EncodedImage, a two-camera rig's top camera (its own view)
    /loadcell/force_n            Scalars, 1 kHz (sent as columns), N
    /loadcell/counts             Scalars, raw ADC counts (a plot of their own)
    /injector/position/{slave_position_m, master_position_m, injected_length_m}  Scalars, m
    /injector/speed/commanded_speed_m_s                                          Scalars, m/s
    /injector/state              TextLog, one row per change of the controller state
    /world/pipe                  Cylinders3D, the pipe, transparent
    /world/rod                   LineStrips3D, the rod shapes (nodes inside the pipe)
    /world/rod/contact           Points3D, the injected nodes touching the wall
    /events                      TextLog, the recording's events (values with their units)
    /metadata/<name>             TextDocument (markdown), each metadata record

The blueprint opens every plot on the whole recording (not the viewer's default
window around the time cursor), the 3-D view framed on the pipe next to the
injector, and plays the "time" timeline in real time.

The `Rerun` helper here (columns on both timelines) and the blueprint pieces
(`whole_run_axis`, `pipe_eye`, `quiet_panels`) are shared with `analysis.review`.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from analysis.errors import AnalysisError
from sim.recording import RecordingReader

F = TypeVar("F", bound=Callable[..., Any])

TIME = "time"
"""Duration timeline, seconds."""
LENGTH = "injected_mm"
"""Sequence timeline: injected length in millimetres. Playing a sequence timeline
advances one value per frame of the viewer's fps (facts file): millimetres at the
injection speed's fps replay the run in real time; micrometres crawled."""

# Colours (RGBA) used throughout the review and the replay.
EXPERIMENT_RGBA = (31, 119, 180, 255)
SIMULATION_RGBA = (214, 39, 40, 255)
THEORY_RGBA = (215, 215, 215, 255)
"""Light grey: rerun's views are dark."""
CONTACT_RGBA = (255, 160, 0, 255)
PIPE_RGBA = (150, 190, 230, 55)
PIPE_RING_RGBA = (150, 190, 230, 150)
PIPE_RING_M = 0.05
"""Rings drawn on the pipe every 5 cm."""
INJECTOR_RGBA = (70, 70, 70, 255)


def length_mm(length_m: Any) -> np.ndarray:
    """Injected length (m) -> the "injected_mm" sequence (int64 millimetres)."""
    return np.rint(np.asarray(length_m, dtype=np.float64) * 1e3).astype(np.int64)


def has_display() -> bool:
    """Whether a viewer window could open here (X11, Wayland or macOS)."""
    return sys.platform == "darwin" or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )


def open_viewer(path: Path) -> bool:
    """Start the rerun viewer on `path` if there is a display; False if there is none."""
    if not has_display():
        return False
    exe = shutil.which("rerun")
    cmd = [exe, str(path)] if exe else [sys.executable, "-m", "rerun", str(path)]
    subprocess.Popen(cmd, start_new_session=True)  # noqa: S603 - our own viewer
    return True


def how_to_open(path: Path) -> str:
    return f"wrote {path}; open it with `rerun {path}`"


class Rerun:
    """A rerun recording stream saved to an .rrd, logged on the two timelines.

    Every series goes out with `send_columns` (one call per entity, not per
    sample); `time_s` and `length_m` give each row's place on both timelines. A row
    whose length is NaN (before injection, during a withdrawal) goes on "time" only,
    so that the length timeline holds one pass of the injection.
    """

    def __init__(self, path: str | os.PathLike[str], app: str, blueprint: Any = None) -> None:
        import rerun as rr

        from sim.recording.files import claim, part_path

        self.rr = rr
        # Written as PATH.part (created exclusively, never over a file), published
        # as PATH by close(); an error before that removes it (`discards_unfinished`).
        self.path, fh = claim(path, "refuse")
        fh.close()
        self.part = part_path(self.path)
        _UNFINISHED.append(self)
        self.stream = rr.RecordingStream(app, recording_id=f"{app}:{self.path.stem}")
        self.stream.save(self.part, default_blueprint=blueprint)

    def columns(self, entity: str, time_s: Any, length_m: Any, columns: Any) -> None:
        """Rows of an archetype's columns at the given times and lengths."""
        t = np.asarray(time_s, dtype=np.float64)
        length = np.asarray(length_m, dtype=np.float64)
        if t.shape != length.shape:
            raise AnalysisError(f"rerun: {t.shape} times for {length.shape} lengths")
        if t.size == 0:
            return
        on_length = np.isfinite(length)
        if on_length.all():
            indexes = [
                self.rr.TimeColumn(TIME, duration=t),
                self.rr.TimeColumn(LENGTH, sequence=length_mm(length)),
            ]
            self.stream.send_columns(entity, indexes=indexes, columns=columns)
            return
        # Rows off the length timeline: send the two groups, each in its time order.
        batches = list(columns)
        for keep in (on_length, ~on_length):
            if not keep.any():
                continue
            rows = np.flatnonzero(keep)
            indexes = [self.rr.TimeColumn(TIME, duration=t[rows])]
            if keep is on_length:
                indexes.append(self.rr.TimeColumn(LENGTH, sequence=length_mm(length[rows])))
            self.stream.send_columns(
                entity, indexes=indexes, columns=[_take(c, rows) for c in batches]
            )

    def style(self, entity: str, archetype: Any) -> None:
        """A static style (name, colour, marker) of an entity."""
        self.stream.log(entity, archetype, static=True)

    def scalars(
        self,
        entity: str,
        time_s: Any,
        length_m: Any,
        values: Any,
        *,
        name: str | None = None,
        color: tuple[int, ...] | None = None,
        points: bool = False,
        marker: str | None = None,
        size: float | None = None,
        aggregation: str | None = None,
    ) -> None:
        """A scalar series (finite values only), with its style logged once (static):
        a line (`size`: its width; `aggregation`: how the viewer draws more samples
        than pixels, e.g. "MinMax") or, with `points`, markers of `size` and shape
        `marker` ("circle", "diamond", "square", "cross", "plus", "up", "down", ...)."""
        rr = self.rr
        v = np.asarray(values, dtype=np.float64)
        ok = np.isfinite(v)
        style: dict[str, Any] = {}
        if name is not None:
            style["names"] = name
        if color is not None:
            style["colors"] = [color]
        if points:
            markers = {"markers": [marker]} if marker else {}
            self.style(entity, rr.SeriesPoints(marker_sizes=size or 6.0, **markers, **style))
        elif style or size or aggregation:
            if size:
                style["widths"] = size
            if aggregation:
                style["aggregation_policy"] = aggregation
            self.style(entity, rr.SeriesLines(**style))
        t = np.asarray(time_s, dtype=np.float64)[ok]
        length = np.asarray(length_m, dtype=np.float64)[ok]
        self.columns(entity, t, length, rr.Scalars.columns(scalars=v[ok]))

    def images(self, entity: str, time_s: Any, length_m: Any, jpegs: Sequence[bytes]) -> None:
        """JPEG frames as EncodedImage rows, the bytes as recorded."""
        if not jpegs:
            return
        cols = self.rr.EncodedImage.columns(
            blob=list(jpegs), media_type=["image/jpeg"] * len(jpegs)
        )
        self.columns(entity, time_s, length_m, cols)

    def strips3d(
        self,
        entity: str,
        time_s: Any,
        length_m: Any,
        strips: Sequence[np.ndarray],
        *,
        color: tuple[int, ...],
        radius_m: float,
        label: str | None = None,
    ) -> None:
        """One 3-D polyline per row: `strips[i]` is (n_i, 3)."""
        if not strips:
            return
        rr = self.rr
        labels = {"labels": [label], "show_labels": True} if label else {}
        self.style(entity, rr.LineStrips3D.from_fields(colors=[color], radii=radius_m, **labels))
        cols = rr.LineStrips3D.columns(strips=list(strips)).partition([1] * len(strips))
        self.columns(entity, time_s, length_m, cols)

    def strips2d(
        self,
        entity: str,
        time_s: Any,
        length_m: Any,
        strips_per_row: Sequence[Sequence[np.ndarray]],
        *,
        color: tuple[int, ...],
        radius_px: float = 1.0,
        draw_order: float = 50.0,
        label: str | None = None,
    ) -> None:
        """Several 2-D polylines per row (a tracked centreline broken at gaps)."""
        if not strips_per_row:
            return
        rr = self.rr
        labels = {"labels": [label], "show_labels": True} if label else {}
        self.style(
            entity,
            rr.LineStrips2D.from_fields(
                colors=[color], radii=radius_px, draw_order=draw_order, **labels
            ),
        )
        flat = [s for row in strips_per_row for s in row]
        counts = [len(row) for row in strips_per_row]
        cols = rr.LineStrips2D.columns(strips=flat).partition(counts)
        self.columns(entity, time_s, length_m, cols)

    def points3d(
        self,
        entity: str,
        time_s: Any,
        length_m: Any,
        points: Sequence[np.ndarray],
        *,
        color: tuple[int, ...],
        radius_m: float,
    ) -> None:
        """A varying set of 3-D points per row: `points[i]` is (n_i, 3)."""
        if not points:
            return
        rr = self.rr
        self.style(entity, rr.Points3D.from_fields(colors=[color], radii=radius_m))
        flat = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in points])
        cols = rr.Points3D.columns(positions=flat).partition([len(p) for p in points])
        self.columns(entity, time_s, length_m, cols)

    def text_log(
        self,
        entity: str,
        time_s: Any,
        length_m: Any,
        texts: Sequence[str],
        levels: Sequence[str] | None = None,
    ) -> None:
        if not texts:
            return
        lv = list(levels) if levels is not None else ["INFO"] * len(texts)
        cols = self.rr.TextLog.columns(text=list(texts), level=lv)
        self.columns(entity, time_s, length_m, cols)

    def markdown(self, entity: str, text: str) -> None:
        rr = self.rr
        self.stream.log(
            entity, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True
        )

    def pipe(self, entity: str, length_m: float, inner_diameter_m: float) -> None:
        """The pipe as a transparent cylinder along +x from the injector, rings on it
        every `PIPE_RING_M` (depth cues in perspective), and the injector's face as a
        dark disc at x = 0 (where the rod enters)."""
        rr = self.rr
        r = inner_diameter_m / 2
        phi = np.linspace(0.0, 2 * math.pi, 49)
        rings = [
            np.stack([np.full_like(phi, x), r * np.cos(phi), r * np.sin(phi)], axis=1)
            for x in np.arange(PIPE_RING_M, length_m + 1e-9, PIPE_RING_M)
        ]
        self.stream.log(
            f"{entity}/rings",
            rr.LineStrips3D(rings, colors=[PIPE_RING_RGBA], radii=rr.Radius.ui_points(1.0)),
            static=True,
        )
        self.stream.log(
            entity,
            rr.Cylinders3D(
                lengths=[length_m],
                radii=[inner_diameter_m / 2],
                centers=[(length_m / 2, 0.0, 0.0)],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 1, 0), degrees=90.0)],
                colors=[PIPE_RGBA],
                fill_mode="TransparentFillMajorWireframe",
            ),
            static=True,
        )
        self.stream.log(
            f"{entity}/injector",
            rr.Cylinders3D(
                lengths=[2e-3],
                radii=[1.2 * inner_diameter_m / 2],
                centers=[(-1e-3, 0.0, 0.0)],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 1, 0), degrees=90.0)],
                colors=[INJECTOR_RGBA],
                fill_mode="Solid",
            ),
            static=True,
        )

    def close(self) -> Path:
        """Finish the .rrd and publish it under its final name."""
        from sim.recording.files import publish

        self.stream.flush()
        self.stream.disconnect()
        if self in _UNFINISHED:
            _UNFINISHED.remove(self)
        publish(self.part, self.path)
        return self.path

    def discard(self) -> None:
        """Drop an unfinished .rrd (the work failed or was interrupted)."""
        from sim.recording.files import discard

        with contextlib.suppress(Exception):
            self.stream.disconnect()
        if self in _UNFINISHED:
            _UNFINISHED.remove(self)
        discard(self.part)


_UNFINISHED: list[Rerun] = []
"""Rerun outputs opened and not yet closed (removed if their command fails)."""


def discards_unfinished(fn: F) -> F:
    """Decorate a function that writes an .rrd: if it fails (or is interrupted),
    the .rrd it was writing is removed, so no partial output is left behind."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        n = len(_UNFINISHED)
        try:
            return fn(*args, **kwargs)
        except BaseException:
            for log in _UNFINISHED[n:]:
                log.discard()
            raise

    return wrapper  # type: ignore[return-value]


def rrd_output(
    rrd_path: str | os.PathLike[str] | None, default: Path, inputs: Sequence[Any]
) -> Path:
    """The .rrd to write, checked before any work: a given path must be a new .rrd
    (not an input, not a directory, in a writable folder); the default name is
    numbered (NAME-1.rrd, ...) when taken."""
    from sim.recording.files import check_output, free_name

    paths = [p for p in inputs if isinstance(p, str | os.PathLike)]
    if rrd_path is not None:
        return check_output(rrd_path, (".rrd",), inputs=paths)
    return check_output(free_name(default), (".rrd",), inputs=paths)


def _take(column: Any, rows: np.ndarray) -> Any:
    """Rows of one partitioned component column (what `Archetype.columns` yields)."""
    import pyarrow as pa

    return _Column(column, column.as_arrow_array().take(pa.array(rows)))


class _Column:
    """A component column cut to some rows (its descriptor kept)."""

    def __init__(self, source: Any, array: Any) -> None:
        self._source = source
        self._array = array

    def component_descriptor(self) -> Any:
        return self._source.component_descriptor()

    def as_arrow_array(self) -> Any:
        return self._array


def whole_run_axis() -> Any:
    """A plot's x axis showing the whole recording, whatever the time cursor (the
    default on a sequence timeline is a window around the cursor: facts file)."""
    import rerun as rr
    import rerun.blueprint as rrb

    inf = rr.TimeRangeBoundary.infinite()
    return rrb.TimeAxis(view_range=rr.TimeRange(start=inf, end=inf))


def pipe_eye(reach_m: float, inner_diameter_m: float) -> Any:
    """The 3-D view's eye: from behind and above the injector, looking down the pipe
    at the first `reach_m` of it, so that a rod of a few mm in a pipe of a metre reads
    as a rod in a pipe (seen from afar at true scale it is a hairline)."""
    import rerun.blueprint as rrb

    r = inner_diameter_m / 2
    reach = max(reach_m, 20 * r)
    return rrb.EyeControls3D(
        kind="Orbital",
        position=(-0.08 * reach, -13.0 * r, 8.5 * r),
        look_target=(0.22 * reach, 0.0, -2.5 * r),
        eye_up=(0.0, 0.0, 1.0),
    )


def quiet_panels() -> list[Any]:
    """The viewer's side panels folded away so that the views get the window; the
    time panel stays as its one-line bar (play, scrub)."""
    import rerun.blueprint as rrb

    return [rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed")]


def rod_points(centreline_m: np.ndarray) -> np.ndarray:
    """(n, 3) nodes of a (3, k) centreline inside the pipe (x > 0) plus the last one
    upstream, so the drawn rod starts at the injector."""
    c = np.asarray(centreline_m, dtype=np.float64)
    inside = np.flatnonzero(c[0] > 0)
    if inside.size == 0:
        return np.empty((0, 3))
    first = max(int(inside[0]) - 1, 0)
    return np.ascontiguousarray(c[:, first : int(inside[-1]) + 1].T)


def metadata_markdown(name: str, record: dict[str, str], limit: int = 300) -> str:
    """A metadata record as a markdown table (long values shortened; the case's TOML
    as a code block)."""
    lines = [f"### {name}", "", "| key | value |", "|---|---|"]
    for key in sorted(record):
        if key == "toml":
            continue
        value = record[key].replace("|", "\\|").replace("\n", " ")
        if len(value) > limit:
            value = value[:limit] + " ..."
        lines.append(f"| {key} | {value} |")
    if "toml" in record:
        lines += ["", "```toml", record["toml"].rstrip(), "```"]
    return "\n".join(lines)


def replay_blueprint(
    reach_m: float = 0.3,
    inner_diameter_m: float = 0.012,
    shapes: bool = True,
    top_camera: bool = False,
) -> Any:
    """Camera over the 3-D rod (where the recording has rod shapes) on the left; force,
    raw counts, injector positions and speed (each a plot of its own: one unit per
    axis) over the logs on the right."""
    import rerun.blueprint as rrb

    def plot(name: str, origin: str) -> Any:
        return rrb.TimeSeriesView(name=name, origin=origin, axis_x=whole_run_axis(),
                                  plot_legend=rrb.PlotLegend(corner="LeftTop"))  # fmt: skip

    left: list[Any] = [rrb.Spatial2DView(name="camera", origin="/camera")]
    if top_camera:
        left.append(rrb.Spatial2DView(name="top camera", origin="/camera_top"))
    if shapes:
        left.append(rrb.Spatial3DView(name="rod in the pipe (near the injector)",
                                      origin="/world",
                                      eye_controls=pipe_eye(reach_m, inner_diameter_m)))  # fmt: skip
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*left),
            rrb.Vertical(
                plot("load cell: P (N) against time (s)", "/loadcell/force_n"),
                plot("load cell: raw ADC counts against time (s)", "/loadcell/counts"),
                plot("injector positions (m) against time (s)", "/injector/position"),
                plot("commanded speed (m/s) against time (s)", "/injector/speed"),
                rrb.Tabs(
                    rrb.TextLogView(name="events", origin="/events"),
                    rrb.TextLogView(name="injector state", origin="/injector/state"),
                    rrb.TextDocumentView(name="metadata", origin="/metadata"),
                ),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIME, state="collapsed", play_state="following"),
        *quiet_panels(),
    )


def replay_blueprint_for(reader: RecordingReader, snaps: list[Any] | None = None) -> Any:
    """`replay_blueprint` framed on this recording's pipe and rod shapes."""
    d_pipe = _number(reader.metadata.get("case", {}), "pipe.inner_diameter_m")
    shapes = list(reader.rods()) if snaps is None else snaps
    reach = max((float(np.max(s.centreline_m[0])) for s in shapes), default=0.3)
    d = d_pipe if math.isfinite(d_pipe) else 0.012
    top = bool(reader.message_count("top_frames"))
    return replay_blueprint(min(reach, 0.6), d, shapes=bool(shapes), top_camera=top)


@discards_unfinished
def replay(
    recording: str | os.PathLike[str],
    rrd_path: str | os.PathLike[str] | None = None,
    *,
    spawn: bool = False,
    progress: bool = False,
) -> Path:
    """Write every channel of `recording` to an .rrd (default: beside it, .rrd suffix)."""
    src = Path(recording)
    out = rrd_output(rrd_path, src.with_suffix(".rrd"), [src])
    with RecordingReader(src) as reader:
        reader.verify()  # the data section's CRC: never replay a damaged file silently
        case_record = reader.metadata.get("case", {})
        snaps = list(reader.rods())
        log = Rerun(out, "lockup-replay", replay_blueprint_for(reader, snaps))
        t0 = reader.start_ns

        def at(t_ns: Any) -> tuple[np.ndarray, np.ndarray]:
            t = np.asarray(t_ns, dtype=np.int64)
            return (t - t0) * 1e-9, reader.injected_length_at(t)

        _replay_force(log, reader, at)
        _replay_injector(log, reader, at)
        _replay_frames(log, reader, at, progress)
        if reader.message_count("top_frames"):  # a two-camera rig's top camera
            _replay_frames(log, reader, at, progress, "top_frames", "/camera_top/image")
        _replay_rods(log, snaps, case_record, at)
        events = reader.events()
        if events:
            ts, ls = at([e.t_ns for e in events])
            texts = [f"[run {e.run}] {event_text(e.kind, e.text, e.value)}" for e in events]
            log.text_log("/events", ts, ls, texts, [event_level(e.kind) for e in events])
        for name, record in reader.metadata.items():
            log.markdown(f"/metadata/{name}", metadata_markdown(name, record))
        path = log.close()
    if spawn:
        open_viewer(path)
    return path


At = Callable[[Any], tuple[np.ndarray, np.ndarray]]
"""Recording time (ns) -> (seconds on the "time" timeline, injected length m)."""


def _replay_force(log: Rerun, reader: RecordingReader, at: At) -> None:
    """The load cell at 1 kHz: P in newtons and the raw counts, on separate plots."""
    force = reader.force()
    ts, ls = at(force.t_ns)
    log.scalars("/loadcell/force_n", ts, ls, force.force_n, name="P (N)", color=EXPERIMENT_RGBA)
    log.scalars("/loadcell/counts", ts, ls, force.counts.astype(np.float64),
                name="raw ADC counts", color=THEORY_RGBA)  # fmt: skip


def _replay_injector(log: Rerun, reader: RecordingReader, at: At) -> None:
    """Positions (m) on one plot, the commanded speed (m/s) on another, the state log."""
    inj = reader.injector()
    if not len(inj):
        return
    ts, ls = at(inj.t_ns)
    for key, color in (("slave_position_m", SIMULATION_RGBA), ("master_position_m", THEORY_RGBA),
                       ("injected_length_m", EXPERIMENT_RGBA)):  # fmt: skip
        log.scalars(f"/injector/position/{key}", ts, ls, getattr(inj, key), name=key, color=color)
    log.scalars("/injector/speed/commanded_speed_m_s", ts, ls, inj.commanded_speed_m_s,
                name="commanded_speed_m_s", color=EXPERIMENT_RGBA)  # fmt: skip
    change = np.ones(len(inj), dtype=bool)
    change[1:] = inj.state[1:] != inj.state[:-1]
    log.text_log("/injector/state", ts[change], ls[change], list(inj.state[change]))


def _replay_frames(
    log: Rerun,
    reader: RecordingReader,
    at: At,
    progress: bool,
    channel: str = "frames",
    entity: str = "/camera/image",
) -> None:
    """The frames as recorded (JPEG), in batches so that memory stays bounded."""
    frames: Any = reader.frames(decode=False, channel=channel)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, total=reader.message_count(channel), desc=channel, unit="fr")
    batch_t: list[int] = []
    batch: list[bytes] = []
    for frame in frames:
        batch_t.append(frame.t_ns)
        batch.append(frame.jpeg)
        if len(batch) >= 256:
            log.images(entity, *at(batch_t), batch)
            batch_t, batch = [], []
    log.images(entity, *at(batch_t), batch)


def _replay_rods(log: Rerun, snaps: list[Any], case_record: dict[str, str], at: At) -> None:
    """The rod shapes in the pipe, and the injected nodes touching the wall."""
    if not snaps:
        return
    d_pipe = _number(case_record, "pipe.inner_diameter_m")
    d_rod = _number(case_record, "rod.diameter_m")
    if math.isfinite(d_pipe):
        pipe_len = _number(case_record, "pipe.length_m")
        reach = max(float(np.max(s.centreline_m[0])) for s in snaps)
        log.pipe("/world/pipe", pipe_len if math.isfinite(pipe_len) else reach, d_pipe)
    radius = d_rod / 2 if math.isfinite(d_rod) else 1e-3
    ts, _ = at([s.t_ns for s in snaps])
    ls = np.array([s.injected_length_m for s in snaps])
    log_rod_shapes(log, "/world/rod", ts, ls, snaps, SIMULATION_RGBA, radius)


def log_rod_shapes(
    log: Rerun,
    entity: str,
    ts: np.ndarray,
    ls: np.ndarray,
    snaps: Sequence[Any],
    color: tuple[int, int, int, int],
    radius_m: float,
) -> None:
    """Recorded rod shapes in 3-D at their times, and the wall contact of the injected part
    (`entity`/contact)."""
    log.strips3d(entity, ts, ls, [rod_points(s.centreline_m) for s in snaps],
                 color=color, radius_m=radius_m)  # fmt: skip
    log.points3d(entity + "/contact", ts, ls,
                 [injected_contacts(s.centreline_m, s.contact) for s in snaps],
                 color=CONTACT_RGBA, radius_m=0.6 * radius_m)  # fmt: skip


def _number(record: dict[str, str], key: str) -> float:
    try:
        return float(record.get(key, "nan"))
    except ValueError:
        return math.nan


def injected_contacts(centreline_m: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """(n, 3) nodes touching the wall among those inside the pipe (x > 0): the rod
    still upstream of the injector is allocated too (facts file) and must not be drawn."""
    c = np.asarray(centreline_m, dtype=np.float64)
    keep = np.asarray(contact, dtype=bool) & (c[0] > 0)
    return np.ascontiguousarray(c[:, keep].T)


EVENT_VALUES: dict[str, tuple[str, str, str]] = {
    "lockup": ("l_l", "m", "{:.4f}"),
    "helical_initiation": ("l_h", "m", "{:.4f}"),
    "tare_done": ("tare", "N", "{:.4f}"),
    "inject_start": ("speed", "m/s", "{:g}"),
    "withdraw_start": ("speed", "m/s", "{:g}"),
    "run_end": ("injected", "m", "{:.4f}"),
}
"""What an event's value means, by kind (sim/recording's Event): symbol, unit, format."""


def event_text(kind: str, text: str, value: float) -> str:
    """One line per event: its kind, its text, its value with symbol and unit."""
    out = kind.replace("_", " ")
    if text:
        out += f" ({text})"
    if math.isfinite(value):
        symbol, unit, fmt = EVENT_VALUES.get(kind, ("value", "", "{:.6g}"))
        out += f": {symbol} = {fmt.format(value)}{' ' + unit if unit else ''}"
    return out


def event_level(kind: str) -> str:
    return "WARN" if kind in ("safety_stop", "lockup") else "INFO"
