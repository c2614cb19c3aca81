"""The README's tables and figure for issue 16 (why the simulated rod buckles late),
from the results of the `imperfection`, `imperfection-pipes`, `lh-attribution`,
`lh-attribution-d21`, `imperfection-pinned`, `imperfection-pinned-large`,
`imperfection-elements` and `pinned-pipes` studies (`lockup study NAME --out docs/data/NAME.csv`).

Run: python docs/imperfection_study.py [DATA_DIR] [OUT.png]
     (default docs/data and docs/images/imperfection.png); prints the tables.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from sim.engine.state import imperfection_curvature
from sim.engine.symptoms import ROTATION_WARM_UP_M

L_H_EXPERIMENT_M = 0.55
"""Section 5.1, D = 12 mm: the experiments' helical initiation length."""
L_H_PAPER_SIM_M = 0.70
"""Section 5.1, D = 12 mm: the paper's simulated helical initiation length."""


def rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return [r for r in csv.DictReader(fh) if not r.get("error")]


def onset_rows(path: Path) -> list[dict[str, str]]:
    """`rows` less the runs whose helical initiation came before ROTATION_WARM_UP_M of
    rod: the spurious-rotation check is off there, so a pinned rod's start-up flip of its
    first centimetres onto the top of the pipe reads as a helix (printed, not averaged)."""
    kept = []
    for r in rows(path):
        lh = f(r, "l_h_m")
        if lh < ROTATION_WARM_UP_M:
            p = json.loads(r["params"])
            print(f"({path.stem}: seed {r['seed']}, D = {f(r, 'D_m') * 1e3:.1f} mm, "
                  f"rms {p.get('numerics.imperfection_curvature_1_m', 0)}: l_h = {lh:.3f} m, "
                  f"within the first {ROTATION_WARM_UP_M} m, left out)")  # fmt: skip
            continue
        kept.append(r)
    return kept


def f(r: dict[str, str], key: str) -> float:
    v = r.get(key)
    return float(v) if v not in (None, "") else math.nan


def grouped(rs: list[dict[str, str]], *keys: str) -> dict[tuple, list[dict[str, str]]]:
    """Rows grouped by the values of `keys` in their params (seed left out)."""
    out: dict[tuple, list[dict[str, str]]] = defaultdict(list)
    for r in rs:
        p = json.loads(r["params"])
        p.pop("numerics.seed", None)
        k = tuple(p.get(key) for key in keys) if keys else (json.dumps(p, sort_keys=True),)
        out[k].append(r)
    return out


def chord_deviation_mm(rms_1_m: float, corr_m: float, span_m: float, seeds: int = 20) -> float:
    """Rms over seeds and spans of the largest distance of the stress-free rod's
    centreline from the chord over `span_m`: how wavy the rod looks on a table."""
    ds = 1e-3
    n = int(round(span_m / ds))
    devs = []
    for seed in range(seeds):
        k = imperfection_curvature(20 * n, ds, rms_1_m, corr_m, seed)
        for j in range(0, 20 * n - n, n):
            for c in (0, 1):
                slope = np.cumsum(k[c, j : j + n]) * ds
                y = np.cumsum(slope) * ds
                s = np.arange(n) / (n - 1)
                devs.append(np.max(np.abs(y - y[0] - s * (y[-1] - y[0]))))
    return 1e3 * float(np.sqrt(np.mean(np.square(devs))))


def imperfection_table(rs: list[dict[str, str]]) -> list[tuple[float, float, float, float, float]]:
    """(correlation, rms, mean l_h, min, max) per amplitude."""
    out = []
    g = grouped(rs, "numerics.imperfection_correlation_m", "numerics.imperfection_curvature_1_m")
    for (corr, amp), group in sorted(g.items()):
        lh = np.array([f(r, "l_h_m") for r in group])
        out.append((corr, amp, float(np.nanmean(lh)), float(np.nanmin(lh)), float(np.nanmax(lh))))
    return out


def amplitude_for(table: list[tuple], corr: float, target_m: float) -> float:
    """The rms at which the seed-mean l_h crosses `target_m` (linear between points)."""
    pts = [(a, m) for c, a, m, _, _ in table if c == corr]
    for (a0, m0), (a1, m1) in zip(pts, pts[1:], strict=False):
        if (m0 - target_m) * (m1 - target_m) <= 0 and m0 != m1:
            return a0 + (target_m - m0) * (a1 - a0) / (m1 - m0)
    return math.nan


def main(argv: list[str]) -> int:
    data = Path(argv[1]) if len(argv) > 1 else Path("docs/data")
    out = Path(argv[2]) if len(argv) > 2 else Path("docs/images/imperfection.png")
    imp = rows(data / "imperfection.csv")
    pipes = rows(data / "imperfection-pipes.csv")
    lam12 = f(imp[0], "lambda_m") if imp else math.nan

    print("## l_h against the imperfection's rms curvature, D = 12 mm (5 seeds)\n")
    print(
        "| correlation (m) | rms kappa (1/m) | chord deviation over lambda (mm) | l_h mean (m) | min-max (m) |"
    )
    print("|---|---|---|---|---|")
    table = imperfection_table(imp)
    for corr, amp, mean, lo, hi in table:
        dev = chord_deviation_mm(amp, corr, lam12) if amp > 0 else 0.0
        print(f"| {corr:g} | {amp:g} | {dev:.2f} | {mean:.3f} | {lo:.3f}-{hi:.3f} |")
    for corr in sorted({t[0] for t in table}):
        a = amplitude_for(table, corr, L_H_EXPERIMENT_M)
        b = amplitude_for(table, corr, L_H_PAPER_SIM_M)
        print(f"\ncorrelation {corr:g} m: l_h = 0.55 m at rms {a:.2f} 1/m "
              f"(chord deviation {chord_deviation_mm(a, corr, lam12):.2f} mm over lambda = "
              f"{lam12:.3f} m); 0.70 m at {b:.2f} 1/m "
              f"({chord_deviation_mm(b, corr, lam12):.2f} mm)")  # fmt: skip

    conv = rows(data / "imperfection-elements.csv")
    if conv:
        print("\n## Element length (D = 12 mm, 8 1/m rms, 50 mm correlation)\n")
        print("| element (mm) | " + " | ".join(f"seed {k}" for k in range(5)) + " | mean |")
        print("|---|---|---|---|---|---|---|")
        for (el,), group in sorted(grouped(conv, "numerics.element_length_m").items()):
            lh = [f(r, "l_h_m") for r in sorted(group, key=lambda r: int(r["seed"]))]
            cells = " | ".join(f"{x:.3f}" for x in lh)
            print(f"| {el * 1e3:g} | {cells} | {np.nanmean(lh):.3f} |")

    pinned = imperfection_table(
        onset_rows(data / "imperfection-pinned.csv")
        + onset_rows(data / "imperfection-pinned-large.csv")
    )
    if pinned:
        print("\n## The same with the pinned injector (5 seeds)\n")
        print("| correlation (m) | rms kappa (1/m) | l_h mean (m) | min-max (m) |")
        print("|---|---|---|---|")
        for corr, amp, mean, lo, hi in pinned:
            print(f"| {corr:g} | {amp:g} | {mean:.3f} | {lo:.3f}-{hi:.3f} |")
        a = amplitude_for(pinned, pinned[0][0], L_H_EXPERIMENT_M)
        if math.isnan(a):
            print(f"\npinned: the seed mean stays above 0.55 m up to rms {pinned[-1][1]:g} 1/m "
                  f"({pinned[-1][2]:.3f} m there)")  # fmt: skip
        else:
            print(f"\npinned: l_h = 0.55 m at rms {a:.2f} 1/m (chord deviation "
                  f"{chord_deviation_mm(a, pinned[0][0], lam12):.2f} mm over lambda)")  # fmt: skip

    pinned_imp_pipes = onset_rows(data / "imperfection-pinned-pipes.csv")
    for title, pipe_rows in (("clamped", pipes), ("pinned, rotary inertia x 4", pinned_imp_pipes)):
        if not pipe_rows:
            continue
        print(f"\n## l_h across the paper's pipes ({title}, 5 seeds), against Eq. 21\n")
        print(
            "| D mm | rms kappa (1/m) | runs | l_h mean (m) | min-max | l_h / lambda | Eq. 21 | ratio "
            "| P_h 2 cm (mN) | P_h 10 mm before (mN) | Eq. 3 (mN) |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        gp = grouped(pipe_rows, "pipe.inner_diameter_m", "numerics.imperfection_curvature_1_m")
        for (d, amp), group in sorted(gp.items()):
            lh = np.array([f(r, "l_h_m") for r in group])
            lam, eq21 = f(group[0], "lambda_m"), f(group[0], "l_h_bar_eq21")
            m = float(np.nanmean(lh))
            ph = 1e3 * float(np.nanmean([f(r, "P_h_n") for r in group]))
            pb = 1e3 * float(np.nanmean([f(r, "P_h_before_n") for r in group]))
            p3 = 1e3 * f(group[0], "P_h_theory_n")
            print(f"| {d * 1e3:.1f} | {amp:g} | {len(group)} | {m:.3f} | {np.nanmin(lh):.3f}-{np.nanmax(lh):.3f} "
                  f"| {m / lam:.2f} | {eq21:.2f} | {m / lam / eq21:.2f} | {ph:.1f} | {pb:.1f} "
                  f"| {p3:.1f} |")  # fmt: skip

    pinned_pipes = rows(data / "pinned-pipes.csv")
    if pinned_pipes:
        print("\n## The pinned injector across the paper's pipes (3 seeds), no imperfection\n")
        print("| D mm | l_h mean (m) | min-max | l_h / Eq. 7 | P_h 2 cm (mN) | P_h 10 mm before (mN) "
              "| Eq. 3 (mN) |")  # fmt: skip
        print("|---|---|---|---|---|---|---|")
        for (d,), group in sorted(grouped(pinned_pipes, "pipe.inner_diameter_m").items()):
            lh = np.array([f(r, "l_h_m") for r in group])
            ph = 1e3 * float(np.nanmean([f(r, "P_h_n") for r in group]))
            pb = 1e3 * float(np.nanmean([f(r, "P_h_before_n") for r in group]))
            print(f"| {d * 1e3:.1f} | {np.nanmean(lh):.3f} | {np.nanmin(lh):.3f}-{np.nanmax(lh):.3f} "
                  f"| {np.nanmean(lh) / f(group[0], 'l_h_theory_m'):.2f} | {ph:.1f} | {pb:.1f} "
                  f"| {1e3 * f(group[0], 'P_h_theory_n'):.1f} |")  # fmt: skip

    for name in ("lh-attribution", "lh-attribution-d21"):
        att = rows(data / f"{name}.csv")
        if not att:
            continue
        print(f"\n## {name}: D = {f(att[0], 'D_m') * 1e3:.1f} mm, mean over 3 seeds\n")
        print(
            "| choice | l_h (m) | delta l_h (mm) | delta % | P_h 2 cm (mN) | P_h 10 mm before (mN) | Eq. 3 (mN) |"
        )
        print("|---|---|---|---|---|---|---|")
        g = grouped(att)
        base = None
        for (key,), group in g.items():
            params = json.loads(key)
            lh = float(np.nanmean([f(r, "l_h_m") for r in group]))
            ph = 1e3 * float(np.nanmean([f(r, "P_h_n") for r in group]))
            pb = 1e3 * float(np.nanmean([f(r, "P_h_before_n") for r in group]))
            p3 = 1e3 * f(group[0], "P_h_theory_n")
            label = ", ".join(f"{k.split('.', 1)[1]} = {v}" for k, v in params.items())
            if params == {"numerics.contact_law": "linear"}:
                base = lh
                label = "baseline (Eq. 20 penalty, mu = 0.54 isotropic, clamped, held 3 checks)"
                first = float(np.nanmean([f(r, "l_top_first_m") for r in group]))
            d = (lh - base) * 1e3 if base is not None else math.nan
            pct = 100 * (lh / base - 1) if base is not None else math.nan
            print(
                f"| {label} | {lh:.3f} | {d:+.1f} | {pct:+.1f} | {ph:.1f} | {pb:.1f} | {p3:.1f} |"
            )
            if params == {"numerics.contact_law": "linear"}:
                print(f"| helical criterion: first touch (not held) | {first:.3f} | "
                      f"{(first - lh) * 1e3:+.1f} | {100 * (first / lh - 1):+.1f} | | | |")  # fmt: skip

    figure(table, pinned, pipes, pinned_pipes, pinned_imp_pipes, lam12, out)
    return 0


def figure(
    table: list[tuple],
    pinned: list[tuple],
    pipes: list[dict[str, str]],
    pinned_pipes: list[dict[str, str]],
    pinned_imp_pipes: list[dict[str, str]],
    lam12: float,
    out: Path,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.theory import helical_initiation_length_dimensionless

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2))
    for corr, marker in zip(sorted({t[0] for t in table}), "os", strict=False):
        pts = [t for t in table if t[0] == corr]
        a = np.array([t[1] for t in pts])
        m = np.array([t[2] for t in pts])
        lo = np.array([t[3] for t in pts])
        hi = np.array([t[4] for t in pts])
        ax.errorbar(a, m, yerr=[m - lo, hi - m], marker=marker, capsize=3,
                    label=f"twin, correlation {corr * 1e3:.0f} mm (5 seeds: mean, range)")  # fmt: skip
    if pinned:
        a = np.array([t[1] for t in pinned])
        m = np.array([t[2] for t in pinned])
        ax.errorbar(a, m, yerr=[m - [t[3] for t in pinned], [t[4] for t in pinned] - m],
                    marker="^", capsize=3, color="C2",
                    label=f"pinned injector (rotary inertia x 4), correlation {pinned[0][0] * 1e3:.0f} mm")  # fmt: skip
    ax.axvspan(
        0,
        1,
        color="C2",
        alpha=0.12,
        label="plausible for a cast rod (< 2 mm off a chord of lambda)",
    )
    ax.axhline(L_H_EXPERIMENT_M, color="k", ls="--", lw=1, label="experiment 0.55 m")
    ax.axhline(L_H_PAPER_SIM_M, color="grey", ls=":", lw=1.2, label="paper's simulation 0.70 m")
    ax.set_xlabel("rms natural-curvature imperfection (1/m)")
    ax.set_ylabel("helical initiation length l_h (m)")
    ax.set_title("D = 12 mm")
    ax.legend(fontsize=8)
    if pipes:
        xi = np.linspace(0.012, 0.08, 100)
        bx.plot(xi, helical_initiation_length_dimensionless(0.54, xi), "k-", label="Eq. 21")
        series = [("clamped", pipes, 0.0, "o", "C0"), ("clamped", pipes, 17.8, "s", "C1")]
        series.append(("pinned, rotary inertia x 4,", pinned_imp_pipes, 5.6, "D", "C3"))
        for title, pipe_rows, amp, marker, color in series:
            gp = grouped(pipe_rows, "numerics.imperfection_curvature_1_m", "pipe.inner_diameter_m")
            xs, ms, los, his = [], [], [], []
            for (a, _d), group in sorted(gp.items()):
                if a != amp:
                    continue
                lh = np.array([f(r, "l_h_bar") for r in group])
                xs.append(f(group[0], "xi_dr"))
                ms.append(np.nanmean(lh))
                los.append(np.nanmean(lh) - np.nanmin(lh))
                his.append(np.nanmax(lh) - np.nanmean(lh))
            if xs:
                bx.errorbar(xs, ms, yerr=[los, his], marker=marker, ls="none", capsize=3, color=color,
                            label=f"twin, {title} rms {amp:g} 1/m")  # fmt: skip
        if pinned_pipes:
            gq = grouped(pinned_pipes, "pipe.inner_diameter_m")
            xs = [f(g[0], "xi_dr") for _, g in sorted(gq.items())]
            ms = [np.nanmean([f(r, "l_h_bar") for r in g]) for _, g in sorted(gq.items())]
            bx.plot(xs, ms, "^", color="C2", label="twin, pinned, rms 0 1/m")
        bx.plot(
            [0.0301],
            [L_H_EXPERIMENT_M / lam12],
            "k*",
            ms=12,
            zorder=5,
            label="experiment, D = 12 mm",
        )
        bx.set_xlabel("xi_dr = dr / lambda")
        bx.set_ylabel("l_h / lambda")
        bx.set_title("the paper's pipes, one imperfection (correlation 50 mm)")
        bx.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"\nwrote {out}")


if __name__ == "__main__":
    sys.exit(main(sys.argv))
