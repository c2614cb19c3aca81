"""The stiffness knobs towards the Kirchhoff rod (issue 16) and the pinned
injector's start-up with a natural curvature."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.engine import simulate
from sim.engine.run import Injection
from sim.engine.stability import choose_dt, step_limit
from sim.engine.symptoms import ROTATION_WARM_UP_M
from sim.presets import DEFAULT


def test_stiffness_scales_reach_the_rod_and_the_step():
    case = DEFAULT.with_overrides({
        "numerics.shear_stiffness_scale": 100.0,
        "numerics.axial_stiffness_scale": 10.0,
        "numerics.twist_stiffness_scale": 0.1,
        "injection.target_length_m": 0.05,
    })  # fmt: skip
    run = Injection(case)
    plain = Injection(DEFAULT.with_overrides({"injection.target_length_m": 0.05}))
    ratio = run.stepper.props.shear_k / plain.stepper.props.shear_k
    assert ratio == pytest.approx([100.0, 100.0, 10.0])
    bend = run.stepper.props.bend_k / plain.stepper.props.bend_k
    assert bend == pytest.approx([1.0, 1.0, 0.1])
    # the shear-rotation limit grows as sqrt(GA / rotary inertia), plus the shear wave
    lim, lim0 = step_limit(case), step_limit(DEFAULT)
    assert lim.omega_shear == pytest.approx(10 * lim0.omega_shear)
    assert lim.omega_axial == pytest.approx(math.sqrt(10) * lim0.omega_axial)
    assert choose_dt(case) < choose_dt(DEFAULT) / 8
    # a softer GJ does not change the step; a stiffer one adds the torsional wave
    soft = DEFAULT.with_overrides({"numerics.twist_stiffness_scale": 0.1})
    stiff = DEFAULT.with_overrides({"numerics.twist_stiffness_scale": 100.0})
    assert choose_dt(soft) == choose_dt(DEFAULT)
    assert choose_dt(stiff) < choose_dt(DEFAULT) / 2
    # GA and the sections' inertia scaled together keep the shear-rotation limit
    both = DEFAULT.with_overrides(
        {"numerics.shear_stiffness_scale": 100.0, "numerics.rotary_inertia_scale": 100.0}
    )
    assert step_limit(both).omega_shear == pytest.approx(lim0.omega_shear)


def test_defaults_leave_the_run_unchanged():
    case = DEFAULT.with_overrides({"injection.target_length_m": 0.05})
    same = case.with_overrides(
        {"numerics.shear_stiffness_scale": 1.0, "numerics.twist_stiffness_scale": 1.0}
    )
    assert choose_dt(same) == choose_dt(case)
    a = Injection(case)
    b = Injection(same)
    assert np.array_equal(a.stepper.props.shear_k, b.stepper.props.shear_k)
    assert np.array_equal(a.stepper.props.bend_k, b.stepper.props.bend_k)


def test_pinned_injector_with_a_natural_curvature_starts():
    # a short curved rod on the free pivot rattles at first (the monitor judged that
    # as a step instability at l = 0.063 m); it goes on past the warm-up length
    case = DEFAULT.with_overrides({
        "numerics.injector": "pinned", "rod.natural_curvature_1_m": 4.0,
        "injection.target_length_m": ROTATION_WARM_UP_M + 0.1, "numerics.snapshot_rate_hz": 10.0,
    })  # fmt: skip
    r = simulate(case)
    assert r.events.stop_reason == "target_length"
    assert r.metadata["max_rotation_energy_ratio"] < 1.0


@pytest.mark.parametrize(
    ("name", "runs"),
    [
        ("kirchhoff", 30), ("kirchhoff-d21", 30), ("large-clearance", 18),
        ("lockup-damping", 54), ("lockup-damping-d6.6", 9), ("lockup-damping-d33.6", 9),
        ("lockup-pinned-imperfection", 10), ("lockup-pinned-imperfection-long", 10),
        ("lockup-damping-elements", 12), ("imperfection-pinned-pipes-damped", 30),
        ("imperfection-pinned-pipes-ri1", 30), ("imperfection-pinned-large", 10),
    ],
)  # fmt: skip
def test_issue16_specs_expand(name, runs):
    from sim.study.spec import load_spec

    cases = load_spec(name).expand()
    assert len(cases) == runs
    assert len({c.key for c in cases}) == runs
