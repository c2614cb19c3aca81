"""Studies on a local Dask cluster of two workers; a killed study resumes."""

import os
import signal
import subprocess
import sys

import pytest
from waiting import wait_until

from sim.errors import ConfigError
from sim.study import ResultsTable, load_spec, run_study
from sim.study.runner import dask_client, longest_first, planned_cost

SPEC = """
name = "tiny"
base = "paper-D21.7"
stop = "helical"
[set]
"injection.speed_m_s" = 0.2
[grid]
"pipe.inner_diameter_m" = {diameters}
"""


def _spec(tmp_path, diameters):
    path = tmp_path / "tiny.toml"
    path.write_text(SPEC.format(diameters=diameters))
    return path


def test_study_on_two_workers_against_theory(tmp_path):
    path = _spec(tmp_path, "[21.7e-3, 33.6e-3]")
    table = run_study(load_spec(path), workers=2, progress=False)
    assert table.path == tmp_path / "tiny.results.csv"
    rows = table.rows()
    assert len(rows) == 2 and not any(r["error"] for r in rows)
    for r in rows:
        assert float(r["l_h_m"]) > 0.2
        assert float(r["l_h_ratio"]) == pytest.approx(float(r["l_h_m"]) / float(r["l_h_theory_m"]))
        assert r["stop_reason"] == "helical_initiation"
        assert r["version"] and float(r["wall_time_s"]) > 0
    # rerun: everything is done, nothing is recomputed
    before = path.with_suffix(".results.csv").read_text()
    run_study(load_spec(path), workers=2, progress=False)
    assert path.with_suffix(".results.csv").read_text() == before


@pytest.mark.slow  # a study in a subprocess, killed, resumed on a second cluster: 11 s
def test_killed_study_resumes_without_recomputing(tmp_path):
    path = _spec(tmp_path, "[33.6e-3, 30.0e-3, 27.0e-3]")
    results = tmp_path / "tiny.results.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.cli", "study", str(path), "--workers", "1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        wait_until(
            lambda: ResultsTable(results).rows() or proc.poll() is not None,
            240, "a case to finish", poll_s=0.05,
        )  # fmt: skip
        assert ResultsTable(results).rows(), "the study ended before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    done = ResultsTable(results).rows()
    assert 1 <= len(done) < 3
    run_study(load_spec(path), workers=2, progress=False)
    rows = ResultsTable(results).rows()
    assert len(rows) == 3
    assert len({r["key"] for r in rows}) == 3
    assert rows[: len(done)] == done  # the killed study's rows are kept, not recomputed


def test_longest_case_starts_first(tmp_path):
    # the spec lists the wide pipe (short run) first; one worker runs the cases in
    # the order it starts them, which the table records
    path = _spec(tmp_path, "[33.6e-3, 21.7e-3]")
    spec = load_spec(path)
    wide, narrow = spec.expand()
    assert planned_cost(narrow) > 1.2 * planned_cost(wide)
    assert longest_first([wide, narrow]) == [narrow, wide]
    for schedule, first in (("longest-first", narrow), ("spec", wide)):
        out = tmp_path / f"{schedule}.results.csv"
        rows = run_study(spec, out, workers=1, progress=False, schedule=schedule).rows()
        assert [r["key"] for r in rows][0] == first.key
    with pytest.raises(ConfigError, match="schedule = 'random'"):
        run_study(spec, tmp_path / "x.csv", workers=1, progress=False, schedule="random")


def test_unreachable_scheduler_is_a_one_line_error():
    message = r"--scheduler tcp://127.0.0.1:1: unreachable"
    unreachable = dask_client("tcp://127.0.0.1:1", None, connect_timeout_s=1.0)
    with pytest.raises(ConfigError, match=message), unreachable:
        pass
