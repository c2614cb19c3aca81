"""The long fuzz run: >= 500 generated bad inputs per entry point, with counts.

The same generators and check as tests/test_fuzz_inputs.py (tests/fuzz_inputs.py):
every input is wrong in one way and must give exit status 2 with exactly one
line on stderr, no traceback, and no existing file changed. Prints, per entry
point, how many inputs ran and how they ended; stops at the first failure.

Run: .venv/bin/python benchmarks/fuzz_inputs.py [--examples 600] [--replay 60]
"""

from __future__ import annotations

import argparse
import collections
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from fuzz_inputs import (  # noqa: E402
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
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

COUNTS: collections.Counter[str] = collections.Counter()


def _file(folder: Path, name: str, data: bytes) -> Path:
    path = folder / name
    path.write_bytes(data)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--examples", type=int, default=600, help="inputs per entry point")
    ap.add_argument("--replay", type=int, default=60, help="inputs for replay (rerun is slow)")
    args = ap.parse_args()

    def cfg(n: int) -> settings:
        return settings(max_examples=n, deadline=None, database=None,
                        suppress_health_check=list(HealthCheck))  # fmt: skip

    with tempfile.TemporaryDirectory() as tmp:
        good = make_recording(Path(tmp) / "good.mcap").read_bytes()

    @cfg(args.examples)
    @given(case_files())
    def cases(data: bytes) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            path = _file(Path(tmp), "case.toml", data)
            assert_one_line_error(run_cli(["theory", "--config", str(path)], Path(tmp)), str(data))
        COUNTS["case files (lockup theory --config)"] += 1

    @cfg(args.examples)
    @given(set_options())
    def sets(argv: list[str]) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            assert_one_line_error(run_cli(["theory", *argv], Path(tmp)), str(argv))
        COUNTS["--set options (lockup theory --set)"] += 1

    @cfg(args.examples)
    @given(rig_files())
    def rigs(data: bytes) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            path = _file(Path(tmp), "rig.toml", data)
            argv = ["rig", "check", "--config", str(path), "--emulated"]
            assert_one_line_error(run_cli(argv, Path(tmp)), str(data))
        COUNTS["rig configs (lockup rig check --config)"] += 1

    @cfg(args.examples)
    @given(spec_files())
    def specs(data: bytes) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            path = _file(Path(tmp), "spec.toml", data)
            argv = ["study", str(path), "--dry-run"]
            assert_one_line_error(run_cli(argv, Path(tmp)), str(data))
        COUNTS["study specs (lockup study --dry-run)"] += 1

    @cfg(args.examples)
    @given(st.data())
    def recordings(data: st.DataObject) -> None:
        what, blob = data.draw(damaged_recordings(good))
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            path = _file(folder, "run.mcap", blob)
            assert_one_line_error(run_cli(["inspect", str(path)], folder), what)
            COUNTS["damaged recordings (lockup inspect)"] += 1
            o = run_cli(["recover", str(path), "-o", str(folder / "out.mcap")], folder,
                        allowed_new=lambda name: name == "out.mcap")  # fmt: skip
            if o.rc != 0:
                assert_one_line_error(o, what)
                COUNTS["damaged recordings (lockup recover): refused"] += 1
            else:
                assert "nothing was lost" not in o.out, what
                COUNTS["damaged recordings (lockup recover): recovered, losses reported"] += 1

    @cfg(args.replay)
    @given(st.data())
    def replays(data: st.DataObject) -> None:
        what, blob = data.draw(damaged_recordings(good))
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            path = _file(folder, "run.mcap", blob)
            o = run_cli(["replay", str(path), "-o", str(folder / "run.rrd")], folder)
            assert_one_line_error(o, what)
        COUNTS["damaged recordings (lockup replay), no .rrd left"] += 1

    @cfg(args.examples)
    @given(st.sampled_from(["foreign", "undecodable"]), UNDECODABLE)
    def foreign(kind: str, payload: bytes) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            path = foreign_recording(folder / "x.mcap", kind, payload)
            assert_one_line_error(run_cli(["inspect", str(path)], folder), kind)
        COUNTS["foreign / undecodable recordings (lockup inspect)"] += 1

    for name, fn in (("cases", cases), ("sets", sets), ("rigs", rigs), ("specs", specs),
                     ("recordings", recordings), ("replays", replays), ("foreign", foreign)):  # fmt: skip
        t0 = time.perf_counter()
        fn()
        print(f"{name}: done in {time.perf_counter() - t0:.1f} s", flush=True)
    print("\ninputs per entry point (all: exit 2, one stderr line, no traceback, no file changed)")
    for key, n in COUNTS.items():
        print(f"  {n:6d}  {key}")


if __name__ == "__main__":
    main()
