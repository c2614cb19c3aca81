"""Force-based events on a force signal built from the closed-form theory."""

import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.force_events import (
    force_at,
    force_curve,
    friction_coefficient,
    tare,
)
from sim import theory
from sim.events import lockup_onset, lockup_slope_n_per_m, tip_stop_length
from sim.presets import DEFAULT

V = 0.1
RATE = 1000


def synthetic_run(noise_n=0.003, tare_n=0.05, seed=0):
    """5 s of tare, then injection at v up to 0.99 l_l, then a withdrawal."""
    p = theory.predict(DEFAULT)
    EI, w, dr, mu = p["EI"], p["w"], p["dr"], p["mu"]
    rng = np.random.default_rng(seed)
    t_inject = 0.99 * p["l_l"] / V
    t = np.arange(0, int((5 + t_inject + 2) * RATE)) / RATE
    length = np.clip(t - 5, 0, t_inject) * V - np.clip(t - 5 - t_inject, 0, None) * V
    force = np.array([theory.force_after_helix(x, EI, w, dr, mu) for x in length])
    force = np.where(t > 5 + t_inject, 0.0, force)  # withdrawal: no push
    force += tare_n + rng.normal(0, noise_n, len(t))
    t_ns = (t * 1e9).astype(np.int64)
    inj_t = t_ns[::10]  # the injector logged at 100 Hz
    return p, t_ns, force, inj_t, length[::10]


def test_tare_and_force_curve_follow_eq6_and_eq8():
    p, t_ns, force, inj_t, inj_l = synthetic_run()
    tare_n = tare(t_ns, force, 0, int(5e9))
    assert tare_n == pytest.approx(0.05, abs=1e-3)
    curve = force_curve(t_ns, force, inj_t, inj_l, tare_n=tare_n)
    assert curve.l_m[-1] == pytest.approx(0.99 * p["l_l"], abs=2e-3)
    assert np.all(np.diff(curve.l_m) > 0)
    mid = len(curve) // 3
    expected = theory.friction_force(p["mu"], p["w"], curve.l_m[mid])
    assert curve.P_n[mid] == pytest.approx(expected, abs=2e-3)


def test_friction_coefficient_from_the_straight_regime():
    p, t_ns, force, inj_t, inj_l = synthetic_run()
    curve = force_curve(t_ns, force, inj_t, inj_l, tare_n=tare(t_ns, force, 0, int(5e9)))
    mu = friction_coefficient(curve, p["w"], 0.05, 0.8 * p["l_h"])
    assert mu == pytest.approx(p["mu"], rel=0.01)


def test_P_h_over_the_2cm_window():
    p, t_ns, force, inj_t, inj_l = synthetic_run()
    curve = force_curve(t_ns, force, inj_t, inj_l, tare_n=tare(t_ns, force, 0, int(5e9)))
    P_h, spread = force_at(curve, p["l_h"])
    assert P_h == pytest.approx(p["P_h"], rel=0.03)
    assert spread > 0
    with pytest.raises(AnalysisError, match="no force within 2 cm of l = 5.000 m"):
        force_at(curve, 5.0)


def test_lockup_from_force_runs_away_before_eq9():
    p, t_ns, force, inj_t, inj_l = synthetic_run()
    curve = force_curve(t_ns, force, inj_t, inj_l, tare_n=tare(t_ns, force, 0, int(5e9)))
    slope = lockup_slope_n_per_m(p["mu"], p["w"])
    l_l = lockup_onset(curve.l_m, curve.P_n, slope, after_m=p["l_h"])
    assert l_l is not None
    # a slope of 40 mu w is reached at P = sqrt(40) sqrt(4 EI w / dr), between l_h and l_l
    assert p["l_h"] < l_l < p["l_l"]
    straight = force_curve(t_ns, force, inj_t, inj_l)
    cut = straight.l_m < 0.9 * p["l_h"]
    from analysis.force_events import ForceCurve

    short = ForceCurve(straight.l_m[cut], straight.P_n[cut], straight.P_std_n[cut], 0.0)
    assert lockup_onset(short.l_m, short.P_n, slope) is None


def test_tip_stop():
    l = np.linspace(0, 1, 1001)
    tip = np.where(l < 0.8, l, 0.8 + 0.01 * (l - 0.8))
    assert tip_stop_length(l, tip) == pytest.approx(0.8, abs=3e-3)
    shuffled = np.random.default_rng(0).permutation(l.size)  # any order of samples
    assert tip_stop_length(l[shuffled], tip[shuffled]) == pytest.approx(0.8, abs=3e-3)
    assert tip_stop_length(l, tip, after_m=0.9) == pytest.approx(0.9, abs=3e-3)  # only after
    assert tip_stop_length(l, l) is None


def test_tip_stop_through_a_creep():
    # packed at the injector the tip creeps on at 10-15 % of the injection (the
    # engine at D = 18.5 mm with 5 mm elements): the stop is where it fell, not
    # where the creep ends
    l = np.linspace(0, 1.2, 1201)
    creep = 0.125 + 0.025 * np.sin(2 * np.pi * l / 0.04)
    tip = np.where(l < 0.8, l, 0.8 + np.cumsum(np.where(l < 0.8, 0.0, creep)) * 1e-3)
    assert tip_stop_length(l, tip) == pytest.approx(0.8, abs=5e-3)  # creep: 4 mm late
    assert tip_stop_length(l, tip, fraction=0.05) is None  # the old 5 % never fired


def test_errors():
    with pytest.raises(AnalysisError, match="fewer than 2 states"):
        force_curve(np.arange(3), np.zeros(3), np.array([0]), np.array([0.0]))
    with pytest.raises(AnalysisError, match="holds no force sample"):
        tare(np.arange(10), np.zeros(10), 100, 200)
