"""`lockup study`: run a parameter study on Dask and tabulate it against the theory."""

from __future__ import annotations

import argparse
import math
from typing import Any


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "study",
        help="run a parameter study (grid of cases) on Dask, resumably",
        description="Run every case of a study spec (a TOML file, or a built-in: fig4, fig6, "
        "fig7, fig8, field) on a local Dask cluster (one worker per core) or an existing "
        "scheduler. Results go to a CSV next to the spec; finished cases are skipped on a rerun.",
    )
    p.add_argument("spec", nargs="?", help="spec TOML file or built-in study name")
    p.add_argument("--list", action="store_true", help="list the built-in studies and exit")
    p.add_argument(
        "--scheduler",
        metavar="URL",
        help="an existing Dask scheduler, e.g. "
        "tcp://host:8786 (default: a local cluster on 127.0.0.1)",
    )
    p.add_argument("--workers", type=int, help="local workers (default: one per core)")
    p.add_argument("--seeds", help="comma-separated seeds replacing the spec's, e.g. 0,1,2")
    p.add_argument("--out", metavar="CSV", help="results table (default: next to the spec)")
    p.add_argument("--dry-run", action="store_true", help="list the cases and exit")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from sim.errors import ConfigError
    from sim.study.runner import run_study
    from sim.study.spec import builtin_specs, load_spec

    if args.list or not args.spec:
        for name, path in sorted(builtin_specs().items()):
            from sim.study.spec import load_spec as _load

            spec = _load(path)
            print(f"  {name:<8s} {len(spec.expand()):3d} cases  {spec.description}")
        return 0
    seeds = None
    if args.seeds:
        try:
            seeds = tuple(int(s) for s in args.seeds.split(","))
        except ValueError:
            raise ConfigError(f"--seeds {args.seeds!r}: expected integers like 0,1,2") from None
    spec = load_spec(args.spec, seeds=seeds)
    if args.out:
        check_results_path(args.out, spec.source)
    cases = spec.expand()
    if args.dry_run:
        for c in cases:
            print(f"  {c.key}  {c.params}")
        return 0
    table = run_study(spec, args.out, scheduler=args.scheduler, workers=args.workers)
    print(f"results: {table.path}")
    keys = {c.key for c in cases}
    rows = [r for r in table.rows() if r["key"] in keys]
    print(format_rows(rows))
    if spec.field_preset:
        from sim.presets import preset
        from sim.study.field import field_report

        for row in rows:
            print(format_field(field_report(row, preset(spec.field_preset))))
    return 0


def check_results_path(out: str, spec_path: Any) -> None:
    """--out: a .csv results table (appended to, so it may exist: a study resumes),
    not the spec, not a directory, in a folder that exists and can be written."""
    import os
    from pathlib import Path

    from sim.errors import OutputError

    p = Path(out)
    if spec_path is not None and p.exists() and p.resolve() == Path(spec_path).resolve():
        raise OutputError(f"--out {out}: is the spec file; refusing to write over it")
    if p.is_dir():
        raise OutputError(f"--out {out}: is a directory; give a file name ending in .csv")
    if p.suffix != ".csv":
        raise OutputError(f"--out {out}: wrong file type {p.suffix or '(none)'!r} (allowed: .csv)")
    if not p.parent.is_dir():
        raise OutputError(f"--out {out}: folder {p.parent} does not exist")
    if not os.access(p.parent, os.W_OK | os.X_OK):
        raise OutputError(f"--out {out}: folder {p.parent} is not writable")


def _f(row: dict[str, str], key: str, scale: float = 1.0, fmt: str = ".3f") -> str:
    value = row.get(key, "")
    if value in ("", None):
        return "-"
    v = float(value) * scale
    return "-" if math.isnan(v) else format(v, fmt)


def format_rows(rows: list[dict[str, str]]) -> str:
    head = (
        f"  {'D mm':>6s} {'xi_r':>6s} {'xi_dr':>6s} {'seed':>4s} {'l_h m':>7s} {'Eq.7':>7s} "
        f"{'ratio':>6s} {'P_h mN':>7s} {'Eq.3':>7s} {'l_l m':>7s} {'Eq.9':>7s} {'wall s':>7s}"
    )
    lines = [head]
    for r in sorted(rows, key=lambda r: (float(r["xi_dr"]), float(r["xi_r"]), int(r["seed"]))):
        if r.get("error"):
            lines.append(f"  {_f(r, 'D_m', 1e3, '.1f'):>6s} error: {r['error']}")
            continue
        lines.append(
            f"  {_f(r, 'D_m', 1e3, '.1f'):>6s} {_f(r, 'xi_r', 1, '.4f'):>6s} "
            f"{_f(r, 'xi_dr', 1, '.4f'):>6s} {r['seed']:>4s} {_f(r, 'l_h_m'):>7s} "
            f"{_f(r, 'l_h_theory_m'):>7s} {_f(r, 'l_h_ratio', 1, '.2f'):>6s} "
            f"{_f(r, 'P_h_n', 1e3, '.1f'):>7s} {_f(r, 'P_h_theory_n', 1e3, '.1f'):>7s} "
            f"{_f(r, 'l_l_self_contact_m'):>7s} {_f(r, 'l_l_theory_m'):>7s} "
            f"{_f(r, 'wall_time_s', 1, '.1f'):>7s}"
        )
    return "\n".join(lines)


def format_field(rep: dict[str, Any]) -> str:
    return "\n".join(
        [
            f"field scale (xi_dr = {rep['xi_dr_field']:.4g}, simulated at {rep['xi_dr_sim']:.4g}):",
            f"  l_h      {rep['l_h_m']:10.1f} m    (Eq. 7: {rep['l_h_theory_m']:.1f} m)",
            f"  l_l      {rep['l_l_m']:10.1f} m    (Eq. 9: {rep['l_l_theory_m']:.1f} m; "
            f"{rep['l_l_kind']})",
            f"  P_h      {rep['P_h_n'] / 1e3:10.1f} kN   (Eq. 3: {rep['P_h_theory_n'] / 1e3:.1f} kN)",
            f"  sigma_0  {rep['sigma_0_pa'] / 1e6:10.1f} MPa  (Eq. 23 at Eq. 3's P_h: "
            f"{rep['sigma_0_theory_pa'] / 1e6:.1f} MPa), strain {rep['epsilon_0'] * 100:.3f} %",
        ]
    )
