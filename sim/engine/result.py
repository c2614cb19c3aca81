"""What a simulation returns: arrays at the force and snapshot rates, and events."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from sim.model import Case

STOP_REASONS = (
    "lockup",
    "target_length",
    "callback",
    "max_time",
    "helical_initiation",
    "interrupted",
)
"""Why the injection ended (a withdrawal after it keeps the injection's reason)."""


@dataclass(frozen=True)
class Events:
    """Events found during the run (None where not reached), SI units.

    l_h: injected length when a free part of the rod first reached the top of
    the pipe (helical initiation, section 5.1); P_h: mean injection force over
    |l - l_h| < 2 cm (section 5.2) and its standard deviation; lock-up by the
    simulation's definition (onset of self-contact in the helix) and by the
    experiment's (the tip stops advancing). l_s: onset of sinusoidal buckling,
    the first snapshot in which a free part of the rod is more than 0.1 dr to
    the side (theory: P_s / (mu w), Eqs. 1 and 6).
    """

    l_h_m: float | None
    t_h_s: float | None
    P_h_n: float | None
    P_h_std_n: float | None
    l_l_self_contact_m: float | None
    l_l_tip_stop_m: float | None
    stop_reason: str
    l_s_m: float | None = None  # sinusoidal onset: a free part climbs 10 % of dr sideways


@dataclass(frozen=True)
class SimResult:
    """A simulated injection. Shapes: (n,) at the force rate; (m, ...) per snapshot.

    centreline_m (m, 3, k) holds every node of the rod, tip last; nodes still
    upstream of the injector have x <= 0 and should be ignored by renderers.
    contact (m, k) is True where a node touches the pipe wall. director_d1
    (m, 3, k-1) is each element's first director (shows twist and rolling).
    """

    case: Case
    t_s: np.ndarray
    injected_length_m: np.ndarray
    force_n: np.ndarray
    tip_x_m: np.ndarray
    snapshot_t_s: np.ndarray
    snapshot_length_m: np.ndarray
    centreline_m: np.ndarray
    contact: np.ndarray
    events: Events
    metadata: dict[str, Any]
    director_d1: np.ndarray | None = None
    speed_m_s: np.ndarray | None = None  # (n,) injection speed (< 0: withdrawal, 0: hold)

    def save_npz(self, path: str | Path | BinaryIO) -> Path | BinaryIO:
        """Save the arrays with numpy (`np.load`): keys t_s, injected_length_m,
        force_n, tip_x_m, snapshot_t_s, snapshot_length_m, centreline_m, contact,
        director_d1 and speed_m_s (if any), and JSON strings events_json, metadata_json,
        case_toml.

        `path` may be an open binary file (`sim.recording.files.atomic_output`)."""
        arrays: dict[str, Any] = {
            "t_s": self.t_s,
            "injected_length_m": self.injected_length_m,
            "force_n": self.force_n,
            "tip_x_m": self.tip_x_m,
            "snapshot_t_s": self.snapshot_t_s,
            "snapshot_length_m": self.snapshot_length_m,
            "centreline_m": self.centreline_m,
            "contact": self.contact,
            "events_json": np.array(json.dumps(asdict(self.events))),
            "metadata_json": np.array(json.dumps(self.metadata, default=str)),
            "case_toml": np.array(self.case.to_toml()),
        }
        if self.director_d1 is not None:
            arrays["director_d1"] = self.director_d1
        if self.speed_m_s is not None:
            arrays["speed_m_s"] = self.speed_m_s
        if not isinstance(path, str | Path):
            np.savez_compressed(path, **arrays)
            return path
        from sim.recording.files import atomic_output

        with atomic_output(path) as (final, fh):  # NAME.part, published whole, no overwrite
            np.savez_compressed(fh, **arrays)
        return final
