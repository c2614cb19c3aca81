"""The finite-column onset (sim/column.py) against Greenhill, the infinite rod, and the engine."""

import math

import pytest

from sim import theory
from sim.column import GREENHILL, critical_length, onset_delay, sinusoidal_onset_length
from sim.engine import simulate
from sim.presets import paper_case


def test_greenhill_heavy_column_without_foundation():
    for beta in (0.1, 1.0):
        assert beta * critical_length(beta, foundation=0.0) ** 3 == pytest.approx(
            GREENHILL, rel=1e-3
        )


def test_converged_and_recovers_the_infinite_rod_when_long():
    coarse, fine = (critical_length(0.1, h_max=h) for h in (0.05, 0.0125))
    assert coarse == pytest.approx(fine, rel=2e-3)
    delays = [onset_delay(xi, 0.54) for xi in (0.0005, 0.002, 0.015, 0.03, 0.076)]
    assert delays == sorted(delays)
    assert 1.0 < delays[0] < 1.04  # a long rod buckles at Eq. 1's load
    assert onset_delay(0.03, 0.54, injector="pinned") < onset_delay(0.03, 0.54)


def test_dimensional_form():
    p = theory.predict(paper_case(12e-3))
    l_s = sinusoidal_onset_length(p["EI"], p["w"], p["dr"], p["mu"])
    l_s_inf = p["P_s"] / (p["mu"] * p["w"])
    assert l_s / l_s_inf == pytest.approx(onset_delay(p["xi_dr"], p["mu"]), rel=1e-6)


@pytest.mark.parametrize(
    "D",
    [pytest.param(6.6e-3, marks=pytest.mark.slow), 12.0e-3, 21.7e-3],  # D = 6.6 mm: 21 s
)
def test_the_engines_drift_with_clearance_is_the_finite_column_delay(D):
    """The engine's l_h / Eq. 7 grows with clearance; the finite clamped column's onset
    delay grows alike (both are ratios to infinite-rod theory)."""
    case = paper_case(D).with_overrides({"injection.speed_m_s": 0.2})
    r = simulate(case, stop_after_helical_m=0.0)
    p = theory.predict(case)
    ratio = r.events.l_h_m / p["l_h"]
    delay = onset_delay(p["xi_dr"], p["mu"])
    assert ratio == pytest.approx(delay, rel=0.10)
    assert not math.isclose(ratio, 1.0, rel_tol=0.1)  # the infinite rod does not explain it
