"""`Injection` and `simulate(case)`: the injection of a rod into the pipe,
orchestrated in Python.

The kernel runs all the steps between two snapshots (59.94 Hz by default, and
at most a frame period) in one numba call; between calls Python stores the
snapshot, confirms helical initiation (the kernel's first step with a free node
above `numerics.top_height_fraction` dr, held over 3 checks), takes the first
self-contact from the kernel (or, without rod-rod contact, looks for it), looks
for the tip stop, reports progress, asks the stop callback and turns a blow-up
into a `SimulationError` that says when, where and what to change. `Injection`
holds one run and steps it at the speed its caller sets (hold: 0, withdrawal:
< 0); `simulate` injects, then holds and withdraws as the case says.

Set-up (paper sections 4.1-4.2):

* the whole rod (target length plus a few elements) is allocated, straight on
  the injector line, tip two elements inside the pipe at t = 0;
* the injector line is the pipe's bottom, z = -(dr + sink), where the rod
  rests under its own weight (the paper's frame has its origin at the bottom
  tangent), parallel to the axis, at x = 0;
* the injector condition is `numerics.injector`: "clamped" (Eq. 14, default)
  or "pinned" (a guide pivoting about the mouth); it is first order for l_h
  and is stated in the metadata;
* Kelvin-Voigt damping is implicit in the kernel: the step is that of the
  undamped rod (`explicit_part`);
* the imperfection (section 4.2): every step one randomly chosen free node
  gets a lateral (y) force uniform in +-`numerics.imperfection` w l0
  sqrt(free nodes) (on average, the impulse variance of that force on every
  node every step), decaying as exp(-t / tau), from a splitmix64 stream seeded
  with `numerics.seed` (same seed and parameters, same result);
* the manufacturing imperfection as geometry: a seeded random natural
  curvature of rms `numerics.imperfection_curvature_1_m` and correlation length
  `numerics.imperfection_correlation_m` (`state.imperfection_curvature`; 0, the
  default, leaves the rod straight).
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
    self_contact_gap_elements,
    sinusoidal_onset_length,
    tip_stop_length,
)
from sim.engine.result import Events, SimResult
from sim.engine.stability import (
    choose_dt,
    contact_damping_ratio,
    element_for_load,
    step_limit,
    zigzag_load_n,
)
from sim.engine.state import (
    SELF_PAIRS_PER_NODE,
    Params,
    RodProps,
    Stepper,
    make_params,
    rod_props,
    straight_state,
)
from sim.engine.symptoms import StepMonitor
from sim.errors import ConfigError, SimulationError
from sim.events import HELICAL_HOLD_CHECKS as TOP_PERSIST_CHECKS  # held over 3 checks
from sim.events import TIP_STOP_CRITERION
from sim.model import FRAME_RATE_HZ, G_STANDARD, Case

Progress = bool | Callable[[float], None]
StopCallback = Callable[[float, float], bool]

START_ELEMENTS = 2
"""Elements inside the pipe at t = 0."""

SPARE_ELEMENTS = 3
"""Elements allocated beyond the target length."""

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


def inertial_mass(case: Case) -> float:
    """The rod's inertia per length, kg/m: its mass times numerics.mass_scale (the
    weight stays rho g A). The contact dashpots use it, so that the restitution
    (Eq. 17) holds whatever the scale."""
    return case.rod.mass_per_length * case.numerics.mass_scale


def build_params(case: Case, dt: float) -> Params:
    """The kernel's parameters for an injection of `case`."""
    rod, num, fr = case.rod, case.numerics, case.friction
    a = case.pipe.inclination_rad
    k = case.contact_stiffness_n_m2
    return make_params(
        dt=dt,
        gx=-G_STANDARD * math.sin(a),
        gz=-G_STANDARD * math.cos(a),
        wall_on=True,
        dr=case.dr_m,
        k_wall=k,
        c_wall=2 * contact_damping_ratio(num.restitution) * math.sqrt(k * inertial_mass(case)),
        line_b=line_contact_compliance(case) if num.contact_law == "line" else 0.0,
        wall_knee=num.wall_knee_fraction * rod.diameter_m,
        k_wall2=(num.wall_stiffening - 1.0) * k,
        mu_sa=fr.mu_static_axial,
        mu_da=fr.mu_dynamic_axial,
        mu_sl=fr.mu_static_lateral,
        mu_dl=fr.mu_dynamic_lateral,
        radius=rod.radius_m,
        el_len=num.element_length_m,
        v_inj=case.injection.speed_m_s,
        z_inj=-(case.dr_m + resting_sink_m(case)),
        imp_force=num.imperfection * rod.weight_per_length * num.element_length_m,
        imp_decay=num.imperfection_decay_s,
        tau=num.material_damping_s,
        z_top=num.top_height_fraction * case.dr_m,
        max_strain=num.max_strain,
        force_rate=num.force_rate_hz,
        mode=K.MODE_INJECT,
        clamp=num.injector == "clamped",
    )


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
    e = int(stepper.counters.bad[0])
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
        else f"strain {stepper.counters.bad_strain[0]:.3g} beyond numerics.max_strain = "
        f"{case.numerics.max_strain:g}"
    )
    k = stepper.n_samples
    force = float(np.mean(stepper.out.force[max(0, k - 50) : k])) if k > 0 else 0.0
    zigzag = zigzag_load_n(case)
    if force > ZIGZAG_WARN * zigzag:
        # the discretised rod buckles element by element near the injector
        finer = element_for_load(case, force)
        advice = (
            f"use numerics.element_length_m <= {finer:.2g} m (now {el:g} m)"
            if finer is not None
            else "no element length is enough: the load is beyond the rod's shear stiffness GA"
        )
        return SimulationError(
            f"blow-up at t = {stepper.t_s:.4f} s (injected length {length:.3f} m): {what} in "
            f"{where}, with P = {force:.3g} N at the injector, past {ZIGZAG_WARN:g} x the "
            f"{zigzag:.3g} N at which a rod of {el * 1e3:g} mm elements buckles element by "
            f"element; {advice}"
        )
    return SimulationError(
        f"blow-up at t = {stepper.t_s:.4f} s (injected length {length:.3f} m): {what} in {where}; "
        f"lower numerics.dt_safety (now {case.numerics.dt_safety:g}) or set a smaller "
        f"numerics.dt_s, or a finer numerics.element_length_m (now {el:g} m)"
    )


ZIGZAG_WARN = 0.8
"""A blow-up with P above this fraction of the zig-zag load (`stability.zigzag_load_n`)
is reported as the discretisation's element-scale buckling."""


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


def self_contact_params(case: Case, dt: float) -> dict[str, Any]:
    """The kernel's self-contact parameters for `case` (numerics.self_contact):
    a penalty `numerics.self_contact_stiffness` times the wall's k per length of
    element, damped like the wall (Eq. 17, the same restitution), Coulomb
    friction `friction.mu_rod_on_rod`; pairs closer along the rod than
    `self_contact_gap_elements` (half a helical turn) never interact."""
    rod, num = case.rod, case.numerics
    if not num.self_contact:
        return {"self_on": False}
    k = num.self_contact_stiffness * case.contact_stiffness_n_m2
    return {
        "self_on": True,
        "k_self": k,
        "c_self": 2 * contact_damping_ratio(num.restitution) * math.sqrt(k * inertial_mass(case)),
        "mu_self": case.friction.mu_rod_on_rod,
        "self_gap": self_contact_gap_elements(rod.diameter_m, case.dr_m, num.element_length_m),
        "skin": SELF_SKIN_FRACTION * rod.diameter_m,
    }


SELF_SKIN_FRACTION = 0.25
"""Verlet skin of the self-contact candidate list, relative to d."""


def explicit_part(case: Case) -> Case:
    """What sets the explicit step: the case without its Kelvin-Voigt damping,
    which the kernel takes implicitly (`kernels._kelvin_voigt`: no step limit)."""
    if case.numerics.material_damping_s == 0.0:
        return case
    return case.with_overrides({"numerics.material_damping_s": 0.0})


def default_max_time_s(case: Case) -> float:
    """numerics.max_time_s, or 1.5 x the planned injection, hold and withdrawal, + 0.5 s."""
    inj, num = case.injection, case.numerics
    if num.max_time_s is not None:
        return num.max_time_s
    t = 1.5 * inj.target_length_m / inj.speed_m_s + 0.5 + inj.hold_s
    if inj.withdraw_speed_m_s > 0:
        t += 1.5 * inj.target_length_m / inj.withdraw_speed_m_s
    return t


class Injection:
    """A running injection of `case`'s rod: one rod state, continued chunk by
    chunk at the speed its caller sets (what the live virtual rig drives)::

        run = Injection(case)
        run.advance(2.0, 0.1)      # 2 s at 0.1 m/s
        run.advance(0.5, 0.0)      # feed hold: the rod relaxes at rest
        run.advance(1.0, -0.1)     # withdrawal: the rod is pulled back out
        result = run.result()

    Between kernel calls (at least at the frame rate) it stores snapshots and
    looks for the events: helical initiation (held over TOP_PERSIST_CHECKS
    checks), the first self-contact, the tip stop (lock-up by the experiments'
    definition, from the injection at positive speed only). A blow-up raises
    `SimulationError`. `simulate` is the scripted use of it.
    """

    def __init__(self, case: Case, *, max_time_s: float | None = None) -> None:
        self.wall0 = time.perf_counter()
        self.case = case
        num, inj, rod = case.numerics, case.injection, case.rod
        el = num.element_length_m
        self.dt = choose_dt(explicit_part(case))
        self.limit = step_limit(explicit_part(case))
        n = math.ceil(inj.target_length_m / el) + SPARE_ELEMENTS
        self.n = n
        self.l_start = START_ELEMENTS * el
        self.max_time = default_max_time_s(case) if max_time_s is None else max_time_s
        n_out = math.ceil(self.max_time * num.force_rate_hz) + 4
        _check_size(case, n, self.max_time)
        check_budget(case, self.dt, n, self.max_time)  # memory and run time, before allocating
        props: RodProps = rod_props(
            rod,
            n,
            el,
            num.rotary_inertia_scale,
            imperfection_rms_1_m=num.imperfection_curvature_1_m,
            imperfection_correlation_m=num.imperfection_correlation_m,
            seed=num.seed,
            mass_scale=num.mass_scale,
        )
        if num.axial_stiffness_scale != 1.0 or num.shear_stiffness_scale != 1.0:
            # EA alone (the axial-wave step limit), GA alone (towards Kirchhoff's rod)
            sh, ax = num.shear_stiffness_scale, num.axial_stiffness_scale
            props = props._replace(shear_k=props.shear_k * [sh, sh, ax])
        if num.twist_stiffness_scale != 1.0:  # GJ alone (twist suppressed or free)
            props = props._replace(bend_k=props.bend_k * [1, 1, num.twist_stiffness_scale])
        p = make_params(build_params(case, self.dt), **self_contact_params(case, self.dt))
        self.params = p
        self.z_inj = p.z_inj
        self.state = straight_state(props, (self.l_start - n * el, 0.0, self.z_inj))
        self.stepper = Stepper(
            props, self.state, p, seed=num.seed, n_out=n_out, length_m=self.l_start
        )
        self.speed_m_s = inj.speed_m_s
        self.it_max = int(self.max_time / self.dt)
        self.snap_t: list[float] = []
        self.snap_l: list[float] = []
        self.snap_x: list[np.ndarray] = []
        self.snap_c: list[np.ndarray] = []
        self.snap_d1: list[np.ndarray] = []
        self.steps_per_snap = 1.0 / (num.snapshot_rate_hz * self.dt)
        # events and stop conditions are checked between numba calls: at least at the
        # frame rate, whatever the snapshot rate (identical chunks at the default rate)
        self.steps_per_check = math.ceil(1.0 / (max(num.snapshot_rate_hz, FRAME_RATE_HZ) * self.dt))
        self.k_snap = 0
        self.l_h: float | None = None
        self.t_h: float | None = None
        self.l_self: float | None = None
        self.contact_info: tuple[float, int, int] | None = None
        self.l_tip: float | None = None
        self.top_checks = 0
        self.l_top_first: float | None = None  # the first candidate's length: first touch
        self.element_steps = 0
        self.phases: list[tuple[int, float]] = []  # (first force sample, speed)
        self.inject_samples = 0  # force samples taken at positive speed, from the start
        self.full = False  # the output arrays or max_time are exhausted
        self.monitor = StepMonitor(case, self.stepper)  # symptoms of an unstable step
        self.t_goal = 0.0  # where the durations given to `run` add up to, s

    # --- state -------------------------------------------------------------
    @property
    def length(self) -> float:
        """Injected length l, m."""
        return self.stepper.length

    @property
    def t_s(self) -> float:
        return self.stepper.t_s

    @property
    def force_n(self) -> float:
        """P at the last step (compressive > 0)."""
        return self.stepper.injection_force_n

    @property
    def tip_x_m(self) -> float:
        return float(self.state.x[0, -1])

    def _i0(self) -> int:
        return self.stepper.i0 if self.stepper.it > 0 else self.n - START_ELEMENTS

    def _snapshot(self) -> None:
        st = self.state
        x = st.x.copy()
        _upstream_line(x, self._i0(), self.length, self.case.numerics.element_length_m, self.n,
                       self.z_inj)  # fmt: skip
        self.snap_t.append(self.stepper.t_s)
        self.snap_l.append(self.length)
        self.snap_x.append(x)
        self.snap_c.append(np.hypot(x[1], x[2]) >= self.case.dr_m)
        self.snap_d1.append(st.q[0].astype(np.float32))

    # --- stepping ----------------------------------------------------------
    def set_speed(self, speed_m_s: float) -> None:
        """The injection speed from now on (< 0 withdraws, 0 holds)."""
        if not math.isfinite(speed_m_s):
            raise ConfigError(f"speed = {speed_m_s!r}: must be finite")
        self.stepper.set_speed(speed_m_s)
        self.speed_m_s = speed_m_s
        k = self.stepper.n_samples
        if self.phases and self.phases[-1][0] == k:
            self.phases[-1] = (k, speed_m_s)
        else:
            self.phases.append((k, speed_m_s))

    def advance(self, duration_s: float, speed_m_s: float | None = None) -> bool:
        """Run `duration_s` more at `speed_m_s` (default: the present speed).
        Returns False if it could not: max_time or the output is exhausted, or
        the allocated rod (the case's target length) is all injected."""
        return self.run(duration_s, speed_m_s) is None

    def run(
        self,
        duration_s: float | None,
        speed_m_s: float | None = None,
        until: Callable[[], str | None] | None = None,
    ) -> str | None:
        """Run for `duration_s` (None: until `until` or max_time) at `speed_m_s`,
        checking `until()` (a stop reason, or None to go on) after every chunk.
        Returns the stop reason, "max_time", "rod_end", or None when the duration
        ran out."""
        if speed_m_s is not None and (not self.phases or speed_m_s != self.speed_m_s):
            self.set_speed(speed_m_s)
        elif not self.phases:
            self.set_speed(self.speed_m_s)
        st = self.stepper
        if duration_s is None:
            it_stop = self.it_max
        else:
            # durations add up exactly over calls (each is not rounded to steps on
            # its own), unless a run ended early
            if abs(self.t_goal - st.t_s) > self.dt:
                self.t_goal = st.t_s
            self.t_goal += duration_s
            it_stop = min(round(self.t_goal / self.dt), self.it_max)
        rod_end = (self.n - 1) * self.case.numerics.element_length_m
        while True:
            if self.full or st.it >= self.it_max:
                self.full = True
                return "max_time"
            if st.it >= it_stop:
                return None
            if self.speed_m_s > 0 and self.length >= rod_end:
                return "rod_end"  # the allocated rod is all in (injection.target_length_m)
            self._chunk(it_stop)
            if until is not None:
                reason = until()
                if reason is not None:
                    return reason

    def _chunk(self, it_stop: int) -> None:
        """One kernel call (to the next snapshot or check), then the events."""
        st = self.stepper
        if st.it >= math.ceil(self.k_snap * self.steps_per_snap):
            self._snapshot()
            self.k_snap += 1
        it_end = min(math.ceil(self.k_snap * self.steps_per_snap), st.it + self.steps_per_check,
                     it_stop)  # fmt: skip
        i_before = self._i0()
        steps = it_end - st.it
        status = st.advance(it_end)
        self.element_steps += steps * (self.n - i_before)
        if status in (K.NON_FINITE, K.STRAIN):
            raise _blow_up(self.case, st, status, self.length)
        self.monitor.check(self.length)
        if status == K.SELF_LIST_FULL:
            raise SimulationError(
                f"self-contact list full at t = {st.t_s:.4f} s (injected length "
                f"{self.length:.3f} m): more than {SELF_PAIRS_PER_NODE} candidate pairs per "
                "node; use longer elements (numerics.element_length_m)"
            )
        if status == K.OUTPUT_FULL:
            self.full = True
            return
        if len(self.phases) == 1 and self.speed_m_s > 0:
            self.inject_samples = st.n_samples  # still in the first, injecting phase
        self._events()

    def _events(self) -> None:
        st, rod, dr = self.stepper, self.case.rod, self.case.dr_m
        el = self.case.numerics.element_length_m
        i0 = st.i0
        cnt = st.counters
        if self.l_top_first is None and cnt.it_top[0] >= 0:
            self.l_top_first = float(cnt.top_length[0])  # first touch, held or not
        if self.t_h is None and cnt.it_top[0] >= 0:
            # a candidate: confirmed once a free node is still at the top at
            # TOP_PERSIST_CHECKS checks in a row (a hop across a small gap is not
            # a helix); otherwise the kernel looks again
            if np.any(self.state.x[2, i0 + 2 :] > self.params.z_top):
                self.top_checks += 1
            else:
                self.top_checks = 0
                cnt.it_top[0] = -1
            if self.top_checks >= TOP_PERSIST_CHECKS:
                self.t_h = int(cnt.it_top[0]) * self.dt
                self.l_h = float(cnt.top_length[0])
        if self.l_self is None:
            if self.params.self_on:
                if cnt.self_it[0] >= 0:
                    self.l_self = float(cnt.self_length[0])
                    a, b = int(cnt.self_pair[0]), int(cnt.self_pair[1])
                    self.contact_info = (float("nan"), a, b)
            elif self.l_h is not None:
                touching, dist, a, b = self_contact(self.state.x, i0, rod.diameter_m, dr, el)
                if touching:
                    self.l_self = self.length
                    self.contact_info = (dist, a, b)
        if self.l_h is not None and self.l_tip is None:
            k = self.inject_samples
            out = st.out
            self.l_tip = tip_stop_length(out.length[:k], out.tip[:k], after_m=self.l_h)

    # --- the result ----------------------------------------------------------
    def result(self, stop_reason: str = "callback") -> SimResult:
        """The run so far as a `SimResult` (the state goes on: call `advance` again
        for more, and `result` for a longer one)."""
        st, num = self.stepper, self.case.numerics
        if not self.snap_t or self.snap_t[-1] < st.t_s:
            self._snapshot()
        k_out = st.n_samples
        t_out = (np.arange(k_out) + 1) / num.force_rate_hz
        l_out = st.out.length[:k_out].copy()
        p_out = st.out.force[:k_out].copy()
        tip_out = st.out.tip[:k_out].copy()
        speed = np.zeros(k_out)
        for i, (k0, v) in enumerate(self.phases):
            k1 = self.phases[i + 1][0] if i + 1 < len(self.phases) else k_out
            speed[k0:k1] = v
        k_in = self.inject_samples
        p_h = p_h_std = None
        coverage = 0.0
        p_before = None
        l_tip = self.l_tip
        if self.l_h is not None:
            p_h, p_h_std, coverage = force_window(l_out[:k_in], p_out[:k_in], self.l_h)
            p_before, _, _ = force_window(l_out[:k_in], p_out[:k_in], self.l_h - 0.01, 0.01)
            if l_tip is None:
                l_tip = tip_stop_length(l_out[:k_in], tip_out[:k_in], after_m=self.l_h)
        centreline = np.stack(self.snap_x)
        snap_l_arr = np.array(self.snap_l)
        dr = self.case.dr_m
        events = Events(
            l_s_m=sinusoidal_onset_length(snap_l_arr, centreline, dr),
            l_h_m=self.l_h,
            t_h_s=self.t_h,
            P_h_n=p_h,
            P_h_std_n=p_h_std,
            l_l_self_contact_m=self.l_self,
            l_l_tip_stop_m=l_tip,
            stop_reason=stop_reason,
        )
        wall = time.perf_counter() - self.wall0
        from sim import __version__

        p = self.params
        cnt = st.counters
        metadata: dict[str, Any] = {
            "source": "simulation",
            "software_version": __version__,
            "injector": num.injector,
            "injector_note": (
                "pinned: a guide pivoting freely about the mouth, the rod straight in it"
                if num.injector == "pinned"
                else "clamped (Eq. 14): straight along the pipe, no angular velocity"
            ),
            "injector_line": "pipe bottom, z = -(dr + resting sink), parallel to the axis",
            "injector_height_m": self.z_inj,
            "dt_s": self.dt,
            "dt_crit_s": self.limit.dt_crit_s,
            "dt_limits": self.limit.describe(),
            "n_elements": self.n,
            "element_length_m": num.element_length_m,
            "contact_law": num.contact_law,
            "contact_stiffness_n_m2": self.case.contact_stiffness_n_m2,
            "contact_damping_n_s_m2": p.c_wall,
            "max_penetration_over_dr": float(cnt.max_pen[0]),
            **self.monitor.metadata(),  # what the run-time monitor saw
            "self_contact_model": (
                "capsule-capsule penalty with damping and Coulomb friction"
                if p.self_on
                else "none: the run ends at the first self-contact"
            ),
            "self_contact_stiffness_n_m2": p.k_self,
            "self_contact_damping_n_s_m2": p.c_self,
            "self_contact_friction": p.mu_self,
            "self_contact_gap_elements": p.self_gap,
            "max_self_penetration_over_d": float(cnt.max_self_pen[0]),
            "self_contact_list_builds": int(cnt.n_builds[0]),
            "seed": num.seed,
            "imperfection_force_n": p.imp_force,
            "imperfection_decay_s": num.imperfection_decay_s,
            "imperfection_curvature_1_m": num.imperfection_curvature_1_m,
            "imperfection_correlation_m": num.imperfection_correlation_m,
            "material_damping_s": num.material_damping_s,
            "rotary_inertia_scale": num.rotary_inertia_scale,
            "axial_stiffness_scale": num.axial_stiffness_scale,
            "shear_stiffness_scale": num.shear_stiffness_scale,
            "twist_stiffness_scale": num.twist_stiffness_scale,
            "mass_scale": num.mass_scale,
            "steps": st.it,
            "element_steps": self.element_steps,
            "wall_time_s": wall,
            "ns_per_element_step": wall * 1e9 / max(1, self.element_steps),
            "P_h_window_coverage": coverage,
            "P_h_before_n": p_before,
            "l_top_first_m": self.l_top_first,
            "helical_criterion": f"free node above z = {num.top_height_fraction:g} dr",
            "tip_stop_criterion": TIP_STOP_CRITERION,
            "speed_phases": [{"first_sample": k0, "speed_m_s": v} for k0, v in self.phases],
            "self_contact": None
            if self.contact_info is None
            else {
                "distance_m": self.contact_info[0],
                "element_a": self.contact_info[1],
                "element_b": self.contact_info[2],
            },
        }
        return SimResult(
            case=self.case,
            t_s=t_out,
            injected_length_m=l_out,
            force_n=p_out,
            tip_x_m=tip_out,
            snapshot_t_s=np.array(self.snap_t),
            snapshot_length_m=snap_l_arr,
            centreline_m=centreline,
            contact=np.stack(self.snap_c),
            events=events,
            metadata=metadata,
            director_d1=np.stack(self.snap_d1),
            speed_m_s=speed,
        )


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
    The injection also ends at lock-up (if `numerics.stop_at_lockup`: with
    self-contact `numerics.lockup_overrun_m` past the tip stop, without it at
    the first self-contact), at the target length, or at `numerics.max_time_s`;
    then come the feed hold (`injection.hold_s`) and the withdrawal
    (`injection.withdraw_speed_m_s`, to `injection.withdraw_to_m`), if set.
    The stop reason is the injection's, unless the callback or max_time ended
    the run later.
    """
    num, inj = case.numerics, case.injection
    run = Injection(case)
    update, bar = _progress_bar(progress, inj.target_length_m)

    def injecting() -> str | None:
        length = run.length
        update(min(1.0, length / inj.target_length_m))
        if num.stop_at_lockup:
            if not num.self_contact and run.l_self is not None:
                return "lockup"
            grace = num.lockup_overrun_m if num.self_contact else TIP_STOP_GRACE_M
            if run.l_tip is not None and length > run.l_tip + grace:
                return "lockup"
        if (
            stop_after_helical_m is not None
            and run.l_h is not None
            and length >= run.l_h + stop_after_helical_m
        ):
            return "helical_initiation"
        if length >= inj.target_length_m:
            return "target_length"
        if stop is not None and stop(run.t_s, length):
            return "callback"
        return None

    def user_stop() -> str | None:
        return "callback" if stop is not None and stop(run.t_s, run.length) else None

    try:
        reason = run.run(None, inj.speed_m_s, until=injecting) or "max_time"
        if reason not in ("callback", "max_time", "helical_initiation"):
            later: str | None = None
            if inj.hold_s > 0:
                later = run.run(inj.hold_s, 0.0, until=user_stop)
            if later is None and inj.withdraw_speed_m_s > 0:
                floor = max(inj.withdraw_to_m, run.l_start)

                def withdrawn() -> str | None:
                    return "withdrawn" if run.length <= floor else user_stop()

                later = run.run(None, -inj.withdraw_speed_m_s, until=withdrawn)
            if later in ("callback", "max_time"):
                reason = later
    finally:
        if bar is not None:
            bar.close()
    return run.result(reason)
