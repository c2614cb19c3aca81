"""The `lockup` command: subcommand discovery, theory output, one-line errors."""

import json
import subprocess
import sys

import pytest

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
    r = run("theory", *args)
    assert r.returncode == 2
    assert message in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
