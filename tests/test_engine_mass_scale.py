"""numerics.mass_scale: all the inertia scaled, the weight and the statics not
(issue 17; README, speed of the studies). Quick: a short injection in the
straight regime, no buckling."""

from __future__ import annotations

import numpy as np
import pytest

from sim.engine import simulate, step_limit
from sim.engine.state import rod_props
from sim.errors import ConfigError
from sim.presets import DEFAULT

SCALE = 4.0


def test_the_step_limit_rises_as_the_square_root():
    scaled = DEFAULT.with_overrides({"numerics.mass_scale": SCALE})
    a, b = step_limit(DEFAULT), step_limit(scaled)
    assert b.dt_crit_s == pytest.approx(a.dt_crit_s * SCALE**0.5, rel=1e-12)
    for mode in ("omega_axial", "omega_shear", "omega_contact"):
        assert getattr(b, mode) == pytest.approx(getattr(a, mode) / SCALE**0.5, rel=1e-12)
    assert b.damping_ratio == pytest.approx(a.damping_ratio, rel=1e-12)


def test_inertia_scaled_the_weight_not():
    a = rod_props(DEFAULT.rod, 10, 5e-3)
    b = rod_props(DEFAULT.rod, 10, 5e-3, mass_scale=SCALE)
    assert np.array_equal(a.mass, b.mass)  # the kernel's weight is mass g
    assert np.allclose(b.inv_mass * SCALE, a.inv_mass, rtol=1e-15)
    assert np.allclose(b.inertia, a.inertia * SCALE, rtol=1e-15)


def test_a_scaled_injection_keeps_the_straight_force_mu_w_l():
    case = DEFAULT.with_overrides({"injection.target_length_m": 0.32})
    ref = simulate(case)
    scaled = simulate(case.with_overrides({"numerics.mass_scale": SCALE}))
    assert scaled.metadata["mass_scale"] == SCALE
    assert scaled.metadata["steps"] < 0.6 * ref.metadata["steps"]  # dt doubled
    mu_w = DEFAULT.friction.mu * DEFAULT.rod.weight_per_length
    for length in (0.2, 0.3):  # the weight, hence the friction, unchanged
        for r in (ref, scaled):
            sel = np.abs(r.injected_length_m - length) < 0.005  # 1 cm window (axial waves)
            assert r.force_n[sel].mean() == pytest.approx(mu_w * length, rel=0.02)
    # statics: the rod lies on the bottom at the same sink under the same weight
    assert scaled.centreline_m[-1, 2].mean() == pytest.approx(
        ref.centreline_m[-1, 2].mean(), rel=1e-3
    )


def test_below_one_is_refused():
    with pytest.raises(ConfigError, match="numerics.mass_scale"):
        DEFAULT.with_overrides({"numerics.mass_scale": 0.5})
