"""Contact of the rod with itself, and injection at a changing speed.

Two capsules against the closed form of the penalty law (force, damping,
friction), a drop that must not pass through; a straight rod held and pulled
back (P = -mu w l, Eq. 6 with the sign of the motion). The run of the paper's
case through lock-up is marked slow.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.engine import kernels as K
from sim.engine.run import Injection, simulate
from sim.engine.state import Stepper, make_params, rod_props
from sim.presets import DEFAULT, PAPER_ROD
from sim.theory import predict

ROD = PAPER_ROD
D = ROD.diameter_m
L = 10 * D  # length of the two touching elements
K_SELF = 2e5  # N/m^2


def two_capsules(delta: float, *, mu: float = 0.0, c: float = 0.0) -> Stepper:
    """Element 0 along x at z = 0 and element 4 along y above its middle at
    z = d - delta; elements 1-3 climb far away (no other pair is within d).
    No elastic forces, no gravity: the nodes only feel the contact."""
    props = rod_props(ROD, 5, L)._replace(shear_k=np.zeros(3), bend_k=np.zeros(3))
    x = np.array(
        [
            [0.0, L, L, L / 2, L / 2, L / 2],
            [0.0, 0.0, 0.0, -L / 2, -L / 2, L / 2],
            [0.0, 0.0, 10 * L, 10 * L, D - delta, D - delta],
        ]
    )
    q = np.repeat(np.eye(3)[:, :, None], 5, axis=2).copy()
    state = K.RodState(x=x, v=np.zeros((3, 6)), q=q, om=np.zeros((3, 5)))
    p = make_params(
        dt=1e-6, mode=K.MODE_FIXED, max_strain=1e9, radius=D / 2, el_len=L,
        self_on=True, k_self=K_SELF, c_self=c, mu_self=mu, self_gap=2, skin=0.25 * D,
    )  # fmt: skip
    return Stepper(props, state, p, n_out=10**5)


def test_penalty_force_of_two_crossing_capsules():
    delta = 0.01 * D
    s = two_capsules(delta)
    assert s.advance(1) == K.OK
    force = K_SELF * L * delta  # per element pair, shared by each element's two nodes
    m = s.props.mass
    dv = s.state.v[2]
    assert dv[4] * m[4] / s.dt == pytest.approx(force / 2, rel=1e-6)
    assert dv[5] * m[5] / s.dt == pytest.approx(force / 2, rel=1e-6)
    assert dv[0] * m[0] / s.dt == pytest.approx(-force / 2, rel=1e-6)
    assert np.abs(s.state.v[:2]).max() < 1e-12 * abs(dv).max()  # along the normal only
    assert np.abs(dv[1:4]).max() == pytest.approx(abs(dv[1]), rel=1e-9)  # nodes 2, 3 free
    assert dv[2] == dv[3] == 0.0
    c = s.counters
    assert c.self_pair.tolist() == [0, 4] and c.n_active[0] == 1
    assert c.max_self_pen[0] == pytest.approx(delta / D, rel=1e-6)


def test_contact_damping_adds_c_times_closing_speed():
    delta, c, w = 0.01 * D, 50.0, 0.02
    s = two_capsules(delta, c=c)
    s.state.v[2, 4:6] = -w  # element 4 moving down onto element 0
    assert s.advance(1) == K.OK
    m4 = s.props.mass[4]
    expected = (K_SELF * L * delta + c * L * w) / 2
    assert (s.state.v[2, 4] + w) * m4 / s.dt == pytest.approx(expected, rel=1e-6)


def test_no_contact_beyond_the_diameter():
    s = two_capsules(-0.01 * D)  # 1 % of d apart
    assert s.advance(5) == K.OK
    assert np.abs(s.state.v).max() == 0.0
    assert s.counters.self_it[0] == -1 and s.counters.n_pairs[0] >= 1  # a candidate


def test_friction_between_sliding_capsules_is_coulomb():
    # Element 4 pressed onto element 0 slides along x: the tangential impulse per
    # step is mu N dt (slip) and never reverses the slip.
    delta, mu, u = 0.01 * D, 0.5, 0.05
    s = two_capsules(delta, mu=mu)
    s.state.v[0, 4:6] = u
    assert s.advance(1) == K.OK
    n_force = K_SELF * L * delta
    m = s.props.mass
    # the impulse on element 4 (-J) against its slip, on element 0 (+J) along it
    j4 = (s.state.v[0, 4] - u) * m[4] + (s.state.v[0, 5] - u) * m[5]
    j0 = s.state.v[0, 0] * m[0] + s.state.v[0, 1] * m[1]
    assert -j4 == pytest.approx(mu * n_force * s.dt, rel=1e-6)
    assert j0 == pytest.approx(mu * n_force * s.dt, rel=1e-6)
    assert s.state.v[0, 4] > s.state.v[0, 0]  # still slipping the same way


def test_a_falling_capsule_does_not_pass_through():
    # Dropped at 0.3 m/s (faster than anything in the pipe but the snap to the
    # top) from just above: the penalty stops it within 5 % of d and throws it
    # back, slower (damped).
    zeta = 0.6
    m_len = ROD.mass_per_length
    s = two_capsules(-0.002 * D, c=2 * zeta * math.sqrt(K_SELF * m_len))
    s.state.v[2, 4:6] = -0.3
    s.set(dt=2e-6)
    lowest = math.inf
    for _ in range(400):
        assert s.advance(s.it + 5) == K.OK
        lowest = min(lowest, s.state.x[2, 4] - s.state.x[2, 0])
    assert lowest > 0.95 * D
    assert 0.0 < s.state.v[2, 4] - s.state.v[2, 0] < 0.3  # bounced, damped


def test_candidate_list_holds_every_close_pair():
    # A tight helix in the pipe (pitch 1.1 d, coils one turn apart nearly touch)
    # with some noise: the x-sorted cell list must find every pair of elements at
    # least `gap` apart whose segments are closer than d + skin (brute force).
    n, el, gap, skin = 400, 2.5e-3, 8, 0.25 * D
    radius = 4.4e-3
    turn = 2 * math.pi * radius
    pitch = 1.1 * D
    s_arc = np.arange(n + 1) * el * turn / math.hypot(turn, pitch)
    phase = 2 * math.pi * s_arc / turn
    rng = np.random.default_rng(3)
    x = np.stack([s_arc * pitch / turn, radius * np.sin(phase), -radius * np.cos(phase)])
    x += 2e-4 * rng.standard_normal(x.shape)
    props = rod_props(ROD, n, el)._replace(shear_k=np.zeros(3), bend_k=np.zeros(3))
    q = np.repeat(np.eye(3)[:, :, None], n, axis=2).copy()
    state = K.RodState(x=x, v=np.zeros((3, n + 1)), q=q, om=np.zeros((3, n)))
    p = make_params(
        dt=1e-7, mode=K.MODE_FIXED, max_strain=1e9, radius=D / 2, el_len=el,
        self_on=True, k_self=0.0, self_gap=gap, skin=skin,
    )  # fmt: skip
    s = Stepper(props, state, p, n_out=10)
    assert s.advance(1) == K.OK
    k = int(s.counters.n_pairs[0])
    found = {tuple(pair) for pair in s.self_contact.pairs[:, :k].T.tolist()}
    want = set()
    for a in range(n):
        for b in range(a + gap, n):
            c0, c1, c2, _, _ = K._closest(x, a, b)
            if c0 * c0 + c1 * c1 + c2 * c2 < (D + skin) ** 2:
                want.add((a, b))
    assert len(want) > n  # the coils touch all along
    assert found == want


def pressed_into_wall(delta: float, knee: float, k: float, k2: float) -> float:
    """The wall's normal force per length on a resting node sunk delta into it
    (one step from rest, no gravity, no elasticity)."""
    dr = 4e-3
    props = rod_props(ROD, 2, L)._replace(shear_k=np.zeros(3), bend_k=np.zeros(3))
    x = np.array([[0.0, L, 2 * L], [0.0, 0.0, 0.0], [0.0, 0.0, -(dr + delta)]])
    q = np.repeat(np.eye(3)[:, :, None], 2, axis=2).copy()
    state = K.RodState(x=x, v=np.zeros((3, 3)), q=q, om=np.zeros((3, 2)))
    p = make_params(
        dt=1e-6, mode=K.MODE_FIXED, max_strain=1e9, wall_on=True, dr=dr, k_wall=k,
        wall_knee=knee, k_wall2=k2, radius=D / 2, el_len=L,
    )  # fmt: skip
    s = Stepper(props, state, p, n_out=10)
    assert s.advance(1) == K.OK
    return float(s.state.v[2, 2] * props.mass[2] / s.dt / props.node_len[2])


def test_wall_stiffens_beyond_its_knee():
    # Eq. 20 (k delta) up to the knee, k + k2 beyond it; continuous at the knee
    k, k2, knee = 2e5, 1.8e6, 0.02 * D
    assert pressed_into_wall(0.5 * knee, knee, k, k2) == pytest.approx(k * 0.5 * knee, rel=1e-9)
    deep = 3 * knee
    assert pressed_into_wall(deep, knee, k, k2) == pytest.approx(k * deep + k2 * 2 * knee, rel=1e-9)
    assert pressed_into_wall(deep, math.inf, k, k2) == pytest.approx(k * deep, rel=1e-9)


def test_default_wall_barrier_and_its_step_limit():
    # the case's knee and stiff branch reach the kernel, and the step limit is
    # taken at the stiff branch
    from sim.engine.run import build_params
    from sim.engine.stability import step_limit

    num = DEFAULT.numerics
    p = build_params(DEFAULT, 1e-6)
    k = DEFAULT.contact_stiffness_n_m2
    assert p.wall_knee == pytest.approx(num.wall_knee_fraction * D)
    assert p.k_wall2 == pytest.approx((num.wall_stiffening - 1) * k)
    lim = step_limit(DEFAULT)
    assert lim.omega_contact == pytest.approx(
        math.sqrt(num.wall_stiffening * k / ROD.mass_per_length)
    )


def test_zigzag_load_of_the_discretised_rod():
    # 4 EI / l0^2 (the Voronoi points' bending) in series with GA (the elements'
    # shear); element_for_load inverts it with its margin
    from sim.engine.stability import element_for_load, zigzag_load_n

    ga = ROD.shear_modulus * math.pi * ROD.radius_m**2
    for el in (5e-3, 2.5e-3):
        bend = 4 * ROD.bending_stiffness / el**2
        case = DEFAULT.with_overrides({"numerics.element_length_m": el})
        assert zigzag_load_n(case) == pytest.approx(bend * ga / (bend + ga), rel=1e-12)
    assert zigzag_load_n(DEFAULT) == pytest.approx(0.777, abs=1e-3)
    el = element_for_load(DEFAULT, 1.4)
    assert el is not None
    assert zigzag_load_n(DEFAULT, el) == pytest.approx(1.5 * 1.4, rel=1e-9)
    assert element_for_load(DEFAULT, ga) is None  # beyond GA no element is enough


def short_straight(length_m: float = 0.3) -> Injection:
    case = DEFAULT.with_overrides({"injection.target_length_m": length_m + 0.05})
    return Injection(case)


def test_chunks_continue_one_state():
    # advance() in pieces, at changing speeds, steps exactly what one schedule does
    a, b = short_straight(0.15), short_straight(0.15)
    assert a.advance(0.6, 0.1) and a.advance(0.2, 0.0) and a.advance(0.3, -0.05)
    for _ in range(6):
        assert b.advance(0.1, 0.1)
    assert b.advance(0.2, 0.0)
    assert b.advance(0.1, -0.05) and b.advance(0.2)
    assert a.stepper.it == b.stepper.it
    assert np.array_equal(a.state.x, b.state.x) and np.array_equal(a.state.om, b.state.om)
    assert a.length == pytest.approx(0.01 + 0.06 - 0.015, abs=0.1 * a.dt)  # to a step
    ra, rb = a.result(), b.result()
    assert np.array_equal(ra.force_n, rb.force_n)
    assert ra.speed_m_s is not None and rb.speed_m_s is not None
    assert np.array_equal(ra.speed_m_s, rb.speed_m_s)


def test_hold_relaxes_and_withdrawal_pulls_mu_w_l():
    # straight on the bottom (l < l_s): P = mu w l in, 0 < P < mu w l while held
    # (static friction keeps some), P = -mu w l on the way out (Eq. 6, sign of v)
    mu_w = DEFAULT.friction.mu * DEFAULT.rod.weight_per_length
    run = short_straight()
    assert run.advance(2.9, 0.1)
    l_in = run.length
    k_in = run.stepper.n_samples
    out = run.stepper.out
    assert out.force[k_in - 20 : k_in].mean() == pytest.approx(mu_w * l_in, rel=0.03)
    assert run.advance(0.3, 0.0)
    assert run.length == pytest.approx(l_in, abs=1e-12)
    tip = run.tip_x_m
    assert run.advance(0.2)
    assert abs(run.tip_x_m - tip) < 1e-5  # at rest
    assert np.abs(run.state.v[:, run.stepper.i0 :]).max() < 1e-3
    k_hold = run.stepper.n_samples
    assert -0.05 * mu_w * l_in < out.force[k_hold - 10 : k_hold].mean() < 1.05 * mu_w * l_in
    assert run.advance(1.5, -0.1)
    k = run.stepper.n_samples
    assert out.length[k - 1] == pytest.approx(l_in - 0.15, abs=2e-3)
    # the last 10 cm pulled out (the nodes taken back at the injector jolt P: average)
    ratio = out.force[k - 1000 : k] / (mu_w * out.length[k - 1000 : k])
    assert ratio.mean() == pytest.approx(-1.0, abs=0.05)
    r = run.result()
    assert r.speed_m_s is not None and set(np.unique(r.speed_m_s)) == {-0.1, 0.0, 0.1}


@pytest.mark.slow
def test_d12_through_lockup_and_out_again():
    # Through lock-up to the overrun, then out: no self-penetration beyond 5 % of
    # d, the tip stops (lock-up by the experiments' definition) while P climbs,
    # the first self-contact is reported beside it.
    case = DEFAULT.with_overrides(
        {"injection.withdraw_speed_m_s": 0.1, "injection.withdraw_to_m": 0.5}
    )
    r = simulate(case)
    ev = r.events
    pred = predict(case)
    assert ev.stop_reason == "lockup"
    assert ev.l_h_m is not None and ev.l_l_tip_stop_m is not None
    assert ev.l_l_self_contact_m is not None and ev.l_h_m < ev.l_l_self_contact_m
    assert ev.l_h_m < ev.l_l_tip_stop_m < 2 * pred["l_l"]
    assert r.metadata["max_self_penetration_over_d"] < 0.05
    assert r.speed_m_s is not None
    inj = r.speed_m_s > 0
    l_in, p_in = r.injected_length_m[inj], r.force_n[inj]
    end = l_in.max()
    assert end == pytest.approx(ev.l_l_tip_stop_m + case.numerics.lockup_overrun_m, abs=0.02)
    late = p_in[l_in > end - 0.02].mean()
    assert late > 3 * pred["P_h"]  # steep after lock-up
    out = r.speed_m_s < 0
    assert r.injected_length_m[out].min() <= 0.5 + 1e-3
    assert np.median(r.force_n[out]) < 0  # pulled


def test_pinned_injector_is_a_pivoting_guide():
    # The driven node sits on the straddling element's line through the mouth,
    # the guide tilts once the rod buckles, and the pinned P(l) is mu w l before.
    case = DEFAULT.with_overrides(
        {"numerics.injector": "pinned", "injection.target_length_m": 0.75}
    )
    run = Injection(case)
    mouth = np.array([0.0, 0.0, run.z_inj])
    tilts = []
    while run.advance(0.05, 0.1) and run.length < 0.7:
        j = run.stepper.i0
        d3 = run.state.q[2, :, j]
        arm = run.state.x[:, j] - mouth
        # placed a step ago, on the line of d3 as it was then (it turned since)
        assert np.linalg.norm(np.cross(arm, d3)) <= 2e-3 * np.linalg.norm(arm) + 1e-15
        assert arm @ d3 <= 1e-12  # inside the injector
        tilts.append(math.degrees(math.acos(min(1.0, d3[0]))))
    assert max(tilts) > 1.0  # it turns with the sinusoid
    r = run.result()
    mu_w = DEFAULT.friction.mu * DEFAULT.rod.weight_per_length
    sel = np.abs(r.injected_length_m - 0.3) < 0.005
    assert r.force_n[sel].mean() == pytest.approx(mu_w * 0.3, rel=0.03)


def test_pinned_guide_holds_a_naturally_curved_rod():
    # The rod upstream in the guide is straight: its couple G kappa0 on the guide
    # balances the curved rod's at the exit. Without it the guide spun and the
    # spurious-rotation monitor stopped this run at its first verdict (l = 0.042 m).
    case = DEFAULT.with_overrides(
        {
            "numerics.injector": "pinned",
            "rod.natural_curvature_1_m": 4.0,
            "injection.target_length_m": 0.2,
        }
    )
    run = Injection(case)
    assert run.advance(1.2, 0.1)  # the monitor judges from 0.317 s on
    assert run.monitor.max_ratio < 0.1
