"""Events from the engine's outputs: P_h window, tip stop, self-contact test.

Helical initiation itself is detected inside the kernel (the first step at
which a free node rises above ``numerics.top_height_fraction * dr``); these
functions turn the 1 kHz arrays and snapshots into the paper's quantities. The
rules shared with the rig and the analysis (P_h window, tip stop) are defined in
`sim.events` and imported here.
"""

from __future__ import annotations

import math

import numpy as np

from sim.engine.kernels import min_self_distance
from sim.events import (  # noqa: F401  (the engine's events, defined once in sim.events)
    P_H_HALF_WINDOW_M,
    TIP_STOP_FRACTION,
    TIP_STOP_WINDOW_M,
    force_window,
    tip_stop_length,
)


def self_contact_gap_elements(rod_diameter_m: float, dr_m: float, element_length_m: float) -> int:
    """Elements that must separate two segments before they count as touching:
    an arc of max(3 d, pi dr), about half a helical turn at lock-up."""
    arc = max(3 * rod_diameter_m, math.pi * dr_m)
    return max(2, math.ceil(arc / element_length_m) + 1)


def self_contact(
    x: np.ndarray, i0: int, rod_diameter_m: float, dr_m: float, element_length_m: float
) -> tuple[bool, float, int, int]:
    """Whether two distant segments of the centreline are closer than d.

    Returns (touching, distance, element a, element b)."""
    gap = self_contact_gap_elements(rod_diameter_m, dr_m, element_length_m)
    cutoff = 2.0 * element_length_m + 2.0 * rod_diameter_m
    dist, a, b = min_self_distance(x, i0, gap, cutoff)
    return bool(dist < rod_diameter_m), float(dist), int(a), int(b)


SINUSOIDAL_LATERAL_FRACTION = 0.1
"""Sinusoidal onset: a free node more than 0.1 dr to the side of the pipe's bottom."""


def sinusoidal_onset_length(
    snapshot_length_m: np.ndarray, centreline_m: np.ndarray, dr_m: float
) -> float | None:
    """First snapshot injected length at which a node inside the pipe (x > 0)
    is more than SINUSOIDAL_LATERAL_FRACTION * dr to the side."""
    inside = centreline_m[:, 0, :] > 0.0
    lateral = np.where(inside, np.abs(centreline_m[:, 1, :]), 0.0).max(axis=1)
    hit = np.nonzero(lateral > SINUSOIDAL_LATERAL_FRACTION * dr_m)[0]
    return float(snapshot_length_m[hit[0]]) if hit.size else None
