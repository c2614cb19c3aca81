"""Run-time symptoms of a time step that is too large, so that a wrong answer
cannot come out silently.

An explicit step near its stability bound does not always blow up: in this
engine the mode that goes first is the cross-sections' rotation about their
bending axes, driven by the wall's friction moment (r x J on an element whose
rotary inertia is small), and it saturates instead of diverging. The run goes
on, the rod rattles on the wall, friction transmits less and l_h, l_l come out
too long (D = 12 mm: l_h 1.18 m instead of 0.85 m at 0.76 of the stated
limit; README, "Validation"). `StepMonitor.check`, called between the
kernel's calls, stops such a run with a SimulationError saying what to change:

* energy: the kinetic energy of the elements' rotation about d1, d2 against
  the injection's kinetic-energy scale M v^2 (M the mass inside the pipe, v the
  injection speed), median over the last `WINDOW_CHECKS` checks (about half a
  second). Physical bending rotation rates are of order v / lambda, which
  keeps the ratio near (r / lambda)^2 ~ 1e-4; converged runs were measured up
  to 0.38 (D = 6.6 mm, where the friction moment rattles the sections), so
  only a ratio above `ROTATION_ENERGY_RATIO_LIMIT` = 1 is treated as a gross
  instability. The subtler drift just above the true bound does not show in it
  reliably: that is why `stability.TRUE_FRACTION` refuses such steps up front;
* penetration: a node deeper in the wall than `PENETRATION_LIMIT` clearances
  (the penalty law of Eq. 20 sinks the rod by phi dr under its own weight);
* strain rate: the largest change of any element's stretch between two
  checks, per second, above `STRAIN_RATE_LIMIT_1_S` = 200/s (measured in
  converged runs: 0.5/s at D = 21.7 mm, 1.3/s at 12 mm, 10/s at 6.6 mm).

Measured at 0.99 of the stated limit (D = 12 mm) the rotation ratio reaches
1.08 and the run is stopped; the default step gives 0.031 (D = 12 mm).

The kernel itself still stops a blow-up (a non-finite state, a strain beyond
numerics.max_strain).
"""

from __future__ import annotations

import collections
import math

import numpy as np

from sim.errors import SimulationError
from sim.model import Case

WINDOW_CHECKS = 30
ROTATION_ENERGY_RATIO_LIMIT = 1.0
PENETRATION_LIMIT = 1.0
STRAIN_RATE_LIMIT_1_S = 200.0
WARM_UP_S = 0.05
"""No judgement in the first instants (the rod starts at rest on its line)."""
ROTATION_WARM_UP_M = 0.15
"""No verdict on the rotation energy before this much rod is in the pipe. A short
rod with a natural curvature (uniform, or the random imperfection) on the pinned
injector's free pivot, released from straight, rattles while it is a few
elements long: at D = 12 mm, 5.6 1/m rms (seed 0) the ratio reaches 13 at
l = 0.045 m and falls to 0.25 by 0.075 m and 0.01-0.03 from 0.1 m on; uniform
4 1/m: 1.9 (median of the first 0.6 s), 3.6 at dt_safety 0.1 (so not the step),
0.27 with the curvature in the vertical plane; the clamp holds it (0.01-0.1). A
ratio over the first 6 cm (M v^2 of 6e-6 J) stopped those runs at l = 0.063 m.
The penetration and strain-rate checks judge from WARM_UP_S on."""


class StepMonitor:
    """Watches a running injection (`Stepper`) for the symptoms of an unstable step."""

    def __init__(self, case: Case, stepper: object) -> None:
        self.case = case
        self.stepper = stepper
        self._ratios: collections.deque[float] = collections.deque(maxlen=WINDOW_CHECKS)
        self._stretch: np.ndarray | None = None
        self._t_prev = 0.0
        self.max_ratio = 0.0
        self.max_strain_rate = 0.0

    def metadata(self) -> dict[str, float]:
        """The largest values seen, for the run's metadata."""
        return {
            "max_rotation_energy_ratio": self.max_ratio,
            "max_strain_rate_1_s": self.max_strain_rate,
        }

    def _advice(self) -> str:
        num = self.case.numerics
        return (
            f"lower numerics.dt_safety (now {num.dt_safety:g}) or numerics.dt_s, or raise "
            "numerics.rotary_inertia_scale"
        )

    def check(self, length_m: float) -> None:
        """Raise SimulationError when the state shows an unstable step."""
        s = self.stepper
        t = float(s.t_s)  # type: ignore[attr-defined]
        i0 = int(s.i0)  # type: ignore[attr-defined]
        props, state = s.props, s.state  # type: ignore[attr-defined]
        pen = float(s.counters.max_pen[0])  # type: ignore[attr-defined]
        where = f"at t = {t:.4f} s (injected length {length_m:.3f} m)"
        if pen > PENETRATION_LIMIT:
            raise SimulationError(
                f"unstable time step {where}: a node sank {pen:.3g} clearances into the wall "
                f"(allowed {PENETRATION_LIMIT:g}); " + self._advice()
            )
        om = state.om[:2, i0:]
        rot = float(np.sum(props.inertia[:2, i0:] * om * om))
        speed = self.case.injection.speed_m_s
        inertial = float(np.sum(props.mass[i0:])) * self.case.numerics.mass_scale  # M
        scale = inertial * speed * speed
        x = state.x[:, i0:]
        stretch = np.sqrt(np.sum(np.diff(x, axis=1) ** 2, axis=0)) / props.l0[i0:]
        if t < WARM_UP_S:
            self._stretch, self._t_prev = stretch, t
            return
        if scale > 0 and length_m >= ROTATION_WARM_UP_M:
            self._ratios.append(rot / scale)
        if len(self._ratios) == WINDOW_CHECKS:
            ratio = float(np.median(self._ratios))
            self.max_ratio = max(self.max_ratio, ratio)
            if ratio > ROTATION_ENERGY_RATIO_LIMIT:
                raise SimulationError(
                    f"unstable time step {where}: the cross-sections' spurious rotation holds "
                    f"{ratio:.2g} M v^2 of kinetic energy (allowed "
                    f"{ROTATION_ENERGY_RATIO_LIMIT:g}): the step is too close to its "
                    "stability bound and results would be wrong; " + self._advice()
                )
        if self._stretch is not None and t > self._t_prev:
            k = min(self._stretch.size, stretch.size)
            # elements are counted from the tip end: compare the common ones
            rate = float(np.max(np.abs(stretch[-k:] - self._stretch[-k:]))) / (t - self._t_prev)
            if math.isfinite(rate):
                self.max_strain_rate = max(self.max_strain_rate, rate)
            if rate > STRAIN_RATE_LIMIT_1_S:
                raise SimulationError(
                    f"unstable time step {where}: an element's stretch changes at {rate:.3g}/s "
                    f"(allowed {STRAIN_RATE_LIMIT_1_S:g}/s); " + self._advice()
                )
        self._stretch, self._t_prev = stretch, t
