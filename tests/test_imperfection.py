"""The manufacturing imperfection as geometry: a seeded random natural curvature."""

from __future__ import annotations

import numpy as np
import pytest

from sim.engine.state import imperfection_curvature, rod_props
from sim.errors import ConfigError
from sim.presets import DEFAULT


def test_zero_amplitude_leaves_the_rod_props_unchanged():
    plain = rod_props(DEFAULT.rod, 50, 5e-3)
    zero = rod_props(DEFAULT.rod, 50, 5e-3, imperfection_rms_1_m=0.0, seed=7)
    for a, b in zip(plain, zero, strict=True):
        assert np.array_equal(a, b)
    assert not np.any(imperfection_curvature(50, 5e-3, 0.0, 0.05, 3))


def test_rms_and_correlation_length_as_asked():
    rms, corr, ds = 0.4, 0.05, 2.5e-3
    k = imperfection_curvature(200_000, ds, rms, corr, seed=1)
    magnitude_rms = np.sqrt(np.mean(np.sum(k**2, axis=0)))
    assert magnitude_rms == pytest.approx(rms, rel=0.02)
    for c in (0, 1):
        assert abs(np.mean(k[c])) < 0.02 * rms
    # the autocorrelation falls to exp(-1/2) at one correlation length, exp(-2) at two
    x = k[0] - k[0].mean()
    var = np.mean(x * x)
    for lags, expect in ((1, np.exp(-0.5)), (2, np.exp(-2.0))):
        m = round(lags * corr / ds)
        assert np.mean(x[:-m] * x[m:]) / var == pytest.approx(expect, abs=0.03)
    # the two bending directions are independent
    assert abs(np.mean(x * (k[1] - k[1].mean())) / var) < 0.05


def test_same_seed_same_field_other_seed_differs_and_the_tip_end_is_shared():
    a = imperfection_curvature(400, 5e-3, 0.3, 0.04, seed=5)
    b = imperfection_curvature(400, 5e-3, 0.3, 0.04, seed=5)
    c = imperfection_curvature(400, 5e-3, 0.3, 0.04, seed=6)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    # a longer rod has the same curvature near its tip (the last points)
    longer = imperfection_curvature(600, 5e-3, 0.3, 0.04, seed=5)
    assert np.allclose(longer[:, -300:], a[:, -300:])


def test_rod_props_adds_it_to_the_natural_curvature():
    rod = DEFAULT.with_overrides({"rod.natural_curvature_1_m": 1.5}).rod
    plain = rod_props(rod, 80, 5e-3)
    wavy = rod_props(rod, 80, 5e-3, imperfection_rms_1_m=0.5, imperfection_correlation_m=0.03,
                     seed=2)  # fmt: skip
    field = imperfection_curvature(79, 5e-3, 0.5, 0.03, 2)
    assert np.allclose(wavy.kappa0[:2] - plain.kappa0[:2], field)
    assert np.array_equal(wavy.kappa0[2], plain.kappa0[2])


def test_the_case_validates_the_parameters():
    case = DEFAULT.with_overrides(
        {"numerics.imperfection_curvature_1_m": 0.2, "numerics.imperfection_correlation_m": 0.1}
    )
    assert case.numerics.imperfection_curvature_1_m == 0.2
    with pytest.raises(ConfigError):
        DEFAULT.with_overrides({"numerics.imperfection_curvature_1_m": -1.0})
    with pytest.raises(ConfigError):
        DEFAULT.with_overrides({"numerics.imperfection_correlation_m": 0.0})


def _short(case):
    from sim.engine import simulate

    return simulate(case, stop=lambda _t, length: length > 0.3)


def test_zero_amplitude_runs_bit_identical_and_a_wavy_rod_differs():
    base = _short(DEFAULT)
    zero = _short(DEFAULT.with_overrides({"numerics.imperfection_correlation_m": 0.3}))
    assert np.array_equal(base.force_n, zero.force_n)
    assert np.array_equal(base.centreline_m, zero.centreline_m)
    wavy = _short(DEFAULT.with_overrides({"numerics.imperfection_curvature_1_m": 2.0}))
    assert wavy.metadata["imperfection_curvature_1_m"] == 2.0
    n = min(base.centreline_m.shape[0], wavy.centreline_m.shape[0])
    assert not np.array_equal(base.centreline_m[:n], wavy.centreline_m[:n])


def test_first_touch_is_recorded_and_not_after_the_held_initiation():
    from sim.engine import simulate

    r = simulate(DEFAULT, stop_after_helical_m=0.0)
    first, held = r.metadata["l_top_first_m"], r.events.l_h_m
    assert first is not None and held is not None
    assert first <= held


def test_the_same_rod_at_every_element_length():
    coarse = imperfection_curvature(100, 5e-3, 0.5, 0.05, seed=3)
    fine = imperfection_curvature(200, 2.5e-3, 0.5, 0.05, seed=3)
    # point j of the coarse rod is (100 - j) 5 mm from the tip: fine point 2 j
    assert np.allclose(fine[:, 0::2], coarse)
