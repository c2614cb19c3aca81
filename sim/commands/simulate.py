"""`lockup simulate`: run the engine on a case and compare with the theory."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sim.commands import Interrupts, add_case_arguments, case_from_args, print_json
from sim.events import P_H_HALF_WINDOW_M

if TYPE_CHECKING:
    from sim.engine import SimResult
    from sim.model import Case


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
        "l_s": pred["P_s"] / mu_w if mu_w > 0 else math.inf,  # Eqs. 1, 6; inf if frictionless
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


OUTPUT_SUFFIXES = (".mcap", ".npz")


def check_output_option(args: argparse.Namespace) -> Path | None:
    """Step 1: refuse a bad `-o` before any work (an input, a directory, an existing
    file, a missing or unwritable folder, a suffix other than .mcap or .npz)."""
    if not args.output:
        return None
    from sim.recording.files import check_output

    return check_output(args.output, OUTPUT_SUFFIXES, inputs=[args.config])


def run_engine(case: Case, args: argparse.Namespace, interrupts: Interrupts) -> SimResult:
    """Step 2: the simulation; a first Ctrl-C or SIGTERM ends it at the next check."""
    from sim.engine import simulate

    interrupts.soft = True
    try:
        result = simulate(
            case,
            progress=not (args.no_progress or args.json),
            stop=lambda _t, _l: interrupts.requested,
            stop_after_helical_m=P_H_HALF_WINDOW_M if args.until_helical else None,
        )
    finally:
        interrupts.soft = False
    if interrupts.requested:
        result = mark_interrupted(result, interrupts.signal or "interrupt")
    return result


def mark_interrupted(result: SimResult, signal_name: str) -> SimResult:
    """The result of a run stopped by a signal: stop reason "interrupted", and a
    metadata entry that says where."""
    import dataclasses

    length = float(result.injected_length_m[-1]) if result.injected_length_m.size else 0.0
    t = float(result.t_s[-1]) if result.t_s.size else 0.0
    meta = dict(result.metadata)
    meta["interrupted"] = (
        f"{signal_name} at t = {t:.4g} s, injected length {length:.4g} m: the run is incomplete"
    )
    events = dataclasses.replace(result.events, stop_reason="interrupted")
    return dataclasses.replace(result, events=events, metadata=meta)


def save(result: SimResult, path: str | Path, *, interrupted: str | None = None) -> Path:
    """Step 3: write the run to .mcap (the recording format) or .npz (numpy), under
    NAME.part, published as NAME when complete. An interrupted run stays NAME.part
    and says so (its metadata "interrupted")."""
    from sim.errors import ConfigError
    from sim.recording.files import atomic_output, claim, part_path

    p = Path(path)
    if p.suffix == ".npz":
        if interrupted is not None:
            final, fh = claim(p, "refuse")
            with fh:
                result.save_npz(fh)
            return part_path(final)
        with atomic_output(p) as (final, fh):
            result.save_npz(fh)
        return final
    if p.suffix == ".mcap":
        from sim.recording.simulated import write_simulation

        return write_simulation(result, p, interrupted=interrupted)
    raise ConfigError(f"-o {path}: unknown file type {p.suffix!r} (allowed: .mcap, .npz)")


def report(s: dict[str, Any], args: argparse.Namespace) -> None:
    """Step 4: the summary, as a table or JSON."""
    if args.json:
        print_json(s)
        return
    print(format_summary(s))
    if s.get("output"):
        print(f"saved {s['output']}")


def run(args: argparse.Namespace) -> int:
    case = case_from_args(args)
    output = check_output_option(args)
    with Interrupts() as interrupts:
        try:
            result = run_engine(case, args, interrupts)
            s = summary(result)
            if output is not None:
                s["output"] = str(save(result, output, interrupted=interrupts.signal))
        except KeyboardInterrupt:
            raise KeyboardInterrupt(_interrupted_text(interrupts.signal, output, None)) from None
    if interrupts.requested:
        raise KeyboardInterrupt(_interrupted_text(interrupts.signal, output, s))
    report(s, args)
    return 0


def _interrupted_text(
    signal_name: str | None, output: Path | None, s: dict[str, Any] | None
) -> str:
    from sim.recording.files import part_path

    where = "" if s is None else f" at l = {s['injected_length']:.3f} m"
    text = f"{signal_name or 'interrupt'}{where}"
    if output is None:
        return text + "; nothing saved (no -o)"
    part = part_path(output)
    if output.suffix == ".mcap" and part.exists():
        return (
            f"{text}; the incomplete run is in {part} (it says it was interrupted; "
            f"`lockup recover {part}` gives it a final name)"
        )
    if part.exists():
        return f"{text}; the incomplete run is in {part} (metadata 'interrupted')"
    return f"{text}; nothing saved ({output} was not written)"
