"""`lockup replay RECORDING`: every channel of any recording (simulated or real) in rerun.

    replay("run.mcap", "run.rrd")      # -> Path of the .rrd; `rerun run.rrd` opens it

Entities (all on two timelines: "time", a duration from the recording's first
message, and "injected_um", the injected length in micrometres, a sequence):

    /camera/image                EncodedImage, the JPEG bytes as recorded (no re-encode)
    /loadcell/force_n            Scalars, 1 kHz (sent as columns)
    /loadcell/counts             Scalars, raw ADC counts
    /injector/{commanded_speed_m_s, slave_position_m, master_position_m,
               injected_length_m}  Scalars
    /injector/state              TextLog, one row per change of the controller state
    /world/pipe                  Cylinders3D, the pipe, transparent
    /world/rod                   LineStrips3D, the rod shapes (nodes inside the pipe)
    /world/rod/contact           Points3D, the nodes touching the wall
    /events                      TextLog, the recording's events
    /metadata/<name>             TextDocument (markdown), each metadata record

The `Rerun` helper here (columns on both timelines) is shared with
`analysis.review`.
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
LENGTH = "injected_um"
"""Sequence timeline: injected length in micrometres."""

# Colours (RGBA) used throughout the review and the replay.
EXPERIMENT_RGBA = (31, 119, 180, 255)
SIMULATION_RGBA = (214, 39, 40, 255)
THEORY_RGBA = (40, 40, 40, 255)
CONTACT_RGBA = (255, 160, 0, 255)
PIPE_RGBA = (120, 170, 220, 40)


def length_um(length_m: Any) -> np.ndarray:
    """Injected length (m) -> the "injected_um" sequence (int64 micrometres)."""
    return np.rint(np.asarray(length_m, dtype=np.float64) * 1e6).astype(np.int64)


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
    sample); `time_s` and `length_m` give each row's place on both timelines.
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

    def _indexes(self, time_s: Any, length_m: Any) -> list[Any]:
        t = np.asarray(time_s, dtype=np.float64)
        length = np.asarray(length_m, dtype=np.float64)
        if t.shape != length.shape:
            raise AnalysisError(f"rerun: {t.shape} times for {length.shape} lengths")
        return [
            self.rr.TimeColumn(TIME, duration=t),
            self.rr.TimeColumn(LENGTH, sequence=length_um(np.nan_to_num(length))),
        ]

    def columns(self, entity: str, time_s: Any, length_m: Any, columns: Any) -> None:
        """Rows of an archetype's columns at the given times and lengths."""
        if len(np.asarray(time_s)) == 0:
            return
        self.stream.send_columns(entity, indexes=self._indexes(time_s, length_m), columns=columns)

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
    ) -> None:
        """A scalar series (finite values only), with its style logged once (static)."""
        rr = self.rr
        v = np.asarray(values, dtype=np.float64)
        ok = np.isfinite(v)
        style: dict[str, Any] = {}
        if name is not None:
            style["names"] = name
        if color is not None:
            style["colors"] = [color]
        if points:
            self.stream.log(entity, rr.SeriesPoints(marker_sizes=6.0, **style), static=True)
        elif style:
            self.stream.log(entity, rr.SeriesLines(**style), static=True)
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
    ) -> None:
        """One 3-D polyline per row: `strips[i]` is (n_i, 3)."""
        if not strips:
            return
        rr = self.rr
        self.stream.log(entity, rr.LineStrips3D.from_fields(colors=[color], radii=radius_m),
                        static=True)  # fmt: skip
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
    ) -> None:
        """Several 2-D polylines per row (a tracked centreline broken at gaps)."""
        if not strips_per_row:
            return
        rr = self.rr
        self.stream.log(entity, rr.LineStrips2D.from_fields(colors=[color], radii=1.0),
                        static=True)  # fmt: skip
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
        self.stream.log(entity, rr.Points3D.from_fields(colors=[color], radii=radius_m),
                        static=True)  # fmt: skip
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
        """The pipe as a transparent cylinder along +x from the injector."""
        rr = self.rr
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


def replay_blueprint() -> Any:
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="camera", origin="/camera"),
                rrb.Spatial3DView(name="rod in pipe", origin="/world"),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="load cell", origin="/loadcell"),
                rrb.TimeSeriesView(name="injector", origin="/injector"),
                rrb.Tabs(
                    rrb.TextLogView(name="events", origin="/events"),
                    rrb.TextLogView(name="injector state", origin="/injector/state"),
                    rrb.TextDocumentView(name="metadata", origin="/metadata"),
                ),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIME),
    )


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
        log = Rerun(out, "lockup-replay", replay_blueprint())
        t0 = reader.start_ns
        inj = reader.injector()

        def at(t_ns: Any) -> tuple[np.ndarray, np.ndarray]:
            t = np.asarray(t_ns, dtype=np.int64)
            return (t - t0) * 1e-9, np.nan_to_num(reader.injected_length_at(t))

        # Force, 1 kHz, in columns.
        force = reader.force()
        ts, ls = at(force.t_ns)
        log.scalars("/loadcell/force_n", ts, ls, force.force_n, name="P (N)",
                    color=EXPERIMENT_RGBA)  # fmt: skip
        log.scalars("/loadcell/counts", ts, ls, force.counts.astype(np.float64), name="counts")

        # Injector.
        if len(inj):
            ts, ls = at(inj.t_ns)
            for key in ("commanded_speed_m_s", "slave_position_m", "master_position_m",
                        "injected_length_m"):  # fmt: skip
                log.scalars(f"/injector/{key}", ts, ls, getattr(inj, key), name=key)
            change = np.ones(len(inj), dtype=bool)
            change[1:] = inj.state[1:] != inj.state[:-1]
            log.text_log("/injector/state", ts[change], ls[change], list(inj.state[change]))

        # Frames, as recorded (JPEG), in batches so that memory stays bounded.
        frames: Any = reader.frames(decode=False)
        if progress:
            from tqdm import tqdm

            frames = tqdm(frames, total=reader.message_count("frames"), desc="frames", unit="fr")
        batch_t: list[int] = []
        batch: list[bytes] = []
        for frame in frames:
            batch_t.append(frame.t_ns)
            batch.append(frame.jpeg)
            if len(batch) >= 256:
                log.images("/camera/image", *at(batch_t), batch)
                batch_t, batch = [], []
        log.images("/camera/image", *at(batch_t), batch)

        # Rod shapes.
        snaps = list(reader.rods())
        if snaps:
            case_record = reader.metadata.get("case", {})
            d_pipe = float(case_record.get("pipe.inner_diameter_m", "nan"))
            d_rod = float(case_record.get("rod.diameter_m", "nan"))
            if math.isfinite(d_pipe):
                pipe_len = float(case_record.get("pipe.length_m", "nan"))
                reach = max(float(np.max(s.centreline_m[0])) for s in snaps)
                log.pipe("/world/pipe", pipe_len if math.isfinite(pipe_len) else reach, d_pipe)
            radius = d_rod / 2 if math.isfinite(d_rod) else 1e-3
            ts, _ = at([s.t_ns for s in snaps])
            ls = np.array([s.injected_length_m for s in snaps])
            log.strips3d("/world/rod", ts, ls, [rod_points(s.centreline_m) for s in snaps],
                         color=SIMULATION_RGBA, radius_m=radius)  # fmt: skip
            touching = [np.ascontiguousarray(s.centreline_m[:, s.contact].T) for s in snaps]
            log.points3d("/world/rod/contact", ts, ls, touching, color=CONTACT_RGBA,
                         radius_m=0.6 * radius)  # fmt: skip

        # Events and metadata.
        events = reader.events()
        if events:
            ts, ls = at([e.t_ns for e in events])
            texts = [_event_text(e.kind, e.text, e.value, e.run) for e in events]
            levels = ["WARN" if e.kind in ("safety_stop", "lockup") else "INFO" for e in events]
            log.text_log("/events", ts, ls, texts, levels)
        for name, record in reader.metadata.items():
            log.markdown(f"/metadata/{name}", metadata_markdown(name, record))
        path = log.close()
    if spawn:
        open_viewer(path)
    return path


def _event_text(kind: str, text: str, value: float, run: int) -> str:
    out = f"[run {run}] {kind}"
    if text:
        out += f": {text}"
    if math.isfinite(value):
        out += f" (value {value:.6g})"
    return out
