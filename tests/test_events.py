"""The event rules of `sim.events`: each defined once, and the same for the engine, the
rig's live stop and the analysis of recordings."""

import ast
import functools
from pathlib import Path

import numpy as np
import pytest

from sim import events as ev
from sim import theory
from sim.presets import DEFAULT

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sim", "rig", "analysis", "twin")


@functools.cache
def _definitions() -> dict[str, list[str]]:
    """Every module-level assignment, function and class by name, with the modules
    that define it."""
    found: dict[str, list[str]] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            if path.name.endswith("_pb2.py"):
                continue
            tree = ast.parse(path.read_text(), str(path))
            module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            for node in tree.body:
                names: list[str] = []
                if isinstance(node, ast.FunctionDef | ast.ClassDef):
                    names = [node.name]
                elif isinstance(node, ast.Assign):
                    names = [t.id for t in node.targets if isinstance(t, ast.Name)]
                elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                    names = [node.target.id]
                for name in names:
                    found.setdefault(name, []).append(module)
    return found


RULES = (
    "HELICAL_HOLD_CHECKS", "top_height_m", "first_held", "helical_initiation",
    "P_H_HALF_WINDOW_M", "force_window",
    "TIP_STOP_WINDOW_M", "TIP_STOP_FRACTION", "tip_stop_length",
    "LOCKUP_SLOPE_FACTOR", "LOCKUP_SPAN_M", "RUNAWAY_HOLD", "lockup_onset", "LockupWatch",
    "BIN_M", "length_at", "time_at_length", "Status",
)  # fmt: skip

GONE = (
    # the old copies: analysis's own lock-up, tip-stop and interpolation rules, the
    # second video path, the second set of status words
    "lockup_from_force", "lockup_from_tip", "runaway_length", "onset_from_recording",
    "tracker_for_recording", "VIDEO_DETECTED", "VIDEO_NOT_REACHED", "FOUND", "NOT_REACHED",
    "UNDETERMINABLE",
)  # fmt: skip


@pytest.mark.parametrize("name", RULES)
def test_each_rule_is_defined_once_in_sim_events(name):
    where = _definitions().get(name, [])
    # top_height_m is also the pipeline's case adapter, which calls the rule
    allowed = {"sim.events", "analysis.pipeline"} if name == "top_height_m" else {"sim.events"}
    assert "sim.events" in where and set(where) <= allowed, where
    assert where.count("sim.events") == 1


@pytest.mark.parametrize("name", GONE)
def test_the_old_copies_are_gone(name):
    assert name not in _definitions()


def test_the_importers_use_the_one_definition():
    from analysis import force_events, onset, pipeline
    from rig import safety
    from sim.engine import events as engine_events

    assert engine_events.force_window is ev.force_window
    assert engine_events.tip_stop_length is ev.tip_stop_length
    assert engine_events.P_H_HALF_WINDOW_M is ev.P_H_HALF_WINDOW_M
    assert pipeline.Status is ev.Status and pipeline.BIN_M is ev.BIN_M
    assert onset.Status is ev.Status
    assert force_events.ev is ev
    assert isinstance(safety.LockupDetector(2.0, 0.02, 0.1)._watch, ev.LockupWatch)
    # nobody interpolates time to injected length on its own any more
    for module in ("sim/recording/records.py", "sim/recording/reader.py",
                   "sim/recording/simulated.py", "analysis/pipeline.py",
                   "analysis/force_events.py", "rig/safety.py"):  # fmt: skip
        assert "np.interp" not in (ROOT / module).read_text(), module


def test_the_engine_takes_the_hold_from_sim_events():
    assert "TOP_PERSIST_CHECKS" not in _definitions()


# ---------------------------------------------------------------------------------------
# The rules themselves
# ---------------------------------------------------------------------------------------


def test_helical_initiation_needs_the_top_held():
    t = np.arange(10) * 1000
    # a hop to the top at sample 2 (one sample), then the rod stays up from sample 6
    h = np.array([0.0, 0.5, 1.2, 0.4, 0.6, 0.8, 1.1, 1.3, 1.2, 1.4])
    c = ev.helical_initiation(t, h, 1.0)
    assert c is not None and c.index == 6
    assert c.fraction == pytest.approx((1.0 - 0.8) / (1.1 - 0.8))
    assert c.t_ns == round(5000 + c.fraction * 1000)
    assert ev.helical_initiation(t, h, 1.0, hold=1).index == 2
    assert ev.helical_initiation(t, h, 1.0, hold=5) is None
    # a missing sample before the crossing: no sub-sample estimate
    h2 = np.array([np.nan, 1.2, 1.2, 1.2])
    c2 = ev.helical_initiation(t[:4], h2, 1.0)
    assert c2 is not None and (c2.index, c2.t_ns, c2.fraction) == (1, 1000, 1.0)
    assert ev.first_held(np.array([True, True]), 3) is None


def test_p_h_window_and_its_coverage():
    length = np.linspace(0, 1, 1001)
    force = 2 * length
    mean, std, covered = ev.force_window(length, force, 0.5)
    assert mean == pytest.approx(1.0) and std > 0 and covered > 0.9
    _, _, half = ev.force_window(length, force, 1.0)  # the data end in the window
    assert half == pytest.approx(0.5, abs=0.03)
    assert ev.force_window(length, force, 3.0) == (None, None, 0.0)


def test_time_and_length():
    t = np.array([0, 10, 20, 30], dtype=np.int64)
    l = np.array([0.0, 1.0, 1.0, 0.5])  # injection, pause, withdrawal
    assert ev.length_at(np.array([5, 25, 40]), t, l) == pytest.approx([0.5, 0.75, 0.5])
    assert np.isnan(ev.length_at(np.array([5]), t[:0], l[:0])).all()
    assert ev.time_at_length(np.array([0.5, 1.0]), t, l) == pytest.approx([5.0, 10.0])


def _closed_form_samples(rate_hz=1000, v=0.1, noise=0.003, seed=0):
    p = theory.predict(DEFAULT)
    t = np.arange(int(0.99 * p["l_l"] / v * rate_hz)) / rate_hz
    length = v * t
    force = np.array(
        [theory.force_after_helix(x, p["EI"], p["w"], p["dr"], p["mu"]) for x in length]
    )
    force += np.random.default_rng(seed).normal(0, noise, t.size)
    return p, (t * 1e9).astype(np.int64), length, force


def _bin(length, force, bin_m=ev.BIN_M):
    idx = np.floor(length / bin_m).astype(np.int64)
    keep = np.unique(idx)
    return (
        np.array([length[idx == k].mean() for k in keep]),
        np.array([force[idx == k].mean() for k in keep]),
    )


def test_lockup_rule_runs_away_between_l_h_and_eq9_and_ignores_a_spike():
    p, _, length, force = _closed_form_samples()
    slope = ev.lockup_slope_n_per_m(p["mu"], p["w"])
    l_bins, p_bins = _bin(length, force)
    l_l = ev.lockup_onset(l_bins, p_bins, slope)
    # a slope of 40 mu w is reached at P = sqrt(40) sqrt(4 EI w / dr) (Eq. 8)
    p_40 = np.sqrt(ev.LOCKUP_SLOPE_FACTOR * 4 * p["EI"] * p["w"] / p["dr"])
    l_40 = float(np.interp(p_40, p_bins, l_bins))
    assert p["l_h"] < l_l < p["l_l"]
    assert l_l == pytest.approx(l_40 - ev.LOCKUP_SPAN_M / 2, abs=0.02)
    # a jump that falls back below its start (the snap to the top at l_h) is not a lock-up
    snap = p_bins.copy()
    snap[(l_bins > 0.70) & (l_bins < 0.715)] += 0.3
    snap[l_bins >= 0.715] *= 0.6
    assert ev.lockup_onset(l_bins, p_bins, slope, after_m=0.6) == pytest.approx(l_l)
    assert ev.lockup_onset(l_bins, snap, slope, after_m=0.6) == pytest.approx(l_l, abs=0.02)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_live_watch_finds_what_the_batch_rule_finds(seed):
    p, _, length, force = _closed_form_samples(seed=seed)
    slope = ev.lockup_slope_n_per_m(p["mu"], p["w"])
    batch = ev.lockup_onset(*_bin(length, force), slope, min_force_n=0.1)
    watch = ev.LockupWatch(slope, min_force_n=0.1)
    rng = np.random.default_rng(seed)
    i, found = 0, None
    while i < length.size and found is None:
        k = int(rng.integers(1, 200))  # batches of any size
        found = watch.add(length[i : i + k], force[i : i + k])
        i += k
    assert found == pytest.approx(batch, abs=1e-12)
    # it found it in the batch that covered the window after the onset
    assert length[i - k] < batch + ev.LOCKUP_SPAN_M + 2 * ev.BIN_M


def test_the_rigs_live_stop_uses_the_stamps_not_the_arrival_order():
    """The cause of the old flaky live stop: at 10x the injector's status reports came
    10 mm apart and the force batches up to 70 ms (rig time) late. Placing each sample
    at its own stamp makes the live stop what the rule finds in the recorded data."""
    from rig.safety import LockupDetector

    p, t_ns, length, force = _closed_form_samples(rate_hz=1000, v=0.2)
    slope = ev.lockup_slope_n_per_m(p["mu"], p["w"])
    batch = ev.lockup_onset(*_bin(length, force), slope, min_force_n=0.1)
    rng = np.random.default_rng(3)
    arrivals = []  # (arrival ns, order, kind, payload)
    i = previous = 0
    while i < t_ns.size:  # DAQ batches of 1-60 samples, 0-150 ms late, in order (one wire)
        k = int(rng.integers(1, 60))
        sampled = int(t_ns[min(i + k, t_ns.size) - 1])
        previous = max(previous, sampled + int(rng.uniform(0, 150e6)))
        arrivals.append((previous, len(arrivals), "force", (i, k)))
        i += k
    for j in range(0, t_ns.size, 50):  # status reports every 50 ms: 10 mm at 0.2 m/s
        arrivals.append((int(t_ns[j]) + int(rng.uniform(0, 5e6)), len(arrivals), "state", j))
    det = LockupDetector(slope, ev.LOCKUP_SPAN_M, 0.1)
    for _, _, kind, what in sorted(arrivals):
        if kind == "force":
            i, k = what
            det.add_force(t_ns[i : i + k], force[i : i + k])
        else:
            det.add_position(int(t_ns[what]), float(length[what]))
            if det.poll():
                break
    assert det.detected_at_m is not None
    assert det.detected_at_m == pytest.approx(batch, abs=ev.BIN_M)
