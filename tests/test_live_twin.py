"""The live twin (issue 14): whole protocol runs on the virtual rig whose engine is stepped
with the injector's actual motion, against offline runs of the same motion.

A short case (D = 21.7 mm, 0.2 m/s, injection capped at 1 m) at a clock speed-up keeps each run
a few seconds. The force channel is compared at the DAQ's true sample times (from its
sequence numbers), so a lagging engine on a loaded machine delays the stream but cannot
fail the comparison; the lag itself is what the throttled test checks.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
from waiting import wait_until

from analysis.tracking import Tracker
from rig.clock import Clock
from rig.live_twin import (
    LAG_LIMIT_S,
    FrameRenderer,
    ReportedMotion,
    make_engine,
    offline_run,
)
from rig.protocol import ScriptedOperator, run_test
from rig.virtual import camera_for, open_live_rig, rig_case
from sim.camera import render_frame
from sim.engine import simulate
from sim.recording import RecordingReader
from sim.recording.simulated import visible_nodes
from twin.demo import demo_config

# The engine computes in step with the rig clock: the serial pass (tests/conftest.py). One
# whole protocol (`plain`) is in the fast tier, its variants in the slow one.
pytestmark = pytest.mark.realtime

SPEEDUP = 4.0
MASTER = "Y"


def _config(out, **extra):
    return demo_config(21.7e-3, runs=1, output_dir=out).with_overrides({
        "protocol.tare_s": 1.0,
        "protocol.settle_s": 0.1,
        "protocol.withdraw_speed_m_s": 0.2,
        "case.injection.speed_m_s": 0.2,
        "case.injection.target_length_m": 1.0,
        "camera.width_px": 640,
        "camera.height_px": 128,
        "loadcell.stall_timeout_s": 30.0,  # a lagging engine delays the stream; it is reported
        **extra,
    })  # fmt: skip


def _wait_until(predicate, timeout_s=60.0):
    wait_until(predicate, timeout_s)


class Run:
    """One protocol test on the live twin, with a scenario acting on the injector."""

    def __init__(self, out, scenario=None, motion="emulator", **extra):
        self.config = _config(out, **extra)
        self.clock = Clock(speedup=SPEEDUP)
        self.emu, self.twin = open_live_rig(self.config, self.clock, motion=motion)
        self.marks: dict[str, int] = {}
        self.error: BaseException | None = None
        thread = None
        if scenario is not None:
            thread = threading.Thread(target=self._scenario, args=(scenario,), daemon=True)
            thread.start()
        try:
            self.result = run_test(self.config, self.emu.devices, ScriptedOperator())
        finally:
            self.emu.devices.close()
        if thread is not None:
            thread.join(5.0)
        if self.error is not None:
            raise self.error
        self.case = self.twin.case
        with RecordingReader(self.result.path) as r:
            self.force = r.force()
            self.events = {e.kind: e for e in r.events()}
            self.all_events = list(r.events())
            self.frames = list(r.frames())
        self.t_true = self.emu.daq.sample_time_ns(self.force.seq.astype(np.int64))
        self.offline = offline_run(
            self.case,
            self.twin.motion.length_m,
            self.twin.core.t0_ns,
            int(self.t_true[-1]) + 2_000_000,
            snapshot_at_ns=[fr.device_t_ns for fr in self.frames]
            + [m + d for m in self.marks.values() for d in (0, 300_000_000)],
        )

    def length(self, t_ns) -> float:
        return self.emu.grbl.axis_mm(MASTER, int(t_ns)) * 1e-3

    def _scenario(self, fn) -> None:
        try:
            fn(self)
        except BaseException as exc:  # surfaced by the test
            self.error = exc

    def wait_length(self, length_m: float) -> None:
        _wait_until(lambda: self.length(self.clock.now_ns()) > length_m)

    def wait_rig_s(self, rig_s: float) -> None:
        end = self.clock.now_ns() + int(rig_s * 1e9)
        _wait_until(lambda: self.clock.now_ns() >= end)

    # -- the comparison with the offline run -------------------------------------------
    def force_errors(self, bin_m: float = 0.01, bin_s: float = 0.05):
        """rms over 1 cm bins of injected length (injection, withdrawal) and over 50 ms
        bins of time of (recorded - offline) bin means, mN."""
        rec = self.force.force_n
        sim = self.offline.force_at(self.t_true)
        t = self.t_true
        t_in, t_out = self.events["inject_start"].t_ns, self.events["withdraw_start"].t_ns
        t_end = self.events["run_end"].t_ns
        lengths = np.array([self.length(x) for x in t[::10]])
        lengths = np.interp(t, t[::10], lengths)

        def rms(mask, key, width):
            keys = np.floor(key[mask] / width).astype(np.int64)
            d = rec[mask] - sim[mask]
            _, inv, counts = np.unique(keys, return_inverse=True, return_counts=True)
            means = np.bincount(inv, d) / counts
            return float(np.sqrt(np.mean(means[counts >= 10] ** 2)) * 1e3)

        inject = (t >= t_in) & (t < t_out)
        withdraw = (t >= t_out) & (t < t_end)
        return (
            rms(inject, lengths, bin_m),
            rms(withdraw, lengths, bin_m),
            rms(t >= t_in, (t - t_in) * 1e-9, bin_s),
        )

    def speed_m_s(self, t_ns: int, dt_s: float = 0.02) -> float:
        dt = int(dt_s * 1e9)
        return (self.length(t_ns + dt) - self.length(t_ns - dt)) / (2 * dt_s)


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    return tmp_path_factory.mktemp("live")


@pytest.fixture(scope="module")
def plain(out):
    return Run(out)


def _hold(run: Run) -> None:
    run.wait_length(0.35)
    run.marks["hold"] = run.clock.now_ns()
    run.emu.devices.injector.hold()
    _wait_until(lambda: run.emu.grbl.state == "Hold:0")
    run.marks["stopped"] = run.clock.now_ns()
    run.wait_rig_s(0.5)
    run.marks["resume"] = run.clock.now_ns()
    run.emu.devices.injector.driver.resume()


def _slow_down(run: Run) -> None:
    run.wait_length(0.3)
    run.marks["override"] = run.clock.now_ns()
    for _ in range(5):  # feed override -50 %: 0.2 -> 0.1 m/s
        run.emu.devices.injector.driver.realtime(b"\x92")
    _wait_until(lambda: run.emu.grbl.feed_override == 50)
    run.marks["applied"] = run.clock.now_ns()  # (at or after the controller took it)


@pytest.fixture(scope="module")
def held(out):
    return Run(out, _hold)


@pytest.fixture(scope="module")
def slowed(out):
    return Run(out, _slow_down)


def test_engine_adapter_reproduces_simulate_at_constant_speed(tmp_path):
    case = rig_case(_config(tmp_path))
    sim = simulate(case)
    eng = make_engine(case)
    v = case.injection.speed_m_s
    off = offline_run(case, lambda t: eng.l_start_m + v * t * 1e-9, 0, int(sim.t_s[-1] * 1e9))
    t = (sim.t_s * 1e9).astype(np.int64)
    before = sim.injected_length_m < (sim.events.l_h_m or 0.0)
    assert before.sum() > 1000
    np.testing.assert_allclose(off.force_at(t)[before], sim.force_n[before], atol=1e-4)


def test_whole_protocol_force_matches_the_offline_run(plain):
    (outcome,) = plain.result.runs
    for kind in ("tare_done", "inject_start", "withdraw_start", "run_end"):
        assert kind in plain.events
    assert outcome.stop_reason in ("lockup", "target_reached")
    assert plain.events["tare_done"].value == pytest.approx(0.15, abs=0.002)
    assert plain.force.dropped_samples() == 0
    # the injection went past helical initiation into the runaway (the twin's physics)
    assert plain.force.force_n.max() > 0.1
    inject, withdraw, timed = plain.force_errors()
    assert inject < 3.0 and withdraw < 3.0 and timed < 3.0
    # withdrawal: the rod slides back out in tension (P < 0), Eq. 6 with the motion's sign
    # (while the rod is on its way out, from the motion: on a loaded machine the run's
    # end waits for the lagging stream, long after the rod is out)
    t_out = plain.events["withdraw_start"].t_ns
    t = plain.t_true[(plain.t_true > t_out + 1e9)][::10]
    out_l = np.array([plain.length(x) for x in t])
    sliding = t[(out_l > 0.05) & (out_l < plain.length(t_out) - 0.2)]
    assert len(sliding) > 100
    assert np.median(plain.offline.force_at(sliding)) < -0.005


@pytest.mark.slow  # another whole protocol at 4x, the engine live
def test_feed_hold_holds_the_rod_and_the_force_relaxes_without_a_jump(held):
    hold, resume = held.marks["hold"], held.marks["resume"]
    assert held.speed_m_s(resume - 100_000_000) == pytest.approx(0.0, abs=1e-6)
    inject, withdraw, timed = held.force_errors()
    assert inject < 3.0 and withdraw < 3.0 and timed < 3.0
    # The rod stops when the controller's deceleration ends (from its motion, not from
    # when the test saw "Hold:0", which a loaded machine delays).
    t_grid = np.arange(hold, resume, 1_000_000)
    l_grid = np.array([held.length(t) for t in t_grid])
    stop = int(t_grid[np.argmax(l_grid >= l_grid[-1] - 1e-9)])
    off_t, off_p = held.offline.t_ns, held.offline.force_n

    def means_10ms(t0, t1):
        p = off_p[(off_t > t0) & (off_t <= t1)]
        return p[: len(p) // 10 * 10].reshape(-1, 10).mean(axis=1)

    # At the stop: no jump beyond the rod's inertia (Newton: the force changes by m a
    # where the controller's acceleration ends; the 2 m/s^2 ramp of a 0.35 m rod: 7 mN)
    case = held.case
    m_a = case.rod.mass_per_length * held.length(stop) * held.config.injector.acceleration_m_s2
    (last_moving,), (first_at_rest,) = (
        means_10ms(stop - 10**7, stop),
        means_10ms(stop, stop + 10**7),
    )
    assert abs(first_at_rest - last_moving) < 0.005 + m_a
    # at rest: P relaxes smoothly (10 ms means to the resume never step by more than 5 mN)
    means = means_10ms(stop, resume)
    assert len(means) > 40
    assert np.max(np.abs(np.diff(means))) < 0.005
    p = off_p[(off_t > stop) & (off_t < resume)]
    # it settles within what static friction can hold (the straight rod at rest, Eq. 6)
    mu_w_l = case.friction.mu_static_axial * case.rod.weight_per_length * held.length(stop)
    assert np.ptp(p[-100:]) < 0.002
    assert abs(p[-1]) < 1.2 * mu_w_l
    assert held.length(resume) - held.length(stop) == pytest.approx(0.0, abs=1e-7)
    states = dict(zip(held.offline.snapshot_t_ns.tolist(), held.offline.centreline_m))
    # (states at the marks: "stopped" is when the test saw Hold:0, after the stop)
    tip_stop, tip_resume = states[held.marks["stopped"]][0, -1], states[resume][0, -1]
    assert abs(tip_resume - tip_stop) < 1e-3


@pytest.mark.slow  # another whole protocol at 4x, the engine live
def test_speed_change_follows_the_controller(slowed):
    # The speeds the controller made before and after the override (the emulator's motion,
    # every 10 ms). Where the host's stream of segments falls behind on a loaded machine,
    # GRBL slows down to stop within what it holds, as the firmware does: the motion is
    # then slower for a while, never faster, and the twin follows it all the same.
    def speeds(t0, t1):
        return np.array([slowed.speed_m_s(t) for t in range(t0, t1, 10_000_000)])

    t_in, t_out = slowed.events["inject_start"].t_ns, slowed.events["withdraw_start"].t_ns
    before = speeds(t_in + 200_000_000, slowed.marks["override"])
    assert before.max() == pytest.approx(0.2, rel=1e-3)  # at most the commanded speed
    # the ramp takes (0.2 - 0.1) m/s / injector.acceleration_m_s2 = 50 ms
    after = speeds(slowed.marks["applied"] + 100_000_000, t_out)
    assert after.max() == pytest.approx(0.1, rel=1e-3)  # at most half of it from then on
    inject, withdraw, timed = slowed.force_errors()
    assert inject < 3.0 and withdraw < 3.0 and timed < 3.0


def test_frames_show_the_simulated_rod_on_the_way_in_and_out(plain):
    cam = camera_for(plain.config)
    r = plain.case.rod.radius_m
    empty = plain.twin.renderer.render(None)
    tracker = Tracker.from_background_frames(
        [empty], plain.case.pipe.inner_diameter_m, rod_diameter_m=plain.case.rod.diameter_m,
        nominal=cam,
    )  # fmt: skip
    t_out = plain.events["withdraw_start"].t_ns
    by_t = dict(zip(plain.offline.snapshot_t_ns.tolist(), plain.offline.centreline_m))
    phases = {"in": [], "out": []}
    for fr in plain.frames:
        length = plain.length(fr.device_t_ns)
        if not 0.1 < length < 0.9:
            continue
        phases["in" if fr.device_t_ns < t_out else "out"].append(fr)
    amplitude = {}
    for phase, frames in phases.items():
        assert len(frames) > 20
        errors, amp = [], []
        for fr in [frames[i] for i in np.linspace(0, len(frames) - 1, 12).astype(int)]:
            x = by_t[fr.device_t_ns]
            nodes = visible_nodes(x)
            if np.any(np.diff(nodes[0]) <= 0):
                continue  # the rod doubles back in view: one centre per column cannot say
            prof = tracker.track(fr.image)
            if not prof.valid.any() and plain.twin.frames_missed:
                continue  # the camera fell behind on a loaded machine, and the twin said so
            u, v_mid, _ = cam.project_tube(nodes, r)
            cols = np.arange(len(prof.centre_row_px))
            inside = (cols > u.min() + 2) & (cols < u.max() - 2) & prof.valid
            errors.append(prof.centre_row_px[inside] - np.interp(cols[inside], u, v_mid))
            amp.append(np.ptp(v_mid))
        assert len(errors) >= 5
        err = np.concatenate(errors)
        assert len(err) > 1000
        # within 1 px, measured through the tracker: its isolated single-column outliers
        # (typically 0.25-0.5 px; one of about 5 000 columns at 1.51 px in one CI run with
        # the robust along-column tracker) are allowed up to 2 px
        assert np.quantile(np.abs(err), 0.999) < 1.0
        assert np.max(np.abs(err)) < 2.0
        amplitude[phase] = amp
    # on the way out the buckled rod unwinds: the last frames show it straighter
    assert amplitude["out"][-1] < amplitude["out"][0]


def test_frame_renderer_draws_what_the_camera_model_draws(tmp_path):
    config = _config(tmp_path)
    cam = camera_for(config)
    renderer = FrameRenderer(cam, config.case.rod.diameter_m)
    x = np.zeros((3, 60))
    x[0] = np.linspace(-0.005, 0.35, 60)
    x[1] = 0.004 * np.sin(x[0] * 40)
    x[2] = -0.009 + 0.003 * np.cos(x[0] * 25)
    rng = np.random.default_rng(0)
    for nodes in (x, None):
        reference = render_frame(cam, nodes, config.case.rod.diameter_m, rng, noise=0.0)
        mine = np.clip(np.rint(renderer.clean(nodes)), 0, 255).astype(np.uint8)
        assert np.max(np.abs(mine.astype(int) - reference.astype(int))) <= 1
    noisy = renderer.render(x).astype(float) - renderer.clean(x)
    assert np.std(noisy) == pytest.approx(FrameRenderer.NOISE_DN, rel=0.1)


def test_lag_is_reported_when_the_engine_is_throttled(tmp_path):
    config = _config(tmp_path, **{"case.injection.target_length_m": 0.1})
    clock = Clock(speedup=2.0)
    emu, twin = open_live_rig(config, clock, max_real_time_factor=0.5)
    try:
        result = run_test(config, emu.devices, ScriptedOperator())
    finally:
        emu.devices.close()
    with RecordingReader(result.path) as r:
        lags = [e for e in r.events() if e.kind == "twin_lag"]
    assert lags, "no twin_lag event although the engine ran at half real time at 2x"
    values = [e.value for e in lags]
    assert values[0] > LAG_LIMIT_S
    assert values == sorted(values)  # reported again as it doubles
    assert twin.max_lag_s >= values[-1]


@pytest.mark.slow  # another whole protocol at 4x, the engine live
def test_whole_protocol_on_reported_positions(out):
    """Genuine firmware as the controller: the twin driven by the reported positions."""
    run = Run(out, motion="reported", **{"case.injection.target_length_m": 0.6})
    # The engine waits for each report; on a loaded machine it also falls behind the 4x
    # clock (its thread busy all the time): either way the lag is told, never hidden.
    lags = [e.value for e in run.all_events if e.kind == "twin_lag"]
    if run.twin.max_lag_s > 2 * LAG_LIMIT_S:
        assert lags and max(lags) > run.twin.max_lag_s / 2
    inject, withdraw, timed = run.force_errors()
    assert inject < 3.0 and withdraw < 3.0 and timed < 3.0
    # the twin went in and out with the reported motion (its stamps: the next test)
    t = run.t_true[:: max(1, len(run.t_true) // 200)]
    reported = np.array([run.twin.motion.length_m(int(x)) for x in t])
    assert reported.max() > 0.55 and reported[-1] < 1e-3


def test_reported_positions_give_the_motion(tmp_path):
    """Genuine firmware: the twin follows the machine positions the driver receives."""
    config = _config(tmp_path, **{"camera.enabled": False})
    clock = Clock(speedup=SPEEDUP)
    emu, _ = open_live_rig(config, clock)
    try:
        motion = ReportedMotion(emu.devices.injector.driver, MASTER)
        inj = emu.devices.injector
        inj.move(0.2, 0.2)
        t0 = clock.now_ns()

        rtt = {}  # report stamp -> its round trip

        def poll() -> bool:
            st = inj.status()
            rtt[st.t_ns] = st.round_trip_ns
            motion.poll()
            return st.state == "Idle" and clock.now_ns() > t0 + 500_000_000

        _wait_until(poll)
        t_end = motion.known_until_ns()
        ts = np.linspace(t0 + 50_000_000, t_end - 50_000_000, 200).astype(np.int64)
        reported = np.array([motion.length_m(int(t)) for t in ts])
        true = np.array([emu.grbl.axis_mm(MASTER, int(t)) * 1e-3 for t in ts])
    finally:
        emu.devices.close()
    # A report is stamped mid round trip: off by at most half of it at 0.2 m/s (under load
    # a round trip takes up to hundreds of ms of rig time), so between two reports the
    # motion is off by at most that of the longer round trip, plus the chord's error in
    # the 2 m/s^2 ramps (a gap^2 / 8); with short round trips a fraction of a millimetre.
    stamps = np.array(sorted(rtt), dtype=np.int64)
    trip = np.array([rtt[s] for s in stamps]) * 1e-9
    i = np.clip(np.searchsorted(stamps, ts), 1, len(stamps) - 1)
    gap = (stamps[i] - stamps[i - 1]) * 1e-9
    a = config.injector.acceleration_m_s2
    bound = 0.2 * np.maximum(trip[i - 1], trip[i]) / 2 + a * gap**2 / 8 + 1e-4
    err = np.abs(reported - true)
    assert np.all(err < bound)
    assert true.max() > 0.15
