"""A simulated run written as a recording, with the channels a rig run has.

    write_simulation(result, "run.mcap")   # result: sim.engine.SimResult

- force at the engine's 1 kHz; raw counts from a nominal calibration
  (`NEWTON_PER_COUNT`, coarser only if the forces would overflow int32);
- injector state at `INJECTOR_RATE_HZ`, both injectors at the injected length,
  "Run" at the injection speed, then one "Idle" report at the end;
- rod shapes at the snapshot rate (59.94 Hz), and camera frames rendered from
  them by `sim.camera.render_frame` (JPEG), each at its snapshot's time;
- events from `result.events`; metadata "case" (+ attachment case.toml), "run"
  (source "simulation", the engine's metadata), "calibration", "camera".

Simulated time starts at t_ns = round(t_s * 1e9).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from sim.engine.result import Events, SimResult
from sim.events import length_at, time_at_length
from sim.recording import channels as ch
from sim.recording.files import Overwrite
from sim.recording.metadata import case_record, run_record, to_text
from sim.recording.writer import RecordingWriter

NEWTON_PER_COUNT = 1e-5
"""Nominal load-cell calibration of simulated runs: 10 uN per count, offset 0."""
INJECTOR_RATE_HZ = 100.0
JPEG_QUALITY = 75
_MAX_COUNTS = 2**31 - 1
_BACKLOG_LIMIT_BYTES = 64 << 20


def to_ns(t_s: Any) -> np.ndarray:
    """Seconds -> integer nanoseconds (int64), rounded."""
    return np.rint(np.asarray(t_s, dtype=np.float64) * 1e9).astype(np.int64)


def newton_per_count(force_n: np.ndarray) -> float:
    """The nominal calibration, or the next power of ten that keeps counts in int32."""
    peak = float(np.max(np.abs(force_n))) if force_n.size else 0.0
    if not math.isfinite(peak) or peak / NEWTON_PER_COUNT <= _MAX_COUNTS:
        return NEWTON_PER_COUNT
    return float(10.0 ** math.ceil(math.log10(peak / _MAX_COUNTS)))


def visible_nodes(centreline_m: np.ndarray) -> np.ndarray | None:
    """The nodes inside the pipe (x > 0), plus the last one upstream so that the
    rod starts at the injector; None when no node is inside yet."""
    inside = np.flatnonzero(centreline_m[0] > 0)
    if inside.size == 0:
        return None
    first = max(int(inside[0]) - 1, 0)
    last = int(inside[-1]) + 1
    return centreline_m[:, first:last]


def _length_to_time(result: SimResult, length_m: float) -> float:
    """The first time the injected length reached `length_m` (`sim.events.time_at_length`)."""
    return float(time_at_length(length_m, result.t_s, result.injected_length_m))


def _events(result: SimResult) -> list[tuple[int, str, str, float]]:
    ev: Events = result.events
    t0, t1 = float(result.t_s[0]), float(result.t_s[-1])
    out: list[tuple[int, str, str, float]] = [
        (int(to_ns(t0)), "run_start", result.case.name, math.nan),
        (int(to_ns(t0)), "inject_start", "", float(result.case.injection.speed_m_s)),
    ]
    if ev.l_h_m is not None:
        t_h = ev.t_h_s if ev.t_h_s is not None else _length_to_time(result, ev.l_h_m)
        text = "free part reached the pipe top"
        if ev.P_h_n is not None:
            text += f"; P_h = {ev.P_h_n:.6g} N"
            if ev.P_h_std_n is not None:
                text += f" +- {ev.P_h_std_n:.3g} N"
        out.append((int(to_ns(t_h)), "helical_initiation", text, float(ev.l_h_m)))
    if ev.l_l_tip_stop_m is not None:
        t = _length_to_time(result, ev.l_l_tip_stop_m)
        out.append((int(to_ns(t)), "lockup", "tip_stop", float(ev.l_l_tip_stop_m)))
    if ev.l_l_self_contact_m is not None:
        t = _length_to_time(result, ev.l_l_self_contact_m)
        out.append((int(to_ns(t)), "lockup", "self_contact", float(ev.l_l_self_contact_m)))
    if ev.stop_reason == "target_length":
        out.append((int(to_ns(t1)), "target_reached", "", float(result.injected_length_m[-1])))
    out.append((int(to_ns(t1)), "run_end", ev.stop_reason, float(result.injected_length_m[-1])))
    return sorted(out, key=lambda e: e[0])


def write_simulation(
    result: SimResult,
    path: str | os.PathLike[str],
    *,
    frames: bool = True,
    camera: Any = None,
    seed: int = 0,
    jpeg_quality: int = JPEG_QUALITY,
    overwrite: Overwrite = "refuse",
    progress: bool = False,
    interrupted: str | None = None,
) -> Path:
    """Write `result` as a recording at `path`; return the path written.

    interrupted: the run was cut short (why): the recording is left as
    PATH.part with an "interrupted" metadata record, never published as PATH
    (the returned path is the .part). An exception (Ctrl-C) while writing does
    the same (`RecordingWriter.__exit__`).

    camera: a `sim.camera.CameraModel` (default: `CameraModel.for_case(case)`);
    seed: of the frames' read noise.
    """
    case = result.case
    t_force = to_ns(result.t_s)
    force_n = np.asarray(result.force_n, dtype=np.float64)
    scale = newton_per_count(force_n)
    counts = np.clip(np.rint(force_n / scale), -_MAX_COUNTS, _MAX_COUNTS).astype(np.int32)
    seq = np.arange(t_force.size, dtype=np.uint32)

    t0_s, t1_s = float(result.t_s[0]), float(result.t_s[-1])
    t_inj_s = t0_s + np.arange(int(math.floor((t1_s - t0_s) * INJECTOR_RATE_HZ)) + 1) / (
        INJECTOR_RATE_HZ
    )
    if t1_s - t_inj_s[-1] > 1e-6:  # the final "Idle" report at the end of the run
        t_inj_s = np.append(t_inj_s, t1_s)
    n_inj = t_inj_s.size
    l_inj = length_at(t_inj_s, result.t_s, result.injected_length_m)
    t_inj = to_ns(t_inj_s)

    t_snap = to_ns(result.snapshot_t_s)
    render: Any = None
    cam: Any = None
    if frames:
        from sim.camera import CameraModel, encode_jpeg, render_frame

        cam = camera if camera is not None else CameraModel.for_case(case)
        rng = np.random.default_rng(seed)

        def render(i: int) -> bytes:
            nodes = visible_nodes(result.centreline_m[i])
            image = render_frame(cam, nodes, case.rod.diameter_m, rng)
            return encode_jpeg(image, jpeg_quality)

    ev = result.events
    engine = {f"engine.{k}": to_text(v) for k, v in dict(result.metadata).items()}
    metadata: dict[str, dict[str, str]] = {
        ch.METADATA_CASE: case_record(case),
        ch.METADATA_RUN: run_record(
            "simulation",
            wall_time_offset_ns=time.time_ns(),
            stop_reason=ev.stop_reason,
            l_h_m=ev.l_h_m,
            t_h_s=ev.t_h_s,
            P_h_n=ev.P_h_n,
            P_h_std_n=ev.P_h_std_n,
            l_l_self_contact_m=ev.l_l_self_contact_m,
            l_l_tip_stop_m=ev.l_l_tip_stop_m,
            frame_seed=seed,
            **engine,
        ),
        ch.METADATA_CALIBRATION: {
            "newton_per_count": repr(scale),
            "offset_counts": "0",
            "source": "nominal (simulation)",
        },
    }
    if cam is not None:
        metadata[ch.METADATA_CAMERA] = {**cam.to_metadata(), "jpeg_quality": str(jpeg_quality)}
    attachments = {ch.ATTACHMENT_CASE: case.to_toml().encode()}

    speed = float(case.injection.speed_m_s)
    events = _events(result)
    with RecordingWriter(path, metadata, attachments, overwrite) as w:
        i_force = i_inj = i_ev = 0
        steps: Any = range(t_snap.size + 1)
        if progress:
            from tqdm import tqdm

            steps = tqdm(steps, desc="recording", unit="frame")
        for i in steps:
            # Everything up to this snapshot's time (all of the rest after the last one).
            until = int(t_snap[i]) if i < t_snap.size else np.iinfo(np.int64).max
            j = int(np.searchsorted(t_force, until, side="right"))
            if j > i_force:
                w.force(t_force[i_force:j], seq[i_force:j], counts[i_force:j], force_n[i_force:j])
                i_force = j
            while i_inj < n_inj and t_inj[i_inj] <= until:
                last = i_inj == n_inj - 1
                w.injector(
                    int(t_inj[i_inj]),
                    0.0 if last else speed,
                    float(l_inj[i_inj]),
                    float(l_inj[i_inj]),
                    "Idle" if last else "Run",
                    float(l_inj[i_inj]),
                )
                i_inj += 1
            while i_ev < len(events) and events[i_ev][0] <= until:
                w.event(*events[i_ev])
                i_ev += 1
            if i == t_snap.size:
                break
            w.rod(
                int(t_snap[i]),
                result.centreline_m[i],
                result.contact[i],
                float(result.snapshot_length_m[i]),
            )
            if render is not None:
                w.frame(int(t_snap[i]), render(i), i)
            if w.backlog_bytes > _BACKLOG_LIMIT_BYTES:
                w.flush()
        if interrupted is not None:
            return w.abort(interrupted)
    return w.path
