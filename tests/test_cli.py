"""The `lockup` command: subcommand discovery, theory output, one-line errors."""

import json
import subprocess
import sys

import pytest
from cli_run import lockup

from sim.cli import main


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_help_lists_subcommands():
    r = run("--help")
    assert r.returncode == 0
    assert "theory" in r.stdout


def test_theory_json_keys_are_paper_symbols(capsys):
    assert main(["theory", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("l_h", "l_l", "P_s", "P_h", "lambda", "xi_dr", "xi_r", "eta", "mu", "nu", "phi"):
        assert key in data
    assert data["l_h"] == pytest.approx(0.649, rel=2e-3)


def test_theory_table_and_overrides(capsys):
    assert main(["theory", "--pipe-diameter", "0.0185", "--set", "friction.dynamic=0.43"]) == 0
    out = capsys.readouterr().out
    assert "helical initiation length l_h (Eq. 7)" in out
    assert "mu = 0.43" in out


def test_config_file(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text("name = 'mine'\n[pipe]\ninner_diameter_m = 0.0217\n")
    assert main(["theory", "--config", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["dr"] == pytest.approx(9.27e-3)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--pipe-diameter", "0.003"], "pipe.inner_diameter_m = 0.003"),
        (["--speed", "0.5"], "injection.speed_m_s = 0.5: allowed range (0, 0.2]"),
        (["--set", "rod.colour=red"], "rod.colour: unknown key"),
        (["--set", "oops"], "expected SECTION.FIELD=VALUE"),
        (["--preset", "nope"], "preset 'nope': unknown"),
    ],
)
def test_errors_are_one_line(args, message):
    r = lockup("theory", *args)  # in-process; `--help` and `review` go through the interpreter
    assert r.returncode == 2
    assert message in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


# -- exit status: 0 success, 1 the work failed, 2 usage or invalid input, 130 interrupted --


def test_exit_code_per_kind_of_error():
    import errno

    from analysis.errors import AnalysisError, CalibrationError
    from rig.errors import GrblAlarm, LinkLost, SafetyStop
    from sim.errors import ConfigError, RecordingError, SimulationError, exit_code_for

    assert exit_code_for(ConfigError("x")) == 2
    assert exit_code_for(RecordingError("corrupt file")) == 2
    assert exit_code_for(RecordingError("unreadable mid-way", exit_code=1)) == 1
    assert exit_code_for(AnalysisError("x")) == 2 and exit_code_for(CalibrationError("x")) == 2
    assert exit_code_for(SimulationError("blow-up")) == 1
    assert exit_code_for(SafetyStop("force limit")) == 1
    assert exit_code_for(LinkLost("x")) == 1 and exit_code_for(GrblAlarm(1)) == 1
    assert exit_code_for(KeyboardInterrupt()) == 130
    assert exit_code_for(FileNotFoundError("x")) == 2 and exit_code_for(PermissionError()) == 2
    assert exit_code_for(OSError(errno.ENOSPC, "No space left on device")) == 1
    assert exit_code_for(ValueError("a bug")) is None  # its traceback is shown


@pytest.fixture
def one_command(monkeypatch):
    """`lockup boom`: a command whose handler does what the test says."""
    import argparse

    import sim.cli

    def use(handler):
        def parser():
            p = argparse.ArgumentParser(prog="lockup")
            sub = p.add_subparsers(dest="command", required=True)
            sub.add_parser("boom").set_defaults(handler=handler)
            return p

        monkeypatch.setattr(sim.cli, "build_parser", parser)

    return use


def _raise(exc):
    def handler(args):
        raise exc

    return handler


def test_main_maps_errors_to_distinct_codes_in_one_line(one_command, capsys):
    from rig.errors import SafetyStop
    from sim.errors import ConfigError, SimulationError

    for exc, code in [
        (ConfigError("rod.diameter_m = 0: allowed range (0, 0.1]"), 2),
        (SimulationError("blow-up at t = 1 s:\nlower numerics.dt_safety"), 1),
        (SafetyStop("force 5 N beyond loadcell.force_limit_n = 4 N"), 1),
        (FileExistsError("out.mcap exists"), 2),
        (KeyboardInterrupt(), 130),
    ]:
        one_command(_raise(exc))
        assert main(["boom"]) == code, exc
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("lockup boom: "), err
    one_command(lambda args: 0)
    assert main(["boom"]) == 0
    with pytest.raises(SystemExit) as usage:
        main(["boom", "--no-such-option"])
    assert usage.value.code == 2


def test_sigterm_is_an_interruption(one_command, capsys):
    import os
    import signal
    import threading

    def handler(args):
        os.kill(os.getpid(), signal.SIGTERM)
        threading.Event().wait(10)  # the signal interrupts this wait
        return 0

    one_command(handler)
    before = signal.getsignal(signal.SIGTERM)
    assert main(["boom"]) == 130
    assert capsys.readouterr().err == "lockup boom: interrupted\n"
    assert signal.getsignal(signal.SIGTERM) == before


def test_review_run_is_the_number_the_table_prints(tmp_path):
    from test_pipeline import make_recording

    from analysis.cli import run_position
    from analysis.pipeline import analyse

    path = tmp_path / "two.mcap"
    make_recording(path, view=None, shapes=False, runs=2, l_end_m=0.3)
    assert run_position(str(path), None) == 0
    for number in (0, 1):
        title = analyse(path, run=run_position(str(path), number), video=False).title()
        assert f": run {number} (" in title
    r = run("review", str(path), "--run", "7", "-o", str(tmp_path / "x.rrd"))
    assert r.returncode == 2 and "--run 7" in r.stderr and "runs 0, 1" in r.stderr
    assert r.stderr.count("\n") == 1
