"""Speed of the studies at the field scale (issue 17): Fig. 8 cases with and
without the levers, measured in the same run, with their events.

1. Where the time goes: for each case the step, which stability limit binds
   (axial wave, shear-rotation, wall contact), the steps, the active elements
   at the end and the ns per element-step.
2. The levers of issue 17 (`--set`, one set per run of this script): the
   resolution (`elements_per_lambda`, 60 in the spec), `numerics.mass_scale`
   (all the inertia, not the weight: every step limit rises as its square
   root), `numerics.rotary_inertia_scale` (the shear-rotation limit, which
   binds as much as the axial wave for the thinnest rods), `numerics.dt_safety`,
   `tip_cut` f (the first-injected part of the rod, where the compression stays
   below f P_s, Eq. 1, left out and replaced by its sliding friction on the tip:
   what a reduced model of the straight part would give; lengths printed are
   of the whole rod):
   each case is run with the reference (today's engine) and the levers, alternating,
   `--repeats` times; best-of CPU and wall times, their ratio, and l_h, P_h,
   l_l of both with the relative change (flagged beyond 2 %).
3. With `--profile xi_dr:xi_r:length`: that case injected to `length` m,
   then the same 4000 steps from that state, repeated and alternating, with the
   full step and without one part at a time (rod-rod contact, the
   imperfection, the wall's contact and friction): ns per active element-step
   of each, so the difference is that part's cost (timing only: without a part
   the physics differ), and how often the self-contact list was rebuilt.
4. Scheduling across Dask workers: the makespan on `--workers` workers of the
   spec's order against longest-first (`sim.study.runner.longest_first`), from
   per-case times: a results table (`--results fig8.results.csv`, its
   wall_time_s) or else the planned element-steps of the whole spec.

The machine is shared: the load average is printed; compare ratios, not times.

Run: .venv/bin/python benchmarks/bench_field_speed.py [--cases 0.01:0.03,0.003:0.03]
     [--set numerics.mass_scale=4 | --set elements_per_lambda=40 ...] [--repeats 2]
     [--results fig8.results.csv]
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import time
from typing import Any

from sim.engine import run as engine_run
from sim.engine import simulate
from sim.engine.run import Injection, explicit_part
from sim.engine.stability import choose_dt, step_limit
from sim.errors import SimulationError
from sim.events import P_H_HALF_WINDOW_M
from sim.model import Case
from sim.study.runner import longest_first, planned_cost
from sim.study.spec import StudyCase, builtin_specs, load_spec
from sim.theory import predict

EVENTS = ("l_h_m", "P_h_n", "l_l_self_contact_m")
TOLERANCE = 0.02
"""Results may change by at most 2 % (issue 17)."""


def fig8_case(xi_dr: float, xi_r: float) -> StudyCase:
    for sc in load_spec(builtin_specs()["fig8"]).expand():
        if math.isclose(sc.params["xi_dr"], xi_dr) and math.isclose(sc.params["xi_r"], xi_r):
            return sc
    raise SystemExit(f"no Fig. 8 case at xi_dr = {xi_dr}, xi_r = {xi_r}")


def binding_limit(sc: StudyCase) -> str:
    lim = step_limit(explicit_part(sc.case))
    modes = {"axial": lim.omega_axial, "shear": lim.omega_shear, "contact": lim.omega_contact}
    total = sum(w * w for w in modes.values())
    return ", ".join(f"{k} {w * w / total:.0%}" for k, w in modes.items())


def with_levers(sc: StudyCase, overrides: dict[str, float]) -> tuple[Case, float]:
    """`sc`'s case with the levers: fields of the data model, `elements_per_lambda`
    (the resolution, as in the study specs) or `tip_cut` (below); and the length
    `tip_cut` leaves out, m."""
    over: dict[str, Any] = dict(overrides)
    if "elements_per_lambda" in over:
        over["numerics.element_length_m"] = sc.case.wavelength_m / over.pop("elements_per_lambda")
    cut = over.pop("tip_cut", 0.0)
    case = sc.case.with_overrides(over) if over else sc.case
    l_cut = (
        cut * predict(case)["P_s"] / (case.friction.mu_dynamic_axial * case.rod.weight_per_length)
    )
    return case, l_cut


class _CutInjection(Injection):
    """An injection whose first-injected `l_cut` (the tip end: the least compressed
    part, which lies straight and slides) is left out and replaced by its sliding
    friction mu w l_cut, a constant force on the tip (horizontal pipe, the rod
    sliding forward: a measurement of what a reduced model of that part would give,
    not a model for lock-up)."""

    l_cut = 0.0

    def __init__(self, case: Case, **kw: Any) -> None:
        super().__init__(case, **kw)
        fr = case.friction.mu_dynamic_axial * case.rod.weight_per_length * self.l_cut
        self.stepper.set(tip_fx=-fr)


def run_once(sc: StudyCase, overrides: dict[str, float]) -> dict[str, Any]:
    case, l_cut = with_levers(sc, overrides)
    stop = P_H_HALF_WINDOW_M if sc.stop == "helical" else None
    c0, t0 = time.process_time(), time.perf_counter()
    try:
        if l_cut > 0:
            _CutInjection.l_cut = l_cut
            engine_run.Injection = _CutInjection  # type: ignore[misc]
        res = simulate(case, stop_after_helical_m=stop)
    except SimulationError as exc:  # a blow-up is a result too: printed, compared
        return {"error": str(exc).split(":")[0], "cpu": time.process_time() - c0,
                "wall": time.perf_counter() - t0}  # fmt: skip
    finally:
        engine_run.Injection = Injection  # type: ignore[misc]
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    md = res.metadata
    ev = {k: getattr(res.events, k) for k in EVENTS}
    for k in ("l_h_m", "l_l_self_contact_m"):  # lengths of the whole rod
        ev[k] = None if ev[k] is None else ev[k] + l_cut
    return {
        "cpu": cpu, "wall": wall, "dt": choose_dt(explicit_part(case)), "steps": md["steps"],
        "element_steps": md["element_steps"], "ns": cpu * 1e9 / max(1, md["element_steps"]),
        "l_end": (float(res.injected_length_m.max()) if len(res.injected_length_m) else math.nan)
        + l_cut,
        "error": None, **ev,
    }  # fmt: skip


def fmt_events(r: dict[str, Any]) -> str:
    return "  ".join(f"{k} {r[k]:.4f}" if r[k] is not None else f"{k} -" for k in EVENTS)


def makespan(times: list[float], workers: int) -> float:
    """List scheduling: each task goes to the first worker free, in the given order."""
    free = [0.0] * workers
    for t in times:
        i = free.index(min(free))
        free[i] += t
    return max(free)


def schedule_part(results: str | None, workers: int) -> None:
    cases = load_spec(builtin_specs()["fig8"]).expand()
    if results:
        with open(results, newline="") as fh:
            wall = {r["key"]: float(r["wall_time_s"] or 0) for r in csv.DictReader(fh)}
        cost = {c.key: wall.get(c.key, 0.0) for c in cases}
        what = f"wall_time_s of {results}"
    else:
        cost = {c.key: planned_cost(c) for c in cases}
        what = "planned element-steps"
    spec_order = makespan([cost[c.key] for c in cases], workers)
    lpt = makespan([cost[c.key] for c in longest_first(cases)], workers)
    bound = max(sum(cost.values()) / workers, max(cost.values()))
    print(f"\nFig. 8 schedule on {workers} workers ({what}):")
    print(f"  spec order {spec_order:.4g}, longest first {lpt:.4g} (ratio {spec_order / lpt:.2f}),"
          f" lower bound {bound:.4g}")  # fmt: skip


PROFILE_STEPS = 4000
PARTS: dict[str, dict[str, Any]] = {
    "full step": {},
    "without rod-rod contact": {"self_on": False},
    "without the imperfection": {"imp_force": 0.0},
    "without wall contact and friction": {"wall_on": False},
}


def profile_part(spec: str, repeats: int) -> None:
    import copy

    xi_dr, xi_r, length = (float(s) for s in spec.split(":"))
    sc = fig8_case(xi_dr, xi_r)
    inj = Injection(sc.case)
    c0 = time.process_time()
    inj.run(length / sc.case.injection.speed_m_s)
    st = inj.stepper
    cpu = time.process_time() - c0
    print(f"\nprofile: xi_dr = {xi_dr:g}, xi_r = {xi_r:g} to l = {inj.length:.3f} m: {st.it} steps, "
          f"{inj.element_steps:.3g} element-steps, {cpu:.1f} s CPU (compile included if cold), "
          f"{st.counters.n_builds[0]} self-contact list builds (one per "
          f"{st.it / max(1, st.counters.n_builds[0]):.0f} steps)")  # fmt: skip
    best: dict[str, float] = {}
    for _ in range(repeats):
        for name, change in PARTS.items():
            s = copy.deepcopy(st)
            s.set(**change)
            m = s.props.n_elements - s.i0
            c = time.process_time()
            s.advance(s.it + PROFILE_STEPS)
            ns = (time.process_time() - c) / (PROFILE_STEPS * m) * 1e9
            best[name] = min(best.get(name, math.inf), ns)
    full = best["full step"]
    print(f"  {m} active elements; best of {repeats}, ns per active element-step:")
    for name, ns in best.items():
        part = (
            ""
            if name == "full step"
            else f"  (that part: {full - ns:+.1f} ns, {(full - ns) / full:.0%})"
        )
        print(f"    {name:<34} {ns:5.1f}{part}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--cases", default="0.01:0.01,0.01:0.03,0.01:0.068", help="xi_dr:xi_r,... ('' none)"
    )
    ap.add_argument(
        "--set", action="append", default=[], help="a lever, key=value (default: "
        "numerics.mass_scale=4)",
    )  # fmt: skip
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--results", help="a fig8 results table, for the schedule part")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--profile", help="xi_dr:xi_r:length, e.g. 0.002:0.03:2.0")
    args = ap.parse_args()
    levers = {k: float(v) for k, v in (s.split("=", 1) for s in args.set)}
    levers = levers or {"numerics.mass_scale": 4.0}
    print(f"levers: {levers}")
    print(f"load average at start: {os.getloadavg()[0]:.1f} (2 cores)")
    warm = fig8_case(0.076, 0.03).case.with_overrides({"injection.target_length_m": 0.05})
    simulate(warm)  # compile / load the kernels before the first timed run
    for item in filter(None, args.cases.split(",")):
        xi_dr, xi_r = (float(s) for s in item.split(":"))
        sc = fig8_case(xi_dr, xi_r)
        print(f"\nFig. 8 case xi_dr = {xi_dr:g}, xi_r = {xi_r:g}: {sc.case.numerics.element_length_m * 1e3:.3f} mm "
              f"elements, v = {sc.case.injection.speed_m_s:.3g} m/s; omega^2 of the step limit: "
              f"{binding_limit(sc)}")  # fmt: skip
        runs: dict[str, list[dict[str, Any]]] = {"reference": [], "levers": []}
        for _ in range(args.repeats):
            for name, ov in (("reference", {}), ("levers", levers)):  # alternating
                runs[name].append(run_once(sc, ov))
        ref, new = runs["reference"], runs["levers"]
        for name, rs in runs.items():
            r = rs[0]
            if r["error"]:
                print(f"  {name:<9} {r['error']} after {r['cpu']:.1f} s CPU")
                continue
            print(f"  {name:<9} dt {r['dt']:.3g} s, {r['steps']} steps, "
                  f"{r['element_steps']:.3g} element-steps to l = {r['l_end']:.3f} m "
                  f"({r['l_end'] / sc.case.numerics.element_length_m:.0f} active elements); best CPU "
                  f"{min(x['cpu'] for x in rs):.2f} s, wall {min(x['wall'] for x in rs):.2f} s, "
                  f"{min(x['ns'] for x in rs):.1f} ns/element-step; {fmt_events(r)}")  # fmt: skip
        if ref[0]["error"] or new[0]["error"]:
            same = bool(ref[0]["error"]) == bool(new[0]["error"])
            print(f"  {'both fail' if same else 'RESULT CHANGED: one of them fails'}")
            continue
        cpu_ratio = min(x["cpu"] for x in ref) / min(x["cpu"] for x in new)
        wall_ratio = min(x["wall"] for x in ref) / min(x["wall"] for x in new)
        changes = []
        for k in EVENTS:
            a, b = ref[0][k], new[0][k]
            if a is None or b is None:
                changes.append(f"{k} {'same (none)' if a is None and b is None else 'MISSING'}")
            else:
                d = b / a - 1
                changes.append(f"{k} {d:+.1%}{' BEYOND 2 %' if abs(d) > TOLERANCE else ''}")
        print(
            f"  speed-up CPU {cpu_ratio:.2f}x, wall {wall_ratio:.2f}x; change: {', '.join(changes)}"
        )
    if args.profile:
        profile_part(args.profile, max(3, args.repeats))
    schedule_part(args.results, args.workers)
    print(f"\nload average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
