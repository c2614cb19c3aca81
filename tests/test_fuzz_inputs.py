"""Property-based fuzzing of every entry point with bad input (hypothesis).

Each generated input is wrong in one way (tests/fuzz_inputs.py): a case file, a
--set option, a rig config, a study spec, a damaged or foreign recording. Every
one must give exit status 2 and exactly one line on stderr, no traceback, and
leave every existing file as it was. A modest number of examples runs here (the
CLI is called in-process); benchmarks/fuzz_inputs.py runs >= 500 per entry
point and prints the counts (README, "Validation").
"""

import functools
import tempfile
from pathlib import Path

from fuzz_inputs import (
    UNDECODABLE,
    assert_one_line_error,
    case_files,
    damaged_recordings,
    foreign_recording,
    make_recording,
    rig_files,
    run_cli,
    set_options,
    spec_files,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

CI = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,
    database=None,
)


@functools.cache
def recording() -> bytes:
    """A small valid recording (every channel, several chunks), made once."""
    with tempfile.TemporaryDirectory() as tmp:
        return make_recording(Path(tmp) / "good.mcap").read_bytes()


def _file(folder: Path, name: str, data: bytes) -> Path:
    path = folder / name
    path.write_bytes(data)
    return path


@CI
@given(case_files())
def test_bad_case_files(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = _file(Path(tmp), "case.toml", data)
        assert_one_line_error(run_cli(["theory", "--config", str(path)], Path(tmp)), data[:200])


@CI
@given(set_options())
def test_bad_set_options(argv):
    with tempfile.TemporaryDirectory() as tmp:
        assert_one_line_error(run_cli(["theory", *argv], Path(tmp)), argv)


@CI
@given(rig_files())
def test_bad_rig_configs(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = _file(Path(tmp), "rig.toml", data)
        o = run_cli(["rig", "check", "--config", str(path), "--emulated"], Path(tmp))
        assert_one_line_error(o, data[:200])


@CI
@given(spec_files())
def test_bad_study_specs(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = _file(Path(tmp), "spec.toml", data)
        assert_one_line_error(run_cli(["study", str(path), "--dry-run"], Path(tmp)), data[:200])


@CI
@given(st.data())
def test_damaged_recordings_are_errors_for_inspect_and_kept_by_recover(data):
    what, blob = data.draw(damaged_recordings(recording()))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = _file(folder, "run.mcap", blob)
        assert_one_line_error(run_cli(["inspect", str(path)], folder), what)
        o = run_cli(["recover", str(path), "-o", str(folder / "out.mcap")], folder,
                    allowed_new=lambda name: name == "out.mcap")  # fmt: skip
        if o.rc != 0:
            assert_one_line_error(o, what)
        else:
            assert "nothing was lost" not in o.out, what


@settings(max_examples=6, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(st.data())
def test_damaged_recordings_leave_no_rrd(data):
    what, blob = data.draw(damaged_recordings(recording()))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = _file(folder, "run.mcap", blob)
        o = run_cli(["replay", str(path), "-o", str(folder / "run.rrd")], folder)
        assert_one_line_error(o, what)


@CI
@given(st.sampled_from(["foreign", "undecodable"]), UNDECODABLE)
def test_foreign_and_undecodable_recordings(kind, payload):
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = foreign_recording(folder / "x.mcap", kind, payload)
        assert_one_line_error(run_cli(["inspect", str(path)], folder), kind)
        o = run_cli(["recover", str(path), "-o", str(folder / "out.mcap")], folder,
                    allowed_new=lambda name: name == "out.mcap")  # fmt: skip
        if o.rc != 0:
            assert_one_line_error(o, kind)
        elif kind == "undecodable":  # reported, not copied, and not "nothing lost"
            assert "nothing was lost" not in o.out and "do not decode" in o.out
        else:  # foreign messages are copied as they are, and said to be
            assert "without decoding" in o.out
