"""Events from the engine's outputs: P_h window, tip stop, self-contact test.

Helical initiation itself is detected inside the kernel (the first step at
which a free node rises above ``numerics.top_height_fraction * dr``); these
functions turn the 1 kHz arrays and snapshots into the paper's quantities.
"""

from __future__ import annotations

import math

import numpy as np

from sim.engine.kernels import min_self_distance

P_H_HALF_WINDOW_M = 0.02
"""P_h is the mean force over |l - l_h| < 2 cm (section 5.2)."""

TIP_STOP_WINDOW_M = 0.03
TIP_STOP_FRACTION = 0.05
"""Tip stop: the tip advanced less than 5 % of the last 3 cm injected."""


def force_window(
    length_m: np.ndarray, force_n: np.ndarray, centre_m: float, half_m: float = P_H_HALF_WINDOW_M
) -> tuple[float | None, float | None, float]:
    """Mean and standard deviation of the force over |l - centre| < half, and the
    fraction of the window the data cover (1.0 when the run went past it)."""
    sel = np.abs(length_m - centre_m) < half_m
    if not sel.any():
        return None, None, 0.0
    covered = (
        min(float(length_m[sel].max()), centre_m + half_m)
        - max(float(length_m[sel].min()), centre_m - half_m)
    ) / (2 * half_m)
    return float(force_n[sel].mean()), float(force_n[sel].std()), min(1.0, covered)


def tip_stop_length(
    length_m: np.ndarray,
    tip_x_m: np.ndarray,
    after_m: float,
    window_m: float = TIP_STOP_WINDOW_M,
    fraction: float = TIP_STOP_FRACTION,
) -> float | None:
    """The first injected length l > `after_m` at which the tip advanced less
    than `fraction` * `window_m` while the last `window_m` were injected; the
    start of that window is returned (the moment the tip stopped)."""
    if length_m.size < 2:
        return None
    start = np.searchsorted(length_m, length_m - window_m)
    ok = (length_m - window_m >= length_m[0]) & (length_m - window_m > after_m)
    adv = tip_x_m - tip_x_m[start]
    hit = np.nonzero(ok & (adv < fraction * window_m))[0]
    if hit.size == 0:
        return None
    return float(length_m[hit[0]] - window_m)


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
