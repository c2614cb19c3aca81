"""What a run will cost, estimated before anything is allocated.

`check_budget(case, dt, n_elements, max_time_s)` refuses, with one line, a run
whose arrays would not fit the memory budget or whose estimated wall time is
above the run-time budget (a step of 1e-15 s, a retardation time that forces a
tiny step, a force output at 1e12 Hz):

* memory: the force output (3 float64 per sample at numerics.force_rate_hz),
  the snapshots (x as float64, d1 as float32 and the contact flags per node at
  numerics.snapshot_rate_hz) and the rod's state and scratch arrays;
* run time: steps (max_time / dt) times the mean number of active elements
  (half the rod, as the injection proceeds at constant speed) times
  `NS_PER_ELEMENT_STEP`, measured for the engine on the development machine
  (README, "Performance": 30-33 ns per active element-step).

The budgets default to MEMORY_BUDGET_BYTES and RUN_TIME_BUDGET_S and can be
changed with the environment variables LOCKUP_MEMORY_BUDGET_GB and
LOCKUP_RUN_TIME_BUDGET_H.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from sim.errors import ConfigError
from sim.model import Case

NS_PER_ELEMENT_STEP = 33.0
"""Wall time per active element-step (the slower end measured, README)."""
MEMORY_BUDGET_BYTES = 4 * 1024**3
RUN_TIME_BUDGET_S = 6 * 3600.0
STATE_BYTES_PER_NODE = 60 * 8
"""State, properties and scratch arrays of the engine, per node (generous)."""


@dataclass(frozen=True)
class Estimate:
    """What a run of a case is expected to take."""

    memory_bytes: float
    steps: float
    element_steps: float
    wall_time_s: float

    def describe(self) -> str:
        return (
            f"{self.memory_bytes / 1024**3:.3g} GiB, {self.steps:.3g} steps, "
            f"about {_duration(self.wall_time_s)}"
        )


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    if seconds < 3 * 86400:
        return f"{seconds / 3600:.3g} h"
    return f"{seconds / 86400:.3g} days"


def estimate(case: Case, dt_s: float, n_elements: int, max_time_s: float) -> Estimate:
    """Memory and wall time of a run of `n_elements` elements for `max_time_s`."""
    num = case.numerics
    nodes = n_elements + 1
    force_samples = max_time_s * num.force_rate_hz + 4
    snapshots = max_time_s * num.snapshot_rate_hz + 2
    memory = (
        force_samples * 3 * 8
        + snapshots * nodes * (3 * 8 + 3 * 4 + 1)
        + nodes * STATE_BYTES_PER_NODE
    )
    steps = max_time_s / dt_s
    element_steps = steps * max(1.0, n_elements / 2)
    return Estimate(memory, steps, element_steps, element_steps * NS_PER_ELEMENT_STEP * 1e-9)


def budgets() -> tuple[float, float]:
    """(memory bytes, run-time seconds) allowed, from the environment or the defaults."""
    memory, run_time = float(MEMORY_BUDGET_BYTES), RUN_TIME_BUDGET_S
    try:
        if os.environ.get("LOCKUP_MEMORY_BUDGET_GB"):
            memory = float(os.environ["LOCKUP_MEMORY_BUDGET_GB"]) * 1024**3
        if os.environ.get("LOCKUP_RUN_TIME_BUDGET_H"):
            run_time = float(os.environ["LOCKUP_RUN_TIME_BUDGET_H"]) * 3600
    except ValueError:
        raise ConfigError(
            "LOCKUP_MEMORY_BUDGET_GB / LOCKUP_RUN_TIME_BUDGET_H: must be numbers"
        ) from None
    return memory, run_time


def check_budget(case: Case, dt_s: float, n_elements: int, max_time_s: float) -> Estimate:
    """The estimate, or a one-line ConfigError when it exceeds a budget."""
    est = estimate(case, dt_s, n_elements, max_time_s)
    memory, run_time = budgets()
    if est.memory_bytes > memory:
        raise ConfigError(
            f"this run would need {est.memory_bytes / 1024**3:.3g} GiB "
            f"(numerics.force_rate_hz = {case.numerics.force_rate_hz:g}, "
            f"numerics.snapshot_rate_hz = {case.numerics.snapshot_rate_hz:.4g}, "
            f"{n_elements} elements, {max_time_s:.3g} s); allowed up to "
            f"{memory / 1024**3:.3g} GiB (LOCKUP_MEMORY_BUDGET_GB): lower the rates, "
            "numerics.max_time_s or the target length"
        )
    if est.wall_time_s > run_time:
        raise ConfigError(
            f"this run would take {_duration(est.wall_time_s)} ({est.steps:.3g} steps of "
            f"dt = {dt_s:.3g} s on up to {n_elements} elements); allowed up to "
            f"{_duration(run_time)} (LOCKUP_RUN_TIME_BUDGET_H): use a larger numerics.dt_s "
            "(or leave it unset), less numerics.material_damping_s, longer elements or a "
            "shorter target length"
        )
    return est
