"""`lockup simulate`: run the engine on a case and compare with the theory."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sim.commands import add_case_arguments, case_from_args, print_json

if TYPE_CHECKING:
    from sim.engine import SimResult


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate an injection to lock-up and compare l_h, P_h, l_l with the theory",
        description="Inject the case's rod into its pipe with the Cosserat-rod engine "
        "(default: the paper's D = 12 mm case) and print helical initiation l_h, the "
        "force P_h there and lock-up l_l beside the closed-form theory (Eqs. 3, 7, 9).",
    )
    add_case_arguments(p)
    p.add_argument("--json", action="store_true", help="print machine-readable JSON (SI units)")
    p.add_argument(
        "-o",
        "--output",
        metavar="FILE",
        help="save the run: FILE.mcap (the recording format) or FILE.npz (numpy arrays)",
    )
    p.add_argument(
        "--until-helical",
        action="store_true",
        help="stop 2 cm of injection after helical initiation (enough for P_h)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)


def summary(result: SimResult) -> dict[str, Any]:
    """The paper's symbols (SI) for the simulation, the theory and their ratios."""
    from sim.theory import predict

    pred = predict(result.case)
    ev = result.events
    sim = {
        "l_s": ev.l_s_m,
        "l_h": ev.l_h_m,
        "P_h": ev.P_h_n,
        "P_h_std": ev.P_h_std_n,
        "l_l": ev.l_l_self_contact_m,
        "l_l_tip_stop": ev.l_l_tip_stop_m,
    }
    mu_w = result.case.friction.mu * result.case.rod.weight_per_length
    theory = {
        "l_s": pred["P_s"] / mu_w,
        "l_h": pred["l_h"],
        "P_h": pred["P_h"],
        "l_l": pred["l_l"],
    }
    ratio = {
        "l_s": None if ev.l_s_m is None else ev.l_s_m / theory["l_s"],
        "l_h": None if ev.l_h_m is None else ev.l_h_m / pred["l_h"],
        "P_h": None if ev.P_h_n is None else ev.P_h_n / pred["P_h"],
        "l_l": None if ev.l_l_self_contact_m is None else ev.l_l_self_contact_m / pred["l_l"],
        "l_l_tip_stop": None if ev.l_l_tip_stop_m is None else ev.l_l_tip_stop_m / pred["l_l"],
    }
    meta = result.metadata
    return {
        "case": result.case.name,
        **sim,
        "theory": theory,
        "ratio": ratio,
        "stop_reason": ev.stop_reason,
        "injected_length": float(result.injected_length_m[-1])
        if result.injected_length_m.size
        else 0.0,
        "injector": meta["injector"],
        "dt": meta["dt_s"],
        "n_elements": meta["n_elements"],
        "max_penetration_over_dr": meta["max_penetration_over_dr"],
        "wall_time": meta["wall_time_s"],
        "seed": meta["seed"],
    }


def _fmt(value: float | None, scale: float, unit: str) -> str:
    return "not reached" if value is None else f"{value * scale:.4g} {unit}"


def format_summary(s: dict[str, Any]) -> str:
    rows = (
        ("sinusoidal onset l_s (Eqs. 1, 6)", "l_s", "l_s", 1.0, "m"),
        ("helical initiation l_h (Eq. 7)", "l_h", "l_h", 1.0, "m"),
        ("force at l_h, P_h (Eq. 3)", "P_h", "P_h", 1e3, "mN"),
        ("lock-up l_l, self-contact (Eq. 9)", "l_l", "l_l", 1.0, "m"),
        ("lock-up l_l, tip stops (Eq. 9)", "l_l_tip_stop", "l_l", 1.0, "m"),
    )
    lines = [
        f"Simulation of case {s['case']!r} ({s['injector']} injector, {s['n_elements']} "
        f"elements, dt = {s['dt']:.3g} s, seed {s['seed']})",
        f"stopped by {s['stop_reason']} at l = {s['injected_length']:.3f} m after "
        f"{s['wall_time']:.1f} s; largest wall penetration {s['max_penetration_over_dr']:.3g} dr",
        "",
        f"  {'':<36s} {'simulation':>14s} {'theory':>12s} {'ratio':>8s}",
    ]
    lines.insert(2, "phases: " + _phases(s))
    for label, key, tkey, scale, unit in rows:
        ratio = s["ratio"][key]
        lines.append(
            f"  {label:<36s} {_fmt(s[key], scale, unit):>14s} "
            f"{_fmt(s['theory'][tkey], scale, unit):>12s} "
            f"{'' if ratio is None else f'{ratio:.3f}':>8s}"
        )
    return "\n".join(lines)


def _phases(s: dict[str, Any]) -> str:
    """straight -> sinusoidal -> helical -> lock-up, with the lengths reached."""
    parts = ["straight"]
    for name, key in (("sinusoidal", "l_s"), ("helical", "l_h"), ("lock-up", "l_l")):
        if s[key] is None:
            break
        parts.append(f"{name} at {s[key]:.3f} m")
    return " -> ".join(parts)


def save(result: SimResult, path: str) -> Path:
    """Write the run to .mcap (the recording format) or .npz (numpy)."""
    from sim.errors import ConfigError

    p = Path(path)
    if p.suffix == ".npz":
        return result.save_npz(p)
    if p.suffix == ".mcap":
        from sim.recording.simulated import write_simulation

        write_simulation(result, p)
        return p
    raise ConfigError(f"-o {path}: unknown file type {p.suffix!r} (allowed: .mcap, .npz)")


def run(args: argparse.Namespace) -> int:
    from sim.engine import simulate

    case = case_from_args(args)
    result = simulate(
        case,
        progress=not (args.no_progress or args.json),
        stop_after_helical_m=0.02 if args.until_helical else None,
    )
    s = summary(result)
    if args.output:
        s["output"] = str(save(result, args.output))
    if args.json:
        print_json(s)
    else:
        print(format_summary(s))
        if args.output:
            print(f"saved {s['output']}")
    return 0
