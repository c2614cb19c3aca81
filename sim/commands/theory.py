"""`lockup theory`: the closed-form predictions for a case."""

from __future__ import annotations

import argparse
from typing import Any

from sim.commands import add_case_arguments, case_from_args, print_json

# (key, label, unit, scale to display unit)
ROWS: tuple[tuple[str, str, str, float], ...] = (
    ("dr", "radial clearance dr", "mm", 1e3),
    ("lambda", "sinusoidal wavelength lambda (Eq. 2)", "mm", 1e3),
    ("P_s", "sinusoidal buckling load P_s (Eq. 1)", "mN", 1e3),
    ("P_h", "helical buckling load P_h (Eq. 3)", "mN", 1e3),
    ("b_h", "helix pitch at onset b_h", "mm", 1e3),
    ("l_h", "helical initiation length l_h (Eq. 7)", "m", 1.0),
    ("l_l", "lock-up length l_l (Eq. 9)", "m", 1.0),
    ("l_l_self_weight", "lock-up length, W_n = w + Eq. 5", "m", 1.0),
    ("l_l_curved", "lock-up length, curved rod (Eq. 10)", "m", 1.0),
    ("l_h_bar", "l_h / lambda (Eq. 21)", "", 1.0),
    ("P_h_bar", "P_h sqrt(dr/(EI w)) (Eq. 22)", "", 1.0),
    ("sigma_0", "outer-fibre stress at onset (Eq. 23)", "MPa", 1e-6),
    ("epsilon_0", "outer-fibre strain at onset", "%", 1e2),
)
GROUPS = ("mu", "nu", "phi", "eta", "xi_r", "xi_dr", "kappa_n_bar")


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "theory",
        help="closed-form predictions (Eqs. 1-10, 21-23) for a case",
        description="Print the paper's closed-form predictions and the dimensionless groups "
        "of Table 1 for a case (default: the paper's Fig. 3 case, D = 12 mm, v = 0.1 m/s).",
    )
    add_case_arguments(p)
    p.add_argument(
        "--helical",
        choices=("chen", "wu"),
        default="chen",
        help="P_h prefactor: Chen 1990 (the paper's, default) or Wu & Juvkam-Wold",
    )
    p.add_argument("--json", action="store_true", help="print machine-readable JSON (SI units)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from sim.theory import predict

    case = case_from_args(args)
    pred = predict(case, helical=args.helical)
    if args.json:
        print_json({"case": case.name, **pred})
        return 0
    print(format_table(case.name, pred))
    if case.friction.mu == 0:
        print("\n  frictionless (mu = 0): the injection force never builds up (Eq. 6), so the rod "
              "neither buckles by friction nor locks up: l_h = l_l = inf")  # fmt: skip
        return 0
    from sim.column import onset_delay

    delay = onset_delay(pred["xi_dr"], pred["mu"], injector=case.numerics.injector)
    print(f"\n  finite column ({case.numerics.injector} injector, load falling to the tip; "
          f"sim/column.py):\n  the onset comes {delay:.3f} x later than Eqs. 1, 6 and 7 assume; "
          f"l_h ~ {delay * pred['l_h']:.4g} m")  # fmt: skip
    return 0


def format_table(name: str, pred: dict[str, float]) -> str:
    lines = [f"Closed-form theory for case {name!r}", ""]
    for key, label, unit, scale in ROWS:
        lines.append(f"  {label:<40s} {pred[key] * scale:12.4g} {unit}")
    lines += ["", "  dimensionless groups (Table 1):"]
    lines.append("  " + "  ".join(f"{g} = {pred[g]:.4g}" for g in GROUPS))
    return "\n".join(lines)
