"""`lockup rig run` with genuine GRBL 1.1h (grbl-sim) as the injector controller, the load
cell and camera emulated: ten runs without a false stop, and a host killed with -9 in the
middle of an injection leaves at most the streamed window to run on.

The firmware runs at real time (grbl-sim cannot keep up with a faster clock on a small
machine), so the case locks up early: a wide, rough pipe (D = 0.1 m, mu = 1: the closed
form's lock-up at 0.159 m), injected and withdrawn at 0.2 m/s.
"""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial
from waiting import wait_until

from rig.config import InjectorConfig
from sim.cli import main
from sim.recording import RecordingReader

pytest_plugins = ["grbl_targets"]

# Latencies and stops against the wall clock: alone, in the serial pass (tests/conftest.py).
pytestmark = pytest.mark.realtime

# loadcell.stall_distance_m: 5 mm is 25 ms at 0.2 m/s, and on a loaded 2-core test machine (load
# average 10 seen) the emulated DAQ misses 250 ms; these tests are about GRBL (the stall rule has
# its own test in test_rig_stall.py). The emulated DAQ is a thread of the host's process: a loaded
# machine (load average 12) once starved it for 0.7 s, a stall of the emulator, not of GRBL.
SHORT_LOCKUP = """
[loadcell]
stall_distance_m = 0.1
stall_timeout_s = 5.0
[protocol]
tare_s = 0.2
settle_s = 0.1
withdraw_speed_m_s = 0.2
output_dir = "{out}"
[camera]
width_px = 160
height_px = 48
[case.pipe]
inner_diameter_m = 0.1
[case.friction]
dynamic = 1.0
[case.injection]
speed_m_s = 0.2
target_length_m = 0.5
"""


def _rig_toml(tmp_path: Path, port: str, extra: str = SHORT_LOCKUP) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(f'name = "genuine"\n[injector]\nport = "{port}"\n' + extra.format(out=tmp_path))
    return path


_MPOS = re.compile(r"<(\w+(?::\d)?)\|MPos:([-\d.]+),([-\d.]+),([-\d.]+)\|FS:(\d+)")


def _reports(lines):
    """(t, state, y_mm, feed) of every status report in a log of GRBL's lines."""
    out = []
    for t, line in lines:
        m = _MPOS.match(line)
        if m:
            out.append((t, m.group(1), float(m.group(3)), float(m.group(5))))
    return out


@pytest.mark.slow  # ten protocol runs of real time (the firmware's own clock): 25 s
def test_ten_runs_on_genuine_grbl_without_a_false_stop(genuine, tmp_path, capsys):
    cfg = _rig_toml(tmp_path, genuine.device_path)
    path = tmp_path / "ten.mcap"
    args = ["rig", "run", "--config", str(cfg), "--yes", "--runs", "10", "--output", str(path),
            "--devices", "injector=real,loadcell=emulated,camera=emulated"]  # fmt: skip
    assert main(args) == 0
    out = capsys.readouterr().out
    for i in range(1, 11):
        assert f"run {i}: lockup at" in out, out
    with RecordingReader(path) as r:
        events = r.events()
        assert r.metadata["run"]["source"] == "emulated"
        assert "Grbl 1.1h" in r.metadata["calibration"]["injector.firmware"]
    kinds = [e.kind for e in events]
    assert kinds.count("lockup") == 10 and kinds.count("withdraw_start") == 10
    assert kinds.count("run_end") == 10 and "safety_stop" not in kinds
    lockups = [e.value for e in events if e.kind == "lockup"]
    assert all(0.1 < v < 0.165 for v in lockups), lockups  # the closed form: 0.159 m
    # Withdrawn after every run: the firmware's own last report is back at the origin.
    final = genuine.sim.query()
    assert final is not None and final.startswith("<Idle|")
    assert abs(float(_MPOS.match(final).group(3))) < 0.05


def test_kill_9_mid_injection_stops_the_rod_within_the_window(genuine, tmp_path):
    window_mm = InjectorConfig().stream_window_m * 1e3
    extra = SHORT_LOCKUP.replace("dynamic = 1.0", "dynamic = 0.54").replace(
        "target_length_m = 0.5", "target_length_m = 1.5"
    )  # lock-up near 0.3 m: far beyond where the host dies
    cfg = _rig_toml(tmp_path, genuine.device_path, extra)
    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    host = subprocess.Popen(
        [sys.executable, "-m", "sim.cli", "rig", "run", "--config", str(cfg), "--yes",
         "--runs", "1", "--devices", "injector=real,loadcell=emulated,camera=emulated"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    sim = genuine.sim

    def injecting() -> bool:  # the host's own polls show the injection under way
        reps = _reports(sim.lines[-50:])
        assert host.poll() is None, host.stderr.read().decode()  # type: ignore[union-attr]
        return bool(reps) and reps[-1][1] == "Run" and reps[-1][2] > 100

    try:
        wait_until(injecting, 60, "the injection to start")
        os.kill(host.pid, signal.SIGKILL)
        t_kill = time.monotonic()
        host.wait(10)
    finally:
        if host.poll() is None:
            host.kill()
    sim.host_writes = False  # nobody reads the host's port any more
    before = [r for r in _reports(sim.lines) if r[0] <= t_kill]
    t_last, _, y_kill, _ = before[-1]
    # The firmware's own feed (FS: the vector feed of both axes) while streaming, for the
    # log; its ripple depends on the host keeping up in real time, so benchmarks/ measure it.
    cruise = [r[3] for r in before if r[1] == "Run" and r[2] > 30]
    commanded = 0.2 * 60e3 * 2**0.5
    assert len(cruise) > 10  # the host streamed on for a while before it died
    ripple = max(abs(f - commanded) for f in cruise) / commanded
    # After the host died: the queued motion runs out, then the firmware stands still.
    last = wait_until(
        lambda: (st := sim.query()) is not None and st.startswith("<Idle|") and st,
        5, "the motors to stop", poll_s=0,
    )  # fmt: skip
    y_end = float(_MPOS.match(last).group(3))
    y_at_kill = y_kill + 200.0 * (t_kill - t_last)  # the last report, moved on at 0.2 m/s
    travel = y_end - y_at_kill
    print(
        f"\nkill -9 at {y_at_kill:.1f} mm: the rod ran on {travel:.1f} mm (window "
        f"{window_mm:g} mm); feed while streaming within {ripple:.1%} of the commanded"
    )
    assert y_end >= y_kill and travel <= 25.0
    assert y_end < 1000  # nowhere near the 1.5 m the host had asked for


def test_rig_check_fails_on_a_controller_locked_by_homing(genuine, tmp_path, capsys):
    raw = serial.Serial(genuine.device_path, 115200, timeout=0.5)
    raw.write(b"$22=1\n")
    assert genuine.sim.wait_line(lambda ln: ln == "ok", 2.0) is not None
    raw.close()
    genuine.power_cycle()  # homing enabled: GRBL powers up in Alarm, without an ALARM line
    cfg = _rig_toml(tmp_path, genuine.device_path)
    args = ["rig", "check", "--config", str(cfg), "--self-test-s", "0.2",
            "--devices", "injector=real,loadcell=emulated,camera=emulated"]  # fmt: skip
    assert main(args) != 0
    err = capsys.readouterr().err
    assert "in Alarm at power-up: homing is enabled ($22=1)" in err and err.count("\n") == 1
