"""`simulate(case)`: the injection of a rod into the pipe, orchestrated in Python.

The kernel runs all the steps between two snapshots (59.94 Hz by default, and
at most a frame period) in one numba call; between calls Python stores the
snapshot, confirms helical initiation (the kernel's first step with a free node
above `numerics.top_height_fraction` dr, held over 3 checks), looks for lock-up
by self-contact, reports progress, asks the stop callback and turns a blow-up
into a `SimulationError` that says when, where and what to change.

Set-up (paper sections 4.1-4.2):

* the whole rod (target length plus a few elements) is allocated, straight on
  the injector line, tip two elements inside the pipe at t = 0;
* the injector line is the pipe's bottom, z = -(dr + sink), where the rod
  rests under its own weight (the paper's frame has its origin at the bottom
  tangent), parallel to the axis, at x = 0;
* the injector condition is `numerics.injector`: "clamped" (Eq. 14, default)
  or "pinned"; it is first order for l_h and is stated in the metadata;
* the imperfection (section 4.2): every step one randomly chosen free node
  gets a lateral (y) force uniform in +-`numerics.imperfection` w l0
  sqrt(free nodes) (on average, the impulse variance of that force on every
  node every step), decaying as exp(-t / tau), from a splitmix64 stream seeded
  with `numerics.seed` (same seed and parameters, same result).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from sim.engine import kernels as K
from sim.engine.budget import check_budget
from sim.engine.events import (
    force_window,
    self_contact,
    sinusoidal_onset_length,
    tip_stop_length,
)
from sim.engine.result import Events, SimResult
from sim.engine.stability import choose_dt, contact_damping_ratio, step_limit
from sim.engine.state import RodProps, Stepper, default_params, rod_props, straight_state
from sim.engine.symptoms import StepMonitor
from sim.errors import ConfigError, SimulationError
from sim.model import FRAME_RATE_HZ, G_STANDARD, Case

Progress = bool | Callable[[float], None]
StopCallback = Callable[[float, float], bool]

START_ELEMENTS = 2
"""Elements inside the pipe at t = 0."""

SPARE_ELEMENTS = 3
"""Elements allocated beyond the target length."""

TOP_PERSIST_CHECKS = 3
"""Helical initiation counts once a free node stays at the top over this many
event checks (3 frames at 59.94 Hz), as the video onset asks 3 frames."""

TIP_STOP_GRACE_M = 0.05
"""With stop_at_lockup, a run whose tip stopped goes on this far looking for
self-contact before it ends as lock-up anyway."""


def line_contact_compliance(case: Case) -> float:
    """B of Eq. 16: the line-contact (Hertz) compliance of the rod on the wall,
    2 (1 - nu^2) / (pi E), m^2/N; the glass is taken as rigid."""
    rod = case.rod
    return 2 * (1 - rod.nu**2) / (math.pi * rod.youngs_modulus_pa)


def resting_sink_m(case: Case) -> float:
    """Penetration of a rod resting under its own weight (Eq. 20 or Eq. 16)."""
    w = case.rod.weight_per_length
    k = case.contact_stiffness_n_m2
    if case.numerics.contact_law == "line":
        b = line_contact_compliance(case)
        return b * w * (2 / 3 + math.log(case.dr_m / (b * w))) + w / k
    return w / k


def build_params(case: Case, dt: float, l_start: float) -> np.ndarray:
    """The kernel's parameter vector for an injection of `case`."""
    rod, num, fr = case.rod, case.numerics, case.friction
    p = default_params()
    p[K.P_DT] = dt
    a = case.pipe.inclination_rad
    p[K.P_GX] = -G_STANDARD * math.sin(a)
    p[K.P_GZ] = -G_STANDARD * math.cos(a)
    p[K.P_DR] = case.dr_m
    k = case.contact_stiffness_n_m2
    p[K.P_K] = k
    p[K.P_C] = 2 * contact_damping_ratio(num.restitution) * math.sqrt(k * rod.mass_per_length)
    p[K.P_LINE_B] = line_contact_compliance(case) if num.contact_law == "line" else 0.0
    p[K.P_MU_SA] = fr.mu_static_axial
    p[K.P_MU_DA] = fr.mu_dynamic_axial
    p[K.P_MU_SL] = fr.mu_static_lateral
    p[K.P_MU_DL] = fr.mu_dynamic_lateral
    p[K.P_RADIUS] = rod.radius_m
    p[K.P_V_INJ] = case.injection.speed_m_s
    p[K.P_L_START] = l_start
    p[K.P_Z_INJ] = -(case.dr_m + resting_sink_m(case))
    p[K.P_IMP_FORCE] = num.imperfection * rod.weight_per_length * num.element_length_m
    p[K.P_IMP_DECAY] = num.imperfection_decay_s
    p[K.P_TAU] = num.material_damping_s
    p[K.P_Z_TOP] = num.top_height_fraction * case.dr_m
    p[K.P_MAX_STRAIN] = num.max_strain
    p[K.P_FORCE_RATE] = num.force_rate_hz
    p[K.P_CONTACT_ON] = 1.0
    p[K.P_EL_LEN] = num.element_length_m
    return p


MAX_ELEMENTS = 200_000
MAX_SNAPSHOT_BYTES = 2 * 1024**3


def _check_size(case: Case, n: int, max_time: float) -> None:
    """Refuse runs whose arrays would not fit: too many elements or snapshots."""
    num = case.numerics
    if n > MAX_ELEMENTS:
        raise ConfigError(
            f"numerics.element_length_m = {num.element_length_m!r}: gives {n} elements for "
            f"injection.target_length_m = {case.injection.target_length_m!r}; allowed up to "
            f"{MAX_ELEMENTS} (use longer elements or a shorter target length)"
        )
    snap_bytes = max_time * num.snapshot_rate_hz * (n + 1) * 4 * 8
    if snap_bytes > MAX_SNAPSHOT_BYTES:
        raise ConfigError(
            f"numerics.snapshot_rate_hz = {num.snapshot_rate_hz!r}: snapshots of up to "
            f"{max_time:.3g} s would take {snap_bytes / 1024**3:.1f} GiB (allowed up to 2 GiB; "
            "lower the rate, numerics.max_time_s or the target length)"
        )


def _upstream_line(x: np.ndarray, i0: int, length: float, el: float, n: int, z: float) -> None:
    """Place the nodes not yet computed on the injector line (x <= 0), in place."""
    idx = np.arange(i0)
    x[0, :i0] = length - (n - idx) * el
    x[1, :i0] = 0.0
    x[2, :i0] = z


def _blow_up(case: Case, stepper: Stepper, status: int, length: float) -> SimulationError:
    e = int(stepper.ist[K.IS_BAD])
    n = stepper.props.n_elements
    el = case.numerics.element_length_m
    x = stepper.state.x
    where = (
        f"element {e} ({(n - e) * el:.3f} m from the tip, at x = {x[0, e]:.3f} m, "
        f"y = {x[1, e] * 1e3:.2f} mm, z = {x[2, e] * 1e3:.2f} mm)"
    )
    what = (
        "non-finite state"
        if status == K.NON_FINITE
        else f"strain {stepper.acc[K.A_BAD_STRAIN]:.3g} beyond numerics.max_strain = "
        f"{case.numerics.max_strain:g}"
    )
    return SimulationError(
        f"blow-up at t = {stepper.t_s:.4f} s (injected length {length:.3f} m): {what} in {where}; "
        f"lower numerics.dt_safety (now {case.numerics.dt_safety:g}) or set a smaller "
        f"numerics.dt_s, or a finer numerics.element_length_m (now {el:g} m)"
    )


def _progress_bar(progress: Progress, total_m: float) -> tuple[Callable[[float], None], Any]:
    if callable(progress):
        return progress, None
    if not progress:
        return (lambda _f: None), None
    from tqdm import tqdm

    bar = tqdm(total=round(total_m * 1000), unit="mm", desc="injecting", leave=True)

    def update(frac: float) -> None:
        bar.update(max(0, round(frac * total_m * 1000) - bar.n))

    return update, bar


def simulate(
    case: Case,
    *,
    progress: Progress = False,
    stop: StopCallback | None = None,
    stop_after_helical_m: float | None = None,
) -> SimResult:
    """Inject the rod of `case` into its pipe and return the time series and events.

    progress: True for a tqdm bar, or a callable receiving the fraction of the
    target length injected. stop(t_s, injected_length_m) -> True ends the run
    ("callback"). stop_after_helical_m: end the run that much injection after
    helical initiation ("helical_initiation"; 0.02 covers the P_h window).
    The run also ends at lock-up (if `numerics.stop_at_lockup`), at the target
    length, or at `numerics.max_time_s`.
    """
    wall0 = time.perf_counter()
    num, inj, rod = case.numerics, case.injection, case.rod
    el = num.element_length_m
    dt = choose_dt(case)
    limit = step_limit(case)
    n = math.ceil(inj.target_length_m / el) + SPARE_ELEMENTS
    l_start = START_ELEMENTS * el
    v = inj.speed_m_s
    max_time = num.max_time_s
    if max_time is None:
        max_time = 1.5 * (inj.target_length_m - l_start) / v + 0.5
    n_out = math.ceil(max_time * num.force_rate_hz) + 4
    _check_size(case, n, max_time)
    check_budget(case, dt, n, max_time)  # h11: memory and run time before allocating

    props: RodProps = rod_props(rod, n, el, num.rotary_inertia_scale)
    p = build_params(case, dt, l_start)
    z_inj = float(p[K.P_Z_INJ])
    state = straight_state(props, (l_start - n * el, 0.0, z_inj))
    ip = np.zeros(K.N_IP, dtype=np.int64)
    ip[K.IP_MODE] = K.MODE_INJECT
    ip[K.IP_CLAMP] = 1 if num.injector == "clamped" else 0
    stepper = Stepper(props, state, p, ip, seed=num.seed, n_out=n_out)
    monitor = StepMonitor(case, stepper)  # h11: run-time symptoms of an unstable step

    snap_t: list[float] = []
    snap_l: list[float] = []
    snap_x: list[np.ndarray] = []
    snap_c: list[np.ndarray] = []
    snap_d1: list[np.ndarray] = []
    dr = case.dr_m

    def snapshot(length: float) -> None:
        x = state.x.copy()
        i0 = int(stepper.ist[K.IS_I0]) if stepper.it > 0 else n - START_ELEMENTS
        _upstream_line(x, i0, length, el, n, z_inj)
        snap_t.append(stepper.t_s)
        snap_l.append(length)
        snap_x.append(x)
        snap_c.append(np.hypot(x[1], x[2]) >= dr)
        snap_d1.append(state.q[0].astype(np.float32))

    update, bar = _progress_bar(progress, inj.target_length_m)
    steps_per_snap = 1.0 / (num.snapshot_rate_hz * dt)
    # events and stop conditions are checked between numba calls: at least at the
    # frame rate, whatever the snapshot rate (identical chunks at the default rate)
    steps_per_check = math.ceil(1.0 / (max(num.snapshot_rate_hz, FRAME_RATE_HZ) * dt))
    it_max = int(max_time / dt)
    k_snap = 0
    l_h: float | None = None
    t_h: float | None = None
    l_self: float | None = None
    contact_info: tuple[float, int, int] | None = None
    l_tip: float | None = None
    top_checks = 0
    z_top = float(p[K.P_Z_TOP])
    reason = "max_time"
    element_steps = 0
    try:
        while True:
            length = l_start + v * stepper.t_s
            if stepper.it >= math.ceil(k_snap * steps_per_snap):
                snapshot(length)
                k_snap += 1
            it_end = min(math.ceil(k_snap * steps_per_snap), stepper.it + steps_per_check, it_max)
            i_before = int(stepper.ist[K.IS_I0]) if stepper.it > 0 else n - START_ELEMENTS
            steps = it_end - stepper.it
            status = stepper.advance(it_end)
            element_steps += steps * (n - i_before)
            length = l_start + v * stepper.t_s
            if status in (K.NON_FINITE, K.STRAIN):
                raise _blow_up(case, stepper, status, length)
            monitor.check(length)  # h11
            if status == K.OUTPUT_FULL:
                reason = "max_time"
                break
            i0 = int(stepper.ist[K.IS_I0])
            if t_h is None and stepper.ist[K.IS_IT_TOP] >= 0:
                # a candidate: confirmed once a free node is still at the top at
                # TOP_PERSIST_CHECKS checks in a row (a hop across a small gap is not
                # a helix); otherwise the kernel looks again
                if np.any(state.x[2, i0 + 2 :] > z_top):
                    top_checks += 1
                else:
                    top_checks = 0
                    stepper.ist[K.IS_IT_TOP] = -1
                if top_checks >= TOP_PERSIST_CHECKS:
                    t_h = int(stepper.ist[K.IS_IT_TOP]) * dt
                    l_h = l_start + v * t_h
            if l_h is not None and l_self is None:
                touching, dist, a, b = self_contact(state.x, i0, rod.diameter_m, dr, el)
                if touching:
                    l_self = length
                    contact_info = (dist, a, b)
            if l_h is not None and l_tip is None:
                k_out = int(stepper.ist[K.IS_NOUT])
                l_tip = tip_stop_length(stepper.out_l[:k_out], stepper.out_tip[:k_out], after_m=l_h)
            update(min(1.0, length / inj.target_length_m))
            if num.stop_at_lockup and l_self is not None:
                reason = "lockup"
                break
            if num.stop_at_lockup and l_tip is not None and length > l_tip + TIP_STOP_GRACE_M:
                reason = "lockup"
                break
            if (
                stop_after_helical_m is not None
                and l_h is not None
                and length >= l_h + stop_after_helical_m
            ):
                reason = "helical_initiation"
                break
            if length >= inj.target_length_m:
                reason = "target_length"
                break
            if stop is not None and stop(stepper.t_s, length):
                reason = "callback"
                break
            if stepper.it >= it_max:
                reason = "max_time"
                break
    finally:
        if bar is not None:
            bar.close()
    length = l_start + v * stepper.t_s
    if not snap_t or snap_t[-1] < stepper.t_s:
        snapshot(length)

    k_out = int(stepper.ist[K.IS_NOUT])
    t_out = (np.arange(k_out) + 1) / num.force_rate_hz
    l_out = stepper.out_l[:k_out].copy()
    p_out = stepper.out_p[:k_out].copy()
    tip_out = stepper.out_tip[:k_out].copy()
    p_h = p_h_std = None
    coverage = 0.0
    p_before = None
    if l_h is not None:
        p_h, p_h_std, coverage = force_window(l_out, p_out, l_h)
        p_before, _, _ = force_window(l_out, p_out, l_h - 0.01, 0.01)
        if l_tip is None:
            l_tip = tip_stop_length(l_out, tip_out, after_m=l_h)
    centreline = np.stack(snap_x)
    snap_l_arr = np.array(snap_l)
    events = Events(
        l_s_m=sinusoidal_onset_length(snap_l_arr, centreline, dr),
        l_h_m=l_h,
        t_h_s=t_h,
        P_h_n=p_h,
        P_h_std_n=p_h_std,
        l_l_self_contact_m=l_self,
        l_l_tip_stop_m=l_tip,
        stop_reason=reason,
    )
    wall = time.perf_counter() - wall0
    from sim import __version__

    metadata: dict[str, Any] = {
        "source": "simulation",
        "software_version": __version__,
        "injector": num.injector,
        "injector_line": "pipe bottom, z = -(dr + resting sink), parallel to the axis",
        "injector_height_m": z_inj,
        "dt_s": dt,
        "dt_crit_s": limit.dt_crit_s,
        "dt_limits": limit.describe(),
        "n_elements": n,
        "element_length_m": el,
        "contact_law": num.contact_law,
        "contact_stiffness_n_m2": case.contact_stiffness_n_m2,
        "contact_damping_n_s_m2": float(p[K.P_C]),
        "max_penetration_over_dr": float(stepper.acc[K.A_MAX_PEN]),
        **monitor.metadata(),  # h11: what the run-time monitor saw
        "seed": num.seed,
        "imperfection_force_n": float(p[K.P_IMP_FORCE]),
        "imperfection_decay_s": num.imperfection_decay_s,
        "material_damping_s": num.material_damping_s,
        "rotary_inertia_scale": num.rotary_inertia_scale,
        "steps": stepper.it,
        "element_steps": element_steps,
        "wall_time_s": wall,
        "ns_per_element_step": wall * 1e9 / max(1, element_steps),
        "P_h_window_coverage": coverage,
        "P_h_before_n": p_before,
        "helical_criterion": f"free node above z = {num.top_height_fraction:g} dr",
        "tip_stop_criterion": "tip advanced < 5 % of the last 3 cm injected",
        "self_contact": None
        if contact_info is None
        else {
            "distance_m": contact_info[0],
            "element_a": contact_info[1],
            "element_b": contact_info[2],
        },
    }
    return SimResult(
        case=case,
        t_s=t_out,
        injected_length_m=l_out,
        force_n=p_out,
        tip_x_m=tip_out,
        snapshot_t_s=np.array(snap_t),
        snapshot_length_m=snap_l_arr,
        centreline_m=centreline,
        contact=np.stack(snap_c),
        events=events,
        metadata=metadata,
        director_d1=np.stack(snap_d1),
    )
