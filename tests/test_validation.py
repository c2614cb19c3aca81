"""Regression tests for every defect of issue 11: no file destroyed or faked,
every bad input refused up front with one line, values in range that work."""

import math
import os
import signal
import tomllib
import types
from pathlib import Path

import numpy as np
import pytest

from rig.config import RigConfig
from sim.cli import main
from sim.engine import simulate
from sim.engine.stability import TRUE_FRACTION, step_limit
from sim.engine.symptoms import StepMonitor
from sim.errors import ConfigError, SimulationError
from sim.presets import DEFAULT
from sim.recording import RecordingReader
from sim.recording.files import part_path
from sim.study.runner import run_case
from sim.study.spec import load_spec

SAMPLE = Path(__file__).resolve().parent.parent / "recordings" / "sample-sim-D12.mcap"
SMALL = ["--set", "injection.target_length_m=0.2", "--set", "numerics.element_length_m=0.01",
         "--no-progress"]  # fmt: skip


def one_line(capsys, rc, expect):
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert expect in err, err
    return err


# -- files are never destroyed or faked ---------------------------------------------------


@pytest.mark.parametrize("command", ["replay", "review"])
def test_rrd_output_over_the_input_is_refused(tmp_path, capsys, command):
    src = tmp_path / "v.mcap"
    src.write_bytes(SAMPLE.read_bytes())
    before = src.read_bytes()
    one_line(capsys, main([command, str(src), "-o", str(src)]), "is the input file")
    assert src.read_bytes() == before
    (tmp_path / "old.rrd").write_bytes(b"keep")
    one_line(capsys, main([command, str(src), "-o", str(tmp_path / "old.rrd")]), "exists")
    assert (tmp_path / "old.rrd").read_bytes() == b"keep"
    one_line(capsys, main([command, str(src), "-o", str(tmp_path / "x.mcap")]), "wrong file type")
    one_line(
        capsys, main([command, str(src), "-o", str(tmp_path / "no" / "x.rrd")]), "does not exist"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.rrd", "v.mcap"]


def test_replay_of_a_damaged_recording_leaves_no_partial_rrd(tmp_path, capsys):
    blob = bytearray(SAMPLE.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    src = tmp_path / "bad.mcap"
    src.write_bytes(bytes(blob))
    one_line(capsys, main(["replay", str(src)]), "corrupt")
    assert [p.name for p in tmp_path.iterdir()] == ["bad.mcap"]


def test_default_rrd_name_is_numbered_not_overwritten(tmp_path, capsys):
    src = tmp_path / "v.mcap"
    src.write_bytes(SAMPLE.read_bytes())
    (tmp_path / "v.rrd").write_bytes(b"keep")
    assert main(["replay", str(src)]) == 0
    assert "v-1.rrd" in capsys.readouterr().out
    assert (tmp_path / "v.rrd").read_bytes() == b"keep" and (tmp_path / "v-1.rrd").exists()


@pytest.mark.parametrize(
    ("make", "expect"),
    [
        (lambda d: d / "exists.npz", "exists; refusing to overwrite"),
        (lambda d: d, "is a directory"),
        (lambda d: d / "missing" / "run.npz", "does not exist"),
        (lambda d: d / "run.csv", "wrong file type"),
        (lambda d: d / "case.toml", "is the input file"),
    ],
)
def test_simulate_output_is_checked_before_any_work(tmp_path, capsys, monkeypatch, make, expect):
    (tmp_path / "exists.npz").write_bytes(b"keep")
    (tmp_path / "case.toml").write_text(DEFAULT.to_toml())

    def no_work(*_a, **_k):
        raise AssertionError("simulated before checking -o")

    monkeypatch.setattr("sim.engine.simulate", no_work)
    argv = ["simulate", "--config", str(tmp_path / "case.toml"), "-o", str(make(tmp_path))]
    one_line(capsys, main(argv), expect)
    assert (tmp_path / "exists.npz").read_bytes() == b"keep"


def test_simulate_npz_is_published_atomically(tmp_path, capsys):
    out = tmp_path / "run.npz"
    assert main(["simulate", *SMALL, "-o", str(out)]) == 0
    assert out.exists() and not part_path(out).exists()
    with np.load(out) as data:
        assert data["t_s"].size > 0


def _signal_during_engine(monkeypatch, sig):
    real = simulate

    def wrapped(case, *, stop=None, **kw):
        def stop_and_signal(t, length):
            if t > 0.5:
                os.kill(os.getpid(), sig)
            return stop(t, length)

        return real(case, stop=stop_and_signal, **kw)

    monkeypatch.setattr("sim.engine.simulate", wrapped)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_interrupted_simulation_stays_part_and_says_so(tmp_path, capsys, monkeypatch, sig):
    _signal_during_engine(monkeypatch, sig)
    out = tmp_path / "run.mcap"
    argv = ["simulate", *SMALL, "--set", "injection.target_length_m=0.3", "-o", str(out)]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 130 and err.count("\n") == 1, err
    assert "run.mcap.part" in err and "lockup recover" in err
    assert not out.exists() and part_path(out).exists()
    with RecordingReader(part_path(out)) as r:
        assert r.interrupted is not None
        assert r.metadata["run"]["stop_reason"] == "interrupted"
        assert "incomplete" in r.metadata["run"]["engine.interrupted"]
    assert main(["recover", str(part_path(out))]) == 0
    assert "interrupted" in capsys.readouterr().out and out.exists()


def test_interrupted_npz_stays_part(tmp_path, capsys, monkeypatch):
    _signal_during_engine(monkeypatch, signal.SIGTERM)
    out = tmp_path / "run.npz"
    argv = ["simulate", *SMALL, "--set", "injection.target_length_m=0.3", "-o", str(out)]
    assert main(argv) == 130
    assert "run.npz.part" in capsys.readouterr().err
    assert not out.exists()
    with np.load(part_path(out)) as data:
        assert "interrupted" in str(data["metadata_json"])


def test_writer_api_refuses_non_numbers(tmp_path):
    from sim.errors import RecordingError
    from sim.recording import RecordingWriter

    with RecordingWriter(tmp_path / "w.mcap") as w:
        with pytest.raises(RecordingError, match="force: not arrays of numbers"):
            w.force(["a"], [0], [0], [0.0])
        with pytest.raises(RecordingError, match="injector: not a valid status report"):
            w.injector("soon", 0.1, 0.0, 0.0, "Run")
        with pytest.raises(RecordingError, match="event: not a valid event"):
            w.event(1, "note", value="big")


def test_json_has_no_infinity(capsys):
    assert main(["theory", "--mu", "0", "--json"]) == 0
    import json

    data = json.loads(capsys.readouterr().out)  # strict JSON: no Infinity
    assert data["l_h"] is None


def test_interrupt_while_writing_the_recording(tmp_path, capsys, monkeypatch):
    import sim.camera

    real, calls = sim.camera.render_frame, []

    def render(*a, **k):
        calls.append(1)
        if len(calls) == 5:
            os.kill(os.getpid(), signal.SIGINT)
        return real(*a, **k)

    monkeypatch.setattr(sim.camera, "render_frame", render)
    out = tmp_path / "run.mcap"
    assert main(["simulate", *SMALL, "-o", str(out)]) == 130
    assert "run.mcap.part" in capsys.readouterr().err
    assert not out.exists()
    with RecordingReader(part_path(out)) as r:
        assert "interrupted" in r.interrupted["reason"]


# -- every input validated with its type ---------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("[protocol]\nruns = 2.5", "protocol.runs = 2.5: must be an integer"),
        (
            '[injector]\nwrite_settings = "no"',
            "injector.write_settings = 'no': must be true or false",
        ),
        ("[injector]\nbaud = 9600.7", "injector.baud = 9600.7: must be an integer"),
        ("[injector]\nport = 5", "injector.port = 5: must be a string"),
        ('[camera]\nenabled = "false"', "camera.enabled = 'false': must be true or false"),
        ("[loadcell]\ncalibration = [[1, 'a'], [2, 3]]", "loadcell.calibration"),
    ],
)
def test_rig_config_types(text, expect):
    with pytest.raises(ConfigError, match=expect.replace("(", r"\(").replace("[", r"\[")):
        RigConfig.from_dict(tomllib.loads(text))


@pytest.mark.parametrize(
    ("content", "expect"),
    [
        (b"rod = 5\n", "rod = 5: must be a table"),
        (b"[[rod]]\ndiameter_m = 1\n", "must be a table [rod]"),
        (b"pipe = 'glass'\n", "pipe = 'glass': must be a table"),
        (b"\xff\xfe[rod]\n", "not a UTF-8 text file"),
        (b"[rod]\ndiameter_m = 1" + b"0" * 400 + b"\n", "(401 chars)"),
        (b"[rod]\nyoungs_modulus_pa = 1e308\n", "rod.youngs_modulus_pa = 1e+308: allowed range"),
        (b"[numerics]\nseed = 18446744073709551616\n", "numerics.seed = 18446744073709551616"),
        (b"name = 5\n", "name = 5: must be a string"),
    ],
)
def test_case_file_types(tmp_path, capsys, content, expect):
    path = tmp_path / "case.toml"
    path.write_bytes(content)
    one_line(capsys, main(["theory", "--config", str(path)]), expect)


@pytest.mark.parametrize(
    ("option", "expect"),
    [
        ("pipe.length_m=2_4", "pipe.length_m = '2_4': must be a number"),
        ("numerics.stop_at_lockup=no", "must be true or false"),
        ("numerics.element_length_m=10", "numerics.element_length_m = 10.0: allowed range"),
        ("numerics.element_length_m=0.5", "a quarter of the buckling wavelength"),
        ("numerics.force_rate_hz=1e12", "numerics.force_rate_hz = 1000000000000.0"),
        ("numerics.material_damping_s=1e6", "numerics.material_damping_s = 1000000.0"),
    ],
)
def test_set_values(capsys, option, expect):
    one_line(capsys, main(["theory", "--set", option]), expect)


@pytest.mark.parametrize(
    ("option", "expect"),
    [
        ("numerics.element_length_m=1e-6", "allowed up to 200000"),
        ("numerics.dt_s=1e-15", "this run would take"),
        ("numerics.dt_s=5e-5", "above it results go silently wrong"),
        ("numerics.dt_safety=0.6", "numerics.dt_safety = 0.6: allowed range (0, 0.55]"),
    ],
)
def test_values_that_cannot_run_are_refused_before_allocating(capsys, option, expect):
    one_line(capsys, main(["simulate", "--no-progress", "--set", option]), expect)


@pytest.mark.parametrize(
    ("spec", "expect"),
    [
        ("base = 5", "base = 5: must be a string"),
        ("grid = 5", "grid = 5: must be a table"),
        ("seeds = 5", "seeds = 5: must be a list"),
        ("case = [5]", "case.0 = 5: must be a table"),
        ("[[case]]\nxi_r = 'x'\nxi_dr = 0.03", "xi_r = 'x': must be a number"),
        (
            "[grid]\n'pipe.inner_diameter_m' = ['a']",
            "pipe.inner_diameter_m = 'a': must be a number",
        ),
    ],
)
def test_study_spec_types(tmp_path, capsys, spec, expect):
    path = tmp_path / "s.toml"
    path.write_text(spec + "\n")
    one_line(capsys, main(["study", str(path), "--dry-run"]), expect)


def test_directory_as_spec(tmp_path, capsys):
    one_line(capsys, main(["study", str(tmp_path), "--dry-run"]), "cannot read the spec")


def test_frictionless_works(capsys):
    assert main(["theory", "--mu", "0"]) == 0
    assert "frictionless" in capsys.readouterr().out
    assert main(["simulate", "--mu", "0", *SMALL, "--json"]) == 0
    assert '"stop_reason": "target_length"' in capsys.readouterr().out


def test_one_failing_case_gives_an_error_row(monkeypatch):
    sc = load_spec("fig4").expand()[0]

    def broken(*_a, **_k):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr("sim.engine.simulate", broken)
    row = run_case(sc)
    assert row["key"] == sc.key and row["error"] == "ZeroDivisionError: float division by zero"


# -- the time step -----------------------------------------------------------------------


def test_dt_beyond_the_measured_bound_is_refused():
    lim = step_limit(DEFAULT).dt_crit_s
    ok = DEFAULT.with_overrides({"numerics.dt_s": 0.99 * TRUE_FRACTION * lim})
    from sim.engine.stability import choose_dt

    assert choose_dt(ok) == pytest.approx(0.99 * TRUE_FRACTION * lim)
    with pytest.raises(ConfigError, match="results go silently wrong"):
        choose_dt(DEFAULT.with_overrides({"numerics.dt_s": 0.6 * lim}))


def _fake_stepper(case, om_value=0.0, penetration=0.0, t=1.0):
    """A stand-in for the engine's stepper with what the monitor reads (both the
    flat-array and the named-counter forms of the penetration)."""
    from sim.engine import kernels as K

    n = 20
    props = types.SimpleNamespace(
        inertia=np.full((3, n), 1e-12), mass=np.full(n + 1, 1e-4), l0=np.full(n, 0.005)
    )
    x = np.zeros((3, n + 1))
    x[0] = np.arange(n + 1) * 0.005
    state = types.SimpleNamespace(om=np.full((3, n), om_value), x=x)
    acc = np.zeros(8)
    if hasattr(K, "A_MAX_PEN"):
        acc[K.A_MAX_PEN] = penetration
    return types.SimpleNamespace(
        t_s=t, ist=np.zeros(8, dtype=np.int64), acc=acc, i0=0, props=props, state=state,
        counters=types.SimpleNamespace(max_pen=np.array([penetration])),
    )  # fmt: skip


def test_monitor_stops_spurious_rotation_and_deep_penetration():
    from sim.engine import symptoms

    calm = StepMonitor(DEFAULT, _fake_stepper(DEFAULT, om_value=1.0))
    for _ in range(symptoms.WINDOW_CHECKS + 2):
        calm.check(0.5)
    assert calm.max_ratio < symptoms.ROTATION_ENERGY_RATIO_LIMIT
    # rotation energy of the sections far above the injection's M v^2
    wild = StepMonitor(DEFAULT, _fake_stepper(DEFAULT, om_value=1e4))
    with pytest.raises(SimulationError, match="unstable time step.*spurious rotation"):
        for _ in range(symptoms.WINDOW_CHECKS + 2):
            wild.check(0.5)
    deep = StepMonitor(DEFAULT, _fake_stepper(DEFAULT, penetration=2.0))
    with pytest.raises(SimulationError, match="sank 2 clearances"):
        deep.check(0.5)


def test_default_run_is_not_flagged():
    case = DEFAULT.with_overrides({"injection.target_length_m": 0.3})
    r = simulate(case)
    assert r.metadata["max_rotation_energy_ratio"] < 1.0
    assert math.isfinite(r.metadata["max_strain_rate_1_s"])
