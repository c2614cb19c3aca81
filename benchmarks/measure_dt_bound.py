"""The true stability bound of the time step: results against dt / dt_crit.

`sim.engine.stability.step_limit` states a limit dt_crit from the axial, shear-
rotation and contact modes. This script runs the same case at a ladder of
numerics.dt_s = f dt_crit (several seeds; the refusal beyond
stability.TRUE_FRACTION and the run-time monitor are lifted here) and prints l_h, P_h, l_l, the largest
wall penetration and the monitor's largest rotation-energy ratio, so that
the fraction at which results stop converging can be read off. The bound used
by `choose_dt` (stability.TRUE_FRACTION) comes from this measurement (README,
"Validation").

Run: .venv/bin/python benchmarks/measure_dt_bound.py [--pipe 12e-3] [--seeds 0,1,2]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from sim.engine import simulate, stability, symptoms
from sim.engine.stability import step_limit
from sim.presets import paper_case

FRACTIONS = (0.25, 0.35, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.76, 0.85, 0.99)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pipe", type=float, default=12e-3, help="pipe diameter D, m")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--element", type=float, default=5e-3, help="element length, m")
    ap.add_argument("--fractions", default=",".join(map(str, FRACTIONS)))
    args = ap.parse_args()
    # Measure beyond the refused bound, with the run-time monitor off: raw results.
    stability.TRUE_FRACTION = 1.0
    symptoms.ROTATION_ENERGY_RATIO_LIMIT = math.inf
    symptoms.PENETRATION_LIMIT = math.inf
    symptoms.STRAIN_RATE_LIMIT_1_S = math.inf
    base = paper_case(args.pipe).with_overrides({"numerics.element_length_m": args.element})
    lim = step_limit(base)
    print(f"D = {args.pipe * 1e3:.1f} mm, element {args.element * 1e3:g} mm: {lim.describe()}")
    print(f"{'f':>5s} {'seed':>4s} {'l_h m':>7s} {'P_h mN':>7s} {'l_l m':>7s} {'pen/dr':>7s} "
          f"{'stop':>14s} {'wall s':>6s} {'rot/kin':>8s}")  # fmt: skip
    rows: dict[float, list[float]] = {}
    for f in (float(x) for x in args.fractions.split(",")):
        for seed in (int(s) for s in args.seeds.split(",")):
            case = base.with_overrides({"numerics.dt_s": f * lim.dt_crit_s, "numerics.seed": seed})
            t0 = time.perf_counter()
            try:
                r = simulate(case)
            except Exception as exc:  # a blow-up is a result here
                print(f"{f:5.2f} {seed:4d} failed: {str(exc)[:90]}")
                continue
            ev = r.events
            pen = float(r.metadata["max_penetration_over_dr"])
            rot = r.metadata.get("max_rotation_energy_ratio", math.nan)
            wall = time.perf_counter() - t0

            def g(x: float | None, s: float = 1.0) -> str:
                return f"{'-':>7s}" if x is None else f"{x * s:7.3f}"

            print(f"{f:5.2f} {seed:4d} {g(ev.l_h_m)} {g(ev.P_h_n, 1e3)} "
                  f"{g(ev.l_l_self_contact_m)} {pen:7.3f} {ev.stop_reason:>14s} {wall:6.1f} {rot:8.3g}",
                  flush=True)  # fmt: skip
            if ev.l_h_m is not None:
                rows.setdefault(f, []).append(ev.l_h_m)
    print("\nmean l_h per fraction:")
    for f, v in rows.items():
        print(f"  {f:5.2f}  {statistics.mean(v):.3f} m  (n = {len(v)})")


if __name__ == "__main__":
    main()
