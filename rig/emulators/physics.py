"""What the emulators emulate: the force on the load cell and the camera's picture.

The rig never sees these: the DAQ emulator turns `force_n` into ADC counts, the
camera emulator hands `frame` to the driver side. The virtual-rig issue plugs
the simulator in here; `TheoryPhysics` is the closed-form stand-in (Eqs. 6-9).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sim import theory
from sim.model import Case


class ForcePhysics(Protocol):
    def force_n(self, t_ns: int, injected_length_m: float) -> float:
        """Injection force P (compressive > 0) at rig time t with the injected length."""
        ...


class FramePhysics(Protocol):
    def frame(self, t_ns: int, injected_length_m: float) -> np.ndarray | None:
        """The camera's picture (uint8, H x W or H x W x 3), or None for a blank frame."""
        ...


@dataclass
class FunctionPhysics:
    """Physics from a plain function of (t_ns, injected length), for tests."""

    fn: Callable[[int, float], float]

    def force_n(self, t_ns: int, injected_length_m: float) -> float:
        return self.fn(t_ns, injected_length_m)

    def frame(self, t_ns: int, injected_length_m: float) -> np.ndarray | None:
        return None


class TheoryPhysics:
    """The paper's closed form: P = mu w l (Eq. 6) to l_h, then Eq. 8 to lock-up (Eq. 9).

    Past `lockup_fraction` of the diverging force the rod is locked: the rod
    between the injector and the lock-up point is then compressed elastically,
    P rising by `locked_stiffness_n_m` per metre injected (about EA / l_l).
    """

    def __init__(self, case: Case, locked_stiffness_n_m: float | None = None) -> None:
        rod = case.rod
        self.EI, self.w, self.dr, self.mu = (
            rod.bending_stiffness,
            rod.weight_per_length,
            case.dr_m,
            case.friction.mu,
        )
        self.l_l = theory.lockup_length(self.EI, self.w, self.dr, self.mu)
        self.l_lock = self.l_l * 0.98
        self.p_lock = theory.force_after_helix(self.l_lock, self.EI, self.w, self.dr, self.mu)
        ea = rod.youngs_modulus_pa * rod.area_m2
        self.k_locked = locked_stiffness_n_m or ea / self.l_l

    def force_n(self, t_ns: int, injected_length_m: float) -> float:
        length = max(0.0, injected_length_m)
        if length < self.l_lock:
            p = theory.force_after_helix(length, self.EI, self.w, self.dr, self.mu)
            return p if math.isfinite(p) else self.p_lock
        return self.p_lock + self.k_locked * (length - self.l_lock)

    def frame(self, t_ns: int, injected_length_m: float) -> np.ndarray | None:
        return None
