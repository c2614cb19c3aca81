"""The virtual rig end to end: the rig software, unchanged, on devices whose physics is
the simulator (issue 5)."""

import numpy as np
import pytest

from analysis.force_events import force_curve
from analysis.tracking import Tracker
from rig.clock import Clock
from rig.protocol import ScriptedOperator, run_test
from rig.virtual import SimulationPhysics, camera_for, open_playback_rig, simulate_for
from sim.model import FRAME_RATE_HZ
from sim.recording import RecordingReader
from sim.recording.simulated import visible_nodes
from twin.demo import demo_config

pytestmark = pytest.mark.realtime  # the protocol at 4x on emulated devices: the serial pass


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    out = tmp_path_factory.mktemp("virtual")
    return demo_config(21.7e-3, runs=1, output_dir=out).with_overrides({
        "protocol.tare_s": 1.0,
        "protocol.settle_s": 0.1,
        "case.injection.speed_m_s": 0.2,
        "camera.width_px": 640,
        "camera.height_px": 128,
    })  # fmt: skip


@pytest.fixture(scope="module")
def simulation(config):
    return simulate_for(config)


@pytest.fixture(scope="module")
def recording(config, simulation):
    emu = open_playback_rig(config, Clock(speedup=4.0), result=simulation)
    try:
        result = run_test(config, emu.devices, ScriptedOperator())
    finally:
        emu.devices.close()
    return result, emu


def test_recording_has_gap_free_force_frames_at_rate_and_events(recording):
    recording, _ = recording
    (outcome,) = recording.runs
    assert outcome.stop_reason in ("lockup", "target_reached")
    with RecordingReader(recording.path) as r:
        assert r.metadata["run"]["source"] == "virtual-rig"
        f = r.force()
        assert f.dropped_samples() == 0
        assert np.all(np.diff(f.seq.astype(np.int64)) == 1)
        spacing_ms = np.diff(f.t_ns) * 1e-6
        assert np.median(spacing_ms) == pytest.approx(1.0, abs=0.01)
        frames = list(r.frames(decode=False))
        stamps = np.array([fr.device_t_ns for fr in frames], dtype=np.int64)
        assert len(set(stamps.tolist())) == len(frames)  # each frame has its own stamp
        rate = (len(frames) - 1) / ((stamps[-1] - stamps[0]) * 1e-9)
        assert rate == pytest.approx(FRAME_RATE_HZ, rel=2e-3)
        kinds = [e.kind for e in r.events()]
    for kind in ("run_start", "tare_done", "inject_start", "withdraw_start", "run_end"):
        assert kind in kinds


def test_force_channel_reproduces_the_simulation(recording, simulation, config):
    recording, emu = recording
    with RecordingReader(recording.path) as r:
        f = r.force()
        ev = {e.kind: e for e in r.events()}
    t_inject = ev["inject_start"].t_ns
    # the tare found the emulated slack-loop tension (0.15 N), and the rig subtracts it
    assert ev["tare_done"].value == pytest.approx(0.15, abs=0.002)
    # Each sample at its true time (the DAQ's sequence number) against the injected length
    # the emulator's motion had then: the recorded injector channel is stamped mid round
    # trip, which a loaded machine stretches to many ms (mm at 0.2 m/s x 4), enough to
    # shift P(l)'s sharp features by a bin (its own accuracy: tests/test_live_twin.py).
    t_true = emu.daq.sample_time_ns(f.seq.astype(np.int64))
    axis = config.injector.master_axis
    t_l = t_true[::10]
    l_true = np.array([emu.grbl.axis_mm(axis, int(t)) * 1e-3 for t in t_l])
    rec = force_curve(t_true, f.force_n, t_l, l_true, bin_m=0.01,
                      t0_ns=t_inject, t1_ns=ev["withdraw_start"].t_ns)  # fmt: skip
    t_sim = (simulation.t_s * 1e9).astype(np.int64)
    sim = force_curve(t_sim, simulation.force_n, t_sim, simulation.injected_length_m, bin_m=0.01)
    l_stop = min(rec.l_m[-1], sim.l_m[-1]) - 0.02
    grid = np.arange(0.05, l_stop, 0.01)
    diff = np.interp(grid, rec.l_m, rec.P_n) - np.interp(grid, sim.l_m, sim.P_n)
    # sensor noise 3 mN and 10 mN steps (0.01 N resolution) over ~50 samples a bin
    straight = grid < 0.8 * simulation.events.l_h_m
    assert np.sqrt(np.mean(diff[straight] ** 2)) < 0.003
    assert abs(np.mean(diff[straight])) < 0.0015


def test_rendered_frames_match_the_simulated_centreline(config, simulation):
    cam = camera_for(config)
    physics = SimulationPhysics(simulation, cam, seed=1)
    tracker = Tracker.from_background_frames(
        [physics.frame(0, 0.0)], config.case.pipe.inner_diameter_m,
        rod_diameter_m=config.case.rod.diameter_m, nominal=cam,
    )  # fmt: skip
    r = config.case.rod.radius_m
    errors = []
    for i in np.linspace(20, len(simulation.snapshot_length_m) - 1, 8).astype(int):
        nodes = visible_nodes(simulation.centreline_m[i])
        if np.any(np.diff(nodes[0]) <= 0):
            # past lock-up (the engine runs numerics.lockup_overrun_m on, through rod-rod
            # contact) the rod doubles back in view: one centre per column cannot say
            continue
        image = physics.frame(0, float(simulation.snapshot_length_m[i]))
        prof = tracker.track(image)
        u, v_mid, _ = cam.project_tube(nodes, r)
        cols = np.arange(len(prof.centre_row_px))
        inside = (cols > u.min() + 2) & (cols < u.max() - 2) & prof.valid
        truth = np.interp(cols[inside], u, v_mid)
        errors.append(prof.centre_row_px[inside] - truth)
    assert len(errors) >= 5
    err = np.concatenate(errors)
    assert len(err) > 1000
    assert np.max(np.abs(err)) < 1.0
    assert np.sqrt(np.mean(err**2)) < 0.3
