"""The injection simulator against the paper's theory, and its interface.

CI runs one full injection of the paper's D = 12 mm case to helical
initiation (about 3 s warm); the clearance sweep is marked slow (the run
through lock-up is in test_engine_self_contact.py).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sim.cli import main
from sim.engine import SimResult, simulate, step_limit
from sim.errors import ConfigError, SimulationError
from sim.model import FRAME_RATE_HZ
from sim.presets import DEFAULT, paper_case
from sim.theory import predict


@pytest.fixture(scope="module")
def d12_to_helix() -> SimResult:
    return simulate(DEFAULT, stop_after_helical_m=0.02)


def test_straight_regime_force_is_mu_w_l(d12_to_helix):
    r = d12_to_helix
    mu_w = DEFAULT.friction.mu * DEFAULT.rod.weight_per_length
    for length in (0.2, 0.4, 0.6):
        sel = np.abs(r.injected_length_m - length) < 0.005  # 1 cm window (axial waves)
        assert r.force_n[sel].mean() == pytest.approx(mu_w * length, rel=0.02)
        # the tip keeps up with the injector while the rod lies straight
        i = np.searchsorted(r.injected_length_m, length)
        assert r.tip_x_m[i] == pytest.approx(length, abs=3e-3)


def test_helical_initiation_against_eqs_7_and_3(d12_to_helix):
    # The paper's simulation: l_h 1.08 x Eq. 7 at D = 12 mm and ~1.2 x across
    # clearances, P_h well above Eq. 3. Ours, clamped injector: ~1.3 and ~1.9.
    ev = d12_to_helix.events
    pred = predict(DEFAULT)
    assert ev.stop_reason == "helical_initiation"
    assert ev.l_h_m is not None and ev.P_h_n is not None and ev.t_h_s is not None
    assert 1.0 < ev.l_h_m / pred["l_h"] < 1.6
    assert 1.0 < ev.P_h_n / pred["P_h"] < 2.5
    assert ev.t_h_s == pytest.approx((ev.l_h_m - 2 * 5e-3) / DEFAULT.injection.speed_m_s)
    # the rod really reached the top of the pipe near the injector
    k = np.searchsorted(d12_to_helix.snapshot_t_s, ev.t_h_s) + 1
    z = d12_to_helix.centreline_m[min(k, len(d12_to_helix.snapshot_t_s) - 1), 2]
    assert z.max() > 0.9 * DEFAULT.dr_m


def test_phases_straight_then_sinusoidal_then_helical(d12_to_helix):
    r = d12_to_helix
    dr = DEFAULT.dr_m
    lateral = np.abs(r.centreline_m[:, 1, :]).max(axis=1)
    height = r.centreline_m[:, 2, :].max(axis=1)
    l_h = r.events.l_h_m
    assert l_h is not None
    early = r.snapshot_length_m < 0.4
    assert lateral[early].max() < 0.05 * dr  # straight on the bottom
    before = (r.snapshot_length_m > l_h - 0.1) & (r.snapshot_length_m < l_h - 0.01)
    assert lateral[before].max() > 0.3 * dr  # sinusoidal: climbing the sides
    assert height[before].max() < 0.9 * dr
    assert height[-1] > 0.9 * dr  # helical: over the top
    l_s = r.events.l_s_m
    assert l_s is not None and 0.4 < l_s < l_h  # sinusoidal onset (Eqs. 1, 6: 0.46 m)


def test_result_arrays_and_metadata(d12_to_helix):
    r = d12_to_helix
    n = r.t_s.size
    assert r.injected_length_m.shape == r.force_n.shape == r.tip_x_m.shape == (n,)
    assert np.allclose(np.diff(r.t_s), 1e-3)
    m = r.snapshot_t_s.size
    k = r.centreline_m.shape[2]
    assert r.centreline_m.shape == (m, 3, k) and r.contact.shape == (m, k)
    assert np.diff(r.snapshot_t_s).mean() == pytest.approx(1 / FRAME_RATE_HZ, rel=1e-3)
    assert r.contact[:5].all()  # resting on the bottom at the start
    meta = r.metadata
    assert meta["injector"] == "clamped"
    assert meta["dt_s"] <= step_limit(DEFAULT).dt_crit_s
    assert 0 < meta["max_penetration_over_dr"] < 0.2
    for key in ("n_elements", "wall_time_s", "seed", "software_version", "source"):
        assert key in meta


def test_same_seed_same_result_other_seed_differs():
    case = DEFAULT.with_overrides({"injection.target_length_m": 0.15})
    a = simulate(case)
    b = simulate(case)
    c = simulate(case.with_overrides({"numerics.seed": 1}))
    assert a.events.stop_reason == "target_length"
    assert np.array_equal(a.centreline_m, b.centreline_m)
    assert np.array_equal(a.force_n, b.force_n)
    assert not np.array_equal(a.centreline_m, c.centreline_m)


def test_stop_callback_and_progress():
    seen: list[float] = []
    r = simulate(DEFAULT, progress=seen.append, stop=lambda t, length: length > 0.05)
    assert r.events.stop_reason == "callback"
    assert 0.05 < r.injected_length_m[-1] < 0.07
    assert seen and 0 < seen[-1] < 0.05


def test_dt_beyond_the_limit_is_refused():
    lim = step_limit(DEFAULT).dt_crit_s
    with pytest.raises(ConfigError, match=r"numerics.dt_s = .*allowed range \(0, "):
        simulate(DEFAULT.with_overrides({"numerics.dt_s": 1.5 * lim}))


def test_blow_up_says_when_where_and_what_to_change():
    case = DEFAULT.with_overrides({"numerics.max_strain": 1e-9})
    with pytest.raises(SimulationError) as info:
        simulate(case)
    msg = str(info.value)
    assert "blow-up at t = " in msg and "element" in msg and "numerics.dt_safety" in msg
    assert "\n" not in msg


def test_pinned_injector_runs_and_is_recorded():
    case = DEFAULT.with_overrides({"numerics.injector": "pinned", "injection.target_length_m": 0.1})
    r = simulate(case)
    assert r.metadata["injector"] == "pinned"
    mu_w = case.friction.mu * case.rod.weight_per_length
    sel = np.abs(r.injected_length_m - 0.08) < 0.005
    assert r.force_n[sel].mean() == pytest.approx(mu_w * 0.08, rel=0.05)


def test_cli_simulate_json_and_npz(tmp_path, capsys):
    out = tmp_path / "run.npz"
    argv = ["simulate", "--json", "--set", "injection.target_length_m=0.1", "-o", str(out)]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("l_s", "l_h", "P_h", "l_l", "theory", "ratio", "stop_reason"):
        assert key in data
    assert data["stop_reason"] == "target_length"
    assert data["theory"]["l_h"] == pytest.approx(predict(DEFAULT)["l_h"])
    with np.load(out) as z:
        assert z["centreline_m"].ndim == 3
        assert json.loads(str(z["events_json"]))["stop_reason"] == "target_length"


def test_cli_simulate_table(capsys):
    assert main(["simulate", "--no-progress", "--set", "injection.target_length_m=0.05"]) == 0
    out = capsys.readouterr().out
    assert "helical initiation l_h (Eq. 7)" in out and "not reached" in out


@pytest.mark.slow
@pytest.mark.parametrize("diameter_m", [6.6e-3, 12e-3, 18.5e-3, 21.7e-3])
def test_helical_initiation_across_clearances(diameter_m):
    case = paper_case(diameter_m)
    r = simulate(case, stop_after_helical_m=0.02)
    pred = predict(case)
    assert r.events.l_h_m is not None
    ratio = r.events.l_h_m / pred["l_h"]
    assert 1.0 < ratio < 1.7, ratio
    assert math.isfinite(r.events.P_h_n or math.nan)


def test_cli_simulate_writes_mcap(tmp_path, capsys):
    pytest.importorskip("sim.recording.simulated")
    out = tmp_path / "run.mcap"
    argv = ["simulate", "--no-progress", "--set", "injection.target_length_m=0.05", "-o", str(out)]
    assert main(argv) == 0
    assert out.stat().st_size > 0
    assert "saved" in capsys.readouterr().out


def test_runs_that_would_not_fit_are_refused():
    from sim.presets import field_case

    with pytest.raises(ConfigError, match=r"numerics.element_length_m = .*allowed up to"):
        simulate(field_case())
