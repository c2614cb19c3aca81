"""The engine's kernels against closed forms, at several resolutions.

Each test builds a rod with `sim.engine.state` and runs `kernels.advance` in
MODE_FIXED (nodes/elements held at one end) with the physics it needs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.engine import kernels as K
from sim.engine.run import build_params, resting_sink_m
from sim.engine.stability import step_limit
from sim.engine.state import Stepper, make_params, rod_props, straight_state
from sim.model import G_STANDARD, Case, Rod
from sim.presets import DEFAULT, PAPER_ROD
from sim.theory import sinusoidal_load, sinusoidal_wavelength

ROD = PAPER_ROD
EI = ROD.bending_stiffness
W = ROD.weight_per_length
GA = ROD.shear_modulus * ROD.area_m2


def stepper(
    n: int,
    length: float,
    *,
    nfix_nodes: int = 1,
    nfix_elems: int = 1,
    gravity: bool = True,
    damping: float = 0.0,
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    case: Case = DEFAULT,
    safety: float = 0.5,
    rod: Rod = ROD,
) -> Stepper:
    props = rod_props(rod, n, length / n)
    p = make_params(
        dt=safety * step_limit(case, length / n).dt_crit_s,
        gz=-G_STANDARD if gravity else 0.0,
        lab_damp=damping,
        mode=K.MODE_FIXED,
        nfix_nodes=nfix_nodes,
        nfix_elems=nfix_elems,
    )
    return Stepper(props, straight_state(props, start), p, n_out=10**6)


def on_the_wall(s: Stepper, case: Case, **changes: float) -> None:
    """Give `s` the pipe wall, gravity and friction of `case` (MODE_FIXED kept)."""
    p = build_params(case, s.dt)
    s.params = make_params(
        p, mode=K.MODE_FIXED, nfix_nodes=s.params.nfix_nodes, nfix_elems=s.params.nfix_elems,
        imp_force=0.0, **changes,
    )  # fmt: skip


@pytest.mark.parametrize("n", [10, 20, 40])
def test_cantilever_under_gravity(n):
    # The discrete clamp (node 0 and element 0's directors) acts at the first
    # element's midpoint: the free span is L - l0 / 2, and the rod is shearable
    # (Timoshenko with B = diag(GA, GA, EA), no shear correction factor).
    L = 0.02
    s = stepper(n, L, damping=200.0)
    assert s.run_for(0.25) == K.OK
    span = L - 0.5 * L / n
    timoshenko = W * span**4 / (8 * EI) + W * span**2 / (2 * GA)
    deflection = -s.state.x[2, -1]
    assert deflection == pytest.approx(timoshenko, rel=0.02)
    # against Euler-Bernoulli on the full length the error falls as 1 / n
    eb = W * L**4 / (8 * EI)
    assert abs(deflection / eb - 1) < 2.0 / n + 0.03


@pytest.mark.parametrize("n", [10, 20, 40])
def test_cantilever_tip_load(n):
    L = 0.02
    s = stepper(n, L, gravity=False, damping=200.0)
    load = 2e-4
    s.set(tip_fz=-load)
    assert s.run_for(0.25) == K.OK
    span = L - 0.5 * L / n
    timoshenko = load * span**3 / (3 * EI) + load * span / GA
    assert -s.state.x[2, -1] == pytest.approx(timoshenko, rel=0.02)


@pytest.mark.parametrize("n", [16, 32])
def test_euler_buckling_of_a_clamped_column(n):
    # Clamped-free column under a dead axial load: P_cr = pi^2 EI / (4 L^2) on
    # the effective span. Below the load a kick dies out, above it grows.
    L = 0.03
    span = L - 0.5 * L / n
    p_cr = math.pi**2 * EI / (4 * span**2)
    growth = {}
    for factor in (0.97, 1.03):
        s = stepper(n, L, gravity=False)
        s.set(tip_fx=-factor * p_cr)
        s.state.v[1, :] = 1e-4 * np.linspace(0, 1, n + 1) ** 2  # a small lateral kick
        tip = []
        for _ in range(100):
            assert s.run_for(0.005) == K.OK
            tip.append(abs(s.state.x[1, -1]))
        # largest tip excursion late against early (the first mode's period is ~60 ms)
        growth[factor] = max(tip[70:]) / max(tip[:30])
    assert growth[0.97] < 1.2
    assert growth[1.03] > 10.0


@pytest.mark.parametrize("n", [30, 60])
def test_rod_dragged_on_the_pipe_bottom(n):
    # A rod lying in the pipe, pulled axially at one end: tension = mu w l.
    case = DEFAULT
    L = 0.3
    dr = case.dr_m
    s = stepper(n, L, nfix_elems=0, start=(0.0, 0.0, -(dr + resting_sink_m(case))))
    on_the_wall(s, case, vd_x=-0.05)
    assert s.run_for(0.6) == K.OK
    # sliding friction does not damp axial waves: average the 1 kHz output
    k = s.n_samples
    tension = -s.out.force[k - 300 : k].mean()
    assert tension == pytest.approx(case.friction.mu * W * L, rel=0.01)


def test_sliding_rod_decelerates_at_mu_g_and_sticks():
    # Released at v0 on the bottom: v = v0 - mu g t; it slides v0^2 / (2 mu g), stops
    # and stays (the friction torque leaves a small rocking that dies out).
    case = DEFAULT
    s = stepper(20, 0.1, nfix_nodes=0, nfix_elems=0)
    s.state.x[2] = -(case.dr_m + resting_sink_m(case))
    on_the_wall(s, case)
    v0 = 0.2
    s.state.v[0] = v0
    x0 = s.state.x[0].mean()
    s.run_for(0.01)
    v1 = s.state.v[0].mean()
    s.run_for(0.01)
    decel = (v1 - s.state.v[0].mean()) / 0.01
    mu_g = case.friction.mu * G_STANDARD
    assert decel == pytest.approx(mu_g, rel=0.02)
    s.run_for(0.25)
    assert s.state.x[0].mean() - x0 == pytest.approx(v0**2 / (2 * mu_g), rel=0.02)
    assert np.abs(s.state.v).max() < 1e-5


@pytest.mark.parametrize("n", [20, 40])
def test_energy_is_conserved_without_friction_and_damping(n):
    # A free rod (no gravity, wall, friction or damping) set vibrating in bending,
    # stretch and twist: kinetic and elastic energy trade, their sum stays.
    L = 0.1
    s = stepper(n, L, nfix_nodes=0, nfix_elems=0, gravity=False)
    xi = np.linspace(0, 1, n + 1)
    s.state.v[0] = 0.02 * np.cos(np.pi * xi)
    s.state.v[1] = 0.05 * np.sin(2 * np.pi * xi)
    s.state.v[2] = 0.03 * np.cos(3 * np.pi * xi)
    s.state.om[2] = 20.0 * np.sin(np.pi * np.linspace(0, 1, n))
    e0 = s.energies()
    total = []
    elastic = []
    for _ in range(40):
        assert s.run_for(0.005) == K.OK
        e = s.energies()
        total.append(e.sum())
        elastic.append(e[2] + e[3])
    assert max(elastic) > 0.3 * e0.sum()  # energy really moves between forms
    assert np.max(np.abs(np.array(total) / e0.sum() - 1)) < 0.01


def _wavelength(x: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float:
    """Dominant wavelength of y(x) over lo < x < hi (zero-padded spectrum)."""
    sel = (x > lo) & (x < hi)
    xs = np.linspace(x[sel].min(), x[sel].max(), 2048)
    ys = np.interp(xs, x[sel], y[sel])
    ys = (ys - ys.mean()) * np.hanning(ys.size)
    spec = np.abs(np.fft.rfft(ys, 16 * ys.size))
    freqs = np.fft.rfftfreq(16 * ys.size, xs[1] - xs[0])
    return float(1 / freqs[1:][np.argmax(spec[1:])])


def test_sinusoidal_buckling_wavelength_in_the_pipe():
    # A frictionless rod lying in the pipe, clamped at one end and pushed at the
    # other (which slides along the bottom) by a dead load 10 % above P_s (Eq. 1),
    # settles (with damping) into a sinusoid of wavelength lambda (Eq. 2); at
    # P > P_s Paslay & Bogy give 2 pi sqrt(2 EI / P).
    case = DEFAULT.with_overrides({"friction.dynamic": 0.0})
    dr = case.dr_m
    lam = sinusoidal_wavelength(EI, W, dr)
    load = 1.1 * sinusoidal_load(EI, W, dr)
    L = 6 * lam
    n = 180
    s = stepper(n, L, nfix_elems=1, start=(0.0, 0.0, -(dr + resting_sink_m(case))))
    on_the_wall(s, case, lab_damp=20.0, tip_fx=-load, tip_guided=True)
    s.state.v[1] = 1e-4 * np.random.default_rng(1).standard_normal(n + 1)
    assert s.run_for(1.0) == K.OK
    x, y = s.state.x[0], s.state.x[1]
    assert np.abs(y).max() > 0.2 * dr, "did not buckle"
    measured = _wavelength(x, y, 0.1 * L, 0.9 * L)
    assert measured == pytest.approx(lam, rel=0.05)
    assert measured == pytest.approx(2 * math.pi * math.sqrt(2 * EI / load), rel=0.06)


def test_line_contact_law_solves_eq16():
    dr, b, k = 4.42e-3, 3.7e-7, 2.1e5
    for delta in (1e-8, 1e-6, 1e-4):
        n = K.line_contact_force(delta, dr, b, k)
        back = b * n * (2 / 3 + math.log(dr / (b * n))) + n / k
        assert back == pytest.approx(delta, rel=1e-9)
        assert n < k * delta


def test_material_damping_decays_a_bending_mode_at_omega_squared_tau():
    # Kelvin-Voigt damping (numerics.material_damping_s), implicit: at the
    # undamped step, a free-free rod's first bending mode (omega = 4.730^2
    # sqrt(EI / rho A) / L^2) loses energy as exp(-omega^2 tau t); 10 ms (a
    # damping ratio ~ 100 on the element-scale modes) stays stable.
    L, n = 0.1, 20
    omega = 4.730**2 * math.sqrt(EI / ROD.mass_per_length) / L**2
    xi = np.linspace(0, 1, n + 1)
    # the first free-free mode shape (beta L = 4.730) as the initial velocity
    bl = 4.730
    shape = np.cosh(bl * xi) + np.cos(bl * xi) - 0.9825 * (np.sinh(bl * xi) + np.sin(bl * xi))
    for tau in (1e-4, 3e-4):
        s = stepper(n, L, nfix_nodes=0, nfix_elems=0, gravity=False)
        s.set(tau=tau)
        s.state.v[1] = 0.01 * shape
        e0 = s.energies().sum()
        t = 0.1
        assert s.run_for(t) == K.OK
        ratio = s.energies().sum() / e0
        assert ratio == pytest.approx(math.exp(-(omega**2) * tau * t), rel=0.1), tau
    s = stepper(n, L, nfix_nodes=0, nfix_elems=0, gravity=False)
    s.set(tau=1e-2)
    s.state.v[1] = 0.05 * np.cos(2 * np.pi * xi)
    s.state.om[2] = 20.0
    e0 = s.energies().sum()
    last = e0
    for _ in range(20):
        assert s.run_for(0.005) == K.OK
        e = s.energies().sum()
        assert e <= last * (1 + 1e-9)
        last = e
    assert last < 0.5 * e0


def test_material_damping_keeps_the_step():
    from sim.engine.run import Injection

    damped = DEFAULT.with_overrides({"numerics.material_damping_s": 3e-3})
    assert Injection(damped).dt == Injection(DEFAULT).dt


def test_step_limit_rules():
    # the shear-rotation mode sets the limit of the paper's rod at 5 mm elements
    lim = step_limit(DEFAULT)
    assert lim.omega_shear > lim.omega_axial
    assert lim.dt_crit_s == pytest.approx(
        2 / math.sqrt(lim.omega_axial**2 + lim.omega_shear**2 + lim.omega_contact**2), rel=0.2
    )
    heavy = DEFAULT.with_overrides({"numerics.rotary_inertia_scale": 16.0})
    assert step_limit(heavy).dt_crit_s > 1.5 * lim.dt_crit_s
    finer = step_limit(DEFAULT, 1e-3).dt_crit_s
    assert finer < lim.dt_crit_s
