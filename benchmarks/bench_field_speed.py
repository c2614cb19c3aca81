"""Speed of the studies at the field scale (issue 17): Fig. 8 cases with and
without the levers, measured in the same run, with their events.

1. Where the time goes: for each case the step, which stability limit binds
   (axial wave, shear-rotation, wall contact), the steps, the active elements
   at the end and the ns per element-step.
2. The time-step lever, `numerics.axial_stiffness_scale` (EA alone softened,
   which lifts the axial-wave limit that binds for slender rods): each case is
   run with the reference (scale 1, today's engine) and the lever, alternating,
   `--repeats` times; best-of CPU and wall times, their ratio, and l_h, P_h,
   l_l of both with the relative change (flagged beyond 2 %).
3. Scheduling across Dask workers: the makespan on `--workers` workers of the
   spec's order against longest-first (`sim.study.runner.longest_first`), from
   per-case times: a results table (`--results fig8.results.csv`, its
   wall_time_s) or else the planned element-steps of the whole spec.

The machine is shared: the load average is printed; compare ratios, not times.

Run: .venv/bin/python benchmarks/bench_field_speed.py [--cases 0.01:0.03,0.003:0.03]
     [--scale 0.1] [--repeats 2] [--results fig8.results.csv]
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import time
from typing import Any

from sim.engine import simulate
from sim.engine.run import explicit_part
from sim.engine.stability import choose_dt, step_limit
from sim.events import P_H_HALF_WINDOW_M
from sim.study.runner import longest_first, planned_cost
from sim.study.spec import StudyCase, builtin_specs, load_spec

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


def run_once(sc: StudyCase, scale: float) -> dict[str, Any]:
    case = sc.case.with_overrides({"numerics.axial_stiffness_scale": scale})
    stop = P_H_HALF_WINDOW_M if sc.stop == "helical" else None
    c0, t0 = time.process_time(), time.perf_counter()
    res = simulate(case, stop_after_helical_m=stop)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    md = res.metadata
    ev = {k: getattr(res.events, k) for k in EVENTS}
    return {
        "cpu": cpu, "wall": wall, "dt": choose_dt(explicit_part(case)), "steps": md["steps"],
        "element_steps": md["element_steps"], "ns": cpu * 1e9 / max(1, md["element_steps"]),
        "l_end": float(res.injected_length_m.max()) if len(res.injected_length_m) else math.nan, **ev,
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="0.01:0.01,0.01:0.03,0.01:0.068", help="xi_dr:xi_r,...")
    ap.add_argument("--scale", type=float, default=0.1, help="numerics.axial_stiffness_scale")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--results", help="a fig8 results table, for the schedule part")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.1f} (2 cores)")
    for item in args.cases.split(","):
        xi_dr, xi_r = (float(s) for s in item.split(":"))
        sc = fig8_case(xi_dr, xi_r)
        print(f"\nFig. 8 case xi_dr = {xi_dr:g}, xi_r = {xi_r:g}: {sc.case.numerics.element_length_m * 1e3:.3f} mm "
              f"elements, v = {sc.case.injection.speed_m_s:.3g} m/s; omega^2 of the step limit: "
              f"{binding_limit(sc)}")  # fmt: skip
        runs: dict[float, list[dict[str, Any]]] = {1.0: [], args.scale: []}
        for _ in range(args.repeats):
            for scale in runs:  # alternating: the reference, then the lever
                runs[scale].append(run_once(sc, scale))
        ref, new = runs[1.0], runs[args.scale]
        for scale, rs in runs.items():
            r = rs[0]
            print(f"  scale {scale:<5g} dt {r['dt']:.3g} s, {r['steps']} steps, "
                  f"{r['element_steps']:.3g} element-steps to l = {r['l_end']:.3f} m "
                  f"({r['l_end'] / sc.case.numerics.element_length_m:.0f} active elements); best CPU "
                  f"{min(x['cpu'] for x in rs):.2f} s, wall {min(x['wall'] for x in rs):.2f} s, "
                  f"{min(x['ns'] for x in rs):.1f} ns/element-step; {fmt_events(r)}")  # fmt: skip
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
    schedule_part(args.results, args.workers)
    print(f"\nload average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
