"""`lockup rig check` and `lockup rig run` against the emulated devices."""

import subprocess
import sys

import pytest
from cli_run import lockup

from sim.cli import main
from sim.recording import RecordingReader


@pytest.mark.realtime
def test_check_lists_devices_and_self_tests(capsys):
    assert main(["rig", "check", "--emulated", "--speedup", "4", "--self-test-s", "0.5"]) == 0
    out = capsys.readouterr().out
    for text in ("firmware", "Grbl 1.1h", "emu-1.0", "gain_n_per_count", "self-test:", "0 dropped"):
        assert text in out
    assert "load cell   " in out and "camera      " in out


@pytest.mark.realtime
def test_run_writes_a_recording(tmp_path, capsys):
    path = tmp_path / "t.mcap"
    args = ["rig", "run", "--emulated", "--speedup", "10", "--yes", "--runs", "1",
            "--set", "protocol.tare_s=1", "--set", "case.injection.target_length_m=0.2",
            "--set", "camera.width_px=160", "--set", "camera.height_px=48",
            "--output", str(path)]  # fmt: skip
    assert main(args) == 0
    out = capsys.readouterr().out
    assert f"recording: {path}" in out and "run 1: target_reached at 0.200 m" in out
    kinds = [e.kind for e in RecordingReader(path).events()]
    assert kinds.count("run_start") == 1 and kinds.count("run_end") == 1


@pytest.mark.slow  # two runs of the live twin at real time (22 s)
@pytest.mark.realtime
def test_virtual_run_locks_up_and_withdraws(tmp_path, capsys):
    """`lockup rig run --virtual`: any rig configuration on the simulator-driven devices."""
    path = tmp_path / "v.mcap"
    # The live twin computes the physics during the test, in real time: past the first
    # self-contact the engine's rod-rod contact halves its capacity (about 3 rig s per CPU
    # s at D = 21.7 mm), so at 2x on a loaded machine it fell seconds behind, the rig saw
    # the lock-up and the 4 N force limit that late and drove the rod on until the engine
    # blew up at the injector (strain 0.5, P near 5 N). At 1x it has a margin of 3.
    args = ["rig", "run", "--virtual", "--speedup", "1", "--yes", "--runs", "2",
            "--set", "protocol.tare_s=1", "--set", "case.injection.speed_m_s=0.2",
            "--set", "protocol.withdraw_speed_m_s=0.2",
            "--set", "case.pipe.inner_diameter_m=0.012",
            "--set", "camera.width_px=160", "--set", "camera.height_px=48",
            "--output", str(path)]  # fmt: skip
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "run 1: lockup at" in out and "run 2: lockup at" in out
    with RecordingReader(path) as r:
        assert r.metadata["run"]["source"] == "virtual-rig"
        kinds = [e.kind for e in r.events()]
    assert kinds.count("lockup") == 2 and kinds.count("withdraw_start") == 2


def test_errors_are_one_line():
    cases = [
        (["--set", "case.injection.target_length_m=3"], "the pipe's length and the spool's"),
        (["--speedup", "5"], "real hardware runs at 1"),
        ([], "injector.port is not set"),
    ]
    for i, (extra, message) in enumerate(cases):
        if i == 0:  # through the interpreter once, then in-process (the same main())
            r = subprocess.run(
                [sys.executable, "-m", "sim.cli", "rig", "check", *extra],
                capture_output=True, text=True, timeout=60,
            )  # fmt: skip
        else:
            r = lockup("rig", "check", *extra)
        assert r.returncode == 2, r.stderr
        assert message in r.stderr and r.stderr.count("\n") == 1, r.stderr
