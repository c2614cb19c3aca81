"""Speed of the engine against PyElastica, and the paper's case to lock-up.

1. The same problem in both codes, in one run: the paper's rod (5 mm elements,
   100 / 400 / 1600 of them) under gravity, lying on a frictional support and
   sliding along it at 0.1 m/s, with the same time step and step count.
   PyElastica: CosseratRod + GravityForces + RodPlaneContactWithAnisotropicFriction
   on a Plane, PositionVerlet, one Python call per step (its interface).
   This engine: the same rod on the bottom of a wide pipe (D = 1 m, which the
   rod sees as a plane), pipe contact and implicit Coulomb friction, all steps
   in one numba call. Prints ns per element-step for both and the ratio.
2. The full rod-in-pipe step (contact and friction) in the paper's D = 12 mm
   case, warm, injected to 0.2 m past lock-up (target under 3 s on one core):
   without rod-rod contact (the rod passes through itself: today's step), with
   it (target under 1.5 x the step cost), and with Kelvin-Voigt damping (target
   under 2 x): wall and CPU time, ns per active element-step, the cost ratios.

3. The D = 12 mm case to lock-up, its first self-contact (issue 17: target
   under 0.5 s warm), today's engine against the step levers of issue 17
   (`numerics.rotary_inertia_scale`, `numerics.mass_scale`; `--lever` to choose),
   alternating, best of `--repeats` in CPU time: the ratio and the events of
   each (l_h, P_h, l_l), with their change (flagged beyond 2 %).

Run: .venv/bin/python benchmarks/bench_engine.py [--only-lockup] [--lever
numerics.mass_scale=2 ...] (PyElastica: pip install pyelastica==1.0.0, the
`bench` extra; skipped with a message when missing).
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from sim.engine import kernels as K
from sim.engine import simulate
from sim.engine.run import build_params, resting_sink_m
from sim.engine.state import Stepper, make_params, rod_props, straight_state
from sim.presets import DEFAULT

SIZES = (100, 400, 1600)
ELEMENT_M = 5e-3
SPEED = 0.1
STEPS = {100: 4000, 400: 2000, 1600: 600}
REPEATS = 5
"""Timed repeats of this engine (PyElastica: 3); medians are printed (the
machine is shared)."""
SLOPE_RAD = 0.55
"""The support slopes down along x by more than atan(mu): the rod keeps sliding."""
GRAVITY = 9.80665 * np.array([math.sin(SLOPE_RAD), 0.0, -math.cos(SLOPE_RAD)])


def this_engine(n: int, dt: float, steps: int) -> float:
    """ns per element-step of this engine on a rod sliding on a wide pipe's bottom."""
    case = DEFAULT.with_overrides(
        {"pipe.inner_diameter_m": 1.0, "pipe.inclination_rad": -SLOPE_RAD}
    )
    props = rod_props(case.rod, n, ELEMENT_M)
    z = -(case.dr_m + resting_sink_m(case))
    state = straight_state(props, (0.0, 0.0, z))
    state.v[0] = SPEED
    p = make_params(build_params(case, dt), imp_force=0.0, mode=K.MODE_FIXED)
    s = Stepper(props, state, p, n_out=10**6)
    s.advance(10)  # compile / warm up
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        status = s.advance(s.it + steps)
        times.append(time.perf_counter() - t0)
        if status != K.OK:
            raise RuntimeError(f"this engine stopped with status {status} at step {s.it}")
    sliding = float(s.state.v[0].mean())
    if not sliding > SPEED:
        raise RuntimeError(f"rod not sliding as expected (mean v = {sliding:.3g} m/s)")
    return statistics.median(times) / (steps * n) * 1e9


def pyelastica(n: int, dt: float, steps: int) -> float | None:
    """ns per element-step of PyElastica 1.0 on the same rod sliding on a plane."""
    try:
        import elastica as ea
    except ImportError:
        return None
    rod_m = DEFAULT.rod

    class Sim(ea.BaseSystemCollection, ea.Forcing, ea.Contact):  # type: ignore[misc]
        pass

    sim = Sim()
    rod = ea.CosseratRod.straight_rod(
        n,
        np.array([0.0, 0.0, rod_m.radius_m]),
        np.array([1.0, 0.0, 0.0]),
        np.array([0.0, 0.0, 1.0]),
        n * ELEMENT_M,
        rod_m.radius_m,
        rod_m.density_kg_m3,
        youngs_modulus=rod_m.youngs_modulus_pa,
        shear_modulus=rod_m.shear_modulus,
    )
    rod.velocity_collection[0, :] = SPEED
    sim.append(rod)
    plane = ea.Plane(plane_origin=np.zeros(3), plane_normal=np.array([0.0, 0.0, 1.0]))
    sim.append(plane)
    sim.add_forcing_to(rod).using(ea.GravityForces, acc_gravity=GRAVITY)
    mu = DEFAULT.friction.mu
    k = DEFAULT.contact_stiffness_n_m2 * ELEMENT_M
    sim.detect_contact_between(rod, plane).using(
        ea.RodPlaneContactWithAnisotropicFriction,
        k=k,
        nu=1e-3,
        slip_velocity_tol=1e-4,
        static_mu_array=np.array([mu, mu, mu]),
        kinetic_mu_array=np.array([mu, mu, mu]),
    )
    sim.finalize()
    stepper = ea.PositionVerlet()
    t = np.float64(0.0)
    for _ in range(10):  # compile / warm up
        t = stepper.step(sim, t, np.float64(dt))
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(steps):
            t = stepper.step(sim, t, np.float64(dt))
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / (steps * n) * 1e9


LEVERS = (
    "numerics.rotary_inertia_scale=4",
    "numerics.mass_scale=2",
    "numerics.mass_scale=4",
)
EVENTS = ("l_h_m", "P_h_n", "l_l_self_contact_m")


def lockup_part(levers: list[str], repeats: int) -> None:
    """D = 12 mm to the first self-contact: today's engine and each lever, alternating."""
    base = DEFAULT.with_overrides({"numerics.self_contact": False})  # stops at first contact
    cases = {"today's engine": base}
    for lever in levers:
        key, value = lever.split("=", 1)
        cases[lever] = base.with_overrides({key: float(value)})
    simulate(base.with_overrides({"injection.target_length_m": 0.05}))  # warm the cache
    cpu: dict[str, float] = {}
    res = {}
    for _ in range(repeats):
        for label, case in cases.items():
            c0 = time.process_time()
            res[label] = simulate(case)
            cpu[label] = min(cpu.get(label, math.inf), time.process_time() - c0)
    print(f"\nD = 12 mm to lock-up (first self-contact), warm, best of {repeats} (CPU s):")
    ref = res["today's engine"].events
    cpu_ref = cpu["today's engine"]
    for label, r in res.items():
        ev = r.events
        change = []
        for k in EVENTS:
            a, b = getattr(ref, k), getattr(ev, k)
            if a is None or b is None:
                change.append(f"{k} {b if b is None else f'{b:.4f}'}")
            else:
                d = b / a - 1
                flag = " BEYOND 2 %" if abs(d) > 0.02 else ""
                change.append(f"{k} {b:.4f} ({d:+.1%}{flag})")
        print(
            f"  {label:<36} {cpu[label]:.3f} s (x{cpu_ref / cpu[label]:.2f}), "
            f"{r.metadata['steps']} steps, {ev.stop_reason}: {', '.join(change)}"
        )


def main() -> None:
    import argparse

    from sim.engine import choose_dt

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only-lockup", action="store_true", help="part 3 only")
    ap.add_argument("--lever", action="append", help=f"key=value (default: {', '.join(LEVERS)})")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if args.only_lockup:
        lockup_part(args.lever or list(LEVERS), args.repeats)
        return

    dt = choose_dt(DEFAULT)
    print(f"rod on a frictional support, dt = {dt:.3g} s (this engine's automatic step)")
    print(
        f"{'elements':>9s} {'steps':>6s} {'this ns/el-step':>16s} {'PyElastica':>11s} {'ratio':>7s}"
    )
    missing = False
    for n in SIZES:
        steps = STEPS[n]
        ours = this_engine(n, dt, steps)
        ref = pyelastica(n, dt, steps)
        if ref is None:
            missing = True
            print(f"{n:>9d} {steps:>6d} {ours:>16.1f} {'-':>11s} {'-':>7s}")
        else:
            print(f"{n:>9d} {steps:>6d} {ours:>16.1f} {ref:>11.1f} {ref / ours:>6.1f}x")
    if missing:
        print("PyElastica is not installed: pip install pyelastica==1.0.0 (the `bench` extra)")

    simulate(DEFAULT.with_overrides({"injection.target_length_m": 0.05}))  # warm the cache
    print()
    print("paper D = 12 mm case, warm, median of 3 (cpu: this process's CPU time)")
    # the same injection (to where the default run stops, 0.2 m past lock-up) with
    # and without rod-rod contact (without it the rod passes through itself)
    end = simulate(DEFAULT).injected_length_m[-1]
    runs = {
        "no rod-rod contact (passes through itself)": DEFAULT.with_overrides(
            {
                "numerics.self_contact": False,
                "numerics.stop_at_lockup": False,
                "injection.target_length_m": float(end),
            }
        ),
        f"self-contact, {DEFAULT.numerics.lockup_overrun_m:g} m past lock-up": DEFAULT,
        "the same, Kelvin-Voigt tau = 3 ms": DEFAULT.with_overrides(
            {"numerics.material_damping_s": 3e-3}
        ),
    }
    ns_of = {}
    for label, case in runs.items():
        rows = []
        for _ in range(3):
            c0 = time.process_time()
            r = simulate(case)
            cpu = time.process_time() - c0
            rows.append(
                (r.metadata["wall_time_s"], cpu, cpu * 1e9 / r.metadata["element_steps"], r)
            )
        wall = statistics.median(x[0] for x in rows)
        cpu = statistics.median(x[1] for x in rows)
        ns = statistics.median(x[2] for x in rows)
        ns_of[label] = ns
        r = rows[0][3]
        print(
            f"  {label}: to {r.events.stop_reason} at l = {r.injected_length_m[-1]:.3f} m, "
            f"wall {wall:.2f} s, cpu {cpu:.2f} s, {r.metadata['steps']} steps, "
            f"{ns:.1f} ns per active element-step (cpu)"
        )
    names = list(ns_of)
    print(
        f"  self-contact step cost ratio {ns_of[names[1]] / ns_of[names[0]]:.2f} (target 1.5); "
        f"damped / undamped {ns_of[names[2]] / ns_of[names[1]]:.2f} (target 2)"
    )
    lockup_part(args.lever or list(LEVERS), args.repeats)


if __name__ == "__main__":
    main()
